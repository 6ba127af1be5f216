"""Convergence: residuals settled against thresholds, or judged by the tail's decay
(:func:`converges`, :func:`tail_decay`).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from harness.checks.core import CheckResult, settle_time

__all__ = ["TailFit", "tail_decay", "converges"]


@dataclass(frozen=True)
class TailFit:
    """An exponential fit d(t) ≈ d₀ e^{rate·t} of a distance over the tail of a run."""

    rate: float                   #: over the whole tail [1/s], negative when decaying
    rate_se: float                #: its standard error [1/s]
    rate_upper: float             #: the upper end of its one-sided 97.5 % confidence bound [1/s]
    rate_late: float              #: over the later half of the tail [1/s]
    rate_late_upper: float
    level_end: float              #: the late fit's distance at the end of the run
    projected_s: float            #: when the late fit reaches 1 (the tolerance): inf when it does not decay
    windows: int

    @property
    def converging(self) -> bool:
        """A certified exponential decay to zero: the confidence bounds of the rate over the whole
        tail and over its later half are below zero, and the later half decays at least half as
        fast as the whole (a decay that slows down is an approach to a plateau, not to M1)."""
        return bool(self.rate_upper < 0 and self.rate_late_upper < 0 and self.rate_late <= 0.5 * self.rate)


#: Student's t quantile 0.975 for the degrees of freedom a tail fit of ten windows has (1 to 8,
#: and a few more): ``scipy.stats.t.ppf(0.975, dof)`` to the bit (the tests hold them against it),
#: so that a worker of a study need not import scipy.stats (1.4 s) or scipy.special (0.5 s)
T975 = {1: 12.706204736174694, 2: 4.302652729749462, 3: 3.1824463052837078, 4: 2.7764451051977934,
        5: 2.5705818356363146, 6: 2.4469118511449786, 7: 2.364624251592784, 8: 2.306004135204166,
        9: 2.262157162798205, 10: 2.228138851986274, 11: 2.200985160091639, 12: 2.1788128296672284}


@functools.lru_cache(maxsize=256)
def _t975(dof: int) -> float:
    """Student's t quantile 0.975 with ``dof`` degrees of freedom (:data:`T975`, else
    ``scipy.stats.t.ppf(0.975, dof)``, which is ``scipy.special.stdtrit(dof, 0.975)``)."""
    if dof in T975:
        return T975[dof]
    from scipy.special import stdtrit

    return float(stdtrit(dof, 0.975))


def _log_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float]:
    """Least-squares line y ≈ a + b (x − x̄): (b, its standard error, the upper end of its
    one-sided 97.5 % bound, a)."""
    xm = x - x.mean()
    A = np.column_stack([np.ones_like(x), xm])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ coef
    dof = len(x) - 2
    se = float(np.sqrt((res @ res) / dof / (xm @ xm)))
    return float(coef[1]), se, float(coef[1]) + _t975(dof) * se, float(coef[0])


def tail_decay(t: np.ndarray, d: np.ndarray, frac: float = 0.5, windows: int = 10) -> TailFit | None:
    """Fit log d over the last ``frac`` of the run: the maximum of ``d`` in each of ``windows``
    equal windows (an envelope, so that oscillation does not matter) against the windows'
    centres, by least squares, over all windows and over the later half of them. None when there
    are fewer than two samples per window."""
    t, d = np.asarray(t, float), np.asarray(d, float)
    t0 = t[-1] - frac * (t[-1] - t[0])
    sel = t >= t0
    if sel.sum() < 2 * windows:
        return None
    edges = np.linspace(t0, t[-1], windows + 1)
    idx = np.clip(np.searchsorted(edges, t[sel], side="right") - 1, 0, windows - 1)
    tc = 0.5 * (edges[:-1] + edges[1:])
    env = np.array([d[sel][idx == w].max() if (idx == w).any() else np.nan for w in range(windows)])
    ok = np.isfinite(env)
    x, y = tc[ok], np.log(np.maximum(env[ok], 1e-300))
    late = x >= tc[windows // 2]
    if len(x) < 6 or late.sum() < 3:
        return None
    rate, se, upper, _ = _log_fit(x, y)
    r_late, _, up_late, a_late = _log_fit(x[late], y[late])
    level = float(np.exp(a_late + r_late * (t[-1] - x[late].mean())))
    if r_late < 0:
        proj = float(t[-1] + np.log(level) / -r_late) if level > 1 else float(t[-1])
    else:
        proj = math.inf
    return TailFit(rate, se, upper, r_late, up_late, level, proj, int(ok.sum()))


def converges(t: np.ndarray, finals: dict[str, Any], check: str, th: dict, *,
              error: np.ndarray | None = None, details: dict | None = None) -> CheckResult:
    """Residuals ``finals`` at the end of the run against the thresholds ``<check>.<name>``.

    ``finals`` maps a name to the residual's final value, or to its whole time series (an
    array like ``t``). With time series the check judges convergence as convergence:

    - every residual within its threshold at the end: **pass**, with the settle time (from
      when the distance d(t) = maxᵢ |resᵢ(t)| / thresholdᵢ stays ≤ 1);
    - not yet: the tail decides (:func:`tail_decay` on d): a certified exponential decay is
      **inconclusive** (converging; its rate, uncertainty and projected settle time are
      given), a plateau or growth **fails** ("not converging").

    ``details["settled"]`` says whether the run settled (a runner continues a run that has not,
    up to its ``max_horizon``: :meth:`harness.studies.runner.Runner.run_checked`). With final values only,
    a residual above its threshold fails. ``error``: a scalar error signal whose 2 % and 5 %
    settle times are reported.
    """
    series = {k: np.abs(np.asarray(v, dtype=float)) for k, v in finals.items() if np.ndim(v) == 1}
    end = {k: float(series[k][-1]) if k in series else float(v) for k, v in finals.items()}
    ratios = {k: v / th[f"{check}.{k}"] for k, v in end.items()}
    worst = max(ratios, key=lambda k: ratios[k])
    bad = [k for k, v in ratios.items() if not v <= 1.0]
    d = {**end, "worst": worst, **(details or {})}
    if error is not None:
        d.update({"settle_2pct_s": settle_time(t, error, 0.02), "settle_5pct_s": settle_time(t, error, 0.05)})
    kw: dict[str, Any] = {"where": float(t[-1]), "criterion": worst}
    if series and len(series) == len(finals):
        dist = np.max(np.column_stack([series[k] / th[f"{check}.{k}"] for k in series]), axis=1)
        above = np.nonzero(~(dist <= 1.0))[0]
        d["settled"] = not bad
        d["settle_s"] = (float(t[above[-1] + 1]) if above.size else float(t[0])) if not bad else math.inf
    if not bad:
        return CheckResult(check, True, end[worst], th[f"{check}.{worst}"],
                           message="converged" + (f" (settled at t = {d['settle_s']:.4g} s)"
                                                  if "settle_s" in d else ""),
                           details=d, **kw)
    over = ", ".join(f"{k} = {end[k]:.3g} > {th[check + '.' + k]:g}" for k in bad)
    fit = tail_decay(t, dist) if "settled" in d else None
    if fit is not None:
        d.update({"tail_rate": fit.rate, "tail_rate_se": fit.rate_se, "tail_rate_upper": fit.rate_upper,
                  "projected_settle_s": fit.projected_s})
    if fit is not None and fit.converging:
        return CheckResult(check, False, end[worst], th[f"{check}.{worst}"], inconclusive=True, details=d,
                           message=f"inconclusive: converging, projected to settle at t ≈ {fit.projected_s:.3g} s "
                                   f"(not yet at t = {t[-1]:.4g} s: {over}; tail decays at {fit.rate:.3g} ± "
                                   f"{fit.rate_se:.2g} 1/s)", **kw)
    why = ("" if fit is None else
           f" (the tail does not decay: rate {fit.rate:.3g} ± {fit.rate_se:.2g} 1/s)" if "settled" in d else "")
    return CheckResult(check, False, end[worst], th[f"{check}.{worst}"], details=d,
                       message=("not converging: " if fit is not None else "not converged: ") + over + why, **kw)

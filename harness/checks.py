"""Generic verification checks: each takes signals, never a plant, and returns a typed
:class:`CheckResult`.

A system composes them with its own signals (``harness/systems/*/checks.py``):

:func:`lyapunov`        a Lyapunov-like function V non-increasing, and its energy identity
                        V(t) − V(0) + D(t) = 0 with the dissipated energy D the system declares.
:func:`converges`       named residuals at the end of the horizon against thresholds, with
                        settle times of a named error signal.
:func:`bounded`         the largest |residual| over the run (constraint residuals).
:func:`stays_above`     a sign condition over the run (a contact force that may only push).
:func:`nullspace`       the share of joint motion in the null space of a Jacobian the system
                        provides, and the range ratio of ‖Δq‖² to ‖q‖².
:func:`stability`       poles of the closed loop linearised at the final state (python-control).
:func:`run_completed`   the run reached its horizon.

Thresholds come from ``thresholds.toml`` next to this module (one config, the names
``<check>.<quantity>``) and a system's own defaults, overridden by a scenario's
``[thresholds]`` and then by the command line.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .cosim import RunResult
from .errors import ThresholdError

__all__ = ["CheckResult", "default_thresholds", "thresholds_for", "run_checks", "run_completed", "lyapunov",
           "converges", "bounded", "stays_above", "nullspace", "stability", "failed", "settle_time", "trapezoid",
           "damping_work"]

DEFAULTS_FILE = Path(__file__).with_name("thresholds.toml")


def default_thresholds(system=None) -> dict[str, float]:
    """The shared defaults of ``thresholds.toml``, plus those of ``system`` (a :class:`~harness.system.System`)."""
    th = {k: float(v) for k, v in tomllib.loads(DEFAULTS_FILE.read_text()).items()}
    if system is not None:
        th.update({k: float(v) for k, v in system.thresholds.items()})
    return th


def thresholds_for(scenario=None, overrides: dict[str, float] | None = None) -> dict[str, float]:
    """Defaults (shared and the scenario's system's), then the scenario's table, then
    ``overrides``; unknown names are errors."""
    from . import system as systems

    every = default_thresholds()
    for s in systems.registry().values():
        every.update({k: float(v) for k, v in s.thresholds.items()})
    th = default_thresholds(systems.of(scenario)) if scenario is not None else dict(every)
    for src, extra in (("scenario", scenario.thresholds if scenario else {}), ("override", overrides or {})):
        known = th if src == "scenario" else every
        unknown = sorted(set(extra) - set(known))
        if unknown:
            import difflib

            where = f"{scenario.source}: " if src == "scenario" and getattr(scenario, "source", "") else ""
            close = list(dict.fromkeys(c for u in unknown                # best match first
                                       for c in difflib.get_close_matches(u, list(known), n=3, cutoff=0.5)))
            raise ThresholdError(f"{where}unknown threshold(s) {', '.join(unknown)} ({src})"
                                 + (f"; closest: {', '.join(close)}" if close else "")
                                 + f"; known: {', '.join(sorted(known))}")
        # an override of another system's threshold (a study of several systems) is not this run's
        th.update({k: float(v) for k, v in extra.items() if k in th})
    return th


@dataclass(frozen=True)
class CheckResult:
    """Verdict of one check on one run."""

    name: str
    passed: bool
    metric: float                 #: the measured value the verdict is based on
    threshold: float
    where: float | None = None    #: time [s] of the worst value, when it has one
    message: str = ""
    details: dict = field(default_factory=dict)

    @property
    def verdict(self) -> str:
        return "pass" if self.passed else "fail"

    def to_dict(self) -> dict:
        return {"name": self.name, "verdict": self.verdict, "metric": _num(self.metric),
                "threshold": _num(self.threshold), "where": _num(self.where), "message": self.message,
                "details": {k: (_num(v) if isinstance(v, (int, float)) else v) for k, v in self.details.items()}}


def _num(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else str(v)


def failed(name: str, r: RunResult) -> CheckResult:
    """The verdict of a check that cannot be computed because the run failed."""
    return CheckResult(name, False, float("nan"), float("nan"), message=f"run failed: {r.reason}")


def trapezoid(t, f) -> np.ndarray:
    """Cumulative trapezoidal integral of samples ``f`` over ``t``, starting at 0."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t))])


def settle_time(t, err, frac) -> float:
    """Time after which ``err`` stays within ``frac`` of its initial value (inf: never)."""
    e0 = err[0] if err[0] > 0 else err.max()
    above = np.nonzero(err > frac * e0)[0]
    if above.size == 0:
        return 0.0
    if above[-1] == len(err) - 1:
        return float("inf")
    return float(t[above[-1] + 1])


def damping_work(r: RunResult, qd: np.ndarray, c0, signal: str = "W_c") -> np.ndarray:
    """D(t) = ∫q̇ᵀ(C + C0)q̇ dt: the controller's damping work (its signal ``signal``, integrated
    every communication step, see :class:`harness.controller.DampingWork`) plus the plant's
    diagonal joint damping ``c0`` integrated over the recorded samples."""
    wc = r[signal] if signal in r.signal_names else 0.0
    return wc + trapezoid(r.t, (qd ** 2 * np.asarray(c0)).sum(1))


def run_completed(r: RunResult, horizon: float) -> CheckResult:
    """The run reached the end of its horizon (no FMU error, no NaN, no bound left)."""
    end = float(r.t[-1]) if len(r.t) else 0.0
    return CheckResult("run", r.ok, end, horizon, where=end,
                       message="completed" if r.ok else f"stopped at t = {end:.4g} s: {r.reason}")


def lyapunov(t: np.ndarray, V: np.ndarray, dissipated: np.ndarray, th: dict, *, label: str = "V",
             sym: str = "V", note: str = "", details: dict | None = None) -> CheckResult:
    """``V`` non-increasing, and its identity V(t) − V(0) + D(t) = 0 as a residual.

    Parameters
    ----------
    t, V : arrays
        Sample times and the Lyapunov-like function at them.
    dissipated : array
        D(t), the energy the system declares dissipated since t = 0 (e.g. ∫q̇ᵀCq̇ dt).
    th : dict
        ``lyapunov.max_rise_rel`` (largest rise V(t) − min_{s≤t} V(s)) and
        ``lyapunov.identity_residual_rel``, both relative to V(0).
    """
    L0 = float(V[0]) if V[0] > 0 else float(np.abs(V).max() or 1.0)
    rise = V - np.minimum.accumulate(V)
    k = int(np.argmax(rise))
    resid = V - V[0] + dissipated
    j = int(np.argmax(np.abs(resid)))
    res_rel, rise_rel = float(abs(resid[j]) / L0), float(rise[k] / L0)
    ok = rise_rel <= th["lyapunov.max_rise_rel"] and res_rel <= th["lyapunov.identity_residual_rel"]
    return CheckResult("lyapunov", ok, rise_rel, th["lyapunov.max_rise_rel"], where=float(t[k]),
                       message=f"max rise of {label} {rise_rel:.3g} {sym}(0), identity residual {res_rel:.3g} {sym}(0)"
                               + note,
                       details={f"{sym}0": L0, f"{sym}_end": float(V[-1]), **(details or {}),
                                "identity_residual_rel": res_rel, "identity_residual_where": float(t[j]),
                                "identity_threshold": th["lyapunov.identity_residual_rel"]})


def converges(t: np.ndarray, finals: dict[str, float], check: str, th: dict, *,
              error: np.ndarray | None = None, details: dict | None = None) -> CheckResult:
    """Final values ``finals`` against the thresholds ``<check>.<name>``; the worst ratio decides.

    ``error``: a scalar error signal whose 2 % and 5 % settle times are reported.
    """
    ratios = {k: float(v) / th[f"{check}.{k}"] for k, v in finals.items()}
    worst = max(ratios, key=ratios.get)
    bad = [k for k, v in ratios.items() if v > 1.0]
    msg = ("converged" if not bad else "not converged: " + ", ".join(
        f"{k} = {finals[k]:.3g} > {th[check + '.' + k]:g}" for k in bad))
    d = {**{k: float(v) for k, v in finals.items()}, "worst": worst, **(details or {})}
    if error is not None:
        d.update({"settle_2pct_s": settle_time(t, error, 0.02), "settle_5pct_s": settle_time(t, error, 0.05)})
    return CheckResult(check, not bad, float(finals[worst]), th[f"{check}.{worst}"], where=float(t[-1]),
                       message=msg, details=d)


def bounded(t: np.ndarray, residuals: dict[str, np.ndarray], limit: str, th: dict, *, name: str = "constraint",
            unit: str = "m") -> CheckResult:
    """max |residual| over the run against the threshold ``limit`` (the largest of several decides)."""
    peak = {k: np.abs(v) for k, v in residuals.items()}
    worst = np.max(np.column_stack(list(peak.values())), axis=1)
    k = int(np.argmax(worst))
    lim = th[limit]
    msg = ", ".join(f"max |{n}| = {v.max():.3g} {unit}" for n, v in peak.items())
    details = {f"max_{n}": float(v.max()) for n, v in peak.items()} if len(peak) > 1 else {}
    return CheckResult(name, bool(worst[k] <= lim), float(worst[k]), lim, where=float(t[k]), message=msg,
                       details=details)


def stays_above(t: np.ndarray, signal: np.ndarray, lim: float, *, sym: str, what: str, unit: str = "N",
                name: str = "contact") -> CheckResult:
    """A signal that must stay above ``lim`` (a contact force): its minimum, and how long it was not.

    Give it the signal at every communication step (:meth:`~harness.cosim.RunResult.every_step`)
    so that a dip between recorded samples is not missed; the time below counts each
    sample as held until the next one.
    """
    k = int(np.argmin(signal))
    below = signal <= lim
    t_below = float(np.diff(t, append=t[-1])[below].sum())
    ok = bool(signal[k] > lim)
    msg = (f"{sym} stays above {lim:g} {unit} (min {signal[k]:.4g} {unit})" if ok else
           f"{sym} <= {lim:g} {unit} for {t_below * 1e3:.3g} ms (min {signal[k]:.4g} {unit} at t = {t[k]:.4g} s): {what}")
    return CheckResult(name, ok, float(signal[k]), lim, where=float(t[k]), message=msg,
                       details={"time_below_s": t_below,
                                "first_below_s": float(t[np.argmax(below)]) if below.any() else None,
                                "samples": len(t)})


def nullspace(t: np.ndarray, q: np.ndarray, qd: np.ndarray, projector: Callable[[np.ndarray], np.ndarray],
              th: dict) -> CheckResult:
    """∫‖(I − J⁺J) q̇‖dt / ∫‖q̇‖dt and range(‖Δq‖²)/range(‖q‖²), Δq = (I − J⁺J) q.

    ``projector(q)`` returns the stack of null-space projectors I − J⁺J(q) at the samples,
    shape (len(t), n, n), from the Jacobian the system provides.
    """
    N = projector(q)
    vn = np.linalg.norm(np.einsum("nij,nj->ni", N, qd), axis=1)
    va = np.linalg.norm(qd, axis=1)
    trap = lambda f: float(trapezoid(t, f)[-1])
    share = trap(vn) / trap(va) if trap(va) > 0 else 0.0
    dq = np.einsum("nij,nj->ni", N, q)
    nq, ndq = (q ** 2).sum(1), (dq ** 2).sum(1)
    ratio = float(np.ptp(ndq) / np.ptp(nq)) if np.ptp(nq) > 0 else 0.0
    ok = share <= th["nullspace.share_max"] and ratio <= th["nullspace.range_ratio_max"]
    return CheckResult("nullspace", bool(ok), share, th["nullspace.share_max"],
                       message=f"null-space share of joint motion {share:.3g}, range ratio {ratio:.3g}",
                       details={"range_ratio": ratio, "range_ratio_threshold": th["nullspace.range_ratio_max"],
                                "norm_q2_range": float(np.ptp(nq)), "norm_dq2_range": float(np.ptp(ndq))})


def stability(r: RunResult, s, th: dict, linearizer, note: str = "") -> CheckResult:
    """Poles of the closed loop of scenario ``s`` linearised at the final state of ``r``;
    zero modes (directions along an equilibrium manifold) allowed.

    ``linearizer(scenario, controller, x)`` returns a :class:`~harness.linearize.Linearization`
    (e.g. :meth:`harness.study.Runner.linearize`); an :class:`~harness.fmu.FMU` works too.
    A run that failed, or a linearisation that raises, fails the check with the reason.
    """
    if not r.ok:
        return failed("stability", r)
    try:
        return _stability(r, s, th, linearizer, note)
    except Exception as exc:
        return CheckResult("stability", False, float("nan"), th["stability.zero_mode_tol"],
                           message=f"linearisation failed: {exc}")


def _stability(r, s, th, linearizer, note) -> CheckResult:
    import control

    from .linearize import linearize

    x_end = np.array([r[n][-1] for n in s.state_names()])
    if callable(linearizer):
        lin = linearizer(s, s.make_controller(), x_end)
    else:
        lin = linearize(linearizer, s.make_controller(), x_end, s.start_values())
    sys_ = lin.state_space()
    poles = np.asarray(control.poles(sys_))
    wn, zeta, _ = control.damp(sys_, doprint=False)
    tol = th["stability.zero_mode_tol"]
    zero = np.abs(poles.real) <= tol
    unstable = poles.real > tol
    k = int(np.argmax(poles.real))
    order = np.argsort(poles.real)
    return CheckResult(
        "stability", not bool(unstable.any()), float(poles.real[k]), tol, where=float(r.t[-1]),
        message=(f"{int(zero.sum())} zero mode(s), slowest decaying pole {np.sort(poles.real[~zero])[-1]:.4g} 1/s"
                 if not unstable.any() else f"{int(unstable.sum())} unstable pole(s), max Re = {poles.real[k]:.4g}")
        + note,
        details={"poles": [[float(poles[i].real), float(poles[i].imag)] for i in order],
                 "damping_ratios": [float(zeta[i]) for i in np.argsort(np.real(control.poles(sys_)))],
                 "zero_modes": int(zero.sum())})


def run_checks(r: RunResult, s, th: dict, linearizer=None) -> list[CheckResult]:
    """The checks of the scenario's system (:attr:`harness.system.System.checks`)."""
    from . import system as systems

    return systems.of(s).checks(r, s, th, linearizer)

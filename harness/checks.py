"""Generic verification checks: each takes signals, never a plant, and returns a typed
:class:`CheckResult`.

A system composes them with its own signals (``harness/systems/*/checks.py``):

:func:`energy_balance`  the plant's energy balance E_m(t) − E_m(0) = W_in − W_d + W_con from its
                        own work integrals: a physics test of any plant FMU, for any input.
:func:`lyapunov_split`  a Lyapunov-like function V non-increasing, and its change split exactly
                        into dissipation, sampling work, constraint work and model-error work.
:func:`lyapunov`        the same for a plant without work integrals: V non-increasing, and the
                        identity V(t) − V(0) + D(t) = 0 with a dissipated energy D the system
                        declares (a quadrature: O(h) under sample-and-hold).
:func:`converges`       named residuals against thresholds: settled (with the settle time), or
                        judged by the tail's decay (inconclusive: converging; fail: not).
:func:`bounded`         the largest |residual| over the run (constraint residuals).
:func:`stays_above`     a sign condition over the run (a contact force that may only push).
:func:`nullspace`       the share and the net drift of the joint path in the null space of a
                        Jacobian the system provides.
:func:`stability`       poles of the closed loop linearised at the equilibrium nearest the final
                        state (python-control); none near it: inconclusive.

Every check gives pass, fail or inconclusive (:class:`CheckResult`), with its cause.
:func:`run_completed`   the run reached its horizon.

Thresholds come from ``thresholds.toml`` next to this module (one config, the names
``<check>.<quantity>``) and a system's own defaults, overridden by a scenario's
``[thresholds]`` and then by the command line.
"""
from __future__ import annotations

import math
import tomllib
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .cosim import RunResult
from .errors import ThresholdError

if typing.TYPE_CHECKING:
    from .controller import Controller
    from .scenario import ScenarioBase
    from .system import System

    #: ``linearizer(scenario, controller, x)``: the closed loop linearised at ``x`` (Runner.linearize)
    Linearizer = Callable[[ScenarioBase, Controller, np.ndarray], Any]

__all__ = ["CheckResult", "default_thresholds", "thresholds_for", "run_checks", "run_completed", "lyapunov",
           "converges", "bounded", "stays_above", "nullspace", "stability", "failed", "settle_time", "trapezoid",
           "damping_work", "energy_balance", "lyapunov_split", "missing_outputs"]

DEFAULTS_FILE = Path(__file__).with_name("thresholds.toml")


def default_thresholds(system: System | None = None) -> dict[str, float]:
    """The shared defaults of ``thresholds.toml``, plus those of ``system`` (a :class:`~harness.system.System`)."""
    th = {k: float(v) for k, v in tomllib.loads(DEFAULTS_FILE.read_text()).items()}
    if system is not None:
        th.update({k: float(v) for k, v in system.thresholds.items()})
    return th


def thresholds_for(scenario: ScenarioBase | None = None, overrides: dict[str, float] | None = None) -> dict[str, float]:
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

            where = f"{scenario.source}: " if src == "scenario" and scenario is not None and scenario.source else ""
            close = list(dict.fromkeys(c for u in unknown                # best match first
                                       for c in difflib.get_close_matches(u, list(known), n=3, cutoff=0.5)))
            raise ThresholdError(f"{where}unknown threshold(s) {', '.join(unknown)} ({src})"
                                 + (f"; closest: {', '.join(close)}" if close else "")
                                 + f"; known: {', '.join(sorted(known))}")
        # an override of another system's threshold (a study of several systems) is not this run's
        th.update({k: float(v) for k, v in extra.items() if k in th})
    return th


#: the three outcomes of a check: the evidence decides for or against, or it cannot decide
OUTCOMES = ("pass", "fail", "inconclusive")


@dataclass(frozen=True)
class CheckResult:
    """Verdict of one check on one run: pass, fail or inconclusive, with its cause in ``message``.

    ``inconclusive`` means the evidence at hand cannot decide (a run too short to see it
    settle, a linearisation point that is not an equilibrium, a ratio of two quantities below
    their resolution); ``passed`` is then False. ``metric`` and ``threshold`` are those of the
    criterion that decided (``criterion`` names it when the check has several).
    """

    name: str
    passed: bool
    metric: float                 #: the measured value the verdict is based on
    threshold: float
    where: float | None = None    #: time [s] of the worst value, when it has one
    message: str = ""
    details: dict = field(default_factory=dict)
    inconclusive: bool = False    #: the evidence cannot decide; ``message`` says why
    criterion: str = ""           #: which of the check's criteria ``metric`` and ``threshold`` belong to

    def __post_init__(self) -> None:
        if self.passed and self.inconclusive:
            raise ValueError(f"check {self.name!r}: a verdict cannot be both pass and inconclusive")

    @property
    def verdict(self) -> str:
        """``"pass"``, ``"fail"`` or ``"inconclusive"``."""
        return "inconclusive" if self.inconclusive else "pass" if self.passed else "fail"

    @property
    def fails(self) -> bool:
        """The check found a violation (neither a pass nor inconclusive)."""
        return not self.passed and not self.inconclusive

    def to_dict(self) -> dict:
        return {"name": self.name, "verdict": self.verdict, "metric": _num(self.metric),
                "threshold": _num(self.threshold), "where": _num(self.where), "message": self.message,
                "criterion": self.criterion,
                "details": {k: (_num(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v)
                            for k, v in self.details.items()}}


def outcome(checks: Iterable[CheckResult]) -> str:
    """The outcome of a run from its checks: ``"fail"`` when any fails, else ``"inconclusive"``
    when any is, else ``"pass"``."""
    verdicts = {c.verdict for c in checks}
    return "fail" if "fail" in verdicts else "inconclusive" if "inconclusive" in verdicts else "pass"


def _num(v: Any) -> Any:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else str(v)


def failed(name: str, r: RunResult) -> CheckResult:
    """The verdict of a check that cannot be computed because the run failed."""
    return CheckResult(name, False, float("nan"), float("nan"), message=f"run failed: {r.reason}")


def trapezoid(t: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Cumulative trapezoidal integral of samples ``f`` over ``t``, starting at 0
    (``scipy.integrate.cumulative_trapezoid`` along the first axis)."""
    from scipy.integrate import cumulative_trapezoid

    f = np.asarray(f, dtype=float)
    if len(f) == 0:
        return np.zeros(1)
    return cumulative_trapezoid(f, np.asarray(t, dtype=float), axis=0, initial=0.0)


def settle_time(t: np.ndarray, err: np.ndarray, frac: float) -> float:
    """Time after which ``err`` stays within ``frac`` of its initial value (inf: never)."""
    e0 = err[0] if err[0] > 0 else err.max()
    above = np.nonzero(err > frac * e0)[0]
    if above.size == 0:
        return 0.0
    if above[-1] == len(err) - 1:
        return float("inf")
    return float(t[above[-1] + 1])


def damping_work(r: RunResult, qd: np.ndarray, c0: float | np.ndarray, signal: str = "W_c") -> np.ndarray:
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


def _rise(V: np.ndarray) -> tuple[float, int, float]:
    """(L0, k, rise): the reference V(0) (or max |V| when V(0) ≤ 0), the sample of the largest
    rise V(t) − min_{s≤t} V(s), and that rise relative to L0."""
    L0 = float(V[0]) if V[0] > 0 else float(np.abs(V).max() or 1.0)
    rise = V - np.minimum.accumulate(V)
    k = int(np.argmax(rise))
    return L0, k, float(rise[k] / L0)


def _worst(resid: np.ndarray, scale: float) -> tuple[int, float]:
    """(j, |resid[j]| / scale) at the largest |residual|."""
    j = int(np.argmax(np.abs(resid)))
    return j, float(abs(resid[j]) / scale)


def _not_positive(t: np.ndarray, V: np.ndarray, sym: str) -> str:
    """Why ``V`` cannot be a Lyapunov function at the samples, or ``""``: a sample with V < 0
    (beyond round-off of its largest magnitude), or V(0) ≤ 0 although V changes over the run
    (a start away from V's minimum with V ≤ 0 there)."""
    scale = float(np.max(np.abs(V))) if len(V) else 0.0
    if scale == 0.0:
        return ""
    k = int(np.argmin(V))
    if V[k] < -1e-12 * scale:
        return f"{sym} is not positive definite: {sym} = {V[k]:.4g} J < 0 at t = {t[k]:.4g} s"
    if V[0] <= 0.0 and np.ptp(V) > 1e-12 * scale:
        return f"{sym} is not positive definite: {sym}(0) = {V[0]:.3g} J although the state is not at rest there"
    return ""


def _decide(name: str, crits: list[tuple[str, float, float, bool]], **kw: Any) -> CheckResult:
    """A check of several criteria ``(criterion, metric, threshold, ok)``: the first that fails
    decides and gives its own metric and threshold; when all hold, the first one."""
    bad = [c for c in crits if not c[3]]
    crit, metric, lim, _ = bad[0] if bad else crits[0]
    return CheckResult(name, not bad, float(metric), float(lim), criterion=crit, **kw)


def lyapunov(t: np.ndarray, V: np.ndarray, dissipated: np.ndarray, th: dict, *, label: str = "V",
             sym: str = "V", note: str = "", details: dict | None = None) -> CheckResult:
    """``V`` positive and non-increasing, and its identity V(t) − V(0) + D(t) = 0 as a residual.

    Parameters
    ----------
    t, V : arrays
        Sample times and the Lyapunov-like function at them.
    dissipated : array
        D(t), the energy the system declares dissipated since t = 0 (e.g. ∫q̇ᵀCq̇ dt).
    th : dict
        ``lyapunov.max_rise_rel`` (largest rise V(t) − min_{s≤t} V(s)) and
        ``lyapunov.identity_residual_rel``, both relative to V(0).

    Returns
    -------
    CheckResult
        Criteria, in the order they decide: ``rise``, ``positive`` (V ≥ 0, V(0) > 0 unless
        at rest), ``identity``.
    """
    L0, k, rise_rel = _rise(V)
    j, res_rel = _worst(V - V[0] + dissipated, L0)
    neg = _not_positive(t, V, sym)
    lim_id = th["lyapunov.identity_residual_rel"]
    lim_rise = th["lyapunov.max_rise_rel"]
    return _decide("lyapunov", [("rise", rise_rel, lim_rise, rise_rel <= lim_rise)]
                   + ([("positive", float(np.min(V)), 0.0, False)] if neg else [])
                   + [("identity", res_rel, lim_id, res_rel <= lim_id)],
                   where=float(t[k]),
                   message=(neg + "; " if neg else "")
                   + f"max rise of {label} {rise_rel:.3g} {sym}(0), identity residual {res_rel:.3g} {sym}(0)" + note,
                   details={f"{sym}0": L0, f"{sym}_end": float(V[-1]), **(details or {}),
                            f"{sym}_min": float(np.min(V)), "rise_rel": rise_rel,
                            "identity_residual_rel": res_rel, "identity_residual_where": float(t[j]),
                            "identity_threshold": lim_id})


def _scale(*terms: float | np.ndarray) -> float:
    """The largest magnitude among arrays (and numbers) ``terms``: what a balance is relative to."""
    return float(max((np.max(np.abs(np.asarray(x, dtype=float))) for x in terms), default=0.0))


def _variation(*terms: np.ndarray) -> float:
    """Σ of the total variations Σ|Δx| of the integrated terms of a balance: what its error grows
    with, since an integrator with relative tolerance ``tol`` keeps each step's error of each
    integral within about ``tol`` of that step's increment (plus the states' own)."""
    return float(sum(np.abs(np.diff(np.asarray(x, dtype=float))).sum() for x in terms if np.ndim(x) and len(x) > 1))


#: the integrator tolerance a balance is judged against when the scenario sets none (the plants' default)
DEFAULT_TOLERANCE = 1e-8


def balance_limit(th: dict, key: str, tolerance: float | None) -> float:
    """The largest residual a balance may have relative to its scale: ``th[key]`` (a factor)
    times the integrator's relative tolerance (the scenario's, else :data:`DEFAULT_TOLERANCE`)."""
    return float(th[key]) * float(tolerance or DEFAULT_TOLERANCE)


def energy_balance(t: np.ndarray, mechanical: np.ndarray, supplied: np.ndarray, dissipated: np.ndarray,
                   constraint_work: np.ndarray, th: dict, *, tolerance: float | None = None,
                   details: dict | None = None) -> CheckResult:
    """The plant's energy balance, for any input: E_m(t) − E_m(0) = W_in − W_d + W_con.

    A physics test of a plant FMU (ours or another tool's) from its own outputs: the
    mechanical energy E_m (kinetic plus potential) and the work integrals it integrates as
    states, so that nothing here depends on the communication step or the recording.

    Parameters
    ----------
    t : array
        Sample times.
    mechanical : array
        E_m(t), kinetic plus potential energy.
    supplied, dissipated, constraint_work : arrays
        ∫q̇ᵀu dt, ∫q̇ᵀC0q̇ dt and the work of the constraint forces (e.g. ∫λφ̇ dt), from t = 0.
    th : dict
        ``energy.balance_tol_factor``: the largest |residual| relative to the size of the
        terms, in units of the integrator's relative tolerance (:func:`balance_limit`).
    tolerance : float, optional
        The integrator's relative tolerance of the run (default :data:`DEFAULT_TOLERANCE`).

    Notes
    -----
    The size of the terms is the larger of their largest magnitude and the sum of their total
    variations (:func:`_variation`): a run where sampling pumps energy in and out has terms
    whose integration error grows with every swing, not with their final size.
    """
    dE = mechanical - mechanical[0]
    resid = dE - (supplied - dissipated + constraint_work)
    scale = max(_scale(dE, supplied, dissipated, constraint_work), _variation(dE, supplied, dissipated,
                                                                              constraint_work)) or 1.0
    j, rel = _worst(resid, scale)
    lim = balance_limit(th, "energy.balance_tol_factor", tolerance)
    return CheckResult("energy_balance", bool(rel <= lim), rel, lim, where=float(t[j]), criterion="balance",
                       message=f"ΔE_m = W_in − W_d + W_con to {rel:.3g} of the size of its terms ({scale:.3g} J; "
                               f"allowed {lim:.3g}); W_in {supplied[-1]:.4g} J, W_d {dissipated[-1]:.4g} J, "
                               f"W_con {constraint_work[-1]:.3g} J",
                       details={"residual_J": float(resid[j]), "scale_J": scale, "W_in_end": float(supplied[-1]),
                                "W_d_end": float(dissipated[-1]), "W_con_end": float(constraint_work[-1]),
                                **(details or {})})


def missing_outputs(r: RunResult, names: Iterable[str], check: str) -> CheckResult | None:
    """A failed ``check`` naming the outputs the plant FMU lacks, or None when it has them all."""
    lack = [n for n in names if n not in r.names]
    if not lack:
        return None
    return CheckResult(check, False, float("nan"), float("nan"),
                       message=f"the plant FMU has no output {', '.join(lack)}: its energy cannot be accounted for")


def lyapunov_split(t: np.ndarray, V: np.ndarray, dissipation: np.ndarray, sampling_work: np.ndarray,
                   constraint_work: np.ndarray, th: dict, *, model_work: np.ndarray | None = None,
                   tolerance: float | None = None, label: str = "V", sym: str = "V", note: str = "",
                   details: dict | None = None) -> CheckResult:
    """``V`` a Lyapunov function of the run: positive, non-increasing, its change split exactly
    into the flows that make it.

    V(t) − V(0) = −D(t) + S(t) + W_con(t) + G(t), with D the dissipation (∫q̇ᵀ(C + C0)q̇ dt),
    S = ∫q̇ᵀ(u_k − u(t)) dt the work of the held input against the continuous law (the effect
    of sampling), W_con the work of the constraint forces beyond the law's own (∫Δλφ̇ dt) and
    G the work of the law's model error (∫q̇ᵀ(ĝ − g) dt). Each term comes from the plant's
    work integrals and from functions of the state, not from a quadrature at the
    communication step, so the balance closes to the integrator's tolerance for any h.

    Parameters
    ----------
    t, V : arrays
        Sample times and the Lyapunov-like function at them.
    dissipation, sampling_work, constraint_work : arrays
        D(t), S(t), W_con(t) from t = 0.
    th : dict
        ``lyapunov.max_rise_rel``: the largest rise V(t) − min_{s≤t} V(s), relative to V(0);
        ``lyapunov.balance_tol_factor``: the largest |residual| of the split relative to the
        size of V(0) and the terms (:func:`energy_balance`'s scale), in units of the
        integrator's relative tolerance.
    model_work : array, optional
        G(t); zero when the law's model is the plant's.
    tolerance : float, optional
        The integrator's relative tolerance of the run.

    Returns
    -------
    CheckResult
        Criteria, in the order they decide: ``rise``, ``positive`` (V ≥ 0 at every sample,
        V(0) > 0 unless the run stays at rest), ``balance``; the metric and threshold are the
        deciding criterion's. ``details`` hold the balance residual, S and D at the end,
        ``S_over_D_end`` = S(T)/D(T) and ``S_over_D_max``, the largest S(t)/D(t) where D(t) is
        at least 1 % of D(T) (before that both are 0/0-like); both are NaN when D(T) ≤ 0.
    """
    G = np.zeros_like(V) if model_work is None else model_work
    L0, k, rise_rel = _rise(V)
    resid = (V - V[0]) - (-dissipation + sampling_work + constraint_work + G)
    scale = max(_scale(L0, dissipation, sampling_work, constraint_work, G),
                _variation(V, dissipation, sampling_work, constraint_work, G)) or 1.0
    j, bal = _worst(resid, scale)
    D_end, S_end = float(dissipation[-1]), float(sampling_work[-1])
    if D_end > 0:
        ratio_end = S_end / D_end
        grown = dissipation >= 0.01 * D_end
        ratio_max = float(np.max(sampling_work[grown] / dissipation[grown]))
        ratio_txt = f"S/D = {ratio_end:.3g}"
    else:
        ratio_end = ratio_max = float("nan")
        ratio_txt = "S/D undefined: D ≤ 0"
    lim_bal = balance_limit(th, "lyapunov.balance_tol_factor", tolerance)
    lim_rise = th["lyapunov.max_rise_rel"]
    neg = _not_positive(t, V, sym)
    crits = ([("rise", rise_rel, lim_rise, rise_rel <= lim_rise)]
             + ([("positive", float(np.min(V)), 0.0, False)] if neg else [])
             + [("balance", bal, lim_bal, bal <= lim_bal)])
    terms = (f"D = {D_end:.4g} J dissipated, S = {S_end:.3g} J sampling work, "
             f"W_con = {float(constraint_work[-1]):.3g} J"
             " constraint work" + (f", G = {float(G[-1]):.3g} J model-error work" if model_work is not None else ""))
    return _decide("lyapunov", crits, where=float(t[k]),
                   message=(neg + "; " if neg else "")
                   + f"max rise of {label} {rise_rel:.3g} {sym}(0); {sym}(T) − {sym}(0) = −D + S + W_con"
                   + (" + G" if model_work is not None else "") + f" with {terms} ({ratio_txt}), balance closed to "
                   f"{bal:.3g} (allowed {lim_bal:.3g})" + note,
                   details={f"{sym}0": L0, f"{sym}_end": float(V[-1]), f"{sym}_min": float(np.min(V)),
                            "rise_rel": rise_rel, **(details or {}),
                            "dissipation_end": D_end, "sampling_work_end": S_end,
                            "constraint_work_end": float(constraint_work[-1]), "model_work_end": float(G[-1]),
                            "S_over_D_end": ratio_end, "S_over_D_max": ratio_max,
                            "balance_rel": bal, "balance_where": float(t[j]), "balance_threshold": lim_bal})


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


def _log_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float]:
    """Least-squares line y ≈ a + b (x − x̄): (b, its standard error, the upper end of its
    one-sided 97.5 % bound, a)."""
    from scipy.stats import t as student

    xm = x - x.mean()
    A = np.column_stack([np.ones_like(x), xm])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ coef
    dof = len(x) - 2
    se = float(np.sqrt((res @ res) / dof / (xm @ xm)))
    return float(coef[1]), se, float(coef[1]) + float(student.ppf(0.975, dof)) * se, float(coef[0])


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
    up to its ``max_horizon``: :meth:`harness.study.Runner.run_checked`). With final values only,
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
           f"{sym} <= {lim:g} {unit} for {t_below * 1e3:.3g} ms (min {signal[k]:.4g} {unit} at t = {t[k]:.4g} s): "
           f"{what}")
    return CheckResult(name, ok, float(signal[k]), lim, where=float(t[k]), message=msg,
                       details={"time_below_s": t_below,
                                "first_below_s": float(t[np.argmax(below)]) if below.any() else None,
                                "samples": len(t)})


def nullspace(t: np.ndarray, q: np.ndarray, qd: np.ndarray, projector: Callable[[np.ndarray], np.ndarray],
              th: dict) -> CheckResult:
    """Null-space invariance (eq 32, Fig 8): the motion leaves the redundant direction almost untouched.

    With N = I − J⁺J(q) the null-space projector and L = ∫‖q̇‖dt the joint path length,
    two criteria, both invariant to the amplitude of the motion and to where the joints'
    zeros are (they read q̇ and N at the configuration, never q itself):

    ``share``  ∫‖N q̇‖dt / L ≤ ``nullspace.share_max``: how much of the path runs along the
               null space;
    ``drift``  ‖∫N q̇ dt‖ / L ≤ ``nullspace.drift_max``: the net displacement of the
               null-space coordinate, relative to the path.

    Fig 8's ‖q‖² and ‖Δq‖², Δq = N q, are reported as the paper draws them (they depend on the
    joint zero and are not judged). A run whose joints move less than ``nullspace.min_path``
    [rad] has nothing to measure the shares on: inconclusive.

    ``projector(q)`` returns the stack of null-space projectors at the samples, shape
    (len(t), n, n), from the Jacobian the system provides.
    """
    N = projector(q)
    vnull = np.einsum("nij,nj->ni", N, qd)
    vn = np.linalg.norm(vnull, axis=1)
    va = np.linalg.norm(qd, axis=1)
    trap = lambda f: trapezoid(t, f)[-1]
    path = float(trap(va))
    drift_vec = trap(vnull)
    dq = np.einsum("nij,nj->ni", N, q)
    nq, ndq = (q ** 2).sum(1), (dq ** 2).sum(1)
    details = {"path_rad": path, "norm_q2_range": float(np.ptp(nq)), "norm_dq2_range": float(np.ptp(ndq))}
    if not path > th["nullspace.min_path"]:
        return CheckResult("nullspace", False, path, th["nullspace.min_path"], inconclusive=True, criterion="path",
                           details=details,
                           message=f"inconclusive: the joints moved {path:.3g} rad in all (below "
                                   f"{th['nullspace.min_path']:g} rad): no motion to measure the null-space share on")
    share = float(trap(vn)) / path
    drift = float(np.linalg.norm(drift_vec)) / path
    lim_s, lim_d = th["nullspace.share_max"], th["nullspace.drift_max"]
    res = _decide("nullspace", [("share", share, lim_s, share <= lim_s), ("drift", drift, lim_d, drift <= lim_d)],
                  message="", details={**details, "share": share, "drift": drift, "drift_threshold": lim_d})
    msg = (f"null-space share of joint motion {share:.3g} (max {lim_s:g}), net null-space drift {drift:.3g} of the "
           f"path (max {lim_d:g}), path {path:.3g} rad")
    return replace(res, message=msg if res.passed else f"{res.criterion} fails: {msg}")


def canonical_poles(poles: np.ndarray, resolution: float) -> np.ndarray:
    """Poles in one order: by real part, then imaginary part, each rounded to ``resolution``
    (so that a conjugate pair, or two FMUs' nearly equal poles, always come out the same way)."""
    poles = np.asarray(poles, dtype=complex)
    key_re = np.round(poles.real / resolution)
    key_im = np.round(poles.imag / resolution)
    return poles[np.lexsort((key_im, key_re))]


def stability(r: RunResult, s: ScenarioBase, th: dict, linearizer: Linearizer | None,
              note: str = "") -> CheckResult:
    """Poles of the closed loop of scenario ``s`` linearised at the equilibrium the run converges
    to; zero modes (directions along an equilibrium manifold) allowed.

    The equilibrium is the point nearest the final state of ``r`` where the closed loop's
    vector field vanishes (on M1: φ = 0, x = x_d, q̇ = 0, λ = λ_d), found by Newton steps on the
    plant's own derivatives: x ← x − A_cl⁺ f(x), the pseudo-inverse giving the smallest step
    (along M1 nothing is corrected). When no equilibrium lies within
    ``stability.max_equilibrium_distance`` of the final state the poles mean nothing there:
    inconclusive. The distance is reported.

    ``linearizer(scenario, controller, x)`` returns a :class:`~harness.linearize.Linearization`
    (e.g. :meth:`harness.study.Runner.linearize`); an :class:`~harness.fmu.FMU` works too.
    A run that failed, or a linearisation that raises, fails the check with the reason.
    """
    if not r.ok:
        return failed("stability", r)
    if linearizer is None:
        return CheckResult("stability", False, float("nan"), th["stability.zero_mode_tol"],
                           message="no linearizer given: the poles cannot be computed")
    try:
        return _stability(r, s, th, linearizer, note)
    except Exception as exc:
        return CheckResult("stability", False, float("nan"), th["stability.zero_mode_tol"],
                           message=f"linearisation failed: {exc}")


def equilibrium(lin_at: Callable[[np.ndarray], Any], x0: np.ndarray, max_distance: float,
                iters: int = 10) -> tuple[Any, np.ndarray, float, float, float]:
    """Newton on the closed loop's vector field from ``x0``: ``(linearisation at x_eq, x_eq,
    ‖x_eq − x0‖, ‖f(x_eq)‖, ‖f(x0)‖)``, x_eq the iterate with the smallest ‖f‖.

    ``lin_at(x)`` linearises at x and gives ``f`` (ẋ there) with A, B, C, K. Each step is the
    least-squares step −A_cl⁺ f (nothing along the equilibrium set's own directions). ‖f‖ need
    not fall at every step (a stiff constraint stabilisation makes the first step's
    second-order error large), so the iteration runs until the step is at round-off of the
    state, ``iters`` steps, or an iterate more than ``max_distance`` from ``x0``.
    """
    x = np.asarray(x0, dtype=float).copy()
    lin = lin_at(x)
    f_start = float(np.linalg.norm(lin.f))
    best = (f_start, x, lin)
    for _ in range(iters):
        step = np.linalg.lstsq(lin.A_cl, -np.asarray(lin.f, dtype=float), rcond=1e-10)[0]
        x = x + step
        if float(np.linalg.norm(x - x0)) > max_distance:
            return best[2], x, float(np.linalg.norm(x - x0)), best[0], f_start
        lin = lin_at(x)
        fn = float(np.linalg.norm(lin.f))
        if fn < best[0]:
            best = (fn, x, lin)
        if float(np.linalg.norm(step)) <= 1e-10 * (1.0 + float(np.linalg.norm(x))):
            break
    fn, x, lin = best
    return lin, x, float(np.linalg.norm(x - x0)), fn, f_start


def _stability(r: RunResult, s: ScenarioBase, th: dict, linearizer: Linearizer, note: str) -> CheckResult:
    import control

    from .linearize import linearize

    x_end = np.array([r[n][-1] for n in s.state_names()])
    if callable(linearizer):
        lin_at = lambda x: linearizer(s, s.make_controller(), x)
    else:
        lin_at = lambda x: linearize(linearizer, s.make_controller(), x, s.start_values(), state_names=s.state_names())
    tol = th["stability.zero_mode_tol"]
    max_dist = th["stability.max_equilibrium_distance"]
    lin = lin_at(x_end)
    at: dict[str, Any] = {}
    dist = 0.0
    if getattr(lin, "f", None) is not None:      # a linearizer that gives f(x): linearise at the equilibrium
        lin, x_eq, dist, f_res, f_end = equilibrium(lin_at, x_end, max_dist)
        at = {"equilibrium": [float(v) for v in x_eq], "equilibrium_distance": dist,
              "equilibrium_residual": f_res, "final_state_residual": f_end}
        if dist > max_dist or not f_res <= max(1e-8, 1e-6 * f_end):
            return CheckResult("stability", False, dist, max_dist, where=float(r.t[-1]), inconclusive=True,
                               criterion="equilibrium", details=at,
                               message=f"inconclusive: no equilibrium of the closed loop within {max_dist:g} of the "
                                       f"final state (Newton reached |f| = {f_res:.3g} at {dist:.3g} from it, "
                                       f"|f| = {f_end:.3g} at the final state): its poles there would mean nothing"
                                       + note)
    sys_ = lin.state_space()
    res = 1e-9 * max(1.0, float(np.max(np.abs(np.linalg.eigvals(lin.A_cl)))))
    poles = canonical_poles(np.asarray(control.poles(sys_)), res)
    zeta = -poles.real / np.maximum(np.abs(poles), 1e-300)
    zeta = np.where(np.abs(poles) > 0, zeta, 1.0)
    zero = np.abs(poles.real) <= tol
    unstable = poles.real > tol
    k = int(np.argmax(poles.real))
    where_txt = (f" at the equilibrium {dist:.3g} from the final state" if dist > 0 else " at the final state")
    return CheckResult(
        "stability", not bool(unstable.any()), float(poles.real[k]), tol, where=float(r.t[-1]), criterion="poles",
        message=(f"{int(zero.sum())} zero mode(s), slowest decaying pole {np.sort(poles.real[~zero])[-1]:.4g} 1/s"
                 if not unstable.any() else f"{int(unstable.sum())} unstable pole(s), max Re = {poles.real[k]:.4g}")
        + where_txt + note,
        details={"poles": [[float(p.real), float(p.imag)] for p in poles],
                 "damping_ratios": [float(z) for z in zeta], "zero_modes": int(zero.sum()), **at})


def run_checks(r: RunResult, s: ScenarioBase, th: dict, linearizer: Linearizer | None = None) -> list[CheckResult]:
    """The checks of the scenario's system (:attr:`harness.system.System.checks`)."""
    from . import system as systems

    return systems.of(s).checks(r, s, th, linearizer)

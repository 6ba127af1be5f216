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
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field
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
    L0, k, rise_rel = _rise(V)
    j, res_rel = _worst(V - V[0] + dissipated, L0)
    ok = rise_rel <= th["lyapunov.max_rise_rel"] and res_rel <= th["lyapunov.identity_residual_rel"]
    return CheckResult("lyapunov", ok, rise_rel, th["lyapunov.max_rise_rel"], where=float(t[k]),
                       message=f"max rise of {label} {rise_rel:.3g} {sym}(0), identity residual {res_rel:.3g} {sym}(0)"
                               + note,
                       details={f"{sym}0": L0, f"{sym}_end": float(V[-1]), **(details or {}),
                                "identity_residual_rel": res_rel, "identity_residual_where": float(t[j]),
                                "identity_threshold": th["lyapunov.identity_residual_rel"]})


def _scale(*terms: float | np.ndarray) -> float:
    """The largest magnitude among arrays (and numbers) ``terms``: what a balance is relative to."""
    return float(max((np.max(np.abs(np.asarray(x, dtype=float))) for x in terms), default=0.0))


def energy_balance(t: np.ndarray, mechanical: np.ndarray, supplied: np.ndarray, dissipated: np.ndarray,
                   constraint_work: np.ndarray, th: dict, *, details: dict | None = None) -> CheckResult:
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
        ``energy.balance_rel``: the largest |residual| relative to the largest magnitude of
        any term of the balance (the integrator's tolerance sets it).
    """
    dE = mechanical - mechanical[0]
    resid = dE - (supplied - dissipated + constraint_work)
    scale = _scale(dE, supplied, dissipated, constraint_work) or 1.0
    j, rel = _worst(resid, scale)
    lim = th["energy.balance_rel"]
    return CheckResult("energy_balance", bool(rel <= lim), rel, lim, where=float(t[j]),
                       message=f"ΔE_m = W_in − W_d + W_con to {rel:.3g} of the largest term ({scale:.3g} J); "
                               f"W_in {supplied[-1]:.4g} J, W_d {dissipated[-1]:.4g} J, "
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
                   label: str = "V", sym: str = "V", note: str = "", details: dict | None = None) -> CheckResult:
    """``V`` non-increasing, and its change split exactly into the flows that make it.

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
        ``lyapunov.balance_rel``: the largest |residual| of the split, relative to the
        largest magnitude among V(0) and the terms.
    model_work : array, optional
        G(t); zero when the law's model is the plant's.

    Returns
    -------
    CheckResult
        ``metric`` is the relative rise; ``details`` hold the balance residual, S and D at
        the end, ``S_over_D_end`` = S(T)/D(T) and ``S_over_D_max``, the largest S(t)/D(t)
        where D(t) is at least 1 % of D(T) (before that both are 0/0-like).
    """
    G = np.zeros_like(V) if model_work is None else model_work
    L0, k, rise_rel = _rise(V)
    resid = (V - V[0]) - (-dissipation + sampling_work + constraint_work + G)
    scale = _scale(L0, dissipation, sampling_work, constraint_work, G) or 1.0
    j, bal = _worst(resid, scale)
    D_end, S_end = float(dissipation[-1]), float(sampling_work[-1])
    ratio_end = S_end / D_end if D_end > 0 else float("inf") if S_end > 0 else 0.0
    grown = dissipation >= 0.01 * D_end if D_end > 0 else np.zeros(len(t), bool)
    ratio_max = float(np.max(sampling_work[grown] / dissipation[grown])) if grown.any() else ratio_end
    ok = rise_rel <= th["lyapunov.max_rise_rel"] and bal <= th["lyapunov.balance_rel"]
    return CheckResult("lyapunov", bool(ok), rise_rel, th["lyapunov.max_rise_rel"], where=float(t[k]),
                       message=f"max rise of {label} {rise_rel:.3g} {sym}(0); {sym}(T) − {sym}(0) = "
                               f"−{D_end:.4g} J dissipated + {S_end:.3g} J sampling work"
                               f" + {float(constraint_work[-1]):.3g} J constraint work"
                               + (f" + {float(G[-1]):.3g} J model-error work" if model_work is not None else "")
                               + f" (S/D = {ratio_end:.3g}), balance closed to {bal:.3g}" + note,
                       details={f"{sym}0": L0, f"{sym}_end": float(V[-1]), **(details or {}),
                                "dissipation_end": D_end, "sampling_work_end": S_end,
                                "constraint_work_end": float(constraint_work[-1]), "model_work_end": float(G[-1]),
                                "S_over_D_end": _num(ratio_end), "S_over_D_max": _num(ratio_max),
                                "balance_rel": bal, "balance_where": float(t[j]),
                                "balance_threshold": th["lyapunov.balance_rel"]})


def converges(t: np.ndarray, finals: dict[str, float], check: str, th: dict, *,
              error: np.ndarray | None = None, details: dict | None = None) -> CheckResult:
    """Final values ``finals`` against the thresholds ``<check>.<name>``; the worst ratio decides.

    ``error``: a scalar error signal whose 2 % and 5 % settle times are reported.
    """
    ratios = {k: float(v) / th[f"{check}.{k}"] for k, v in finals.items()}
    worst = max(ratios, key=lambda k: ratios[k])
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
           f"{sym} <= {lim:g} {unit} for {t_below * 1e3:.3g} ms (min {signal[k]:.4g} {unit} at t = {t[k]:.4g} s): "
           f"{what}")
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


def stability(r: RunResult, s: ScenarioBase, th: dict, linearizer: Linearizer | None,
              note: str = "") -> CheckResult:
    """Poles of the closed loop of scenario ``s`` linearised at the final state of ``r``;
    zero modes (directions along an equilibrium manifold) allowed.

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


def _stability(r: RunResult, s: ScenarioBase, th: dict, linearizer: Linearizer, note: str) -> CheckResult:
    import control

    from .linearize import linearize

    x_end = np.array([r[n][-1] for n in s.state_names()])
    if callable(linearizer):
        lin = linearizer(s, s.make_controller(), x_end)
    else:
        lin = linearize(linearizer, s.make_controller(), x_end, s.start_values(), state_names=s.state_names())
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


def run_checks(r: RunResult, s: ScenarioBase, th: dict, linearizer: Linearizer | None = None) -> list[CheckResult]:
    """The checks of the scenario's system (:attr:`harness.system.System.checks`)."""
    from . import system as systems

    return systems.of(s).checks(r, s, th, linearizer)

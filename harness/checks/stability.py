"""Poles of the closed loop linearised at the nearest equilibrium (:func:`stability`).
"""
from __future__ import annotations

import typing
from typing import Any, Callable

import numpy as np

from harness.sim.cosim import RunResult
from harness.sim.linearize import linearize

if typing.TYPE_CHECKING:
    from harness.base.controller import Controller
    from harness.spec.scenario import ScenarioBase

    #: ``linearizer(scenario, controller, x)``: the closed loop linearised at ``x`` (Runner.linearize)
    Linearizer = Callable[[ScenarioBase, Controller, np.ndarray], Any]


from harness.checks.core import CheckResult, failed

__all__ = ["canonical_poles", "closed_loop_poles", "stability", "equilibrium"]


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

    ``linearizer(scenario, controller, x)`` returns a :class:`~harness.sim.linearize.Linearization`
    (e.g. :meth:`harness.studies.runner.Runner.linearize`); an :class:`~harness.fmi.fmu.FMU` works too.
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


def closed_loop_poles(lin: Any) -> np.ndarray:
    """The poles of the closed loop ``lin.A_cl`` as python-control gives them for
    ``lin.state_space()`` (``StateSpace.poles``: NumPy's eigenvalues of A, as complex), without
    importing python-control: with its plotting it takes 2 s to import, in every worker of a study."""
    A = np.array(lin.A_cl, dtype=float)
    return np.linalg.eigvals(A).astype(complex) if A.shape[0] else np.array([])


def _stability(r: RunResult, s: ScenarioBase, th: dict, linearizer: Linearizer, note: str) -> CheckResult:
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
    eig = closed_loop_poles(lin)
    res = 1e-9 * max(1.0, float(np.max(np.abs(eig))))
    poles = canonical_poles(eig, res)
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

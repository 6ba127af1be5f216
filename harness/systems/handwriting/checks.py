"""Checks of the handwriting robot (Sections 2, 4, 5): the generic checks with the paper's signals.

``lyapunov``      E of eq (8) non-increasing; the identity of eq (7), D = ∫q̇ᵀ(C1 + C0)q̇ dt.
``m1``            convergence to M1 (eq 10) at the end of the horizon, with settle times.
``constraint``    max |φ| over the run.
``contact``       λ stays positive (the pen can only push on the paper).
``nullspace``     share of joint motion in the null space of J = [J_x; J_φ] (eq 32, Fig 8).
``stability``     poles of the closed loop linearised at the final state (python-control).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ... import checks as C
from ...cosim import RunResult
from .controllers import QD, Q
from .scenario import Scenario

NAMES = ("run", "lyapunov", "m1", "constraint", "contact", "nullspace", "stability")


def joints(r: RunResult) -> tuple[np.ndarray, np.ndarray]:
    """q and qd of a handwriting run, shape (len(t), 4) each."""
    return r.stack(Q), r.stack(QD)


def energy(r: RunResult, s: Scenario) -> np.ndarray:
    """E = ½ q̇ᵀHq̇ + ½ Δxᵀ K Δx (eq 8)."""
    g = s.gains()
    return r["Ekin"] + 0.5 * g.k * ((r["x"] - g.x_d[0]) ** 2 + (r["y"] - g.x_d[1]) ** 2)


def lyapunov(r: RunResult, s: Scenario, th: dict) -> C.CheckResult:
    """E of eq (8) non-increasing; identity of eq (7): E(t) − E(0) + ∫q̇ᵀ(C0 + C1)q̇ dt = 0."""
    c0 = np.array([s.plant.get(f"C0_{i}", 0.0) for i in range(1, 5)])
    return C.lyapunov(r.t, energy(r, s), C.damping_work(r, joints(r)[1], c0), th, label="E", sym="E")


def m1(r: RunResult, s: Scenario, th: dict) -> C.CheckResult:
    """Convergence to M1 = {φ = 0, x = x_d, y = y_d, q̇ = 0} (eq 10), λ → λ_d."""
    g = s.gains()
    _, qd = joints(r)
    finals = {"x_err": abs(r["x"][-1] - g.x_d[0]), "y_err": abs(r["y"][-1] - g.x_d[1]),
              "phi": abs(r["z"][-1]), "phid": abs(r["phid"][-1]), "qd_norm": float(np.linalg.norm(qd[-1])),
              "lambda_err": abs(r["lambda"][-1] - g.lambda_d)}
    return C.converges(r.t, finals, "m1", th, error=np.hypot(r["x"] - g.x_d[0], r["y"] - g.x_d[1]))


def constraint(r: RunResult, s: Scenario, th: dict) -> C.CheckResult:
    return C.bounded(r.t, {"phi": r["z"]}, "constraint.max_phi", th)


def contact(r: RunResult, s: Scenario, th: dict) -> C.CheckResult:
    return C.stays_above(*r.every_step("lambda"), th["contact.min_lambda"], sym="lambda",
                         what="the pen would lift off the paper")


def nullspace(r: RunResult, s: Scenario, th: dict) -> C.CheckResult:
    """∫‖(I − J⁺J) q̇‖dt / ∫‖q̇‖dt and range(‖Δq‖²)/range(‖q‖²), J = [J_x; J_φ] (eq 32, Fig 8)."""
    q, qd = joints(r)
    return C.nullspace(r.t, q, qd, s.arm_model().nullspace_projector, th)


def linearisation_scenario(r: RunResult, s: Scenario) -> tuple[Scenario, str]:
    """The adaptive law is linearised with Θ̂ frozen at its final value."""
    if "theta_hat[1]" not in r.signal_names:
        return s, ""
    th_end = tuple(float(r[f"theta_hat[{i}]"][-1]) for i in (1, 2, 3))
    return replace(s, controller=replace(s.controller, theta_hat0=th_end)), " (Θ̂ frozen at its final value)"


def stability(r: RunResult, s: Scenario, th: dict, linearizer) -> C.CheckResult:
    s_lin, note = linearisation_scenario(r, s)
    return C.stability(r, s_lin, th, linearizer, note)


def check_names(s: Scenario) -> tuple[str, ...]:
    return NAMES


def run_checks(r: RunResult, s: Scenario, th: dict, linearizer=None) -> list[C.CheckResult]:
    """All checks of one run.

    A run that stopped early is still checked on the samples it recorded (so that, say, a
    rising E shows up in ``lyapunov``), and fails ``run`` and ``m1`` with its reason.
    """
    out = [C.run_completed(r, s.horizon)]
    names = ["lyapunov", "m1", "constraint", "contact", "nullspace"] + (["stability"] if linearizer is not None else [])
    if len(r.t) < 2:
        return out + [C.failed(n, r) for n in names]
    out += [lyapunov(r, s, th), m1(r, s, th) if r.ok else C.failed("m1", r), constraint(r, s, th),
            contact(r, s, th), nullspace(r, s, th)]
    if linearizer is not None:
        out.append(stability(r, s, th, linearizer))
    return out

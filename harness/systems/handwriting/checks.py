"""Checks of the handwriting robot (Sections 2, 4, 5): the generic checks with the paper's signals.

``energy_balance`` the plant's E_m = Ekin + Epot against its work integrals (any input).
``lyapunov``      E of eq (8) non-increasing; its change split exactly into dissipation,
                  sampling work, constraint work and model-error work (eq 7 under sample-and-hold).
``m1``            convergence to M1 (eq 10), with settle times (continued up to max_horizon).
``constraint``    max |φ| over the run.
``contact``       λ stays positive (the pen can only push on the paper).
``nullspace``     share of joint motion in the null space of J = [J_x; J_φ] (eq 32, Fig 8).
``stability``     poles of the closed loop linearised at the equilibrium nearest the final state.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from harness import checks as C
from harness.plugin import RunResult
from harness.systems.handwriting.controllers import QD, Q
from harness.systems.handwriting.scenario import Scenario

__all__ = ["CHECKS", "NAMES", "joints", "energy", "WORK", "energy_balance", "continuous_law_work", "lyapunov",
           "m1", "constraint", "contact", "nullspace", "linearisation_scenario", "stability"]


def joints(r: RunResult) -> tuple[np.ndarray, np.ndarray]:
    """q and qd of a handwriting run, shape (len(t), 4) each."""
    return r.stack(Q), r.stack(QD)


def energy(r: RunResult, s: Scenario) -> np.ndarray:
    """E = ½ q̇ᵀHq̇ + ½ Δxᵀ K Δx (eq 8)."""
    g = s.gains()
    return r["Ekin"] + 0.5 * g.k * ((r["x"] - g.x_d[0]) ** 2 + (r["y"] - g.x_d[1]) ** 2)


WORK = ("W_in", "W_damp", "W_lambda") + tuple(f"qd2int[{i}]" for i in range(1, 5))
_ENERGY = "its energy cannot be accounted for"


def energy_balance(r: RunResult, s: Scenario, th: dict) -> C.CheckResult:
    """Ekin + Epot − (its value at t = 0) = W_in − W_damp + W_lambda (the plant, for any input)."""
    return C.energy_balance(r.t, r["Ekin"] + r["Epot"], r["W_in"], r["W_damp"], r["W_lambda"], th,
                            tolerance=s.tolerance)


def _pitch_cosines(q: np.ndarray) -> np.ndarray:
    """cos p2, cos p3, cos p4 of the absolute pitch angles: P̂(q) = g0 Θ̂ᵀ(cos p) + const."""
    return np.cos(np.cumsum(q[:, 1:], axis=1))


def continuous_law_work(r: RunResult, s: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray | float]:
    """W_u(t) = ∫q̇ᵀu_c dt of eq (5)/(36) along the recorded motion, its gravity part ∫q̇ᵀĝ dt
    and its damping part c Σ∫q̇ᵢ²dt (the law's dissipation).

    u_c = ĝ(q) − c q̇ − J_xᵀk Δx − J_φᵀλ_d is the law evaluated on the continuous state
    (between samples, not held). Each term of q̇ᵀu_c is a time derivative or a plant
    integral: q̇ᵀĝ = d/dt P̂(q) with P̂ = g0 Θ̂ᵀcos p, c q̇ᵀq̇ = c d/dt Σ∫q̇ᵢ²dt,
    q̇ᵀJ_xᵀkΔx = d/dt ½k|Δx|², q̇ᵀJ_φᵀλ_d = λ_d dφ/dt, so W_u is exact from the samples
    (with the controller's lengths equal to the plant's, as in every shipped study). The
    adaptive law's Θ̂ changes between samples: its gravity work is Σ ½(Θ̂ᵢ + Θ̂ᵢ₊₁)ᵀΔP̂ᵢ, exact
    to second order in the recorded step.
    """
    g, model = s.gains(), s.arm_model()
    q = r.stack(Q)
    cp = _pitch_cosines(q)
    if s.controller.fault == "drop_gravity":
        Wg = np.zeros(len(r.t))
    elif "theta_hat[1]" in r.signal_names:
        th_hat = r.stack(("theta_hat[1]", "theta_hat[2]", "theta_hat[3]"))
        inc = 0.5 * ((th_hat[1:] + th_hat[:-1]) * np.diff(cp, axis=0)).sum(1) * model.g0
        Wg = np.concatenate([[0.0], np.cumsum(inc)])
    else:
        Wg = model.g0 * (cp - cp[0]) @ model.theta
    c = -g.c if s.controller.fault == "flip_damping" else g.c
    Dc = c * sum(r[f"qd2int[{i}]"] for i in range(1, 5))
    VK = 0.5 * g.k * ((r["x"] - g.x_d[0]) ** 2 + (r["y"] - g.x_d[1]) ** 2)
    return Wg - Dc - (VK - VK[0]) - g.lambda_d * (r["z"] - r["z"][0]), Wg, Dc


def lyapunov(r: RunResult, s: Scenario, th: dict) -> C.CheckResult:
    """E of eq (8) non-increasing, and E(t) − E(0) = −D + S + W_con + G exactly (eq 7 sampled).

    D = c Σ∫q̇ᵢ²dt + ∫q̇ᵀC0q̇ dt, S = W_in − W_u (:func:`continuous_law_work`), the work of
    the held input against the continuous law; W_con = ∫(λ − λ_d)φ̇ dt; G = ∫q̇ᵀ(ĝ − g) dt.
    """
    g = s.gains()
    Wu, Wg, Dc = continuous_law_work(r, s)
    D = Dc + r["W_damp"]
    W_con = r["W_lambda"] - g.lambda_d * (r["z"] - r["z"][0])
    G = Wg - (r["Epot"] - r["Epot"][0])
    return C.lyapunov_split(r.t, energy(r, s), D, r["W_in"] - Wu, W_con, th, model_work=G, tolerance=s.tolerance,
                            label="E", sym="E")


def m1(r: RunResult, s: Scenario, th: dict) -> C.CheckResult:
    """Convergence to M1 = {φ = 0, x = x_d, y = y_d, q̇ = 0} (eq 10), λ → λ_d, judged on the
    residuals' time series (settle time; a run not settled yet: its tail's decay)."""
    g = s.gains()
    _, qd = joints(r)
    finals = {"x_err": r["x"] - g.x_d[0], "y_err": r["y"] - g.x_d[1], "phi": r["z"], "phid": r["phid"],
              "qd_norm": np.linalg.norm(qd, axis=1), "lambda_err": r["lambda"] - g.lambda_d}
    return C.converges(r.t, finals, "m1", th, error=np.hypot(r["x"] - g.x_d[0], r["y"] - g.x_d[1]))


def constraint(r: RunResult, s: Scenario, th: dict) -> C.CheckResult:
    return C.bounded(r.t, {"phi": r["z"]}, "constraint.max_phi", th)


def contact(r: RunResult, s: Scenario, th: dict) -> C.CheckResult:
    return C.stays_above(*r.every_step("lambda"), th["contact.min_lambda"], sym="lambda",
                         what="the pen would lift off the paper")


def nullspace(r: RunResult, s: Scenario, th: dict) -> C.CheckResult:
    """The share and the net drift of the joint path in the null space of J = [J_x; J_φ] (eq 32, Fig 8)."""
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


#: the checks of a handwriting run, in report order (after ``run``)
CHECKS = (
    C.Check("energy_balance", energy_balance, signals=("Ekin", "Epot") + WORK[:3], missing=_ENERGY),
    C.Check("lyapunov", lyapunov, signals=("Ekin", "Epot") + WORK, missing=_ENERGY),
    C.Check("m1", m1, needs_complete=True),
    C.Check("constraint", constraint),
    C.Check("contact", contact),
    C.Check("nullspace", nullspace),
    C.Check("stability", stability, linearised=True),
)
NAMES = C.names_of(CHECKS, None)

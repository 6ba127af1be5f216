"""Checks of the finger and the pivoted object (Section 3): the generic checks with its signals.

``energy_balance`` the plant's kinetic energy against its work integrals (any input).
``lyapunov``      V of eq (27) (eq 24) or V0 of eq (30) (eq 29) non-increasing, its change split
                  exactly into dissipation, sampling work and constraint work.
``posture``       eq (24): θ → θ_d, Y → 0, f → f_d, at rest, at the end of the horizon.
``rest``          eq (29): finger and object at rest at the end of the horizon.
``constraint``    max |Q|, |R| over the run.
``rolling``       the contact-point velocities of finger and object agree (no slip),
                  computed from the kinematics, independently of R.
``contact``       f stays positive (the finger only pushes); time and depth of lift-off.
``friction``      the friction coefficient the rolling contact needs, max |λ| / f.
``stability``     poles of the loop linearised at the equilibrium nearest the final state.

There is no null-space check: on Q = R = 0 the configuration is 2-dimensional and the task
coordinates (θ, Y) leave no redundant direction.
"""
from __future__ import annotations

import numpy as np

from harness import checks as C
from harness.plugin import RunResult
from harness.systems.finger.controllers import QD3
from harness.systems.finger.scenario import FingerScenario

__all__ = ["CHECKS", "NAMES", "finger_V", "WORK", "energy_balance", "lyapunov", "posture", "rest", "constraint",
           "slip_velocities", "rolling", "contact", "friction"]


def finger_V(r: RunResult, s: FingerScenario) -> np.ndarray:
    """V = ½{q̇ᵀHq̇ + Iθ̇² + βlΔθ² + (f_d/r)Y²} (eq 27); with β = 0 it is V0 of eq (30)."""
    g, pm = s.gains(), s.plant_model()
    return (r["Ekin"] + 0.5 * g.beta * pm.l_obj * (r["theta"] - g.theta_d) ** 2
            + 0.5 * g.f_d / pm.r * r["Y"] ** 2)


WORK = ("W_in", "W_damp", "W_f", "W_lambda") + tuple(f"qd2int[{i}]" for i in (1, 2, 3))
_ENERGY = "its energy cannot be accounted for"


def energy_balance(r: RunResult, s: FingerScenario, th: dict) -> C.CheckResult:
    """Ekin − Ekin(0) = W_in − W_damp + W_f + W_lambda (no gravity acts on finger or object; the plant, any input)."""
    return C.energy_balance(r.t, r["Ekin"], r["W_in"], r["W_damp"], r["W_f"] + r["W_lambda"], th,
                            tolerance=s.tolerance)


def _split_terms(r: RunResult, s: FingerScenario):
    """The exact and the constraint-violation parts of q̇ᵀu_c for eq (24).

    With Q̇ = Q_q q̇ + Y θ̇, Ṙ = R_q q̇ + (r − Dn) θ̇, Σq̇ = θ̇ + (Ẏ − Ṙ)/r and r − Dn = −l − Q,
    q̇ᵀu_c = −c q̇ᵀq̇ − f_d Q̇ − d/dt[½(f_d/r)Y² + ½βlΔθ²] + ((f_d/r)Y − βΔθ) Ṙ − βQΔθθ̇.
    The last two terms vanish on Q = R = 0 (they are products with the constraints' residuals,
    ~1e-10 here) and are integrated by the trapezoid over the recorded samples; the others are
    exact. Returns (exact part of W_u, the residual-product integral, the law's dissipation
    c Σ∫q̇ᵢ²dt).
    """
    g, pm = s.gains(), s.plant_model()
    c = -g.c if s.controller.fault == "flip_damping" else g.c
    Dc = c * sum(r[f"qd2int[{i}]"] for i in (1, 2, 3))
    dth = r["theta"] - g.theta_d
    pot = 0.5 * g.f_d / pm.r * r["Y"] ** 2 + 0.5 * g.beta * pm.l_obj * dth ** 2
    exact = -Dc - g.f_d * (r["Q"] - r["Q"][0]) - (pot - pot[0])
    small = C.trapezoid(r.t, (g.f_d / pm.r * r["Y"] - g.beta * dth) * r["Rd"] - g.beta * r["Q"] * dth * r["thetad"])
    return exact, small, Dc


def lyapunov(r: RunResult, s: FingerScenario, th: dict) -> C.CheckResult:
    """V (eq 27) or V0 (eq 30) non-increasing, and V(t) − V(0) = −D + S + W_con exactly.

    D = c Σ∫q̇ᵢ²dt + ∫q̇ᵀC0q̇ dt; S = W_in − ∫q̇ᵀu_c dt, the held input's work against the
    continuous law of eq (24); W_con = ∫(f − f_d)Q̇ dt + ∫λṘ dt + the terms of q̇ᵀu_c that are
    products with the constraint residuals (:func:`_split_terms`).
    """
    name = "V0 (eq 30)" if s.gains().beta == 0 else "V (eq 27)"
    note = ("; V0 is not positive definite on M4 (no term in theta), so it shows the object stops, not where"
            if s.gains().beta == 0 else "")
    exact, small, Dc = _split_terms(r, s)
    D = Dc + r["W_damp"]
    W_con = r["W_f"] - s.gains().f_d * (r["Q"] - r["Q"][0]) + r["W_lambda"] + small
    return C.lyapunov_split(r.t, finger_V(r, s), D, r["W_in"] - (exact + small), W_con, th, tolerance=s.tolerance,
                            label=name, sym="V", note=note, details={"function": name})


def posture(r: RunResult, s: FingerScenario, th: dict) -> C.CheckResult:
    """Eq (24): θ → θ_d, Y → 0, f → f_d and rest at the end of the horizon (LaSalle on M4)."""
    g = s.gains()
    qd = r.stack(QD3)
    finals = {"theta_err": r["theta"] - g.theta_d, "Y": r["Y"], "f_err": r["f"] - g.f_d,
              "qd_norm": np.linalg.norm(qd, axis=1), "thetad": r["thetad"]}
    return C.converges(r.t, finals, "posture", th, error=np.abs(r["theta"] - g.theta_d),
                       details={"theta_end": float(r["theta"][-1])})


def rest(r: RunResult, s: FingerScenario, th: dict) -> C.CheckResult:
    """Eq (29): the finger and the object come to rest (wherever θ ends)."""
    qd = r.stack(QD3)
    return C.converges(r.t, {"qd_norm": np.linalg.norm(qd, axis=1), "thetad": r["thetad"]}, "rest", th,
                       details={"theta_end": float(r["theta"][-1]), "Y_end": float(r["Y"][-1])})


def constraint(r: RunResult, s: FingerScenario, th: dict) -> C.CheckResult:
    return C.bounded(r.t, {"Q": r["Q"], "R": r["R"]}, "constraint.max_QR", th)


def slip_velocities(r: RunResult, s: FingerScenario) -> tuple[np.ndarray, np.ndarray]:
    """Relative velocity of the finger's and the object's material points at the contact,
    tangential and normal, from q, q̇, θ, θ̇ and Ȯ0 (not from R)."""
    pm = s.plant_model()
    q, qd = r.stack(("q[1]", "q[2]", "q[3]")), r.stack(QD3)
    th_, thd, xd, yd = r["theta"], r["thetad"], r["x0d"], r["y0d"]
    out = np.array([pm.slip(q[i], qd[i], th_[i], thd[i], (xd[i], yd[i])) for i in range(len(r.t))])
    return out[:, 0], out[:, 1]


def rolling(r: RunResult, s: FingerScenario, th: dict) -> C.CheckResult:
    """Rolling without slipping: the tangential relative velocity at the contact stays ~0."""
    vt, vn = slip_velocities(r, s)
    k = int(np.argmax(np.abs(vt)))
    lim = th["rolling.max_slip_speed"]
    dist = float(C.trapezoid(r.t, np.abs(vt))[-1])
    return C.CheckResult("rolling", bool(abs(vt[k]) <= lim), float(abs(vt[k])), lim, where=float(r.t[k]),
                         message=f"max slip speed {abs(vt[k]):.3g} m/s, slip distance {dist:.3g} m, "
                                 f"max normal relative speed {np.abs(vn).max():.3g} m/s",
                         details={"slip_distance_m": dist, "max_normal_speed": float(np.abs(vn).max())})


def contact(r: RunResult, s: FingerScenario, th: dict) -> C.CheckResult:
    return C.stays_above(*r.every_step("f"), th["contact.min_f"], sym="f", what="the finger would lift off the object")


def friction(r: RunResult, s: FingerScenario, th: dict) -> C.CheckResult:
    """The friction coefficient the rolling contact needs, max |λ| / f (where f > 0)."""
    f, lam = r["f"], r["lambda"]
    pos = f > 0
    if not pos.any():
        return C.CheckResult("friction", False, float("inf"), th["friction.mu_max"], message="f is never positive")
    mu = np.where(pos, np.abs(lam) / np.where(pos, f, 1.0), 0.0)
    k = int(np.argmax(mu))
    lim = th["friction.mu_max"]
    return C.CheckResult("friction", bool(mu[k] <= lim), float(mu[k]), lim, where=float(r.t[k]),
                         message=f"rolling needs a friction coefficient of at least {mu[k]:.3g} (max |lambda|/f at "
                                 f"t = {r.t[k]:.4g} s); final |lambda|/f = {mu[-1]:.3g}",
                         details={"mu_end": float(mu[-1])})


def _stops(s: FingerScenario) -> bool:
    """Eq (29), the stopping control (β = 0): judged at rest, not at a posture."""
    return s.gains().beta == 0


#: the checks of a finger run, in report order (after ``run``); eq (24) gets ``posture``, eq (29) ``rest``
CHECKS = (
    C.Check("energy_balance", energy_balance, signals=("Ekin",) + WORK[:4], missing=_ENERGY),
    C.Check("lyapunov", lyapunov, signals=("Ekin",) + WORK, missing=_ENERGY),
    C.Check("posture", posture, when=lambda s: not _stops(s), needs_complete=True),
    C.Check("rest", rest, when=_stops, needs_complete=True),
    C.Check("constraint", constraint),
    C.Check("rolling", rolling),
    C.Check("contact", contact),
    C.Check("friction", friction),
    C.Check("stability", C.stability, linearised=True),
)
NAMES = ("run",) + tuple(c.name for c in CHECKS)     #: every name, for eq (24) and eq (29)

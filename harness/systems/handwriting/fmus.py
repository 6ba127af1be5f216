"""The handwriting robot's laws as controller FMUs: eq (5) and eqs (36)-(37).

The FMUs' C code comes from the same functions the Python laws call
(:func:`~.kinematics.eq5_scalar`, :func:`~.kinematics.adaptive_rate_scalar`), evaluated on
CasADi symbols (see :mod:`harness.toolchain.ctlfmu`).
"""
from __future__ import annotations

import numpy as np

from harness.plugin import ControllerFMU, CrossCheckCase, Parameter, Signal, constant_inputs
from harness.reference import handwriting as hw
from harness.systems.handwriting.controllers import QD, AdaptiveController, Eq5Controller, HandwritingGains, Q, U
from harness.systems.handwriting.kinematics import ArmModel, adaptive_rate_scalar, eq5_scalar

_D = ArmModel()
_G = HandwritingGains()

_X0 = hw.tip(hw.Q0)      # the pen at the initial posture: the inputs' start values are the plant's there
INPUTS = tuple(Signal(n, "rad", f"measured joint angle {n}", float(v)) for n, v in zip(Q, hw.Q0)) + \
    tuple(Signal(n, "rad/s", f"measured joint rate {n}") for n in QD) + \
    (Signal("x", "m", "measured pen position x", float(_X0[0])),
     Signal("y", "m", "measured pen position y", float(_X0[1])))
OUTPUTS = tuple(Signal(n, "N.m", f"joint torque {n}") for n in U)
W_C = Signal("W_c", "J", "∫ q̇ᵀ C1 q̇ dt, energy the damping feedback took out (trapezoid per step)")
THETA_HAT = tuple(Signal(f"theta_hat[{i}]", "kg.m", f"estimate Θ̂_{i} of eq (37)") for i in (1, 2, 3))

EQ5_PARAMETERS = (
    Parameter("k", _G.k, "N/m", "stiffness K = k I2 of eq (5)"),
    Parameter("c", _G.c, "N.m.s/rad", "damping C1 = c I4 of eq (5)"),
    Parameter("lambda_d", _G.lambda_d, "N", "desired pressing force λ_d"),
    Parameter("x_d[1]", _G.x_d[0], "m", "target pen position x_d"),
    Parameter("x_d[2]", _G.x_d[1], "m", "target pen position y_d"),
    *(Parameter(f"l[{i + 1}]", v, "m", f"nominal length of link {i + 1}") for i, v in enumerate(_D.l)),
    *(Parameter(f"m[{i + 1}]", v, "kg", f"nominal mass of link {i + 1}") for i, v in enumerate(_D.m)),
    Parameter("g0", _D.g0, "m/s2", "gravity of the nominal model"),
)
ADAPTIVE_PARAMETERS = EQ5_PARAMETERS + (
    Parameter("gamma", _G.gamma, "", "adaptation gain: Γ = γ I3 of eq (37)"),
    Parameter("alpha", _G.alpha, "", "α of eq (37) (Table 2: 1/c)"),
    *(Parameter(f"theta_hat0[{i + 1}]", v, "kg.m", f"Θ̂_{i + 1}(0)") for i, v in enumerate(_D.theta)),
)


__all__ = ["INPUTS", "OUTPUTS", "W_C", "THETA_HAT", "EQ5_PARAMETERS", "ADAPTIVE_PARAMETERS", "EQ5", "ADAPTIVE",
           "CONTROLLER_FMUS", "crosscheck_case"]


def _model(p) -> ArmModel:
    return ArmModel(l=tuple(p[f"l[{i}]"] for i in (1, 2, 3, 4)), m=tuple(p[f"m[{i}]"] for i in (1, 2, 3, 4)),
                    g0=p["g0"])


def _parts(y, p):
    return [y[n] for n in Q], [y[n] for n in QD], [y["x"], y["y"]], (p["x_d[1]"], p["x_d[2]"])


def _eq5_law(y, p, I, mt):
    model = _model(p)
    q, qd, pos, x_d = _parts(y, p)
    u = eq5_scalar(model, q, qd, pos, p["k"], p["c"], p["lambda_d"], x_d, model.theta_tuple(), mt)   # eq (5)
    return u, [p["c"] * sum(v * v for v in qd)], [0.0]


def _adaptive_law(y, p, I, mt):
    model = _model(p)
    q, qd, pos, x_d = _parts(y, p)
    theta_hat = [I[s.name] for s in THETA_HAT]
    u = eq5_scalar(model, q, qd, pos, p["k"], p["c"], p["lambda_d"], x_d, theta_hat, mt)            # eq (36)
    rate = adaptive_rate_scalar(model, q, qd, pos, p["k"], x_d, p["alpha"], p["gamma"], mt)         # eq (37)
    return u, [p["c"] * sum(v * v for v in qd)] + list(rate), [0.0] + [p[f"theta_hat0[{i}]"] for i in (1, 2, 3)]


def _gains(p) -> HandwritingGains:
    return HandwritingGains(k=p["k"], c=p["c"], lambda_d=p["lambda_d"], x_d=(p["x_d[1]"], p["x_d[2]"]),
                            gamma=p.get("gamma", _G.gamma), alpha=p.get("alpha", _G.alpha),
                            theta_hat0=tuple(p[f"theta_hat0[{i}]"] for i in (1, 2, 3)) if "theta_hat0[1]" in p
                            else None)


def _parameters_of(s) -> dict:
    g, model = s.gains(), s.arm_model()
    out = {"k": g.k, "c": g.c, "lambda_d": g.lambda_d, "x_d[1]": g.x_d[0], "x_d[2]": g.x_d[1], "g0": model.g0}
    out.update({f"l[{i + 1}]": v for i, v in enumerate(model.l)})
    out.update({f"m[{i + 1}]": v for i, v in enumerate(model.m)})
    if s.controller.law == "adaptive":
        out.update({"gamma": g.gamma, "alpha": g.alpha})
        out.update({f"theta_hat0[{i + 1}]": v for i, v in enumerate(g.theta_hat0)})
    return out


EQ5 = ControllerFMU(
    name="HandwritingEq5",
    description="Eq (5) of Arimoto, Hashiguchi & Bae: u = g(q) - C1 qd - Jx^T K (x - x_d) - Jphi^T lambda_d",
    inputs=INPUTS, outputs=OUTPUTS, integrals=(W_C,), parameters=EQ5_PARAMETERS, law=_eq5_law,
    python=lambda p: Eq5Controller(gains=_gains(p), model=_model(p)),
    parameters_of=_parameters_of,
    implements=lambda s: s.controller.law == "eq5" and s.controller.fault == "none")

ADAPTIVE = ControllerFMU(
    name="HandwritingAdaptive",
    description="Eqs (36)-(37): u = Z(q) theta_hat - C qd - Jx^T K dx - Jphi^T lambda_d with the update law "
                "(37), theta_hat integrated by the trapezoidal rule per communication step",
    inputs=INPUTS, outputs=OUTPUTS, integrals=(W_C,) + THETA_HAT, parameters=ADAPTIVE_PARAMETERS,
    law=_adaptive_law,
    python=lambda p: AdaptiveController(gains=_gains(p), model=_model(p)),
    parameters_of=_parameters_of,
    implements=lambda s: s.controller.law == "adaptive" and s.controller.fault == "none")

CONTROLLER_FMUS = (EQ5, ADAPTIVE)


def crosscheck_case():
    """Driven open-loop run for the FMI cross-check folders: gravity hold of the start posture
    plus a constant push, 0.3 s; the reference from the independent numpy model."""

    u = hw.gravity(hw.Q0) + np.array([1e-3, -2e-3, 1e-3, 5e-4])
    t = np.linspace(0.0, 0.3, 301)
    ref = hw.simulate(t, u_of=lambda t, q, qd: u, rtol=1e-11, atol=1e-13)
    xy = np.array([hw.tip(q)[:2] for q in ref.q])
    table = {"time": t, **{n: ref.q[:, i] for i, n in enumerate(Q)}, **{n: ref.qd[:, i] for i, n in enumerate(QD)},
             "x": xy[:, 0], "y": xy[:, 1]}
    return CrossCheckCase(model="HandwritingRobot",
                          description="The 4-joint arm from the CONVENTIONS posture at rest, driven by constant joint "
                                      "torques u = g(q0) + (1, -2, 1, 0.5) mN m for 0.3 s; the pen stays on the paper "
                                      "(phi = 0 by Baumgarte).",
                          inputs=constant_inputs(U, u, 0.0, 0.3),
                          reference=table, start_time=0.0, stop_time=0.3, step=1e-3, rel_tol=1e-10)

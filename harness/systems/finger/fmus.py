"""The finger's laws as controller FMUs: eq (24) and the stopping control of eq (29).

Generated from :func:`~.controllers.eq24_scalar`, the function the Python law calls, on
CasADi symbols (see :mod:`harness.toolchain.ctlfmu`).
"""
from __future__ import annotations

import numpy as np

from harness.plugin import ControllerFMU, CrossCheckCase, Parameter, Signal, constant_inputs
from harness.reference import finger as fr
from harness.systems.finger.controllers import (
    Q3,
    QD3,
    U3,
    Eq24Controller,
    FingerGains,
    FingerModel,
    eq24_scalar,
)

_D = FingerModel()
_G = FingerGains()

_Y0 = float(fr.constraints(np.r_[fr.Q0, 0.0])[1])   # the contact at the initial posture (θ = 0)
INPUTS = tuple(Signal(n, "rad", f"measured joint angle {n}", float(v)) for n, v in zip(Q3, fr.Q0)) + \
    tuple(Signal(n, "rad/s", f"measured joint rate {n}") for n in QD3) + \
    (Signal("theta", "rad", "measured object angle θ (the vision sensor)"),
     Signal("Y", "m", "measured contact position Y on the object (eq 17)", _Y0))
OUTPUTS = tuple(Signal(n, "N.m", f"joint torque {n}") for n in U3)
W_C = Signal("W_c", "J", "∫ q̇ᵀ C q̇ dt, energy the damping feedback took out (trapezoid per step)")

EQ29_PARAMETERS = (
    Parameter("c", _G.c, "N.m.s/rad", "damping C = c I3"),
    Parameter("f_d", _G.f_d, "N", "desired pushing force f_d"),
    *(Parameter(f"l[{i + 1}]", v, "m", f"nominal length of finger link {i + 1}") for i, v in enumerate(_D.l)),
    Parameter("r", _D.r, "m", "nominal radius of the hemispherical tip"),
)
EQ24_PARAMETERS = EQ29_PARAMETERS + (
    Parameter("beta", _G.beta, "N/rad", "angle gain β of eq (24)"),
    Parameter("theta_d", _G.theta_d, "rad", "desired object angle θ_d"),
)


__all__ = ["INPUTS", "OUTPUTS", "W_C", "EQ29_PARAMETERS", "EQ24_PARAMETERS", "EQ24", "EQ29", "CONTROLLER_FMUS",
           "crosscheck_case"]


def _model(p) -> FingerModel:
    return FingerModel(l=(p["l[1]"], p["l[2]"], p["l[3]"]), r=p["r"])


def _law(y, p, I, mt, beta=None, theta_d=None):
    v = [y[s.name] for s in INPUTS]
    b = p["beta"] if beta is None else beta
    td = p["theta_d"] if theta_d is None else theta_d
    u = eq24_scalar(_model(p), v, p["c"], p["f_d"], b, td, mt)                      # eq (24) / (29)
    return u, [p["c"] * sum(x * x for x in v[3:6])], [0.0]


def _python(p, law):
    beta = p["beta"] if law == "eq24" else 0.0
    return Eq24Controller(gains=FingerGains(c=p["c"], f_d=p["f_d"], beta=beta, theta_d=p.get("theta_d", _G.theta_d)),
                          model=_model(p))


def _parameters_of(s) -> dict:
    g, m = s.gains(), s.controller_model()
    out = {"c": g.c, "f_d": g.f_d, "r": m.r, **{f"l[{i + 1}]": v for i, v in enumerate(m.l)}}
    if s.controller.law == "eq24":
        out.update({"beta": g.beta, "theta_d": g.theta_d})
    return out


EQ24 = ControllerFMU(
    name="FingerEq24",
    description="Eq (24): u = -C qd - (dQ/dq)^T f_d - f_d Y e - (dR/dq)^T beta (theta - theta_d)",
    inputs=INPUTS, outputs=OUTPUTS, integrals=(W_C,), parameters=EQ24_PARAMETERS, law=_law,
    python=lambda p: _python(p, "eq24"), parameters_of=_parameters_of,
    implements=lambda s: s.controller.law == "eq24" and s.controller.fault == "none")

EQ29 = ControllerFMU(
    name="FingerEq29",
    description="Eq (29), the stopping control: u = -C qd - (dQ/dq)^T f_d - f_d Y e",
    inputs=INPUTS, outputs=OUTPUTS, integrals=(W_C,), parameters=EQ29_PARAMETERS,
    law=lambda y, p, I, mt: _law(y, p, I, mt, beta=0.0, theta_d=0.0),
    python=lambda p: _python(p, "eq29"), parameters_of=_parameters_of,
    implements=lambda s: s.controller.law == "eq29" and s.controller.fault == "none")

CONTROLLER_FMUS = (EQ24, EQ29)


def crosscheck_case():
    """Driven open-loop run for the FMI cross-check folders: eq (24)'s torque at the start
    posture plus a constant push, 0.1 s; the reference from the independent numpy model."""

    z0 = np.r_[fr.Q0, 0.0]
    u = fr.eq24_torque(z0, np.zeros(4)) + np.array([1e-3, -1e-3, 5e-4])
    t = np.linspace(0.0, 0.1, 101)
    ref = fr.simulate(t, u_of=lambda t, z, zd: u, rtol=1e-11, atol=1e-13)
    names = Q3 + ("theta",)
    table = {"time": t, **{n: ref.z[:, i] for i, n in enumerate(names)},
             **{n: ref.zd[:, i] for i, n in enumerate(QD3 + ("thetad",))}}
    return CrossCheckCase(model="FingerObject",
                          description="The finger on the pivoted plate from the CONVENTIONS posture at rest, driven by "
                                      "constant torques (eq (24)'s at t = 0 plus (1, -1, 0.5) mN m) for 0.1 s; contact "
                                      "and rolling held by Baumgarte.",
                          inputs=constant_inputs(U3, u, 0.0, 0.1),
                          reference=table, start_time=0.0, stop_time=0.1, step=1e-3, rel_tol=1e-10)

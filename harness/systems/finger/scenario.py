"""Scenario schema of the finger and the pivoted object (Section 3): eqs (24) and (29)."""
from __future__ import annotations

import typing
from dataclasses import dataclass, field
from typing import ClassVar, Literal

from pydantic import with_config

from harness.plugin import FORBID, Controller, Finite, NonNeg, Positive, PosVec3, ScenarioBase, ScenarioError, Vec3
from harness.systems.finger.controllers import STATES, Eq24Controller, FingerGains, FingerModel

#: CONVENTIONS.md finger posture: θ = 0, tip on the surface at Y = 0.005 m, ψ3 = π/2
FINGER_Q0 = (-0.28244608, 0.98468568, 0.86855672)
FingerLaw = Literal["eq24", "eq29"]
FingerFault = Literal["none", "flip_damping"]
FINGER_LAWS = typing.get_args(FingerLaw)
FINGER_FAULTS = typing.get_args(FingerFault)



__all__ = ["FINGER_Q0", "FINGER_LAWS", "FINGER_FAULTS", "FingerControllerSpec", "FingerScenario"]


@with_config(FORBID)
@dataclass(frozen=True)
class FingerControllerSpec:
    """Controller of the finger: eq (24), or eq (29) (the same with β = 0)."""

    law: FingerLaw = "eq24"
    c: Positive = 0.005
    f_d: Positive = 0.5
    beta: NonNeg = 0.5
    theta_d: Finite = 0.2
    #: nominal model of the controller (CONVENTIONS.md unless given)
    l: PosVec3 = FingerModel.l
    r: Positive = FingerModel.r
    #: deliberate fault for self-tests of the checks: "none", "flip_damping"
    fault: FingerFault = "none"


@with_config(FORBID)
@dataclass(frozen=True)
class FingerScenario(ScenarioBase):
    """One closed-loop run of the finger and the pivoted object (Section 3).

    The plant's c0 (eq 18) is set from the initial state so that R = 0 at t = 0, unless the
    ``[plant]`` table gives it.
    """

    INITIAL: ClassVar[dict[str, str]] = {"q": "q0", "qd": "qd0", "theta": "theta0", "thetad": "thetad0"}
    system: ClassVar[str] = "finger"

    model: str = "FingerObject"
    horizon: Positive = 60.0
    step: Positive = 1e-3
    controller: FingerControllerSpec = field(default_factory=FingerControllerSpec)
    q0: Vec3 = FINGER_Q0
    qd0: Vec3 = (0.0, 0.0, 0.0)
    theta0: Finite = 0.0
    thetad0: Finite = 0.0

    def gains(self) -> FingerGains:
        cs = self.controller
        return FingerGains(c=cs.c, f_d=cs.f_d, beta=0.0 if cs.law == "eq29" else cs.beta, theta_d=cs.theta_d)

    def controller_model(self) -> FingerModel:
        return FingerModel(l=tuple(self.controller.l), r=self.controller.r)

    def plant_model(self) -> FingerModel:
        """The plant's geometry (FMU defaults = CONVENTIONS.md, overridden by ``[plant]``)."""
        p, d = self.plant, FingerModel()
        return FingerModel(l=tuple(p.get(f"l{i}", d.l[i - 1]) for i in (1, 2, 3)), r=p.get("r", d.r),
                           l_obj=p.get("l", d.l_obj), O_m=(p.get("xm", d.O_m[0]), p.get("ym", d.O_m[1])))

    def make_controller(self) -> Controller:
        return Eq24Controller(gains=self.gains(), model=self.controller_model(), fault=self.controller.fault)

    def start_values(self) -> dict[str, float]:
        vals = self.joint_start_values()
        vals.update({"theta": float(self.theta0), "thetad": float(self.thetad0),
                     "c0": self.plant_model().rolling_constant(self.q0, self.theta0)})   # R(0) = 0, eq (18)
        vals.update(self.plant)
        return vals

    def state_names(self) -> tuple[str, ...]:
        return STATES

    def validate(self) -> None:
        """The initial state must put the tip on the surface: |Q(q0, θ0)| ≤ 1e-6 m (eq 15)."""
        Qv, _, _ = self.plant_model().contact(self.q0, self.theta0)
        if not abs(Qv) <= 1e-6:
            raise ScenarioError(f"{self.source}: {self.name}: the initial state is not on the contact: "
                                f"Q(q0, theta0) = {Qv:.3g} m (eq 15 needs Q = 0)")



"""Scenario schema of the handwriting robot: eq (5) and the adaptive law (36), (37).

Example (``scenarios/handwriting_eq5.toml``)::

    name = "handwriting_eq5"
    model = "HandwritingRobot"
    horizon = 5.0
    step = 1e-4
    [controller]
    law = "eq5"
    k = 15.0
"""
from __future__ import annotations

import typing
from dataclasses import dataclass, field
from typing import ClassVar, Literal

from pydantic import with_config

from harness.plugin import FORBID, Controller, Finite, NonNeg, Positive, PosVec4, ScenarioBase, Vec2, Vec3, Vec4
from harness.systems.handwriting.controllers import QD, AdaptiveController, Eq5Controller, HandwritingGains, Q
from harness.systems.handwriting.kinematics import ArmModel

#: CONVENTIONS.md initial posture (pen at (0, 0.0912, 0) m, pen link vertical)
Q0 = (0.0, -1.221719190373, -1.593618307854, -0.326255155362)
Law = Literal["eq5", "adaptive"]
Fault = Literal["none", "flip_damping", "drop_gravity"]
LAWS = typing.get_args(Law)
FAULTS = typing.get_args(Fault)

__all__ = ["Q0", "LAWS", "FAULTS", "ControllerSpec", "Scenario"]


@with_config(FORBID)
@dataclass(frozen=True)
class ControllerSpec:
    """Controller of the handwriting robot: eq (5) or the adaptive law (36), (37)."""

    law: Law = "eq5"
    k: Positive = 15.0
    c: Positive = 0.02
    lambda_d: NonNeg = 0.5
    #: x_d = x(q0) + target_offset (Table 4: +0.03 m in x and y); ignored when x_d is given
    target_offset: Vec2 = (0.03, 0.03)
    x_d: Vec2 | None = None
    gamma: Positive = 500.0
    alpha: Positive = 50.0
    #: Θ̂(0) as a fraction of the nominal Θ (1.0 = exact, 0.8, 0 = none) or three numbers
    theta_hat0: Finite | Vec3 = 1.0
    #: nominal model of the controller (Table 1 unless given)
    l: PosVec4 = ArmModel.l
    m: PosVec4 = ArmModel.m
    g0: Positive = 9.81
    #: deliberate fault for self-tests of the checks: "none", "flip_damping", "drop_gravity"
    fault: Fault = "none"


@with_config(FORBID)
@dataclass(frozen=True)
class Scenario(ScenarioBase):
    """One closed-loop run of the handwriting robot (or, with ``sweep``, a family of runs)."""

    INITIAL: ClassVar[dict[str, str]] = {"q": "q0", "qd": "qd0"}
    system: ClassVar[str] = "handwriting"

    model: str = "HandwritingRobot"
    horizon: Positive = 5.0
    step: Positive = 1e-4
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    q0: Vec4 = Q0
    qd0: Vec4 = (0.0, 0.0, 0.0, 0.0)

    # -- derived ------------------------------------------------------------------------
    def target(self) -> tuple[float, ...]:
        cs = self.controller
        if cs.x_d is not None:
            return tuple(cs.x_d)
        x0 = ArmModel(l=cs.l, m=cs.m, g0=cs.g0).position(self.q0)
        return (float(x0[0] + cs.target_offset[0]), float(x0[1] + cs.target_offset[1]))

    def gains(self) -> HandwritingGains:
        cs = self.controller
        model = self.arm_model()
        th = cs.theta_hat0
        theta0 = tuple(float(v) for v in (model.theta * th if isinstance(th, (int, float)) else th))
        return HandwritingGains(k=cs.k, c=cs.c, lambda_d=cs.lambda_d, x_d=self.target(), gamma=cs.gamma,
                                alpha=cs.alpha, theta_hat0=theta0)

    def arm_model(self) -> ArmModel:
        cs = self.controller
        return ArmModel(l=tuple(cs.l), m=tuple(cs.m), g0=cs.g0)

    def make_controller(self) -> Controller:
        cls = Eq5Controller if self.controller.law == "eq5" else AdaptiveController
        return cls(gains=self.gains(), model=self.arm_model(), fault=self.controller.fault)

    def start_values(self) -> dict[str, float]:
        vals = self.joint_start_values()
        vals.update(self.plant)
        return vals

    def state_names(self) -> tuple[str, ...]:
        return Q + QD

    def validate(self) -> None:
        """Raise :class:`ScenarioError` when the run cannot be meaningful (nothing to check here)."""



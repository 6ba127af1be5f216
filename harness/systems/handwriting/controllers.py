"""Controllers of the handwriting robot: eq (5) and the adaptive law of eqs (36), (37).

Written against the FMU's inputs and outputs by name (:class:`harness.base.controller.Controller`);
gravity and Jacobians come from the controller's own nominal :class:`ArmModel`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from harness.plugin import Controller, DampingWork
from harness.systems.handwriting.kinematics import ArmModel, adaptive_rate_scalar, eq5_scalar

Q = tuple(f"q[{i}]" for i in range(1, 5))
QD = tuple(f"qd[{i}]" for i in range(1, 5))
U = tuple(f"u[{i}]" for i in range(1, 5))


__all__ = ["Q", "QD", "U", "HandwritingGains", "Eq5Controller", "AdaptiveController"]


@dataclass(frozen=True)
class HandwritingGains:
    """Gains and targets of eq (5) and Section 5 (Tables 2 and 4, CONVENTIONS.md)."""

    k: float = 15.0                 #: K = k I2 [N/m]
    c: float = 0.02                 #: C1 = c I4 [N m s/rad]
    lambda_d: float = 0.5           #: desired pressing force [N]
    x_d: tuple[float, ...] = (0.03, 0.1212)   #: target pen position [m] (Table 4)
    gamma: float = 500.0            #: Γ = γ I3 (eq 37)
    alpha: float = 50.0             #: α = 1/c (Table 2)
    theta_hat0: tuple[float, ...] | None = None   #: Θ̂(0); None: the nominal Θ


_UNITS = {**{n: "rad" for n in Q}, **{n: "rad/s" for n in QD}, **{n: "N.m" for n in U}, "x": "m", "y": "m"}


@dataclass
class Eq5Controller(DampingWork, Controller):
    """u = g(q) − C1 q̇ − J_xᵀ K (x − x_d) − J_φᵀ λ_d (eq 5).

    Gravity and Jacobians come from the controller's nominal :class:`ArmModel`; the pen
    position x, y is the measured one (the FMU's outputs), as in the paper's sensory feedback.
    """

    gains: HandwritingGains = field(default_factory=HandwritingGains)
    model: ArmModel = field(default_factory=ArmModel)
    reads: tuple[str, ...] = Q + QD + ("x", "y")
    writes: tuple[str, ...] = U
    units: dict = field(default_factory=lambda: dict(_UNITS))
    #: W_c = ∫ q̇ᵀ C1 q̇ dt, the energy the damping feedback took out (trapezoid per step)
    signal_names: tuple[str, ...] = ("W_c",)
    #: deliberate faults, for testing the checks: "flip_damping" or "drop_gravity"
    fault: str = "none"
    QD_SLICE = slice(4, 8)

    def theta_for_gravity(self):
        """Θ used in g(q) = Z(q) Θ: the nominal model's (eq 5) or the estimate (eq 36)."""
        return (0.0, 0.0, 0.0) if self.fault == "drop_gravity" else tuple(self.model.theta)

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        g = self.gains
        qd = y[4:8].tolist()
        c = -g.c if self.fault == "flip_damping" else g.c
        self._start(y)
        u = eq5_scalar(self.model, y[0:4].tolist(), qd, y[8:10].tolist(), g.k, c, g.lambda_d, g.x_d,
                       self.theta_for_gravity())  # eq (5)
        return np.array(u)


@dataclass
class AdaptiveController(Eq5Controller):
    """Eq (36) with the update law (37), Θ̂ integrated over each communication step.

    u = Z(q) Θ̂ − C q̇ − J_xᵀ K Δx − J_φᵀ λ_d, and
    dΘ̂/dt = −Γ⁻¹ Zᵀ(q) {q̇ + α P_φ J_xᵀ K Δx}, Γ = γ I3. The integral is taken by the
    trapezoidal rule between samples (a discrete-time implementation, as on a real controller).
    """

    signal_names: tuple[str, ...] = ("W_c", "theta_hat[1]", "theta_hat[2]", "theta_hat[3]")

    def reset(self) -> None:
        super().reset()
        th0 = self.gains.theta_hat0
        self.theta_hat = np.array(self.model.theta if th0 is None else th0, dtype=float)
        self._rate: np.ndarray | None = None
        self._rate_y: np.ndarray | None = None

    def _rate_of(self, y: np.ndarray) -> np.ndarray:
        g = self.gains
        v = y.tolist()
        return np.array(adaptive_rate_scalar(self.model, v[0:4], v[4:8], v[8:10], g.k, g.x_d, g.alpha,
                                             g.gamma))   # eq (37)

    def theta_for_gravity(self):
        return (0.0, 0.0, 0.0) if self.fault == "drop_gravity" else tuple(self.theta_hat)   # Z(q) Θ̂, eq (36)

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        if self._rate is None or self._rate_y is None or not np.array_equal(y, self._rate_y):
            self._rate = self._rate_of(y)      # else: observe() already evaluated it at this y
        return super().__call__(t, y)

    def observe(self, t: float, y: np.ndarray, h: float) -> None:
        super().observe(t, y, h)
        new = self._rate_of(y)
        rate = new if self._rate is None else self._rate
        self.theta_hat = self.theta_hat + 0.5 * h * (rate + new)
        self._rate = new
        self._rate_y = np.array(y)

    def signals(self) -> np.ndarray:
        return np.r_[self._w, self.theta_hat]

"""The finger and the pivoted object (Section 3): the controller's model and laws (24), (29).

Kinematics in plain floats (one sample at a time, as a real controller computes them):
link i points along (sin ψ_i, cos ψ_i), ψ_i = q1 + … + q_i; O0 = Σ l_i (sin ψ_i, cos ψ_i);
contact normal n = (cos θ, −sin θ), tangent t = (sin θ, cos θ) (CONVENTIONS.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from harness.plugin import Controller, DampingWork

Q3 = ("q[1]", "q[2]", "q[3]")
QD3 = ("qd[1]", "qd[2]", "qd[3]")
U3 = ("u[1]", "u[2]", "u[3]")
#: state names of the FingerObject FMU, in the order of its value references
STATES = Q3 + QD3 + ("theta", "thetad")


__all__ = ["Q3", "QD3", "U3", "STATES", "FingerModel", "FingerGains", "Eq24Controller", "eq24_scalar"]


@dataclass(frozen=True)
class FingerModel:
    """Geometry the controller (and the checks) assume: Table 1 links 2-4, CONVENTIONS.md."""

    l: tuple[float, ...] = (0.080, 0.050, 0.030)   #: link lengths [m]
    r: float = 0.010                                         #: tip hemisphere radius [m]
    l_obj: float = 0.020                                     #: pivot to contact surface [m]
    O_m: tuple[float, float] = (0.070, 0.110)                #: pivot [m]

    def tip(self, q) -> tuple[float, float]:
        """O0, the centre of the tip hemisphere."""
        s1 = q[0]
        s2 = s1 + q[1]
        s3 = s2 + q[2]
        l1, l2, l3 = self.l
        return (l1 * math.sin(s1) + l2 * math.sin(s2) + l3 * math.sin(s3),
                l1 * math.cos(s1) + l2 * math.cos(s2) + l3 * math.cos(s3))

    def jacobian(self, q, mt=math) -> tuple[list[float], list[float]]:
        """J(q) = ∂(x0, y0)/∂q as its two rows (``mt``: :mod:`math`, or :mod:`casadi` for symbols)."""
        s1 = q[0]
        s2 = s1 + q[1]
        s3 = s2 + q[2]
        l1, l2, l3 = self.l
        c = (l1 * mt.cos(s1), l2 * mt.cos(s2), l3 * mt.cos(s3))
        s = (l1 * mt.sin(s1), l2 * mt.sin(s2), l3 * mt.sin(s3))
        jx = [c[0] + c[1] + c[2], c[1] + c[2], c[2]]
        jy = [-(s[0] + s[1] + s[2]), -(s[1] + s[2]), -s[2]]
        return jx, jy

    def gradients(self, q, theta, mt=math) -> tuple[list[float], list[float]]:
        """∂Q/∂q = −(cos θ, −sin θ) J(q) and ∂R/∂q = (sin θ, cos θ) J(q) − r eᵀ (eq 22)."""
        jx, jy = self.jacobian(q, mt)
        c, s = mt.cos(theta), mt.sin(theta)
        dQ = [-(c * jx[i] - s * jy[i]) for i in range(3)]
        dR = [s * jx[i] + c * jy[i] - self.r for i in range(3)]
        return dQ, dR

    def contact(self, q, theta) -> tuple[float, float, float]:
        """(Q, Y, r φ): eq (15), Y of eq (17) and r φ with φ = π + θ − Σq."""
        x0, y0 = self.tip(q)
        c, s = math.cos(theta), math.sin(theta)
        dx, dy = self.O_m[0] - x0, self.O_m[1] - y0
        Qv = -(self.r + self.l_obj) + dx * c - dy * s
        Y = -(dx * s + dy * c)
        return Qv, Y, self.r * (math.pi + theta - sum(q))

    def rolling_constant(self, q, theta) -> float:
        """c0 of eq (18) that makes R = c0 + Y + r φ vanish at (q, θ)."""
        _, Y, rphi = self.contact(q, theta)
        return -(Y + rphi)

    def slip(self, q, qd, theta, thetad, O0d) -> tuple[float, float]:
        """Velocity of the finger's material point at the contact minus the object's, along (t, n).

        The finger point P = O0 + r n moves with Ȯ0 + ω3 × (P − O0), ω3 = −ψ̇3 (angles are
        clockwise); the object's point at P with ω = −θ̇ about O_m. Independent of R.
        """
        x0, y0 = self.tip(q)
        c, s = math.cos(theta), math.sin(theta)
        n, t = (c, -s), (s, c)
        px, py = x0 + self.r * n[0], y0 + self.r * n[1]
        w3 = -(qd[0] + qd[1] + qd[2])
        vfx = O0d[0] - w3 * (py - y0)
        vfy = O0d[1] + w3 * (px - x0)
        wo = -thetad
        vox = -wo * (py - self.O_m[1])
        voy = wo * (px - self.O_m[0])
        dvx, dvy = vfx - vox, vfy - voy
        return dvx * t[0] + dvy * t[1], dvx * n[0] + dvy * n[1]


@dataclass(frozen=True)
class FingerGains:
    """Gains of eq (24) (CONVENTIONS.md): C = c I3, f_d, β, θ_d. β = 0 is eq (29)."""

    c: float = 0.005          #: [N m s/rad]
    f_d: float = 0.5          #: desired pushing force [N]
    beta: float = 0.5         #: [N/rad]
    theta_d: float = 0.2      #: desired object angle [rad]


_UNITS = {**{n: "rad" for n in Q3}, **{n: "rad/s" for n in QD3}, **{n: "N.m" for n in U3},
          "theta": "rad", "Y": "m"}


@dataclass
class Eq24Controller(DampingWork, Controller):
    """u = −C q̇ − (∂Q/∂q)ᵀ f_d − f_d Y e − (∂R/∂q)ᵀ β Δθ, Δθ = θ − θ_d (eq 24).

    With ``beta = 0`` it is the stopping control of eq (29). θ is the measured object angle
    (the paper's vision sensor) and Y the measured contact position, both FMU outputs.
    """

    gains: FingerGains = field(default_factory=FingerGains)
    model: FingerModel = field(default_factory=FingerModel)
    reads: tuple[str, ...] = Q3 + QD3 + ("theta", "Y")
    writes: tuple[str, ...] = U3
    units: dict = field(default_factory=lambda: dict(_UNITS))
    #: W_c = ∫ q̇ᵀ C q̇ dt, the energy the damping feedback took out (trapezoid per step)
    signal_names: tuple[str, ...] = ("W_c",)
    #: deliberate fault, for testing the checks: "flip_damping"
    fault: str = "none"
    QD_SLICE = slice(3, 6)

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        g = self.gains
        c = -g.c if self.fault == "flip_damping" else g.c
        self._start(y)
        return np.array(eq24_scalar(self.model, y.tolist(), c, g.f_d, g.beta, g.theta_d))


def eq24_scalar(model: FingerModel, y, c, f_d, beta, theta_d, mt=math) -> list:
    """Eq (24) for one sample ``y = (q, q̇, θ, Y)``; ``mt=casadi`` with symbols gives the FMU's law."""
    q, qd, theta, Y = y[0:3], y[3:6], y[6], y[7]
    dQ, dR = model.gradients(q, theta, mt)
    b = beta * (theta - theta_d)
    return [-c * qd[i] - dQ[i] * f_d - f_d * Y - dR[i] * b for i in range(3)]   # eq (24)

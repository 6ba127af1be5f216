"""The controllers' own model of the handwriting robot (CONVENTIONS.md frames).

Closed-form pen position, Jacobians, gravity torque and the regressor of Section 5, with
*nominal* parameters that may differ from the plant's. Every function accepts a batch of
joint vectors ``q`` of shape ``(..., 4)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ArmModel:
    """Nominal lengths (m), masses (kg) and gravity (m/s²) of the 4-joint arm (Table 1)."""

    l: tuple[float, float, float, float] = (0.050, 0.080, 0.050, 0.030)
    m: tuple[float, float, float, float] = (40.15e-3, 64.24e-3, 40.15e-3, 24.09e-3)
    g0: float = 9.81

    @property
    def theta(self) -> np.ndarray:
        """Θ of eq (34) with s_i = l_i / 2 (uniform rods)."""
        l, m = self.l, self.m
        return np.array([m[1] * l[1] / 2 + (m[2] + m[3]) * l[1],
                         m[2] * l[2] / 2 + m[3] * l[2],
                         m[3] * l[3] / 2])

    @staticmethod
    def _p(q):
        q = np.asarray(q, dtype=float)
        return q, np.cumsum(q[..., 1:], axis=-1)          # absolute pitch angles p2, p3, p4

    def position(self, q) -> np.ndarray:
        """Pen tip (x, y, z), eq (3); shape (..., 3)."""
        q, p = self._p(q)
        l = np.asarray(self.l)
        S = (l[1:] * np.sin(p)).sum(-1)
        z = l[0] + (l[1:] * np.cos(p)).sum(-1)
        return np.stack([S * np.sin(q[..., 0]), -S * np.cos(q[..., 0]), z], axis=-1)

    def jacobians(self, q) -> tuple[np.ndarray, np.ndarray]:
        """J_x = d(x, y)/dq, shape (..., 2, 4), and J_phi = dz/dq (eq 4), shape (..., 4)."""
        q, p = self._p(q)
        l = np.asarray(self.l)
        s, c = l[1:] * np.sin(p), l[1:] * np.cos(p)
        S = s.sum(-1)
        dS = np.flip(np.cumsum(np.flip(c, -1), -1), -1)  # dS/dq_j = sum_{i>=j} l_i cos p_i
        dz = -np.flip(np.cumsum(np.flip(s, -1), -1), -1)  # dz/dq_j = -sum_{i>=j} l_i sin p_i
        s1, c1 = np.sin(q[..., 0]), np.cos(q[..., 0])
        Jx = np.zeros(q.shape[:-1] + (2, 4))
        Jx[..., 0, 0] = S * c1
        Jx[..., 1, 0] = S * s1
        Jx[..., 0, 1:] = s1[..., None] * dS
        Jx[..., 1, 1:] = -c1[..., None] * dS
        Jphi = np.zeros(q.shape)
        Jphi[..., 1:] = dz
        return Jx, Jphi

    def regressor(self, q) -> np.ndarray:
        """Z(q) with g(q) = Z(q) Θ exactly (eq 35), for angles measured from the vertical.

        The paper prints eq (33) with cosines; with the angles of eq (3) the gravity torques
        carry sines: Z = -g0 [[0,0,0],[sin p2, sin p3, sin p4],[0, sin p3, sin p4],[0,0,sin p4]].
        """
        q, p = self._p(q)
        sp = np.sin(p)
        Z = np.zeros(q.shape[:-1] + (4, 3))
        for row in range(1, 4):
            for col in range(row - 1, 3):
                Z[..., row, col] = -self.g0 * sp[..., col]
        return Z

    def regressor_printed(self, q) -> np.ndarray:
        """Eq (33) exactly as printed (cosines): kept to show it does not give g(q)."""
        q, p = self._p(q)
        cp = np.cos(p)
        Z = np.zeros(q.shape[:-1] + (4, 3))
        for row in range(1, 4):
            for col in range(row - 1, 3):
                Z[..., row, col] = self.g0 * cp[..., col]
        return Z

    def gravity(self, q) -> np.ndarray:
        """g(q) = Z(q) Θ, shape (..., 4)."""
        return self.regressor(q) @ self.theta

    def nullspace_projector(self, q) -> np.ndarray:
        """I - J⁺J with J = [J_x; J_phi] (3 x 4) and J⁺ = Jᵀ(JJᵀ)⁻¹ (eq 32)."""
        Jx, Jphi = self.jacobians(q)
        J = np.concatenate([Jx, Jphi[..., None, :]], axis=-2)
        Jt = np.swapaxes(J, -1, -2)
        Jp = Jt @ np.linalg.inv(J @ Jt)
        return np.eye(4) - Jp @ J

    def P_phi(self, q) -> np.ndarray:
        """P_phi = I - J_phi⁺ J_phi (eq 12)."""
        _, Jphi = self.jacobians(q)
        return np.eye(4) - Jphi[..., :, None] * Jphi[..., None, :] / (Jphi ** 2).sum(-1)[..., None, None]

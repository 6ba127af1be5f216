"""The controllers' own model of the handwriting robot (CONVENTIONS.md frames).

Closed-form pen position, Jacobians, gravity torque and the regressor of Section 5, with
*nominal* parameters that may differ from the plant's. Every function accepts a batch of
joint vectors ``q`` of shape ``(..., 4)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ArmModel", "eq5_scalar", "adaptive_rate_scalar"]


@dataclass(frozen=True)
class ArmModel:
    """Nominal lengths (m), masses (kg) and gravity (m/s²) of the 4-joint arm (Table 1)."""

    l: tuple[float, ...] = (0.050, 0.080, 0.050, 0.030)
    m: tuple[float, ...] = (40.15e-3, 64.24e-3, 40.15e-3, 24.09e-3)
    g0: float = 9.81

    @property
    def theta(self) -> np.ndarray:
        """Θ of eq (34) with s_i = l_i / 2 (uniform rods)."""
        return np.array(self.theta_tuple())

    def theta_tuple(self) -> tuple:
        """Θ of eq (34) as a tuple (works on symbols too)."""
        l, m = self.l, self.m
        return (m[1] * l[1] / 2 + (m[2] + m[3]) * l[1],
                m[2] * l[2] / 2 + m[3] * l[2],
                m[3] * l[3] / 2)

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


def _pen_terms(model: ArmModel, q, mt=math):
    """Sines of the absolute angles, S, dS/dq_j, dz/dq_j (j = 2..4), sin q1, cos q1 (eq 3, 4).

    ``mt`` provides ``sin`` and ``cos``: :mod:`math` for numbers, :mod:`casadi` for the
    symbols from which the controller FMUs' C code is generated (:mod:`harness.toolchain.ctlfmu`).
    """
    l1, l2, l3, l4 = model.l
    q1, q2, q3, q4 = q[0], q[1], q[2], q[3]
    p3 = q2 + q3
    p4 = p3 + q4
    s2, s3, s4 = mt.sin(q2), mt.sin(p3), mt.sin(p4)
    c2, c3, c4 = mt.cos(q2), mt.cos(p3), mt.cos(p4)
    dS4 = l4 * c4
    dS3 = l3 * c3 + dS4
    dS2 = l2 * c2 + dS3
    dz4 = -l4 * s4
    dz3 = -l3 * s3 + dz4
    dz2 = -l2 * s2 + dz3
    return (s2, s3, s4), l2 * s2 + l3 * s3 + l4 * s4, (dS2, dS3, dS4), (dz2, dz3, dz4), mt.sin(q1), mt.cos(q1)


def eq5_scalar(model: ArmModel, q, qd, pos, k: float, c: float, lambda_d: float, x_d, theta,
               mt=math) -> list[float]:
    """Eq (5) with gravity Z(q) Θ, for one state, in plain floats (the master loop's fast path).

    Same formulas as :meth:`ArmModel.jacobians` and :meth:`ArmModel.regressor`; the tests
    hold both against the independent reference model. With ``mt=casadi`` and symbols it
    gives the expressions of the controller FMU (the same operations in the same order).
    """
    (s2, s3, s4), S, (dS2, dS3, dS4), (dz2, dz3, dz4), sn1, cs1 = _pen_terms(model, q, mt)
    ex = k * (pos[0] - x_d[0])
    ey = k * (pos[1] - x_d[1])
    g0 = model.g0
    t1, t2, t3 = theta[0], theta[1], theta[2]
    g4 = -g0 * t3 * s4
    g3 = -g0 * t2 * s3 + g4
    g2 = -g0 * t1 * s2 + g3
    # u = g - c qd - Jx' K dx - Jphi' lambda_d, with Jx = [[S c1, s1 dS], [S s1, -c1 dS]]
    return [
        -c * qd[0] - (S * cs1 * ex + S * sn1 * ey),
        g2 - c * qd[1] - (sn1 * ex - cs1 * ey) * dS2 - dz2 * lambda_d,
        g3 - c * qd[2] - (sn1 * ex - cs1 * ey) * dS3 - dz3 * lambda_d,
        g4 - c * qd[3] - (sn1 * ex - cs1 * ey) * dS4 - dz4 * lambda_d,
    ]


def adaptive_rate_scalar(model: ArmModel, q, qd, pos, k: float, x_d, alpha: float, gamma: float,
                         mt=math) -> list[float]:
    """dΘ̂/dt = −Γ⁻¹ Zᵀ(q) {q̇ + α P_φ J_xᵀ K Δx} (eq 37), Γ = γ I3, in plain floats.

    The same quantities as :meth:`ArmModel.regressor`, :meth:`ArmModel.jacobians` and
    :meth:`ArmModel.P_phi`; the tests hold it against those.
    """
    (s2, s3, s4), S, (dS2, dS3, dS4), (dz2, dz3, dz4), sn1, cs1 = _pen_terms(model, q, mt)
    ex = k * (pos[0] - x_d[0])
    ey = k * (pos[1] - x_d[1])
    proj = sn1 * ex - cs1 * ey
    v = (S * cs1 * ex + S * sn1 * ey, proj * dS2, proj * dS3, proj * dS4)          # J_xᵀ K Δx
    jj = dz2 * dz2 + dz3 * dz3 + dz4 * dz4
    a = (dz2 * v[1] + dz3 * v[2] + dz4 * v[3]) / jj
    w1 = qd[1] + alpha * (v[1] - a * dz2)                                          # q̇ + α P_φ v
    w2 = qd[2] + alpha * (v[2] - a * dz3)
    w3 = qd[3] + alpha * (v[3] - a * dz4)
    g0 = model.g0
    # Zᵀ w with Z = -g0 [[0,0,0],[s2,s3,s4],[0,s3,s4],[0,0,s4]]
    return [g0 * s2 * w1 / gamma, g0 * s3 * (w1 + w2) / gamma, g0 * s4 * (w1 + w2 + w3) / gamma]

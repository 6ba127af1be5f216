"""Eq (5) for B runs at once: the vectorised controller of lockstep batches (:mod:`harness.sim.batch`)."""
from __future__ import annotations

import numpy as np

from harness.systems.handwriting.controllers import Eq5Controller

__all__ = ["BatchEq5"]


class BatchEq5:
    """Eq (5) for B runs at once; per-run gains, targets and nominal models."""

    def __init__(self, scenarios: list):
        ctls = [s.make_controller() for s in scenarios]
        if not all(type(c) is Eq5Controller for c in ctls):
            raise ValueError("BatchEq5 handles the eq (5) law only")
        self.B = len(ctls)
        self.k = np.array([c.gains.k for c in ctls])
        self.c_fb = np.array([(-1 if c.fault == "flip_damping" else 1) * c.gains.c for c in ctls])
        self.c = np.array([c.gains.c for c in ctls])
        self.lam = np.array([c.gains.lambda_d for c in ctls])
        self.xd = np.array([c.gains.x_d for c in ctls])
        self.l = np.array([c.model.l for c in ctls])
        self.theta = np.array([c.theta_for_gravity() for c in ctls])
        self.g0 = np.array([c.model.g0 for c in ctls])
        self.reads, self.writes, self.signal_names = ctls[0].reads, ctls[0].writes, ctls[0].signal_names
        self.w = np.zeros(self.B)
        self.p_last = None

    def __call__(self, Y: np.ndarray) -> np.ndarray:
        q, qd, pos = Y[:, 0:4], Y[:, 4:8], Y[:, 8:10]
        if self.p_last is None:
            self.p_last = self.c * (qd * qd).sum(1)
        p = np.cumsum(q[:, 1:], axis=1)
        s, c = np.sin(p), np.cos(p)
        ls, lc = self.l[:, 1:] * s, self.l[:, 1:] * c
        S = ls.sum(1)
        dS = np.cumsum(lc[:, ::-1], axis=1)[:, ::-1]          # dS/dq_j = sum_{i>=j} l_i cos p_i
        dz = -np.cumsum(ls[:, ::-1], axis=1)[:, ::-1]         # dz/dq_j
        s1, c1 = np.sin(q[:, 0]), np.cos(q[:, 0])
        e = self.k[:, None] * (pos - self.xd)
        gz = -self.g0[:, None] * self.theta * s                 # -g0 Θ_i sin p_i
        grav = np.cumsum(gz[:, ::-1], axis=1)[:, ::-1]          # g(q) = Z(q) Θ, joints 2..4
        U = np.empty((self.B, 4))
        U[:, 0] = -self.c_fb * qd[:, 0] - S * (c1 * e[:, 0] + s1 * e[:, 1])
        proj = (s1 * e[:, 0] - c1 * e[:, 1])[:, None]
        U[:, 1:] = grav - self.c_fb[:, None] * qd[:, 1:] - proj * dS - dz * self.lam[:, None]   # eq (5)
        return U

    def observe(self, Y: np.ndarray, h: float) -> None:
        p = self.c * (Y[:, 4:8] ** 2).sum(1)
        self.w += 0.5 * h * (p + self.p_last)
        self.p_last = p

    def signals(self) -> np.ndarray:
        """W_c of every run, shape (B, 1)."""
        return self.w[:, None]

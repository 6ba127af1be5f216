"""Reference model of the 4-joint handwriting robot (CONVENTIONS.md, eqs 1, 3, 31).

The inertia matrix is assembled from geometric Jacobians of the link centres of mass and
the link angular velocities, ``H = sum m_i Jv_i' Jv_i + Jw_i' I_i Jw_i``; the Coriolis and
centrifugal terms come from ``c = Hdot qd - 1/2 d(qd' H qd)/dq`` with complex-step
derivatives of ``H``. Nothing here is generated from the Modelica model.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

#: CONVENTIONS.md initial posture: pen at (0, 0.0912, 0) m, pen link vertical
Q0 = np.array([0.0, -1.221719190373, -1.593618307854, -0.326255155362])
EZ = np.array([0.0, 0.0, 1.0])
_I3 = np.eye(3)


__all__ = ["Q0", "EZ", "ArmParameters", "tip", "inertia", "potential", "gravity", "tip_and_inertia",
           "constraint_position", "jacobian_tip", "coriolis", "constraint", "accelerations", "rhs",
           "ReferenceTrajectory", "simulate", "eq5_torque", "simulate_eq5"]


@dataclass(frozen=True)
class ArmParameters:
    """Table 1 of the paper, with the CONVENTIONS.md reading of the inertia tensors."""

    l: tuple[float, ...] = (0.050, 0.080, 0.050, 0.030)
    m: tuple[float, ...] = (40.15e-3, 64.24e-3, 40.15e-3, 24.09e-3)
    axial: tuple[float, ...] = (0.067e-5, 0.107e-5, 0.067e-5, 0.040e-5)
    transverse: tuple[float, ...] = (0.870e-5, 3.480e-5, 0.870e-5, 0.201e-5)
    C0: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    gamma_f: float = 1000.0
    g0: float = 9.81

    def with_(self, **kw) -> "ArmParameters":
        return replace(self, **kw)

    def fmu_parameters(self) -> dict[str, float]:
        """The same values under the FMU's parameter names."""
        out = {"gamma_f": self.gamma_f, "g0": self.g0}
        for i in range(4):
            out[f"l{i + 1}"] = self.l[i]
            out[f"m{i + 1}"] = self.m[i]
            out[f"Ia{i + 1}"] = self.axial[i]
            out[f"C0_{i + 1}"] = self.C0[i]
            if i:
                out[f"It{i + 1}"] = self.transverse[i]
        return out


def _cross(a, b):
    """Cross product over the last axis (np.cross is slow on tiny arrays)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


@dataclass(frozen=True)
class _Kinematics:
    """Batched kinematics; leading axis = batch of joint vectors (real or complex)."""

    Jv: np.ndarray      # (B, 4 links, 3, 4) centre-of-mass velocity Jacobians
    Jw: np.ndarray      # (B, 4 links, 3, 4) angular velocity Jacobians
    c: np.ndarray       # (B, 4 links, 3) centres of mass
    Iw: np.ndarray      # (B, 4 links, 3, 3) inertia tensors in the world frame
    tip: np.ndarray     # (B, 3)
    Jt: np.ndarray      # (B, 3, 4) tip Jacobian


def _kinematics(q, P: ArmParameters) -> _Kinematics:
    q = np.atleast_2d(q)
    B = q.shape[0]
    zero = 0.0 * q[:, 0]
    one = zero + 1.0
    d = np.stack([np.sin(q[:, 0]), -np.cos(q[:, 0]), zero], axis=-1)      # reach direction
    n = np.stack([np.cos(q[:, 0]), np.sin(q[:, 0]), zero], axis=-1)       # e_z x d: pitch axis
    ez = np.stack([zero, zero, one], axis=-1)
    p = np.cumsum(q[:, 1:], axis=1)                                       # absolute pitch angles
    e = np.sin(p)[..., None] * d[:, None, :] + np.cos(p)[..., None] * ez[:, None, :]   # (B,3,3)
    l = np.asarray(P.l)
    base = np.stack([zero, zero, one * l[0]], axis=-1)
    joints = np.concatenate([base[:, None, :], base[:, None, :] + np.cumsum(l[1:, None] * e, axis=1)],
                            axis=1)                                       # (B, 4, 3): joints 2..4, tip
    c = np.concatenate([0.5 * base[:, None, :], joints[:, :3, :] + 0.5 * l[1:, None] * e], axis=1)
    Jv = np.zeros((B, 4, 3, 4), dtype=q.dtype)
    Jw = np.zeros((B, 4, 3, 4), dtype=q.dtype)
    Jv[:, :, :, 0] = _cross(ez[:, None, :], c)
    Jw[:, :, :, 0] = ez[:, None, :]
    # pitch joint j (2..4, at joints[j-2]) moves link i (2..4) when j <= i
    lever = _cross(n[:, None, None, :], c[:, :, None, :] - joints[:, None, :3, :])   # (B, link, joint, 3)
    moves = np.tril(np.ones((3, 3)))                                                 # [link-2, joint-2]
    Jv[:, 1:, :, 1:] = np.swapaxes(lever[:, 1:] * moves[None, :, :, None], -1, -2)
    Jw[:, 1:, :, 1:] = moves[None, :, None, :] * n[:, None, :, None]
    Jv[:, 0] = 0.0                             # link 1 spins about its own axis
    ax = np.asarray(P.axial)
    tr = np.asarray(P.transverse)
    ee = np.concatenate([ez[:, None, :], e], axis=1)                      # link axes (B, 4, 3)
    Iw = ((ax - tr)[None, :, None, None] * ee[..., :, None] * ee[..., None, :]
          + tr[None, :, None, None] * _I3)
    Iw[:, 0] = ax[0] * ez[:, :, None] * ez[:, None, :]                    # link 1: spin only
    tipp = joints[:, 3, :]
    Jt = np.empty((B, 3, 4), dtype=q.dtype)
    Jt[:, :, 0] = _cross(ez, tipp)
    Jt[:, :, 1:] = np.swapaxes(_cross(n[:, None, :], tipp[:, None, :] - joints[:, :3, :]), -1, -2)
    return _Kinematics(Jv=Jv, Jw=Jw, c=c, Iw=Iw, tip=tipp, Jt=Jt)


def _inertia(k: _Kinematics, P: ArmParameters):
    m = np.asarray(P.m)
    JvT = np.swapaxes(k.Jv, -1, -2)
    JwT = np.swapaxes(k.Jw, -1, -2)
    per_link = m[None, :, None, None] * (JvT @ k.Jv) + JwT @ (k.Iw @ k.Jw)
    return per_link.sum(axis=1)


def tip(q, P: ArmParameters = ArmParameters()):
    """Pen-tip position (x, y, z) (eq 3)."""
    return _kinematics(np.asarray(q, dtype=float), P).tip[0]


def inertia(q, P: ArmParameters = ArmParameters()):
    """H(q), 4 x 4."""
    return _inertia(_kinematics(np.asarray(q, dtype=float), P), P)[0]


def potential(q, P: ArmParameters = ArmParameters()):
    """P(q) = g0 sum m_i z_ci."""
    k = _kinematics(np.asarray(q, dtype=float), P)
    return float(P.g0 * np.asarray(P.m) @ k.c[0, :, 2])


def gravity(q, P: ArmParameters = ArmParameters()):
    """g(q) = dP/dq = g0 sum m_i Jv_i' e_z."""
    k = _kinematics(np.asarray(q, dtype=float), P)
    return P.g0 * np.asarray(P.m) @ k.Jv[0, :, 2, :]


def tip_and_inertia(q, P: ArmParameters = ArmParameters()):
    """(:func:`tip`, :func:`inertia`) from one evaluation of the kinematics (the same numbers)."""
    k = _kinematics(np.asarray(q, dtype=float), P)
    return k.tip[0], _inertia(k, P)[0]


def constraint_position(q, P: ArmParameters = ArmParameters()):
    """(φ(q), J_φ(q)) alone: :func:`constraint`'s first row without the complex-step rows and
    the inertia (evaluated in complex arithmetic as there, so the numbers are the same to the bit)."""
    k = _kinematics(np.asarray(q, dtype=float).astype(complex), P)
    return float(k.tip[0, 2].real), k.Jt[0, 2].real


def jacobian_tip(q, P: ArmParameters = ArmParameters()):
    """d(x, y, z)/dq, 3 x 4 (geometric)."""
    return _kinematics(np.asarray(q, dtype=float), P).Jt[0]


_CS = 1e-30  # complex-step size


def _terms(q, qd, P: ArmParameters):
    """H, c, g, (phi, J_phi, dphi/dt, Jdot_phi qd) in one batched evaluation.

    The batch holds q, q + i h e_k (k = 1..4) for dH/dq_k and q + i h qd for Jdot_phi qd.
    """
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    batch = np.empty((6, 4), dtype=complex)
    batch[:] = q
    batch[1:5] += 1j * _CS * np.eye(4)
    batch[5] += 1j * _CS * qd
    k = _kinematics(batch, P)
    Hb = _inertia(k, P)
    H = Hb[0].real
    dH = Hb[1:5].imag / _CS                                     # dH/dq_k
    Hdot = np.einsum("kab,k->ab", dH, qd)
    c = Hdot @ qd - 0.5 * np.einsum("a,kab,b->k", qd, dH, qd)   # Hdot qd - 1/2 d(qd'Hqd)/dq
    g = P.g0 * np.asarray(P.m) @ k.Jv[0, :, 2, :].real
    Jphi = k.Jt[0, 2].real
    dJqd = (k.Jt[5, 2].imag / _CS) @ qd
    return H, c, g, (k.tip[0, 2].real, Jphi, Jphi @ qd, dJqd)


def coriolis(q, qd, P: ArmParameters = ArmParameters()):
    """c(q, qd) = Hdot qd - 1/2 d(qd' H qd)/dq, by complex-step differentiation of H."""
    return _terms(q, qd, P)[1]


def constraint(q, qd, P: ArmParameters = ArmParameters()):
    """phi, J_phi (4,), dphi/dt and Jdot_phi qd."""
    return _terms(q, qd, P)[3]


def accelerations(q, qd, u, P: ArmParameters = ArmParameters()):
    """qdd and lambda from eq (1) with Baumgarte's eq (31)."""
    H, c, g, (phi, Jphi, phid, Jdqd) = _terms(q, qd, P)
    A = np.zeros((5, 5))
    A[:4, :4] = H
    A[:4, 4] = -Jphi
    A[4, :4] = Jphi
    b = np.empty(5)
    b[:4] = np.asarray(u) - c - g - np.asarray(P.C0) * qd
    b[4] = -Jdqd - P.gamma_f * phid - P.gamma_f ** 2 / 4 * phi
    sol = np.linalg.solve(A, b)
    return sol[:4], sol[4]


def rhs(t, s, u_of, P: ArmParameters = ArmParameters()):
    q, qd = s[:4], s[4:]
    qdd, _ = accelerations(q, qd, u_of(t, q, qd), P)
    return np.concatenate([qd, qdd])


@dataclass(frozen=True)
class ReferenceTrajectory:
    """Samples of the reference solution."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    extra: dict = field(default_factory=dict)

    def signals(self, P: ArmParameters = ArmParameters(), u_of=None) -> dict[str, np.ndarray]:
        """x, y, z, lambda, Ekin, Epot at the samples."""
        out: dict[str, list] = {k: [] for k in ("x", "y", "z", "lambda", "Ekin", "Epot")}
        for ti, q, qd in zip(self.t, self.q, self.qd):
            x, y, z = tip(q, P)
            u = u_of(ti, q, qd) if u_of else np.zeros(4)
            _, lam = accelerations(q, qd, u, P)
            for key, v in (("x", x), ("y", y), ("z", z), ("lambda", lam)):
                out[key].append(v)
            out["Ekin"].append(0.5 * qd @ inertia(q, P) @ qd)
            out["Epot"].append(potential(q, P))
        return {k: np.asarray(v) for k, v in out.items()}


def simulate(t_eval, q0=Q0, qd0=np.zeros(4), u_of=None, P: ArmParameters = ArmParameters(),
             rtol=1e-11, atol=1e-13, method="DOP853") -> ReferenceTrajectory:
    """Integrate the reference model with scipy's ``solve_ivp``.

    ``u_of(t, q, qd)`` gives the joint torques (zero when omitted).
    """
    from scipy.integrate import solve_ivp

    u_of = u_of or (lambda t, q, qd: np.zeros(4))
    t_eval = np.asarray(t_eval, dtype=float)
    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), np.concatenate([q0, qd0]), method=method,
                    t_eval=t_eval, rtol=rtol, atol=atol, args=(u_of, P))
    if not sol.success:
        raise RuntimeError(f"reference integration failed: {sol.message}")
    return ReferenceTrajectory(t=sol.t, q=sol.y[:4].T, qd=sol.y[4:].T)


def eq5_torque(q, qd, k=15.0, c=0.02, lambda_d=0.5, x_d=(0.03, 0.1212), P: ArmParameters = ArmParameters()):
    """Eq (5) evaluated on the reference model (geometric Jacobians, exact gravity)."""
    kin = _kinematics(np.asarray(q, dtype=float), P)
    Jt = kin.Jt[0]
    dx = kin.tip[0, :2] - np.asarray(x_d)
    g = P.g0 * np.asarray(P.m) @ kin.Jv[0, :, 2, :]
    return g - c * np.asarray(qd) - k * Jt[:2].T @ dx - lambda_d * Jt[2]


def simulate_eq5(t_eval, k=15.0, c=0.02, lambda_d=0.5, x_d=(0.03, 0.1212), q0=Q0, qd0=np.zeros(4),
                 P: ArmParameters = ArmParameters(), rtol=1e-10, atol=1e-12) -> ReferenceTrajectory:
    """Continuous-time closed loop of eq (5): the reference for the sampled co-simulation."""
    law = lambda t, q, qd: eq5_torque(q, qd, k, c, lambda_d, x_d, P)
    return simulate(t_eval, q0=q0, qd0=qd0, u_of=law, P=P, rtol=rtol, atol=atol, method="Radau")

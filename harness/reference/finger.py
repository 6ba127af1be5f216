"""Independent numpy/scipy model of the finger and the pivoted object (Section 3).

Written apart from ``models/FingerObject.mo`` and from :mod:`harness.systems.finger` so that the
FMU, the harness's controller model and this reference can be compared:

- joint coordinates throughout (the Modelica model uses absolute link angles);
- the finger's inertia matrix H(q) = Σ m_i J_ciᵀ J_ci + I_i j_iᵀ j_i from the centre-of-mass
  Jacobians; Coriolis/centrifugal terms Ḣq̇ − ½ ∂(q̇ᵀHq̇)/∂q by complex-step derivatives;
- the constraints Q(z), R(z) (z = (q, θ)) as plain functions: their gradient G by complex
  step, the velocity-product term ż ᵀ∇²g ż by central differences of that gradient;
- one KKT solve [M −Gᵀ; G 0] (z̈, f, λ) = (τ − c, −żᵀ∇²gż − γ ġ − γ²/4 g) per right-hand side.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

#: CONVENTIONS.md initial state: θ = 0, Y = 0.005 m, ψ3 = π/2, at rest
Q0 = np.array([-0.28244608, 0.98468568, 0.86855672])


__all__ = ["Q0", "FingerParameters", "tip_centre", "com_jacobians", "inertia", "coriolis", "constraints",
           "constraint_gradient", "accelerations", "kinetic_energy", "eq24_torque", "FingerTrajectory",
           "simulate"]


@dataclass(frozen=True)
class FingerParameters:
    l: tuple = (0.080, 0.050, 0.030)
    m: tuple = (64.24e-3, 40.15e-3, 24.09e-3)
    I_links: tuple = (3.480e-5, 0.870e-5, 0.201e-5)
    C0: tuple = (0.0, 0.0, 0.0)
    r: float = 0.010
    l_obj: float = 0.020
    O_m: tuple = (0.070, 0.110)
    I_obj: float = 1.3333e-5
    c0: float = -0.005 - 0.010 * math.pi / 2
    gamma_f: float = 1000.0

    def with_(self, **kw) -> "FingerParameters":
        return replace(self, **kw)

    def fmu_parameters(self) -> dict[str, float]:
        """The same parameters under the FMU's names."""
        out = {f"l{i + 1}": self.l[i] for i in range(3)}
        out.update({f"m{i + 1}": self.m[i] for i in range(3)})
        out.update({f"I{i + 1}": self.I_links[i] for i in range(3)})
        out.update({f"C0_{i + 1}": self.C0[i] for i in range(3)})
        out.update({"r": self.r, "l": self.l_obj, "xm": self.O_m[0], "ym": self.O_m[1], "I": self.I_obj,
                    "c0": self.c0, "gamma_f": self.gamma_f})
        return out


def _dir(a):
    return np.array([np.sin(a), np.cos(a)])


def _ddir(a):
    return np.array([np.cos(a), -np.sin(a)])


def tip_centre(q, P: FingerParameters = FingerParameters()):
    """O0 = Σ l_i (sin ψ_i, cos ψ_i) (complex-safe)."""
    psi = np.cumsum(q)
    return sum(P.l[i] * _dir(psi[i]) for i in range(3))


def com_jacobians(q, P: FingerParameters):
    """∂p_ci/∂q (2×3) of each link's centre of mass, in joint coordinates (complex-safe)."""
    psi = np.cumsum(q)
    out = []
    for i in range(3):
        J = np.zeros((2, 3), dtype=np.result_type(q, float))
        for k in range(i + 1):       # joint k moves every link from k on
            col = sum(P.l[j] * _ddir(psi[j]) for j in range(k, i)) if k < i else 0.0
            J[:, k] = col + 0.5 * P.l[i] * _ddir(psi[i])
        out.append(J)
    return out


def inertia(q, P: FingerParameters = FingerParameters()):
    """H(q) of the finger (3×3)."""
    H = 0.0
    for i, J in enumerate(com_jacobians(q, P)):
        j = np.array([1.0 if k <= i else 0.0 for k in range(3)])
        H = H + P.m[i] * J.T @ J + P.I_links[i] * np.outer(j, j)
    return H


def coriolis(q, qd, P: FingerParameters = FingerParameters(), h: float = 1e-30):
    """Ḣ q̇ − ½ ∂(q̇ᵀ H q̇)/∂q by complex-step derivatives."""
    Hdot = np.imag(inertia(q + 1j * h * qd, P)) / h
    grad = np.array([qd @ (np.imag(inertia(q + 1j * h * e, P)) / h) @ qd for e in np.eye(3)])
    return Hdot @ qd - 0.5 * grad


def constraints(z, P: FingerParameters = FingerParameters()):
    """(Q, R) of eqs (15), (18) at z = (q1, q2, q3, θ) (complex-safe), and Y of eq (17)."""
    q, th = z[:3], z[3]
    O0 = tip_centre(q, P)
    n = np.array([np.cos(th), -np.sin(th)])
    t = np.array([np.sin(th), np.cos(th)])
    D = np.array(P.O_m) - O0
    Qc = -(P.r + P.l_obj) + D @ n
    Y = -(D @ t)
    phi = math.pi + th - q.sum()
    return np.array([Qc, P.c0 + Y + P.r * phi]), Y


def constraint_gradient(z, P: FingerParameters = FingerParameters(), h: float = 1e-30):
    """G = ∂(Q, R)/∂z (2×4) by complex step."""
    return np.column_stack([np.imag(constraints(z + 1j * h * e, P)[0]) / h for e in np.eye(4)])


def _curvature(z, zd, P, eps=1e-6):
    """żᵀ ∇²g ż: derivative of G(z) ż along ż by central differences."""
    s = eps / max(np.linalg.norm(zd), 1e-300)
    if not np.any(zd):
        return np.zeros(2)
    return (constraint_gradient(z + s * zd, P) @ zd - constraint_gradient(z - s * zd, P) @ zd) / (2 * s)


def accelerations(z, zd, u, P: FingerParameters = FingerParameters()):
    """(z̈, f, λ) from one KKT solve: M z̈ = τ + Gᵀ(f, λ), g̈ + γ ġ + γ²/4 g = 0."""
    q, qd = z[:3], zd[:3]
    M = np.zeros((4, 4))
    M[:3, :3] = inertia(q, P)
    M[3, 3] = P.I_obj
    rhs_m = np.zeros(4)
    rhs_m[:3] = np.asarray(u) - np.array(P.C0) * qd - coriolis(q, qd, P)
    g, _ = constraints(z, P)
    G = constraint_gradient(z, P)
    gd = G @ zd
    gam = P.gamma_f
    K = np.zeros((6, 6))
    K[:4, :4] = M
    K[:4, 4:] = -G.T
    K[4:, :4] = G
    b = np.r_[rhs_m, -_curvature(z, zd, P) - gam * gd - gam ** 2 / 4 * g]
    sol = np.linalg.solve(K, b)
    return sol[:4], sol[4], sol[5]


def kinetic_energy(z, zd, P: FingerParameters = FingerParameters()):
    return 0.5 * zd[:3] @ inertia(z[:3], P) @ zd[:3] + 0.5 * P.I_obj * zd[3] ** 2


def eq24_torque(z, zd, beta=0.5, theta_d=0.2, c=0.005, f_d=0.5, P: FingerParameters = FingerParameters()):
    """u = −C q̇ − (∂Q/∂q)ᵀ f_d − f_d Y e − (∂R/∂q)ᵀ β Δθ (eq 24); β = 0 is eq (29)."""
    G = constraint_gradient(z, P)
    _, Y = constraints(z, P)
    return -c * zd[:3] - G[0, :3] * f_d - f_d * np.real(Y) * np.ones(3) - G[1, :3] * beta * (z[3] - theta_d)


@dataclass(frozen=True)
class FingerTrajectory:
    t: np.ndarray
    z: np.ndarray        #: (n, 4): q1..q3, θ
    zd: np.ndarray       #: (n, 4)

    def signals(self, P: FingerParameters = FingerParameters(), u_of=None) -> dict[str, np.ndarray]:
        """Q, R, Y, f, λ, Ekin along the trajectory (u_of(t, z, zd) as in :func:`simulate`)."""
        out: dict[str, list] = {k: [] for k in ("Q", "R", "Y", "f", "lambda", "Ekin")}
        for t, z, zd in zip(self.t, self.z, self.zd):
            u = np.zeros(3) if u_of is None else u_of(t, z, zd)
            (Qv, Rv), Y = constraints(z, P)
            _, f, lam = accelerations(z, zd, u, P)
            for k, v in zip(out, (Qv, Rv, Y, f, lam, kinetic_energy(z, zd, P))):
                out[k].append(float(np.real(v)))
        return {k: np.array(v) for k, v in out.items()}


def simulate(t_eval, q0=Q0, qd0=np.zeros(3), theta0=0.0, thetad0=0.0, u_of=None,
             P: FingerParameters = FingerParameters(), rtol=1e-10, atol=1e-13, method="DOP853") -> FingerTrajectory:
    """Integrate the constrained dynamics in continuous time; ``u_of(t, z, zd)`` gives u."""
    from scipy.integrate import solve_ivp

    def rhs(t, s):
        z, zd = s[:4], s[4:]
        u = np.zeros(3) if u_of is None else u_of(t, z, zd)
        zdd, _, _ = accelerations(z, zd, u, P)
        return np.r_[zd, zdd]

    s0 = np.r_[q0, theta0, qd0, thetad0]
    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), s0, t_eval=t_eval, rtol=rtol, atol=atol, method=method)
    if not sol.success:
        raise RuntimeError(f"reference integration failed: {sol.message}")
    return FingerTrajectory(sol.t, sol.y[:4].T, sol.y[4:].T)

"""Monte-Carlo sampling of the handwriting robot around the reference state (Theorem 1).

Two readings of the neighbourhood, named by the study's ``[sampling] set``:

``"theorem"`` (the default)
    N_6(δ) ∩ N^8(r) as eqs (11) and (13) write them, around the reference state (q⁰, 0) ∈ M1:
    N^8(r) = {½q̇ᵀH(q)q̇ + ½ΔqᵀH(q)Δq ≤ r²}, Δq = q − q⁰ (eq 11) and
    N_6(δ) = {φ(q) = 0, J_φq̇ = 0, E = ½q̇ᵀHq̇ + ½ΔxᵀKΔx ≤ δ²} (eq 13). q⁰ is the state of
    M1 (pen at x_d on the paper, at rest) nearest the base posture in the H-metric
    (:func:`reference_state`). A joint offset along a direction of the tangent space of φ = 0,
    uniform along the ray up to the boundary of both sets (so that no sample is rejected when
    δ or r is small), projected onto φ = 0; q̇ is uniform in the ellipsoid ½q̇ᵀHq̇ ≤ (what
    both sets leave) within the 3-dimensional tangent space J_φq̇ = 0. Every sample is
    checked against both sets exactly.
``"euclidean"``
    the first reading: a joint offset uniform in the Euclidean ball of radius r [rad] around the
    base posture q(0), projected onto φ = 0, and a tangent velocity with E(0) ≤ δ² (δ = ε0 of
    Table 2 read as the radius of N_6), the kinetic share uniform in [0, budget].

Optional plant, controller-model and gain perturbations and a log-uniform communication step
apply to both.
"""
from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np

from harness.plugin import draw_step, ray_boundary
from harness.reference import handwriting as hw
from harness.reference.handwriting import ArmParameters
from harness.systems.handwriting.scenario import Scenario

__all__ = ["project_to_constraint", "reference_state", "set_energies", "set_measures", "SETS", "sample",
           "scenario_of", "batchable"]


def _plant(spec, rng):

    P = ArmParameters()
    m = np.array(P.m)
    if spec.plant_mass_rel:
        m = m * (1 + rng.uniform(-spec.plant_mass_rel, spec.plant_mass_rel, 4))
    l = np.array(P.l)
    if spec.plant_length_rel:
        l[1:] *= 1 + rng.uniform(-spec.plant_length_rel, spec.plant_length_rel, 3)
    C0 = tuple(spec.base.plant.get(f"C0_{i}", 0.0) for i in range(1, 5))
    return P.with_(m=tuple(m), l=tuple(l), C0=C0)


#: whether :func:`project_to_constraint` evaluates φ and J_φ in scalar arithmetic (the same
#: numbers as :func:`harness.reference.handwriting.constraint_position`, 50 times faster)
SCALAR_PHI = True


def _phi_scalar(q: np.ndarray, P) -> tuple[float, np.ndarray] | None:
    """(φ(q), J_φ(q)) as :func:`~harness.reference.handwriting.constraint_position` computes
    them, operation for operation on the real parts (its imaginary parts are zero), with
    ``math`` instead of NumPy's complex functions; None where a zero could carry a sign
    that a Newton step would see (a joint angle or a J_φ entry exactly 0), so that the
    caller takes the array path there. J_φ[0] is 0: the pen's height does not depend on the
    base yaw (eq 3); NumPy may give it as -0.0, which moves no q[0] ≠ 0."""
    q0, q1, q2, q3 = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    if q0 == 0.0 or q1 == 0.0 or q2 == 0.0 or q3 == 0.0:
        return None
    l0, l1, l2, l3 = P.l
    p2 = q1 + q2                                   # absolute pitch angles, cumulated as np.cumsum does
    p3 = p2 + q3
    s1, s2, s3 = math.sin(q1), math.sin(p2), math.sin(p3)
    sq, cq = math.sin(q0), math.cos(q0)
    dx, dy = sq, -cq                               # reach direction d (eq 3)
    x1, y1 = l1 * (s1 * dx), l1 * (s1 * dy)        # joints 3, 4 and the tip, from link vectors l_i e_i
    x2, y2 = x1 + l2 * (s2 * dx), y1 + l2 * (s2 * dy)
    x3, y3 = x2 + l3 * (s3 * dx), y2 + l3 * (s3 * dy)
    phi = l0 + ((l1 * math.cos(q1) + l2 * math.cos(p2)) + l3 * math.cos(p3))      # the tip's height z
    J = (cq * y3 - sq * x3, cq * (y3 - y1) - sq * (x3 - x1), cq * (y3 - y2) - sq * (x3 - x2))
    if 0.0 in J:
        return None
    return phi, np.array((0.0, *J))


def project_to_constraint(q, P, iters: int = 30) -> np.ndarray:
    """Minimum-norm Newton steps onto φ(q) = 0."""

    q = np.array(q, dtype=float)
    for _ in range(iters):
        fast = _phi_scalar(q, P) if SCALAR_PHI else None
        phi, J = fast if fast is not None else hw.constraint_position(q, P)
        if abs(phi) < 1e-14:
            break
        q -= J * phi / (J @ J)
    return q


def reference_state(q_start, x_d, P, iters: int = 50) -> np.ndarray:
    """The state of M1 (x(q) = x_d, φ(q) = 0) nearest ``q_start`` in the H(q)-metric: Newton
    steps of least H-norm on the three constraints (eq 10), from ``q_start`` (cached: every
    sample of a study asks for the same one)."""
    return np.array(_reference_state(tuple(map(float, q_start)), tuple(map(float, x_d)), P, iters))


@functools.lru_cache(maxsize=64)
def _reference_state(q_start: tuple, x_d: tuple, P, iters: int) -> tuple:

    q = np.array(q_start, dtype=float)
    for _ in range(iters):
        c = hw.tip(q, P) - np.array([x_d[0], x_d[1], 0.0])
        if np.abs(c).max() < 1e-15:
            break
        J = hw.jacobian_tip(q, P)
        Hi = np.linalg.inv(hw.inertia(q, P))
        q -= Hi @ J.T @ np.linalg.solve(J @ Hi @ J.T, c)
    return tuple(q)


def set_energies(q, qd, q_ref, k, x_d, P) -> tuple[float, float]:
    """(E, ½q̇ᵀHq̇ + ½ΔqᵀHΔq): E of eq (13) and the quantity of eq (11) at (q, q̇)."""

    H = hw.inertia(q, P)
    dx = hw.tip(q, P)[:2] - np.asarray(x_d)
    dq = np.asarray(q) - q_ref
    return float(0.5 * qd @ H @ qd + 0.5 * k * dx @ dx), float(0.5 * qd @ H @ qd + 0.5 * dq @ H @ dq)


def set_measures(q, qd, q_ref, k, x_d, P) -> tuple[float, float]:
    """(√E, √(½q̇ᵀHq̇ + ½ΔqᵀHΔq)): the smallest δ and r whose N_6(δ) ∩ N^8(r) hold (q, q̇)."""
    E, n8 = set_energies(q, qd, q_ref, k, x_d, P)
    return math.sqrt(E), math.sqrt(n8)


def _theorem_state(spec, rng, P, k, xd, max_tries):
    """(q, q̇, tries) in N_6(δ) ∩ N^8(r) of eqs (11), (13), around the reference state q⁰.

    A direction d in the tangent space of φ = 0 at q⁰, uniform in the H(q⁰)-metric; the
    largest ρ_max along it whose projection onto φ = 0 still has ½ΔqᵀHΔq ≤ r² and
    ½kΔx² ≤ δ² (bisection); the offset ρ = ρ_max u^(1/3) (uniform along each ray of the
    3-dimensional set), projected onto φ = 0; then q̇ uniform in the kinetic ellipsoid of
    what both sets leave. Every sample is checked against both sets as written.
    """

    q_ref = reference_state(spec.base.q0, xd, P)
    _, J0, _, _ = hw.constraint(q_ref, np.zeros(4), P)
    B = np.linalg.svd(J0[None, :])[2][1:].T                   # orthonormal basis of J_φ(q⁰) d = 0
    L = np.linalg.cholesky(B.T @ hw.inertia(q_ref, P) @ B)

    def measures(rho, d):
        q = project_to_constraint(q_ref + rho * d, P)
        dq = q - q_ref
        x, H = hw.tip_and_inertia(q, P)
        dx = x[:2] - xd
        return q, 0.5 * dq @ H @ dq, 0.5 * k * dx @ dx      # eq (11), eq (13) at q̇ = 0

    def inside(rho, d):
        _, a, e = measures(rho, d)
        return a <= spec.r ** 2 and e <= spec.delta ** 2

    for tries in range(1, max_tries + 1):
        w = rng.normal(size=3)
        d = B @ np.linalg.solve(L.T, w / np.linalg.norm(w))    # ½ dᵀH(q⁰)d = ½
        lo = ray_boundary(lambda rho: inside(rho, d), 2.0 * math.sqrt(2.0) * spec.r)
        q, pos_r, pos_e = measures(lo * rng.uniform() ** (1 / 3), d)
        budget = min(spec.r ** 2 - pos_r, spec.delta ** 2 - pos_e)
        if budget <= 0:
            continue
        H = hw.inertia(q, P)
        _, J, _, _ = hw.constraint(q, np.zeros(4), P)
        v = rng.normal(size=4)
        v -= J * (J @ v) / (J @ J)                                                   # J_φ q̇ = 0
        ek = budget * rng.uniform() ** (2 / 3)                  # uniform in the 3-dim kinetic ellipsoid
        return q, v * math.sqrt(2 * ek / (v @ H @ v)), tries
    raise ValueError(f"no state in N_6({spec.delta}) ∩ N^8({spec.r}) after {max_tries} tries")


def _euclidean_state(spec, rng, P, k, xd, max_tries):
    """(q, q̇, tries): a Euclidean joint ball of radius r around q(0), projected on φ = 0, E(0) ≤ δ²."""

    q0 = np.asarray(spec.base.q0, dtype=float)
    for tries in range(1, max_tries + 1):
        d = rng.normal(size=4)
        d /= np.linalg.norm(d)
        q = project_to_constraint(q0 + spec.r * rng.uniform() ** 0.25 * d, P)        # uniform in the ball
        if np.linalg.norm(q - q0) > 2 * spec.r:
            continue
        dx = hw.tip(q, P)[:2] - xd
        budget = spec.delta ** 2 - 0.5 * k * dx @ dx                                  # N_6(δ): E ≤ δ²
        if budget <= 0:
            continue
        _, J, _, _ = hw.constraint(q, np.zeros(4), P)
        v = rng.normal(size=4)
        v -= J * (J @ v) / (J @ J)                                                   # J_φ q̇ = 0
        ek = rng.uniform() * budget
        H = hw.inertia(q, P)
        return q, v * math.sqrt(2 * ek / (v @ H @ v)), tries
    raise ValueError(f"no state in N_6({spec.delta}) ∩ N^8({spec.r}) after {max_tries} tries")


SETS = {"theorem": _theorem_state, "euclidean": _euclidean_state}


def sample(spec, i: int, max_tries: int = 100) -> dict:
    """Sample ``i`` of the study in its ``set`` on φ = 0: the same (seed, i) always gives the same row."""
    rng = np.random.default_rng([spec.seed, i])
    base = spec.base
    P = _plant(spec, rng)
    model_m = (np.array(base.controller.m) * (1 + rng.uniform(-spec.model_mass_rel, spec.model_mass_rel, 4))
               if spec.model_mass_rel else np.array(base.controller.m))
    gk = 1 + rng.uniform(-spec.gain_rel, spec.gain_rel, 2) if spec.gain_rel else np.ones(2)
    k, c = base.controller.k * gk[0], base.controller.c * gk[1]
    h = draw_step(spec, rng, base.step)
    xd = np.array(base.target())
    try:
        q, qd, tries = SETS[spec.set](spec, rng, P, k, xd, max_tries)
    except ValueError as exc:
        raise ValueError(f"sample {i}: {exc}") from None
    E0, n8 = set_energies(q, qd, reference_state(base.q0, xd, P), k, xd, P)
    row = {"run_id": i, "seed": spec.seed, "tries": tries, "h": h, "k": k, "c": c,
           "E0": E0, "dq_norm": float(np.linalg.norm(q - np.asarray(base.q0))),
           "delta_of": math.sqrt(E0), "r_of": math.sqrt(n8)}
    row.update({f"q0_{j + 1}": float(q[j]) for j in range(4)})
    row.update({f"qd0_{j + 1}": float(qd[j]) for j in range(4)})
    row.update({f"plant_m{j + 1}": float(P.m[j]) for j in range(4)})
    row.update({f"plant_l{j + 1}": float(P.l[j]) for j in range(4)})
    row.update({f"model_m{j + 1}": float(model_m[j]) for j in range(4)})
    return row


def scenario_of(spec, row: dict) -> Scenario:
    """The scenario of one sample row."""
    base = spec.base
    plant = dict(base.plant)
    plant.update({f"m{j}": row[f"plant_m{j}"] for j in range(1, 5)})
    plant.update({f"l{j}": row[f"plant_l{j}"] for j in range(1, 5)})
    ctl = replace(base.controller, k=row["k"], c=row["c"], m=tuple(row[f"model_m{j}"] for j in range(1, 5)),
                  x_d=tuple(base.target()))
    h = row["h"]
    n = max(1, round(base.horizon / h))
    return replace(base, name=f"{spec.name}#{row['run_id']}", controller=ctl, plant=plant, step=h,
                   horizon=n * h, record_every=max(1, round(base.record_every * base.step / h)),
                   q0=tuple(row[f"q0_{j}"] for j in range(1, 5)), qd0=tuple(row[f"qd0_{j}"] for j in range(1, 5)))


def batchable(spec) -> bool:
    """Eq (5) runs of one step can go in lockstep batches."""
    return spec.batch_size > 1 and spec.base.controller.law == "eq5" and spec.step_range is None

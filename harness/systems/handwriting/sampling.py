"""Monte-Carlo sampling of the handwriting robot around the reference state (Theorem 1).

Samples initial states in N_6(δ) ∩ N^8(r) that satisfy φ(q) = 0 exactly: a joint
perturbation uniform in a ball of radius r around q(0), projected onto φ = 0 (Newton), a
velocity with J_φ q̇ = 0 scaled so that E(0) ≤ δ², and optional plant, controller-model and
gain perturbations and a log-uniform communication step.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .scenario import Scenario


def _plant(spec, rng):
    from ...reference.handwriting import ArmParameters

    P = ArmParameters()
    m = np.array(P.m) * (1 + rng.uniform(-spec.plant_mass_rel, spec.plant_mass_rel, 4)) if spec.plant_mass_rel else np.array(P.m)
    l = np.array(P.l)
    if spec.plant_length_rel:
        l[1:] *= 1 + rng.uniform(-spec.plant_length_rel, spec.plant_length_rel, 3)
    C0 = tuple(spec.base.plant.get(f"C0_{i}", 0.0) for i in range(1, 5))
    return P.with_(m=tuple(m), l=tuple(l), C0=C0)


def project_to_constraint(q, P, iters: int = 30) -> np.ndarray:
    """Minimum-norm Newton steps onto φ(q) = 0."""
    from ...reference import handwriting as hw

    q = np.array(q, dtype=float)
    for _ in range(iters):
        phi, J, _, _ = hw.constraint(q, np.zeros(4), P)
        if abs(phi) < 1e-14:
            break
        q -= J * phi / (J @ J)
    return q


def sample(spec, i: int, max_tries: int = 100) -> dict:
    """Sample ``i`` of the study in N_6(δ) ∩ N^8(r) on φ = 0: the same (seed, i) always gives the same row."""
    from ...reference import handwriting as hw

    rng = np.random.default_rng([spec.seed, i])
    base = spec.base
    P = _plant(spec, rng)
    model_m = (np.array(base.controller.m) * (1 + rng.uniform(-spec.model_mass_rel, spec.model_mass_rel, 4))
               if spec.model_mass_rel else np.array(base.controller.m))
    gk = 1 + rng.uniform(-spec.gain_rel, spec.gain_rel, 2) if spec.gain_rel else np.ones(2)
    k, c = base.controller.k * gk[0], base.controller.c * gk[1]
    h = (float(np.exp(rng.uniform(np.log(spec.step_range[0]), np.log(spec.step_range[1]))))
         if spec.step_range else base.step)
    xd = np.array(base.target())
    q0 = np.asarray(base.q0, dtype=float)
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
        qd = v * math.sqrt(2 * ek / (v @ H @ v))
        break
    else:
        raise ValueError(f"sample {i}: no state in N_6({spec.delta}) ∩ N^8({spec.r}) after {max_tries} tries")
    row = {"run_id": i, "seed": spec.seed, "tries": tries, "h": h, "k": k, "c": c,
           "E0": float(0.5 * qd @ H @ qd + 0.5 * k * dx @ dx), "dq_norm": float(np.linalg.norm(q - q0))}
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

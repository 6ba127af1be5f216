"""Monte-Carlo sampling of the finger and the pivoted object (Section 3).

A sample draws (q, θ) in a ball of radius r around the base state, projects it onto
Q = R = 0 (minimum-norm Newton, c0 of the base state kept), draws (q̇, θ̇) tangent to both
constraints and scales it so that V(0) of eq (27) ≤ δ².
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .scenario import FingerScenario


def _finger_parameters(spec, rng):
    from ...reference.finger import FingerParameters

    base = spec.base
    pm = base.plant_model()
    P = FingerParameters(l=pm.l, r=pm.r, l_obj=pm.l_obj, O_m=pm.O_m,
                         c0=pm.rolling_constant(base.q0, base.theta0),
                         C0=tuple(base.plant.get(f"C0_{i}", 0.0) for i in (1, 2, 3)))
    if spec.plant_mass_rel:
        a = spec.plant_mass_rel
        P = P.with_(m=tuple(np.array(P.m) * (1 + rng.uniform(-a, a, 3))), I_obj=P.I_obj * (1 + rng.uniform(-a, a)))
    if spec.plant_length_rel:
        P = P.with_(l=tuple(np.array(P.l) * (1 + rng.uniform(-spec.plant_length_rel, spec.plant_length_rel, 3))))
    return P


def project_to_contact(z, P, iters: int = 30) -> np.ndarray:
    """Minimum-norm Newton steps in z = (q, θ) onto Q = 0 and R = 0 (eqs 15, 18), c0 fixed."""
    from ...reference import finger as fr

    z = np.array(z, dtype=float)
    for _ in range(iters):
        g, _ = fr.constraints(z, P)
        if np.abs(g).max() < 1e-15:
            break
        G = fr.constraint_gradient(z, P)
        z -= G.T @ np.linalg.solve(G @ G.T, g)
    return z


def sample(spec, i: int, max_tries: int = 100) -> dict:
    """Finger sample: (q, θ) in a ball of radius r around the base state, projected onto
    Q = R = 0 with the base's c0; (q̇, θ̇) tangent to both constraints (Q̇ = Ṙ = 0); V(0) of
    eq (27) at most δ² (the kinetic share drawn uniformly from what the position leaves)."""
    from ...reference import finger as fr

    rng = np.random.default_rng([spec.seed, i])
    base = spec.base
    P = _finger_parameters(spec, rng)
    g0 = base.gains()
    gk = 1 + rng.uniform(-spec.gain_rel, spec.gain_rel, 2) if spec.gain_rel else np.ones(2)
    c, beta = base.controller.c * gk[0], base.controller.beta * gk[1]
    beta_eff = 0.0 if base.controller.law == "eq29" else beta
    h = (float(np.exp(rng.uniform(np.log(spec.step_range[0]), np.log(spec.step_range[1]))))
         if spec.step_range else base.step)
    z0 = np.r_[base.q0, base.theta0]
    for tries in range(1, max_tries + 1):
        d = rng.normal(size=4)
        d /= np.linalg.norm(d)
        z = project_to_contact(z0 + spec.r * rng.uniform() ** 0.25 * d, P)
        g, Y = fr.constraints(z, P)
        if np.linalg.norm(z - z0) > 2 * spec.r or np.abs(g).max() > 1e-12:
            continue
        Y = float(np.real(Y))
        pot = 0.5 * beta_eff * P.l_obj * (z[3] - g0.theta_d) ** 2 + 0.5 * g0.f_d / P.r * Y ** 2
        budget = spec.delta ** 2 - pot
        if budget <= 0:
            continue
        G = fr.constraint_gradient(z, P)
        v = rng.normal(size=4)
        v -= G.T @ np.linalg.solve(G @ G.T, G @ v)                  # Q̇ = Ṙ = 0
        ek = rng.uniform() * budget
        zd = v * math.sqrt(2 * ek / (2 * fr.kinetic_energy(z, v, P)))
        break
    else:
        raise ValueError(f"sample {i}: no state with V(0) <= {spec.delta}^2 within r = {spec.r} after {max_tries} tries")
    row = {"run_id": i, "seed": spec.seed, "tries": tries, "h": h, "c": c, "beta": beta,
           "V0": float(fr.kinetic_energy(z, zd, P) + pot), "dz_norm": float(np.linalg.norm(z - z0)),
           "theta0": float(z[3]), "thetad0": float(zd[3]), "Y0": Y}
    row.update({f"q0_{j + 1}": float(z[j]) for j in range(3)})
    row.update({f"qd0_{j + 1}": float(zd[j]) for j in range(3)})
    row.update({f"plant_m{j + 1}": float(P.m[j]) for j in range(3)})
    row.update({f"plant_l{j + 1}": float(P.l[j]) for j in range(3)})
    row["plant_I"] = float(P.I_obj)
    return row


def scenario_of(spec, row: dict) -> FingerScenario:
    base = spec.base
    plant = dict(base.plant)
    plant.update({f"m{j}": row[f"plant_m{j}"] for j in (1, 2, 3)})
    plant.update({f"l{j}": row[f"plant_l{j}"] for j in (1, 2, 3)})
    plant["I"] = row["plant_I"]
    ctl = replace(base.controller, c=row["c"], beta=row["beta"])
    h = row["h"]
    n = max(1, round(base.horizon / h))
    return replace(base, name=f"{spec.name}#{row['run_id']}", controller=ctl, plant=plant, step=h,
                   horizon=n * h, record_every=max(1, round(base.record_every * base.step / h)),
                   q0=tuple(row[f"q0_{j}"] for j in (1, 2, 3)), qd0=tuple(row[f"qd0_{j}"] for j in (1, 2, 3)),
                   theta0=row["theta0"], thetad0=row["thetad0"])

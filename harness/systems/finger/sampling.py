"""Monte-Carlo sampling of the finger and the pivoted object (Section 3).

Two neighbourhoods, named by the study's ``[sampling] set`` (z = (q, θ), c0 of the base kept):

``"theorem"`` (the default)
    the sets of Theorem 1 carried over to V of eq (27): N_V(δ) = {Q = R = 0, Q̇ = Ṙ = 0,
    V ≤ δ²} ∩ N^M(r) = {½żᵀMż + ½ΔzᵀMΔz ≤ r²}, M(z) = diag(H(q), I) and Δz = z − z⁰ from
    the reference state z⁰: θ = θ_d (θ(0) for eq 29), Y = 0, on Q = R = 0, at rest.
    Δz along a direction of the tangent space of Q = R = 0, uniform along the ray up to the
    boundary of both sets, projected onto Q = R = 0; ż uniform in the kinetic ellipsoid of
    what both sets leave, within the 2-dimensional tangent space.
``"euclidean"``
    (q, θ) in a Euclidean ball of radius r around the base state, projected onto Q = R = 0,
    ż tangent to both constraints with V(0) ≤ δ² (the kinetic share uniform).
"""
from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np

from harness.plugin import draw_step, ray_boundary
from harness.reference import finger as fr
from harness.reference.finger import FingerParameters
from harness.systems.finger.scenario import FingerScenario

__all__ = ["project_to_contact", "reference_state", "SETS", "sample", "scenario_of"]


def _finger_parameters(spec, rng):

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

    z = np.array(z, dtype=float)
    for _ in range(iters):
        g, _ = fr.constraints(z, P)
        if np.abs(g).max() < 1e-15:
            break
        G = fr.constraint_gradient(z, P)
        z -= G.T @ np.linalg.solve(G @ G.T, g)
    return z


def reference_state(base, P, iters: int = 50) -> np.ndarray:
    """z⁰ = (q, θ_ref) on Q = R = 0 with Y = 0, θ_ref = θ_d (θ(0) when β = 0), from the base q(0)
    (cached: every sample of a study asks for the same one)."""
    g = base.gains()
    th = g.theta_d if g.beta > 0 else base.theta0
    return np.array(_reference_state(tuple(map(float, base.q0)), float(th), P, iters))


@functools.lru_cache(maxsize=64)
def _reference_state(q0: tuple, th: float, P, iters: int) -> tuple:

    q = np.array(q0, dtype=float)

    def F(qq):
        c, Y = fr.constraints(np.r_[qq, th], P)
        return np.r_[c, Y]

    for _ in range(iters):
        f = F(q)
        if np.abs(f).max() < 1e-15:
            break
        J = np.column_stack([np.imag(F(q + 1j * 1e-30 * e)) / 1e-30 for e in np.eye(3)])
        q -= np.linalg.solve(J, np.real(f))
    return tuple(np.r_[q, th])


def _metric(z, P) -> np.ndarray:

    M = np.zeros((4, 4))
    M[:3, :3] = fr.inertia(z[:3], P)
    M[3, 3] = P.I_obj
    return M


def _potential(z, P, g0, beta_eff) -> tuple[float, float]:
    """(½βlΔθ² + ½(f_d/r)Y², Y) at z on the contact."""

    _, Y = fr.constraints(z, P)
    Y = float(np.real(Y))
    return 0.5 * beta_eff * P.l_obj * (z[3] - g0.theta_d) ** 2 + 0.5 * g0.f_d / P.r * Y ** 2, Y


def _theorem_state(spec, rng, P, g0, beta_eff, max_tries):
    """(z, ż, tries) in N_V(δ) ∩ N^M(r): a direction in the tangent space of Q = R = 0 at z⁰,
    uniform in the M(z⁰)-metric, the offset uniform along the ray up to the boundary of both
    sets (bisection), projected onto Q = R = 0; ż uniform in the kinetic ellipsoid of what the
    sets leave (2-dimensional tangent space)."""

    z_ref = reference_state(spec.base, P)
    B = np.linalg.svd(fr.constraint_gradient(z_ref, P))[2][2:].T      # basis of G(z⁰) d = 0
    L = np.linalg.cholesky(B.T @ _metric(z_ref, P) @ B)

    def measures(rho, d):
        z = project_to_contact(z_ref + rho * d, P)
        g, _ = fr.constraints(z, P)
        dz = z - z_ref
        pot, _ = _potential(z, P, g0, beta_eff)
        return z, float(np.abs(g).max()), 0.5 * dz @ _metric(z, P) @ dz, pot

    def inside(rho, d):
        _, g, a, e = measures(rho, d)
        return g <= 1e-12 and a <= spec.r ** 2 and e <= spec.delta ** 2

    for tries in range(1, max_tries + 1):
        w = rng.normal(size=2)
        d = B @ np.linalg.solve(L.T, w / np.linalg.norm(w))
        lo = ray_boundary(lambda rho: inside(rho, d), 2.0 * math.sqrt(2.0) * spec.r)
        z, g, pos_r, pot = measures(lo * rng.uniform() ** 0.5, d)
        budget = min(spec.r ** 2 - pos_r, spec.delta ** 2 - pot)
        if budget <= 0 or g > 1e-12:
            continue
        G = fr.constraint_gradient(z, P)
        v = rng.normal(size=4)
        v -= G.T @ np.linalg.solve(G @ G.T, G @ v)                  # Q̇ = Ṙ = 0
        ek = budget * rng.uniform()                                 # uniform in the 2-dim kinetic ellipsoid
        return z, v * math.sqrt(2 * ek / (2 * fr.kinetic_energy(z, v, P))), tries
    raise ValueError(f"no state with V(0) <= {spec.delta}^2 in N^M({spec.r}) after {max_tries} tries")


def _euclidean_state(spec, rng, P, g0, beta_eff, max_tries):

    base = spec.base
    z0 = np.r_[base.q0, base.theta0]
    for tries in range(1, max_tries + 1):
        d = rng.normal(size=4)
        d /= np.linalg.norm(d)
        z = project_to_contact(z0 + spec.r * rng.uniform() ** 0.25 * d, P)
        g, _ = fr.constraints(z, P)
        if np.linalg.norm(z - z0) > 2 * spec.r or np.abs(g).max() > 1e-12:
            continue
        pot, _ = _potential(z, P, g0, beta_eff)
        budget = spec.delta ** 2 - pot
        if budget <= 0:
            continue
        G = fr.constraint_gradient(z, P)
        v = rng.normal(size=4)
        v -= G.T @ np.linalg.solve(G @ G.T, G @ v)                  # Q̇ = Ṙ = 0
        ek = rng.uniform() * budget
        return z, v * math.sqrt(2 * ek / (2 * fr.kinetic_energy(z, v, P))), tries
    raise ValueError(f"no state with V(0) <= {spec.delta}^2 within r = {spec.r} after {max_tries} tries")


SETS = {"theorem": _theorem_state, "euclidean": _euclidean_state}


def sample(spec, i: int, max_tries: int = 100) -> dict:
    """Finger sample ``i`` in the study's ``set`` (see the module), on Q = R = 0 with Q̇ = Ṙ = 0."""

    rng = np.random.default_rng([spec.seed, i])
    base = spec.base
    P = _finger_parameters(spec, rng)
    g0 = base.gains()
    gk = 1 + rng.uniform(-spec.gain_rel, spec.gain_rel, 2) if spec.gain_rel else np.ones(2)
    c, beta = base.controller.c * gk[0], base.controller.beta * gk[1]
    beta_eff = 0.0 if base.controller.law == "eq29" else beta
    h = draw_step(spec, rng, base.step)
    try:
        z, zd, tries = SETS[spec.set](spec, rng, P, g0, beta_eff, max_tries)
    except ValueError as exc:
        raise ValueError(f"sample {i}: {exc}") from None
    pot, Y = _potential(z, P, g0, beta_eff)
    dz = z - reference_state(base, P)
    ek = fr.kinetic_energy(z, zd, P)
    row = {"run_id": i, "seed": spec.seed, "tries": tries, "h": h, "c": c, "beta": beta,
           "V0": float(ek + pot), "dz_norm": float(np.linalg.norm(z - np.r_[base.q0, base.theta0])),
           "delta_of": float(math.sqrt(ek + pot)), "r_of": float(math.sqrt(ek + 0.5 * dz @ _metric(z, P) @ dz)),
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

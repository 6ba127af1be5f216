"""Energy balance of the plant (eq 2) and the constraint held by Baumgarte's method."""
from __future__ import annotations

import numpy as np
import pytest
from plant_helpers import QD, Q, U, run_cs
from scipy.integrate import solve_ivp

from harness.fmi.fmu import FMU
from harness.reference import handwriting as hw


@pytest.mark.parametrize("version", (2, 3))
def test_free_motion_conserves_total_energy(handwriting_fmus, version):
    """u = 0, C0 = 0: the arm falls with the pen on the paper; Ekin + P stays constant."""
    ts, X, y = run_cs(handwriting_fmus[version], 1.0, 1e-3, lambda t: np.zeros(4), tolerance=1e-11)
    E = y["Ekin"] + y["Epot"]
    assert y["Ekin"].max() > 0.5 * y["Epot"][0]            # it really moved
    assert np.abs(E - E[0]).max() / abs(E[0]) < 1e-7
    assert np.abs(y["z"]).max() < 1e-9


@pytest.mark.parametrize("version", (2, 3))
def test_gravity_compensated_motion_conserves_kinetic_energy(handwriting_fmus, version):
    """u = g(q) fed back continuously (Model Exchange, scipy integrates): Ekin is constant."""
    q0 = hw.Q0
    _, J, _, _ = hw.constraint(q0, np.zeros(4))
    v = np.array([1.0, -0.5, 0.8, 0.6])
    qd0 = v - J * (J @ v) / (J @ J)
    with FMU(handwriting_fmus[version]) as fmu:
        inst = fmu.instantiate("ME")
        try:
            inst.setup(values=dict(zip(Q + QD, [*q0, *qd0])))
            vu = fmu.vrs(U)
            vy = fmu.vrs(["Ekin", "z"])

            nx = len(fmu.model_description.derivatives)      # q, qd and the work integrals W_in, ...
            assert nx == 15

            def f(t, x):
                inst.set_time(t)
                inst.set_states(x)
                inst.set(vu, hw.gravity(x[:4]))
                return inst.derivatives(nx)

            x0 = inst.states(nx)
            sol = solve_ivp(f, (0, 1.0), x0, method="DOP853", rtol=1e-12, atol=1e-14,
                            t_eval=np.linspace(0, 1, 201))
            assert sol.success
            ek, zs = [], []
            for t, x in zip(sol.t, sol.y.T):
                f(t, x)
                e, z = inst.get(vy)
                ek.append(e)
                zs.append(z)
        finally:
            inst.free()
    ek = np.asarray(ek)
    assert np.ptp(sol.y[1]) > 0.05                          # the arm moved
    assert np.abs(ek - ek[0]).max() / ek[0] < 1e-7
    assert np.abs(zs).max() < 1e-9


def test_joint_damping_dissipates(handwriting_fmus):
    C0 = {f"C0_{i}": 2e-4 for i in range(1, 5)}
    ts, X, y = run_cs(handwriting_fmus[2], 1.0, 1e-3, lambda t: np.zeros(4), tolerance=1e-10, values=C0)
    E = y["Ekin"] + y["Epot"]
    assert np.all(np.diff(E) <= 1e-12 * abs(E[0]))       # non-increasing
    assert E[-1] < E[0] * (1 - 1e-3)                       # and really decreasing
    # eq (2): dE/dt = -qd' C0 qd, integrated with the trapezoidal rule
    qd = X[:, 4:]
    P = 2e-4 * (qd ** 2).sum(axis=1)
    dissipated = np.concatenate([[0], np.cumsum(0.5 * (P[1:] + P[:-1]) * np.diff(ts))])
    assert np.abs(E - E[0] + dissipated).max() < 1e-3 * abs(E[0] - E[-1])

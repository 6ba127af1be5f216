"""The handwriting-robot FMUs against the independent numpy/scipy model of the same equations."""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from plant_helpers import QD, Q, U, rel_err, run_cs

from harness.reference import handwriting as hw

T_END = 0.3
G0 = hw.gravity(hw.Q0)
# a few constant torque inputs: gravity hold of the start posture plus small torques
CASES = {
    "hold": np.zeros(4),
    "push": np.array([1e-3, -2e-3, 1e-3, 5e-4]),
    "twist": np.array([-2e-3, 1e-3, 2e-3, -1e-3]),
}


@lru_cache(maxsize=None)
def reference(case: str, t_end: float = T_END, n: int = 301):
    u = G0 + CASES[case]
    t = np.linspace(0.0, t_end, n)
    ref = hw.simulate(t, u_of=lambda t, q, qd: u, rtol=1e-10, atol=1e-13)
    return t, np.column_stack([ref.q, ref.qd])


@pytest.mark.parametrize("version", (2, 3))
@pytest.mark.parametrize("case", sorted(CASES))
def test_cs_do_step_matches_reference(handwriting_fmus, version, case):
    t, R = reference(case)
    u = G0 + CASES[case]
    ts, X, _ = run_cs(handwriting_fmus[version], T_END, 1e-3, lambda t: u)
    assert np.allclose(ts, t)
    assert rel_err(X, R) < 1e-6


@pytest.mark.parametrize("version", (2, 3))
@pytest.mark.parametrize("case", sorted(CASES))
def test_me_with_fmpy_cvode_matches_reference(handwriting_fmus, version, case):
    import fmpy

    t, R = reference(case)
    u = G0 + CASES[case]
    inp = np.array([(0.0, *u), (1.0, *u)], dtype=[("time", float)] + [(n, float) for n in U])
    res = fmpy.simulate_fmu(str(handwriting_fmus[version]), fmi_type="ModelExchange", stop_time=T_END,
                            output_interval=1e-3, input=inp, output=Q + QD, relative_tolerance=1e-11)
    X = np.column_stack([res[n] for n in Q + QD])
    assert np.allclose(res["time"], t)
    assert rel_err(X, R) < 1e-6


@pytest.mark.parametrize("h", [5e-5, 1e-3, 1e-2])
def test_communication_steps_from_50_us_to_10_ms(handwriting_fmus, h):
    t, R = reference("push")
    u = G0 + CASES["push"]
    ts, X, _ = run_cs(handwriting_fmus[2], T_END, h, lambda t: u)
    stride = int(round(1e-3 / h)) if h < 1e-3 else 1
    sel = X[::stride]
    Rsel = R if h <= 1e-3 else R[:: int(round(h / 1e-3))]
    assert sel.shape == Rsel.shape
    assert rel_err(sel, Rsel) < 1e-6


def test_tolerance_argument_controls_accuracy(handwriting_fmus):
    t, R = reference("push")
    u = G0 + CASES["push"]
    errs = [rel_err(run_cs(handwriting_fmus[3], T_END, 1e-2, lambda t: u, tolerance=tol)[1], R[::10])
            for tol in (1e-4, 1e-7, 1e-10)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-6


def test_input_set_between_steps_acts_in_the_next_step(handwriting_fmus):
    """A torque change at t = 0.1 s: the FMU follows the piecewise-constant reference."""
    ua, ub = G0 + CASES["push"], G0 + CASES["twist"]
    t1 = np.linspace(0, 0.1, 101)
    r1 = hw.simulate(t1, u_of=lambda t, q, qd: ua, rtol=1e-10, atol=1e-13)
    t2 = np.linspace(0.1, 0.2, 101)
    r2 = hw.simulate(t2, q0=r1.q[-1], qd0=r1.qd[-1], u_of=lambda t, q, qd: ub, rtol=1e-10, atol=1e-13)
    R = np.vstack([np.column_stack([r1.q, r1.qd]), np.column_stack([r2.q, r2.qd])[1:]])
    ts, X, _ = run_cs(handwriting_fmus[2], 0.2, 1e-3, lambda t: ua if t < 0.1 - 1e-12 else ub)
    assert rel_err(X, R) < 1e-6
    # and the switch matters: holding ua would be far off the reference after 0.1 s
    _, Xa, _ = run_cs(handwriting_fmus[2], 0.2, 1e-3, lambda t: ua)
    assert rel_err(Xa, R) > 1e-3


def test_parameters_and_initial_state_set_before_initialisation(handwriting_fmus):
    """Heavier pen link, damping, and a different (constrained) start posture and velocity."""
    P = hw.ArmParameters(m=(40.15e-3, 64.24e-3, 40.15e-3, 30e-3), C0=(1e-3, 2e-3, 0.0, 1e-3), gamma_f=800.0)
    q0 = hw.Q0 + np.array([0.1, 0.02, -0.03, 0.0])
    # move q4 until the pen is on the paper again (Newton on phi(q) = 0)
    for _ in range(20):
        phi, J, _, _ = hw.constraint(q0, np.zeros(4), P)
        q0[3] -= phi / J[3] if abs(J[3]) > 1e-9 else phi / J[2]
    _, J, _, _ = hw.constraint(q0, np.zeros(4), P)
    v = np.array([0.5, -0.3, 0.2, 0.4])
    qd0 = v - J * (J @ v) / (J @ J)              # tangent to the constraint
    u = hw.gravity(q0, P)
    t = np.linspace(0, T_END, 301)
    ref = hw.simulate(t, q0=q0, qd0=qd0, u_of=lambda t, q, qd: u, P=P, rtol=1e-10, atol=1e-13)
    values = {**P.fmu_parameters(), **dict(zip(Q + QD, [*q0, *qd0]))}
    for version in (2, 3):
        _, X, _ = run_cs(handwriting_fmus[version], T_END, 1e-3, lambda t: u, values=values)
        assert rel_err(X, np.column_stack([ref.q, ref.qd])) < 1e-6

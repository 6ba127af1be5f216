"""Verdicts a user can act on (issue 25): three outcomes with their causes, convergence judged
as convergence (runs continued up to max_horizon, tails fitted), null-space invariance that
depends neither on the motion's amplitude nor on the joint zero, stability at the equilibrium
the run converges to, V that must be positive definite; and what must still fail, fails."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from plant_helpers import run_law
from scipy.integrate import solve_ivp

from harness import checks as C
from harness.checks import thresholds_for
from harness.reference.handwriting import ArmParameters
from harness.report.junit import Case, Suite, write_junit
from harness.sim.cosim import bind, simulate
from harness.spec.registry import load_scenario
from harness.studies.runner import Runner
from harness.systems.handwriting import checks as hw
from harness.systems.handwriting.controllers import Eq5Controller
from harness.systems.handwriting.sampling import project_to_constraint, reference_state

ROOT = Path(__file__).resolve().parents[1]
EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"
T = np.linspace(0.0, 10.0, 2001)
TH = {"m1.x_err": 1e-4, "m1.y_err": 1e-4}


@pytest.fixture(scope="module")
def runner(fmu_dir):
    with Runner(fmu_dir) as r:
        yield r




# ---- three outcomes ---------------------------------------------------------------------------
def test_a_check_has_three_outcomes_and_junit_skips_the_inconclusive(tmp_path):
    import junitparser

    ok = C.CheckResult("a", True, 0.0, 1.0)
    bad = C.CheckResult("b", False, 2.0, 1.0, message="too big")
    unsure = C.CheckResult("c", False, 0.5, 1.0, inconclusive=True, message="run too short")
    assert [c.verdict for c in (ok, bad, unsure)] == ["pass", "fail", "inconclusive"]
    assert (ok.fails, bad.fails, unsure.fails) == (False, True, False)
    assert C.outcome([ok, unsure]) == "inconclusive" and C.outcome([ok, unsure, bad]) == "fail"
    assert C.outcome([ok]) == "pass" and unsure.to_dict()["verdict"] == "inconclusive"
    with pytest.raises(ValueError):
        C.CheckResult("d", True, 0.0, 1.0, inconclusive=True)
    write_junit(tmp_path / "j.xml", "s", [Suite("s", (Case("s", "a"), Case("s", "b", failure="too big"),
                                                      Case("s", "c", skipped="run too short")))])
    xml = junitparser.JUnitXml.fromfile(str(tmp_path / "j.xml"))
    suite = next(iter(xml))
    assert (suite.tests, suite.failures, suite.skipped) == (3, 1, 1)
    results = {case.name: [type(r).__name__ for r in case.result] for case in suite}
    assert results == {"a": [], "b": ["Failure"], "c": ["Skipped"]}
    assert next(case for case in suite if case.name == "c").result[0].message == "run too short"


# ---- convergence judged as convergence --------------------------------------------------------
def test_converges_on_series_passes_projects_or_fails_by_the_tail():
    settled = {"x_err": 1e-2 * np.exp(-2 * T), "y_err": np.zeros_like(T)}
    c = C.converges(T, settled, "m1", TH)
    t_true = np.log(1e-2 / 1e-4) / 2
    assert c.passed and c.details["settled"] is True and abs(c.details["settle_s"] - t_true) < 0.01
    slow = {"x_err": 1e-2 * np.exp(-0.3 * T) * (1 + 0.3 * np.cos(7 * T)), "y_err": np.zeros_like(T)}
    c = C.converges(T, slow, "m1", TH)
    t_env = np.log(1.3e-2 / 1e-4) / 0.3                         # when the envelope reaches the tolerance
    assert c.verdict == "inconclusive" and c.details["settled"] is False and "projected to settle" in c.message
    assert abs(c.details["projected_settle_s"] - t_env) < 0.1 * t_env and c.details["tail_rate"] == \
        pytest.approx(-0.3, rel=0.05)
    for shape in (1e-3 * (1 + np.exp(-T)),                     # a plateau (approached from above)
                  1e-3 * np.ones_like(T),                      # a constant
                  1e-4 * np.exp(0.2 * T)):                     # growth
        c = C.converges(T, {"x_err": shape, "y_err": np.zeros_like(T)}, "m1", TH)
        assert c.fails and c.message.startswith("not converging"), c.message


def test_an_unsettled_run_is_continued_until_it_settles(runner):
    """1 s is too short for eq (5) to settle: the run continues (its first second reproduced to
    the bit) until m1 passes, and reports the settle time."""
    s = replace(load_scenario(EQ5), horizon=1.0)
    th = thresholds_for(s)
    short = runner.run(s)
    assert hw.m1(short, s, th).verdict != "pass"
    r, checks = runner.run_checked(s, th, short)
    m1 = next(c for c in checks if c.name == "m1")
    assert m1.passed and 1.0 < m1.details["settle_s"] <= r.t[-1] <= 10.0, m1.message
    n = len(short.t)
    assert np.array_equal(r.t[:n], short.t) and np.array_equal(r.values[:n], short.values)
    assert all(c.verdict == "pass" for c in checks), [(c.name, c.message) for c in checks if not c.passed]


def test_at_max_horizon_a_converging_run_is_inconclusive_and_settles_by_its_projection(runner):
    s = replace(load_scenario(EQ5), horizon=1.5, max_horizon=1.5)
    th = thresholds_for(s)
    r, checks = runner.run_checked(s, th)
    m1 = next(c for c in checks if c.name == "m1")
    assert r.t[-1] == pytest.approx(1.5) and m1.verdict == "inconclusive" and "converging" in m1.message
    t_p = m1.details["projected_settle_s"]
    longer = replace(s, horizon=round(2 * t_p, 1), max_horizon=None)
    m1_long = hw.m1(runner.run(longer), longer, th)
    assert m1_long.passed and m1_long.details["settle_s"] <= 1.5 * t_p      # the projection was honest


class Pushing(Eq5Controller):
    """Eq (5) plus a constant pen force pushing away from x_d: the pen settles off target."""

    def __call__(self, t, y):
        Jx, _ = self.model.jacobians(np.asarray(y[0:4]))
        return super().__call__(t, y) + Jx.T @ np.array([0.01, 0.0])


def test_a_law_pushing_away_from_x_d_fails_not_converging(runner):
    s = replace(load_scenario(EQ5), horizon=6.0)
    r = run_law(runner, s, Pushing(gains=s.gains(), model=s.arm_model()))
    c = hw.m1(r, s, thresholds_for(s))
    assert c.fails and c.message.startswith("not converging") and "x_err" in c.message, c.message


# ---- null-space invariance --------------------------------------------------------------------
def test_nullspace_verdict_does_not_depend_on_the_amplitude_of_the_motion(runner):
    """One start direction at 1, 0.1 and 0.01 of its distance from M1: the same verdict, and no
    ill-conditioning as the motion shrinks (the share is a ratio of two path integrals, never
    of two small ranges). The share itself is not constant: null-space motion of this plant is a
    second-order effect of the amplitude (0.0060, 0.00082, 0.00043 measured), so it falls with it."""
    s = load_scenario(EQ5)
    P = ArmParameters()
    x_d = s.target()
    q_ref = reference_state(s.q0, x_d, P)
    th = thresholds_for(s)
    out = []
    for a in (1.0, 0.1, 0.01):
        q0 = project_to_constraint(q_ref + a * (np.asarray(s.q0) - q_ref), P)
        sa = replace(s, q0=tuple(q0), controller=replace(s.controller, x_d=tuple(x_d)))
        out.append(hw.nullspace(runner.run(sa), sa, th))
    assert len({c.verdict for c in out}) == 1 and out[0].passed
    for key in ("share", "drift"):
        vals = [c.details[key] for c in out]
        assert vals[0] >= vals[1] >= vals[2] > 0, (key, vals)
    paths = [c.details["path_rad"] for c in out]
    assert paths[1] == pytest.approx(0.1 * paths[0], rel=0.2) and paths[2] == pytest.approx(0.01 * paths[0], rel=0.2)


def test_nullspace_does_not_depend_on_the_joint_zero(runner):
    """A constant added to q and removed in the kinematics changes nothing (the old range ratio did)."""
    s = load_scenario(EQ5)
    r = runner.run(s)
    q, qd = hw.joints(r)
    proj = s.arm_model().nullspace_projector
    th = thresholds_for(s)
    a = C.nullspace(r.t, q, qd, proj, th)
    offset = np.array([0.7, -1.1, 2.0, 0.4])
    b = C.nullspace(r.t, q + offset, qd, lambda qq: proj(qq - offset), th)
    assert a.verdict == b.verdict == "pass"
    assert b.details["share"] == pytest.approx(a.details["share"], rel=1e-12)
    assert b.details["drift"] == pytest.approx(a.details["drift"], rel=1e-9)
    ratio = lambda c: c.details["norm_dq2_range"] / c.details["norm_q2_range"]
    assert abs(ratio(a) - ratio(b)) > 0.1 * ratio(a)                 # Fig 8's range ratio would have moved


def test_a_law_pumping_torque_into_the_null_space_fails_nullspace(runner):
    s = replace(load_scenario(EQ5), horizon=2.0)
    model = s.arm_model()

    class Pump(Eq5Controller):
        def __call__(self, t, y):
            N = model.nullspace_projector(np.asarray(y[0:4])[None, :])[0]
            return super().__call__(t, y) + N @ (0.02 * np.sin(2 * np.pi * 3 * t) * np.ones(4))

    c = hw.nullspace(run_law(runner, s, Pump(gains=s.gains(), model=model)), s, thresholds_for(s))
    assert c.fails and c.criterion == "share" and c.metric > 0.25, c.message


# ---- stability where it means something --------------------------------------------------------
def test_stability_is_inconclusive_without_an_equilibrium_near_the_final_state(runner):
    s = load_scenario(EQ5)
    r = runner.run(s)
    th = {**thresholds_for(s), "stability.max_equilibrium_distance": 1e-9}
    c = C.stability(r, s, th, runner.linearize)
    assert c.verdict == "inconclusive" and c.criterion == "equilibrium" and "no equilibrium" in c.message
    full = C.stability(r, s, thresholds_for(s), runner.linearize)
    assert full.passed and 1e-9 < full.details["equilibrium_distance"] < 1e-3
    assert full.details["equilibrium_residual"] < 1e-6 * full.details["final_state_residual"]


def test_an_unstable_law_fails_stability_at_its_equilibrium(runner):
    """Flipped damping at the equilibrium of a converged run: its poles have Re > 0."""
    s = load_scenario(EQ5)
    r = runner.run(s)
    flipped = replace(s, controller=replace(s.controller, fault="flip_damping"))
    c = C.stability(r, flipped, thresholds_for(s), runner.linearize)
    assert c.fails and c.metric > 1.0 and "unstable pole" in c.message, c.message


# ---- V must be a Lyapunov function -------------------------------------------------------------
def _spring(k, c=0.5, m=1.0, x0=0.1):
    """m ẍ = −k x − c ẋ with D = ∫c ẋ² dt as a state: (t, V = ½mẋ² + ½kx², D)."""
    sol = solve_ivp(lambda t, z: [z[1], (-k * z[0] - c * z[1]) / m, c * z[1] ** 2], (0.0, 3.0), [x0, 0.0, 0.0],
                    t_eval=np.linspace(0.0, 3.0, 601), rtol=1e-11, atol=1e-13)
    x, v, D = sol.y
    return sol.t, 0.5 * m * v ** 2 + 0.5 * k * x ** 2, D


def test_a_negative_gain_with_the_same_gain_in_v_fails_lyapunov():
    th = {"lyapunov.max_rise_rel": 1e-3, "lyapunov.identity_residual_rel": 1e-2, "lyapunov.balance_tol_factor": 10}
    t, V, D = _spring(k=2.0)
    z = np.zeros_like(t)
    assert C.lyapunov_split(t, V, D, z, z, th, tolerance=1e-9).passed and C.lyapunov(t, V, D, th).passed
    t, V, D = _spring(k=-2.0)                              # V decreases (dV/dt = −c ẋ²) but is not positive
    for c in (C.lyapunov_split(t, V, D, z, z, th, tolerance=1e-9), C.lyapunov(t, V, D, th)):
        assert c.fails and c.criterion == "positive" and "not positive definite" in c.message, c.message
        assert c.details["V_min"] < 0


# ---- must still fail: flipped damping, with a message that reads ------------------------------
def test_flipped_damping_fails_lyapunov_with_a_clean_message(runner):
    s = replace(load_scenario(EQ5), horizon=0.3)
    flipped = replace(s, controller=replace(s.controller, fault="flip_damping"))
    ctl = flipped.make_controller()
    b = bind(runner.fmu_of(s), ctl, track=("lambda",))
    r = simulate(runner.instance(s), ctl, b, horizon=0.3, h=s.step, start_values=s.start_values(),
                 tolerance=s.tolerance, record_every=s.record_every)
    if len(r.t) < 2:
        pytest.fail(r.reason)
    c = hw.lyapunov(r, flipped, thresholds_for(s))
    assert c.fails and c.criterion in ("rise", "positive") and "−-" not in c.message and "D = -" in c.message
    assert "S/D undefined" in c.message


# ---- continuation on every path: controller FMUs (FMI 2 and 3), lockstep batches ---------------
@pytest.mark.parametrize("version", [2, 3])
def test_a_controller_fmu_run_is_continued_like_a_python_law(runner, version):
    s = replace(load_scenario(EQ5), horizon=1.0, fmi_version=version, controller_fmu="HandwritingEq5")
    th = thresholds_for(s)
    r, checks = runner.run_checked(s, th)
    m1 = next(c for c in checks if c.name == "m1")
    assert m1.passed and r.t[-1] > 1.0 and "settle_s" in m1.details, m1.message
    law = replace(s, controller_fmu="")
    r_py, _ = runner.run_checked(law, th)
    assert r_py.t[-1] == r.t[-1]                           # the same continuation as the Python law's
    assert np.abs(r_py["x"] - r["x"]).max() < 1e-9


def test_lockstep_batch_runs_are_continued_in_the_monte_carlo_rows(fmu_dir):
    from harness.studies.montecarlo import MonteCarloSpec, run_ids

    base = replace(load_scenario(EQ5), horizon=1.0)
    spec = MonteCarloSpec(name="cont", base=base, runs=2, seed=3, batch_size=2, max_fail_fraction=1.0)
    with Runner(fmu_dir) as runner:
        rows = run_ids(runner, spec, [0, 1])
    for smp, res in rows:
        assert res["t_end"] > 1.0 and res["m1.outcome"] == "pass" and res["m1.settle_s"] <= res["t_end"], res
        assert res["outcome"] in ("pass", "fail") and res["m1.pass"] is True

"""The finger and the pivoted object (Section 3): FMUs, controller, checks, studies.

The FMUs are compared with the independent numpy/scipy model in harness/reference/finger.py
(joint coordinates, complex-step gradients, one KKT solve), not with themselves.
"""
from __future__ import annotations

import io
import json
import math
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from harness.base.errors import ScenarioError
from harness.checks import run_checks, thresholds_for
from harness.fmi.fmu import FMU
from harness.reference import finger as fr
from harness.spec.registry import load_scenario, parse_scenario
from harness.studies.runner import Runner
from harness.systems.finger.checks import finger_V, slip_velocities
from harness.systems.finger.controllers import STATES, FingerModel
from harness.systems.finger.scenario import FingerScenario

ROOT = Path(__file__).resolve().parents[1]
EQ24 = ROOT / "scenarios" / "finger_eq24.toml"
EQ29 = ROOT / "scenarios" / "finger_eq29.toml"
X = ("q[1]", "q[2]", "q[3]", "theta", "qd[1]", "qd[2]", "qd[3]", "thetad")
U = ("u[1]", "u[2]", "u[3]")
Z0 = np.r_[fr.Q0, 0.0]
#: constant torques: eq (24)'s torque at the start posture plus a small push (open loop)
U_OPEN = fr.eq24_torque(Z0, np.zeros(4)) + np.array([1e-3, -1e-3, 5e-4])
T_OPEN = 0.1


@pytest.fixture(scope="module")
def finger_fmus(fmu_dir) -> dict[int, Path]:
    return {v: fmu_dir / f"fmi{v}" / "FingerObject.fmu" for v in (2, 3)}


@lru_cache(maxsize=None)
def open_loop_reference():
    t = np.linspace(0.0, T_OPEN, 101)
    ref = fr.simulate(t, u_of=lambda t, z, zd: U_OPEN, rtol=1e-10, atol=1e-13)
    return t, np.column_stack([ref.z, ref.zd]), ref


def _cs_run(path, t_end, h, u, outputs=("Q", "R", "f", "lambda", "Ekin")):
    with FMU(path) as fmu:
        inst = fmu.instantiate("CS")
        try:
            inst.setup(tolerance=1e-10)
            vx, vu, vy = fmu.vrs(X), fmu.vrs(U), fmu.vrs(list(outputs))
            n = int(round(t_end / h))
            xs, ys = [inst.get(vx)], [inst.get(vy)]
            for k in range(n):
                inst.set(vu, u)
                inst.do_step(k * h, h)
                xs.append(inst.get(vx))
                ys.append(inst.get(vy))
        finally:
            inst.free()
    return np.array(xs), dict(zip(outputs, np.array(ys).T))


def _rel(a, b, floor=1e-3):
    scale = np.maximum(np.abs(b).max(axis=0), floor)
    return float((np.abs(a - b).max(axis=0) / scale).max())


# ---- the plant ---------------------------------------------------------------------------
@pytest.mark.parametrize("version", (2, 3))
def test_fmu_validates(finger_fmus, version):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(finger_fmus[version])) == []


@pytest.mark.parametrize("version", (2, 3))
def test_fmu_declares_the_issue_outputs_with_units(finger_fmus, version):
    with FMU(finger_fmus[version]) as fmu:
        v = fmu.variables
        for name, unit in (("theta", "rad"), ("thetad", "rad/s"), ("Y", "m"), ("f", "N"), ("lambda", "N"),
                           ("Q", "m"), ("R", "m"), ("Ekin", "J"), ("q[3]", "rad"), ("qd[1]", "rad/s")):
            assert v[name].causality == "output" and v[name].unit == unit, name
        assert all(v[n].causality == "input" for n in U)
        assert v["gamma_f"].causality == "parameter"
        work = ("W_in", "W_damp", "W_f", "W_lambda", "qd2int[1]", "qd2int[2]", "qd2int[3]")
        assert [d.variable.name for d in fmu.model_description.derivatives] == [f"der({s})" for s in STATES + work]
        assert all(v[n].causality == "output" and v[n].unit in ("J", "rad2/s") for n in work)


@pytest.mark.parametrize("version", (2, 3))
def test_cs_do_step_matches_the_reference(finger_fmus, version):
    t, R, ref = open_loop_reference()
    Xs, out = _cs_run(finger_fmus[version], T_OPEN, 1e-3, U_OPEN)
    assert _rel(Xs, R) < 1e-6
    sig = ref.signals(u_of=lambda t, z, zd: U_OPEN)
    # contact forces from t = 10 ms on (the first instants depend on the Baumgarte transient)
    k = 10
    assert np.abs(out["f"][k:] - sig["f"][k:]).max() < 1e-6 * max(1.0, np.abs(sig["f"]).max())
    assert np.abs(out["lambda"][k:] - sig["lambda"][k:]).max() < 1e-6 * max(1.0, np.abs(sig["lambda"]).max())
    assert np.abs(out["Q"]).max() < 1e-9 and np.abs(out["R"]).max() < 1e-9


@pytest.mark.parametrize("version", (2, 3))
def test_me_with_fmpy_cvode_matches_the_reference(finger_fmus, version):
    import fmpy

    t, R, _ = open_loop_reference()
    inp = np.array([(0.0, *U_OPEN), (1.0, *U_OPEN)], dtype=[("time", float)] + [(n, float) for n in U])
    res = fmpy.simulate_fmu(str(finger_fmus[version]), fmi_type="ModelExchange", stop_time=T_OPEN,
                            output_interval=1e-3, input=inp, output=list(X), relative_tolerance=1e-11)
    assert _rel(np.column_stack([res[n] for n in X]), R) < 1e-6


def test_free_motion_conserves_kinetic_energy(finger_fmus):
    """u = 0 from a moving state on the constraints: no gravity, no damping, ideal contact."""
    z = Z0
    G = fr.constraint_gradient(z)
    v = np.array([0.3, -0.2, 0.4, 0.1])
    v -= G.T @ np.linalg.solve(G @ G.T, G @ v)           # tangent to Q = R = 0
    vals = {**{n: float(x) for n, x in zip(X, np.r_[z, v])}, "c0": FingerModel().rolling_constant(z[:3], z[3])}
    with FMU(finger_fmus[2]) as fmu:
        inst = fmu.instantiate("CS")
        inst.setup(tolerance=1e-10, values=vals)
        vk = fmu.vrs(["Ekin", "Q", "R"])
        e0 = inst.get(vk)[0]
        vals_t = []
        for k in range(500):
            inst.set(fmu.vrs(U), np.zeros(3))
            inst.do_step(k * 1e-3, 1e-3)
            vals_t.append(inst.get(vk))
        inst.free()
    a = np.array(vals_t)
    assert e0 == pytest.approx(fr.kinetic_energy(z, v), rel=1e-9)
    assert np.abs(a[:, 0] - e0).max() < 1e-7 * e0
    assert np.abs(a[:, 1:]).max() < 1e-9


# ---- the controller ------------------------------------------------------------------------
def test_eq24_controller_matches_the_reference_torque():
    s = replace(load_scenario(EQ24).expand()[2])
    ctl = s.make_controller()
    rng = np.random.default_rng(3)
    for _ in range(20):
        z = Z0 + rng.normal(scale=0.2, size=4)
        zd = rng.normal(size=4)
        _, Y = fr.constraints(z)
        y = np.r_[z[:3], zd[:3], z[3], np.real(Y)]
        ctl.reset()
        u = ctl(0.0, y)
        g = s.gains()
        assert np.allclose(u, fr.eq24_torque(z, zd, beta=g.beta, theta_d=g.theta_d, c=g.c, f_d=g.f_d), atol=1e-12)


def test_eq29_is_eq24_without_the_angle_term():
    s = load_scenario(EQ29)
    assert s.gains().beta == 0.0
    s2 = replace(s, controller=replace(s.controller, beta=5.0))       # beta is ignored under eq (29)
    assert s2.gains().beta == 0.0


def test_closed_loop_converges_to_the_continuous_reference_at_first_order(finger_fmus):
    """Eq (24) sampled with a zero-order hold against scipy's continuous loop: the error halves with h."""
    s0 = load_scenario(EQ24).expand()[2]                      # beta = 2, theta_d = 0.2
    g = s0.gains()
    t = np.linspace(0.0, 0.2, 201)
    ref = fr.simulate(t, u_of=lambda t, z, zd: fr.eq24_torque(z, zd, beta=g.beta, theta_d=g.theta_d, c=g.c, f_d=g.f_d),
                      rtol=1e-10, atol=1e-13)
    R = np.column_stack([ref.z, ref.zd])
    errs = []
    with Runner(finger_fmus[2].parent.parent) as runner:
        for h in (1e-4, 5e-5):
            s = replace(s0, horizon=0.2, step=h, record_every=round(1e-3 / h), tolerance=1e-10)
            r = runner.run(s)
            errs.append(np.abs(r.stack(X) - R).max(axis=0))
    assert errs[0][3] < 1e-3                                  # theta within 1 mrad at h = 0.1 ms
    ratio = errs[0] / errs[1]
    assert np.all((ratio > 1.6) & (ratio < 2.4)), ratio


# ---- checks on full runs ------------------------------------------------------------------
@pytest.fixture(scope="module")
def full_runs(finger_fmus):
    """The scenario files' beta = 2, theta_d = -0.2 run and the eq (29) run, 60 s each."""
    with Runner(finger_fmus[2].parent.parent) as runner:
        out = {}
        for key, s in (("eq24", load_scenario(EQ24).expand()[3]), ("eq29", load_scenario(EQ29))):
            r = runner.run(s)
            out[key] = (s, r, {c.name: c for c in run_checks(r, s, thresholds_for(s), runner.linearize)})
    return out


def test_posture_control_reaches_theta_d_with_v_decreasing(full_runs):
    s, r, c = full_runs["eq24"]
    assert all(ch.passed for ch in c.values()), {n: ch.message for n, ch in c.items() if not ch.passed}
    assert abs(r["theta"][-1] - s.gains().theta_d) < 1e-3 and abs(r["Y"][-1]) < 1e-4
    assert abs(r["f"][-1] - s.gains().f_d) < 1e-3
    V = finger_V(r, s)
    assert np.all(np.diff(V) <= 1e-12 * V[0])                # V of eq (27) never rises
    # the checks' V is computed independently here from the reference model's kinetic energy
    z, zd = r.stack(X[:4])[-1], r.stack(X[4:])[-1]
    assert r["Ekin"][-1] == pytest.approx(fr.kinetic_energy(z, zd), rel=1e-9, abs=1e-15)
    assert c["stability"].details["zero_modes"] == 0


def test_stopping_control_stops_the_object_where_it_is(full_runs):
    s, r, c = full_runs["eq29"]
    assert all(ch.passed for ch in c.values()), {n: ch.message for n, ch in c.items() if not ch.passed}
    assert "rest" in c and "posture" not in c
    assert "not positive definite" in c["lyapunov"].message
    # the object rests away from any target: V0 has no term in theta
    assert abs(r["theta"][-1]) > 0.05 and abs(r["thetad"][-1]) < 1e-4
    assert c["stability"].details["zero_modes"] >= 1


def test_slip_from_the_kinematics_matches_finite_differences_of_material_points():
    """The rolling check's relative contact velocity against moved material points, at random
    states that do not roll (so that a wrong term cannot hide behind a zero)."""
    pm = FingerModel()
    rng = np.random.default_rng(8)
    eps = 1e-6

    def rot(a):                                              # clockwise rotation by a (angles are clockwise)
        return np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])

    for _ in range(10):
        q, qd = np.array(fr.Q0) + rng.normal(scale=0.3, size=3), rng.normal(size=3)
        th, thd = rng.normal(scale=0.3), rng.normal()
        x0, y0 = pm.tip(q)
        P = np.array([x0 + pm.r * math.cos(th), y0 - pm.r * math.sin(th)])
        body, obj = P - np.array([x0, y0]), P - np.array(pm.O_m)

        def finger_point(e):
            return np.array(pm.tip(q + e * qd)) + rot(qd.sum() * e) @ body

        def object_point(e):
            return np.array(pm.O_m) + rot(thd * e) @ obj

        v_rel = (finger_point(eps) - finger_point(-eps) - object_point(eps) + object_point(-eps)) / (2 * eps)
        O0d = (np.array(pm.tip(q + eps * qd)) - np.array(pm.tip(q - eps * qd))) / (2 * eps)
        vt, vn = pm.slip(q, qd, th, thd, O0d)
        t, n = np.array([math.sin(th), math.cos(th)]), np.array([math.cos(th), -math.sin(th)])
        assert abs(vt) > 1e-3
        assert vt == pytest.approx(float(v_rel @ t), abs=1e-8)
        assert vn == pytest.approx(float(v_rel @ n), abs=1e-8)


def test_a_rolling_constant_off_by_0_1_mm_makes_the_contact_slip(finger_fmus):
    s = load_scenario(EQ24).expand()[2]
    c0 = s.plant_model().rolling_constant(s.q0, s.theta0)
    s = replace(s, horizon=0.05, step=1e-4, record_every=1, plant={"c0": c0 + 1e-4})
    with Runner(finger_fmus[2].parent.parent) as runner:
        r = runner.run(s)
    c = {ch.name: ch for ch in run_checks(r, s, thresholds_for(s))}
    assert c["rolling"].fails and c["rolling"].metric > 1e-3       # the Baumgarte pull on R slips
    assert c["constraint"].fails
    vt, _ = slip_velocities(r, s)
    # what slipped is the 0.1 mm the rolling constant was off, within 1 %
    dist = float(np.sum(0.5 * (vt[1:] + vt[:-1]) * np.diff(r.t)))
    assert abs(dist) == pytest.approx(1e-4, rel=0.01)


def test_flipped_damping_fails_lyapunov(finger_fmus):
    s = load_scenario(EQ24).expand()[2]
    # 0.2 s: V has risen by 3e7 V(0) by then; at 1 s the FMU ground for 75 s and stopped at t = 0.46 s
    s = replace(s, horizon=0.2, step=1e-3, record_every=1, controller=replace(s.controller, fault="flip_damping"))
    with Runner(finger_fmus[2].parent.parent) as runner:
        r = runner.run(s)
    c = {ch.name: ch for ch in run_checks(r, s, thresholds_for(s))}
    assert c["lyapunov"].fails and c["lyapunov"].metric > 0.1


def test_lift_off_is_reported_not_hidden(finger_fmus):
    """A fast initial motion tangent to the constraints pulls the tip: f turns negative."""
    z = Z0
    G = fr.constraint_gradient(z)
    v = np.array([-1.752, 5.421, -8.147, 1.08])              # ~10 rad/s; the reference gives f(0) = -1.0 N
    v -= G.T @ np.linalg.solve(G @ G.T, G @ v)
    _, f0, _ = fr.accelerations(z, v, fr.eq24_torque(z, v, beta=2.0, theta_d=0.2))
    assert f0 < -0.5
    s = load_scenario(EQ24).expand()[2]
    s = replace(s, horizon=0.05, step=1e-4, record_every=1, qd0=tuple(v[:3]), thetad0=float(v[3]))
    with Runner(finger_fmus[2].parent.parent) as runner:
        r = runner.run(s)
    c = {ch.name: ch for ch in run_checks(r, s, thresholds_for(s))}
    assert r["f"].min() < 0
    assert c["contact"].fails and "lift off" in c["contact"].message
    assert c["contact"].details["time_below_s"] > 0


def test_friction_needed_is_reported_and_can_gate(full_runs):
    s, r, c = full_runs["eq24"]
    mu = np.abs(r["lambda"]) / r["f"]
    assert c["friction"].metric == pytest.approx(mu.max())
    gated = run_checks(r, s, thresholds_for(s, {"friction.mu_max": 0.5 * mu.max()}))
    assert {ch.name: ch for ch in gated}["friction"].fails


# ---- scenarios and studies -----------------------------------------------------------------
def test_finger_scenarios_are_checked():
    s = load_scenario(EQ24)
    assert isinstance(s, FingerScenario) and len(s.expand()) == 4
    assert {(r.controller.beta, r.controller.theta_d) for r in s.expand()} == {(0.5, 0.2), (0.5, -0.2), (2.0, 0.2),
                                                                             (2.0, -0.2)}
    with pytest.raises(ScenarioError, match="not on the contact"):
        parse_scenario({"name": "x", "model": "FingerObject", "initial": {"theta": 0.1}}, "f.toml")
    with pytest.raises(ScenarioError, match="^f.toml: controller.law: must be 'eq24' or 'eq29', got 'eq5'$"):
        parse_scenario({"name": "x", "model": "FingerObject", "controller": {"law": "eq5"}}, "f.toml")
    with pytest.raises(ScenarioError,
                       match="^f.toml: controller.k: unknown key; allowed: beta, c, f_d, fault, l, law, r, theta_d$"):
        parse_scenario({"name": "x", "model": "FingerObject", "controller": {"k": 15.0}}, "f.toml")
    with pytest.raises(ScenarioError,
                       match=r"^f.toml: initial.q: must have at most 3 items, not 4, got \[0, 0, 0, 0\]$"):
        parse_scenario({"name": "x", "model": "FingerObject", "initial": {"q": [0, 0, 0, 0]}}, "f.toml")
    # c0 of eq (18) follows the initial state
    sv = s.expand()[0].start_values()
    assert sv["c0"] == pytest.approx(-0.005 - 0.01 * math.pi / 2, abs=1e-8)


def test_monte_carlo_samples_lie_on_both_constraints():
    from harness.studies.montecarlo import load_study, sample, scenario_of

    spec = load_study(ROOT / "studies" / "mc_finger.toml")
    for i in range(8):
        row = sample(spec, i)
        assert row == sample(spec, i)                       # the seed fixes the sample
        s = scenario_of(spec, row)
        P = fr.FingerParameters(c0=s.start_values()["c0"])
        z, zd = np.r_[s.q0, s.theta0], np.r_[s.qd0, s.thetad0]
        g, _ = fr.constraints(z, P)
        assert np.abs(g).max() < 1e-12                      # Q = R = 0
        assert np.abs(fr.constraint_gradient(z, P) @ zd).max() < 1e-12     # Q' = R' = 0
        assert s.start_values()["c0"] == pytest.approx(fr.FingerParameters().c0, abs=1e-8)
        Vs = 0.5 * 2.0 * 0.02 * (z[3] - 0.2) ** 2 + 0.5 * 0.5 / 0.01 * float(np.real(fr.constraints(z, P)[1])) ** 2
        m = tuple(row[f"plant_m{j}"] for j in (1, 2, 3))
        V0 = fr.kinetic_energy(z, zd, P.with_(m=m, I_obj=row["plant_I"])) + Vs
        assert V0 == pytest.approx(row["V0"], rel=1e-9) and V0 <= spec.delta ** 2


def test_monte_carlo_study_runs_and_reports(fmu_dir, tmp_path):
    from harness.studies.montecarlo import load_study, run_study

    spec = load_study(ROOT / "studies" / "mc_finger.toml")
    spec = replace(spec, runs=3, base=replace(spec.base, horizon=0.5, max_horizon=0.5, step=1e-3, record_every=10),
                   max_fail_fraction=1.0)
    out = run_study(spec, fmu_dir, tmp_path, workers=1, stream=io.StringIO())
    assert out.n_runs == 3
    summary = json.loads((out.folder / "summary.json").read_text())
    names = {c["check"] for c in summary["checks"]}
    assert {"lyapunov", "posture", "rolling", "contact", "friction", "constraint"} <= names
    assert "nullspace" not in names and "m1" not in names
    by = {c["check"]: c for c in summary["checks"]}
    assert by["constraint"]["pass"] == 3 and by["rolling"]["pass"] == 3
    assert by["posture"]["pass"] == 0                       # 0.5 s is far too short to settle: it says so
    assert by["posture"]["failures"] + by["posture"]["inconclusive"] == 3
    html = (out.folder / "index.html").read_text()
    assert "Q = R = 0" in html


def test_finger_report_explains_v0(fmu_dir, tmp_path):
    from harness.studies.verify import verify

    s = replace(load_scenario(EQ29), horizon=0.2, max_horizon=0.2, step=1e-3, record_every=10)
    rep = verify("finger_short", [s], fmu_dir, tmp_path)
    html = (tmp_path / "finger_short" / "index.html").read_text()
    assert "not positive definite on the constraint manifold M4" in html
    assert "Finger: object angle" in html
    summary = json.loads((tmp_path / "finger_short" / "summary.json").read_text())
    assert summary["thresholds"]["friction.mu_max"] == "inf"
    assert [c["name"] for c in summary["runs"][0]["checks"]] == [
        "run", "energy_balance", "lyapunov", "rest", "constraint", "rolling", "contact", "friction", "stability"]
    rest = next(c for c in rep.runs[0].checks if c.name == "rest")
    assert not rep.runs[0].passed and rest.verdict != "pass"      # 0.2 s: the object has not stopped yet


@pytest.mark.parametrize("law", ["eq24", "eq29"])
@pytest.mark.parametrize("ctl", ["python", "fmu"])
def test_jacobi_records_nothing_before_the_first_exchange(law, ctl, finger_fmus):
    # issue 27 item 11: under master = "jacobi" the t = 0 row was read before the initial
    # exchange, with the plant's input start values (u = 0): f = -5.961e-06 N failed `contact`
    path = EQ24 if law == "eq24" else EQ29
    s = replace(load_scenario(path).expand()[0], horizon=0.2, record_every=1)
    if ctl == "fmu":
        s = replace(s, controller_fmu="FingerEq24" if law == "eq24" else "FingerEq29")
    with Runner(finger_fmus[2].parent.parent) as runner:
        jac = runner.run(replace(s, master="jacobi"))
        sah = runner.run(s)
    assert jac.ok and sah.ok
    # at t_0 both masters have applied law(y_0): the rows are the same plant evaluation
    assert jac["f"][0] == sah["f"][0] and jac["lambda"][0] == sah["lambda"][0]
    assert jac["f"][0] > 0.4
    c = {ch.name: ch for ch in run_checks(jac, replace(s, master="jacobi"), thresholds_for(s))}
    assert not c["contact"].fails, c["contact"].message

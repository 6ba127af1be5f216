"""The co-simulation harness: binding by name, the master loop, failures, reuse, other exporters."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness.base.controller import Controller
from harness.base.errors import BindingError, ScenarioError
from harness.fmi.fmu import FMU
from harness.reference import handwriting as hw
from harness.sim.cosim import bind, simulate
from harness.spec.registry import load_scenario, parse_scenario
from harness.studies.runner import Runner

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fmu2(handwriting_fmus):
    with FMU(handwriting_fmus[2]) as f:
        yield f


class Custom(Controller):
    def __init__(self, reads, writes, units=None, fn=None):
        self.reads, self.writes, self.units = tuple(reads), tuple(writes), units or {}
        self.fn = fn

    def __call__(self, t, y):
        return self.fn(t, y) if self.fn else np.zeros(len(self.writes))


def test_unknown_name_names_variable_fmu_and_closest(fmu2):
    with pytest.raises(BindingError) as info:
        bind(fmu2, Custom(["q[1]", "lamda"], ["u[1]"]))
    msg = str(info.value)
    assert "'lamda'" in msg and "HandwritingRobot" in msg and "lambda" in msg
    assert isinstance(info.value, KeyError)


def test_wrong_causality_is_refused(fmu2):
    with pytest.raises(BindingError, match="causality 'output', not 'input'"):
        bind(fmu2, Custom(["q[1]"], ["x"]))
    with pytest.raises(BindingError, match="causality 'parameter'"):
        bind(fmu2, Custom(["m4"], ["u[1]"]))


def test_unit_mismatch_is_refused(fmu2):
    with pytest.raises(BindingError, match="unit mismatch for 'x'"):
        bind(fmu2, Custom(["x"], ["u[1]"], units={"x": "rad"}))
    bind(fmu2, Custom(["x"], ["u[1]"], units={"x": "m", "u[1]": "N.m"}))    # consistent: fine


def test_k15_converges_and_matches_the_continuous_reference(handwriting_fmus):
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    with Runner(handwriting_fmus[2].parent.parent) as runner:
        r = runner.run(s)
        assert r.ok, r.reason
        xd, yd = s.target()
        assert abs(r["x"][-1] - xd) < 1e-4 and abs(r["y"][-1] - yd) < 1e-4
        assert abs(r["lambda"][-1] - 0.5) < 1e-3
        # first 0.5 s against scipy's continuous closed loop on the reference model
        short = replace(s, horizon=0.5, record_every=10)
        r2 = runner.run(short)
    t = np.round(np.arange(0, 0.5 + 1e-12, 1e-3), 9)
    tr = hw.simulate_eq5(t)
    sig = tr.signals(u_of=lambda t, q, qd: hw.eq5_torque(q, qd))
    assert np.allclose(r2.t, t)
    assert np.abs(r2["x"] - sig["x"]).max() < 1e-5
    assert np.abs(r2["y"] - sig["y"]).max() < 1e-5
    late = t >= 0.05
    assert np.abs(r2["lambda"][late] - sig["lambda"][late]).max() < 1e-3
    df = r2.to_dataframe()
    assert list(df.columns[:3]) == ["time", "q[1]", "q[2]"] and len(df) == len(t)


def test_one_instance_serves_many_runs(handwriting_fmus):
    s = replace(load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml"), horizon=0.05)
    with Runner(handwriting_fmus[2].parent.parent) as runner:
        a = runner.run(s)
        b = runner.run(replace(s, controller=replace(s.controller, k=30.0)))
        c = runner.run(s)
        assert len(runner._instances) == 1
    assert np.array_equal(a.values, c.values)
    assert not np.array_equal(a.values, b.values)


def test_diverging_run_fails_with_its_reason_and_the_next_run_is_fine(handwriting_fmus):
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    with Runner(handwriting_fmus[2].parent.parent) as runner:
        # h = 2 ms: the sampled loop is unstable at the start posture (fastest pole -6572 1/s);
        # the distal joint passes 1000 rad/s within 6 ms
        bad = runner.run(replace(s, horizon=0.2, step=2e-3, record_every=1, bounds={"qd[4]": (-1e3, 1e3)}))
        good = runner.run(replace(s, horizon=0.05))
    assert bad.status == "failed"
    assert "left its bound" in bad.reason or "FMU error" in bad.reason or "non-finite" in bad.reason
    assert len(bad.t) < 101
    assert good.ok


def test_nan_from_the_controller_stops_the_run(fmu2):
    inst = fmu2.instantiate("CS")
    try:
        ctl = Custom(["q[1]"], ["u[1]"], fn=lambda t, y: np.array([np.nan if t > 0.01 else 0.0]))
        r = simulate(inst, ctl, bind(fmu2, ctl), horizon=0.05, h=1e-3)
    finally:
        inst.free()
    assert r.status == "failed" and "non-finite input" in r.reason and "0.011" in r.reason


def test_model_exchange_path_matches_co_simulation(handwriting_fmus):
    s = replace(load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml"), horizon=0.02, record_every=1)
    with Runner(handwriting_fmus[2].parent.parent) as runner:
        cs = runner.run(s)
        me = runner.run(replace(s, interface="ME", fmi_version=3))
    assert cs.ok and me.ok, me.reason
    assert np.abs(cs["x"] - me["x"]).max() < 1e-8
    assert np.abs(cs["y"] - me["y"]).max() < 1e-8


@pytest.fixture(scope="module")
def pythonfmu_lag(tmp_path_factory):
    out = tmp_path_factory.mktemp("pythonfmu")
    src = ROOT / "tests" / "fmu_sources" / "Lag.py"
    proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(src), "-d", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out / "Lag.fmu"


def test_fmu_from_another_exporter_pythonfmu(pythonfmu_lag):
    """A pythonfmu FMU (FMI 2.0 CS) in closed loop: a P-controller drives y to 1."""
    with FMU(pythonfmu_lag) as f:
        assert f.model_description.generationTool.lower().startswith("pythonfmu")
        ctl = Custom(["y"], ["u"], fn=lambda t, y: np.array([1.0 + 2.0 * (1.0 - y[0])]))
        inst = f.instantiate("CS")
        try:
            b = bind(f, ctl)
            r1 = simulate(inst, ctl, b, horizon=2.0, h=0.01, start_values={"tau": 0.5})
            r2 = simulate(inst, ctl, b, horizon=2.0, h=0.01, start_values={"tau": 0.5})   # reset works
        finally:
            inst.free()
    assert r1.ok and np.array_equal(r1.values, r2.values)
    # y' = (u - y)/tau with u = 3 - 2y: y -> 1 with rate 3/tau
    assert abs(r1["y"][-1] - 1.0) < 1e-4
    with pytest.raises(BindingError, match="closest: y"):
        bind(f, Custom(["yy"], ["u"]))


def test_scenario_files_are_checked(tmp_path):
    good = (ROOT / "scenarios" / "handwriting_eq5.toml").read_text()
    for text, words in [
        ("speed = 3\n" + good, "speed: unknown key; allowed: bounds, controller, "),
        (good.replace("k = 15.0", "k = 'fast'"), "controller.k: must be a valid number, got 'fast'"),
        (good.replace("k = 15.0", "k = -1.0"), "controller.k: must be greater than 0, got -1.0"),
        (good.replace("k = 15.0", "kk = 15.0"), "controller.kk: unknown key; allowed: alpha, c, "),
        (good.replace('law = "eq5"', 'law = "pid"'), "controller.law: must be 'eq5' or 'adaptive', got 'pid'"),
        (good.replace("horizon = 5.0", "horizon = 5.00005"), "not a multiple of step"),
        ("name = 1\n[[", "not valid TOML"),
    ]:
        p = tmp_path / "s.toml"
        p.write_text(text)
        with pytest.raises(ScenarioError) as info:
            load_scenario(p)
        assert words in str(info.value) and str(p) in str(info.value), str(info.value)
    s = parse_scenario({"name": "x", "model": "HandwritingRobot", "sweep": {"controller.k": [5.0, 10.0]}})
    assert [r.controller.k for r in s.expand()] == [5.0, 10.0]

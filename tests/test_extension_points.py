"""The named places to extend the bench, each one table: masters, exporters, checks. Each is
exercised through a small real addition (the multi-rate master, the npz exporter, the rate
check) and against an independent computation."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from harness import checks as C
from harness.base.errors import ScenarioError
from harness.fmi.fmu import FMU
from harness.report import exporters
from harness.sim import masters
from harness.sim.cosim import bind, simulate
from harness.sim.result import RunResult
from harness.spec.registry import load_scenario, parse_scenario
from harness.spec.scenario import MASTERS

ROOT = Path(__file__).resolve().parents[1]


# ---- masters ----------------------------------------------------------------------------------
def test_the_scenario_schema_offers_the_masters_of_the_table():
    assert MASTERS == tuple(masters.MASTERS) and {"sample-and-hold", "jacobi", "multirate"} <= set(MASTERS)
    base = {"name": "x", "model": "HandwritingRobot", "controller": {"law": "eq5"}}
    assert parse_scenario({**base, "master": "multirate", "master_options": {"m": 3}}).master_options == {"m": 3}
    with pytest.raises(ScenarioError, match="master"):
        parse_scenario({**base, "master": "gauss-seidel"})
    with pytest.raises(ScenarioError, match="m must be a positive integer"):
        parse_scenario({**base, "master": "multirate", "master_options": {"m": 0}})
    with pytest.raises(ScenarioError, match="takes no master_options"):
        parse_scenario({**base, "master": "jacobi", "master_options": {"m": 2}})


def _hand_loop(inst, ctl, binding, n, h, m, start_values):
    """Multi-rate sample and hold written out directly on the FMU (independent of the masters)."""
    inst.reset()
    inst.setup(start_time=0.0, tolerance=1e-8, values=start_values)
    get_y, get_rec = inst.getter(binding.read_vrs), inst.getter(binding.record_vrs)
    set_u, step = inst.setter(binding.write_vrs), inst.stepper()
    ctl.reset()
    u = np.asarray(ctl(0.0, get_y()), float)
    rec = []
    for k in range(n + 1):
        if k % m == 0:
            set_u(u)
        rec.append(np.array(get_rec(), copy=True))     # the getter reuses its buffer
        if k == n:
            break
        step(k * h, h)
        if (k + 1) % m == 0:
            y = get_y()
            ctl.observe((k + 1) * h, y, m * h)
            u = np.asarray(ctl((k + 1) * h, y), float)
    return np.array(rec)


@pytest.mark.parametrize("m", [1, 3])
def test_multirate_master_holds_the_law_for_m_plant_steps(handwriting_fmus, m):
    s = replace(load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml"), horizon=0.03, record_every=1)
    with FMU(handwriting_fmus[2]) as fmu:
        inst = fmu.instantiate("CS")
        try:
            ctl = s.make_controller()
            b = bind(fmu, ctl)
            n = int(round(s.horizon / s.step))
            kw = dict(horizon=s.horizon, h=s.step, start_values=s.start_values(), tolerance=1e-8, record_every=1)
            mr = simulate(inst, ctl, b, master="multirate", master_options={"m": m}, **kw)
            sh = simulate(inst, ctl, b, **kw)
            ref = _hand_loop(inst, ctl, b, n, s.step, m, s.start_values())
        finally:
            inst.free()
    assert mr.ok, mr.reason
    assert np.array_equal(mr.values, ref)                    # to the bit: the same arithmetic
    if m == 1:
        assert np.array_equal(mr.values, sh.values)          # m = 1 is sample and hold
    else:
        assert not np.array_equal(mr.values, sh.values)      # the law held 3 steps moves the arm otherwise
        i = b.record_names.index("u[1]") if "u[1]" in b.record_names else None
        held = mr.inputs[:, 0]
        assert all(held[k] == held[k - k % m] for k in range(len(held))), i


# ---- exporters ---------------------------------------------------------------------------------
def test_every_table_format_round_trips_a_results_table(tmp_path):
    df = pd.DataFrame({"run_id": [0, 1, 2], "outcome": ["pass", "fail", "inconclusive"],
                       "m1.metric": [1e-5, np.nan, 3.0], "=formula": ["=1+1", "a", "b"]})
    assert set(exporters.TABLE_FORMATS) == {"csv", "parquet", "npz"}
    exporters.write("npz", df, tmp_path / "r.npz")
    with np.load(tmp_path / "r.npz", allow_pickle=False) as z:          # no pickled objects inside
        assert list(z.files) == list(df.columns)
        assert np.array_equal(z["run_id"], df["run_id"].to_numpy())
        assert np.array_equal(z["m1.metric"], df["m1.metric"].to_numpy(), equal_nan=True)
        assert list(z["outcome"]) == list(df["outcome"])
    exporters.write("parquet", df, tmp_path / "r.parquet")
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "r.parquet"), df)
    with pytest.raises(ValueError, match="unknown export format 'xlsx'; known: csv, parquet, npz"):
        exporters.write("xlsx", df, tmp_path / "r.xlsx")


# ---- checks ------------------------------------------------------------------------------------
def _result(t, **signals) -> RunResult:
    names = tuple(signals)
    return RunResult(t=np.asarray(t, float), names=names, values=np.column_stack([signals[n] for n in names]),
                     inputs=np.zeros((len(t), 0)), input_names=(), signals=np.zeros((len(t), 0)), signal_names=(),
                     status="ok")


def test_rate_check_passes_fails_and_says_when_it_cannot_decide():
    t = np.linspace(0.0, 1.0, 101)
    x, xd = np.sin(4 * t), 4 * np.cos(4 * t)           # |dx/dt| <= 4
    th = {"rate.max": 4.5}
    ok = C.rate_bounded(t, {"x": x}, "rate.max", th, rates={"x": xd})
    assert ok.verdict == "pass" and ok.metric == pytest.approx(4.0)
    bad = C.rate_bounded(t, {"x": x}, "rate.max", {"rate.max": 3.0}, rates={"x": xd})
    assert bad.verdict == "fail" and bad.where == 0.0
    # without the derivative: a quotient above the limit is a certain failure ...
    q = C.rate_bounded(t, {"x": x}, "rate.max", {"rate.max": 3.0})
    assert q.verdict == "fail" and q.metric == pytest.approx(np.abs(np.diff(x) / np.diff(t)).max())
    # ... and one below it cannot exclude a faster rate between samples
    assert C.rate_bounded(t, {"x": x}, "rate.max", th).verdict == "inconclusive"


def test_a_declared_check_list_gives_names_and_run_order():
    calls = []

    def make(name, verdict=True):
        def f(r, s, th):
            calls.append(name)
            return C.CheckResult(name, verdict, 0.0, 1.0)
        return f

    class S:
        horizon = 1.0
        beta = 0.0

    checks = (C.Check("a", make("a"), signals=("x",), missing="it needs x"),
              C.Check("b", make("b"), when=lambda s: s.beta > 0),
              C.Check("c", make("c"), needs_complete=True),
              C.Check("lin", lambda r, s, th, lin: C.CheckResult("lin", lin is not None, 0.0, 1.0), linearised=True))
    assert C.names_of(checks, S()) == ("run", "a", "c", "lin")
    t = np.linspace(0, 1, 11)
    out = C.run_declared(checks, _result(t, x=t), S(), {}, linearizer=lambda *a: None)
    assert [c.name for c in out] == ["run", "a", "c", "lin"] and calls == ["a", "c"]
    out = C.run_declared(checks, _result(t, y=t), S(), {})            # no x, no linearizer
    assert [c.name for c in out] == ["run", "a", "c"]
    assert out[1].verdict == "fail" and "no output x: it needs x" in out[1].message
    stopped = replace(_result(t, x=t), status="failed", reason="bound left")
    out = C.run_declared(checks, stopped, S(), {})
    assert out[2].verdict == "fail" and "bound left" in out[2].message


def test_a_system_that_declares_a_check_twice_is_refused(tmp_path):
    from harness.spec.registry import load_path

    src = (ROOT / "examples" / "planar_reach" / "system.py").read_text()
    twice = src.replace('    Check("speed", speed),\n', '    Check("speed", speed),\n    Check("speed", speed),\n')
    assert twice != src
    (tmp_path / "system.py").write_text(twice.replace('HERE = Path(__file__).resolve().parent',
                                                      f'HERE = Path({str(ROOT / "examples" / "planar_reach")!r})'))
    (tmp_path / "system.py").write_text((tmp_path / "system.py").read_text().replace('"planar_reach"',
                                                                                     '"planar_twice"'))
    with pytest.raises(ScenarioError, match="check 'speed' is declared twice"):
        load_path(tmp_path)

"""simulate at C speed (issue 30 item 2): a Co-Simulation FMU stepped from ``runtime/open_loop.c``.

Every Reference FMU that the bench imports in Co-Simulation is simulated twice, its steps from C
and from Python (``BENCH_COMPILED_LOOP=0``'s path): the same times, the same values to the bit,
the same end (Stair asks to terminate at t = 9 s, FMI 2 by fmi2Discard, FMI 3 by
terminateSimulation: the C loop hands that step back to Python). Input tables too, with a jump
on a communication point and a ramp between them. Model Exchange keeps its Python loop (FMPy's
CVode drives the FMU there).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import harness.fmi.simulation as sim
from harness.fmi.fmu import FMU
from harness.fmi.simulation import read_input_csv, simulate_fmu

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference-fmus"
pytestmark = pytest.mark.skipif(not REFERENCE.is_dir(), reason=f"no Reference FMUs at {REFERENCE}")
CS_MODELS = ("BouncingBall", "Dahlquist", "Feedthrough", "Resource", "Stair", "VanDerPol")


def _both(monkeypatch, *args, **kw):
    out = []
    for c in (True, False):
        monkeypatch.setattr(sim, "_C_LOOP", c)
        out.append(simulate_fmu(*args, **kw))
    return out


def _same(a, b):
    assert np.array_equal(a.t, b.t) and a.terminated_at == b.terminated_at
    assert list(a.columns) == list(b.columns)
    for k in a.columns:
        x, y = a.columns[k], b.columns[k]
        assert len(x) == len(y) and all(type(p) is type(q) for p, q in zip(x, y)), k
        assert np.array_equal(np.asarray(x), np.asarray(y)), k


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("model", CS_MODELS)
def test_every_reference_fmu_gives_the_same_result_from_c(model, version, monkeypatch):
    path = REFERENCE / f"fmi{version}" / f"{model}.fmu"
    c, py = _both(monkeypatch, path, "CS")
    _same(c, py)
    assert len(c.t) > 10
    if model == "Stair":
        assert c.terminated_at == pytest.approx(9.0)


def test_scalar_float_outputs_go_through_c_and_others_stay_in_python():
    with FMU(REFERENCE / "fmi2" / "VanDerPol.fmu") as f:
        inst = f.instantiate("CS", "plan")
        try:
            assert sim._open_loop_plan(inst, [f.variable(n) for n in f.outputs], None, np.arange(3.0)) is not None
        finally:
            inst.free()
    with FMU(REFERENCE / "fmi2" / "Feedthrough.fmu") as f:      # Integer and Boolean outputs: Python
        inst = f.instantiate("CS", "plan")
        try:
            assert sim._open_loop_plan(inst, [f.variable(n) for n in f.outputs], None, np.arange(3.0)) is None
        finally:
            inst.free()


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("table", ["time,Float64_continuous_input\n0,0\n0.5,0\n0.5,1\n1,1\n",
                                   "time,Float64_continuous_input\n0,-1\n0.33,2\n0.71,0.25\n1,3\n"],
                         ids=["jump", "ramp"])
def test_input_tables_give_the_same_result_from_c(table, version, tmp_path, monkeypatch):
    path = REFERENCE / f"fmi{version}" / "Feedthrough.fmu"
    (tmp_path / "in.csv").write_text(table)
    with FMU(path) as f:
        inputs = read_input_csv(tmp_path / "in.csv", f)
        inst = f.instantiate("CS", "plan")
        try:
            from fmpy.simulation import Input

            inp = Input(inst._f, f.model_description, inputs)
            plan = sim._open_loop_plan(inst, [f.variable("Float64_continuous_output")], inp, np.linspace(0, 1, 11))
            assert plan is not None and plan.U is not None and plan.U.shape == (10, 1)
        finally:
            inst.free()
    c, py = _both(monkeypatch, path, "CS", stop_time=1.0, step=0.01, inputs=inputs,
                  outputs=["Float64_continuous_output"])
    _same(c, py)
    y = np.asarray(c["Float64_continuous_output"])
    assert np.ptp(y) > 0.5                                      # the table drove the output

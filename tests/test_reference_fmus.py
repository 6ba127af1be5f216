"""The importer against the Modelica Association's Reference FMUs (../shared/reference-fmus).

- Co-Simulation must reproduce the results the Reference FMUs ship (their own fixed-step
  CS run of the DefaultExperiment), for the columns both have.
- Model Exchange (CVode with the bench's event handling) must match FMPy's own
  ``simulate_fmu(..., fmi_type="ModelExchange", solver="CVode")`` to 1e-6 relative.
- Features the importer does not implement are refused by name before the run.
"""
from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.base.errors import BindingError, FMUModeError, UnsupportedFeatureError
from harness.fmi.fmu import FMU
from harness.fmi.simulation import read_input_csv, simulate_fmu

REF = Path(__file__).resolve().parents[2] / "shared" / "reference-fmus"
if not REF.is_dir():                                   # CI clones next to a copy of shared/
    REF = Path(__file__).resolve().parents[1].parent / "shared" / "reference-fmus"
pytestmark = pytest.mark.skipif(not REF.is_dir(), reason=f"no Reference FMUs at {REF}")

ALL = sorted(str(p.relative_to(REF)) for p in REF.glob("fmi*/*.fmu")) if REF.is_dir() else []
RUNNABLE = [p for p in ALL if not p.endswith("Clocks.fmu")]
#: Roberts_out.csv is byte-identical to BouncingBall_out.csv upstream: no reference for Roberts
WITH_RESULT = [p for p in RUNNABLE if not p.endswith("Roberts.fmu")]


def shipped(model: str) -> tuple[list[str], list[list[str]]]:
    with (REF / "results" / f"{model}_out.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def _values(cell: str):
    """A shipped cell: a number, true/false, a string, a hex binary, or a space-separated array."""
    return cell.split(" ") if " " in cell and all(_is_num(x) for x in cell.split(" ")) else [cell]


def _is_num(x: str) -> bool:
    try:
        float(x)
        return True
    except ValueError:
        return False


def _same(ours, ref: str, rtol=1e-9, atol=1e-12) -> bool:
    if isinstance(ours, bool):
        return ref.lower() == str(ours).lower()
    if isinstance(ours, bytes):
        return ours.hex() == ref.lower()
    if isinstance(ours, str):
        return ours == ref
    return abs(float(ours) - float(ref)) <= atol + rtol * abs(float(ref))


@pytest.mark.parametrize("rel", WITH_RESULT)
def test_co_simulation_matches_the_shipped_result(rel):
    model = Path(rel).stem
    header, rows = shipped(model)
    t_ref = np.array([float(r[0]) for r in rows])
    with FMU(REF / rel) as fmu:
        step = float(t_ref[1] - t_ref[0])
        res = simulate_fmu(fmu, "CS", start_time=float(t_ref[0]),
                           stop_time=float(t_ref[-1]) if model != "Stair" else 10.0,
                           step=step)
    # the same grid (Stair: the FMU asks to terminate at t = 9 s, where the shipped result ends too)
    assert len(res.t) == len(t_ref), (len(res.t), len(t_ref))
    assert np.allclose(res.t, t_ref, rtol=0, atol=1e-12)
    shared = [c for c in header[1:] if c in res.columns or f"{c}[1]" in res.columns]
    assert shared, f"no column of {model}_out.csv in the FMU's outputs"
    if model == "Stair":
        assert res.terminated_at == pytest.approx(9.0)
    for j, col in enumerate(header[1:], start=1):
        if col not in shared:
            continue
        for i, row in enumerate(rows):
            refs = _values(row[j])
            ours = [res.columns[col][i]] if col in res.columns else [res.columns[f"{col}[{k + 1}]"][i]
                                                                      for k in range(len(refs))]
            assert all(_same(o, r) for o, r in zip(ours, refs)), (model, col, res.t[i], ours, refs)


def _fmpy_me(path: Path, stop: float, step: float, start: float):
    from fmpy import simulate_fmu as fmpy_simulate

    return fmpy_simulate(str(path), fmi_type="ModelExchange", solver="CVode", start_time=start, stop_time=stop,
                         output_interval=step, step_size=step, relative_tolerance=1e-10, record_events=False)


@pytest.mark.parametrize("rel", RUNNABLE)
def test_model_exchange_matches_fmpy_cvode(rel):
    path = REF / rel
    with FMU(path) as fmu:
        de = fmu.default_experiment
        start = float(de.startTime or 0.0)
        stop = float(de.stopTime)
        step = float(de.stepSize) if de.stepSize else (stop - start) / 100
        if Path(rel).stem == "Roberts":  # 1e8 s is beyond FMPy's 500 CVode steps per output interval at 1e-10
            stop, step = 100.0, 1.0
        ours = simulate_fmu(fmu, "ME", start_time=start, stop_time=stop, step=step, tolerance=1e-10)
        names = [n for n in fmu.outputs if fmu.variables[n].type not in ("String", "Binary")]
        shapes = {n: fmu.variables[n].shape for n in names}
    ref = _fmpy_me(path, stop, step, start)
    n = min(len(ref), len(ours.t))
    assert n >= len(ours.t) - 1 and n > 1
    assert np.allclose(ours.t[:n], ref["time"][:n], rtol=1e-12, atol=1e-12)
    for name in names:
        r = np.asarray(ref[name][:n], dtype=float).reshape(n, -1)
        cols = [name] if not shapes[name] else [f"{name}[{k + 1}]" for k in range(r.shape[1])]
        o = np.column_stack([np.asarray(ours.columns[c][:n], dtype=float) for c in cols])
        scale = np.maximum(np.abs(r).max(axis=0), 1e-3)
        err = float((np.abs(o - r).max(axis=0) / scale).max())
        assert err <= 1e-6, (rel, name, err)


@pytest.mark.parametrize("version", [2, 3])
def test_bouncing_ball_bounces_in_model_exchange(version):
    res = simulate_fmu(REF / f"fmi{version}" / "BouncingBall.fmu", "ME")
    h, v = res["h"].astype(float), res["v"].astype(float)
    assert h.min() >= -1e-6, f"the ball fell through the floor to h = {h.min():.3g} m"
    assert res.events >= 5
    ups = np.nonzero((v[:-1] < 0) & (v[1:] > 0))[0]
    assert len(ups) >= 3, "the velocity must reverse at the bounces"
    # after each bounce the ball comes back up with e = 0.7 of its speed: the second apex lower than the first
    apex = [h[i:j].max() for i, j in zip(ups[:-1], ups[1:])]
    assert all(a2 < a1 for a1, a2 in zip(apex, apex[1:]))


def test_a_start_time_other_than_zero():
    """Roberts starts at t = 1e-5 s; y1 + y2 + y3 = 1 is conserved by the equations."""
    for kind, stop in (("ME", 1e3), ("CS", 1e-2)):
        res = simulate_fmu(REF / "fmi3" / "Roberts.fmu", kind, stop_time=stop)
        assert res.t[0] == pytest.approx(1e-5, rel=1e-12)
        total = res["y1"].astype(float) + res["y2"].astype(float) + res["y3"].astype(float)
        assert np.abs(total - 1).max() < 1e-6, kind
        y3 = res["y3"].astype(float)
        assert y3[-1] > 0 and np.all(np.diff(y3) >= 0), "y3 is produced and never consumed"


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("kind", ["CS", "ME"])
def test_every_type_is_read_and_written_feedthrough(version, kind):
    """Feedthrough copies each input to its output: every FMI type, including the extremes
    of the 64-bit integers, strings and binaries, round-trips."""
    path = REF / f"fmi{version}" / "Feedthrough.fmu"
    with FMU(path) as fmu:
        inst = fmu.instantiate(kind)
        try:
            starts = {"Float64_fixed_parameter": 1.0, "String_input": "FMI is awesome!", "Boolean_input": True,
                      "Enumeration_input": 2, "Float64_discrete_input": 3.5}
            ints = ({"Int32_input": -2147483648} if version == 2 else
                    {"Int8_input": -128, "UInt8_input": 255, "Int16_input": -32768, "UInt16_input": 65535,
                     "Int32_input": -2147483648, "UInt32_input": 4294967295, "Int64_input": -9223372036854775808,
                     "UInt64_input": 18446744073709551615, "Binary_input": b"\x00\xffbench",
                     "Float32_discrete_input": 0.25})
            starts.update(ints)
            inst.setup(values=starts)
            out = inst.get_values([n.replace("_input", "_output") for n in starts if n.endswith("_input")])
            for name, val in starts.items():
                if name.endswith("_input"):
                    assert out[name.replace("_input", "_output")] == val, name
            # a discrete input may not change in continuous-time mode (ME); in CS it may between steps
            if kind == "ME":
                with pytest.raises(FMUModeError, match="Int32_input.*continuousTime.*event mode"):
                    inst.set_values({"Int32_input": 5})
                inst.enter_event_mode()
                inst.set_values({"Int32_input": 5})
                inst.event_iteration()
                inst.enter_continuous_time_mode()
            else:
                inst.set_values({"Int32_input": 5})
            assert inst.get_values(["Int32_output"])["Int32_output"] == 5
            with pytest.raises(FMUModeError, match="fixed parameter only before initialisation"):
                inst.set_values({"Float64_fixed_parameter": 2.0})
        finally:
            inst.free()


def test_input_table_with_64_bit_extremes():
    res = simulate_fmu(REF / "fmi3" / "Feedthrough.fmu", "CS", step=0.5,
                       inputs=read_input_csv(REF / "results" / "Feedthrough_in.csv",
                                             FMU(REF / "fmi3" / "Feedthrough.fmu")))
    assert res["UInt64_output"][-1] == 18446744073709551615
    assert res["Int64_output"][0] == -9223372036854775808


def test_fmi3_arrays_statespace():
    """der(x) = Ax + Bu, y = Cx + Du with arrays set as start values: y(∞) = (I − CA⁻¹B)u."""
    A = np.diag([-1.0, -2.0, -4.0])
    res = simulate_fmu(REF / "fmi3" / "StateSpace.fmu", "ME", stop_time=20.0,
                       start_values={"A": A, "x0": [0.0, 0.0, 0.0]})
    y = np.array([float(res[f"y[{k}]"][-1]) for k in (1, 2, 3)])
    u = np.array([1.0, 2.0, 3.0])
    assert np.allclose(y, u - np.linalg.solve(A, u), rtol=1e-6)


def test_unsupported_features_are_refused_by_name():
    for kind in ("CS", "ME"):
        with pytest.raises(UnsupportedFeatureError, match="Scheduled Execution.*clocks.*inClock1"):
            simulate_fmu(REF / "fmi3" / "Clocks.fmu", kind)
    with pytest.raises(UnsupportedFeatureError, match="structural parameters \\(n\\)"):
        simulate_fmu(REF / "fmi3" / "StateSpace.fmu", "CS", start_values={"n": 2})


def test_bad_input_column_names_the_fmu(tmp_path):
    bad = tmp_path / "in.csv"
    bad.write_text("time,Int32_inptu\n0,1\n")
    with pytest.raises(BindingError, match="Int32_inptu.*Feedthrough.*closest: Int32_input"):
        read_input_csv(bad, FMU(REF / "fmi2" / "Feedthrough.fmu"))


def test_simulate_cli(tmp_path):
    out = tmp_path / "bb.csv"
    p = subprocess.run([sys.executable, "-m", "harness", "simulate", str(REF / "fmi2" / "BouncingBall.fmu"),
                        "--interface", "ME", "--stop-time", "2", "--output", str(out)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["time", "h", "v"] and len(rows) == 202
    assert min(float(r[1]) for r in rows[1:]) >= -1e-6
    p = subprocess.run([sys.executable, "-m", "harness", "simulate", str(REF / "fmi3" / "Clocks.fmu")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "clocks" in p.stderr, p.stderr
    p = subprocess.run([sys.executable, "-m", "harness", "simulate", str(REF / "fmi3" / "Dahlquist.fmu"),
                        "--start", "kk=2"], capture_output=True, text=True)
    assert p.returncode == 2 and "'kk'" in p.stderr and "closest: k" in p.stderr and "Traceback" not in p.stderr


def test_co_simulation_early_return_is_stepped_on():
    """FMI 3 BouncingBall returns early from doStep at each bounce (earlyReturnAllowed, as it
    offers): the importer steps on from lastSuccessfulTime and the result is the shipped one."""
    with FMU(REF / "fmi3" / "BouncingBall.fmu") as fmu:
        inst = fmu.instantiate("CS")
        try:
            early = []
            raw = inst._f.doStep

            def spy(t, h, *a):
                out = raw(t, h, *a)
                early.append(bool(out[2]))
                return out

            inst._f.doStep = spy
            inst.setup()
            header, rows = shipped("BouncingBall")
            for k in range(1, len(rows)):
                t_prev, t = float(rows[k - 1][0]), float(rows[k][0])
                assert inst.do_step(t_prev, t - t_prev) == t
                got = inst.get_values(["h", "v"])
                assert _same(got["h"], rows[k][1]) and _same(got["v"], rows[k][2]), (t, got, rows[k])
        finally:
            inst.free()
    assert sum(early) >= 5, "the ball bounces at least five times in 3 s"

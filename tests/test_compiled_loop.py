"""The compiled closed loop (issue 14, item 1): plant FMU and controller FMU stepped from C.

Every run through ``runtime/closed_loop.c`` is compared with the same run through the Python
loop of :func:`harness.sim.cosim.simulate` (``BENCH_COMPILED_LOOP=0``), which makes the same FMI
calls one by one from Python: the recorded outputs, inputs, controller signals and
every-step tracks must be equal to the bit, and a run that ends early must end at the same
step for the same reason.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness.sim import compiled
from harness.spec.registry import load_scenario
from harness.studies.runner import Runner
from harness.toolchain.build import build_model

ROOT = Path(__file__).resolve().parents[1]


def _both(fmu_dir, s, monkeypatch):
    out = []
    for flag in ("1", "0"):
        monkeypatch.setenv("BENCH_COMPILED_LOOP", flag)
        with Runner(fmu_dir) as R:
            out.append(R.run(s))
    return out


def _same(a, b):
    assert (a.status, a.reason) == (b.status, b.reason)
    for name in ("t", "values", "inputs", "signals", "track_t", "track"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        assert np.array_equal(x, y, equal_nan=True), (name, np.nanmax(np.abs(x - y)))


@pytest.mark.parametrize("scenario,name,version,horizon", [
    ("handwriting_eq5.toml", "HandwritingEq5", 2, 1.0),
    ("handwriting_eq5.toml", "HandwritingEq5", 3, 0.3),
    ("handwriting_adaptive.toml", "HandwritingAdaptive", 2, 0.3),
    ("finger_eq24.toml", "FingerEq24", 2, 0.3),
    ("finger_eq29.toml", "FingerEq29", 3, 0.3)])
def test_compiled_loop_equals_the_python_loop(scenario, name, version, horizon, fmu_dir, monkeypatch):
    s = replace(load_scenario(ROOT / "scenarios" / scenario), controller_fmu=name, fmi_version=version,
                horizon=horizon)
    with Runner(fmu_dir) as R:
        assert compiled.applies(R.instance(s), R.controller(s), "sample-and-hold")
    a, b = _both(fmu_dir, s, monkeypatch)
    assert a.ok and len(a.t) > 10 and a.track.shape[0] == int(round(horizon / s.step)) + 1
    _same(a, b)


def test_a_bound_left_ends_both_loops_at_the_same_record(fmu_dir, monkeypatch):
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    s = replace(s, controller_fmu="HandwritingEq5", horizon=1.0)
    with Runner(fmu_dir) as R:
        x = R.run(replace(s, horizon=0.2))["x"]
    x0, xm = float(x[0]), float(x[len(x) // 2])          # a bound crossed within the first 0.1 s
    mid = 0.5 * (x0 + xm)
    s = replace(s, bounds={**s.bounds, "x": (-10.0, mid) if xm > x0 else (mid, 10.0)})
    a, b = _both(fmu_dir, s, monkeypatch)
    assert a.status == "failed" and "x = " in a.reason and "left its bound" in a.reason, a.reason
    assert a.t[-1] < 0.1
    _same(a, b)


@pytest.fixture(scope="module")
def fault_dir(tmp_path_factory, fmu_dir):
    """The plant with an FMI error from t = 0.01 s, beside the ordinary controller FMUs."""
    import shutil

    out = tmp_path_factory.mktemp("fault")
    build_model(ROOT / "models" / "HandwritingRobot.mo", out, fmi_versions=(2,),
                extra_cflags=("-DBENCH_FAULT_KIND=3", "-DBENCH_FAULT_TIME=0.01", "-DBENCH_FAULT_X0=-10.0"))
    shutil.copy(fmu_dir / "fmi2" / "HandwritingEq5.fmu", out / "fmi2")
    return out


def test_an_fmu_error_ends_both_loops_with_the_same_reason(fault_dir, monkeypatch):
    s = replace(load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml"), controller_fmu="HandwritingEq5",
                horizon=0.1)
    a, b = _both(fault_dir, s, monkeypatch)
    assert a.status == "failed" and "fmi2DoStep at t = 0.01" in a.reason and "injected FMI error" in a.reason, \
        a.reason
    _same(a, b)


def test_a_python_law_keeps_the_python_loop(fmu_dir):
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    with Runner(fmu_dir) as R:
        assert not compiled.applies(R.instance(s), s.make_controller(), "sample-and-hold")
        assert not compiled.applies(R.instance(s), R.controller(replace(s, controller_fmu="HandwritingEq5")),
                                    "jacobi")


def test_a_watched_run_goes_in_pieces_and_is_the_same_to_the_bit(fmu_dir):
    """With a watch (verify's wall-clock limit and progress) the C loop runs in pieces of
    compiled.PIECE steps and the watch sees each piece's end; the run is the unwatched one, bit
    for bit, and a watch that says stop ends it there with its reason (issue 30: a compiled law
    must keep verify --timeout)."""
    from harness.sim.cosim import bind, simulate

    s = replace(load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml"), controller_fmu="HandwritingEq5",
                horizon=1.0)
    seen: list[float] = []
    with Runner(fmu_dir) as R:
        ctl, inst = R.controller(s), R.instance(s)
        b = bind(R.fmu_of(s), ctl)
        kw = dict(horizon=s.horizon, h=s.step, start_values=s.start_values(), tolerance=s.tolerance,
                  record_every=s.record_every)
        plain = simulate(inst, ctl, b, **kw)
        watched = simulate(inst, ctl, b, watch=lambda t: seen.append(t) or "", **kw)
        stopped = simulate(inst, ctl, b, watch=lambda t: "over the limit" if t > 0.5 else "", **kw)
    _same(plain, watched)
    n = int(round(s.horizon / s.step))
    assert seen == pytest.approx([k * compiled.PIECE * s.step for k in range(1, n // compiled.PIECE + 1)])
    assert stopped.status == "failed" and stopped.reason == "over the limit"
    assert 0.5 < stopped.t[-1] < 0.5 + compiled.PIECE * s.step + 1e-9

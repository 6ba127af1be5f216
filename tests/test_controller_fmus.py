"""Controller FMUs: each law of the bench as FMI 2.0 and 3.0 Co-Simulation, against the Python law.

The FMU's C is generated from the function the Python law calls (harness.toolchain.ctlfmu); these tests
hold the compiled FMU to the Python law, to the bit, at 50 random states in sequence (the integrals
W_c and Θ̂ carry over from one state to the next), at random parameters and random
communication steps, and run closed loops with the FMU in place of the Python law.
"""
from __future__ import annotations

import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness.base.errors import BuildError, ScenarioError
from harness.fmi.fmu import FMU
from harness.spec import registry as systems
from harness.spec.registry import load_scenario
from harness.studies.runner import Runner
from harness.toolchain.ctlfmu import FMUController, build_controller, controller_fmu_path

ROOT = Path(__file__).resolve().parents[1]
PLANAR = ROOT / "examples" / "planar_reach"


def _specs():
    out = [(sys_name, spec) for sys_name in ("handwriting", "finger") for spec in systems.get(sys_name).controller_fmus]
    planar = systems.load_path(PLANAR, str(PLANAR / "system.py"))
    out += [("planar_reach", spec) for spec in planar.controller_fmus]
    return out


SPECS = _specs()


@pytest.fixture(scope="module")
def planar_ctl_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("planar_ctl")
    for _, spec in SPECS:
        if _ == "planar_reach":
            build_controller(spec, out)
    return out


def _fmu_dir(system_name, fmu_dir, planar_ctl_dir):
    return planar_ctl_dir if system_name == "planar_reach" else fmu_dir


def test_every_law_has_a_controller_fmu():
    names = {spec.name for _, spec in SPECS}
    assert {"HandwritingEq5", "HandwritingAdaptive", "FingerEq24", "FingerEq29"} <= names
    assert any(s == "planar_reach" for s, _ in SPECS)         # a user's system ships its own law too


def _random_inputs(rng, spec):
    y = []
    for s in spec.inputs:
        if s.unit == "rad":
            y.append(rng.uniform(-1.5, 1.5))
        elif s.unit == "rad/s":
            y.append(rng.normal(0.0, 0.5))
        else:                                   # positions [m]
            y.append(rng.uniform(-0.1, 0.15))
    return np.array(y)


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("system_name,spec", SPECS, ids=[s.name for _, s in SPECS])
def test_fmu_equals_python_law_at_50_random_states(system_name, spec, version, fmu_dir, planar_ctl_dir):
    rng = np.random.default_rng([13, version, len(spec.name)])
    params = {p.name: p.value * rng.uniform(0.8, 1.2) if p.value else rng.uniform(-0.05, 0.05)
              for p in spec.parameters}
    py = spec.python(params)
    path = controller_fmu_path(_fmu_dir(system_name, fmu_dir, planar_ctl_dir), spec.name, version)
    fmu = FMU(path)
    ctl = FMUController(fmu, py.reads, py.writes, py.signal_names, params)
    assert tuple(py.reads) == tuple(s.name for s in spec.inputs)
    assert tuple(py.writes) == tuple(s.name for s in spec.outputs)
    assert tuple(py.signal_names) == tuple(s.name for s in spec.integrals)
    try:
        py.reset()
        ctl.reset()
        t, worst_u, worst_s, scale = 0.0, 0.0, 0.0, 0.0
        for k in range(50):
            y = _random_inputs(rng, spec)
            if k:
                h = rng.uniform(1e-5, 1e-3)
                t += h
                py.observe(t, y, h)
                ctl.observe(t, y, h)
            u_py, u_fmu = py(t, y), ctl(t, y)
            s_py, s_fmu = py.signals(), ctl.signals()
            worst_u = max(worst_u, float(np.max(np.abs(u_py - u_fmu))))
            worst_s = max(worst_s, float(np.max(np.abs(s_py - s_fmu))))
            scale = max(scale, float(np.max(np.abs(u_py))))
        assert scale > 1e-3                       # the law did something
        assert worst_u == 0.0 and worst_s == 0.0, (worst_u, worst_s)     # the trace is exact (issue 30)
    finally:
        ctl.close()
        fmu.close()


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("system_name,spec", SPECS, ids=[s.name for _, s in SPECS])
def test_controller_fmu_validates_and_ships_sources(system_name, spec, version, fmu_dir, planar_ctl_dir):
    path = controller_fmu_path(_fmu_dir(system_name, fmu_dir, planar_ctl_dir), spec.name, version)
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(path)) == []
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    assert "sources/model_gen.c" in names and "sources/model_core.c" in names
    with FMU(path) as f:
        assert not f.supports("ME") and f.supports("CS")
        assert {p.name for p in spec.parameters} <= set(f.parameters)
        assert all(f.variables[p.name].description for p in spec.parameters)


def _outputs_without_inputs(path: Path, version: int) -> dict[str, float]:
    """The FMU's outputs after initialisation with no input set, read through FMPy (as a master
    that reads outputs before its first exchange, e.g. OMSimulator's initialisation)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(path))
    where = extract(str(path))
    outs = [v for v in md.modelVariables if v.causality == "output"]
    if version == 2:
        f = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier)
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        vals = f.getReal([v.valueReference for v in outs])
    else:
        f = FMU3Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier)
        f.instantiate()
        f.enterInitializationMode(startTime=0.0)
        f.exitInitializationMode()
        vals = f.getFloat64([v.valueReference for v in outs])
    f.terminate()
    f.freeInstance()
    return {v.name: x for v, x in zip(outs, vals)}


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("system_name,spec", SPECS, ids=[s.name for _, s in SPECS])
def test_controller_fmu_is_finite_at_its_start_values(system_name, spec, version, fmu_dir, planar_ctl_dir):
    # issue 27 item 12: the adaptive law's FMU gave NaN at all-zero inputs (P_φ of eq 37 is 0/0
    # where J_φ vanishes), 604 "getReal returned NAN" in OMSimulator
    out = _outputs_without_inputs(controller_fmu_path(_fmu_dir(system_name, fmu_dir, planar_ctl_dir),
                                                      spec.name, version), version)
    assert out and all(np.isfinite(v) for v in out.values()), out
    assert any(v != 0.0 for v in out.values())            # the law acted on the start values


def test_a_law_undefined_at_its_start_values_is_refused_at_build(tmp_path):
    adaptive = next(spec for _, spec in SPECS if spec.name == "HandwritingAdaptive")
    zeros = replace(adaptive, name="AdaptiveAtZero", inputs=tuple(replace(s, start=0.0) for s in adaptive.inputs))
    with pytest.raises(BuildError, match=r"AdaptiveAtZero: output\(s\) u\[2\], .*not finite at the inputs' start"):
        build_controller(zeros, tmp_path)
    assert not list(tmp_path.rglob("*.fmu"))


@pytest.mark.parametrize("scenario,name", [("handwriting_eq5.toml", "HandwritingEq5"),
                                           ("handwriting_adaptive.toml", "HandwritingAdaptive"),
                                           ("finger_eq24.toml", "FingerEq24"), ("finger_eq29.toml", "FingerEq29")])
def test_fmu_controller_in_the_loop_equals_python_law(scenario, name, fmu_dir):
    s = load_scenario(ROOT / "scenarios" / scenario).expand()[0]
    s = replace(s, horizon=min(s.horizon, 1.0))
    with Runner(fmu_dir) as r:
        a = r.run(s)
        b = r.run(replace(s, controller_fmu=name))
    assert a.ok and b.ok, (a.reason, b.reason)
    assert len(a.t) == len(b.t)
    for col in [n for n in a.names if n in ("x", "y", "Y", "q[1]", "q[2]", "q[3]")]:
        assert np.max(np.abs(a[col] - b[col])) <= 1e-10, col
    assert np.max(np.abs(a.signals - b.signals)) <= 1e-10
    assert np.max(np.abs(a.inputs - b.inputs)) <= 1e-10


def test_controller_fmu_must_fit_the_law(fmu_dir):
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    with Runner(fmu_dir) as r:
        with pytest.raises(ScenarioError, match="does not implement"):
            r.run(replace(s, controller_fmu="HandwritingAdaptive"))
        with pytest.raises(ScenarioError, match="HandwritingEq5"):
            r.run(replace(s, controller_fmu="NoSuchLaw"))


def test_a_study_with_a_controller_fmu_never_runs_the_python_batch_law():
    from harness.studies.montecarlo import batchable, load_study

    spec = load_study(ROOT / "studies" / "mc_eq5.toml")
    interpreted = replace(spec, base=replace(spec.base, law_mode="interpreted"))
    assert batchable(interpreted)
    assert not batchable(spec)          # the law compiled: one run after the other in C (issue 30)
    assert not batchable(replace(interpreted, base=replace(interpreted.base, controller_fmu="HandwritingEq5")))
    assert not batchable(replace(interpreted, base=replace(interpreted.base, master="jacobi")))

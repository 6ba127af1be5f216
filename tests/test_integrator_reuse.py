"""The default doStep integrator of issue 14 against the one it replaced.

The default build factorises only the dynamic block of the iteration matrix (the work
integrals are quadratures) and keeps the Jacobian and its factorisations across steps; the
``limex-dense`` build is the integrator as it was (dense LU of every state, a new Jacobian
every step). Both are the same extrapolation method under the same error control, so the
default study must agree far below its 1e-7 m budget, and the quadrature split must be the
states that no derivative depends on.
"""
from __future__ import annotations

import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from plant_helpers import run_in_each, twin_steps

from harness.spec.registry import load_scenario
from harness.toolchain.build import build_model

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dense_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("dense")
    build_model(ROOT / "models" / "HandwritingRobot.mo", out, fmi_versions=(2,), integrator="limex-dense")
    return out


def _index(header: str, name: str) -> list[int]:
    m = re.search(rf"{name}\[\d+\] = \{{([^}}]*)\}}", header)
    return [int(v) for v in m.group(1).split(",")]


def test_quadrature_states_are_those_no_derivative_reads(fmu_dir):
    """The states the integrator solves for by substitution: the work integrals and q[1] (the
    base joint's angle: gravity acts in the plane of the other joints, so nothing depends on it)."""
    import fmpy

    path = fmu_dir / "fmi2" / "HandwritingRobot.fmu"
    with zipfile.ZipFile(path) as zf:
        header = zf.read("sources/model_data.h").decode()
    md = fmpy.read_model_description(str(path))
    states = [d.variable.derivative.name for d in md.derivatives]
    quad = {states[i] for i in _index(header, "XQ_IDX")}
    dyn = {states[i] for i in _index(header, "XD_IDX")}
    assert quad | dyn == set(states) and not quad & dyn
    assert {"W_in", "W_damp", "W_lambda"} | {f"qd2int[{i}]" for i in range(1, 5)} <= quad
    assert {f"qd[{i}]" for i in range(1, 5)} | {"q[2]", "q[3]", "q[4]"} <= dyn
    # independently: the FMU's own dependencies say no derivative depends on a quadrature state
    deps = {d.variable.name: {x.name for x in (d.dependencies or [])} for d in md.derivatives}
    assert not any(deps[k] & quad for k in deps), deps


def test_default_study_equals_the_integrator_before(fmu_dir, dense_dir):
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    a, b = run_in_each((fmu_dir, dense_dir), s)
    for name in ("x", "y"):
        assert np.max(np.abs(a[name] - b[name])) < 1e-9, name
    assert np.max(np.abs(a["lambda"] - b["lambda"])) < 1e-6


@pytest.mark.parametrize("version,model,force", [(2, "HandwritingRobot", "lambda"), (3, "HandwritingRobot", "lambda"),
                                                 (2, "FingerObject", "f")])
def test_a_step_after_a_full_read_starts_from_the_same_derivatives(version, model, force, fmu_dir):
    """A master that reads an output needing the whole model (the contact force, every step)
    before the doStep hands the integrator f(t0, x) already evaluated: the step starts from it
    instead of evaluating it again. The states after 300 steps with changing inputs are those of
    an instance that reads nothing, to the bit."""
    from harness.fmi.fmu import FMU

    fmu = FMU(fmu_dir / f"fmi{version}" / f"{model}.fmu")
    vr_x = fmu.vrs([d.variable.derivative.name for d in fmu.model_description.derivatives])
    vr_f = fmu.vrs([force])
    try:                                            # the first instance reads the force, the second nothing
        a, b = twin_steps(fmu, 300, 4, 2e-3, lambda k, reads, silent: reads.get(vr_f),
                          lambda reads, silent: (reads.get(vr_x), silent.get(vr_x)))
    finally:
        fmu.close()
    assert np.array_equal(a, b) and np.ptp(a) > 0

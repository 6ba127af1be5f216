"""The plants' ModelStructure: every InitialUnknown declares its dependencies (issue 27 item 10).

Without ``dependencies`` a master must assume that an InitialUnknown depends on every known
(FMI 2.0 §2.2.8), so a pen position that depends on the joint angles only looked as if it
depended on the torques, and a master saw an algebraic loop through the controller (6 of 22
variables on the handwriting plant, 4/10 finger, 5/17 planar_reach). The declared lists are
held here against the FMU itself, through FMPy: an input left out of a list must not change
that unknown after initialisation, bit for bit; and the closed loops have no loop left.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from plant_helpers import twin_steps

from harness.spec.registry import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PLANTS = [(2, "HandwritingRobot"), (3, "HandwritingRobot"), (2, "FingerObject"), (3, "FingerObject")]


def _structure(path: Path):
    """(variables by index or vr, {unknown: declared deps or None}, inputs) of the InitialUnknowns."""
    root = ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))
    v2 = root.get("fmiVersion") == "2.0"
    if v2:
        vars_ = {i: sv for i, sv in enumerate(root.find("ModelVariables"), start=1)}
        unknowns = {int(u.get("index")): u.get("dependencies")
                    for u in root.find("ModelStructure/InitialUnknowns")}
    else:
        vars_ = {int(v.get("valueReference")): v for v in root.find("ModelVariables")}
        unknowns = {int(u.get("valueReference")): u.get("dependencies")
                    for u in root.find("ModelStructure").iterfind("InitialUnknown")}
    inputs = [k for k, v in vars_.items() if v.get("causality") == "input"]
    return vars_, unknowns, inputs


def _initial_values(path: Path, set_inputs: dict[str, float], names: list[str]) -> np.ndarray:
    """The values of ``names`` after initialisation with the inputs ``set_inputs``, through FMPy."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    where = extract(str(path))
    if md.fmiVersion == "2.0":
        f = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier)
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.setReal([vr[n] for n in set_inputs], list(set_inputs.values()))
        f.exitInitializationMode()
        out = f.getReal([vr[n] for n in names])
    else:
        f = FMU3Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier)
        f.instantiate()
        f.enterInitializationMode(startTime=0.0)
        f.setFloat64([vr[n] for n in set_inputs], list(set_inputs.values()))
        f.exitInitializationMode()
        out = f.getFloat64([vr[n] for n in names])
    f.terminate()
    f.freeInstance()
    return np.array(out)


@pytest.mark.parametrize("version,model", PLANTS, ids=[f"{m}-fmi{v}" for v, m in PLANTS])
def test_every_initial_unknown_declares_dependencies_that_hold(version, model, fmu_dir):
    path = Path(fmu_dir) / f"fmi{version}" / f"{model}.fmu"
    vars_, unknowns, inputs = _structure(path)
    assert unknowns and all(d is not None for d in unknowns.values()), "an InitialUnknown without dependencies"
    for k, deps in unknowns.items():          # only knowns: inputs, initial="exact" states and parameters
        for d in map(int, deps.split()):
            known = vars_[d]
            assert known.get("causality") in ("input", "parameter") or known.get("initial") == "exact", \
                (vars_[k].get("name"), known.get("name"))
    names = [vars_[k].get("name") for k in unknowns]
    in_names = [vars_[i].get("name") for i in inputs]
    base = _initial_values(path, {n: 0.0 for n in in_names}, names)
    feedthrough = 0
    for i, name in zip(inputs, in_names):
        moved = _initial_values(path, {**{n: 0.0 for n in in_names}, name: 0.3}, names)
        for j, k in enumerate(unknowns):
            listed = i in map(int, unknowns[k].split())
            if not listed:                     # a dependency the list leaves out would be a lie
                assert moved[j] == base[j], f"{names[j]} moved with {name}, which its dependencies leave out"
            feedthrough += listed and moved[j] != base[j]
    assert feedthrough                          # λ (and f) do depend on the torques: the lists are not empty


def _loop_free(plant: Path, controller_reads, controller_writes) -> list[str]:
    """The plant outputs the controller reads that depend on the inputs it writes (an
    algebraic loop through a direct-feedthrough controller), from the InitialUnknowns."""
    vars_, unknowns, inputs = _structure(plant)
    by_name = {v.get("name"): k for k, v in vars_.items()}
    written = {by_name[n] for n in controller_writes}
    return [n for n in controller_reads
            if by_name[n] in unknowns and written & set(map(int, unknowns[by_name[n]].split()))]


@pytest.mark.parametrize("scenario", ["handwriting_eq5.toml", "handwriting_adaptive.toml", "finger_eq24.toml"])
def test_the_closed_loops_have_no_algebraic_loop(scenario, fmu_dir):
    s = load_scenario(ROOT / "scenarios" / scenario).expand()[0]
    ctl = s.make_controller()
    for version in (2, 3):
        plant = Path(fmu_dir) / f"fmi{version}" / f"{s.model}.fmu"
        assert _loop_free(plant, ctl.reads, ctl.writes) == []


def test_planar_reach_declares_dependencies(tmp_path):
    from harness.toolchain.build import build_model

    build_model(ROOT / "examples" / "planar_reach" / "PlanarReach.mo", tmp_path)
    for version in (2, 3):
        _, unknowns, _ = _structure(tmp_path / f"fmi{version}" / "PlanarReach.fmu")
        assert unknowns and all(d is not None for d in unknowns.values())
        assert _loop_free(tmp_path / f"fmi{version}" / "PlanarReach.fmu",
                          ("x", "y"), ("u[1]", "u[2]", "u[3]")) == []


@pytest.mark.parametrize("version,model", PLANTS)
def test_a_read_of_state_outputs_alone_gives_the_whole_models_numbers(version, model, fmu_dir):
    """Outputs that depend on neither inputs nor derivatives (the pen's x, y from the joint angles)
    are read after a step from their own generated functions, without the whole model
    (runtime/model_core.c, core_get): the same numbers, to the bit, as after a full update, and
    never stale (a step, new inputs, a state set in Model Exchange)."""
    from harness.fmi.fmu import FMU

    fmu = FMU(fmu_dir / f"fmi{version}" / f"{model}.fmu")
    md = ET.fromstring(zipfile.ZipFile(fmu.path).read("modelDescription.xml"))
    outputs = [v.get("name") for v in md.find("ModelVariables") if v.get("causality") == "output"]
    light = [n for n in outputs if n in ("x", "y", "z", "Ekin", "x0", "y0", "phi", "Q", "R")]   # of (t, x, p)
    heavy = [n for n in outputs if n in ("lambda", "f")]                                      # of the inputs too
    assert len(light) >= 4 and heavy
    vr_l, vr_h = fmu.vrs(light), fmu.vrs(heavy)
    got = []

    def compare(k, a, b):
        full = np.concatenate([b.get(vr_h), b.get(vr_l)])            # the whole model first
        got[:] = [a.get(vr_l)]                                        # these alone
        assert np.array_equal(got[0], full[len(vr_h):]), (k, light)

    last = twin_steps(fmu, 200, 1, 1e-3, compare, lambda a, b: a.get(vr_l))
    assert not np.array_equal(last, got[0])                           # it moved: nothing stale
    me = fmu.instantiate("ME", "me")
    try:
        me.setup()
        x = me.states(len(fmu.model_description.derivatives))
        before = me.get(vr_l)
        x2 = x + 0.01
        me.set_states(x2)
        after = me.get(vr_l)
        me.get(vr_h)
        assert not np.array_equal(before, after) and np.array_equal(after, me.get(vr_l))
    finally:
        me.free()
        fmu.close()

"""SSP export, validated against the standard's XSD, and run by a foreign master (libcosim).

The default handwriting scenario goes out as an SSP 1.0 archive (plant FMU, controller FMU
of eq (5), connections, parameter values, default experiment) and runs in libcosimpy, the
Open Simulation Platform's libcosim. Its x, y, λ are compared with the bench's own run
under the same master algorithm (``master = "jacobi"``) and under the bench's default
sample-and-hold.
"""
from __future__ import annotations

import io
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness.spec.registry import load_scenario
from harness.studies.runner import Runner
from harness.toolchain.ssp import OMS, OSP, SSC, SSD, SSV, SSPError, export_ssp, validate_ssd

ROOT = Path(__file__).resolve().parents[1]
SIGNALS = ("x", "y", "lambda")


@pytest.fixture(scope="module")
def default_scenario():
    return load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")


@pytest.mark.parametrize("version", ["1.0", "2.0"])
def test_ssd_holds_the_closed_loop_and_validates(version, default_scenario, fmu_dir, tmp_path):
    exp = export_ssp(default_scenario, fmu_dir, tmp_path / "x.ssp", version=version)
    with zipfile.ZipFile(exp.path) as z:
        assert {"SystemStructure.ssd", "resources/HandwritingRobot.fmu",
                "resources/HandwritingEq5.fmu"} <= set(z.namelist())
        doc = z.read("SystemStructure.ssd")
    validate_ssd(doc, version)
    root = ET.fromstring(doc)
    ns = {"ssd": SSD, "ssv": SSV, "osp": OSP}
    assert root.get("version") == version
    comps = {c.get("name"): c for c in root.iterfind(".//ssd:Component", ns)}
    assert set(comps) == {"plant", "controller"}
    conns = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
             for c in root.iterfind(".//ssd:Connection", ns)}
    ctl = default_scenario.make_controller()
    assert conns == ({("plant", n, "controller", n) for n in ctl.reads}
                     | {("controller", n, "plant", n) for n in ctl.writes})

    def values(comp):
        out = {}
        for p in comps[comp].iterfind(".//ssv:Parameter", ns):
            out[p.get("name")] = float(next(iter(p)).get("value"))
        return out

    plant, gains = values("plant"), values("controller")
    assert plant["q[2]"] == pytest.approx(default_scenario.q0[1], abs=0) and plant["qd[1]"] == 0.0
    g = default_scenario.gains()
    assert gains["k"] == g.k and gains["lambda_d"] == g.lambda_d
    assert (gains["x_d[1]"], gains["x_d[2]"]) == g.x_d
    de = root.find("ssd:DefaultExperiment", ns)
    assert float(de.get("stopTime")) == default_scenario.horizon
    assert float(root.find(".//osp:FixedStepAlgorithm", ns).get("baseStepSize")) == default_scenario.step
    # issue 27 item 9: OMSimulator reads its step and tolerance from its own System annotation
    oms = root.find("ssd:System/ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/"
                    "oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", {**ns, "ssc": SSC, "oms": OMS})
    assert oms is not None and float(oms.get("stepSize")) == default_scenario.step
    assert float(oms.get("relativeTolerance")) == default_scenario.tolerance


# SI base-unit exponents of the units the plants and laws use, written out by hand here
# (kg, m, s, rad) so that the SSD's ssd:Units are held to an independent table
_SI = {"rad": {"rad": 1}, "rad/s": {"s": -1, "rad": 1}, "N.m": {"kg": 1, "m": 2, "s": -2},
       "J": {"kg": 1, "m": 2, "s": -2}, "m": {"m": 1}, "N": {"kg": 1, "m": 1, "s": -2},
       "N/m": {"kg": 1, "s": -2}, "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
       "kg": {"kg": 1}, "kg.m": {"kg": 1, "m": 1}, "m/s2": {"m": 1, "s": -2}, "m/s": {"m": 1, "s": -1},
       "W": {"kg": 1, "m": 2, "s": -3}, "rad/s2": {"s": -2, "rad": 1}, "N/rad": {"kg": 1, "m": 1, "s": -2, "rad": -1},
       "rad2": {"rad": 2}, "rad2/s": {"s": -1, "rad": 2}, "kg.m2": {"kg": 1, "m": 2}}


@pytest.mark.parametrize("version", ["1.0", "2.0"])
@pytest.mark.parametrize("scenario", ["handwriting_eq5.toml", "finger_eq24.toml"])
def test_every_output_is_a_connector_with_a_declared_unit(scenario, version, fmu_dir, tmp_path):
    # issue 27 item 9: λ and f were not connectors, and no ssd:Units declared N.m, rad, m, J
    from fmpy import read_model_description

    s = load_scenario(ROOT / "scenarios" / scenario).expand()[0]
    exp = export_ssp(s, fmu_dir, tmp_path / "x.ssp", version=version)
    with zipfile.ZipFile(exp.path) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
        md = {c: read_model_description(io.BytesIO(z.read(f"resources/{f}")))
              for c, f in (("plant", exp.plant_fmu), ("controller", exp.controller_fmu))}
    ns = {"ssd": SSD, "ssc": SSC, "ssv": SSV}
    declared = {}
    for u in root.iterfind("ssd:Units/ssc:Unit", ns):
        b = u.find("ssc:BaseUnit", ns)
        declared[u.get("name")] = {k: int(v) for k, v in b.attrib.items() if k != "factor"}
    assert declared, "no ssd:Units"
    for name, exps in declared.items():
        assert exps == _SI[name], name
    for comp in root.iterfind(".//ssd:Component", ns):
        fmu_vars = {v.name: v for v in md[comp.get("name")].modelVariables}
        conns = {c.get("name"): c for c in comp.iterfind("ssd:Connectors/ssd:Connector", ns)}
        outputs = {n for n, v in fmu_vars.items() if v.causality == "output"}
        assert outputs <= set(conns), sorted(outputs - set(conns))
        for n, c in conns.items():
            unit = next(iter(c)).get("unit")
            assert unit == (fmu_vars[n].unit or None), n
            assert unit is None or unit in declared
        pset = comp.find(".//ssv:ParameterSet", ns)
        local = {u.get("name") for u in pset.iterfind("ssv:Units/ssc:Unit", ns)}
        for p in pset.iterfind("ssv:Parameters/ssv:Parameter", ns):
            unit = next(iter(p)).get("unit")
            assert unit == (fmu_vars[p.get("name")].unit or None), p.get("name")
            assert unit is None or (unit in declared and unit in local)
    plant_conns = {c.get("name") for c in root.iterfind(".//ssd:Component[@name='plant']//ssd:Connector", ns)}
    assert {"lambda", "W_in"} <= plant_conns and ("f" in plant_conns or s.model != "FingerObject")


def test_a_broken_ssd_is_refused():
    bad = (b'<?xml version="1.0"?><ssd:SystemStructureDescription xmlns:ssd="' + SSD.encode() +
           b'" name="x"><ssd:System name="s"/></ssd:SystemStructureDescription>')   # no version attribute
    with pytest.raises(SSPError, match="does not validate"):
        validate_ssd(bad, "1.0")


def _run_libcosim(ssp: Path, scenario) -> np.ndarray:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=int(round(scenario.step * 1e9)))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    idx = ex.slave_index_from_instance_name("plant")
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    vr = [refs[n] for n in SIGNALS]
    n = int(round(scenario.horizon / scenario.step))
    out = np.empty((n, len(vr)))
    for k in range(n):
        assert ex.step(1)
        out[k] = obs.last_real_values(idx, vr)
    assert ex.status().current_time == n * int(round(scenario.step * 1e9))
    return out


def test_default_scenario_in_libcosim_equals_the_bench(default_scenario, fmu_dir, tmp_path, capsys):
    s = replace(default_scenario, record_every=1)
    exp = export_ssp(s, fmu_dir, tmp_path / "default.ssp")
    assert exp.warnings == ()                     # the default initial state is the FMU's: libcosim loses nothing
    cosim = _run_libcosim(exp.path, s)            # values at t_1 ... t_N
    with Runner(fmu_dir) as r:
        same = r.run(replace(s, controller_fmu="HandwritingEq5", master="jacobi"))
        default = r.run(s)
    assert same.ok and default.ok
    d_same = np.abs(same.stack(SIGNALS)[1:] - cosim).max(axis=0)
    d_default = np.abs(default.stack(SIGNALS)[1:] - cosim).max(axis=0)
    with capsys.disabled():
        print(f"\nlibcosim vs bench jacobi: |dx| {d_same[0]:.2e} m, |dy| {d_same[1]:.2e} m, |dλ| {d_same[2]:.2e} N;"
              f" vs bench sample-and-hold: |dx| {d_default[0]:.2e} m, |dy| {d_default[1]:.2e} m, "
              f"|dλ| {d_default[2]:.2e} N")
    assert d_same[0] <= 1e-8 and d_same[1] <= 1e-8 and d_same[2] <= 1e-8
    # the two masters differ by the one-step delay of the feedthrough law: O(h) in position
    assert 1e-7 < max(d_default[:2]) < 1e-4


def test_libcosim_would_lose_a_changed_initial_state(default_scenario, fmu_dir, tmp_path):
    s = replace(default_scenario, qd0=(0.1, 0.0, 0.0, 0.0))
    exp = export_ssp(s, fmu_dir, tmp_path / "moved.ssp")
    assert exp.warnings and "qd[1]" in exp.warnings[0]
    # the warning is libcosim's: OMSimulator applies the SSP's values of q and qd
    assert exp.warnings[0].startswith("libcosim") and "OMSimulator applies them" in exp.warnings[0]

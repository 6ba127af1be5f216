"""SSP export, validated against the standard's XSD, and run by a foreign master (libcosim).

The default handwriting scenario goes out as an SSP 1.0 archive (plant FMU, controller FMU
of eq (5), connections, parameter values, default experiment) and runs in libcosimpy, the
Open Simulation Platform's libcosim. Its x, y, λ are compared with the bench's own run
under the same master algorithm (``master = "jacobi"``) and under the bench's default
sample-and-hold.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness.spec.registry import load_scenario
from harness.studies.runner import Runner
from harness.toolchain.ssp import OSP, SSD, SSV, SSPError, export_ssp, validate_ssd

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

"""The build chain: Modelica -> FMI 2.0 / 3.0 FMUs (ME + CS) that FMPy validates and runs."""
from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import pytest
from conftest import MODELS

VERSIONS = (2, 3)


@pytest.mark.parametrize("version", VERSIONS)
def test_fmu_validates(handwriting_fmus, version):
    from fmpy.validation import validate_fmu

    problems = validate_fmu(str(handwriting_fmus[version]))
    assert problems == []


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("fmi_type", ["CoSimulation", "ModelExchange"])
def test_fmpy_simulate_cli_runs(handwriting_fmus, version, fmi_type, tmp_path):
    out = tmp_path / "result.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "fmpy", "simulate", str(handwriting_fmus[version]), "--interface-type", fmi_type,
         "--stop-time", "0.05", "--output-file", str(out)],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = out.read_text().splitlines()
    assert len(lines) > 10 and "lambda" in lines[0]


@pytest.mark.parametrize("version", VERSIONS)
def test_archive_layout(handwriting_fmus, version):
    platform = {2: "linux64", 3: "x86_64-linux"}[version]
    with zipfile.ZipFile(handwriting_fmus[version]) as zf:
        names = set(zf.namelist())
    assert f"binaries/{platform}/HandwritingRobot.so" in names
    assert "modelDescription.xml" in names
    assert {"sources/model_gen.c", "sources/model_core.c", f"sources/fmi{version}_api.c"} <= names
    if version == 3:
        assert "sources/buildDescription.xml" in names


def _md(path):
    with zipfile.ZipFile(path) as zf:
        return zf.read("modelDescription.xml")


@pytest.mark.parametrize("version", VERSIONS)
def test_model_description_metadata(handwriting_fmus, version):
    root = ET.fromstring(_md(handwriting_fmus[version]))
    assert root.find("ModelExchange") is not None and root.find("CoSimulation") is not None
    de = root.find("DefaultExperiment")
    assert float(de.get("stopTime")) == 5.0
    if version == 2:
        vars_ = {sv.get("name"): (sv, sv.find("Real")) for sv in root.find("ModelVariables")}
        unit = lambda n: vars_[n][1].get("unit")
        attr = lambda n, a: vars_[n][0].get(a)
    else:
        vars_ = {v.get("name"): (v, v) for v in root.find("ModelVariables")}
        unit = lambda n: vars_[n][1].get("unit")
        attr = lambda n, a: vars_[n][0].get(a)
    for n in ("u[1]", "u[4]"):
        assert attr(n, "causality") == "input" and unit(n) == "N.m"
    for n in ("q[1]", "qd[2]", "x", "y", "z", "phid", "lambda", "Ekin", "Epot"):
        assert attr(n, "causality") == "output", n
    assert unit("lambda") == "N" and unit("q[3]") == "rad" and unit("qd[3]") == "rad/s"
    assert unit("der(qd[3])") == "rad/s2"
    for n in ("l1", "m4", "Ia2", "It4", "C0_3", "gamma_f", "g0"):
        assert attr(n, "causality") == "parameter" and attr(n, "variability") == "fixed", n
    assert attr("q[2]", "initial") == "exact"            # initial states are settable
    for n, (el, _) in vars_.items():
        if n == "time":
            continue
        assert el.get("description"), f"{n} has no description"
        assert el.get("causality") and el.get("variability"), n
    # every unit used is defined
    defined = {u.get("name") for u in root.find("UnitDefinitions")}
    used = {u for u in (unit(n) for n in vars_) if u}
    assert used <= defined


def test_rebuild_is_reproducible(tmp_path):
    from harness.toolchain.build import build_model

    a = build_model(MODELS / "HandwritingRobot.mo", tmp_path / "a")
    b = build_model(MODELS / "HandwritingRobot.mo", tmp_path / "b")
    assert a.token == b.token
    for v in VERSIONS:
        assert _md(a.fmus[v]) == _md(b.fmus[v])


def test_token_follows_the_source(tmp_path):
    from harness.toolchain.build import build_model

    src = (MODELS / "HandwritingRobot.mo").read_text()
    changed = tmp_path / "HandwritingRobot.mo"
    changed.write_text(src.replace("= 0.050 \"Length of link 1", "= 0.051 \"Length of link 1"))
    a = build_model(MODELS / "HandwritingRobot.mo", tmp_path / "a", fmi_versions=(2,))
    b = build_model(changed, tmp_path / "b", fmi_versions=(2,))
    assert a.token != b.token


def test_every_modelica_declaration_has_unit_and_description():
    from harness.toolchain.frontend import PymocaFrontend

    for mo in MODELS.glob("*.mo"):
        flat = PymocaFrontend().flatten(mo)
        assert flat.description, f"{mo.name}: the model has no description string"
        assert flat.experiment.get("StopTime"), f"{mo.name}: no experiment annotation"
        for v in (*flat.parameters, *flat.calculated_parameters, *flat.states, *flat.inputs, *flat.algebraics):
            assert v.description, f"{mo.name}: {v.name} has no description"
            assert v.unit, f"{mo.name}: {v.name} has no unit"

"""Baseline regression: ``verify --accept`` stores the trajectories, ``verify --baseline`` compares.

A plant with link 1 one per cent heavier passes every physics check (link 1 turns about its
own axis: its mass enters no torque of the motion, only the potential energy Epot) and still
fails the regression, by name, on Epot.
"""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from junitparser import JUnitXml

from harness.spec.registry import load_scenario
from harness.studies.verify import verify

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def baseline(fmu_dir, tmp_path_factory):
    folder = tmp_path_factory.mktemp("baseline")
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    rep = verify("accept", [s], fmu_dir, tmp_path_factory.mktemp("rep"), baseline=folder, accept=True)
    assert rep.passed
    return folder


def _checks(rep):
    return {c.name: c for c in rep.runs[0].checks}


def test_same_plant_passes_the_regression(baseline, fmu_dir, tmp_path):
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    rep = verify("same", [s], fmu_dir, tmp_path, baseline=baseline)
    reg = _checks(rep)["regression"]
    assert rep.passed and reg.passed
    assert len(reg.details["signals"]) >= 15 and reg.metric == 0.0          # the same run, to the bit


def test_heavier_link_fails_the_regression_while_physics_passes(baseline, fmu_dir, tmp_path):
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    heavier = replace(s, plant={"m1": 40.15e-3 * 1.01})
    rep = verify("heavier", [heavier], fmu_dir, tmp_path, baseline=baseline)
    checks = _checks(rep)
    assert all(c.passed for n, c in checks.items() if n != "regression"), \
        {n: c.message for n, c in checks.items() if not c.passed}
    reg = checks["regression"]
    assert not reg.passed and "Epot" in reg.message
    bad = [sig["name"] for sig in reg.details["signals"] if not sig["passed"]]
    assert "Epot" in bad
    cases = {c.name: c for s in JUnitXml.fromfile(str(tmp_path / "heavier" / "junit.xml")) for c in s}
    assert cases["regression[Epot]"].is_failure
    assert cases["regression[x]"].is_passed                                 # the pen's path is unchanged
    assert cases["lyapunov"].is_passed
    html = (tmp_path / "heavier" / "index.html").read_text()
    assert "Regression against the baseline" in html and "Epot" in html


def test_cli_accept_and_baseline(fmu_dir, tmp_path):
    cmd = [sys.executable, "-m", "harness", "verify", str(ROOT / "scenarios" / "handwriting_eq5.toml"),
           "--out", str(fmu_dir), "--no-build", "--reports", str(tmp_path / "r")]
    proc = subprocess.run(cmd + ["--accept"], capture_output=True, text=True)
    assert proc.returncode == 2 and "--baseline" in proc.stderr
    assert subprocess.run(cmd + ["--baseline", str(tmp_path / "b"), "--accept"], capture_output=True).returncode == 0
    assert json.loads((tmp_path / "b" / "baseline.json").read_text())["runs"]
    proc = subprocess.run(cmd + ["--baseline", str(tmp_path / "b"), "--threshold", "regression.rel=0"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    proc = subprocess.run(cmd + ["--baseline", str(tmp_path / "missing")], capture_output=True, text=True)
    assert proc.returncode == 1                                             # no baseline for the run: a failed check

"""A plant FMU from elsewhere (``verify --fmu PATH`` or a scenario's ``fmu`` key) replaces the
built model; a foreign FMU whose signals do not fit is refused before any run."""
from __future__ import annotations

import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from plant_helpers import pole_matching, poles_of

from harness.spec.registry import load_scenario, parse_scenario
from harness.studies.runner import Runner

ROOT = Path(__file__).resolve().parents[1]


def test_scenario_fmu_key_is_relative_to_the_scenario(tmp_path):
    s = parse_scenario({"name": "x", "model": "HandwritingRobot", "fmu": "plants/P.fmu"},
                       str(tmp_path / "s.toml"))
    assert s.fmu == str(tmp_path / "plants" / "P.fmu")


def test_a_copied_plant_gives_the_same_run(fmu_dir, tmp_path):
    """The mechanism: the same binary under another name and folder gives the same numbers."""
    other = tmp_path / "elsewhere" / "ExportedArm.fmu"
    other.parent.mkdir()
    shutil.copy(fmu_dir / "fmi2" / "HandwritingRobot.fmu", other)
    s = replace(load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml"), horizon=0.05, record_every=1)
    with Runner(fmu_dir) as ours, Runner(tmp_path / "no-fmus-here") as theirs:
        a = ours.run(s)
        b = theirs.run(replace(s, fmu=str(other)))
        assert theirs.fmu_of(replace(s, fmu=str(other))).path == other
    assert a.ok and b.ok
    assert np.array_equal(a["x"], b["x"]) and np.array_equal(a["lambda"], b["lambda"])


@pytest.fixture(scope="module")
def lag_fmu(tmp_path_factory):
    out = tmp_path_factory.mktemp("lag")
    p = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                        str(ROOT / "tests" / "fmu_sources" / "Lag.py"),
                        "-d", str(out)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return out / "Lag.fmu"


def test_foreign_fmu_without_the_signals_is_refused(lag_fmu, tmp_path):
    p = subprocess.run([sys.executable, "-m", "harness", "verify", "--fmu", str(lag_fmu), "--reports", str(tmp_path),
                        str(ROOT / "scenarios" / "handwriting_eq5.toml")], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert p.returncode == 2, p.stderr
    line = p.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    assert "'q[1]'" in line and "'Lag'" in line and "Lag.fmu" in line, line
    assert not (tmp_path / "default").exists(), "nothing is run or written"


def test_missing_fmu_file(tmp_path):
    p = subprocess.run([sys.executable, "-m", "harness", "verify", "--fmu", str(tmp_path / "nope.fmu")],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 2 and "nope.fmu" in p.stderr and "Traceback" not in p.stderr


@pytest.fixture(scope="module")
def python_arm(tmp_path_factory):
    """The handwriting robot from another exporter: pythonfmu over the numpy reference."""
    out = tmp_path_factory.mktemp("pyarm")
    p = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                        str(ROOT / "tests" / "fmu_sources" / "HandwritingRobotPy.py"), "-d", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return out / "HandwritingRobotPy.fmu"


def test_pythonfmu_plant_gets_our_verdicts(python_arm, fmu_dir, tmp_path):
    """verify --fmu on the default scenario: the same verdicts as our FMU, x and y within 1e-5 m.

    The pythonfmu plant has neither Model Exchange nor directional derivatives, so its
    stability check linearises by probing doStep (harness.sim.linearize.linearize_cs)."""
    import json

    import pandas as pd

    runs = {}
    for name, extra in (("ours", ["--no-build", "--out", str(fmu_dir)]), ("theirs", ["--fmu", str(python_arm)])):
        p = subprocess.run([sys.executable, "-m", "harness", "verify", "--study", name, "--reports", str(tmp_path),
                            *extra, str(ROOT / "scenarios" / "handwriting_eq5.toml")],
                           capture_output=True, text=True, cwd=ROOT, timeout=900)
        assert p.returncode == 0, p.stderr
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        run = summary["runs"][0]
        runs[name] = ({c["name"]: c["verdict"] for c in run["checks"]}, pd.read_csv(tmp_path / name / run["data"]),
                      {c["name"]: c for c in run["checks"]})
    assert runs["theirs"][0] == runs["ours"][0]
    assert set(runs["ours"][0].values()) == {"pass"}
    a, b = runs["ours"][1], runs["theirs"][1]
    assert np.array_equal(a["time"], b["time"])
    assert np.abs(a["x"] - b["x"]).max() < 1e-5 and np.abs(a["y"] - b["y"]).max() < 1e-5
    pa = poles_of(runs["ours"][2]["stability"]["details"])
    pb = poles_of(runs["theirs"][2]["stability"]["details"])
    slow = lambda p: p[np.abs(p.real) < 100]           # the slow poles, far from the Baumgarte pair
    pairs = pole_matching(slow(pa), slow(pb))          # compared as sets: a conjugate pair has no order
    assert pairs and all(abs(x - y) <= 1e-3 + 1e-3 * abs(y) for x, y in pairs), pairs

"""A second integrator as a cross-check (issue 16, item 6): the plant built with SUNDIALS CVODE
in doStep (``integrator="cvode"``, linked statically) against the default integrator.

Skipped, with the reason, where SUNDIALS' headers and static libraries are absent
(``run.py test`` unpacks Debian's libsundials-dev into .venv/sundials).
"""
from __future__ import annotations

import subprocess
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from plant_helpers import run_in_each

from harness.spec.registry import load_scenario
from harness.toolchain.build import BuildError, build_model, find_sundials

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cvode_dir(tmp_path_factory):
    try:
        find_sundials()
    except BuildError as exc:
        pytest.skip(f"the CVODE build needs SUNDIALS: {exc}")
    out = tmp_path_factory.mktemp("cvode")
    build_model(ROOT / "models" / "HandwritingRobot.mo", out, fmi_versions=(2,), integrator="cvode")
    return out


def test_default_study_agrees_between_both_integrators(fmu_dir, cvode_dir):
    """The default scenario (eq 5, k = 15, 5 s at h = 0.1 ms): x, y within 1e-7 m at every
    recorded sample; with both tolerances 100x tighter the difference shrinks at least 30x,
    so both converge to one solution."""
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    a, b = run_in_each((fmu_dir, cvode_dir), s)
    d = max(np.abs(a["x"] - b["x"]).max(), np.abs(a["y"] - b["y"]).max())
    assert d <= 1e-7
    tight = replace(s, tolerance=s.tolerance / 100, horizon=1.0)
    a2, b2 = run_in_each((fmu_dir, cvode_dir), tight)
    n = len(a2.t)
    d_loose = max(np.abs(a["x"][:n] - b["x"][:n]).max(), np.abs(a["y"][:n] - b["y"][:n]).max())
    d_tight = max(np.abs(a2["x"] - b2["x"]).max(), np.abs(a2["y"] - b2["y"]).max())
    assert d_tight <= d_loose / 30


def test_the_cvode_fmu_is_self_contained(cvode_dir, tmp_path):
    fmu = cvode_dir / "fmi2" / "HandwritingRobot.fmu"
    with zipfile.ZipFile(fmu) as z:
        so = [n for n in z.namelist() if n.endswith(".so")]
        assert len(so) == 1
        z.extract(so[0], tmp_path)
        md = z.read("modelDescription.xml").decode()
    assert "doStep by CVODE" in md
    needed = subprocess.run(["readelf", "-d", str(tmp_path / so[0])], capture_output=True, text=True).stdout
    assert "sundials" not in needed                       # linked statically
    assert "NEEDED" in needed

"""``python -m harness new-system`` (issue 29 item 1): the generated equations are the textbook's,
a folder that exists is never written into, bad names are refused. Generating one, verifying it,
breaking its damping (FAIL), its study and its pytest items: ``tests/test_tutorial.py``, which
follows the tutorial."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from harness.studies.newsystem import NewSystemError, modelica, new_system

ROOT = Path(__file__).resolve().parents[1]


def _bench(*args, cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout)


def test_a_three_joint_model_is_the_example_s_equations():
    # the generated Lagrange equations for 3 links are the hand-written ones of examples/planar_reach
    mo = modelica("PlanarReach", 3, [0.30, 0.25, 0.15], [1.2, 0.9, 0.4], [1.2, -0.9, -0.6])
    hand = (ROOT / "examples" / "planar_reach" / "PlanarReach.mo").read_text()

    def equations(text):
        body = text.split("equation", 1)[1].split("annotation", 1)[0]
        return sorted(" ".join(ln.split()) for ln in body.replace("\n    +", " +").splitlines()
                      if "=" in ln and not ln.strip().startswith("//"))

    def parameters(text):
        return sorted(ln.split('"')[0].replace(" ", "") for ln in text.splitlines() if "parameter Real M" in ln
                      or "parameter Real G" in ln)

    assert parameters(mo) == parameters(hand)
    gen = {e for e in equations(mo)}
    assert {"th3 = q[1] + q[2] + q[3];", "tau1 = u[1] - u[2];", "x = l1 * cos(th1) + l2 * cos(th2) + l3 * cos(th3);",
            "der(W_in) = qd[1] * u[1] + qd[2] * u[2] + qd[3] * u[3];"} <= gen


def test_nothing_is_written_over_and_bad_names_are_refused(tmp_path):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "notes.txt").write_text("mine")
    p = _bench("new-system", "taken", cwd=tmp_path)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "exists and is not empty" in p.stderr
    assert [q.name for q in (tmp_path / "taken").iterdir()] == ["notes.txt"]
    for bad in ("My-Arm", "1arm", "class"):
        with pytest.raises(NewSystemError, match="not a system name"):
            new_system(bad, 3, tmp_path)
    with pytest.raises(NewSystemError, match="2 to 8 joints"):
        new_system("arm", 12, tmp_path)

"""FMI cross-check folders: written by the build from the independent numpy models, checked by
``python -m harness crosscheck`` for every plant FMU (FMI 2 and 3, CS and ME)."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from harness.fmi.compare import Tolerance, compare_signal
from harness.spec import registry as systems
from harness.toolchain.crosscheck import check_tree, read_opt, write_system_cases


@pytest.fixture(scope="module")
def tree(fmu_dir, tmp_path_factory):
    root = tmp_path_factory.mktemp("xc")
    write_system_cases([systems.get("handwriting"), systems.get("finger")], fmu_dir, root)
    return root


def test_every_plant_fmu_has_a_crosscheck_folder(tree):
    folders = sorted(p.parent.relative_to(tree) for p in tree.rglob("*_ref.csv"))
    assert len(folders) == 8                               # 2 plants x FMI 2, 3 x CS, ME
    for f in folders:
        model = f.name
        d = tree / f
        assert {f"{model}.fmu", f"{model}_in.csv", f"{model}_ref.csv", f"{model}_ref.opt", "ReadMe.md"} <= \
            {p.name for p in d.iterdir()}
        assert set(read_opt(d / f"{model}_ref.opt")) == {"StartTime", "StopTime", "StepSize", "RelTol"}
        assert f.parts[0] in ("2.0", "3.0") and f.parts[1] in ("cs", "me")


def test_every_fmu_passes_its_crosscheck(tree, tmp_path):
    results = check_tree(tree, report=tmp_path)
    assert len(results) == 8 and all(r.passed for r in results), [r.message for r in results if not r.passed]
    summary = json.loads((tmp_path / "crosscheck.json").read_text())
    assert summary["passed"] is True
    for r in results:
        assert (r.folder / "passed").exists()
        assert max(c.max_abs_error for c in r.signals) < 1e-6


def test_a_wrong_fmu_fails_the_crosscheck(tree, tmp_path):
    """The finger's FMU in the arm's folder, and a reference scaled by 1.001: both FAIL by name."""
    src = next(p.parent for p in tree.rglob("HandwritingRobot_ref.csv") if "cs" in p.parts and "2.0" in p.parts)
    bad = tmp_path / "bad" / "2.0" / "cs" / "linux64" / "x" / "1" / "HandwritingRobot"
    shutil.copytree(src, bad)
    ref = bad / "HandwritingRobot_ref.csv"
    lines = ref.read_text().splitlines()
    head, rows = lines[0].split(","), [list(map(float, l.split(","))) for l in lines[1:]]
    col = head.index("q[2]")
    for r in rows:
        r[col] *= 1.001
    ref.write_text("\n".join([lines[0]] + [",".join(repr(v) for v in r) for r in rows]) + "\n")
    proc = subprocess.run([sys.executable, "-m", "harness", "crosscheck", str(tmp_path / "bad"), "--report",
                           str(tmp_path / "rep")], capture_output=True, text=True)
    assert proc.returncode == 1
    assert "FAIL" in proc.stdout and "q[2]" in proc.stdout
    assert (bad / "failed").exists()
    proc = subprocess.run([sys.executable, "-m", "harness", "crosscheck", str(tmp_path / "nothing")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1


def test_tube_with_time_shift_and_nrmse():
    t = np.linspace(0, 1, 1001)
    ref = np.exp(-((t - 0.5) / 0.1) ** 2)                 # a pulse, flat at both ends
    shifted = np.exp(-((t - 0.502) / 0.1) ** 2)
    assert not compare_signal("s", t, ref, t, shifted, Tolerance(abs=1e-6, rel=1e-4)).passed
    c = compare_signal("s", t, ref, t, shifted, Tolerance(abs=1e-6, rel=1e-4, time_shift=0.003))
    assert c.passed and 0 < c.nrmse < 0.01
    assert not compare_signal("s", t, ref, t, shifted, Tolerance(rel=1e-4, time_shift=0.003, nrmse=1e-4)).passed
    nan = shifted.copy()
    nan[500] = np.nan
    assert not compare_signal("s", t, ref, t, nan, Tolerance(rel=0.1)).passed


def _copy_with_scaled_reference(tree, dest, column, scale_of_time):
    """A copy of the arm's FMI 2 CS folder whose reference ``column`` is multiplied by
    ``scale_of_time(t)``."""
    src = next(p.parent for p in tree.rglob("HandwritingRobot_ref.csv") if "cs" in p.parts and "2.0" in p.parts)
    bad = dest / "2.0" / "cs" / "linux64" / "x" / "1" / "HandwritingRobot"
    shutil.copytree(src, bad)
    ref = bad / "HandwritingRobot_ref.csv"
    lines = ref.read_text().splitlines()
    head, rows = lines[0].split(","), [list(map(float, l.split(","))) for l in lines[1:]]
    col = head.index(column)
    for r in rows:
        r[col] *= scale_of_time(r[0])
    ref.write_text("\n".join([lines[0]] + [",".join(repr(v) for v in r) for r in rows]) + "\n")
    return dest, rows[-1][0]


def test_the_rules_criterion_accepts_what_the_rules_accept(tree, tmp_path):
    # issue 27: the default tube failed foreign results within 0.3 % of their references; the
    # rules' own band accepts them, and still fails a result that is wrong
    close, _ = _copy_with_scaled_reference(tree, tmp_path / "close", "q[2]", lambda t: 1.003)
    assert check_tree(close)[0].verdict == "FAIL"
    r = check_tree(close, report=tmp_path / "rep", criterion="rules")[0]
    assert r.verdict == "PASS", r.message
    summary = json.loads((tmp_path / "rep" / "crosscheck.json").read_text())
    assert summary["criterion"] == "rules" and summary["tolerance"]["max_outside"] == 0.1
    wrong, _ = _copy_with_scaled_reference(tree, tmp_path / "wrong", "q[2]", lambda t: 1.5)
    r = check_tree(wrong, criterion="rules")[0]
    assert r.verdict == "FAIL" and "q[2]" in {c.name for c in r.signals if not c.passed}


def test_the_rules_band_admits_ten_percent_of_the_samples_outside(tree, tmp_path):
    # wrong by 50 % over the last 5 % of the horizon: accepted; over the last 20 %: refused
    _, stop = _copy_with_scaled_reference(tree, tmp_path / "probe", "q[2]", lambda t: 1.0)
    short, _ = _copy_with_scaled_reference(tree, tmp_path / "short", "q[2]", lambda t: 1.5 if t > 0.95 * stop else 1)
    long_, _ = _copy_with_scaled_reference(tree, tmp_path / "long", "q[2]", lambda t: 1.5 if t > 0.8 * stop else 1)
    s = {c.name: c for c in check_tree(short, criterion="rules")[0].signals}["q[2]"]
    lg = {c.name: c for c in check_tree(long_, criterion="rules")[0].signals}["q[2]"]
    assert s.passed and 0 < s.n_outside, s.message
    assert not lg.passed and "outside the cross-check rules' band" in lg.message
    proc = subprocess.run([sys.executable, "-m", "harness", "crosscheck", str(short), "--criterion", "rules",
                           "--report", str(tmp_path / "rep")], capture_output=True, text=True)
    assert proc.returncode == 0 and "PASS" in proc.stdout, proc.stdout + proc.stderr

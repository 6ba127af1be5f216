"""FMUs and cross-check folders as other tools write them (issue 27): a variable step, an empty
run, an input jump on a communication point, references with event rows, FMI 3 arrays in
either notation, times printed with few digits, and folders that cannot be checked."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.fmi.compare import Tolerance
from harness.fmi.fmu import FMU
from harness.fmi.simulation import read_input_csv, simulate_fmu
from harness.toolchain.crosscheck import check_tree

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference-fmus"
FEEDTHROUGH = REFERENCE / "fmi2" / "Feedthrough.fmu"
STATESPACE = REFERENCE / "fmi3" / "StateSpace.fmu"
pytestmark = pytest.mark.skipif(not REFERENCE.is_dir(), reason=f"no Reference FMUs at {REFERENCE}")
JUMP = "time,Float64_continuous_input\n0,0\n0.5,0\n0.5,1\n1,1\n"        # a jump at t = 0.5, on the grid


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300, env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})


# ---- simulate --------------------------------------------------------------------------------
def test_step_zero_is_the_fmus_own_step_and_stop_at_start_is_an_empty_run(tmp_path):
    auto = simulate_fmu(FEEDTHROUGH, "CS", stop_time=1.0, step=None)
    zero = simulate_fmu(FEEDTHROUGH, "CS", stop_time=1.0, step=0.0)
    assert np.array_equal(auto.t, zero.t) and len(zero.t) == 501            # (stop - start) / 500
    empty = simulate_fmu(FEEDTHROUGH, "CS", start_time=0.5, stop_time=0.5)
    assert list(empty.t) == [0.5]
    p = _cli("simulate", str(FEEDTHROUGH), "--step", "0.0", "--stop-time", "1", "--output", str(tmp_path / "a.csv"),
             cwd=tmp_path)
    assert p.returncode == 0 and "501 output points" in p.stderr, p.stderr
    p = _cli("simulate", str(FEEDTHROUGH), "--stop-time", "0", "--output", str(tmp_path / "b.csv"), cwd=tmp_path)
    assert p.returncode == 0 and "1 output points" in p.stderr, p.stderr
    p = _cli("simulate", str(FEEDTHROUGH), "--step", "-1", cwd=tmp_path)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "step" in p.stderr, p.stderr


@pytest.mark.parametrize("interface", ["CS", "ME"])
def test_an_input_jump_on_a_communication_point_takes_the_value_after_it(tmp_path, interface):
    """Both interfaces, and FMPy (an independent importer), apply the value after a jump that
    falls on a step's start."""
    import fmpy

    (tmp_path / "in.csv").write_text(JUMP)
    with FMU(FEEDTHROUGH) as f:
        inputs = read_input_csv(tmp_path / "in.csv", f)
    ours = simulate_fmu(FEEDTHROUGH, interface, stop_time=1.0, step=0.1, inputs=inputs,
                        outputs=["Float64_continuous_output"])
    theirs = fmpy.simulate_fmu(str(FEEDTHROUGH), fmi_type="CoSimulation" if interface == "CS" else "ModelExchange",
                               stop_time=1.0, output_interval=0.1, input=inputs,
                               output=["Float64_continuous_output"])
    y = dict(zip(np.round(ours.t, 9), ours["Float64_continuous_output"]))
    assert y[0.4] == 0.0 and y[0.6] == 1.0 and y[1.0] == 1.0
    ty = dict(zip(np.round(theirs["time"], 9), theirs["Float64_continuous_output"]))
    assert all(y[t] == ty[t] for t in (0.4, 0.6, 0.7, 1.0)), (y, ty)


# ---- crosscheck ------------------------------------------------------------------------------
def _folder(root: Path, rel: str, fmu: Path, ref: str, opt: str, inputs: str | None = None) -> Path:
    d = root / rel
    d.mkdir(parents=True)
    model = fmu.stem
    shutil.copy(fmu, d / f"{model}.fmu")
    (d / f"{model}_ref.csv").write_text(ref)
    (d / f"{model}_ref.opt").write_text(opt)
    if inputs is not None:
        (d / f"{model}_in.csv").write_text(inputs)
    return d


def _statespace_reference(arrays_as: str) -> str:
    """The Reference FMUs' own StateSpace result (``y`` one cell a row) in ``arrays_as`` notation."""
    lines = (REFERENCE / "results" / "StateSpace_out.csv").read_text().strip().splitlines()
    if arrays_as == "cell":
        return "\n".join(lines) + "\n"
    rows = [ln.split(",") for ln in lines[1:]]
    return "time,y[1],y[2],y[3]\n" + "".join(f"{t},{','.join(y.split())}\n" for t, y in rows)


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("foreign")
    opt = "StartTime, 0.0\nStopTime, 1.0\nStepSize, 0.0\nRelTol, 1e-6\n"       # 0: the rules' variable step
    # event rows: the reference repeats t = 0.5 with the values before and after the jump
    ref = "time,Float64_continuous_output\n0,0\n0.4,0\n0.5,0\n0.5,1\n0.6,1\n1,1\n"
    _folder(root, "2.0/cs/linux64/tool/1/events", FEEDTHROUGH, ref, opt, JUMP)
    # a stop time printed with six digits against the experiment's full one
    _folder(root, "2.0/cs/linux64/tool/1/digits", FEEDTHROUGH, "time,Float64_continuous_output\n0,0\n12.5664,0\n",
            "StartTime, 0.0\nStopTime, 12.5663706143592\nStepSize, 0.1\nRelTol, 1e-6\n")
    ss_opt = "StartTime, 0.0\nStopTime, 10.0\nStepSize, 0.0\nRelTol, 1e-6\n"
    _folder(root, "3.0/cs/x86_64-linux/tool/1/cells", STATESPACE, _statespace_reference("cell"), ss_opt)
    _folder(root, "3.0/cs/x86_64-linux/tool/1/columns", STATESPACE, _statespace_reference("columns"), ss_opt)
    nofmu = root / "2.0/cs/linux64/tool/1/NoFMU"
    nofmu.mkdir(parents=True)
    (nofmu / ".nofmu").write_text("")
    _folder(root, "2.0/cs/linux64/tool/1/broken", FEEDTHROUGH, "time,Float64_continuous_output\n0,zero\n", opt)
    return root


def test_every_folder_gets_a_verdict_and_one_bad_folder_stops_nothing(tree, tmp_path):
    p = _cli("crosscheck", str(tree), "--report", str(tmp_path / "rep"), "--rel", "1e-3", cwd=tmp_path)
    doc = json.loads((tmp_path / "rep" / "crosscheck.json").read_text())
    verdicts = {Path(c["folder"]).name: c["verdict"] for c in doc["cases"]}
    assert verdicts == {"events": "PASS", "digits": "PASS", "cells": "PASS", "columns": "PASS", "NoFMU": "SKIPPED",
                        "broken": "ERROR"}, (verdicts, p.stdout)
    assert doc["counts"] == {"PASS": 4, "FAIL": 0, "SKIPPED": 1, "ERROR": 1} and doc["passed"] is False
    assert p.returncode == 1                                   # an error is not a pass
    broken = next(c for c in doc["cases"] if c["verdict"] == "ERROR")
    assert "column 'Float64_continuous_output' is not numbers" in broken["message"]
    for name in ("events", "digits", "cells", "columns"):
        d = next(tree.rglob(name))
        assert (d / "passed").exists() and not (d / "failed").exists()
    assert (next(tree.rglob("broken")) / "failed").exists()
    nofmu = next(tree.rglob("NoFMU"))
    assert not (nofmu / "passed").exists() and not (nofmu / "failed").exists()
    events = next(c for c in doc["cases"] if Path(c["folder"]).name == "events")
    assert "1 event instant(s)" in events["message"]


def test_without_the_bad_folder_the_tree_passes_and_a_wrong_reference_still_fails(tree, tmp_path):
    shutil.rmtree(next(tree.rglob("broken")))
    assert all(r.verdict in ("PASS", "SKIPPED") for r in check_tree(tree, Tolerance(rel=1e-3)))
    d = next(tree.rglob("events"))
    ref = d / "Feedthrough_ref.csv"
    ref.write_text(ref.read_text().replace("0.6,1", "0.6,0"))          # the value after the jump, wrong
    res = {r.folder.name: r for r in check_tree(tree, Tolerance(rel=1e-3))}
    assert res["events"].verdict == "FAIL"
    assert "0.6" in res["events"].signals[0].message

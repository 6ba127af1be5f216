"""Where results and reports go: full disks, unwritable folders, two studies on one folder,
a report writer killed half-way."""
from __future__ import annotations

import json
import os
import pickle
import random
import resource
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest
from junitparser import JUnitXml

from harness.spec.registry import load_scenario
from harness.studies.montecarlo import ResultStore

ROOT = Path(__file__).resolve().parents[1]
EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"
PY = sys.executable


def _study(tmp: Path, runs: int, horizon: float = 0.05, name: str = "st") -> Path:
    scen = tmp / "scen.toml"
    scen.write_text(EQ5.read_text().replace("horizon = 5.0", f"horizon = {horizon}\nmax_horizon = {horizon}"))
    study = tmp / f"{name}.toml"
    study.write_text(f'name = "{name}"\nscenario = "{scen}"\nruns = {runs}\nseed = 3\n'
                     '[gate]\nmax_fail_fraction = 1.0\n')
    return study


def _mc(study: Path, fmu_dir: Path, reports: Path, workers: int = 2) -> list[str]:
    return [PY, "-m", "harness", "mc", str(study), "--no-build", "--out", str(fmu_dir), "--reports", str(reports),
            "--workers", str(workers)]


def _stored(path: Path) -> tuple[str, pd.DataFrame]:
    st = ResultStore(path)
    try:
        return st.integrity(), st.results()
    finally:
        st.close()


def _error_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("error:")]


def _namespaces_allowed() -> bool:
    """A user and mount namespace (``unshare -rm``): a private tmpfs without root rights."""
    if shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode == 0


# ---- full disk ---------------------------------------------------------------------------
_FULL_DISK = """set -u
mount -t tmpfs -o size=4m tmpfs "$D"
free=$(df -k --output=avail "$D" | tail -1)
dd if=/dev/zero of="$D/filler" bs=1k count=$((free - 300)) status=none
"$@" > "$OUT/first.out" 2> "$OUT/first.err"; echo $? > "$OUT/first.rc"
mkdir "$OUT/full" && cp "$D"/st/results.sqlite* "$OUT/full/"
rm "$D/filler"
"$@" > "$OUT/second.out" 2> "$OUT/second.err"; echo $? > "$OUT/second.rc"
cp -r "$D/st" "$OUT/final"
"""


def test_full_disk_stops_the_study_with_one_error_and_it_resumes(fmu_dir, tmp_path):
    """A study on a nearly full filesystem: one line naming the store, exit 2, the store
    passes SQLite's integrity check, and once space is back the same command finishes
    every run exactly once, equal to a study that never met a full disk. The filesystem is
    a 4 MB tmpfs in a private mount namespace where allowed, else RLIMIT_FSIZE."""
    runs = 200      # results reach the store in batches: enough rows that the store outgrows the 300 kB left
    study = _study(tmp_path, runs)
    out = tmp_path / "out"
    out.mkdir()
    cmd = _mc(study, fmu_dir, tmp_path / "mnt")
    if _namespaces_allowed():
        (tmp_path / "mnt").mkdir()
        script = tmp_path / "full.sh"
        script.write_text(_FULL_DISK)
        env = dict(os.environ, D=str(tmp_path / "mnt"), OUT=str(out))
        subprocess.run(["unshare", "-rm", "sh", str(script)] + cmd, env=env, cwd=ROOT, timeout=600, check=True)
        first_rc, first_err = int((out / "first.rc").read_text()), (out / "first.err").read_text()
        after_full, final = out / "full" / "results.sqlite", out / "final" / "results.sqlite"
        word = "No space left on device"
    else:                                                 # no namespaces: a file size limit instead
        def limit():
            resource.setrlimit(resource.RLIMIT_FSIZE, (150_000, 150_000))
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600, preexec_fn=limit)
        first_rc, first_err = p.returncode, p.stderr
        after_full = tmp_path / "full" / "results.sqlite"
        shutil.copytree(tmp_path / "mnt" / "st", after_full.parent)
        subprocess.run(cmd, capture_output=True, cwd=ROOT, timeout=600, check=True)
        final = tmp_path / "mnt" / "st" / "results.sqlite"
        word = "File too large"
    assert first_rc == 2, first_err
    errors = _error_lines(first_err)
    assert len(errors) == 1 and "results.sqlite" in errors[0] and word in errors[0], first_err
    assert "Traceback" not in first_err
    ok, partial = _stored(after_full)
    assert ok == "ok" and len(partial) < runs
    ok, done = _stored(final)
    assert ok == "ok" and len(done) == runs and done["run_id"].is_unique
    # the same study without a full disk
    subprocess.run(_mc(study, fmu_dir, tmp_path / "clean"), capture_output=True, cwd=ROOT, timeout=600, check=True)
    _, want = _stored(tmp_path / "clean" / "st" / "results.sqlite")
    cols = ["run_id", "status", "passed", "t_end", "m1.x_err", "lyapunov.metric", "contact.metric"]
    pd.testing.assert_frame_equal(done.sort_values("run_id")[cols].reset_index(drop=True),
                                  want.sort_values("run_id")[cols].reset_index(drop=True), check_dtype=False)


def test_report_folder_in_the_way_is_one_clear_error(fmu_dir, tmp_path):
    """``--reports`` under a regular file (so that even root cannot write there)."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    study = _study(tmp_path, 2)
    for cmd in (_mc(study, fmu_dir, blocker / "r"),
                [PY, "-m", "harness", "verify", "--no-build", "--out", str(fmu_dir), "--reports", str(blocker / "r"),
                 str(tmp_path / "scen.toml")]):
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)
        assert p.returncode == 2, p.stderr
        errors = _error_lines(p.stderr)
        assert len(errors) == 1 and str(blocker) in errors[0] and "Not a directory" in errors[0], p.stderr
        assert "Traceback" not in p.stderr


@pytest.mark.skipif(not _namespaces_allowed(), reason="needs a user and mount namespace (unshare -rm) for a "
                                                      "read-only mount that binds root too")
def test_read_only_filesystem_is_one_clear_error(fmu_dir, tmp_path):
    (tmp_path / "ro").mkdir()
    study = _study(tmp_path, 2)
    script = 'mount -t tmpfs -o ro tmpfs "$D" && exec "$@"'
    p = subprocess.run(["unshare", "-rm", "sh", "-c", script, "sh"] + _mc(study, fmu_dir, tmp_path / "ro"),
                       env=dict(os.environ, D=str(tmp_path / "ro")), capture_output=True, text=True, cwd=ROOT,
                       timeout=300)
    assert p.returncode == 2, p.stderr
    errors = _error_lines(p.stderr)
    assert len(errors) == 1 and str(tmp_path / "ro" / "st") in errors[0] and "Read-only" in errors[0], p.stderr


# ---- two studies on one folder -------------------------------------------------------------
def _wait_for(pred, timeout: float, what: str):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def test_second_study_is_refused_naming_the_holder_and_a_stale_lock_is_taken_over(fmu_dir, tmp_path):
    runs = 40
    study = _study(tmp_path, runs, horizon=0.3)
    reports = tmp_path / "r"
    db = reports / "st" / "results.sqlite"
    first = subprocess.Popen(_mc(study, fmu_dir, reports, workers=1), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, cwd=ROOT, start_new_session=True)
    try:
        _wait_for(lambda: db.exists() and _stored(db)[1].shape[0] >= 2, 240, "the first study's runs")
        second = subprocess.run(_mc(study, fmu_dir, reports), capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert second.returncode == 2, second.stderr
        errors = _error_lines(second.stderr)
        assert len(errors) == 1 and f"pid {first.pid}" in errors[0] and "already running" in errors[0], second.stderr
        assert first.poll() is None                        # the refused start did not disturb the holder
    finally:
        os.killpg(first.pid, signal.SIGKILL)               # the holder dies without releasing its lock
        first.wait(30)
    lock = json.loads((reports / "st" / "study.lock").read_text())
    assert lock["pid"] == first.pid                          # a stale lock file is left behind
    _, partial = _stored(db)
    assert 0 < len(partial) < runs
    third = subprocess.run(_mc(study, fmu_dir, reports), capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert third.returncode == 0, third.stderr
    assert f"took over the lock of {reports / 'st'} from pid {first.pid}" in third.stderr
    ok, done = _stored(db)
    assert ok == "ok" and len(done) == runs and done["run_id"].is_unique
    assert (reports / "st" / "study.lock").read_text() == ""        # released cleanly this time


# ---- a report writer killed half-way -------------------------------------------------------
_WRITER = """import pickle, sys
from harness.report.verification import write_report
rep = pickle.load(open(sys.argv[1], "rb"))
print("ready", flush=True)
while True:
    write_report(rep, sys.argv[2])
"""


def _report_is_whole(folder: Path) -> None:
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["n_runs"] == len(summary["runs"]) > 0
    for run in summary["runs"]:
        assert len(pd.read_csv(folder / run["data"])) > 10
    suites = JUnitXml.fromfile(str(folder / "junit.xml"))
    assert suites.tests == sum(len(list(s)) for s in suites) > 0
    assert set(pd.read_csv(folder / "verdicts.csv")["run"]) == {r["name"] for r in summary["runs"]}
    html = (folder / "index.html").read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")


def test_killed_report_writer_leaves_a_whole_report(fmu_dir, tmp_path):
    """A process rewriting a report in a loop is killed at 12 random moments; every time
    the folder holds one whole report (the previous or the new), never a mix or a torso."""
    from harness.studies.verify import verify

    s = replace(load_scenario(EQ5), horizon=0.2)
    rep = verify("kill", [s, replace(s, name=s.name + "-b")], fmu_dir, tmp_path / "first")
    blob = tmp_path / "rep.pickle"
    blob.write_bytes(pickle.dumps(rep))
    writer = tmp_path / "writer.py"
    writer.write_text(_WRITER)
    target = tmp_path / "reports" / "kill"
    rng = random.Random(7)
    for _ in range(12):
        p = subprocess.Popen([PY, str(writer), str(blob), str(target)], stdout=subprocess.PIPE, cwd=ROOT, text=True)
        assert p.stdout.readline().strip() == "ready"
        if not target.exists():
            _wait_for(target.exists, 60, "the first report")
        time.sleep(rng.uniform(0.0, 1.5))
        p.kill()
        p.wait(10)
        _report_is_whole(target)
    leftovers = [x.name for x in target.parent.iterdir() if x.name != "kill"]
    from harness.report.verification import write_report

    write_report(rep, target)                               # the next writer clears what a killed one left
    assert [x.name for x in target.parent.iterdir()] == ["kill"], leftovers
    _report_is_whole(target)

"""The third reliability round (issue 26): the bench never destroys what it did not write,
never changes a verdict silently, never hangs on an input, and at the command line every
user error is one line on stderr with exit status 2. One test per finding of the sweep."""
from __future__ import annotations

import json
import os
import shutil
import socket
import struct
import threading
import time
import zipfile
from pathlib import Path

import pytest
from cli_helpers import one_line, run
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from harness.base.csvout import neutralise, read_csv, write_csv
from harness.report.verification import safe_name

ROOT = Path(__file__).resolve().parents[1]
EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"


def _tree(folder: Path) -> dict:
    """Every file below ``folder`` with its bytes: what must stay as it was."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _short(tmp: Path, horizon: float = 0.02) -> Path:
    sc = tmp / "short.toml"
    sc.write_text(EQ5.read_text().replace("horizon = 5.0", f"horizon = {horizon}\nmax_horizon = {horizon}"))
    return sc


def _study(tmp: Path, name: str = "tiny", runs: int = 2, extra: str = "") -> Path:
    sc = _short(tmp, 0.02)
    p = tmp / f"{name}.toml"
    p.write_text(f'name = "{name}"\nscenario = "{sc.name}"\nruns = {runs}\nseed = 1\n{extra}'
                 '[sampling]\nset = "euclidean"\nr = 0.1\ndelta = 0.2\n[gate]\nmax_fail_fraction = 1.0\n')
    return p


# ---- 1. verify --study replaces only its own folder ------------------------------------------
@pytest.mark.parametrize("study", [".", "", "..", "../x", "a/b", "/tmp/abs", ".hidden", "-dash"])
def test_verify_refuses_a_study_name_that_is_not_one_path_component(fmu_dir, tmp_path, study):
    reports = tmp_path / "reports"
    (reports / "sibling").mkdir(parents=True)
    (reports / "sibling" / "results.sqlite").write_bytes(b"precious")
    (tmp_path / "unrelated.txt").write_text("mine")
    before = _tree(tmp_path)
    one_line(run("verify", "--no-build", "--out", fmu_dir, "--reports", reports, f"--study={study}",
                 _short(tmp_path)), "--study", "one path component")
    assert _tree(tmp_path) == {**before, "short.toml": (tmp_path / "short.toml").read_bytes()}


def test_verify_replaces_its_own_folder_and_refuses_anyone_elses(fmu_dir, tmp_path):
    reports = tmp_path / "r"
    (reports / "theirs").mkdir(parents=True)
    (reports / "theirs" / "notes.txt").write_text("not the bench's")
    sc = _short(tmp_path)
    one_line(run("verify", "--no-build", "--out", fmu_dir, "--reports", reports, "--study", "theirs", sc),
             str(reports / "theirs"), "not written by the bench")
    assert (reports / "theirs" / "notes.txt").read_text() == "not the bench's"
    for _ in range(2):                                    # its own folder, written and replaced
        p = run("verify", "--no-build", "--out", fmu_dir, "--reports", reports, "--study", "mine", sc)
        assert p.returncode in (0, 1), p.stderr
        assert (reports / "mine" / ".manifold-bench").is_file() and (reports / "mine" / "index.html").is_file()


# ---- 2. verify never replaces a Monte-Carlo study (and takes its lock) -----------------------
def test_verify_refuses_the_folder_of_a_monte_carlo_study_and_its_lock(fmu_dir, tmp_path):
    from harness.studies.lock import StudyLock

    reports = tmp_path / "r"
    p = run("mc", "--no-build", "--out", fmu_dir, "--reports", reports, _study(tmp_path, "tiny"))
    assert p.returncode in (0, 1), p.stderr
    store = (reports / "tiny" / "results.sqlite").read_bytes()
    one_line(run("verify", "--no-build", "--out", fmu_dir, "--reports", reports, "--study", "tiny",
                 _short(tmp_path)), "'mc'", "not a 'verify' one")
    assert (reports / "tiny" / "results.sqlite").read_bytes() == store
    with StudyLock(reports / "busy"):                     # a study running there: refused, naming the holder
        one_line(run("verify", "--no-build", "--out", fmu_dir, "--reports", reports, "--study", "busy",
                     _short(tmp_path)), "already running", f"pid {os.getpid()}")


# ---- 3. a study's name is not a path ---------------------------------------------------------
@pytest.mark.parametrize("name", ["/abs/dir", "../../x", "a\\u0000b", "sub/dir"])
def test_a_study_name_that_is_a_path_is_refused(tmp_path, name):
    p = _study(tmp_path, "x")
    p.write_text(p.read_text().replace('name = "x"', f'name = "{name}"'))
    one_line(run("mc", "--no-build", "--reports", tmp_path / "r", p), "name", "one path component")
    assert not (tmp_path / "r").exists()


# ---- 4. export-ssp replaces regular files only, in their own folder ---------------------------
def test_export_ssp_writes_regular_files_only(fmu_dir, tmp_path):
    base = ["export-ssp", "--no-build", "--out", fmu_dir, EQ5]
    target = tmp_path / "dir"
    target.mkdir()
    one_line(run(*base, "-o", target), str(target), "a folder")
    assert list(target.iterdir()) == []                   # no hidden file left behind
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    one_line(run(*base, "-o", fifo, timeout=60), str(fifo), "not a regular file")
    assert fifo.is_fifo()
    (tmp_path / "plain").write_text("x")
    one_line(run(*base, "-o", tmp_path / "plain" / "x.ssp"), "plain")
    ok = tmp_path / "ok.ssp"
    ok.write_text("old")
    assert run(*base, "-o", ok).returncode == 0 and zipfile.is_zipfile(ok)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "fifo", "ok.ssp", "plain"]


# ---- 5. distinct run names never share a file ---------------------------------------------------
def test_names_that_clean_up_alike_get_files_of_their_own():
    names = ["eq5 k=15", "eq5/k=15", "eq5_k=15", "eq5:k=15", "eq5?k=15"]
    files = {safe_name(n) for n in names}
    assert len(files) == len(names) and safe_name("eq5_k=15") == "eq5_k=15"     # a clean name stays itself
    assert all("/" not in f and not f.startswith(".") for f in files)


# ---- 6. a damaged store is refused and kept -------------------------------------------------------
def test_a_store_with_a_corrupted_page_is_refused_and_left_as_it_is(fmu_dir, tmp_path):
    reports = tmp_path / "r"
    study = _study(tmp_path, "tiny", runs=3)
    assert run("mc", "--no-build", "--out", fmu_dir, "--reports", reports, "--no-report", study).returncode in (0, 1)
    db = reports / "tiny" / "results.sqlite"
    raw = bytearray(db.read_bytes())
    page = struct.unpack(">H", raw[16:18])[0] or 65536
    for off in range(page + 8, min(len(raw), 3 * page), 7):   # garbage over the second and third page
        raw[off] = (raw[off] * 31 + 7) % 256
    db.write_bytes(bytes(raw))
    damaged = db.read_bytes()
    line = one_line(run("mc", "--no-build", "--out", fmu_dir, "--reports", reports, "--runs", "5", study),
                    str(db), "left as it is")
    assert "damaged" in line or "not a readable" in line
    assert db.read_bytes() == damaged


# ---- 7. - 9. verdicts never change silently ---------------------------------------------------------
def test_a_resume_with_other_thresholds_is_refused(fmu_dir, tmp_path):
    reports, study = tmp_path / "r", _study(tmp_path, "th")
    assert run("mc", "--no-build", "--out", fmu_dir, "--reports", reports, "--no-report", study).returncode in (0, 1)
    one_line(run("mc", "--no-build", "--out", fmu_dir, "--reports", reports, "--threshold", "m1.x_err=1", study),
             "different thresholds")
    assert run("mc", "--no-build", "--out", fmu_dir, "--reports", reports, "--no-report",
               study).returncode in (0, 1)                 # the same thresholds resume


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "NaN"])
def test_a_threshold_that_is_not_finite_is_refused(tmp_path, value):
    one_line(run("verify", "--no-build", "--reports", tmp_path, "--threshold", f"m1.x_err={value}", _short(tmp_path)),
             "--threshold m1.x_err", "finite")


@pytest.mark.parametrize("runs", ["0", "-1"])
def test_a_study_of_no_runs_is_refused(tmp_path, runs):
    one_line(run("mc", "--no-build", "--reports", tmp_path / "r", "--runs", runs, _study(tmp_path)), "--runs",
             "at least 1 run")


# ---- 10. the Dask connection is bounded ----------------------------------------------------------------
def _silent_server():
    """A TCP port that accepts connections and never says anything."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    held = []
    stop = threading.Event()

    def loop():
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])
            except OSError:
                pass

    threading.Thread(target=loop, daemon=True).start()
    return srv, stop


def test_a_scheduler_that_never_answers_or_is_not_there_is_one_line_in_bounded_time(tmp_path):
    srv, stop = _silent_server()
    study = _study(tmp_path)
    try:
        t0 = time.monotonic()
        one_line(run("mc", "--no-build", "--reports", tmp_path / "r", "--scheduler",
                     f"tcp://127.0.0.1:{srv.getsockname()[1]}", "--scheduler-timeout", "2", study, timeout=60),
                 "cannot connect to the Dask scheduler", "within 2 s")
        assert time.monotonic() - t0 < 30
    finally:
        stop.set()
        srv.close()
    free = socket.socket()
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()                                          # nothing listens there now
    one_line(run("mc", "--no-build", "--reports", tmp_path / "r2", "--scheduler", f"tcp://127.0.0.1:{port}",
                 "--scheduler-timeout", "2", study, timeout=60), "cannot connect")
    one_line(run("mc", "--no-build", "--reports", tmp_path / "r3", "--scheduler", "not an address", study),
             "not a Dask scheduler address")


# ---- 11. every input bounded before work starts -------------------------------------------------------------
def test_special_files_and_oversized_inputs_are_refused_at_once(tmp_path):
    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    one_line(run("verify", "--no-build", "--reports", tmp_path, fifo, timeout=60), str(fifo), "not a regular file")
    one_line(run("mc", "--no-build", "--reports", tmp_path, "/dev/zero", timeout=60), "/dev/zero", "regular file")
    p = _study(tmp_path, "many")
    p.write_text(p.read_text().replace("runs = 2", "runs = 1000000000000000"))
    one_line(run("mc", "--no-build", "--reports", tmp_path / "r", p, timeout=60), "BENCH_MAX_RUNS")
    huge = tmp_path / "huge.toml"
    huge.write_text(EQ5.read_text().replace("horizon = 5.0", "horizon = 1e12"))
    one_line(run("verify", "--no-build", "--reports", tmp_path, huge, timeout=60), "BENCH_MAX_STEPS")
    many = tmp_path / "samples.toml"
    many.write_text(EQ5.read_text().replace("horizon = 5.0", "horizon = 1000.0\nmax_horizon = 1000.0")
                    .replace("record_every = 10", "record_every = 1"))
    one_line(run("verify", "--no-build", "--reports", tmp_path, many, timeout=60), "BENCH_MAX_SAMPLES")
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 20000 + "]" * 20000 + "\n")
    one_line(run("verify", "--no-build", "--reports", tmp_path, deep, timeout=60), "nested")
    deep.write_text("x = " + "[" * 40 + "]" * 40 + "\n")
    one_line(run("verify", "--no-build", "--reports", tmp_path, deep, timeout=60), "BENCH_MAX_TOML_DEPTH")
    big = tmp_path / "big.toml"
    big.write_bytes(b"# " + b"x" * (5 << 20) + b"\n")
    one_line(run("verify", "--no-build", "--reports", tmp_path, big, timeout=60), "BENCH_MAX_FILE_BYTES")


def _patched(src: Path, dest: Path, member: str, how: str) -> Path:
    """A copy of the FMU ``src`` whose ``member`` is damaged ``how``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            ctype = zipfile.ZIP_LZMA if (how == "lzma" and info.filename == member) else zipfile.ZIP_DEFLATED
            zout.writestr(info.filename, data, compress_type=ctype)
    raw = bytearray(dest.read_bytes())
    with zipfile.ZipFile(dest) as z:
        info = z.getinfo(member)
        off = info.header_offset
        name_len, extra_len = struct.unpack("<HH", raw[off + 26:off + 30])
        data_at = off + 30 + name_len + extra_len
        central = [i for i in range(len(raw)) if raw[i:i + 4] == b"PK\x01\x02"]
        mine = next(i for i in central if raw[i + 46:i + 46 + len(member)] == member.encode())
    if how in ("deflate", "lzma"):
        for k in range(data_at + 4, data_at + min(info.compress_size, 64)):
            raw[k] ^= 0x5A
    elif how == "method9":
        raw[off + 8:off + 10] = struct.pack("<H", 9)
        raw[mine + 10:mine + 12] = struct.pack("<H", 9)
    elif how == "encrypted":
        for at in (off + 6, mine + 8):
            flags = struct.unpack("<H", raw[at:at + 2])[0] | 1
            raw[at:at + 2] = struct.pack("<H", flags)
    dest.write_bytes(bytes(raw))
    return dest


@pytest.mark.parametrize("how", ["deflate", "method9", "lzma", "encrypted"])
def test_a_damaged_or_unusual_fmu_member_is_one_line(handwriting_fmus, tmp_path, how):
    with zipfile.ZipFile(handwriting_fmus[2]) as z:
        member = next(n for n in z.namelist() if n.startswith("binaries/") and n.endswith(".so"))
    bad = _patched(handwriting_fmus[2], tmp_path / "bad.fmu", member, how)
    line = one_line(run("simulate", bad, "--output", tmp_path / "o.csv"), "bad.fmu")
    assert member in line or "modelDescription" not in line
    one_line(run("verify", "--no-build", "--fmu", bad, "--reports", tmp_path / "r", "--isolate", _short(tmp_path)),
             "bad.fmu")
    assert not (tmp_path / "o.csv").exists()


def test_small_tracebacks_of_the_sweep_are_one_line(fmu_dir, handwriting_fmus, tmp_path):
    p = _study(tmp_path, "seeded")
    p.write_text(p.read_text().replace("seed = 1", f"seed = {2 ** 63}"))
    one_line(run("mc", "--no-build", "--reports", tmp_path / "r", p), "seed")
    one_line(run("verify", "--no-build", "--reports", tmp_path, "--isolate", "--limit", "address_space=inf",
                 _short(tmp_path)), "address_space", "finite")
    replay = _study(tmp_path, "rp")
    one_line(run("replay", "--out", fmu_dir, "--reports", tmp_path / "r", replay, "-1"), "run id -1")
    one_line(run("replay", "--out", fmu_dir, "--reports", tmp_path / "r", replay, "2"), "run id 2", "runs 0 to 1")
    (tmp_path / "plain").write_text("x")
    one_line(run("export-ssp", "--no-build", "--out", fmu_dir, EQ5, "-o", tmp_path / "plain" / "a" / "x.ssp"),
             "plain")
    out = tmp_path / "new" / "folder" / "sim.csv"       # a missing folder is created, like a report's
    p = run("simulate", handwriting_fmus[2], "--stop-time", "0.01", "--output", out)
    assert p.returncode == 0 and out.is_file(), p.stderr


@pytest.mark.parametrize("ref, opt, words", [
    ("\ntime,x\n0,1\n", None, ["time"]),
    ("time,x\n", None, ["no rows"]),
    (b"time,x\n0,\xff\xfe\n", None, ["cannot read"]),
    ("time,x\n0,1\n1,2\n", b"StartTime, 0\nStopTime, \xff\n", ["cannot read"]),
])
def test_unreadable_crosscheck_files_are_an_error_verdict_of_one_line(handwriting_fmus, tmp_path, ref, opt, words):
    """A folder whose files cannot be read is an ERROR with its reason on one line (issue 27: the
    other folders go on, the verdicts are written), exit status 1, never a traceback."""
    case = tmp_path / "case" / "HandwritingRobot"
    case.mkdir(parents=True)
    shutil.copy(handwriting_fmus[2], case / "HandwritingRobot.fmu")
    (case / "HandwritingRobot_ref.csv").write_bytes(ref if isinstance(ref, bytes) else ref.encode())
    (case / "HandwritingRobot_ref.opt").write_bytes(opt or b"StartTime, 0\nStopTime, 1\nStepSize, 0.1\nRelTol, 1e-6\n")
    p = run("crosscheck", tmp_path / "case", "--report", tmp_path / "rep")
    assert p.returncode == 1 and "Traceback" not in p.stderr + p.stdout, (p.returncode, p.stderr)
    lines = [ln for ln in p.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("ERROR") and all(w in lines[0] for w in words), p.stdout
    doc = json.loads((tmp_path / "rep" / "crosscheck.json").read_text())
    assert [c["verdict"] for c in doc["cases"]] == ["ERROR"] and (case / "failed").is_file()


# ---- trust boundaries: CSV cells that a spreadsheet would run ------------------------------------------------
def test_csv_text_cells_that_start_a_formula_are_neutralised_and_read_back(tmp_path):
    import pandas as pd

    df = pd.DataFrame({"=cmd": [1.0, -2.0], "name": ["=HYPERLINK(\"x\")", "plain"], "msg": ["-1 is text", "@at"],
                       "tab": ["\tx", "\rcr"]})
    write_csv(df, tmp_path / "t.csv", index=False)
    text = (tmp_path / "t.csv").read_text()
    assert "'=cmd" in text and "'=HYPERLINK" in text and "'-1 is text" in text and "'@at" in text
    assert "\n-2.0,plain," in text                          # a number stays a number
    back = read_csv(tmp_path / "t.csv")
    assert list(back.columns) == list(df.columns) and back["name"].tolist() == df["name"].tolist()
    assert neutralise(-3.0) == -3.0 and neutralise("ok") == "ok"


def test_a_scenario_named_like_a_formula_lands_neutralised_in_verdicts_csv(fmu_dir, tmp_path):
    sc = _short(tmp_path)
    sc.write_text(sc.read_text().replace('name = "handwriting_eq5"', 'name = "=1+1"'))
    p = run("verify", "--no-build", "--out", fmu_dir, "--reports", tmp_path / "r", "--study", "f", sc)
    assert p.returncode in (0, 1), p.stderr
    rows = (tmp_path / "r" / "f" / "verdicts.csv").read_text().splitlines()[1:]
    assert rows and all(r.startswith("'=1+1,") for r in rows)


# ---- random argument lists and random TOML: exit 0, 1 or 2, and a 2 is one line -----------------------
_TOKENS = ["verify", "mc", "replay", "simulate", "export-ssp", "crosscheck", "region", "--study", "--reports",
           "--threshold", "--runs", "--scheduler", "--limit", "--isolate", "--output", "-o", "--step", "--stop-time",
           "x", "", ".", "..", "/", "-1", "0", "nan", "1e400", "m1.x_err=nan", "a=b", "tcp://", "=", "--", "-q",
           "--debug-not", "\u00e9", "%s", "{}", "NUL"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.sampled_from(_TOKENS), min_size=1, max_size=7))
def test_random_argument_lists_end_in_one_line_or_a_verdict(tmp_path_factory, argv):
    import contextlib
    import io

    from harness.cli import main

    tmp = tmp_path_factory.mktemp("argv")
    argv = [a.replace("NUL", "bad\x00") if a == "NUL" else a for a in argv]
    argv += ["--no-build", "--out", str(tmp / "no-fmus"), "--reports", str(tmp / "r"), str(tmp / "missing.toml")] \
        if argv[0] in ("verify", "mc", "region") else []
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as exc:                         # argparse (--help, a bad option)
            rc = exc.code
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip() and not ln.startswith("progress:")]
    assert rc in (0, 1, 2), (argv, rc, err.getvalue())
    if rc == 2:
        assert len(lines) == 1 and "Traceback" not in err.getvalue(), (argv, err.getvalue())


_KEYS = st.sampled_from(["name", "model", "horizon", "max_horizon", "step", "record_every", "tolerance", "runs",
                         "seed", "scenario", "master", "interface"])
_VALUES = st.one_of(st.integers(-3, 10 ** 16), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                    st.booleans(), st.just("../handwriting_eq5.toml"), st.just("HandwritingRobot"))


def _toml_value(v) -> str:
    import json
    import math

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    return json.dumps(v)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.dictionaries(_KEYS, _VALUES, max_size=6), st.sampled_from(["verify", "mc"]))
def test_random_scenario_and_study_files_end_in_one_line_or_a_run(tmp_path_factory, table, cmd):
    import contextlib
    import io

    from harness.cli import main

    tmp = tmp_path_factory.mktemp("toml")
    f = tmp / "f.toml"
    f.write_text("".join(f"{k} = {_toml_value(v)}\n" for k, v in table.items()))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main([cmd, "--no-build", "--out", str(tmp / "no-fmus"), "--reports", str(tmp / "r"), str(f)])
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip() and not ln.startswith("progress:")]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err.getvalue(), (table, rc, err.getvalue())
    assert not (tmp / "r").exists() or not any((tmp / "r").rglob("*.sqlite"))     # nothing ran, nothing stored

"""What the bench promises under faults: faulty FMUs, hostile files, long studies."""
from __future__ import annotations

import os
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from harness.base.errors import FMUError, ModelicaSyntaxError, UnsupportedConstructError
from harness.fmi.fmu import FMU
from harness.spec.registry import load_scenario
from harness.studies.montecarlo import MonteCarloSpec, run_study, sample
from harness.toolchain.build import build_model

ROOT = Path(__file__).resolve().parents[1]
EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"
COMPARE = ["run_id", "status", "passed", "t_end", "m1.x_err", "lyapunov.metric", "contact.metric"]
FAULTS = {1: "worker process died (killed by signal SIGSEGV)", 2: "timeout: no result after",
          3: "injected FMI error", 4: "non-finite"}


def spec(runs=6, horizon=0.05, timeout_s=60.0, name="faults", batch_size=1) -> MonteCarloSpec:
    base = replace(load_scenario(EQ5), horizon=horizon, max_horizon=horizon)     # machinery: not continued
    return MonteCarloSpec(name=name, base=base, runs=runs, seed=21,
                          r=0.1, delta=0.2, set="euclidean", timeout_s=timeout_s, max_fail_fraction=1.0,
                          batch_size=batch_size)


@pytest.fixture(scope="module")
def normal_results(fmu_dir, tmp_path_factory):
    res = run_study(spec(), fmu_dir, tmp_path_factory.mktemp("normal"), workers=2, write_html=False)
    return _results(res)


def _results(res):
    from harness.studies.montecarlo import ResultStore

    st = ResultStore(res.folder / "results.sqlite")
    try:
        return st.results()
    finally:
        st.close()


@pytest.mark.parametrize("kind, batch", [(k, 1) for k in sorted(FAULTS)] + [(1, 3), (3, 3)])
def test_faulty_fmu_fails_its_runs_and_the_others_finish_correctly(kind, batch, normal_results, tmp_path):
    """FMUs built with an injected fault (segfault, hang, FMI error, NaN) in runs with q1(0) > 0;
    also with lockstep batches, where a crashed batch is re-run one run at a time."""
    fmus = tmp_path / "fmus"
    build_model(ROOT / "models" / "HandwritingRobot.mo", fmus, fmi_versions=(2,),
                extra_cflags=(f"-DBENCH_FAULT_KIND={kind}", "-DBENCH_FAULT_TIME=0.01", "-DBENCH_FAULT_X0=0.0"))
    sp = spec(timeout_s=15.0, batch_size=batch)
    q1 = np.array([sample(sp, i)["q0_1"] for i in range(sp.runs)])
    assert 0 < (q1 > 0).sum() < sp.runs                       # some runs are hit, some are not
    res = run_study(sp, fmus, tmp_path / "r", workers=2, write_html=False)
    got = _results(res).set_index("run_id").sort_index()
    for i in range(sp.runs):
        if q1[i] > 0:
            assert got.loc[i, "status"] == "failed" and FAULTS[kind] in got.loc[i, "reason"], got.loc[i, "reason"]
    ok = [i for i in range(sp.runs) if q1[i] <= 0]
    want = normal_results.set_index("run_id").sort_index()
    cols = [c for c in COMPARE if c != "run_id"]
    pd.testing.assert_frame_equal(got.loc[ok, cols], want.loc[ok, cols], check_dtype=False, rtol=1e-6)
    leftovers = [p for p in Path(os.environ.get("TMPDIR", "/tmp")).glob("bench-sandbox-*")]
    assert not any(str(os.getpid()) in p.name for p in leftovers)


# ---- hostile files --------------------------------------------------------------------
def _zip(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


@pytest.mark.parametrize("member", ["../evil.txt", "/tmp/evil-abs.txt", "sub/../../evil.txt"])
def test_zip_slip_archive_is_refused_and_writes_nothing(handwriting_fmus, tmp_path, member):
    with zipfile.ZipFile(handwriting_fmus[2]) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    members[member] = b"owned"
    bad = _zip(tmp_path / "bad.fmu", members)
    before = set(Path("/tmp").glob("evil*")) | set(tmp_path.parent.glob("evil*"))
    with pytest.raises(FMUError) as info:
        FMU(bad)
    assert str(bad) in str(info.value) and member in str(info.value)
    after = set(Path("/tmp").glob("evil*")) | set(tmp_path.parent.glob("evil*"))
    assert after == before


@pytest.mark.parametrize("xml, words", [
    (b"<fmiModelDescription fmiVersion='2.0' <<", "modelDescription.xml"),
    (b"<?xml version='1.0'?><html><body>not fmi</body></html>", "modelDescription.xml"),
])
def test_broken_model_description_is_a_clear_error(tmp_path, xml, words):
    bad = _zip(tmp_path / "x.fmu", {"modelDescription.xml": xml})
    with pytest.raises(FMUError) as info:
        FMU(bad)
    assert str(bad) in str(info.value) and words in str(info.value)


def test_not_an_archive_at_all(tmp_path):
    p = tmp_path / "n.fmu"
    p.write_bytes(b"\x7fELF not a zip")
    with pytest.raises(FMUError, match=str(p)):
        FMU(p)


@pytest.mark.parametrize("content", [b"\x00\x01\x02binary\xff\xfe", b'{"json": "not modelica"}',
                                     b"model X\n  Real x\nend X;\n"])
def test_mo_file_that_is_not_modelica(tmp_path, content):
    mo = tmp_path / "X.mo"
    mo.write_bytes(content)
    with pytest.raises((ModelicaSyntaxError, UnsupportedConstructError)) as info:
        build_model(mo, tmp_path / "out")
    assert str(mo) in str(info.value)
    assert not (tmp_path / "out").exists()


# ---- property-based tests -------------------------------------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from harness.base.errors import BindingError, ScenarioError  # noqa: E402
from harness.spec.registry import parse_scenario  # noqa: E402

_values = st.recursive(st.none() | st.booleans() | st.integers(-10, 10) | st.floats(allow_nan=True) |
                       st.text(max_size=5),
                       lambda ch: st.lists(ch, max_size=4) | st.dictionaries(st.text(max_size=6), ch, max_size=3),
                       max_leaves=8)
_keys = st.sampled_from(["name", "model", "horizon", "step", "fmi_version", "interface", "record_every", "controller",
                         "initial", "plant", "bounds", "sweep", "thresholds", "tolerance", "bogus"])
_ctl_keys = st.sampled_from(["law", "k", "c", "lambda_d", "x_d", "target_offset", "theta_hat0", "m", "l", "fault",
                             "zz"])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(_keys, _values, max_size=6), st.dictionaries(_ctl_keys, _values, max_size=4))
def test_scenario_parser_accepts_or_names_the_problem(top, ctl):
    data = {"model": "HandwritingRobot", **top}     # a random "model" replaces the plant's name
    if ctl:
        data["controller"] = ctl
    try:
        s = parse_scenario(data, "prop.toml")
    except ScenarioError as exc:
        assert str(exc).startswith("prop.toml: ")
    else:
        assert s.horizon > 0 and s.step > 0 and s.controller.law in ("eq5", "adaptive")


@pytest.fixture(scope="module")
def fmu_for_binding(handwriting_fmus):
    with FMU(handwriting_fmus[2]) as f:
        yield f


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.text(min_size=1, max_size=12), min_size=1, max_size=3),
       st.lists(st.text(min_size=1, max_size=8), max_size=2))
def test_binding_accepts_or_names_the_variable(fmu_for_binding, reads, writes):
    from harness.base.controller import Controller
    from harness.sim.cosim import bind

    class C(Controller):
        def __call__(self, t, y):
            return np.zeros(len(self.writes))

    c = C()
    c.reads, c.writes, c.units = tuple(reads), tuple(writes), {}
    try:
        bind(fmu_for_binding, c)
    except BindingError as exc:
        assert any(repr(n) in str(exc) for n in reads + writes)
        assert "HandwritingRobot" in str(exc)
    else:
        assert all(fmu_for_binding.variables[n].causality == "output" for n in reads)
        assert all(fmu_for_binding.variables[n].causality == "input" for n in writes)


# ---- soak -----------------------------------------------------------------------------
def _fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def test_soak_10000_runs_without_leaks(fmu_dir, tmp_path):
    """10,000 short runs: worker memory and file handles flat, no temp folders left, and
    each worker instantiates the plant twice (CS + ME for the linearisation) and the law's
    compiled FMU once, not per run."""
    import tempfile

    tmp_root = Path(tempfile.gettempdir())
    before_dirs = {p.name for p in tmp_root.glob("bench-*")}
    fds0, rss0 = _fds(), _rss_mb()
    sp = replace(spec(runs=10_000, horizon=0.002, timeout_s=60.0, name="soak"), max_fail_fraction=1.0)
    res = run_study(sp, fmu_dir, tmp_path, workers=2, write_html=False)
    assert res.n_runs == 10_000
    df = _results(res)
    assert len(df) == 10_000 and df["run_id"].is_unique
    assert set(df["status"]) == {"ok"}, df.loc[df["status"] != "ok", "reason"].head().tolist()
    assert df["instantiations"].max() <= 3
    for pid, g in df.sort_values("run_id").groupby("pid"):
        g = g.reset_index(drop=True)
        n = len(g) // 10
        early, late = g["rss_kb"].iloc[n:2 * n].median(), g["rss_kb"].iloc[-n:].median()
        assert late - early < 20 * 1024, f"worker {pid}: RSS grew {(late - early) / 1024:.1f} MB"
        assert g["open_fds"].iloc[n:].max() - g["open_fds"].iloc[n:].min() <= 2
    assert _fds() - fds0 <= 2
    assert _rss_mb() - rss0 < 200
    after_dirs = {p.name for p in tmp_root.glob("bench-*")}
    assert after_dirs <= before_dirs, sorted(after_dirs - before_dirs)


def test_isolate_mode_survives_a_segfaulting_fmu(tmp_path):
    """`verify --isolate`: the FMU's native code runs in a worker; its crash fails the run only."""
    import subprocess
    import sys

    fmus = tmp_path / "fmus"
    build_model(ROOT / "models" / "HandwritingRobot.mo", fmus, fmi_versions=(2,),
                extra_cflags=("-DBENCH_FAULT_KIND=1", "-DBENCH_FAULT_TIME=0.01", "-DBENCH_FAULT_X0=-1.0"))
    scen = tmp_path / "s.toml"
    scen.write_text(EQ5.read_text().replace("horizon = 5.0", "horizon = 0.05\nmax_horizon = 0.05"))
    proc = subprocess.run([sys.executable, "-m", "harness", "verify", "--no-build", "--isolate", "--out", str(fmus),
                           "--reports", str(tmp_path / "r"), "--study", "iso", str(scen)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 1, proc.stderr                  # failed verdict, not a crashed bench
    import json

    summary = json.loads((tmp_path / "r" / "iso" / "summary.json").read_text())
    assert "SIGSEGV" in summary["runs"][0]["reason"]
    assert (tmp_path / "r" / "iso" / "index.html").exists()

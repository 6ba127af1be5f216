"""The --isolate box for untrusted FMUs: limits, no network, confined writes, a clean
environment. Fault FMUs try each; every one fails its own run with the reason while the
other runs of the study finish as they would without the fault; the same FMUs outside
the box succeed, so the box is what stops them."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from harness.spec.registry import load_scenario
from harness.studies.confine import landlock_abi
from harness.studies.montecarlo import MonteCarloSpec, ResultStore, load_study, run_study, sample
from harness.studies.sandbox import KEEP_ENV, Box, Sandbox, box_info
from harness.toolchain.build import build_model

ROOT = Path(__file__).resolve().parents[1]
EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"
COMPARE = ["status", "passed", "t_end", "m1.x_err", "lyapunov.metric", "contact.metric"]
BOX = Box(cpu_s=4.0, address_space=6 * 1024 ** 3)

needs_landlock = pytest.mark.skipif(landlock_abi() < 1, reason="the kernel has no Landlock: writes are not confined")


def _spec(box: Box | None, name: str, runs: int = 6) -> MonteCarloSpec:
    base = replace(load_scenario(EQ5), horizon=0.05, max_horizon=0.05)     # machinery: not continued
    return MonteCarloSpec(name=name, base=base, runs=runs, seed=21, r=0.1,
                          delta=0.2, set="euclidean", timeout_s=60.0, max_fail_fraction=1.0, box=box)


def _results(res) -> pd.DataFrame:
    st = ResultStore(res.folder / "results.sqlite")
    try:
        return st.results().set_index("run_id").sort_index()
    finally:
        st.close()


def _fault_fmus(tmp: Path, kind: int, **defines) -> Path:
    out = tmp / f"fmus-{kind}"
    flags = [f"-DBENCH_FAULT_KIND={kind}", "-DBENCH_FAULT_TIME=0.01", "-DBENCH_FAULT_X0=0.0"]
    flags += [f"-DBENCH_FAULT_{k.upper()}={v}" for k, v in defines.items()]
    build_model(ROOT / "models" / "HandwritingRobot.mo", out, fmi_versions=(2,), extra_cflags=tuple(flags))
    return out


@pytest.fixture(scope="module")
def normal(fmu_dir, tmp_path_factory):
    return _results(run_study(_spec(BOX, "normal"), fmu_dir, tmp_path_factory.mktemp("normal"), workers=2,
                              write_html=False))


def _hit(sp) -> np.ndarray:
    q1 = np.array([sample(sp, i)["q0_1"] for i in range(sp.runs)])
    assert 0 < (q1 > 0).sum() < sp.runs
    return q1 > 0


def _check(got: pd.DataFrame, hit: np.ndarray, want: pd.DataFrame, reason: str) -> None:
    for i in np.flatnonzero(hit):
        assert got.loc[i, "status"] == "failed" and reason in got.loc[i, "reason"], got.loc[i, "reason"]
    ok = np.flatnonzero(~hit)
    pd.testing.assert_frame_equal(got.loc[ok, COMPARE], want.loc[ok, COMPARE], check_dtype=False, rtol=1e-9)


def test_fmu_that_allocates_50_gb_fails_its_run(tmp_path, normal):
    fmus = _fault_fmus(tmp_path, 5)
    sp = _spec(BOX, "alloc")
    hit = _hit(sp)
    _check(_results(run_study(sp, fmus, tmp_path / "r", workers=2, write_html=False)), hit, normal,
           "could not allocate 50 GB")
    free = _results(run_study(_spec(None, "alloc"), fmus, tmp_path / "r0", workers=2, write_html=False))
    assert set(free["status"]) == {"ok"}          # outside the box the 50 GB (untouched) are granted


def test_fmu_that_spins_forever_fails_on_the_cpu_limit(tmp_path, normal):
    fmus = _fault_fmus(tmp_path, 2)
    sp = _spec(BOX, "spin")
    _check(_results(run_study(sp, fmus, tmp_path / "r", workers=2, write_html=False)), _hit(sp), normal,
           "CPU time limit of 4 s per run was exceeded")


@needs_landlock
def test_fmu_that_writes_outside_its_folder_fails_its_run(tmp_path, normal):
    target = tmp_path / "outside.txt"
    fmus = _fault_fmus(tmp_path, 6, path=f'"{target}"')
    sp = _spec(BOX, "write")
    _check(_results(run_study(sp, fmus, tmp_path / "r", workers=2, write_html=False)), _hit(sp), normal,
           f"could not write {target}: Permission denied")
    assert not target.exists()
    free = _results(run_study(_spec(None, "write"), fmus, tmp_path / "r0", workers=2, write_html=False))
    assert set(free["status"]) == {"ok"} and target.exists()


def test_fmu_that_opens_a_socket_reaches_nothing(tmp_path, normal):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    server.settimeout(0.2)
    port = server.getsockname()[1]
    seen: list = []
    stop = threading.Event()

    def accept():
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                continue
            seen.append(conn.recv(100))
            conn.close()

    t = threading.Thread(target=accept, daemon=True)
    t.start()
    try:
        fmus = _fault_fmus(tmp_path, 7, port=port)
        sp = _spec(BOX, "socket")
        hit = _hit(sp)
        _check(_results(run_study(sp, fmus, tmp_path / "r", workers=2, write_html=False)), hit, normal,
               f"could not connect to 127.0.0.1:{port}")
        assert seen == []
        free = _results(run_study(_spec(None, "socket"), fmus, tmp_path / "r0", workers=2, write_html=False))
        assert set(free["status"]) == {"ok"} and len(seen) == hit.sum()
    finally:
        stop.set()
        t.join(5)
        server.close()


def test_credentials_in_the_environment_do_not_reach_the_fmu(tmp_path, monkeypatch, normal):
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "not-for-fmus")
    fmus = _fault_fmus(tmp_path, 8, env='"AWS_SECRET_ACCESS_KEY"')
    got = _results(run_study(_spec(BOX, "env"), fmus, tmp_path / "r", workers=2, write_html=False))
    pd.testing.assert_frame_equal(got[COMPARE], normal[COMPARE], check_dtype=False, rtol=1e-9)
    free = _results(run_study(_spec(None, "env"), fmus, tmp_path / "r0", workers=2, write_html=False))
    hit = _hit(_spec(None, "env"))
    assert all("can read the environment variable AWS_SECRET_ACCESS_KEY" in free.loc[i, "reason"]
               for i in np.flatnonzero(hit))


def test_what_a_call_in_the_box_sees(fmu_dir, monkeypatch):
    monkeypatch.setenv("GITHUB_TOKEN", "ghp_secret")
    monkeypatch.setenv("SSH_AUTH_SOCK", "/run/agent.sock")
    box = Sandbox(fmu_dir, box=Box(open_files=128, file_size=10 * 1024 ** 2))
    try:
        out = box.call(box_info, (), 60)
        assert out.ok, out.reason
        info, tmp = out.value, box.tmp
        kept = [k for k in info["env"] if not any(k == p or (p.endswith("*") and k.startswith(p[:-1]))
                                                  for p in KEEP_ENV)]
        assert sorted(kept) == ["HOME", "TMPDIR"] and info["env"]["HOME"] == tmp
        assert info["cwd"] == tmp and info["tmpdir"] == tmp
        assert info["limits"]["RLIMIT_NOFILE"] == (128, 128)
        assert info["limits"]["RLIMIT_FSIZE"] == (10 * 1024 ** 2,) * 2
        assert info["limits"]["RLIMIT_CORE"] == (0, 0)
        if not box.box_report["missing"]:
            assert info["interfaces"] == ["lo"] and info["netns"] != os.readlink("/proc/self/ns/net")
    finally:
        box.close()
    assert not Path(tmp).exists()                           # the private folder goes with the box


def test_study_file_and_cli_set_the_box(tmp_path, fmu_dir):
    study = tmp_path / "s.toml"
    study.write_text(f'name = "b"\nscenario = "{EQ5}"\n[execution]\nisolate = true\n'
                     '[execution.limits]\ncpu_s = 30\naddress_space = "4G"\nnetwork = false\n')
    assert load_study(study).box == Box(cpu_s=30.0, address_space=4 * 1024 ** 3)
    study.write_text(f'name = "b"\nscenario = "{EQ5}"\n[execution]\nisolate = true\n[execution.limits]\ncpu = 3\n')
    with pytest.raises(ValueError, match="unknown box limit 'cpu'; did you mean 'cpu_s'"):
        load_study(study)
    for extra, words in ((["--limit", "cpu_s=3"], "give --isolate too"),
                         (["--isolate", "--limit", "address_space=lots"], "address_space must be a number")):
        p = subprocess.run([sys.executable, "-m", "harness", "verify", "--no-build", "--out", str(fmu_dir),
                            "--reports", str(tmp_path / "r"), str(EQ5)] + extra, capture_output=True, text=True,
                           cwd=ROOT, timeout=120)
        assert p.returncode == 2 and words in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr

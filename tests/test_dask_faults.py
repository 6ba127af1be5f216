"""Dask workers lost mid-study, on a real cluster of their own (dask-scheduler plus two
dask-worker processes on 127.0.0.1, started here, so that killing them spoils no other
test's cluster)."""
from __future__ import annotations

import os
import signal
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from dask_helpers import dask_cluster

from harness.base.errors import StudyError
from harness.spec.registry import load_scenario
from harness.studies.montecarlo import MonteCarloSpec, ResultStore, _run_dask, run_study, sample
from harness.toolchain.build import build_model

ROOT = Path(__file__).resolve().parents[1]
EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"
COMPARE = ["status", "passed", "t_end", "m1.x_err", "m1.y_err", "lyapunov.metric", "contact.metric",
           "nullspace.metric"]


def _spec(runs: int, name: str, horizon: float = 0.3) -> MonteCarloSpec:
    base = replace(load_scenario(EQ5), horizon=horizon, max_horizon=horizon)     # machinery: not continued
    return MonteCarloSpec(name=name, base=base, runs=runs, seed=11, r=0.1,
                          delta=0.2, set="euclidean", max_fail_fraction=1.0)


def _stored(folder: Path) -> pd.DataFrame:
    st = ResultStore(folder / "results.sqlite")
    try:
        assert st.integrity() == "ok"
        df = st.results()
        return df.set_index("run_id").sort_index() if len(df) else df
    finally:
        st.close()


def test_worker_killed_mid_study_loses_nothing(fmu_dir, tmp_path):
    """kill -9 of one of two workers (no nanny: it stays dead) after three results; the
    study finishes on the other, every run once, equal to a local run of the same study."""
    sp = _spec(24, "lost")
    want = _stored(run_study(sp, fmu_dir, tmp_path / "local", workers=2, write_html=False).folder)
    logs = tmp_path / "logs"
    logs.mkdir()
    with dask_cluster(logs, nanny=False) as (addr, workers):
        out: dict = {}

        def study():
            try:
                out["res"] = run_study(sp, fmu_dir, tmp_path / "dask", scheduler=addr, write_html=False)
            except BaseException as exc:            # shown by the assertion below
                out["error"] = exc

        t = threading.Thread(target=study)
        t.start()
        db = tmp_path / "dask" / "lost" / "results.sqlite"
        t0 = time.monotonic()
        while not (db.exists() and len(_stored(db.parent)) >= 3):
            assert time.monotonic() - t0 < 300 and t.is_alive(), "the study made no progress"
            time.sleep(0.05)
        at_kill = len(_stored(db.parent))
        os.kill(workers[1].pid, signal.SIGKILL)
        t.join(600)
        assert not t.is_alive() and "error" not in out, out.get("error")
    assert at_kill < sp.runs                                   # the kill landed mid-study
    got = _stored(out["res"].folder)
    assert len(got) == sp.runs and got.index.is_unique
    pd.testing.assert_frame_equal(got[COMPARE], want[COMPARE], check_dtype=False)


def test_run_that_kills_its_worker_every_time_fails_after_bounded_tries(fmu_dir, tmp_path):
    """An FMU that kills the process hosting it (the Dask worker) in one run of six: with
    nannies restarting the workers, that run fails with the reason after Dask's retries and
    one more try alone; the five others finish with the values they have anywhere."""
    sp = _spec(6, "killer", horizon=0.05)
    q1 = np.array([sample(sp, i)["q0_1"] for i in range(sp.runs)])
    top = np.sort(q1)
    x0 = float(0.5 * (top[-1] + top[-2]))                           # only the run with the largest q1(0) is hit
    fmus = tmp_path / "fmus"
    build_model(ROOT / "models" / "HandwritingRobot.mo", fmus, fmi_versions=(2,),
                extra_cflags=("-DBENCH_FAULT_KIND=9", "-DBENCH_FAULT_TIME=0.01", f"-DBENCH_FAULT_X0={x0!r}"))
    want = _stored(run_study(sp, fmu_dir, tmp_path / "local", workers=2, write_html=False).folder)
    logs = tmp_path / "logs"
    logs.mkdir()
    with dask_cluster(logs, nanny=True, allowed_failures=1) as (addr, _):
        t0 = time.monotonic()
        res = run_study(sp, fmus, tmp_path / "dask", scheduler=addr, write_html=False)
        took = time.monotonic() - t0
    got = _stored(res.folder)
    bad = int(np.argmax(q1))
    assert len(got) == sp.runs
    assert got.loc[bad, "status"] == "failed"
    assert "failed on the Dask cluster twice" in got.loc[bad, "reason"] and "KilledWorker" in got.loc[bad, "reason"]
    ok = [i for i in range(sp.runs) if i != bad]
    pd.testing.assert_frame_equal(got.loc[ok, COMPARE], want.loc[ok, COMPARE], check_dtype=False)
    assert took < 600


def test_cluster_without_workers_stops_the_study_instead_of_waiting_for_ever(fmu_dir, tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    sp = _spec(4, "orphan", horizon=0.05)
    with dask_cluster(logs, nanny=False) as (addr, workers):
        for w in workers:
            os.kill(w.pid, signal.SIGKILL)
            w.wait(30)
        from distributed import Client

        with Client(addr, timeout="30s") as c:
            t0 = time.monotonic()
            while c.scheduler_info()["workers"] and time.monotonic() - t0 < 60:
                time.sleep(0.2)
        got = []
        with pytest.raises(StudyError, match=r"no worker for 3 s with 4 task\(s\) left"):
            _run_dask(sp, list(range(sp.runs)), fmu_dir, addr, None, lambda smp, res: got.append(res),
                      no_worker_timeout_s=3.0)
        assert got == []

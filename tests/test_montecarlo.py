"""Monte-Carlo studies: sampling on the manifold, local pool, Dask cluster, resume after kill -9."""
from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from harness.reference import handwriting as hw
from harness.spec.registry import load_scenario
from harness.studies.mcreport import clopper_pearson_upper
from harness.studies.montecarlo import MonteCarloSpec, checks_of, load_study, run_study, sample

ROOT = Path(__file__).resolve().parents[1]
EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"
COMPARE = ["run_id", "status", "passed", "t_end", "m1.x_err", "m1.y_err", "lyapunov.metric", "contact.metric",
           "nullspace.metric"]


def small_spec(runs=6, horizon=0.3, seed=5, **kw) -> MonteCarloSpec:
    base = replace(load_scenario(EQ5), horizon=horizon, max_horizon=horizon)   # not continued
    kw.setdefault("set", "euclidean")          # r in rad around q(0); the theorem's sets: test_theorem_sets.py
    return MonteCarloSpec(name=kw.pop("name", "small"), base=base, runs=runs, seed=seed, r=0.1, delta=0.2,
                          max_fail_fraction=1.0, **kw)


def write_study(path: Path, runs=6, horizon=0.3, seed=5, name="small") -> Path:
    scen = path.parent / f"{name}_scenario.toml"
    scen.write_text(EQ5.read_text().replace("horizon = 5.0", f"horizon = {horizon}\nmax_horizon = {horizon}"))
    path.write_text(f'name = "{name}"\nscenario = "{scen.name}"\nruns = {runs}\nseed = {seed}\n'
                    '[sampling]\nset = "euclidean"\nr = 0.1\ndelta = 0.2\n[gate]\nmax_fail_fraction = 1.0\n')
    return path


def test_samples_lie_on_the_constraint_in_the_neighbourhood():
    spec = small_spec(model_mass_rel=0.2, plant_mass_rel=0.1)
    q0 = np.asarray(spec.base.q0)
    xd = np.asarray(spec.base.target())
    for i in range(40):
        row = sample(spec, i)
        P = hw.ArmParameters(m=tuple(row[f"plant_m{j}"] for j in range(1, 5)),
                             l=tuple(row[f"plant_l{j}"] for j in range(1, 5)))
        q = np.array([row[f"q0_{j}"] for j in range(1, 5)])
        qd = np.array([row[f"qd0_{j}"] for j in range(1, 5)])
        phi, J, _, _ = hw.constraint(q, qd, P)
        assert abs(phi) < 1e-12 and abs(J @ qd) < 1e-12          # on M6: phi = 0, J_phi qd = 0
        dx = hw.tip(q, P)[:2] - xd
        E = 0.5 * qd @ hw.inertia(q, P) @ qd + 0.5 * row["k"] * dx @ dx
        assert E <= spec.delta ** 2 * (1 + 1e-12) and np.isclose(E, row["E0"])   # in N_6(delta)
        assert np.linalg.norm(q - q0) <= 2 * spec.r
        assert 0.8 <= row["model_m1"] / 40.15e-3 <= 1.2


def test_a_seed_fixes_every_sample():
    a, b = small_spec(seed=1), small_spec(seed=2)
    assert sample(a, 3) == sample(a, 3)                       # the same row, whatever came before
    assert sample(a, 3) != sample(b, 3)
    assert [sample(a, i)["q0_2"] for i in (2, 1, 0)][::-1] == [sample(a, i)["q0_2"] for i in range(3)]


def test_clopper_pearson_upper_bound():
    assert np.isclose(clopper_pearson_upper(0, 1000), 1 - 0.05 ** (1 / 1000))     # exact for x = 0
    assert clopper_pearson_upper(3, 100) > 0.03
    assert clopper_pearson_upper(10, 10) == 1.0


@pytest.fixture(scope="module")
def local_results(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("mc_local")
    res = run_study(small_spec(), fmu_dir, out, workers=2)
    return res, pd.read_csv(res.folder / "results.csv")


def test_local_pool_runs_every_sample_and_reports(local_results):
    res, df = local_results
    assert res.n_runs == 6 and len(df) == 6 and sorted(df["run_id"]) == list(range(6))
    assert set(df["status"]) == {"ok"}
    assert df["pid"].nunique() == 2                            # two worker processes shared the runs
    html = (res.folder / "index.html").read_text()
    assert "Clopper" in html and "data:image/svg+xml;base64," in html
    samples = pd.read_csv(res.folder / "samples.csv")
    assert len(samples) == 6 and {"q0_1", "qd0_4", "E0", "k", "h"} <= set(samples.columns)
    from junitparser import JUnitXml

    (suite,) = JUnitXml.fromfile(str(res.folder / "junit.xml"))
    cases = list(suite)
    assert suite.tests == len(cases) == 6 * sum(f"{c}.pass" in df for c in checks_of(small_spec())) > 0
    assert {c.classname for c in cases} == {f"{small_spec().name}.run{i}" for i in range(6)}
    for _, row in df.iterrows():        # each case's verdict is the store's
        for c in cases:
            if c.classname.endswith(f".run{row['run_id']}"):
                assert c.is_passed == bool(row[f"{c.name}.pass"]), (c.classname, c.name)


def test_same_seed_same_results_and_a_rerun_skips_finished_runs(fmu_dir, local_results, tmp_path):
    _, df = local_results
    res = run_study(small_spec(), fmu_dir, tmp_path, workers=1)
    again = pd.read_csv(res.folder / "results.csv")
    pd.testing.assert_frame_equal(df[COMPARE], again[COMPARE])
    t0 = time.monotonic()
    res2 = run_study(small_spec(), fmu_dir, tmp_path, workers=1, write_html=False)
    assert res2.n_runs == 6 and time.monotonic() - t0 < 5          # nothing left to run


def test_study_file_errors_name_the_file_and_key(tmp_path):
    from harness.base.errors import ScenarioError

    p = write_study(tmp_path / "s.toml")
    p.write_text(p.read_text() + "[perturb]\nmass = 0.1\n")
    with pytest.raises(ScenarioError, match="s.toml: perturb.mass: unknown key; allowed: gain_rel, model_mass_rel, "):
        load_study(p)
    p.write_text(p.read_text().replace("mass = 0.1", "model_mass_rel = 1.5"))
    with pytest.raises(ScenarioError, match="s.toml: perturb.model_mass_rel: must be less than 1, got 1.5$"):
        load_study(p)


def _count(db: Path) -> int:
    try:
        with sqlite3.connect(str(db), timeout=5) as con:
            return con.execute("SELECT COUNT(*) FROM results").fetchone()[0]
    except sqlite3.Error:
        return 0


def test_kill_9_and_restart_loses_and_duplicates_nothing(fmu_dir, tmp_path):
    # margin: results reach the store in batches (BatchWriter, <= 0.25 s apart); many runs left at the kill
    n = 60
    study = write_study(tmp_path / "k.toml", runs=n, horizon=0.3, name="killme")
    cmd = [sys.executable, "-m", "harness", "mc", str(study), "--no-build", "--out", str(fmu_dir),
           "--reports", str(tmp_path / "r"), "--workers", "2"]
    db = tmp_path / "r" / "killme" / "results.sqlite"
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 300
    rng = np.random.default_rng()
    kill_after = int(rng.integers(1, 6))                     # a random point of the study
    pause = float(rng.uniform(0.0, 0.3))
    print(f"killing after {kill_after} results + {pause:.2f} s")
    while _count(db) < kill_after and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(pause)
    assert proc.poll() is None, "the study finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = _count(db)
    assert kill_after <= partial < n
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    got = pd.read_csv(tmp_path / "r" / "killme" / "results.csv")
    assert sorted(got["run_id"]) == list(range(n))             # none lost, none twice
    ref = run_study(small_spec(runs=n, name="killme"), fmu_dir, tmp_path / "ref", workers=2)
    want = pd.read_csv(ref.folder / "results.csv")
    pd.testing.assert_frame_equal(got[COMPARE], want[COMPARE])


def test_dask_cluster_gives_the_same_results(fmu_dir, dask_cluster, local_results, tmp_path):
    _, local = local_results
    res = run_study(small_spec(), fmu_dir, tmp_path, scheduler=dask_cluster)
    got = pd.read_csv(res.folder / "results.csv")
    pd.testing.assert_frame_equal(local[COMPARE], got[COMPARE])
    assert got["pid"].nunique() == 2                            # one sandbox per Dask worker, both used


def test_progress_lines_when_not_a_terminal(fmu_dir, tmp_path):
    study = write_study(tmp_path / "p.toml", runs=2, horizon=0.05, name="prog")
    proc = subprocess.run([sys.executable, "-m", "harness", "mc", str(study), "--no-build", "--out", str(fmu_dir),
                           "--reports", str(tmp_path / "r"), "--workers", "1"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = [l for l in proc.stderr.splitlines() if l.startswith("progress:")]
    assert lines and "2/2 runs" in lines[-1] and "runs/s" in lines[-1] and "\r" not in proc.stderr


def test_lockstep_batches_give_the_same_results(fmu_dir, local_results, tmp_path):
    """The interpreted law in lockstep batches of 4 (the vectorised law: the same to 1e-6) and the
    compiled law in tasks of 4 runs one after another (the same to the bit) against one run per
    task (the compiled law, as the study runs by default)."""
    _, single = local_results
    from harness.studies.montecarlo import ResultStore, batchable

    def results(spec):
        res = run_study(spec, fmu_dir, tmp_path, workers=2, write_html=False)
        st = ResultStore(res.folder / "results.sqlite")
        try:
            return st.results()[COMPARE].reset_index(drop=True)
        finally:
            st.close()

    lock = small_spec(batch_size=4, name="lockstep")
    lock = replace(lock, base=replace(lock.base, law_mode="interpreted"))
    tasks = small_spec(batch_size=4, name="tasks")
    assert batchable(lock) and not batchable(tasks)
    want = single[COMPARE].reset_index(drop=True)
    pd.testing.assert_frame_equal(want, results(lock), check_dtype=False, rtol=1e-6)
    pd.testing.assert_frame_equal(want, results(tasks), check_dtype=False, check_exact=True)


def test_tasks_taper_off_so_that_workers_finish_together():
    """Runs one after another go in tasks that shrink towards the end (down to one run), each
    run once and in order; a lockstep batch, whose size sets its numbers, keeps it."""
    from harness.studies.montecarlo import _chunks

    ids = list(range(200))
    tasks = small_spec(runs=200, batch_size=10, name="tasks")
    for workers in (2, 3, 8):
        got = _chunks(tasks, ids, workers)
        assert [i for c in got for i in c] == ids
        sizes = [len(c) for c in got]
        assert max(sizes) == 10 and sizes[-1] == 1 and sizes == sorted(sizes, reverse=True)
        done = 0
        for c in got:                   # no task is more than a 2 * workers-th of what is left
            assert len(c) <= max(1, -(-(200 - done) // (2 * workers)))
            done += len(c)
    assert _chunks(tasks, ids, 1) == [ids[i:i + 10] for i in range(0, 200, 10)]
    lock = small_spec(runs=200, batch_size=10, name="lockstep")
    lock = replace(lock, base=replace(lock.base, law_mode="interpreted"))
    assert _chunks(lock, ids, 2) == [ids[i:i + 10] for i in range(0, 200, 10)]


# ---- the store as a table: real columns, parquet --------------------------------------------
def test_store_has_a_typed_column_per_field_that_sqlite_can_query(local_results):
    """sqlite3 alone (no bench code) reads the verdicts and metrics as numbers, and pandas reads
    the same table; both agree with results.csv."""
    res, df = local_results
    db = res.folder / "results.sqlite"
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as con:
        types = {r[1]: r[2] for r in con.execute("PRAGMA table_info(results)")}
        assert types["m1.metric"] == "REAL" and types["m1.pass"] == "INTEGER" and types["status"] == "TEXT"
        rows = con.execute('SELECT run_id, "m1.pass", "m1.metric", passed FROM results ORDER BY run_id').fetchall()
        q0 = dict(con.execute("SELECT run_id, q0_2 FROM samples").fetchall())
    assert [r[0] for r in rows] == list(range(6))
    for (rid, p, metric, passed), (_, want) in zip(rows, df.sort_values("run_id").iterrows()):
        assert p == int(bool(want["m1.pass"])) and passed == int(bool(want["passed"]))
        assert isinstance(metric, float) and metric == pytest.approx(want["m1.metric"], rel=1e-12)
    assert q0 == pytest.approx(dict(zip(pd.read_csv(res.folder / "samples.csv")["run_id"],
                                        pd.read_csv(res.folder / "samples.csv")["q0_2"])), rel=1e-12)
    with sqlite3.connect(str(db)) as con:
        via_pandas = pd.read_sql_query('SELECT run_id, "m1.metric" FROM results ORDER BY run_id', con)
    assert via_pandas["m1.metric"].tolist() == [r[2] for r in rows]


def test_store_gives_back_the_types_it_was_given_and_converts_the_old_layout(tmp_path):
    import json

    from harness.studies.montecarlo import ResultStore

    rows = [({"run_id": 0, "q0_1": 0.5, "tries": 1}, {"run_id": 0, "status": "ok", "m1.pass": True, "wall_s": None,
                                                       "m1.metric": 1e-5, "passed": True}),
            ({"run_id": 1, "q0_1": -0.25, "tries": 3}, {"run_id": 1, "status": "failed", "m1.pass": False,
                                                        "wall_s": 2.5, "m1.metric": None, "passed": False,
                                                        "extra.note": "only here"})]
    st = ResultStore(tmp_path / "new.sqlite")
    st.add_many(rows)
    res, smp = st.results(), st.samples()
    st.close()
    assert res["m1.pass"].tolist() == [True, False] and res["passed"].dtype == bool
    assert smp["tries"].tolist() == [1, 3] and smp["q0_1"].tolist() == [0.5, -0.25]
    assert res["wall_s"].isna().tolist() == [True, False] and res["extra.note"].tolist()[1] == "only here"
    # a store written by the JSON-row layout of earlier versions: converted on open, nothing lost
    old = tmp_path / "old.sqlite"
    with sqlite3.connect(str(old)) as con:
        con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT)")
        con.execute("INSERT INTO meta VALUES ('spec', 'x')")
        con.execute("CREATE TABLE samples (run_id INTEGER PRIMARY KEY, row TEXT)")
        con.execute("CREATE TABLE results (run_id INTEGER PRIMARY KEY, passed INTEGER, row TEXT)")
        for smp_row, res_row in rows:
            con.execute("INSERT INTO samples VALUES (?, ?)", (smp_row["run_id"], json.dumps(smp_row)))
            con.execute("INSERT INTO results VALUES (?, ?, ?)", (res_row["run_id"], int(res_row["passed"]),
                                                                   json.dumps(res_row)))
    st = ResultStore(old)
    pd.testing.assert_frame_equal(st.results()[res.columns], res)
    pd.testing.assert_frame_equal(st.samples()[smp.columns], smp)
    assert st.done() == {0, 1} and st.counts() == (2, 1)
    st.check_meta("spec", "x")                              # the study's key survived the conversion
    st.close()


def test_mc_exports_parquet(fmu_dir, tmp_path):
    """`mc --export parquet --export npz` writes the two tables in each format; they read back equal
    to the store."""
    from harness.studies.montecarlo import ResultStore

    study = write_study(tmp_path / "s.toml", runs=3)
    p = subprocess.run([sys.executable, "-m", "harness", "mc", str(study), "--no-build", "--out", str(fmu_dir),
                        "--reports", str(tmp_path / "r"), "--workers", "1", "--no-report", "--export", "parquet",
                        "--export", "npz"],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert p.returncode == 0, p.stderr
    folder = tmp_path / "r" / "small"
    st = ResultStore(folder / "results.sqlite")
    want_res, want_smp = st.results(), st.samples()
    st.close()
    assert len(want_res) == 3
    pd.testing.assert_frame_equal(pd.read_parquet(folder / "results.parquet"), want_res)
    pd.testing.assert_frame_equal(pd.read_parquet(folder / "samples.parquet"), want_smp)
    assert f"wrote {folder / 'results.parquet'}" in p.stderr
    with np.load(folder / "results.npz", allow_pickle=False) as z:        # the npz exporter of the same table
        assert list(z.files) == list(want_res.columns)
        for col in want_res.columns:
            if z[col].dtype.kind in "biuf":          # numbers, and numbers with missing values (NaN)
                assert np.array_equal(z[col], pd.to_numeric(want_res[col]).to_numpy(dtype=float), equal_nan=True), col
            else:
                assert list(z[col]) == list(want_res[col].astype(str)), col


def test_a_study_of_long_runs_is_never_silent(fmu_dir, monkeypatch):
    # issue 29: no command silent for more than 10 s; the local pool polls every 2 s and a study
    # with no run finished says where it is (Progress.tick prints after 8 s without a line). The
    # poll is made shorter than the run (a sandbox starts and runs 3 s in about 1 s since issue 30)
    import io

    from harness.studies import montecarlo
    from harness.studies.montecarlo import _run_local
    from harness.studies.progress import Progress

    monkeypatch.setattr(montecarlo, "POLL_S", 0.05)
    spec = small_spec(runs=1, horizon=3.0, name="long")
    beats, got = [], []
    _run_local(spec, [0], fmu_dir, 1, None, lambda smp, res: got.append(res), heartbeat=lambda: beats.append(1))
    assert len(got) == 1 and beats                      # the run took more than one poll, and it was heard
    out = io.StringIO()
    p = Progress(3, stream=out, label="long")
    p.tick(quiet_s=60.0)
    assert out.getvalue() == ""                         # not yet quiet long enough
    p.tick(quiet_s=0.0)
    assert out.getvalue().startswith("progress: long: 0/3 runs")

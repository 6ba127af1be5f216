#!/usr/bin/env python3
"""A 100,000-run study on a 2-worker Dask cluster on 127.0.0.1, killed and resumed.

    python benchmarks/bench_dask_100k.py [--runs 100000] [--horizon 0.002] [--kill-at 0.3]

The study (eq 5, short horizon, the Euclidean set so that sampling does not dominate) runs
through ``python -m harness mc --scheduler``; at ``--kill-at`` of the runs the master is
killed with SIGKILL and the same command is started again. Measured from /proc once a
second: the resident memory of the master and of the two workers with their sandbox
processes (the scheduler is not counted). At the end the store must hold every run exactly once.
Results go into ``benchmarks/results.json`` under ``"dask_100k"``.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _tree(pid: int) -> list[int]:
    """pid and all its descendants."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            kids = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            kids = []
        todo.extend(int(k) for k in kids)
    return out


def _rss_mb(pids) -> float:
    import psutil

    total = 0
    for p in pids:
        try:
            total += psutil.Process(p).memory_info().rss
        except (psutil.Error, OSError):
            pass
    return total / 2**20


def _count(db: Path) -> tuple[int, int]:
    try:
        with sqlite3.connect(str(db), timeout=10) as con:
            n, u = con.execute("SELECT COUNT(*), COUNT(DISTINCT run_id) FROM results").fetchone()
            return int(n), int(u)
    except sqlite3.Error:
        return 0, 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100_000)
    ap.add_argument("--horizon", type=float, default=0.002)
    ap.add_argument("--kill-at", type=float, default=0.3)
    ap.add_argument("--fmus", default=str(ROOT / "fmus"))
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "tests"))
    from dask_helpers import dask_cluster

    tmp = Path(tempfile.mkdtemp(prefix="bench-100k-"))
    scen = tmp / "scen.toml"
    scen.write_text((ROOT / "scenarios" / "handwriting_eq5.toml").read_text().replace(
        "horizon = 5.0", f"horizon = {args.horizon}"))
    study = tmp / "big.toml"
    study.write_text(f'name = "big"\nscenario = "{scen}"\nruns = {args.runs}\nseed = 5\n'
                     f'[sampling]\nset = "euclidean"\nr = 0.1\ndelta = 0.2\n[execution]\nbatch_size = 16\n'
                     f'[gate]\nmax_fail_fraction = 1.0\n')
    db = tmp / "r" / "big" / "results.sqlite"
    logs = tmp / "logs"
    logs.mkdir()
    res: dict = {"runs": args.runs, "horizon_s": args.horizon, "kill_at": args.kill_at}
    with dask_cluster(logs) as (addr, workers):
        cmd = [sys.executable, "-m", "harness", "mc", str(study), "--no-build", "--out", args.fmus,
               "--reports", str(tmp / "r"), "--scheduler", addr, "--no-report"]
        samples: list[tuple[float, float, float, float]] = []
        t_start = time.monotonic()
        phases = []
        killed = False
        for phase in ("first", "resumed"):
            t0 = time.monotonic()
            n0 = _count(db)[0]
            proc = subprocess.Popen(cmd, cwd=ROOT, stdout=open(logs / f"{phase}.out", "w"),
                                    stderr=open(logs / f"{phase}.err", "w"), start_new_session=True)
            while proc.poll() is None:
                n, _ = _count(db)
                wpids = [q for w in workers for q in _tree(w.pid)]
                samples.append((time.monotonic() - t_start, _rss_mb([proc.pid]), _rss_mb(wpids), n))
                if phase == "first" and not killed and n >= args.kill_at * args.runs:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
                    killed = True
                    break
                time.sleep(1.0)
            rc = proc.wait()
            n1 = _count(db)[0]
            phases.append({"phase": phase, "wall_s": time.monotonic() - t0, "runs_stored": n1 - n0,
                           "exit": rc, "runs_per_s": (n1 - n0) / (time.monotonic() - t0)})
            if phase == "resumed" and rc != 0:
                print((logs / "resumed.err").read_text()[-2000:], file=sys.stderr)
        n, unique = _count(db)
    mem_total = [m + w for _, m, w, _ in samples]
    k = len(samples)
    res.update({
        "phases": phases,
        "stored": n, "unique": unique, "nothing_lost_or_twice": n == unique == args.runs,
        "peak_mb_master_and_workers": max(mem_total) if mem_total else None,
        "peak_mb_master": max(m for _, m, _, _ in samples) if samples else None,
        "peak_mb_workers_with_sandboxes": max(w for _, _, w, _ in samples) if samples else None,
        "rss_mb_master_and_workers_at_10pct_of_samples": mem_total[k // 10] if k > 10 else None,
        "rss_mb_master_and_workers_at_90pct_of_samples": mem_total[9 * k // 10] if k > 10 else None,
        "runs_per_s_overall": args.runs / sum(p["wall_s"] for p in phases),
    })
    print(json.dumps(res, indent=2))
    path = ROOT / "benchmarks" / "results.json"
    allres = json.loads(path.read_text()) if path.exists() else {}
    allres["dask_100k"] = res
    path.write_text(json.dumps(allres, indent=2) + "\n")
    return 0 if res["nothing_lost_or_twice"] else 1


if __name__ == "__main__":
    sys.exit(main())

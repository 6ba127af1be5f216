#!/usr/bin/env python3
"""mc_eq5 on one and two local workers and on a 2-worker Dask cluster, side by side.

    python benchmarks/bench_mc.py [--runs 1000] [--runs-one-worker 300] [--law fmu|python]

The study is ``studies/mc_eq5.toml`` (the theorem's sets, 5 s, every check), run with the
controller FMU ``HandwritingEq5`` (the compiled closed loop) or, with ``--law python``, with
the Python law as shipped (compiled without asking since issue 30: the same loop, in tasks of
``batch_size`` runs). One worker runs a subset (its rate is per run, so a
subset gives it); the others run the whole study. The goal of issue 14: wall time per run
at most 1.4 x the limit's per-run time (50,000 doSteps from C, ``bench_cosim.py``) divided
by the number of workers, the limit measured at the start of the same sitting. Results go
into ``benchmarks/results.json`` under ``"mc_eq5"``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "benchmarks"))


def main() -> int:
    import bench_cosim as bc
    from dask_helpers import dask_cluster

    from harness.studies.montecarlo import load_study

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--runs-one-worker", type=int, default=300)
    ap.add_argument("--law", choices=("fmu", "python"), default="fmu")
    ap.add_argument("--fmus", default=str(ROOT / "fmus"))
    args = ap.parse_args()
    spec = load_study(ROOT / "studies" / "mc_eq5.toml")
    if args.law == "fmu":
        spec = replace(spec, base=replace(spec.base, controller_fmu="HandwritingEq5"))
    tmp = Path(tempfile.mkdtemp(prefix="bench-mc-"))
    out: dict = {"law": args.law, "study": "mc_eq5", "cpus": os.cpu_count()}

    def one(label, runs, **kw):
        sp = replace(spec, name=label.replace(" ", "_").replace(",", ""), runs=runs)
        wall, df = bc.timed_study(sp, Path(args.fmus), tmp, **kw)
        ok = int((df["status"] == "ok").sum())
        out[label] = {"runs": runs, "wall_s": wall, "s_per_run": wall / runs, "runs_ok": ok,
                      "runs_passing_every_check": int(df["passed"].sum()),
                      "worker_s_per_run_median": float(df["wall_s"].median())}
        print(label, json.dumps(out[label]), flush=True)

    # the limit of this sitting: the default run's inputs replayed into the plant's doStep from C
    from harness.fmi.fmu import FMU
    from harness.sim.cosim import bind, simulate

    s = spec.base
    plant = Path(args.fmus) / "fmi2" / "HandwritingRobot.fmu"
    with FMU(plant) as fmu:
        inst = fmu.instantiate("CS")
        ctl = s.make_controller()
        b = bind(fmu, ctl)
        r = simulate(inst, ctl, b, horizon=s.horizon, h=s.step, start_values=s.start_values(), tolerance=s.tolerance,
                     record_every=1)
        u_vrs = fmu.vrs(ctl.writes)
        inst.free()
    inputs = r.inputs[:round(s.horizon / s.step)]
    limits = [bc.limit(plant, inputs, s.step, s.tolerance, u_vrs) for _ in range(3)]
    one("1 worker", args.runs_one_worker, workers=1)
    one("2 workers", args.runs, workers=2)
    with dask_cluster(tmp) as (addr, _):
        one("Dask, 2 workers", args.runs, scheduler=addr)
    out["ratios"] = {"2 workers / 1 worker": out["1 worker"]["s_per_run"] / out["2 workers"]["s_per_run"],
                     "Dask 2 workers / 1 worker": out["1 worker"]["s_per_run"] / out["Dask, 2 workers"]["s_per_run"]}
    per_run_limit = min(limits) / len(inputs) * round(spec.base.horizon / spec.base.step)
    out["limit_s_per_run"] = per_run_limit
    out["limit_us_per_step"] = 1e6 * min(limits) / len(inputs)
    for label in ("2 workers", "Dask, 2 workers"):
        out["ratios"][f"{label}: s per run / (limit per run / 2)"] = out[label]["s_per_run"] / (per_run_limit / 2)
    path = ROOT / "benchmarks" / "results.json"
    allres = json.loads(path.read_text()) if path.exists() else {}
    print(json.dumps(out, indent=2))
    allres[f"mc_eq5_{args.law}"] = out
    path.write_text(json.dumps(allres, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

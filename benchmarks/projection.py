"""Is the m1 check's projection honest? (issue 25)

Runs mc_eq5 (the theorem's sets, a seed of its own) with a short ``max_horizon``, so that runs
that have not settled there are judged by their tail: "inconclusive: converging, projected to
settle at t ≈ T_p". Each such run is then simulated again over ``LONG × T_p`` and its real
settle time T_s read from the m1 check; the projection holds when T_s ≤ 1.5 T_p.

    python benchmarks/projection.py [RUNS] [SEED] [MAX_HORIZON]

Writes ``benchmarks/projection.json`` and ``benchmarks/projection.svg`` (T_s against T_p).
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
LONG = 2.0          #: the re-run lasts this many times the projected settle time


def _settle(args):
    fmu_dir, spec, row, t_p = args
    from harness.checks import thresholds_for
    from harness.studies.montecarlo import scenario_of
    from harness.studies.runner import Runner
    from harness.systems.handwriting import checks as hw

    s = scenario_of(spec, row)
    n = int(np.ceil(LONG * t_p / (s.step * s.record_every)))
    long = replace(s, horizon=n * s.step * s.record_every, max_horizon=None)
    with Runner(fmu_dir) as runner:
        r = runner.run(long)
    m1 = hw.m1(r, long, thresholds_for(long))
    return int(row["run_id"]), t_p, float(m1.details.get("settle_s", np.inf)), m1.verdict


def main(runs: int = 200, seed: int = 4242, max_horizon: float = 5.0) -> dict:
    from harness.studies.mcreport import outcomes
    from harness.studies.montecarlo import ResultStore, load_study, run_study
    from harness.toolchain.build import build_model

    spec = load_study(ROOT / "studies" / "mc_eq5.toml")
    spec = replace(spec, name="projection", runs=runs, seed=seed, base=replace(spec.base, max_horizon=max_horizon))
    work = Path(tempfile.mkdtemp(prefix="projection-"))
    build_model(ROOT / "models" / "HandwritingRobot.mo", work / "fmus")
    t0 = time.monotonic()
    out = run_study(spec, work / "fmus", work / "reports", write_html=False)
    store = ResultStore(out.folder / "results.sqlite")
    res, smp = store.results(), store.samples()
    store.close()
    m1 = outcomes(res, "m1.")
    conv = res[(m1 == "inconclusive") & res["m1.message"].str.contains("converging")]
    rows = smp.set_index("run_id").loc[conv["run_id"]].reset_index().to_dict("records")
    tasks = [(work / "fmus", spec, row, float(tp)) for row, tp in zip(rows, conv["m1.projected_settle_s"])]
    with ProcessPoolExecutor(2) as pool:
        got = list(pool.map(_settle, tasks))
    ratio = np.array([ts / tp for _, tp, ts, _ in got])
    summary = {"runs": runs, "seed": seed, "max_horizon_s": max_horizon,
               "m1": {k: int((m1 == k).sum()) for k in ("pass", "fail", "inconclusive")},
               "converging": len(got), "settled_by_projection": int((ratio <= 1.0).sum()),
               "settled_within_1.5x": int((ratio <= 1.5).sum()),
               "ratio_settle_over_projected": {"min": float(ratio.min()) if len(ratio) else None,
                                               "median": float(np.median(ratio)) if len(ratio) else None,
                                               "max": float(ratio.max()) if len(ratio) else None},
               "wall_s": time.monotonic() - t0,
               "runs_detail": [{"run_id": i, "projected_s": tp, "settle_s": ts, "verdict": v} for i, tp, ts, v in got]}
    (ROOT / "benchmarks" / "projection.json").write_text(json.dumps(summary, indent=2))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    tp = np.array([g[1] for g in got])
    ts = np.array([g[2] for g in got])
    ax.scatter(tp, ts, s=12, c="#4477aa")
    lim = [0, max(tp.max(), ts[np.isfinite(ts)].max()) * 1.1] if len(tp) else [0, 1]
    ax.plot(lim, lim, "k-", lw=0.8, label="settled at the projection")
    ax.plot(lim, [1.5 * v for v in lim], "r--", lw=0.8, label="1.5 × the projection")
    ax.set_xlabel("projected settle time at max_horizon [s]")
    ax.set_ylabel("settle time of the long run [s]")
    ax.set_title(f"mc_eq5, {runs} runs, seed {seed}, max_horizon {max_horizon:g} s")
    ax.legend()
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(ROOT / "benchmarks" / "projection.svg")
    print(json.dumps({k: v for k, v in summary.items() if k != "runs_detail"}, indent=2))
    return summary


if __name__ == "__main__":
    a = sys.argv[1:]
    main(int(a[0]) if a else 200, int(a[1]) if len(a) > 1 else 4242, float(a[2]) if len(a) > 2 else 5.0)

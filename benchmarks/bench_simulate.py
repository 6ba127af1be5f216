#!/usr/bin/env python3
"""Open-loop simulation of a foreign FMU: the bench's ``simulate`` beside FMPy's ``simulate_fmu``,
same FMU, same settings, in one process and sitting, alternating repetitions (the machines are
noisy; the minimum of each is reported).

    python benchmarks/bench_simulate.py [--steps 200000] [--repeat 3] [--fmu PATH ...]

Default FMUs: the Reference FMUs' VanDerPol (FMI 2.0 and 3.0, Co-Simulation, the FMU's own
fixed-step solver) from ``../shared/reference-fmus``, and their Feedthrough driven by an input
table (a ramp and a jump, one Float64 input, one Float64 output recorded). Results go to
``benchmarks/simulate.json``.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from harness.fmi.simulation import simulate_fmu  # noqa: E402

REFERENCE = ROOT.parent / "shared" / "reference-fmus"


def bench(path: Path, steps: int, repeat: int, with_inputs: bool = False) -> dict:
    import fmpy
    import numpy as np

    md = fmpy.read_model_description(str(path))
    h = 1e-4
    stop = steps * h
    kw: dict = {}
    if with_inputs:          # a ramp, a jump on a communication point, a ramp
        table = np.array([(0.0, 0.0), (0.5 * stop, 1.0), (0.5 * stop, -1.0), (stop, 2.0)],
                         dtype=[("time", np.float64), ("Float64_continuous_input", np.float64)])
        kw = {"inputs": table, "outputs": ["Float64_continuous_output"]}
    ours, theirs = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = simulate_fmu(path, "CS", start_time=0.0, stop_time=stop, step=h, **kw)
        ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        f = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", start_time=0.0, stop_time=stop, step_size=h,
                              output_interval=h, input=kw.get("inputs"), output=kw.get("outputs"))
        theirs.append(time.perf_counter() - t0)
    n_ours, n_theirs = len(r.t), len(f)
    return {"fmu": str(path.relative_to(ROOT.parent)) if REFERENCE in path.parents else str(path),
            "fmi_version": md.fmiVersion, "steps": steps, "rows": [n_ours, n_theirs], "input_table": with_inputs,
            "bench_s": min(ours), "fmpy_s": min(theirs), "ratio": min(ours) / min(theirs)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--fmu", action="append", type=Path)
    args = ap.parse_args()
    fmus = [(p, False) for p in args.fmu] if args.fmu else [
        (REFERENCE / "fmi2" / "VanDerPol.fmu", False), (REFERENCE / "fmi3" / "VanDerPol.fmu", False),
        (REFERENCE / "fmi2" / "Feedthrough.fmu", True), (REFERENCE / "fmi3" / "Feedthrough.fmu", True)]
    rows = []
    for p, with_inputs in fmus:
        row = bench(p, args.steps, args.repeat, with_inputs)
        rows.append(row)
        print(f"{row['fmu']} (FMI {row['fmi_version']}){' with an input table' if with_inputs else ''}, "
              f"{row['steps']:,} steps: bench {row['bench_s']:.2f} s, "
              f"FMPy {row['fmpy_s']:.2f} s, ratio {row['ratio']:.2f}", flush=True)
    out = ROOT / "benchmarks" / "simulate.json"
    out.write_text(json.dumps({"machine": platform.platform(), "python": platform.python_version(),
                               "when": time.strftime("%Y-%m-%d %H:%M"), "runs": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

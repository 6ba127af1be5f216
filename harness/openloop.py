"""Open-loop simulation of an FMU over its DefaultExperiment, inputs at their start values."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .fmu import FMU


def run_open_loop(fmu_path: Path, out_dir: Path, kind: str = "CS") -> Path:
    """Simulate ``fmu_path`` with constant inputs and write its outputs as CSV."""
    import pandas as pd

    with FMU(fmu_path) as fmu:
        de = fmu.default_experiment
        t0 = float(de.startTime or 0.0) if de else 0.0
        t1 = float(de.stopTime or 1.0) if de else 1.0
        h = float(de.stepSize or (t1 - t0) / 500) if de else (t1 - t0) / 500
        tol = float(de.tolerance) if de and de.tolerance else None
        inst = fmu.instantiate(kind)
        try:
            inst.setup(start_time=t0, tolerance=tol)
            names = fmu.outputs
            vrs = fmu.vrs(names)
            n = int(round((t1 - t0) / h))
            rows = np.empty((n + 1, len(names) + 1))
            rows[0] = [t0, *inst.get(vrs)]
            for k in range(n):
                t = t0 + k * h
                inst.do_step(t, h)
                rows[k + 1] = [t0 + (k + 1) * h, *inst.get(vrs)]
        finally:
            inst.free()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{fmu.name}.fmi{fmu.fmi_version}.{kind}.csv"
    pd.DataFrame(rows, columns=["time", *names]).to_csv(path, index=False)
    return path

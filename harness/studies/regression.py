"""Regression against stored trajectories: ``verify --baseline DIR`` and ``verify --accept``.

A baseline is a folder with one CSV per run (``<run>.csv``: time and every recorded signal,
the bench's own run CSV) and ``baseline.json`` (which runs, when, by what). Each run of a
study is compared signal by signal within a tolerance tube and by NRMSE (:mod:`harness.fmi.compare`,
thresholds ``regression.abs``, ``regression.rel``, ``regression.time_shift``,
``regression.nrmse``). The result is one ``regression`` check per run beside the physics
checks, with a verdict per signal (in the JUnit file as ``regression[<signal>]`` testcases,
in the HTML report as a table).
"""
from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from harness.base.csvout import read_csv, write_csv
from harness.checks import CheckResult
from harness.fmi.compare import Tolerance, compare_table
from harness.report.verification import RunRecord, safe_name

__all__ = ["accept", "compare_records", "regression_check"]


def accept(records: list[RunRecord], folder: Path) -> Path:
    """Write the runs of ``records`` as the baseline in ``folder``; returns ``baseline.json``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    runs = {}
    for rec in records:
        if not rec.result.ok:
            raise ValueError(f"run {rec.scenario.name!r} failed ({rec.result.reason}): a failed run is no baseline")
        fname = f"{safe_name(rec.scenario.name)}.csv"
        tmp = folder / f".{fname}.partial"
        write_csv(rec.result.to_dataframe(), tmp, index=False, float_format="%.17g")
        tmp.replace(folder / fname)
        runs[rec.scenario.name] = fname
    meta = folder / "baseline.json"
    meta.write_text(json.dumps({"runs": runs, "accepted": time.strftime("%Y-%m-%dT%H:%M:%S%z")}, indent=1))
    return meta


def regression_check(rec: RunRecord, folder: Path, th: dict) -> CheckResult:
    """The ``regression`` check of one run against ``folder``."""
    tol = Tolerance(abs=th.get("regression.abs", 1e-9), rel=th.get("regression.rel", 1e-4),
                    time_shift=th.get("regression.time_shift", 0.0), nrmse=th.get("regression.nrmse"))
    path = Path(folder) / f"{safe_name(rec.scenario.name)}.csv"
    thr = tol.rel
    if not path.exists():
        return CheckResult("regression", False, np.inf, thr, message=f"no baseline for this run ({path})")
    base = read_csv(path)
    if not rec.result.ok or len(rec.result.t) == 0:
        return CheckResult("regression", False, np.inf, thr, message=f"the run failed: {rec.result.reason}")
    names = [c for c in base.columns if c != "time"]
    cmp = compare_table(base["time"].to_numpy(), {n: base[n].to_numpy() for n in names}, rec.result.t,
                        rec.result, names, tol)
    bad = [c for c in cmp if not c.passed]
    worst = max(cmp, key=lambda c: (c.max_violation, c.nrmse)) if cmp else None
    metric = max((c.nrmse for c in cmp), default=0.0)
    msg = (f"{len(bad)} of {len(cmp)} signals leave the baseline: "
           + "; ".join(f"{c.name}: {c.message}" for c in bad[:4])
           if bad else f"{len(cmp)} signals within the baseline tube (worst NRMSE {metric:.3g}, signal "
              f"{worst.name if worst else '-'})")
    return CheckResult("regression", not bad, metric, tol.nrmse if tol.nrmse is not None else thr,
                       where=min((c.first_outside for c in bad if c.first_outside is not None), default=None),
                       message=msg, details={"signals": [c.to_dict() for c in cmp], "baseline": str(path)})


def compare_records(records: list[RunRecord], folder: Path, thresholds_of) -> list[RunRecord]:
    """``records`` with a ``regression`` check appended (``thresholds_of(scenario) -> dict``)."""
    return [replace(r, checks=r.checks + (regression_check(r, folder, thresholds_of(r.scenario)),)) for r in records]

"""Verification studies: run scenarios, check every run, write the report."""
from __future__ import annotations

from pathlib import Path

from .checks import handwriting_checks, thresholds_for
from .report import RunRecord, StudyReport, write_report
from .scenario import Scenario, load_scenario
from .study import Run, Runner


def check_runs(runs: list[Run], runner: Runner, overrides: dict | None = None,
               stability: bool = True) -> list[RunRecord]:
    out = []
    for run in runs:
        s = run.scenario
        th = thresholds_for(s, overrides)
        fmu = runner.fmu(s.model, s.fmi_version) if stability else None
        out.append(RunRecord(s, run.result, tuple(handwriting_checks(run.result, s, th, fmu))))
    return out


def verify(name: str, scenarios: list[Scenario], fmu_dir: Path, out_dir: Path,
           overrides: dict | None = None, description: str = "") -> StudyReport:
    """Run every scenario (sweeps expanded), check each run and write ``out_dir/name``."""
    with Runner(fmu_dir) as runner:
        runs = [run for s in scenarios for run in runner.run_all(s)]
        records = check_runs(runs, runner, overrides)
    rep = StudyReport(name=name, description=description or "; ".join(s.description or s.name for s in scenarios),
                      runs=records, thresholds=thresholds_for(None, overrides))
    write_report(rep, Path(out_dir) / name)
    return rep


def load_all(paths) -> list[Scenario]:
    return [load_scenario(p) for p in paths]

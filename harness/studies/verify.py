"""Verification studies: run scenarios, check every run, write the report."""
from __future__ import annotations

import os
import typing
from collections.abc import Callable, Iterable
from typing import TextIO

if typing.TYPE_CHECKING:
    from harness.studies.sandbox import Box

import typing
from pathlib import Path

import numpy as np

from harness.base.ownership import check_folder, check_name
from harness.checks import run_checks, thresholds_for
from harness.report.verification import RunRecord, StudyReport, write_report
from harness.sim.cosim import RunResult
from harness.spec.registry import load_scenario
from harness.spec.scenario import ScenarioBase
from harness.studies import regression
from harness.studies.lock import StudyLock
from harness.studies.progress import TIMEOUT_S, Progress, RunWatch
from harness.studies.runner import Run, Runner
from harness.studies.sandbox import Box, Sandbox
from harness.toolchain.lawcache import compiled_law

__all__ = ["check_runs", "verify", "load_all", "TIMEOUT_S"]


def check_runs(runs: list[Run], runner: Runner, overrides: dict | None = None,
               stability: bool = True) -> list[RunRecord]:
    """Check each run; one that has not settled is continued up to its ``max_horizon``
    (:meth:`~harness.studies.runner.Runner.run_checked`), and its record holds the continued run."""
    out = []
    for run in runs:
        s = run.scenario
        r, checks = runner.run_checked(s, thresholds_for(s, overrides), run.result, stability=stability)
        out.append(RunRecord(s, r, tuple(checks)))
    return out


def _watch(timeout_s: float, stream: TextIO | None) -> Callable[[ScenarioBase], RunWatch]:
    """The watch of each run: its wall-clock limit and its progress in simulated time."""
    return lambda s: RunWatch(s.name, 0.0, s.horizon, timeout_s, stream, what="verify --timeout")


def _isolated(runner: Runner, s: ScenarioBase, overrides: dict | None, timeout_s: float = TIMEOUT_S) -> RunRecord:
    runner.watch = _watch(timeout_s, None)
    return check_runs([Run(s, runner.run(s))], runner, overrides)[0]


def _crashed(s: ScenarioBase, reason: str, overrides: dict | None) -> RunRecord:

    r = RunResult(t=np.zeros(0), names=(), values=np.zeros((0, 0)), inputs=np.zeros((0, 0)), input_names=(),
                  signals=np.zeros((0, 0)), signal_names=(), status="failed", reason=reason)
    th = thresholds_for(s, overrides)
    return RunRecord(s, r, tuple(run_checks(r, s, th, linearizer=lambda *a: None)))


def verify(name: str, scenarios: list[ScenarioBase], fmu_dir: Path, out_dir: Path,
           overrides: dict | None = None, description: str = "", isolate: bool | Box = False,
           timeout_s: float = TIMEOUT_S, baseline: Path | None = None, accept: bool = False,
           stream: TextIO | None = None) -> StudyReport:
    """Run every scenario (sweeps expanded), check each run and write ``out_dir/name``.

    With ``baseline`` each run is also compared with the stored trajectories there (a
    ``regression`` check per run, :mod:`harness.studies.regression`); with ``accept`` the runs are
    written there as the new baseline instead.

    With ``isolate`` (``True`` or a :class:`~harness.studies.sandbox.Box` with its limits) every
    run executes in a separate, boxed worker process (:class:`~harness.studies.sandbox.Sandbox`):
    an FMU that crashes, hangs, or reaches past its limits fails its run only, and its
    native code never runs inside this process.

    Each run has a wall-clock limit of ``timeout_s``: a run still going then ends as failed
    with that reason, and the others go on. Under ``isolate`` the worker process of a run is
    killed after ``2 timeout_s + 60`` s (its checks and a continued horizon included).

    Progress (runs done of the total, elapsed, ETA) goes to ``stream`` (default ``sys.stderr``;
    :class:`~harness.studies.progress.Progress`), and a run longer than 5 s shows its simulated
    time every 5 s (:class:`~harness.studies.progress.RunWatch`).
    """

    folder = Path(out_dir) / check_name(name, "--study")
    check_folder(folder, "verify")
    with StudyLock(folder):                     # the lock mc takes: never two writers of one folder
        return _verify(name, scenarios, fmu_dir, folder, overrides, description, isolate, timeout_s, baseline,
                       accept, stream)


def _verify(name: str, scenarios: list[ScenarioBase], fmu_dir: Path, folder: Path, overrides: dict | None,
            description: str, isolate: bool | Box, timeout_s: float, baseline: Path | None, accept: bool,
            stream: TextIO | None) -> StudyReport:
    expanded = [r for sc in scenarios for r in sc.expand()]
    progress = Progress(len(expanded), stream=stream, label=name)
    records: list[RunRecord] = []
    if isolate:

        for s in expanded:                           # the boxed children may read the law cache, not write it
            compiled_law(s)
        box = Sandbox(fmu_dir, box=isolate if isinstance(isolate, Box) else Box())
        try:
            for s in expanded:
                out = box.call(_isolated, (s, overrides, timeout_s), 2 * timeout_s + 60.0)
                records.append(typing.cast(RunRecord, out.value) if out.ok else _crashed(s, out.reason, overrides))
                progress.update(records[-1].passed)
        finally:
            box.close()
    else:
        with Runner(fmu_dir, watch=_watch(timeout_s, stream)) as runner:
            for s in expanded:                        # checked run by run, so that progress can say
                records.extend(check_runs([Run(s, runner.run(s))], runner, overrides))
                progress.update(records[-1].passed)
    if baseline is not None:

        if accept:
            regression.accept(records, baseline)
        else:
            records = regression.compare_records(records, baseline, lambda s: thresholds_for(s, overrides))
    rep = StudyReport(name=name, description=description or "; ".join(s.description or s.name for s in scenarios),
                      runs=records,
                      thresholds={k: v for s in scenarios for k, v in thresholds_for(s, overrides).items()})
    write_report(rep, folder)
    return rep


def load_all(paths: Iterable[str | os.PathLike[str]]) -> list[ScenarioBase]:
    return [load_scenario(p) for p in paths]

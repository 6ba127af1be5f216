"""The bench inside pytest: ``pytest --bench scenarios/handwriting_eq5.toml`` collects each run of
a scenario file (sweeps expanded) and each of its checks as a test item.

An item passes, fails with the check's message, or is skipped when the check is inconclusive
(its message says why); ``run`` is the run itself (it reached its horizon). Each run is
simulated once, when its first item runs, and continued like ``verify`` continues it. Items
are named ``<file>::<run>::<check>``, so ``-k``, ``-x``, ``--junitxml`` and pytest-xdist work
as for any test. Options:

``--bench``               collect the ``.toml`` scenario and study files given on the command line
``--bench-fmus DIR``      the built FMUs (default ``fmus``); a plant FMU that is missing is built
                          there from its system's model first
``--bench-threshold N=V`` a threshold override, as ``verify --threshold``
``--bench-timeout S``     the wall-clock limit of one run, as ``verify --timeout`` (300 s)
``--bench-reports DIR``   where a Monte-Carlo study's store and report go (default ``reports``);
                          a study stored there already is resumed, so its items cost nothing
``--bench-workers N``     local worker processes of a study (default: one per core)

A study file gives one item per run and check (``<study>#<i>::<check>``) and its gate
(``<study>::gate``, the failure fraction against ``[gate] max_fail_fraction``). The study runs
once, as ``mc`` runs it, when its first item runs.

Registered through the ``pytest11`` entry point of the bench's distribution.
"""
from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from harness.base.errors import BenchError, StudyLockedError
from harness.base.limits import load_toml
from harness.checks import check_names, thresholds_for
from harness.spec import registry
from harness.spec.registry import load_scenario
from harness.spec.scenario import ScenarioBase
from harness.studies.montecarlo import load_study, run_study
from harness.studies.progress import TIMEOUT_S, RunWatch
from harness.studies.runner import Runner
from harness.studies.store import ResultStore, checks_of

__all__ = ["pytest_addoption", "pytest_collect_file", "BenchFile", "BenchItem", "BenchCheckFailed"]


def pytest_addoption(parser: Any) -> None:
    group = parser.getgroup("bench", "manifold-stability bench")
    group.addoption("--bench", action="store_true", help="collect the .toml scenario files given as tests "
                    "(one item per run and check)")
    group.addoption("--bench-fmus", default="fmus", help="folder of the built FMUs (default: fmus)")
    group.addoption("--bench-threshold", action="append", default=[], metavar="NAME=VALUE",
                    help="override a threshold, as verify --threshold")
    group.addoption("--bench-reports", default="reports", help="folder of the Monte-Carlo studies' stores and "
                    "reports (default: reports); a study already stored there is resumed, not run again")
    group.addoption("--bench-workers", type=int, default=None, help="local worker processes of a Monte-Carlo "
                    "study (default: one per core)")
    group.addoption("--bench-timeout", type=float, default=TIMEOUT_S, metavar="S",
                    help=f"wall-clock limit of one run [s], as verify --timeout (default {TIMEOUT_S:g})")


def pytest_collect_file(file_path: Path, parent: Any) -> Any:
    if file_path.suffix == ".toml" and parent.config.getoption("bench"):
        return BenchFile.from_parent(parent, path=file_path)
    return None


def _overrides(config: Any) -> dict[str, float]:
    out = {}
    for item in config.getoption("bench_threshold"):
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise pytest.UsageError(f"--bench-threshold {item!r}: NAME=VALUE with a number") from None
        if not sep:
            raise pytest.UsageError(f"--bench-threshold {item!r}: NAME=VALUE")
    return out


def _build(s: ScenarioBase, fmu_dir: Path) -> None:
    """Build the plant of ``s`` into ``fmu_dir`` when it is not there (a foreign ``fmu`` is never built)."""
    fmu = s.plant_fmu(fmu_dir)
    if not s.fmu and not fmu.exists():
        sys_ = registry.of(s)
        if sys_.model_file is None:
            raise BenchError(f"{s.source}: no FMU {fmu} and system {sys_.name!r} has no model to build")
        from harness.toolchain.build import build_model  # the Modelica tool chain, only to build

        build_model(Path(sys_.model_file), fmu_dir)


class _Runs:
    """The runs of one scenario file, each simulated and checked once, on first use."""

    def __init__(self, fmu_dir: Path, overrides: dict[str, float], timeout_s: float = TIMEOUT_S) -> None:
        self.fmu_dir, self.overrides, self.timeout_s = fmu_dir, overrides, timeout_s
        self.done: dict[str, dict[str, Any]] = {}
        self.runner: Runner | None = None

    def checks(self, s: ScenarioBase) -> dict[str, Any]:
        if s.name not in self.done:
            _build(s, self.fmu_dir)
            if self.runner is None:
                self.runner = Runner(self.fmu_dir, watch=lambda s: RunWatch(
                    s.name, 0.0, s.horizon, self.timeout_s, what="--bench-timeout"))
            _, checks = self.runner.run_checked(s, thresholds_for(s, self.overrides))
            self.done[s.name] = {c.name: c for c in checks}
        return self.done[s.name]


    def close(self) -> None:
        if self.runner is not None:
            self.runner.close()
            self.runner = None


class _Study:
    """A Monte-Carlo study file, run (or resumed) once, on its first item's use."""

    def __init__(self, spec: Any, fmu_dir: Path, reports: Path, workers: int | None,
                 overrides: dict[str, float]) -> None:
        self.spec, self.fmu_dir, self.reports, self.workers, self.overrides = spec, fmu_dir, reports, workers, overrides
        self.outcome: Any = None
        self.rows: dict[int, dict[str, Any]] = {}

    def row(self, run_id: int) -> dict[str, Any]:
        if self.outcome is None:
            _build(self.spec.base, self.fmu_dir)
            # under pytest-xdist another worker may be running this study: wait for its lock, then
            # resume (every run is stored by then), for at most the study's own time limit
            deadline = time.monotonic() + self.spec.timeout_s * max(1, self.spec.runs) + 60.0
            while True:
                try:
                    self.outcome = run_study(self.spec, self.fmu_dir, self.reports, workers=self.workers,
                                             overrides=self.overrides or None)
                    break
                except StudyLockedError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.5)
            store = ResultStore(self.outcome.folder / "results.sqlite")
            try:
                self.rows = {int(r["run_id"]): r for r in store.results().to_dict("records")}
            finally:
                store.close()
        return self.rows.get(run_id, {})


class BenchFile(pytest.File):
    """A scenario file (one item per run of a sweep and check) or a Monte-Carlo study file (one
    item per run and check, and its gate)."""

    def collect(self) -> Iterator[pytest.Item]:
        try:
            if _is_study(self.path):
                yield from self._study_items()
                return
            scenario = load_scenario(self.path)
        except BenchError as exc:
            raise self.CollectError(str(exc)) from None
        runs = _Runs(Path(self.config.getoption("bench_fmus")), _overrides(self.config),
                     self.config.getoption("bench_timeout"))
        self.config.add_cleanup(runs.close)
        for s in scenario.expand():
            for name in check_names(s):
                yield BenchItem.from_parent(self, name=f"{s.name}::{name}", scenario=s, check=name, runs=runs)


    def _study_items(self) -> Iterator[pytest.Item]:
        spec = load_study(self.path)
        study = _Study(spec, Path(self.config.getoption("bench_fmus")), Path(self.config.getoption("bench_reports")),
                       self.config.getoption("bench_workers"), _overrides(self.config))
        for i in range(spec.runs):
            for name in checks_of(spec):
                yield StudyItem.from_parent(self, name=f"{spec.name}#{i}::{name}", study=study, run_id=i, check=name)
        yield GateItem.from_parent(self, name=f"{spec.name}::gate", study=study)


def _is_study(path: Path) -> bool:
    """A study file names its scenario and its number of runs (a scenario file does neither)."""
    data = load_toml(path, "bench file")
    return "scenario" in data and ("runs" in data or "sampling" in data)


def _verdict(check: str, verdict: str | None, message: str, where: str, numbers: str = "") -> None:
    """Pass, fail (raise, the message and ``numbers``) or skip an item by a check's verdict."""
    if verdict is None:
        pytest.skip(f"{check}: not run for {where}")
    elif verdict == "inconclusive":
        pytest.skip(f"inconclusive: {message}")
    elif verdict == "fail":
        raise BenchCheckFailed(f"{check} failed: {message}{numbers}")


class _Item(pytest.Item):
    """An item of a bench file: a failing check is reported by its message, without a traceback."""

    def repr_failure(self, excinfo: Any, style: Any = None) -> Any:
        return str(excinfo.value) if isinstance(excinfo.value, BenchCheckFailed) else super().repr_failure(excinfo)


class StudyItem(_Item):
    """One check of one run of a Monte-Carlo study."""

    def __init__(self, *, study: _Study, run_id: int, check: str, **kw: Any) -> None:
        super().__init__(**kw)
        self.study, self.run_id, self.check = study, run_id, check

    def runtest(self) -> None:
        row = self.study.row(self.run_id)
        if not row:
            raise BenchCheckFailed(f"run {self.run_id} of {self.study.spec.name} is not in its store")
        outcome = row.get(f"{self.check}.outcome")
        _verdict(self.check, outcome if isinstance(outcome, str) else None,
                 str(row.get(f"{self.check}.message") or row.get("reason") or ""), f"run {self.run_id}")

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.path, None, f"{self.study.spec.name}#{self.run_id}::{self.check}"


class GateItem(_Item):
    """The study's gate: its failure fraction against ``[gate] max_fail_fraction``."""

    def __init__(self, *, study: _Study, **kw: Any) -> None:
        super().__init__(**kw)
        self.study = study

    def runtest(self) -> None:
        self.study.row(0)
        o = self.study.outcome
        if not o.passed:
            raise BenchCheckFailed(f"gate failed: {o.n_failed} of {o.n_runs} runs fail "
                                   f"(fraction {o.fail_fraction:.3g} > max_fail_fraction "
                                   f"{o.spec.max_fail_fraction:g}), {o.n_inconclusive} inconclusive")

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.path, None, f"{self.study.spec.name}::gate"


class BenchItem(_Item):
    """One check of one run."""

    def __init__(self, *, scenario: ScenarioBase, check: str, runs: _Runs, **kw: Any) -> None:
        super().__init__(**kw)
        self.scenario, self.check, self.runs = scenario, check, runs

    def runtest(self) -> None:
        c = self.runs.checks(self.scenario).get(self.check)
        if c is None:
            _verdict(self.check, None, "", "this scenario")
        else:
            _verdict(self.check, c.verdict, c.message, "this scenario",
                     f" (metric {c.metric:.6g}, threshold {c.threshold:.6g})")

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.path, None, f"{self.scenario.name}::{self.check}"


class BenchCheckFailed(AssertionError):
    """A check of a run that failed (its message says why)."""

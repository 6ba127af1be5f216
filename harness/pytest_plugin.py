"""The bench inside pytest: ``pytest --bench scenarios/handwriting_eq5.toml`` collects each run of
a scenario file (sweeps expanded) and each of its checks as a test item.

An item passes, fails with the check's message, or is skipped when the check is inconclusive
(its message says why); ``run`` is the run itself (it reached its horizon). Each run is
simulated once, when its first item runs, and continued like ``verify`` continues it. Items
are named ``<file>::<run>::<check>``, so ``-k``, ``-x``, ``--junitxml`` and pytest-xdist work
as for any test. Options:

``--bench``               collect the ``.toml`` scenario files given on the command line
``--bench-fmus DIR``      the built FMUs (default ``fmus``); a plant FMU that is missing is built
                          there from its system's model first
``--bench-threshold N=V`` a threshold override, as ``verify --threshold``

Registered through the ``pytest11`` entry point of the bench's distribution.
"""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from harness.base.errors import BenchError
from harness.checks import check_names, thresholds_for
from harness.spec import registry
from harness.spec.registry import load_scenario
from harness.spec.scenario import ScenarioBase
from harness.studies.runner import Runner
from harness.toolchain.build import build_model

__all__ = ["pytest_addoption", "pytest_collect_file", "BenchFile", "BenchItem", "BenchCheckFailed"]


def pytest_addoption(parser: Any) -> None:
    group = parser.getgroup("bench", "manifold-stability bench")
    group.addoption("--bench", action="store_true", help="collect the .toml scenario files given as tests "
                    "(one item per run and check)")
    group.addoption("--bench-fmus", default="fmus", help="folder of the built FMUs (default: fmus)")
    group.addoption("--bench-threshold", action="append", default=[], metavar="NAME=VALUE",
                    help="override a threshold, as verify --threshold")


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


class _Runs:
    """The runs of one scenario file, each simulated and checked once, on first use."""

    def __init__(self, fmu_dir: Path, overrides: dict[str, float]) -> None:
        self.fmu_dir, self.overrides = fmu_dir, overrides
        self.done: dict[str, dict[str, Any]] = {}
        self.runner: Runner | None = None

    def checks(self, s: ScenarioBase) -> dict[str, Any]:
        if s.name not in self.done:
            self._build(s)
            if self.runner is None:
                self.runner = Runner(self.fmu_dir)
            _, checks = self.runner.run_checked(s, thresholds_for(s, self.overrides))
            self.done[s.name] = {c.name: c for c in checks}
        return self.done[s.name]

    def _build(self, s: ScenarioBase) -> None:
        sys_ = registry.of(s)
        fmu = self.fmu_dir / f"fmi{s.fmi_version}" / f"{sys_.model}.fmu"
        if not s.fmu and not fmu.exists():
            if sys_.model_file is None:
                raise BenchError(f"{s.source}: no FMU {fmu} and system {sys_.name!r} has no model to build")
            build_model(Path(sys_.model_file), self.fmu_dir)

    def close(self) -> None:
        if self.runner is not None:
            self.runner.close()
            self.runner = None


class BenchFile(pytest.File):
    """A scenario file: one item per run (a sweep's runs) and check."""

    def collect(self) -> Iterator[BenchItem]:
        try:
            scenario = load_scenario(self.path)
        except BenchError as exc:
            raise self.CollectError(str(exc)) from None
        runs = _Runs(Path(self.config.getoption("bench_fmus")), _overrides(self.config))
        self.config.add_cleanup(runs.close)
        for s in scenario.expand():
            for name in check_names(s):
                yield BenchItem.from_parent(self, name=f"{s.name}::{name}", scenario=s, check=name, runs=runs)


class BenchItem(pytest.Item):
    """One check of one run."""

    def __init__(self, *, scenario: ScenarioBase, check: str, runs: _Runs, **kw: Any) -> None:
        super().__init__(**kw)
        self.scenario, self.check, self.runs = scenario, check, runs

    def runtest(self) -> None:
        c = self.runs.checks(self.scenario).get(self.check)
        if c is None:
            pytest.skip(f"{self.check}: not run for this scenario")
            return
        if c.verdict == "inconclusive":
            pytest.skip(f"inconclusive: {c.message}")
            return
        if c.verdict == "fail":
            raise BenchCheckFailed(f"{self.check} failed: {c.message} (metric {c.metric:.6g}, threshold "
                                   f"{c.threshold:.6g})")

    def repr_failure(self, excinfo: Any, style: Any = None) -> Any:
        if isinstance(excinfo.value, BenchCheckFailed):
            return str(excinfo.value)
        return super().repr_failure(excinfo)

    def reportinfo(self) -> tuple[Path, int | None, str]:
        return self.path, None, f"{self.scenario.name}::{self.check}"


class BenchCheckFailed(AssertionError):
    """A check of a run that failed (its message says why)."""

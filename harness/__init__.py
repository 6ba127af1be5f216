"""The manifold-stability verification bench as a library.

The public names are imported lazily (on first use), so that ``import harness`` and the
command line stay quick; each lives in the module named in ``_EXPORTS``::

    from harness import FMU, bind, simulate, load_scenario
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from harness._version import __version__

if TYPE_CHECKING:          # the same names for type checkers (the imports stay lazy at run time)
    from harness.base.controller import Controller
    from harness.base.errors import (
        BenchError,
        BindingError,
        BuildError,
        CompilerNotFoundError,
        FMUError,
        FMUModeError,
        ModelicaSyntaxError,
        ScenarioError,
        StorageError,
        StudyError,
        StudyLockedError,
        ThresholdError,
        UnsupportedConstructError,
        UnsupportedFeatureError,
    )
    from harness.checks import (
        Check,
        CheckResult,
        bounded,
        converges,
        default_thresholds,
        energy_balance,
        lyapunov,
        lyapunov_split,
        nullspace,
        run_checks,
        run_completed,
        stability,
        stays_above,
        thresholds_for,
    )
    from harness.fmi.fmu import FMU, Instance
    from harness.report.verification import RunRecord, StudyReport, write_report
    from harness.sim.batch import simulate_batch
    from harness.sim.cosim import Binding, RunResult, bind, simulate
    from harness.spec.registry import load_scenario, parse_scenario
    from harness.spec.scenario import ScenarioBase
    from harness.spec.system import Job, System
    from harness.studies.montecarlo import MonteCarloSpec, StudyOutcome, load_study, run_study
    from harness.studies.region import load_region, run_region
    from harness.studies.runner import Run, Runner
    from harness.studies.verify import load_all, verify
    from harness.toolchain.build import build_all, build_model

#: public name -> the module that defines it (the layer it lives in)
_EXPORTS = {
    "FMU": "fmi.fmu", "Instance": "fmi.fmu",
    "Controller": "base.controller",
    "bind": "sim.cosim", "simulate": "sim.cosim", "Binding": "sim.cosim", "RunResult": "sim.cosim",
    "simulate_batch": "sim.batch",
    "ScenarioBase": "spec.scenario",
    "load_scenario": "spec.registry", "parse_scenario": "spec.registry",
    "Runner": "studies.runner", "Run": "studies.runner",
    "CheckResult": "checks", "run_checks": "checks", "thresholds_for": "checks", "default_thresholds": "checks",
    "lyapunov": "checks", "lyapunov_split": "checks", "energy_balance": "checks", "converges": "checks",
    "bounded": "checks", "stays_above": "checks", "nullspace": "checks", "stability": "checks",
    "run_completed": "checks", "Check": "checks",
    "verify": "studies.verify", "load_all": "studies.verify",
    "StudyReport": "report.verification", "RunRecord": "report.verification", "write_report": "report.verification",
    "MonteCarloSpec": "studies.montecarlo", "load_study": "studies.montecarlo", "run_study": "studies.montecarlo",
    "StudyOutcome": "studies.montecarlo",
    "run_region": "studies.region", "load_region": "studies.region",
    "System": "spec.system", "Job": "spec.system",
    "build_model": "toolchain.build", "build_all": "toolchain.build",
    "BenchError": "base.errors", "ModelicaSyntaxError": "base.errors", "UnsupportedConstructError": "base.errors",
    "CompilerNotFoundError": "base.errors", "BuildError": "base.errors", "FMUError": "base.errors",
    "BindingError": "base.errors", "ScenarioError": "base.errors", "UnsupportedFeatureError": "base.errors",
    "FMUModeError": "base.errors", "ThresholdError": "base.errors", "StorageError": "base.errors",
    "StudyLockedError": "base.errors", "StudyError": "base.errors",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> object:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'harness' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

"""The manifold-stability verification bench as a library.

The public names are imported lazily (on first use), so that ``import harness`` and the
command line stay quick; each lives in the module named in ``_EXPORTS``::

    from harness import FMU, bind, simulate, load_scenario
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from ._version import __version__

if TYPE_CHECKING:          # the same names for type checkers (the imports stay lazy at run time)
    from .batch import simulate_batch
    from .build import build_all, build_model
    from .checks import (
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
    from .controller import Controller
    from .cosim import Binding, RunResult, bind, simulate
    from .errors import (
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
    from .fmu import FMU, Instance
    from .montecarlo import MonteCarloSpec, StudyOutcome, load_study, run_study
    from .region import load_region, run_region
    from .report import RunRecord, StudyReport, write_report
    from .scenario import ScenarioBase, load_scenario, parse_scenario
    from .study import Run, Runner
    from .system import System
    from .verify import load_all, verify

_EXPORTS = {
    # FMU import and co-simulation
    "FMU": "fmu", "Instance": "fmu", "Controller": "controller", "bind": "cosim", "simulate": "cosim",
    "Binding": "cosim", "RunResult": "cosim", "simulate_batch": "batch",
    # scenarios, runs, checks, reports
    "ScenarioBase": "scenario", "load_scenario": "scenario", "parse_scenario": "scenario",
    "Runner": "study", "Run": "study",
    "CheckResult": "checks", "run_checks": "checks", "thresholds_for": "checks", "default_thresholds": "checks",
    "lyapunov": "checks", "lyapunov_split": "checks", "energy_balance": "checks", "converges": "checks",
    "bounded": "checks", "stays_above": "checks", "nullspace": "checks", "stability": "checks",
    "run_completed": "checks",
    "verify": "verify", "load_all": "verify", "StudyReport": "report", "RunRecord": "report",
    "write_report": "report",
    # studies
    "MonteCarloSpec": "montecarlo", "load_study": "montecarlo", "run_study": "montecarlo",
    "StudyOutcome": "montecarlo", "run_region": "region", "load_region": "region",
    # systems and building
    "System": "system", "build_model": "build", "build_all": "build",
    # errors
    "BenchError": "errors", "ModelicaSyntaxError": "errors", "UnsupportedConstructError": "errors",
    "CompilerNotFoundError": "errors", "BuildError": "errors", "FMUError": "errors", "BindingError": "errors",
    "ScenarioError": "errors", "UnsupportedFeatureError": "errors", "FMUModeError": "errors",
    "ThresholdError": "errors", "StorageError": "errors", "StudyLockedError": "errors", "StudyError": "errors",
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

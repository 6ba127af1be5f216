"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""
from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    from harness.spec import registry as systems
    from harness.toolchain.build import build_model
    from harness.toolchain.ctlfmu import build_system_controllers

    out = tmp_path_factory.mktemp("fmus")
    for mo in sorted(MODELS.glob("*.mo")):
        build_model(mo, out)
    build_system_controllers([systems.get("handwriting"), systems.get("finger")], out)
    return out


@pytest.fixture(scope="session")
def handwriting_fmus(fmu_dir) -> dict[int, Path]:
    return {v: fmu_dir / f"fmi{v}" / "HandwritingRobot.fmu" for v in (2, 3)}


@pytest.fixture(scope="session")
def dask_cluster(tmp_path_factory):
    """A real dask-scheduler and two dask-worker processes on 127.0.0.1."""
    from dask_helpers import dask_cluster as cluster

    with cluster(tmp_path_factory.mktemp("dask")) as (addr, _):
        yield addr


# ---- a pythonfmu FMU loaded into the test process ------------------------------------------
# Its binary embeds this Python interpreter; its C++ statics are destroyed after the
# interpreter at exit and can corrupt the heap ("corrupted double-linked list", SIGABRT after
# every test passed: seen once in a fresh-clone CI run). The command line ends such a process
# with os._exit after flushing (harness.cli.cli); the test session does the same, last.
_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    from harness.fmi.fmu import shares_interpreter

    if shares_interpreter() and _EXIT_STATUS:
        import logging
        import os
        import sys

        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[-1])

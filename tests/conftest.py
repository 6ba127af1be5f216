"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""
from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    from harness import system as systems
    from harness.build import build_model
    from harness.ctlfmu import build_system_controllers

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

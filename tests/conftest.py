"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""
from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    from harness.build import build_model

    out = tmp_path_factory.mktemp("fmus")
    for mo in sorted(MODELS.glob("*.mo")):
        build_model(mo, out)
    return out


@pytest.fixture(scope="session")
def handwriting_fmus(fmu_dir) -> dict[int, Path]:
    return {v: fmu_dir / f"fmi{v}" / "HandwritingRobot.fmu" for v in (2, 3)}

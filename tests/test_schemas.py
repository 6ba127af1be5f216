"""The JSON Schemas of scenario and study files (``schemas/``): current with the code (CI fails
when a schema changes and they were not written again), and they accept every shipped file
and refuse what the bench refuses."""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

import jsonschema
import pytest

from harness.base.errors import ScenarioError
from harness.spec.registry import by_model, parse_scenario
from harness.studies.schemas import schema_files, write_schemas

ROOT = Path(__file__).resolve().parents[1]
SCHEMAS = ROOT / "schemas"


def test_the_committed_schemas_are_current(tmp_path):
    written = write_schemas(tmp_path)
    assert sorted(p.name for p in written) == sorted(p.name for p in SCHEMAS.glob("*.json"))
    for p in written:
        assert p.read_text() == (SCHEMAS / p.name).read_text(), f"schemas/{p.name} is stale: python -m harness schemas"


def _validator(name: str) -> jsonschema.Draft202012Validator:
    return jsonschema.Draft202012Validator(json.loads((SCHEMAS / name).read_text()))


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_scenario_is_valid_under_its_systems_schema(path):
    data = tomllib.loads(path.read_text())
    errors = list(_validator(f"{by_model(data['model']).name}.scenario.json").iter_errors(data))
    assert not errors, [e.message for e in errors]


@pytest.mark.parametrize("path", sorted((ROOT / "studies").rglob("mc_*.toml")), ids=lambda p: p.name)
def test_every_shipped_study_is_valid_under_the_study_schema(path):
    errors = list(_validator("study.json").iter_errors(tomllib.loads(path.read_text())))
    assert not errors, [e.message for e in errors]


@pytest.mark.parametrize("change, key", [
    (lambda d: d.update(horizn=5.0), "horizn"),                              # an unknown key
    (lambda d: d["controller"].update(k=-1.0), "-1.0"),                      # a gain that must be positive
    (lambda d: d.update(master="gauss-seidel"), "gauss-seidel"),             # not a master of the table
    (lambda d: d.setdefault("initial", {}).update(q=[0.0, 1.0]), "[0.0, 1.0]"),  # 2 joint angles for 4 joints
])
def test_the_schema_refuses_what_the_bench_refuses(change, key):
    data = tomllib.loads((ROOT / "scenarios" / "handwriting_eq5.toml").read_text())
    change(data)
    errors = list(_validator("handwriting.scenario.json").iter_errors(data))
    assert errors and any(key in e.message for e in errors), [e.message for e in errors]
    with pytest.raises(ScenarioError):
        parse_scenario(data, "x.toml")


def test_every_installed_system_has_a_schema_and_one_loaded_from_a_path_none(tmp_path):
    from harness.spec import registry

    registry.load_path(ROOT / "examples" / "planar_reach")       # a user's system, loaded by path
    installed = {n for n, s in registry.registry().items() if s.source.startswith("entry point")}
    assert installed >= {"handwriting", "finger"} and "planar_reach" not in installed
    assert set(schema_files()) == {f"{n}.scenario.json" for n in installed} | {"study.json"}

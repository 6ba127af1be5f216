"""JSON Schemas of the files a user writes, generated from the schemas the bench checks them
with (the pydantic dataclasses of each system's scenario, the study file's model), so that
they cannot drift: ``python -m harness schemas`` writes ``schemas/<system>.scenario.json`` and
``schemas/study.json``. An editor that reads a ``#:schema PATH`` line in a TOML file (taplo,
Even Better TOML) then checks keys, types and ranges while the file is typed."""
from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

from pydantic import TypeAdapter

from harness.base.atomic import replace_file
from harness.spec import registry
from harness.spec.system import System
from harness.studies.montecarlo import StudyFile

__all__ = ["scenario_schema", "study_schema", "write_schemas", "schema_files"]

#: fields the parser sets itself (never written in a file)
_HIDDEN = ("source",)


def scenario_schema(system: System) -> dict[str, Any]:
    """The JSON Schema of a scenario file of ``system``, as the file is written: the initial
    state in ``[initial]`` (``q``, ``qd`` …), ``system`` naming the system, no ``source``."""
    sch = copy.deepcopy(TypeAdapter(system.scenario).json_schema(mode="validation"))
    props = sch.setdefault("properties", {})
    initial = {key: props.pop(field) for key, field in system.scenario.INITIAL.items() if field in props}
    for name in _HIDDEN:
        props.pop(name, None)
    if initial:
        props["initial"] = {"type": "object", "additionalProperties": False, "properties": initial,
                            "description": "the initial state"}
    props["system"] = {"type": "string", "description": f"a system's name ({system.name!r}) or a path to its folder"}
    sch["required"] = ["name"]
    sch["additionalProperties"] = False
    sch["title"] = f"Scenario of the {system.name} system ({system.model})"
    sch["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return sch


def study_schema() -> dict[str, Any]:
    """The JSON Schema of a Monte-Carlo study file."""
    sch = StudyFile.model_json_schema(mode="validation")
    sch["title"] = "Monte-Carlo study"
    sch["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return sch


def schema_files() -> dict[str, dict[str, Any]]:
    """File name -> schema, for the scenarios of every system installed through an entry point
    (not those a process loaded from a path) and for studies."""
    out = {f"{name}.scenario.json": scenario_schema(s) for name, s in sorted(registry.registry().items())
           if s.source.startswith("entry point")}
    out["study.json"] = study_schema()
    return out


def write_schemas(folder: str | Path) -> list[Path]:
    """Write :func:`schema_files` into ``folder`` (each file replaced by a rename); the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, sch in schema_files().items():
        with replace_file(folder / name, "write a JSON schema") as tmp:
            tmp.write_text(json.dumps(sch, indent=2, sort_keys=True) + "\n")
        paths.append(folder / name)
    return paths

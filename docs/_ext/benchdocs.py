"""Reference tables generated from the bench itself when the docs are built, so that they
cannot drift: the scenario and study keys (the pydantic schemas the bench checks files with,
and the ``#:`` comments of their fields), the keys a system's sampler receives, and every
check with the plant outputs it reads and its thresholds (the systems' ``CHECKS`` and the
``thresholds.toml`` files). Written into ``docs/_generated/`` (git-ignored), which the
reference pages include."""
from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

from sphinx.pycode import ModuleAnalyzer

HERE = Path(__file__).resolve().parents[1]
OUT = HERE / "_generated"


def _attr_docs(cls: type) -> dict[str, str]:
    """``#:`` comments of a class's fields (and of its bases'), by field name."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        mod = getattr(klass, "__module__", "")
        if not mod.startswith("harness") and "system" not in mod:
            continue
        try:
            docs = ModuleAnalyzer.for_module(mod).find_attr_docs()
        except Exception:
            continue
        for (scope, name), lines in docs.items():
            if scope == klass.__qualname__:
                out[name] = " ".join(ln.strip() for ln in lines if ln.strip())
    return out


def _type(prop: dict[str, Any]) -> str:
    if "enum" in prop:
        return " or ".join(json.dumps(v) for v in prop["enum"])
    if "const" in prop:
        return json.dumps(prop["const"])
    if "anyOf" in prop:
        return " or ".join(_type(p) for p in prop["anyOf"])
    if "$ref" in prop:
        return "table"
    t = prop.get("type", "")
    if t == "array":
        items = prop.get("prefixItems")
        if items:
            return f"[{', '.join(_type(p) for p in items)}]"
        return f"list of {_type(prop.get('items', {}))}"
    if t == "object":
        return "table"
    bounds = []
    for key, sym in (("exclusiveMinimum", ">"), ("minimum", ">="), ("exclusiveMaximum", "<"), ("maximum", "<=")):
        if key in prop:
            bounds.append(f"{sym} {prop[key]}")
    return t + (f" ({', '.join(bounds)})" if bounds else "")


def _cell(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _default(prop: dict[str, Any]) -> str:
    return f"`{json.dumps(prop['default'])}`" if "default" in prop else ""


def scenario_keys() -> str:
    from harness.spec import registry
    from harness.spec.scenario import ScenarioBase
    from harness.studies.schemas import scenario_schema

    base_docs = _attr_docs(ScenarioBase)
    lines = ["## Keys of every scenario file", "",
             "Generated from `harness.spec.scenario.ScenarioBase` (the schema the bench checks a file with).", "",
             "| key | type | default | meaning |", "|---|---|---|---|"]
    systems = sorted(registry.registry().items())
    sch = scenario_schema(systems[0][1])
    common = [f.name for f in dataclasses.fields(ScenarioBase) if f.name != "source"]
    defaults = {f.name: f.default for f in dataclasses.fields(ScenarioBase) if f.default is not dataclasses.MISSING}
    for key in ["system", *common]:
        prop = sch["properties"].get(key, {})
        doc = base_docs.get(key, prop.get("description", ""))
        default = f"`{json.dumps(defaults[key])}`" if key in defaults and key != "model" else ""
        lines.append(f"| `{key}` | {_cell(_type(prop))} | {_cell(default)} | {_cell(doc)} |")
    lines += ["", "`[bounds]`: `name = [low, high]` on a recorded variable, e.g. `\"qd[1]\" = [-50.0, 50.0]`; "
              "`[thresholds]`: `name = value`, the names of the checks' thresholds (see the checks' reference); "
              "`[sweep]`: `\"controller.k\" = [5.0, 15.0]`, one run per value (several keys: every combination); "
              "`[plant]`: parameter and start values of the plant FMU by name.", ""]
    for name, system in systems:
        sch = scenario_schema(system)
        docs = _attr_docs(system.scenario)
        own = [k for k in sch["properties"] if k not in common and k != "system"]
        lines += [f"## The {name} system's keys", "", f"Scenario class `{system.scenario.__module__}."
                  f"{system.scenario.__qualname__}`, model `{system.model}`.", "",
                  "| key | type | default | meaning |", "|---|---|---|---|"]
        for key in own:
            prop = sch["properties"][key]
            if key == "initial":
                for k, p in prop["properties"].items():
                    lines.append(f"| `[initial] {k}` | {_cell(_type(p))} | {_cell(_default(p))} | "
                                 f"{_cell(docs.get(system.scenario.INITIAL.get(k, ''), 'the initial state'))} |")
                continue
            lines.append(f"| `{key}` | {_cell(_type(prop))} | {_cell(_default(prop))} | {_cell(docs.get(key, ''))} |")
        ctl = sch["properties"].get("controller", {})
        ref = (ctl.get("$ref") or next((p.get("$ref") for p in ctl.get("anyOf", []) if "$ref" in p), ""))
        if ref:
            spec = sch["$defs"][ref.rsplit("/", 1)[-1]]
            ctl_cls = next((f.type for f in dataclasses.fields(system.scenario) if f.name == "controller"), None)
            cdocs = _attr_docs(ctl_cls) if isinstance(ctl_cls, type) else {}
            lines += ["", "`[controller]`:", "", "| key | type | default | meaning |", "|---|---|---|---|"]
            for k, p in spec.get("properties", {}).items():
                lines.append(f"| `{k}` | {_cell(_type(p))} | {_cell(_default(p))} | {_cell(cdocs.get(k, ''))} |")
        lines.append("")
    return "\n".join(lines)


def study_keys() -> str:
    from harness.studies.montecarlo import MonteCarloSpec, StudyFile

    docs = _attr_docs(MonteCarloSpec)
    sch = StudyFile.model_json_schema(mode="validation")
    lines = ["## Keys of a study file", "", "Generated from `harness.studies.montecarlo.StudyFile`.", "",
             "| key | type | meaning |", "|---|---|---|"]
    file_docs = _attr_docs(StudyFile)
    for key, prop in sch["properties"].items():
        if "$ref" in prop:
            sub = sch["$defs"][prop["$ref"].rsplit("/", 1)[-1]]
            for k, p in sub.get("properties", {}).items():
                lines.append(f"| `[{key}] {k}` | {_cell(_type(p))} | {_cell(docs.get(k, ''))} |")
            continue
        lines.append(f"| `{key}` | {_cell(_type(prop))} | {_cell(file_docs.get(key, docs.get(key, '')))} |")
    lines += ["", "## What a system's sampler receives", "",
              "`sample(spec, i)` gets the study as a `harness.studies.montecarlo.MonteCarloSpec` and the run's "
              "index; these are its fields, with the defaults a study file that leaves a key out gets "
              "(generated from the dataclass):", "",
              "| field | default | from the file | meaning |", "|---|---|---|---|"]
    where = {"r": "[sampling] r", "delta": "[sampling] delta", "set": "[sampling] set", "seed": "seed",
             "runs": "runs", "name": "name", "base": "scenario", "timeout_s": "[execution] timeout_s",
             "batch_size": "[execution] batch_size", "box": "[execution] isolate, limits",
             "max_fail_fraction": "[gate]", "max_inconclusive_fraction": "[gate]", "step_range": "[perturb]",
             "plant_mass_rel": "[perturb]", "plant_length_rel": "[perturb]", "model_mass_rel": "[perturb]",
             "gain_rel": "[perturb]", "description": "description", "source": "(the file's path)"}
    for f in dataclasses.fields(MonteCarloSpec):
        default = "" if f.default is dataclasses.MISSING else f"`{f.default!r}`"
        doc = docs.get(f.name, "the base scenario (a scenario object)" if f.name == "base" else "")
        lines.append(f"| `{f.name}` | {default} | `{where.get(f.name, '')}` | {_cell(doc)} |")
    lines += ["", "A sampler draws from `numpy.random.default_rng([spec.seed, i])`, so run i is the same "
              "wherever and whenever it runs; it returns a row (a dict: `run_id`, the drawn values) that "
              "`scenario_of(spec, row)` turns into the run's scenario.", ""]
    return "\n".join(lines)


def _threshold_notes(path: Path) -> dict[str, str]:
    """``"name" = value  # note`` lines of a thresholds file: name -> note (the comment above
    the line when it has none of its own)."""
    out: dict[str, str] = {}
    above: list[str] = []
    for ln in path.read_text().splitlines():
        s = ln.strip()
        m = re.match(r'^"?([\w.]+)"?\s*=\s*([^#]+?)\s*(#\s*(.*))?$', s)
        if s.startswith("#"):
            above.append(s.lstrip("# ").strip())
        elif m:
            out[m.group(1)] = m.group(4) or " ".join(above)
            above = []
        else:
            above = []
    return out


def checks_table() -> str:
    import harness.checks as C
    from harness.checks.core import default_thresholds
    from harness.spec import registry

    root = Path(C.__file__).resolve().parent
    notes = _threshold_notes(root / "thresholds.toml")
    lines = ["## Checks of each system", "",
             "Generated from each system's `CHECKS` (a `harness.checks.Check` each). `run` comes first for every "
             "system: the run reached its horizon (or the reason it stopped). *Outputs* are the plant FMU's "
             "outputs the check declares it reads (a plant FMU without one fails the check, naming them); "
             "\u2014: it reads only what the law measures and the run records. *complete*: a run "
             "that stopped early fails it; *linearised*: it needs the closed loop's linearisation (an ME FMU or "
             "CS probing).", ""]
    for name, system in sorted(registry.registry().items()):
        mod = Path(__import__(system.scenario.__module__, fromlist=["x"]).__file__).resolve().parent
        if (mod / "thresholds.toml").exists():
            notes.update(_threshold_notes(mod / "thresholds.toml"))
        th = default_thresholds(system)
        lines += [f"### {name}", "", "| check | outputs | complete | linearised | thresholds (default) |",
                  "|---|---|---|---|---|"]
        checks = system.checks if isinstance(system.checks, tuple) else ()
        for c in checks:
            ths = "<br>".join(f"`{k}` = {th[k]:g}" + (f": {_cell(notes[k])}" if notes.get(k) else "")
                              for k in sorted(th) if k.split(".")[0] == c.name or
                              (c.name == "energy_balance" and k.startswith("energy.")))
            outs = ", ".join(f"`{s}`" for s in c.signals) or "—"
            lines.append(f"| `{c.name}` | {outs} | {'yes' if c.needs_complete else ''} | "
                         f"{'yes' if c.linearised else ''} | {ths} |")
        lines.append("")
    lines += ["## Every threshold", "", "| name | default | note |", "|---|---|---|"]
    th = default_thresholds()
    for k in sorted(th):
        lines.append(f"| `{k}` | {th[k]:g} | {_cell(notes.get(k, ''))} |")
    return "\n".join(lines) + "\n"


def generate(app: Any = None) -> None:
    OUT.mkdir(exist_ok=True)
    for name, fn in (("scenario_keys.md", scenario_keys), ("study_keys.md", study_keys), ("checks.md", checks_table)):
        text = fn()
        path = OUT / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)


def setup(app: Any) -> dict[str, Any]:
    app.connect("builder-inited", generate)
    return {"parallel_read_safe": True, "version": "1"}

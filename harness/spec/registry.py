"""The one place where systems are looked up: the registry, and scenario files read into
the scenario of their system.

Systems are found through the ``manifold_bench.systems`` entry points (the bench's own and
any installed package's) or loaded from a folder or ``.py`` file named by a scenario's
``system`` key. Everything else in the bench asks a scenario for its system
(:func:`of`) and never names one.
"""
from __future__ import annotations

import difflib
import hashlib
import importlib
import importlib.util
import json
import os
import sys
from collections.abc import Iterable
from dataclasses import replace
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from harness.base.errors import ScenarioError
from harness.base.limits import check_run_size, load_toml
from harness.base.schema import validate
from harness.sim import masters
from harness.spec.scenario import ScenarioBase
from harness.spec.system import ENTRY_POINT_GROUP, PATHS_ENV, System

__all__ = ["System", "ENTRY_POINT_GROUP", "registry", "get", "by_model", "of", "load_path", "preload",
           "loaded_paths", "parse_scenario", "load_scenario", "CHECKED_ENV", "checked_for_children", "found_by"]


_REGISTRY: dict[str, System] = {}
_PATHS: dict[str, str] = {}           #: resolved path -> system name
_ENTRY_POINTS_LOADED = False
_FOUND: dict[str, str] = {}           #: entry point name -> value, as loaded and checked here
_FOUND_BY = ""                        #: "entry points" (scanned here) or "parent" (inherited)

#: the entry points the parent process found and checked (JSON, name -> value), set by a sandbox's
#: parent: its children register those systems without scanning the installed packages again or
#: validating the records the parent validated (40-50 ms of every sandbox's start)
CHECKED_ENV = "MANIFOLD_BENCH_SYSTEMS_CHECKED"


def _check(obj: Any, where: str) -> System:
    """``obj`` checked against the System schema, its scenario class against its own."""
    if not isinstance(obj, System):
        raise ScenarioError(f"{where}: does not define a harness.spec.system.System (got {type(obj).__name__})")
    validate(System, obj, where)
    validate(obj.scenario, {"name": "schema check"}, f"{where}: the scenario class {obj.scenario.__name__}")
    if getattr(obj.scenario, "system", None) != obj.name:
        raise ScenarioError(f"{where}: the scenario class {obj.scenario.__name__} must carry "
                            f"system = {obj.name!r} (has {getattr(obj.scenario, 'system', None)!r})")
    if isinstance(obj.checks, tuple):
        if not all(isinstance(getattr(c, "name", None), str) and callable(getattr(c, "function", None))
                   for c in obj.checks):
            raise ScenarioError(f"{where}: checks must be harness.checks.Check declarations (or one function)")
        names: list[str] = [c.name for c in obj.checks]
        dup = sorted({n for n in names if names.count(n) > 1} | ({"run"} & set(names)))
        if dup:
            raise ScenarioError(f"{where}: check {dup[0]!r} is declared twice ('run' is every system's first check)")
    elif obj.check_names is None:
        raise ScenarioError(f"{where}: a system whose checks are a function must give check_names")
    return obj


def _register(sys_: System) -> System:
    old = _REGISTRY.get(sys_.name)
    if old is not None and old.scenario is not sys_.scenario:       # the same system found twice is fine
        raise ScenarioError(f"two systems are named {sys_.name!r}: {old.source} and {sys_.source}")
    _REGISTRY[sys_.name] = sys_
    type.__setattr__(sys_.scenario, "_SYSTEM", sys_)         # the scenario class carries the registered one
    return sys_


def _inherited() -> dict[str, str] | None:
    """The entry points the parent process checked (:data:`CHECKED_ENV`), if it said."""
    raw = os.environ.get(CHECKED_ENV)
    if not raw:
        return None
    try:
        found = json.loads(raw)
    except ValueError:
        return None
    ok = isinstance(found, dict) and all(isinstance(k, str) and isinstance(v, str) for k, v in found.items())
    return found if ok and found else None


def _load_entry_points() -> None:
    global _ENTRY_POINTS_LOADED, _FOUND_BY
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    inherited = _inherited()
    found = inherited if inherited is not None else {ep.name: ep.value
                                                     for ep in entry_points(group=ENTRY_POINT_GROUP)}
    _FOUND_BY = "parent" if inherited is not None else "entry points"
    if not found:
        raise ScenarioError(f"no systems registered under the entry-point group {ENTRY_POINT_GROUP!r}: "
                            "install the bench (pip install -e .) so that its own systems are found")
    for name, value in found.items():
        mod, _, attr = value.partition(":")
        try:
            obj = importlib.import_module(mod)
            for part in (attr.split(".") if attr else []):
                obj = getattr(obj, part)
        except Exception as exc:
            raise ScenarioError(f"entry point {name} = {value} ({ENTRY_POINT_GROUP}): cannot load: "
                                f"{type(exc).__name__}: {exc}") from None
        rec: Any = getattr(obj, "SYSTEM", obj)
        # the parent validated what it passed on; anything else is validated here
        trusted = inherited is not None and isinstance(rec, System)
        sys_ = rec if trusted else _check(rec, f"entry point {name} = {value}")
        _register(replace(sys_, source=f"entry point {value}"))
        _FOUND[name] = value


def checked_for_children() -> str | None:
    """:data:`CHECKED_ENV`'s value for a child process: the entry points this process loaded and
    checked (None before it has looked them up: the child then looks them up itself)."""
    return json.dumps(_FOUND, sort_keys=True) if _FOUND else None


def found_by() -> str:
    """How this process found the entry points' systems: ``"entry points"`` (it scanned the installed
    packages and checked each record), ``"parent"`` (it took those its parent had checked,
    :data:`CHECKED_ENV`) or ``""`` (not looked up yet)."""
    return _FOUND_BY


def registry() -> dict[str, System]:
    """Every system known so far: the entry points, and those loaded by path."""
    _load_entry_points()
    return dict(_REGISTRY)


def get(name: str) -> System:
    """The system registered as ``name``."""
    reg = registry()
    if name not in reg:
        raise ScenarioError(f"unknown system {name!r}; known: {', '.join(sorted(reg)) or 'none'}")
    return reg[name]


def by_model(model: str, source: str = "<scenario>") -> System:
    """The system whose model is ``model``; a :class:`ScenarioError` with the closest names otherwise."""
    reg = registry()
    for s in reg.values():
        if s.model == model:
            return s
    models = sorted(s.model for s in reg.values())
    close = difflib.get_close_matches(str(model), models, n=3, cutoff=0.5)
    raise ScenarioError(f"{source}: model: unknown model {model!r}; known: {', '.join(models)}"
                        + (f" (closest: {', '.join(close)})" if close else "")
                        + "; a scenario may name a system folder with system = \"PATH\"")


def of(scenario: ScenarioBase | type[ScenarioBase]) -> System:
    """The system of a scenario (or of a scenario class): the one its class carries."""
    carried = getattr(scenario, "_SYSTEM", None)
    if isinstance(carried, System):
        return carried
    name = getattr(scenario, "system", None)
    if not isinstance(name, str):
        raise TypeError(f"{type(scenario).__name__} is not a scenario of a registered system")
    return get(name)


def load_path(path: str | os.PathLike[str], source: str = "<scenario>") -> System:
    """Import the system defined at ``path`` (a folder with ``system.py`` or ``__init__.py``,
    or a ``.py`` file) and register it."""
    p = Path(path).resolve()
    key = str(p)
    if key in _PATHS:
        return _REGISTRY[_PATHS[key]]
    if p.is_dir():
        for cand in ("system.py", "__init__.py"):
            if (p / cand).is_file():
                file = p / cand
                break
        else:
            raise ScenarioError(f"{source}: system: {p} has neither system.py nor __init__.py")
    elif p.is_file() and p.suffix == ".py":
        file = p
    else:
        raise ScenarioError(f"{source}: system: no such system folder or .py file: {p}")
    modname = "manifold_bench_system_" + hashlib.sha1(key.encode()).hexdigest()[:12]
    spec = importlib.util.spec_from_file_location(modname, file,
                                                  submodule_search_locations=[str(file.parent)]
                                                  if file.name == "__init__.py" else None)
    if spec is None or spec.loader is None:
        raise ScenarioError(f"{file}: cannot import the system (not a Python module)")
    module = importlib.util.module_from_spec(spec)
    sys.modules[modname] = module
    folder = str(file.parent)
    if folder not in sys.path:            # the system's own helper modules next to it, found last
        sys.path.append(folder)           # so that a helper named like a library does not shadow it
    try:
        spec.loader.exec_module(module)
    except ScenarioError:
        raise
    except Exception as exc:
        del sys.modules[modname]
        raise ScenarioError(f"{file}: cannot import the system: {type(exc).__name__}: {exc}") from exc
    if not hasattr(module, "SYSTEM"):
        raise ScenarioError(f"{file}: defines no SYSTEM (a harness.spec.system.System)")
    sys_ = _check(getattr(module, "SYSTEM"), str(file))
    sys_ = replace(sys_, source=key)
    setattr(module, "SYSTEM", sys_)
    _register(sys_)
    _PATHS[key] = sys_.name
    paths = [x for x in os.environ.get(PATHS_ENV, "").split(os.pathsep) if x]
    if key not in paths:
        os.environ[PATHS_ENV] = os.pathsep.join(paths + [key])     # inherited by worker processes
    return sys_


def loaded_paths() -> list[str]:
    """The paths of the systems loaded by path (to preload in another process)."""
    return list(_PATHS)


def preload(paths: Iterable[str] | None = None) -> None:
    """Import the systems at ``paths`` (default: those named in the environment by the parent)."""
    if paths is None:
        paths = [x for x in os.environ.get(PATHS_ENV, "").split(os.pathsep) if x]
    for p in paths:
        load_path(p, "<preload>")


def parse_scenario(data: dict, source: str = "<scenario>") -> ScenarioBase:
    """Build the scenario of its system from parsed TOML data, checking every key.

    The system is the one named by ``system`` (a registered name, or a folder or ``.py``
    file relative to ``source``) or, without it, the registered system of ``model``.
    """
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a table")
    if "name" not in data:
        raise ScenarioError(f"{source}: missing key 'name'")
    data = dict(data)
    named = data.pop("system", None)
    if named is not None:
        if not isinstance(named, str) or not named:
            raise ScenarioError(f"{source}: system must be a system name or a path, got {named!r}")
        if named in registry() and "/" not in named and named != ".":
            sys_ = get(named)
        else:
            base = Path(source).parent if not source.startswith("<") else Path.cwd()
            sys_ = load_path(base / named, source)
        data.setdefault("model", sys_.model)
        if data["model"] != sys_.model:
            raise ScenarioError(f"{source}: model {data['model']!r} is not the model of system {sys_.name!r} "
                                f"({sys_.model!r})")
    else:
        if "model" not in data:
            raise ScenarioError(f"{source}: missing key 'model' (or 'system'): the scenario must name its plant")
        model = data["model"]
        if not isinstance(model, str):
            raise ScenarioError(f"{source}: model must be a string, got {model!r}")
        sys_ = by_model(model, source)
    cls = sys_.scenario
    initial = data.pop("initial", {})
    # the initial state is given only in [initial], the source only by the parser
    hidden = {"source", *cls.INITIAL.values()} & set(data)
    if hidden:
        raise ScenarioError(f"{source}: {sorted(hidden)[0]}: unknown key"
                            + ("" if "source" in hidden else " (the initial state goes in [initial])"))
    if not isinstance(initial, dict):
        raise ScenarioError(f"{source}: initial: must be a table, got {initial!r}")
    for k, v in initial.items():
        if k not in cls.INITIAL:
            raise ScenarioError(f"{source}: initial.{k}: unknown key; allowed: {', '.join(cls.INITIAL)}")
        data[cls.INITIAL[k]] = v
    data["source"] = source
    s = validate(cls, data, source, rename={f: f"initial.{k}" for k, f in cls.INITIAL.items()},
                 hidden={"source", *cls.INITIAL.values()}, extra={"initial", "system"})
    kw: dict[str, Any] = {}
    for key in ("fmu", "controller_fmu"):
        val = getattr(s, key)
        if val and (key == "fmu" or val.endswith(".fmu")):
            f = Path(val)
            kw[key] = str(f if f.is_absolute() or source.startswith("<") else Path(source).parent / f)
    s = replace(s, **kw)
    try:
        options = masters.get(s.master).options(s.master_options)
    except ValueError as exc:
        raise ScenarioError(f"{source}: master_options: master {s.master!r} {exc}") from None
    s = replace(s, master_options=options)
    n = s.horizon / s.step
    if abs(n - round(n)) > 1e-6 * n:
        raise ScenarioError(f"{source}: horizon {s.horizon} is not a multiple of step {s.step}")
    if s.max_horizon is not None and s.max_horizon < s.horizon:
        raise ScenarioError(f"{source}: max_horizon {s.max_horizon} is shorter than the horizon {s.horizon}")
    longest = s.max_horizon or 10.0 * s.horizon
    check_run_size(longest, s.step, s.record_every,
                   f"{source}: {s.name}" + (f" (continued up to max_horizon = {longest:g} s)" if longest > s.horizon
                                            else ""))
    for run in s.expand():          # every swept value is checked too
        run.validate()
    return s


def load_scenario(path: str | os.PathLike[str]) -> ScenarioBase:
    """Read and check a TOML scenario file."""
    path = Path(path)
    return parse_scenario(load_toml(path, "scenario"), str(path))

"""Systems as plug-ins: a plant and everything the bench needs to verify it.

A :class:`System` bundles a model (a Modelica file, or only a name when its FMU comes from
another tool), the scenario schema, the checks with the signals they read, the Monte-Carlo
sampler, the plots and the report notes. The core (:mod:`~harness.fmu`, :mod:`~harness.cosim`,
:mod:`~harness.batch`, :mod:`~harness.study`, :mod:`~harness.montecarlo`, :mod:`~harness.checks`,
:mod:`~harness.report`) asks the scenario's system and never which plant it is.

Systems are found in two ways:

- **entry points** of the group ``manifold_bench.systems`` (``[project.entry-points]`` of a
  package), each naming a :class:`System` object; the bench's own two are registered so;
- **a path**: a scenario's ``system`` key names a folder (with ``system.py`` or
  ``__init__.py``) or a ``.py`` file that defines ``SYSTEM``, relative to the scenario file.
  Such a module is imported once under a name derived from its path; worker processes (the
  sandbox, Dask workers) import it again from that path before they unpickle a task
  (:func:`preload`).
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Callable

from pydantic import ConfigDict, Field, with_config

from .errors import ScenarioError
from .scenario import ScenarioBase
from .schema import Finite, validate

__all__ = ["System", "ENTRY_POINT_GROUP", "registry", "get", "by_model", "of", "load_path", "preload",
           "loaded_paths"]

ENTRY_POINT_GROUP = "manifold_bench.systems"
#: folders of systems loaded by path, for worker processes (os.pathsep-separated)
PATHS_ENV = "MANIFOLD_BENCH_SYSTEM_PATHS"


def _none(*_a: object, **_k: object) -> list:
    return []


@with_config(ConfigDict(extra="forbid", arbitrary_types_allowed=True, revalidate_instances="always"))
@dataclass(frozen=True)
class System:
    """A plant and what the bench needs to verify it.

    Attributes
    ----------
    name : str
        Registry name (``"handwriting"``); scenario classes carry it as ``system``.
    model : str
        Model name: the Modelica model and the FMU's file stem (``fmus/fmi2/<model>.fmu``).
    scenario : type
        The scenario schema: a frozen dataclass deriving from
        :class:`harness.scenario.ScenarioBase` whose ``system`` class variable is ``name``.
    checks : callable
        ``checks(result, scenario, thresholds, linearizer) -> list[CheckResult]``: the
        generic checks of :mod:`harness.checks` with this system's signals.
    check_names : callable
        ``check_names(scenario) -> tuple[str, ...]``: the checks a run of it gets, in report order.
    model_file : Path, optional
        The ``.mo`` file ``verify`` builds when no FMU is given.
    thresholds : dict
        Default thresholds of this system's checks (names ``<check>.<quantity>``), added to
        the shared ones of ``harness/thresholds.toml``.
    sample : callable, optional
        ``sample(spec, i) -> dict``: sample ``i`` of a Monte-Carlo study (a flat row, seeded
        by ``(spec.seed, i)``).
    scenario_of : callable, optional
        ``scenario_of(spec, row) -> scenario``: the run of a sample row.
    plots : callable
        ``plots(records, folder) -> [(caption, png)]`` for a study report.
    notes : callable
        ``notes(records) -> [str]``: what the report says about this system's checks.
    mc_histograms : tuple
        Distributions a Monte-Carlo report shows: ``(title, column, x label, log x)``, the
        column a result column (``"m1.settle_2pct_s"``) or a callable of the results table.
    mc_scatter : tuple
        Initial states coloured by verdict: ``(x column, y column, x label, y label, title,
        y scale)`` over the samples table, up to two panels.
    mc_energy : str
        The samples column holding the initial value of the Lyapunov-like function (plotted
        against the communication step when a study varies it).
    mc_state : tuple
        Sample columns that give a failing run's initial state in the report.
    mc_text : callable
        ``mc_text(spec) -> str``: how the study samples, in words, for its report.
    batch : callable, optional
        ``batch(scenarios) -> vectorised controller`` for lockstep runs
        (:func:`harness.batch.simulate_batch`), or None.
    batchable : callable
        ``batchable(spec) -> bool``: whether a study's runs may go in lockstep.
    controller_fmus : tuple of harness.ctlfmu.ControllerFMU
        The system's laws as Co-Simulation FMUs (``build`` writes them next to the plant's;
        a scenario's ``controller_fmu`` runs one in the loop).
    crosscheck : callable, optional
        ``crosscheck() -> harness.crosscheck.CrossCheckCase``: a driven open-loop run with its
        reference from an independent model, for the FMI cross-check folders ``build`` writes.
    every_step : tuple of str
        FMU outputs read at every communication step, not only at recorded samples, for
        the checks that need their true extremes (a contact force's sign):
        :meth:`harness.cosim.RunResult.every_step`.
    sets : dict
        The neighbourhoods the sampler draws from, by the name a study's ``[sampling] set``
        gives (``"theorem"``, ``"euclidean"``), each with its statement in words and formulas
        for the report (``{r}`` and ``{delta}`` are filled in). Empty: the sampler has one.
    """

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z_][A-Za-z0-9_.-]*$")]
    model: Annotated[str, Field(min_length=1)]
    scenario: type[ScenarioBase]
    checks: Callable
    check_names: Callable
    model_file: Path | None = None
    thresholds: dict[str, Finite] = field(default_factory=dict)
    sample: Callable | None = None
    scenario_of: Callable | None = None
    plots: Callable = _none
    notes: Callable = _none
    mc_histograms: tuple[tuple[Any, ...], ...] = ()
    mc_scatter: tuple[tuple[Any, ...], ...] = ()
    mc_energy: str = ""
    mc_state: tuple[str, ...] = ()
    mc_text: Callable = lambda spec: ""
    batch: Callable | None = None
    batchable: Callable = lambda spec: False
    controller_fmus: tuple[Any, ...] = ()
    crosscheck: Callable | None = None
    every_step: tuple[str, ...] = ()
    sets: dict[str, Any] = field(default_factory=dict)
    source: str = ""                  #: where it was found (entry point or path)


_REGISTRY: dict[str, System] = {}
_PATHS: dict[str, str] = {}           #: resolved path -> system name
_ENTRY_POINTS_LOADED = False


def _check(obj: Any, where: str) -> System:
    """``obj`` checked against the System schema, its scenario class against its own."""
    if not isinstance(obj, System):
        raise ScenarioError(f"{where}: does not define a harness.system.System (got {type(obj).__name__})")
    validate(System, obj, where)
    validate(obj.scenario, {"name": "schema check"}, f"{where}: the scenario class {obj.scenario.__name__}")
    if getattr(obj.scenario, "system", None) != obj.name:
        raise ScenarioError(f"{where}: the scenario class {obj.scenario.__name__} must carry "
                            f"system = {obj.name!r} (has {getattr(obj.scenario, 'system', None)!r})")
    return obj


def _register(sys_: System) -> System:
    old = _REGISTRY.get(sys_.name)
    if old is not None and old.scenario is not sys_.scenario:       # the same system found twice is fine
        raise ScenarioError(f"two systems are named {sys_.name!r}: {old.source} and {sys_.source}")
    _REGISTRY[sys_.name] = sys_
    return sys_


def _load_entry_points() -> None:
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    from dataclasses import replace
    from importlib.metadata import entry_points

    found = {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}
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
        obj = getattr(obj, "SYSTEM", obj)
        _register(replace(_check(obj, f"entry point {name} = {value}"), source=f"entry point {value}"))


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
    import difflib

    models = sorted(s.model for s in reg.values())
    close = difflib.get_close_matches(str(model), models, n=3, cutoff=0.5)
    raise ScenarioError(f"{source}: model: unknown model {model!r}; known: {', '.join(models)}"
                        + (f" (closest: {', '.join(close)})" if close else "")
                        + "; a scenario may name a system folder with system = \"PATH\"")


def of(scenario: ScenarioBase) -> System:
    """The system of a scenario (or of a scenario class)."""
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
        raise ScenarioError(f"{file}: defines no SYSTEM (a harness.system.System)")
    from dataclasses import replace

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

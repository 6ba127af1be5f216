"""Scenario files: one closed-loop run (or a sweep of runs) of a system, in plain TOML.

A scenario names its system by ``model`` (the model of a registered system) or by
``system`` (a registered name, or a path to a system folder, relative to the file); the
system's scenario class is the schema (:mod:`harness.system`). A ``[sweep]`` table (each key
a dotted path, each value a list) makes the cartesian product of runs. Unknown keys, wrong
types and out-of-range values raise :class:`~harness.errors.ScenarioError` naming the file
and the key.
"""
from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, ClassVar

from .errors import ScenarioError

__all__ = ["ScenarioBase", "parse_scenario", "load_scenario"]


@dataclass(frozen=True)
class ScenarioBase:
    """What every system's scenario shares: the run settings, sweeps, validation.

    A system's scenario is a frozen dataclass deriving from this one. It redeclares
    ``model``, ``controller`` (with its controller spec as ``default_factory``) and whatever
    defaults differ (``horizon``, ``step``), adds its initial state, and sets the class
    variables

    - ``system``: the name of its :class:`~harness.system.System`;
    - ``SIZES``: fixed lengths of list fields; ``INITIAL``: keys of the ``[initial]`` table;
    - ``POSITIVE``, ``NONNEG``: fields that must be > 0 or ≥ 0; ``CHOICES``: allowed strings.

    and the methods ``make_controller()``, ``start_values()``, ``state_names()``.
    """

    system: ClassVar[str] = ""
    SIZES: ClassVar[dict] = {}
    INITIAL: ClassVar[dict] = {}
    POSITIVE: ClassVar[set] = set()
    NONNEG: ClassVar[set] = set()
    CHOICES: ClassVar[dict] = {}

    name: str
    model: str = ""
    description: str = ""
    #: a plant FMU exported by another tool, used instead of building ``model`` (path relative
    #: to the scenario file); its variables must carry the model's names
    fmu: str = ""
    fmi_version: int = 2
    interface: str = "CS"
    #: run the law as an FMU: the name of one of the system's controller FMUs (``fmus/fmi<N>/<name>.fmu``,
    #: its parameters from this scenario), or a path to a controller FMU (relative to the scenario file)
    controller_fmu: str = ""
    #: master algorithm: "sample-and-hold" (plant steps, the controller sees its fresh outputs and
    #: acts at once) or "jacobi" (libcosim's fixed step: every unit steps, then values are
    #: exchanged, so a direct-feedthrough controller acts one step later)
    master: str = "sample-and-hold"
    horizon: float = 1.0
    step: float = 1e-3
    tolerance: float | None = None
    record_every: int = 10
    controller: object = None
    plant: dict[str, float] = field(default_factory=dict)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    thresholds: dict[str, float] = field(default_factory=dict)
    sweep: dict[str, tuple] = field(default_factory=dict)
    source: str = ""

    def validate(self) -> None:
        """Raise :class:`ScenarioError` when the run cannot be meaningful (nothing by default)."""

    def joint_start_values(self) -> dict[str, float]:
        """``q[i]``, ``qd[i]`` start values from ``q0`` and ``qd0``."""
        vals = {f"q[{i + 1}]": float(v) for i, v in enumerate(self.q0)}
        vals.update({f"qd[{i + 1}]": float(v) for i, v in enumerate(self.qd0)})
        return vals

    def expand(self) -> list:
        """The runs of a sweep (the scenario itself when there is none)."""
        if not self.sweep:
            return [self]
        keys = list(self.sweep)
        runs = []
        for combo in itertools.product(*(self.sweep[k] for k in keys)):
            s = replace(self, sweep={})
            label = []
            for key, val in zip(keys, combo):
                s = _set_path(s, key, val, self.source)
                label.append(f"{key.split('.')[-1]}={val:g}" if isinstance(val, (int, float)) else f"{key}={val}")
            runs.append(replace(s, name=f"{self.name}[{','.join(label)}]"))
        return runs



def _set_path(s: ScenarioBase, key: str, val, src: str) -> ScenarioBase:
    if key.startswith("controller."):
        sub = key.split(".", 1)[1]
        ccls = type(s.controller)
        if sub not in {f.name for f in fields(ccls)}:
            raise ScenarioError(f"{src}: sweep key {key!r}: {ccls.__name__} has no field {sub!r}")
        return replace(s, controller=replace(s.controller, **{sub: _check_field(ccls, sub, val, src, key)}))
    if key.startswith("plant."):
        return replace(s, plant={**s.plant, key.split(".", 1)[1]: _number(val, src, key)})
    if key in {f.name for f in fields(type(s))} - {"controller", "plant", "sweep", "bounds", "thresholds"}:
        return replace(s, **{key: _check_field(type(s), key, val, src, key)})
    raise ScenarioError(f"{src}: unknown sweep key {key!r}")


def _number(v, src, key) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScenarioError(f"{src}: {key} must be a finite number, got {v!r}")
    return float(v)


#: master algorithms of :func:`harness.cosim.simulate`
MASTERS = ("sample-and-hold", "jacobi")
#: fields every scenario shares that must be positive
_POSITIVE = {"horizon", "step", "tolerance"}


def _check_field(cls, name: str, v: Any, src: str, key: str):
    """Type-check one value against the dataclass field ``name`` of ``cls``."""
    f = fields_by_name(cls)[name]
    typ = str(f.type)
    sizes = getattr(cls, "SIZES", {})
    positive = _POSITIVE | getattr(cls, "POSITIVE", set())
    nonneg = getattr(cls, "NONNEG", set())
    if typ.startswith("tuple") or name in sizes:
        if typ.startswith("float") and not isinstance(v, list):      # a number or a list (e.g. theta_hat0)
            return _number(v, src, key)
        if v is None and "None" in typ:
            return None
        if not isinstance(v, list):
            raise ScenarioError(f"{src}: {key} must be a list of numbers, got {v!r}")
        n = sizes.get(name)
        if n is not None and len(v) != n:
            raise ScenarioError(f"{src}: {key} must have {n} numbers, got {len(v)}")
        vals = tuple(_number(x, src, key) for x in v)
        if name in positive and vals and min(vals) <= 0:
            raise ScenarioError(f"{src}: {key} must be positive")
        return vals
    if "int" in typ and "float" not in typ:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ScenarioError(f"{src}: {key} must be an integer, got {v!r}")
        if name == "fmi_version" and v not in (2, 3):
            raise ScenarioError(f"{src}: {key} must be 2 or 3, got {v}")
        if name == "record_every" and v < 1:
            raise ScenarioError(f"{src}: {key} must be at least 1, got {v}")
        return v
    if "float" in typ:
        if v is None and "None" in typ:
            return None
        x = _number(v, src, key)
        if name in positive and x <= 0:
            raise ScenarioError(f"{src}: {key} must be positive, got {v!r}")
        if name in nonneg and x < 0:
            raise ScenarioError(f"{src}: {key} must not be negative, got {v!r}")
        return x
    if "str" in typ:
        if not isinstance(v, str):
            raise ScenarioError(f"{src}: {key} must be a string, got {v!r}")
        choices = getattr(cls, "CHOICES", {}).get(name)
        if choices is not None and v not in choices:
            raise ScenarioError(f"{src}: {key} must be one of {', '.join(choices)}, got {v!r}")
        if name == "interface" and v not in ("CS", "ME"):
            raise ScenarioError(f"{src}: {key} must be 'CS' or 'ME', got {v!r}")
        if name == "master" and v not in MASTERS:
            raise ScenarioError(f"{src}: {key} must be one of {', '.join(MASTERS)}, got {v!r}")
        return v
    return v


def fields_by_name(cls) -> dict:
    return {f.name: f for f in fields(cls)}


def parse_scenario(data: dict, source: str = "<scenario>") -> ScenarioBase:
    """Build the scenario of its system from parsed TOML data, checking every key.

    The system is the one named by ``system`` (a registered name, or a folder or ``.py``
    file relative to ``source``) or, without it, the registered system of ``model``.
    """
    from . import system as systems

    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario must be a table")
    if "name" not in data:
        raise ScenarioError(f"{source}: missing key 'name'")
    data = dict(data)
    named = data.pop("system", None)
    if named is not None:
        if not isinstance(named, str) or not named:
            raise ScenarioError(f"{source}: system must be a system name or a path, got {named!r}")
        if named in systems.registry() and "/" not in named and named != ".":
            sys_ = systems.get(named)
        else:
            base = Path(source).parent if not source.startswith("<") else Path.cwd()
            sys_ = systems.load_path(base / named, source)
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
        sys_ = systems.by_model(model, source)
    cls = sys_.scenario
    ccls = fields_by_name(cls)["controller"].default_factory
    top = {f.name for f in fields(cls)} - {"source"} - set(cls.INITIAL.values())
    allowed = top | {"initial"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ScenarioError(f"{source}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    kw: dict[str, Any] = {"source": source}
    for key, val in data.items():
        if key == "controller":
            if not isinstance(val, dict):
                raise ScenarioError(f"{source}: [controller] must be a table")
            names = {f.name for f in fields(ccls)}
            bad = sorted(set(val) - names)
            if bad:
                raise ScenarioError(f"{source}: unknown key(s) in [controller]: {', '.join(bad)}; "
                                    f"allowed: {', '.join(sorted(names))}")
            kw["controller"] = ccls(**{k: _check_field(ccls, k, v, source, f"controller.{k}") for k, v in val.items()})
        elif key == "initial":
            if not isinstance(val, dict) or set(val) - set(cls.INITIAL):
                raise ScenarioError(f"{source}: [initial] takes only {', '.join(cls.INITIAL)}")
            for k, v in val.items():
                kw[cls.INITIAL[k]] = _check_field(cls, cls.INITIAL[k], v, source, f"initial.{k}")
        elif key in ("plant", "thresholds"):
            if not isinstance(val, dict):
                raise ScenarioError(f"{source}: [{key}] must be a table")
            kw[key] = {str(k): _number(v, source, f"{key}.{k}") for k, v in val.items()}
        elif key == "bounds":
            if not isinstance(val, dict):
                raise ScenarioError(f"{source}: [bounds] must be a table")
            b = {}
            for k, v in val.items():
                if not isinstance(v, list) or len(v) != 2:
                    raise ScenarioError(f"{source}: bounds.{k} must be [low, high]")
                lo, hi = (_number(x, source, f"bounds.{k}") for x in v)
                if lo >= hi:
                    raise ScenarioError(f"{source}: bounds.{k}: low must be below high")
                b[str(k)] = (lo, hi)
            kw["bounds"] = b
        elif key == "sweep":
            if not isinstance(val, dict):
                raise ScenarioError(f"{source}: [sweep] must be a table")
            sw = {}
            for k, v in val.items():
                if not isinstance(v, list) or not v:
                    raise ScenarioError(f"{source}: sweep.{k} must be a non-empty list")
                sw[str(k)] = tuple(v)
            kw["sweep"] = sw
        else:
            kw[key] = _check_field(cls, key, val, source, key)
    for key in ("fmu", "controller_fmu"):
        if kw.get(key) and (key == "fmu" or kw[key].endswith(".fmu")):
            f = Path(kw[key])
            kw[key] = str(f if f.is_absolute() or source.startswith("<") else Path(source).parent / f)
    s = cls(**kw)
    n = s.horizon / s.step
    if abs(n - round(n)) > 1e-6 * n:
        raise ScenarioError(f"{source}: horizon {s.horizon} is not a multiple of step {s.step}")
    for run in s.expand():          # every swept value is checked too
        run.validate()
    return s


def load_scenario(path) -> ScenarioBase:
    """Read and check a TOML scenario file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read: {exc}") from None
    return parse_scenario(data, str(path))

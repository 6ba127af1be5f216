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
import os
import typing
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

from pydantic import Field, with_config

if typing.TYPE_CHECKING:
    from .controller import Controller

from .errors import ScenarioError
from .schema import (
    FORBID,
    Finite,
    Interval,
    PosInt,
    Positive,
    check,
    check_value,
    validate,
)

__all__ = ["ScenarioBase", "MASTERS", "parse_scenario", "load_scenario"]


#: master algorithms of :func:`harness.cosim.simulate`
Master = Literal["sample-and-hold", "jacobi"]
MASTERS = typing.get_args(Master)


@with_config(FORBID)
@dataclass(frozen=True)
class ScenarioBase:
    """What every system's scenario shares: the run settings, sweeps, validation.

    A system's scenario is a frozen dataclass deriving from this one. It redeclares
    ``model``, ``controller`` (with its controller spec, a frozen dataclass, as
    ``default_factory``) and whatever defaults differ (``horizon``, ``step``), adds its
    initial state, and sets the class variables

    - ``system``: the name of its :class:`~harness.system.System`;
    - ``INITIAL``: keys of the ``[initial]`` table -> field names;

    and the methods ``make_controller()``, ``start_values()``, ``state_names()``. Fields are
    annotated with the types of :mod:`harness.schema` (``Positive``, ``Vec4``, ``Literal``
    choices ...): they are the schema the file is checked against.
    """

    system: ClassVar[str] = ""
    INITIAL: ClassVar[dict[str, str]] = {}

    name: str
    model: str = ""
    description: str = ""
    #: a plant FMU exported by another tool, used instead of building ``model`` (path relative
    #: to the scenario file); its variables must carry the model's names
    fmu: str = ""
    fmi_version: Literal[2, 3] = 2
    interface: Literal["CS", "ME"] = "CS"
    #: run the law as an FMU: the name of one of the system's controller FMUs (``fmus/fmi<N>/<name>.fmu``,
    #: its parameters from this scenario), or a path to a controller FMU (relative to the scenario file)
    controller_fmu: str = ""
    #: master algorithm: "sample-and-hold" (plant steps, the controller sees its fresh outputs and
    #: acts at once) or "jacobi" (libcosim's fixed step: every unit steps, then values are
    #: exchanged, so a direct-feedthrough controller acts one step later)
    master: Master = "sample-and-hold"
    horizon: Positive = 1.0
    #: a run that has not settled at ``horizon`` is continued up to this time [s] (default
    #: 10 × horizon; equal to horizon: never continued), see :meth:`harness.study.Runner.run_checked`
    max_horizon: Positive | None = None
    step: Positive = 1e-3
    tolerance: Positive | None = None
    record_every: PosInt = 10
    controller: Any = None
    plant: dict[str, Finite] = field(default_factory=dict)
    bounds: dict[str, Interval] = field(default_factory=dict)
    thresholds: dict[str, Finite] = field(default_factory=dict)
    #: dotted key -> the values it takes (non-empty)
    sweep: dict[str, Annotated[tuple[Any, ...], Field(min_length=1)]] = field(default_factory=dict)
    source: str = ""

    def validate(self) -> None:
        """Raise :class:`ScenarioError` when the run cannot be meaningful (nothing by default)."""

    # -- what each system's scenario defines ------------------------------------------------
    def make_controller(self) -> Controller:
        """The Python law of this run."""
        raise NotImplementedError(f"{type(self).__name__} does not define make_controller()")

    def start_values(self) -> dict[str, float]:
        """Start values and parameters of the plant FMU for this run."""
        raise NotImplementedError(f"{type(self).__name__} does not define start_values()")

    def state_names(self) -> tuple[str, ...]:
        """The plant's state variables, in the order the linearisation uses."""
        raise NotImplementedError(f"{type(self).__name__} does not define state_names()")

    def joint_start_values(self) -> dict[str, float]:
        """``q[i]``, ``qd[i]`` start values from the system's ``q0`` and ``qd0`` fields."""
        q0: tuple[float, ...] = getattr(self, "q0")
        qd0: tuple[float, ...] = getattr(self, "qd0")
        vals = {f"q[{i + 1}]": float(v) for i, v in enumerate(q0)}
        vals.update({f"qd[{i + 1}]": float(v) for i, v in enumerate(qd0)})
        return vals

    def expand(self) -> list[ScenarioBase]:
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



def _set_path(s: ScenarioBase, key: str, val: Any, src: str) -> ScenarioBase:
    if key.startswith("controller."):
        sub = key.split(".", 1)[1]
        ccls = type(s.controller)
        if sub not in {f.name for f in fields(ccls)}:
            raise ScenarioError(f"{src}: sweep key {key!r}: {ccls.__name__} has no field {sub!r}")
        return replace(s, controller=replace(s.controller, **{sub: check_value(ccls, sub, val, src, key)}))
    if key.startswith("plant."):
        return replace(s, plant={**s.plant, key.split(".", 1)[1]: check(Finite, val, src, key)})
    if key in {f.name for f in fields(type(s))} - {"controller", "plant", "sweep", "bounds", "thresholds", "source"}:
        return replace(s, **{key: check_value(type(s), key, val, src, key)})
    raise ScenarioError(f"{src}: unknown sweep key {key!r}")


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
    n = s.horizon / s.step
    if abs(n - round(n)) > 1e-6 * n:
        raise ScenarioError(f"{source}: horizon {s.horizon} is not a multiple of step {s.step}")
    if s.max_horizon is not None and s.max_horizon < s.horizon:
        raise ScenarioError(f"{source}: max_horizon {s.max_horizon} is shorter than the horizon {s.horizon}")
    from .limits import check_run_size

    longest = s.max_horizon or 10.0 * s.horizon
    check_run_size(longest, s.step, s.record_every,
                   f"{source}: {s.name}" + (f" (continued up to max_horizon = {longest:g} s)" if longest > s.horizon
                                            else ""))
    for run in s.expand():          # every swept value is checked too
        run.validate()
    return s


def load_scenario(path: str | os.PathLike[str]) -> ScenarioBase:
    """Read and check a TOML scenario file."""
    from .limits import load_toml

    path = Path(path)
    return parse_scenario(load_toml(path, "scenario"), str(path))

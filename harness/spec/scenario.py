"""Scenario files: one closed-loop run (or a sweep of runs) of a system, in plain TOML.

A scenario names its system by ``model`` (the model of a registered system) or by
``system`` (a registered name, or a path to a system folder, relative to the file); the
system's scenario class is the schema (:mod:`harness.spec.system`). A ``[sweep]`` table (each key
a dotted path, each value a list) makes the cartesian product of runs. Unknown keys, wrong
types and out-of-range values raise :class:`~harness.base.errors.ScenarioError` naming the file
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

from harness.sim.masters import MASTERS as _MASTER_TABLE

if typing.TYPE_CHECKING:
    from harness.base.controller import Controller

from harness.base.errors import ScenarioError
from harness.base.schema import (
    FORBID,
    Finite,
    Interval,
    PosInt,
    Positive,
    check,
    check_value,
)

__all__ = ["ScenarioBase", "MASTERS"]


#: master algorithms of :func:`harness.sim.cosim.simulate`: the names of the table
#: :data:`harness.sim.masters.MASTERS`
MASTERS = tuple(_MASTER_TABLE)
if typing.TYPE_CHECKING:
    Master = str
else:
    Master = Literal[MASTERS]


@with_config(FORBID)
@dataclass(frozen=True)
class ScenarioBase:
    """What every system's scenario shares: the run settings, sweeps, validation.

    A system's scenario is a frozen dataclass deriving from this one. It redeclares
    ``model``, ``controller`` (with its controller spec, a frozen dataclass, as
    ``default_factory``) and whatever defaults differ (``horizon``, ``step``), adds its
    initial state, and sets the class variables

    - ``system``: the name of its :class:`~harness.spec.system.System`;
    - ``INITIAL``: keys of the ``[initial]`` table -> field names;

    and the methods ``make_controller()``, ``start_values()``, ``state_names()``. Fields are
    annotated with the types of :mod:`harness.base.schema` (``Positive``, ``Vec4``, ``Literal``
    choices ...): they are the schema the file is checked against.
    """

    system: ClassVar[str] = ""
    _SYSTEM: ClassVar[Any] = None    #: the System object, set when the system is declared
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
    #: master algorithm, a name of :data:`harness.sim.masters.MASTERS`: "sample-and-hold" (plant
    #: steps, the controller sees its fresh outputs and acts at once), "jacobi" (libcosim's fixed
    #: step: every unit steps, then values are exchanged, so a direct-feedthrough controller acts
    #: one step later), ...
    master: Master = "sample-and-hold"
    #: how a Python law runs: "auto" compiles it into C where it can (a law the system declares
    #: with the math interface, a Co-Simulation plant, sample-and-hold; results bit-identical,
    #: :mod:`harness.toolchain.lawcache`), "interpreted" keeps it in Python
    law_mode: Literal["auto", "interpreted"] = "auto"
    #: the master's own options (``[master_options]``; each master says which it takes)
    master_options: dict[str, Any] = field(default_factory=dict)
    horizon: Positive = 1.0
    #: a run that has not settled at ``horizon`` is continued up to this time [s] (default
    #: 10 × horizon; equal to horizon: never continued), see :meth:`harness.studies.runner.Runner.run_checked`
    max_horizon: Positive | None = None
    step: Positive = 1e-3
    tolerance: Positive | None = None
    record_every: PosInt = 10
    controller: Any = None
    plant: dict[str, Finite] = field(default_factory=dict)
    #: ``[bounds]``: ``name = [low, high]`` on a recorded variable; leaving it ends the run with
    #: the reason (a failed run), e.g. ``"qd[1]" = [-50.0, 50.0]``
    bounds: dict[str, Interval] = field(default_factory=dict)
    #: every recorded state beyond ± this size (SI units) ends the run as diverged, with the
    #: reason, unless ``[bounds]`` bounds that state itself (a divergence bound by default)
    divergence_bound: Positive = 1e6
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

    @classmethod
    def system_of(cls) -> Any:
        """The :class:`~harness.spec.system.System` this scenario class belongs to."""
        if cls._SYSTEM is None:
            raise TypeError(f"{cls.__name__} is not the scenario class of a declared System")
        return cls._SYSTEM

    def start_values(self) -> dict[str, float]:
        """Start values and parameters of the plant FMU for this run."""
        raise NotImplementedError(f"{type(self).__name__} does not define start_values()")

    def state_names(self) -> tuple[str, ...]:
        """The plant's state variables, in the order the linearisation uses."""
        raise NotImplementedError(f"{type(self).__name__} does not define state_names()")

    def plant_fmu(self, fmu_dir: str | os.PathLike[str]) -> Path:
        """The plant FMU a run of this scenario opens: its ``fmu``, else ``fmu_dir/fmi<N>/<model>.fmu``."""
        return Path(self.fmu) if self.fmu else Path(fmu_dir) / f"fmi{self.fmi_version}" / f"{self.model}.fmu"

    def run_bounds(self, recorded: tuple[str, ...] | list[str]) -> dict[str, tuple]:
        """The bounds a run of this scenario is held to: ``[bounds]``, and ± ``divergence_bound``
        on each of the :meth:`state_names` among ``recorded`` that ``[bounds]`` leaves free (its
        note says, in the run's reason, that the run diverged)."""
        d = float(self.divergence_bound)
        try:
            states = self.state_names()
        except NotImplementedError:
            states = ()
        out: dict[str, tuple] = {n: (-d, d, f"diverged (divergence_bound = {d:g})") for n in states
                                 if n in recorded and n not in self.bounds}
        out.update(self.bounds)
        return out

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

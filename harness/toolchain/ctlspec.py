"""Controller FMUs as a system declares them and as the bench runs them in the loop.

:class:`ControllerFMU` (with its :class:`Signal` and :class:`Parameter` records) is what a system
declares; :class:`FMUController` puts a built controller FMU behind the
:class:`~harness.base.controller.Controller` interface; :func:`resolve`, :func:`parameters_for`
and :func:`controller_for` find a scenario's. Nothing here needs the Modelica tool chain or
CasADi: building the FMUs is :mod:`harness.toolchain.ctlfmu`.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from harness.base.controller import Controller
from harness.base.errors import BindingError, FMUError, ScenarioError
from harness.fmi.fmu import FMU

log = logging.getLogger(__name__)

__all__ = ["Signal", "Parameter", "ControllerFMU", "FMUController", "controller_fmu_path", "resolve",
           "parameters_for", "controller_for"]


@dataclass(frozen=True)
class Signal:
    """An input or output of a controller FMU."""

    name: str
    unit: str = ""
    description: str = ""
    #: start value of an input (the plant's output at its initial state), so that the law's
    #: outputs are defined before a master's first exchange (FMI 2.0 §2.2.7, ``start``)
    start: float = 0.0


@dataclass(frozen=True)
class Parameter:
    """A parameter of a controller FMU (gains, targets, the nominal model)."""

    name: str
    value: float
    unit: str = ""
    description: str = ""


@dataclass(frozen=True)
class ControllerFMU:
    """A controller law a system ships as an FMU.

    Attributes
    ----------
    name : str
        Model identifier and file stem (``fmus/fmi2/<name>.fmu``).
    description : str
        What the law is (with its equation numbers).
    inputs : tuple of Signal
        The plant outputs it measures (named as in the plant), in the order of the
        Python law's ``reads``.
    outputs : tuple of Signal
        The plant inputs it computes, in the order of ``writes``.
    integrals : tuple of Signal
        Trapezoid integrals (``W_c``, ``theta_hat[1]``, ...), also outputs; the Python
        law's ``signal_names``.
    parameters : tuple of Parameter
        Gains, targets, nominal model, initial values of the integrals.
    law : callable
        ``law(y, p, I, mt) -> (u, rates, I0)`` with dicts of symbols by name: the outputs
        (may use the integrals I), the integrands (of y and p only) and the start values
        (of p). ``mt`` is the math module to use (:mod:`casadi` here).
    python : callable
        ``python(p) -> Controller``: the Python law with parameter values ``p`` (a dict).
    parameters_of : callable
        ``parameters_of(scenario) -> dict``: the parameter values a scenario implies.
    implements : callable
        ``implements(scenario) -> bool``: whether the scenario's law is this one.
    """

    name: str
    description: str
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    integrals: tuple[Signal, ...]
    parameters: tuple[Parameter, ...]
    law: Callable
    python: Callable
    parameters_of: Callable
    implements: Callable = field(default=lambda scenario: False)

    @property
    def defaults(self) -> dict[str, float]:
        return {p.name: p.value for p in self.parameters}



def controller_fmu_path(fmu_dir: Path, name: str, fmi_version: int) -> Path:
    return Path(fmu_dir) / f"fmi{fmi_version}" / f"{name}.fmu"


class FMUController(Controller):
    """A controller FMU behind the :class:`Controller` interface of the bench's master.

    ``__call__(t, y)`` sets the FMU's inputs and returns its outputs (direct feedthrough);
    ``observe`` after the plant's step advances the FMU by ``doStep`` over the same interval
    with the inputs of its start, as the sample-and-hold master expects. The integrals are
    the controller signals. For libcosim's fixed-step master (inputs exchanged after every
    unit stepped) see :meth:`jacobi_step`.

    Parameters
    ----------
    fmu : harness.fmi.fmu.FMU
        The controller FMU (Co-Simulation).
    reads, writes : tuple of str
        Plant outputs it measures and plant inputs it computes: its own inputs and outputs.
    signal_names : tuple of str
        Outputs recorded as controller signals (the integrals).
    parameters : dict
        Parameter values set before initialisation.
    """

    def __init__(self, fmu, reads, writes, signal_names=(), parameters: dict | None = None,
                 units: dict | None = None):
        for names, causality in ((reads, "input"), (writes, "output"), (signal_names, "output")):
            for n in names:
                v = fmu.variables.get(n)
                if v is None or v.causality != causality:
                    raise BindingError(f"controller FMU {fmu.name!r} ({fmu.path.name}) has no {causality} {n!r}")
        self.fmu = fmu
        self.reads, self.writes, self.signal_names = tuple(reads), tuple(writes), tuple(signal_names)
        self.units = dict(units or {})
        self.parameters = dict(parameters or {})
        self.inst = fmu.instantiate("CS", f"{fmu.name}_ctl")
        self._set = self.inst.setter(fmu.vrs(self.reads))
        self._get = self.inst.getter(fmu.vrs(self.writes))
        self._sig = self.inst.getter(fmu.vrs(self.signal_names)) if self.signal_names else (lambda: np.zeros(0))
        self._step = self.inst.stepper()
        self.start_time = 0.0

    def reset(self) -> None:
        self.inst.reset()
        self.inst.setup(start_time=self.start_time, values=self.parameters)

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        self._set(y)
        return self._get().copy()

    def observe(self, t: float, y: np.ndarray, h: float) -> None:
        self._step(t - h, h)          # the FMU's inputs are still those of t - h, as the plant's were

    def jacobi_step(self, t: float, h: float) -> np.ndarray:
        """libcosim's fixed step: doStep with the inputs of t, then the outputs before new inputs arrive."""
        self._step(t, h)
        return self._get().copy()

    def set_measurements(self, y: np.ndarray) -> None:
        self._set(y)

    def signals(self) -> np.ndarray:
        return self._sig().copy()

    def close(self) -> None:
        self.inst.free()



def resolve(scenario, fmu_dir: Path) -> tuple[ControllerFMU | None, Path]:
    """The spec (None for a foreign FMU the system does not name) and FMU path of ``scenario.controller_fmu``.

    Without a ``controller_fmu``: the system's controller FMU that implements the scenario's law.

    Raises
    ------
    ScenarioError
        The name is none of the system's controller FMUs, the FMU's law is not the scenario's,
        or (without a name) no controller FMU of the system implements it.
    """
    name = scenario.controller_fmu
    sys_ = scenario.system_of()
    specs = {c.name: c for c in sys_.controller_fmus}
    fits = [c.name for c in sys_.controller_fmus if c.implements(scenario)]
    where = scenario.source or scenario.name
    if name.endswith(".fmu"):
        path = Path(name)
        return specs.get(path.stem), path
    if not name:
        if not fits:
            raise ScenarioError(f"{where}: system {sys_.name!r} has no controller FMU for this scenario's law "
                                f"(it has: {', '.join(specs) or 'none'}; a deliberate fault has none)")
        name = fits[0]
    if name not in specs:
        raise ScenarioError(f"{where}: controller_fmu {name!r} is not a controller FMU of system {sys_.name!r} "
                            f"(it has: {', '.join(specs) or 'none'}; or give a path to an .fmu)")
    if name not in fits:
        raise ScenarioError(f"{where}: controller_fmu {name!r} does not implement this scenario's law"
                            f" (fits: {', '.join(fits) or 'none: a deliberate fault has no FMU'})")
    return specs[name], controller_fmu_path(fmu_dir, name, scenario.fmi_version)


def parameters_for(spec: ControllerFMU | None, scenario) -> dict:
    """The FMU parameter values ``scenario`` implies (none for a foreign FMU the system does not name)."""
    return spec.parameters_of(scenario) if spec is not None else {}


def controller_for(scenario, fmu_dir: Path) -> FMUController:
    """The controller FMU of ``scenario`` behind the :class:`Controller` interface.

    Names, inputs and outputs come from the system's spec (or, for a foreign FMU, from the
    scenario's Python law), parameters from the scenario.
    """

    spec, path = resolve(scenario, fmu_dir)
    if not path.exists():
        raise FMUError(f"controller FMU {path} does not exist (python -m harness build writes the system's)")
    py = scenario.make_controller()
    return FMUController(FMU(path), py.reads, py.writes, py.signal_names, parameters_for(spec, scenario),
                         units=py.units)

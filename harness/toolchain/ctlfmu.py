"""Controller laws as Co-Simulation FMUs, and controller FMUs in the closed loop.

A system declares its laws as :class:`ControllerFMU` records. The FMU's C code is generated
from the *same Python function* that the bench's Python law calls. That function is
evaluated once on CasADi symbols (``mt=casadi`` in place of :mod:`math`), and CasADi writes
the expression graph as C, which the bench's runtime (``harness/runtime``) wraps in FMI 2.0
and FMI 3.0 Co-Simulation. So the FMU and the Python law do the same floating-point
operations in the same order, and the tests hold them to 1e-12.

Why not Modelica? The law's integrators (Θ̂ of eq 37, the damping work W_c) are
discrete-time: trapezoid per communication step, as on a real controller and as the Python
law does. The Modelica path of the bench (pymoca) refuses discrete variables and ``when``.
Generating from the one nominal model also leaves no second copy of the law to drift.

Semantics of a sampled controller FMU (direct feedthrough):

- the outputs at a communication point t_k are ``law(y_k, I_k)``, with the inputs y_k the
  master set at t_k;
- each trapezoid integral is ``I_k = I_{k-1} + h/2 (r(y_{k-1}) + r(y_k))``, ``I_0`` a parameter,
  evaluated with the inputs of the current point;
- ``doStep(t_k, h)`` commits I_k and r(y_k); the next point's inputs give I_{k+1}.

This is the Python law's ``__call__``/``observe`` sequence under the bench's sample-and-hold
master, hence the 1e-10 m agreement of the closed loops (:class:`FMUController`).
"""
from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from harness.base.controller import Controller
from harness.base.errors import BindingError, BuildError, FMUError, ScenarioError
from harness.fmi.fmu import FMU
from harness.toolchain.build import __version__, package_fmus
from harness.toolchain.frontend import FlatModel, Variable
from harness.toolchain.symbolic import ExplicitModel

log = logging.getLogger(__name__)

__all__ = ["Signal", "Parameter", "ControllerFMU", "explicit_model", "build_controller", "FMUController",
           "controller_fmu_path", "build_system_controllers", "outputs_at_start", "resolve", "parameters_for",
           "controller_for"]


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


def explicit_model(spec: ControllerFMU):
    """The law as an :class:`~harness.toolchain.symbolic.ExplicitModel` with discrete states.

    No continuous states; outputs ``z = (u, I)``; discrete states
    ``d = (S, r_prev, h_last, started)`` with ``S`` the integrals at the last communication
    point and ``r_prev`` their integrands there.
    """
    import casadi as ca

    y = {s.name: ca.SX.sym(s.name) for s in spec.inputs}
    p = {q.name: ca.SX.sym(q.name) for q in spec.parameters}
    I_sym = {s.name: ca.SX.sym(s.name) for s in spec.integrals}
    u, rates, I0 = spec.law(y, p, I_sym, ca)
    u, rates, I0 = list(u), list(rates), list(I0)
    nI = len(spec.integrals)
    if len(u) != len(spec.outputs) or len(rates) != nI or len(I0) != nI:
        raise ValueError(f"controller FMU {spec.name}: the law returned {len(u)} outputs, {len(rates)} "
                         f"integrands and {len(I0)} start values for {len(spec.outputs)} outputs and {nI} integrals")
    Iv = ca.vertcat(*I_sym.values()) if nI else ca.SX(0, 1)
    r = ca.vertcat(*rates) if nI else ca.SX(0, 1)
    if nI and ca.depends_on(r, Iv):
        raise ValueError(f"controller FMU {spec.name}: the integrands must not depend on the integrals")
    S = ca.SX.sym("S", nI)
    r_prev = ca.SX.sym("r_prev", nI)
    h_last = ca.SX.sym("h_last")
    started = ca.SX.sym("started")
    h = ca.SX.sym("h_step")
    S_eff = ca.vertcat(*[ca.if_else(started, S[i], I0[i]) for i in range(nI)]) if nI else ca.SX(0, 1)
    I_now = S_eff + 0.5 * h_last * (r_prev + r)        # trapezoid, as the Python law's observe()
    u_expr = ca.vertcat(*u)
    if nI:
        u_expr = ca.substitute(u_expr, Iv, I_now)
    z = ca.vertcat(u_expr, I_now)
    d = ca.vertcat(S, r_prev, h_last, started)
    d_next = ca.vertcat(I_now, r, h, ca.SX(1.0))
    t = ca.SX.sym("time")
    outs = spec.outputs + spec.integrals
    desc_hash = hashlib.sha256(repr((spec.name, spec.inputs, outs, spec.parameters, str(z), str(d_next))).encode())
    flat = FlatModel(
        name=spec.name, description=spec.description, source=Path(f"<controller {spec.name}>"),
        source_hash=desc_hash.hexdigest(), t=t, x=ca.SX(0, 1), dx=ca.SX(0, 1),
        z=ca.vertcat(*[ca.SX.sym(s.name) for s in outs]),
        u=ca.vertcat(*y.values()), p=ca.vertcat(*p.values()), residual=ca.SX(0, 1), calculated=ca.SX(0, 1),
        states=(),
        algebraics=tuple(Variable(s.name, "algebraic", unit=s.unit, description=s.description, is_output=True)
                         for s in outs),
        inputs=tuple(Variable(s.name, "input", unit=s.unit, description=s.description, start=float(s.start))
                     for s in spec.inputs),
        parameters=tuple(Variable(q.name, "parameter", unit=q.unit, description=q.description, start=q.value)
                         for q in spec.parameters),
        calculated_parameters=(),
        documentation=f"<p>Sampled controller: outputs with direct feedthrough of the inputs; "
                      f"integrals {', '.join(s.name for s in spec.integrals) or '(none)'} by the trapezoidal "
                      "rule per communication step.</p>")
    return ExplicitModel(flat=flat, xdot=ca.SX(0, 1), z=z, blocks=(), d=d, d_next=d_next, h_step=h,
                         d_start=(0.0,) * (2 * nI + 2))


def outputs_at_start(em: ExplicitModel) -> dict[str, float]:
    """The controller FMU's outputs at its inputs' and parameters' start values, as a master
    that reads them before its first exchange sees them."""
    import casadi as ca

    f = em.flat
    fn = ca.Function("z0", [f.t, f.u, f.p, em.d, em.h_step], [em.z])
    u0 = ca.DM([float(v.start or 0.0) for v in f.inputs])
    p0 = ca.DM([float(v.start or 0.0) for v in f.parameters])
    z0 = np.asarray(fn(0.0, u0, p0, ca.DM(list(em.d_start)), 0.0), dtype=float).ravel()
    return {v.name: float(x) for v, x in zip(f.algebraics, z0)}


def build_controller(spec: ControllerFMU, out_dir: Path, fmi_versions: tuple[int, ...] = (2, 3)) -> dict[int, Path]:
    """Write ``out_dir/fmi<N>/<spec.name>.fmu`` (Co-Simulation, C sources, x86_64-linux binary).

    Raises
    ------
    BuildError
        The law's outputs are not finite at the inputs' start values (a master may read them
        before its first exchange): the message names them and asks for start values at which
        the law is defined (:attr:`Signal.start`).
    """
    import casadi as ca

    em = explicit_model(spec)
    bad = {n: v for n, v in outputs_at_start(em).items() if not np.isfinite(v)}
    if bad:
        starts = ", ".join(f"{s.name} = {s.start:g}" for s in spec.inputs)
        raise BuildError(f"controller FMU {spec.name}: output(s) {', '.join(bad)} are not finite at the inputs' "
                         f"start values ({starts}); give the inputs start values at which the law is defined "
                         "(Signal(..., start=...), e.g. the plant's initial outputs)")
    tool = (f"manifold-stability bench {__version__} (controller FMU generated with CasADi "
            f"{getattr(ca, '__version__', '?')})")
    return package_fmus(em, out_dir, tool,
                        f"Generated from the bench's Python law by {tool}.", fmi_versions=fmi_versions,
                        model_exchange=False)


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


def build_system_controllers(systems, out_dir: Path) -> list[Path]:
    """Build the controller FMUs of ``systems`` (FMI 2 and 3) into ``out_dir``; returns the paths
    (each logged at info level)."""
    out = []
    for sys_ in systems:
        for spec in sys_.controller_fmus:
            for v, p in sorted(build_controller(spec, out_dir).items()):
                out.append(p)
                log.info("built %s (FMI %d.0, CS: controller %s of system %r)", p, v, spec.name, sys_.name)
    return out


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

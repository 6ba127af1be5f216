"""Co-simulation master: an FMU (CS or ME) in closed loop with a :class:`Controller`.

The loop samples the FMU's outputs every communication step ``h``, calls the controller,
holds its inputs over the next step (zero-order hold) and records outputs and controller
signals into a :class:`RunResult`. A run stops cleanly, with a reason, when the FMU reports
an error, a value becomes NaN or infinite, or a recorded value leaves a stated bound.
"""
from __future__ import annotations

import difflib
import logging
import math
import time as _time
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from . import compiled
from .controller import Controller
from .errors import BindingError, FMUError
from .fmu import FMU, Instance
from .units import same_dimension

log = logging.getLogger(__name__)

if typing.TYPE_CHECKING:
    from .ctlfmu import FMUController

__all__ = ["Binding", "bind", "RunResult", "bound_index", "sample_problem", "simulate"]


@dataclass(frozen=True)
class Binding:
    """A controller's names resolved to value references of one FMU."""

    read_vrs: tuple[int, ...]
    write_vrs: tuple[int, ...]
    record_names: tuple[str, ...]
    record_vrs: tuple[int, ...]
    track_names: tuple[str, ...] = ()     #: read at every communication step (RunResult.every_step)
    track_vrs: tuple[int, ...] = ()


def _closest(name: str, pool: Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(pool), n=5, cutoff=0.4)
    return f"; closest: {', '.join(close)}" if close else ""


def bind(fmu: FMU, controller: Controller, record: tuple[str, ...] | None = None,
         track: tuple[str, ...] = ()) -> Binding:
    """Check a controller's names, causalities and units against the modelDescription.

    ``record``: the variables recorded every ``record_every`` steps (default: every scalar
    Real output); ``track``: those read at every communication step as well.

    Raises
    ------
    BindingError
        Names the variable, the FMU and the closest existing names.
    """
    where = f"FMU {fmu.name!r} ({fmu.path.name})"
    readable = {n for n, v in fmu.variables.items() if v.causality in ("output", "local", "parameter",
                                                                        "calculatedParameter", "input")}
    ctl = type(controller).__name__
    scalar_real = lambda n: fmu.variables[n].type in ("Real", "Float64") and not fmu.variables[n].shape
    for verb, names, causality, pool in (("reads", controller.reads, "output", fmu.outputs),
                                         ("writes", controller.writes, "input", fmu.inputs)):
        for name in names:
            if name not in fmu.variables:
                raise BindingError(f"controller {ctl} {verb} {name!r}, which {where} "
                                   f"does not have{_closest(name, pool or fmu.variables)}")
            v = fmu.variables[name]
            if v.causality != causality:
                raise BindingError(f"controller {verb} {name!r}, but in {where} it has causality "
                                   f"{v.causality!r}, not {causality!r}{_closest(name, pool)}")
            if not scalar_real(name):
                raise BindingError(f"controller {verb} {name!r}, which in {where} is of type {v.type}"
                                   f"{' (an array)' if v.shape else ''}: the closed loop exchanges scalar "
                                   "Real/Float64 signals only")
    for name, unit in controller.units.items():
        if name in fmu.variables and unit is not None:
            have = fmu.variables[name].unit
            if not have:              # the FMU declares none (FMI makes units optional): nothing to compare
                continue
            try:
                ok = same_dimension(have, unit or "1")
            except ValueError:
                ok = have == (unit or "")
            if not ok:
                raise BindingError(f"unit mismatch for {name!r}: the controller assumes {unit!r}, "
                                   f"{where} declares {have!r}")
    rec = tuple(record) if record is not None else tuple(n for n in fmu.outputs if scalar_real(n))
    for name in rec + tuple(track):
        if name not in readable:
            raise BindingError(f"cannot record {name!r}: {where} has no such variable{_closest(name, readable)}")
        if not scalar_real(name):
            raise BindingError(f"cannot record {name!r}: in {where} it is of type {fmu.variables[name].type}; "
                               "the closed loop records scalar Real/Float64 signals")
    return Binding(tuple(fmu.vrs(controller.reads)), tuple(fmu.vrs(controller.writes)), rec,
                   tuple(fmu.vrs(rec)), tuple(track), tuple(fmu.vrs(track)))


@dataclass(frozen=True)
class RunResult:
    """Recorded signals of one closed-loop run."""

    t: np.ndarray                        #: sample times [s]
    names: tuple[str, ...]               #: recorded FMU variables
    values: np.ndarray                   #: shape (len(t), len(names))
    inputs: np.ndarray                   #: inputs applied from each sample on
    input_names: tuple[str, ...]
    signals: np.ndarray                  #: controller-side signals
    signal_names: tuple[str, ...]
    status: str                          #: "ok" or "failed"
    reason: str = ""                     #: why a failed run stopped
    wall_time: float = 0.0
    track_names: tuple[str, ...] = ()    #: outputs read at every communication step
    track_t: np.ndarray = field(default_factory=lambda: np.zeros(0))      #: every communication point [s]
    track: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))   #: shape (len(track_t), len(track_names))

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.names:
            return self.values[:, self.names.index(name)]
        if name in self.input_names:
            return self.inputs[:, self.input_names.index(name)]
        if name in self.signal_names:
            return self.signals[:, self.signal_names.index(name)]
        if name == "time":
            return self.t
        raise KeyError(f"run has no signal {name!r}{_closest(name, self.names + self.input_names + self.signal_names)}")

    def every_step(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(t, values)`` of ``name`` at every communication step where it was tracked
        (read as the recorder reads it: after the step's inputs are set), else at the
        recorded samples."""
        if name in self.track_names:
            return self.track_t, self.track[:, self.track_names.index(name)]
        return self.t, self[name]

    def stack(self, names: Iterable[str]) -> np.ndarray:
        """The signals ``names`` as columns, shape (len(t), len(names))."""
        return np.column_stack([self[n] for n in names])

    def to_dataframe(self) -> pd.DataFrame:
        """All signals as a pandas DataFrame indexed by time."""
        import pandas as pd

        data = np.column_stack([self.values, self.inputs, self.signals]) if len(self.t) else np.zeros((0, 0))
        cols = list(self.names) + list(self.input_names) + list(self.signal_names)
        df = pd.DataFrame(data, columns=cols)
        df.insert(0, "time", self.t)
        return df


def _finite(v: np.ndarray) -> bool:
    """Whether every value is finite: a Python sum first (NaN or ±inf anywhere makes it
    non-finite; about 0.4 µs against 3 µs for ``np.all(np.isfinite(v))`` on the loop's short
    vectors), the exact test only when the sum is not finite (it may overflow)."""
    return math.isfinite(sum(v.tolist())) or bool(np.all(np.isfinite(v)))


def bound_index(binding: Binding, bounds: dict[str, tuple[float, float]] | None) -> list[tuple]:
    """``(column, name, low, high)`` of each bound; a bound must be on a recorded variable."""
    out = []
    for name, (lo, hi) in (bounds or {}).items():
        if name not in binding.record_names:
            raise BindingError(f"bound on {name!r}, which is not recorded")
        out.append((binding.record_names.index(name), name, lo, hi))
    return out


def sample_problem(binding: Binding, vals: np.ndarray, bounds: list[tuple], t: float) -> str:
    """Why a recorded sample ends its run (non-finite value, bound left), or ``""``."""
    if not _finite(vals):
        bad = [nm for nm, v in zip(binding.record_names, vals) if not np.isfinite(v)]
        return f"non-finite value of {', '.join(bad)} at t = {t:.6g} s"
    for col, nm, lo, hi in bounds:
        if not lo <= vals[col] <= hi:
            return f"{nm} = {vals[col]:.6g} left its bound [{lo:g}, {hi:g}] at t = {t:.6g} s"
    return ""


def simulate(instance: Instance, controller: Controller, binding: Binding, *, horizon: float, h: float,
             start_values: dict[str, float] | None = None, tolerance: float | None = None,
             record_every: int = 1, bounds: dict[str, tuple[float, float]] | None = None,
             start_time: float = 0.0, master: str = "sample-and-hold") -> RunResult:
    """One closed-loop run from ``start_time`` over ``horizon`` with communication step ``h``.

    The instance is reset and initialised with ``start_values`` first, so one instance
    serves many runs.

    ``master`` is the algorithm:

    ``"sample-and-hold"`` (default)
        At t_k the controller reads the plant's outputs y_k and its inputs u_k = law(y_k) are
        held over [t_k, t_k + h); t_k = start + k h.
    ``"jacobi"``
        libcosim's fixed-step algorithm: plant and controller both step from t_k, then the
        outputs are exchanged; the inputs over [t_k+1, t_k+2) are what the controller
        output at t_k+1 before it saw y_k+1: a direct-feedthrough law acts one step later
        (u = law(y_k) over [t_k+1, t_k+2); at t_0 the initial exchange gives law(y_0)). Time
        as libcosim counts it: integer nanoseconds, t_k = (k · h_ns) / 1e9 and doStep's step
        h_ns / 1e9. A controller FMU (:class:`~harness.ctlfmu.FMUController`) steps with the
        plant; a Python law sees y_k at t_k, its output delayed by one step. Outputs are
        recorded as libcosim's observers see them: after the step, before the exchange (an
        output with direct feedthrough of u, like λ, still with the inputs of the step before).
    """
    if not (h > 0 and horizon > 0):
        raise ValueError(f"horizon and communication step must be positive (got {horizon}, {h})")
    if master not in ("sample-and-hold", "jacobi"):
        raise ValueError(f"unknown master algorithm {master!r} (sample-and-hold or jacobi)")
    from .limits import check_run_size

    check_run_size(horizon, h, record_every, f"run of {instance.fmu.name!r}")
    n = int(round(horizon / h))
    if abs(n * h - horizon) > 1e-9 * horizon:
        raise ValueError(f"horizon {horizon} is not a multiple of the step {h}")
    record_every = max(1, int(record_every))
    bound_idx = bound_index(binding, bounds)
    jacobi = master == "jacobi"
    if jacobi:
        h_ns, t0_ns = int(round(h * 1e9)), int(round(start_time * 1e9))
        h_step = h_ns / 1e9

        def t_of(k: int) -> float:
            return (t0_ns + k * h_ns) / 1e9
    else:
        h_step = h

        def t_of(k: int) -> float:
            return start_time + k * h
    fmu_ctl = hasattr(controller, "jacobi_step")

    wall = _time.perf_counter()
    nrec = n // record_every + 1
    T = np.empty(nrec)
    Y = np.empty((nrec, len(binding.record_vrs)))
    Ui = np.empty((nrec, len(binding.write_vrs)))
    S = np.empty((nrec, len(controller.signal_names)))
    Tt = np.empty(n + 1)
    D = np.empty((n + 1, len(binding.track_vrs)))
    status, reason, k_rec, k_trk = "ok", "", 0, 0
    fmu_name = instance.fmu.name
    me = instance.kind == "ME"

    def measured_problem(y: np.ndarray, t: float) -> str:
        if not _finite(y):
            bad = [nm for nm, v in zip(controller.reads, y) if not np.isfinite(v)]
            return f"non-finite measurement {', '.join(bad)} at t = {t:.6g} s"
        return ""

    try:
        controller.reset()
        instance.reset()
        instance.setup(start_time=start_time, tolerance=tolerance, values=start_values)
        get_y = instance.getter(binding.read_vrs)
        get_rec = instance.getter(binding.record_vrs)
        get_trk = instance.getter(binding.track_vrs) if binding.track_vrs else None
        if me:
            me_stepper = _MEStepper(instance, tolerance, list(binding.write_vrs))
            set_u, step = me_stepper.set_inputs, me_stepper.step
        else:
            set_u, step = instance.setter(binding.write_vrs), instance.stepper()  # type: ignore[assignment]
        fast = compiled.applies(instance, controller, master)
        log.debug("%s with %s: %d steps of %g s, %s master, %s loop", instance.fmu.name, type(controller).__name__, n,
                  h, master, "compiled" if fast else "Python")
        if fast:      # the whole run in C (issue 14)
            k_rec, k_trk, status, reason = compiled.run_compiled(
                instance, controller, binding, n=n, h=h, start_time=start_time, record_every=record_every,
                bound_idx=bound_idx, T=T, Y=Y, Ui=Ui, S=S, Tt=Tt, D=D)
        else:
            y = get_y()
            reason = measured_problem(y, t_of(0))
            u = None if reason else np.asarray(controller(t_of(0), y), dtype=float)
            pending = u
            for k in range(n + 1):
                t = t_of(k)
                if reason:
                    status = "failed"
                    break
                if u is None or not _finite(u):
                    status, reason = "failed", f"controller returned a non-finite input at t = {t:.6g} s"
                    break
                if not jacobi:
                    set_u(u)                      # held over [t, t + h); outputs at t now see u(t)
                if get_trk is not None:           # every step, where the recorder would read them
                    Tt[k_trk], D[k_trk] = t, get_trk()
                    k_trk += 1
                if k % record_every == 0 or k == n:
                    if k_rec == nrec:
                        break
                    vals = get_rec()              # jacobi: sampled before the exchange, as libcosim observes
                    T[k_rec], Y[k_rec], Ui[k_rec], S[k_rec] = t, vals, u, controller.signals()
                    k_rec += 1
                    problem = sample_problem(binding, vals, bound_idx, t)
                    if problem:
                        status, reason = "failed", problem
                        break
                if k == n:
                    break
                if jacobi:
                    set_u(u)
                step(t, h_step)
                t_next = t_of(k + 1)
                if jacobi and fmu_ctl:
                    fc = typing.cast("FMUController", controller)
                    u = np.asarray(fc.jacobi_step(t, h_step), dtype=float)   # still with y_k
                    y = get_y()
                    reason = measured_problem(y, t_next)
                    fc.set_measurements(y)
                    continue
                y = get_y()
                controller.observe(t_next, y, h_step)
                reason = measured_problem(y, t_next)
                if reason:
                    continue
                out = np.asarray(controller(t_next, y), dtype=float)
                if jacobi:                        # a Python law's output arrives one step later
                    u, pending = pending, out
                else:
                    u = out
            if reason and status == "ok":
                status = "failed"
    except FMUError as exc:
        status, reason = "failed", f"FMU error: {exc}"
    except Exception as exc:  # a controller that raises ends its own run, not the study
        status, reason = "failed", f"{type(exc).__name__} in run of {fmu_name!r}: {exc}"
    return RunResult(t=T[:k_rec].copy(), names=binding.record_names, values=Y[:k_rec].copy(),
                     inputs=Ui[:k_rec].copy(), input_names=tuple(controller.writes),
                     signals=S[:k_rec].copy(), signal_names=tuple(controller.signal_names),
                     status=status, reason=reason, wall_time=_time.perf_counter() - wall,
                     track_names=binding.track_names, track_t=Tt[:k_trk].copy(), track=D[:k_trk].copy())


class _MEStepper:
    """Integrates a Model Exchange instance over one communication step, inputs held.

    FMPy's CVode with the FMU's events (:class:`~harness.simulation.MEIntegrator`); the
    integrator restarts at every communication point, where the held inputs jump. Discrete
    inputs are set in event mode, as the standard requires.
    """

    def __init__(self, instance: Instance, tolerance: float | None, write_vrs: list[int]) -> None:
        from .simulation import MEIntegrator

        self.inst = instance
        # CVode's absolute tolerance is rtol x nominal; a hundredth of the FMI tolerance keeps the
        # restarted BDF (order 1 after each input jump) as accurate as the CS integrator
        self.integ = MEIntegrator(instance, 1e-2 * (tolerance or 1e-8))
        by_vr = {v.value_reference: v for v in instance.fmu.variables.values()}
        self.discrete = any(not by_vr[vr].continuous for vr in write_vrs)
        self._set = instance.setter(write_vrs)

    def set_inputs(self, u: np.ndarray) -> None:
        if self.discrete:
            self.integ.handle_event(lambda: self._set(u))
        else:
            self._set(u)

    def step(self, t: float, h: float) -> None:
        inst = self.inst
        self.integ.reset()
        reached = self.integ.advance(t + h)
        if inst.terminated:
            raise FMUError(f"FMU {inst.fmu.name!r} requested termination at t = {reached:.9g} s")

"""Co-simulation: an FMU (CS or ME) in closed loop with a :class:`Controller`.

:func:`simulate` sets a run up and hands it to a master algorithm of the table
:data:`harness.sim.masters.MASTERS` (sample and hold by default): the master calls the
controller and holds its inputs, the loop records outputs and controller signals into a
:class:`RunResult`. A run stops cleanly, with a reason, when the FMU reports an error, a value
becomes NaN or infinite, or a recorded value leaves a stated bound.
"""
from __future__ import annotations

import logging
import time as _time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from harness.base.controller import Controller
from harness.base.errors import FMUError
from harness.base.limits import check_run_size
from harness.fmi.fmu import Instance
from harness.sim import compiled, masters
from harness.sim.binding import Binding, Bound, bind, bound_index, sample_problem
from harness.sim.masters.base import Loop
from harness.sim.model_exchange import MEStepper
from harness.sim.result import RunResult

log = logging.getLogger(__name__)

__all__ = ["Binding", "bind", "Continuation", "RunResult", "bound_index", "sample_problem", "simulate",
           "simulate_continuable"]


class Continuation:
    """A compiled run that ended normally at its horizon, with its instances where it left them:
    :meth:`extend` makes it longer, with the numbers of a run made that long at once (the
    same FMI calls in the same order), without simulating its first part again.

    Valid until anything else uses the plant instance or the controller FMU (the caller keeps
    that promise: :class:`harness.studies.runner.Runner` drops it when it runs anything else).
    """

    def __init__(self, run: compiled.CompiledRun, result: RunResult, arrays: tuple, counts: tuple[int, int],
                 wall: float) -> None:
        self._run: compiled.CompiledRun | None = run
        self._arrays, self._counts, self._wall = arrays, counts, wall
        self.horizon = run.n * run.h          #: the horizon reached so far [s]
        self.result = result

    def extend(self, horizon: float, watch: Callable[[float], str] | None = None
               ) -> tuple[RunResult, Continuation | None]:
        """The run over ``horizon`` (a multiple of the step, longer than :attr:`horizon`):
        ``(result, continuation of it or None)``; ``wall_time`` is the whole run's."""
        run = self._run
        if run is None:
            raise ValueError("this continuation was used already: extend the one its extend returned")
        n = int(round(horizon / run.h))
        if abs(n * run.h - horizon) > 1e-9 * horizon:
            raise ValueError(f"horizon {horizon} is not a multiple of the step {run.h}")
        check_run_size(horizon, run.h, run.record_every, f"run of {run.instance.fmu.name!r}")
        wall = _time.perf_counter()
        k_rec, k_trk = self._counts
        bufs = _buffers(run.binding, run.controller, n, run.record_every)
        for new, old, k in zip(bufs, self._arrays, (k_rec,) * 4 + (k_trk,) * 2):
            new[:k] = old[:k]
        T, Y, Ui, S, Tt, D = bufs
        k_rec, k_trk, status, reason = run.extend_from(k_rec, k_trk, n, T, Y, Ui, S, Tt, D, watch=watch)
        self._run = None           # spent: the run goes on in what extend returns
        return _finish(run, bufs, k_rec, k_trk, status, reason, self._wall + _time.perf_counter() - wall)


def _buffers(binding: Binding, controller: Controller, n: int, record_every: int) -> tuple[np.ndarray, ...]:
    """(T, Y, Ui, S, Tt, D): the arrays a run of ``n`` steps records into."""
    nrec = n // record_every + 1
    return (np.empty(nrec), np.empty((nrec, len(binding.record_vrs))), np.empty((nrec, len(binding.write_vrs))),
            np.empty((nrec, len(controller.signal_names))), np.empty(n + 1), np.empty((n + 1, len(binding.track_vrs))))


def _result(binding: Binding, controller: Controller, bufs: tuple, k_rec: int, k_trk: int, status: str,
            reason: str, wall: float) -> RunResult:
    T, Y, Ui, S, Tt, D = bufs
    return RunResult(t=T[:k_rec].copy(), names=binding.record_names, values=Y[:k_rec].copy(),
                     inputs=Ui[:k_rec].copy(), input_names=tuple(controller.writes),
                     signals=S[:k_rec].copy(), signal_names=tuple(controller.signal_names),
                     status=status, reason=reason, wall_time=wall,
                     track_names=binding.track_names, track_t=Tt[:k_trk].copy(), track=D[:k_trk].copy())


def _finish(run: compiled.CompiledRun, bufs: tuple, k_rec: int, k_trk: int, status: str, reason: str,
            wall: float) -> tuple[RunResult, Continuation | None]:
    r = _result(run.binding, run.controller, bufs, k_rec, k_trk, status, reason, wall)
    return r, (Continuation(run, r, bufs, (k_rec, k_trk), wall) if run.ended and status == "ok" else None)


def simulate(instance: Instance, controller: Controller, binding: Binding, *, horizon: float, h: float,
             start_values: dict[str, float] | None = None, tolerance: float | None = None,
             record_every: int = 1, bounds: dict[str, Bound] | None = None,
             start_time: float = 0.0, master: str = "sample-and-hold",
             master_options: Mapping[str, Any] | None = None,
             watch: Callable[[float], str] | None = None) -> RunResult:
    """One closed-loop run from ``start_time`` over ``horizon`` with communication step ``h``.

    The instance is reset and initialised with ``start_values`` first, so one instance
    serves many runs. ``master`` names the algorithm, a row of
    :data:`harness.sim.masters.MASTERS` (``"sample-and-hold"``, ``"jacobi"``, ...; each
    module there says what it does), ``master_options`` its options. ``watch(t)``, if given,
    is called every few hundred steps with the simulated time: a non-empty reason it returns
    ends the run as failed with that reason (a wall-clock limit; it may also show progress).
    The C loop (a controller FMU, or a Python law compiled into one) is watched between
    pieces of :data:`harness.sim.compiled.PIECE` steps.
    """
    return simulate_continuable(instance, controller, binding, horizon=horizon, h=h, start_values=start_values,
                                tolerance=tolerance, record_every=record_every, bounds=bounds,
                                start_time=start_time, master=master, master_options=master_options,
                                watch=watch)[0]


def simulate_continuable(instance: Instance, controller: Controller, binding: Binding, *, horizon: float, h: float,
                         start_values: dict[str, float] | None = None, tolerance: float | None = None,
                         record_every: int = 1, bounds: dict[str, Bound] | None = None,
                         start_time: float = 0.0, master: str = "sample-and-hold",
                         master_options: Mapping[str, Any] | None = None,
                         watch: Callable[[float], str] | None = None) -> tuple[RunResult, Continuation | None]:
    """:func:`simulate`, and a :class:`Continuation` when the run went through the C loop and
    ended normally at its horizon (None otherwise: a Python loop is not continued)."""
    if not (h > 0 and horizon > 0):
        raise ValueError(f"horizon and communication step must be positive (got {horizon}, {h})")
    algo = masters.get(master)
    options = algo.options(dict(master_options or {}))
    check_run_size(horizon, h, record_every, f"run of {instance.fmu.name!r}")
    n = int(round(horizon / h))
    if abs(n * h - horizon) > 1e-9 * horizon:
        raise ValueError(f"horizon {horizon} is not a multiple of the step {h}")
    record_every = max(1, int(record_every))
    bound_idx = bound_index(binding, bounds)

    wall = _time.perf_counter()
    bufs = _buffers(binding, controller, n, record_every)
    T, Y, Ui, S, Tt, D = bufs
    fmu_name = instance.fmu.name
    loop: Loop | None = None
    crun: compiled.CompiledRun | None = None
    status, reason, k_rec, k_trk = "ok", "", 0, 0
    try:
        controller.reset()
        instance.reset()
        instance.setup(start_time=start_time, tolerance=tolerance, values=start_values)
        set_u: Callable[[np.ndarray], None]
        step: Callable[[float, float], None]
        if instance.kind == "ME":
            me_stepper = MEStepper(instance, tolerance, list(binding.write_vrs))
            set_u, step = me_stepper.set_inputs, me_stepper.step
        else:
            set_u, step = instance.setter(binding.write_vrs), instance.stepper()
        loop = Loop(controller, binding, n, h, start_time, record_every, bound_idx,
                    get_y=instance.getter(binding.read_vrs), get_rec=instance.getter(binding.record_vrs),
                    get_trk=instance.getter(binding.track_vrs) if binding.track_vrs else None,
                    set_u=set_u, step=step, T=T, Y=Y, Ui=Ui, S=S, Tt=Tt, D=D, watch=watch)
        fast = algo.compiled and compiled.applies(instance, controller, master)
        log.debug("%s with %s: %d steps of %g s, %s master, %s loop", instance.fmu.name, type(controller).__name__, n,
                  h, master, "compiled" if fast else "Python")
        if fast:      # the whole run in C (issue 14)
            crun = compiled.CompiledRun(instance, controller, binding, h=h, start_time=start_time,
                                        record_every=record_every, bound_idx=bound_idx)
            loop.k_rec, loop.k_trk, loop.status, loop.reason = crun.run(n, T, Y, Ui, S, Tt, D, watch)
        else:
            algo.run(loop, options)
        status, reason, k_rec, k_trk = loop.status, loop.reason, loop.k_rec, loop.k_trk
    except FMUError as exc:
        status, reason = "failed", f"FMU error: {exc}"
    except Exception as exc:  # a controller that raises ends its own run, not the study
        status, reason = "failed", f"{type(exc).__name__} in run of {fmu_name!r}: {exc}"
    if loop is not None:
        k_rec, k_trk = loop.k_rec, loop.k_trk
    wall = _time.perf_counter() - wall
    if crun is not None and status == "ok":
        return _finish(crun, bufs, k_rec, k_trk, status, reason, wall)
    return _result(binding, controller, bufs, k_rec, k_trk, status, reason, wall), None

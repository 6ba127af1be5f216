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

__all__ = ["Binding", "bind", "RunResult", "bound_index", "sample_problem", "simulate"]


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
    nrec = n // record_every + 1
    T = np.empty(nrec)
    Y = np.empty((nrec, len(binding.record_vrs)))
    Ui = np.empty((nrec, len(binding.write_vrs)))
    S = np.empty((nrec, len(controller.signal_names)))
    Tt = np.empty(n + 1)
    D = np.empty((n + 1, len(binding.track_vrs)))
    fmu_name = instance.fmu.name
    loop: Loop | None = None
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
            loop.k_rec, loop.k_trk, loop.status, loop.reason = compiled.run_compiled(
                instance, controller, binding, n=n, h=h, start_time=start_time, record_every=record_every,
                bound_idx=bound_idx, T=T, Y=Y, Ui=Ui, S=S, Tt=Tt, D=D, watch=watch)
        else:
            algo.run(loop, options)
        status, reason, k_rec, k_trk = loop.status, loop.reason, loop.k_rec, loop.k_trk
    except FMUError as exc:
        status, reason = "failed", f"FMU error: {exc}"
    except Exception as exc:  # a controller that raises ends its own run, not the study
        status, reason = "failed", f"{type(exc).__name__} in run of {fmu_name!r}: {exc}"
    if loop is not None:
        k_rec, k_trk = loop.k_rec, loop.k_trk
    return RunResult(t=T[:k_rec].copy(), names=binding.record_names, values=Y[:k_rec].copy(),
                     inputs=Ui[:k_rec].copy(), input_names=tuple(controller.writes),
                     signals=S[:k_rec].copy(), signal_names=tuple(controller.signal_names),
                     status=status, reason=reason, wall_time=_time.perf_counter() - wall,
                     track_names=binding.track_names, track_t=Tt[:k_trk].copy(), track=D[:k_trk].copy())

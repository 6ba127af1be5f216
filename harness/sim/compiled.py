"""The compiled closed loop: a plant FMU and a controller FMU stepped from C.

With a controller FMU (:class:`~harness.toolchain.ctlspec.FMUController`: one the scenario
names, or its Python law compiled into one by :mod:`harness.toolchain.lawcache`) under the
sample-and-hold master, :func:`harness.sim.cosim.simulate` hands the run to
``runtime/closed_loop.c``: one C call makes every FMI call of the run, or of a piece of
:data:`PIECE` steps when the run is watched (set the plant's inputs, read the signals tracked
at every step, record every ``record_every`` step, doStep the plant, measure, doStep the
controller, set its inputs, read its outputs), in the order and with the time arithmetic of
the Python loop, so both give the same numbers. Python only prepares the buffers before,
looks at the wall clock between pieces and words the outcome after.

``BENCH_COMPILED_LOOP=0`` in the environment turns it off (the Python loop then runs the
controller FMU, as before issue 14).
"""
from __future__ import annotations

import ctypes
import os

import numpy as np

from harness.base.compiler import array_ptr as _ptr
from harness.base.compiler import runtime_helper, unit_of
from harness.base.compiler import vr_array as _vr
from harness.base.errors import FMUError
from harness.fmi.fmu import FLOAT_CALLS
from harness.sim.binding import sample_problem
from harness.toolchain.ctlspec import FMUController

__all__ = ["applies", "CompiledRun", "call_name"]


(_END_OK, _END_MEASUREMENT, _END_INPUT, _END_SAMPLE, _END_PLANT, _END_CONTROLLER, _END_TERMINATE,
 _END_TERMINATE_CONTROLLER, _END_PAUSE) = range(9)
#: steps of one piece of a watched run: the watch (wall-clock limit, progress) looks in between
PIECE = 4096
#: which call failed, as the C loops report it (``runtime/fmi_calls.h``)
CALL_GET, CALL_SET, CALL_STEP = 1, 2, 3


def call_name(fmi_version: int, call: int) -> str:
    """The FMI function a C loop's failure code names (``fmi2SetReal``, ``fmi3DoStep``, ...)."""

    return FLOAT_CALLS[fmi_version][{CALL_SET: 0, CALL_GET: 1, CALL_STEP: 2}[call]]


def applies(instance, controller, master: str) -> bool:
    """Whether the run goes through the compiled loop: a Co-Simulation plant, a controller
    FMU, the sample-and-hold master, no FMI 3 unit that may return early (that needs the
    Python path's step completion) and ``BENCH_COMPILED_LOOP`` not ``0``."""

    if os.environ.get("BENCH_COMPILED_LOOP", "1") == "0":
        return False
    if master != "sample-and-hold" or instance.kind != "CS" or not isinstance(controller, FMUController):
        return False
    return not (getattr(instance, "_early", False) or getattr(controller.inst, "_early", False))


class CompiledRun:
    """One run of the C loop between a plant instance and a controller FMU (set up by the
    caller), which can go on over a longer horizon after it ended (:meth:`extend_from`).

    The held measurement, inputs and counters live here between the C calls: the pieces of a
    watched run, and the steps after the end of a run that is continued, see the state the
    run left, so the FMI calls are those of one run made at once.
    """

    def __init__(self, instance, controller, binding, *, h: float, start_time: float, record_every: int,
                 bound_idx: list) -> None:
        self.instance, self.controller, self.binding = instance, controller, binding
        self.h, self.start_time, self.record_every, self.bound_idx = h, start_time, record_every, bound_idx
        self._lib = runtime_helper("closed_loop.c")
        self._P, self._C = unit_of(instance), unit_of(controller.inst)
        cf = controller.fmu
        self._y = np.zeros(max(1, len(binding.read_vrs)))
        self._u = np.zeros(max(1, len(binding.write_vrs)))
        self._out = np.zeros(8, dtype=np.int64)
        self._lo = np.array([b[2] for b in bound_idx] or [0.0], dtype=float)
        self._hi = np.array([b[3] for b in bound_idx] or [0.0], dtype=float)
        self._static = (_vr(binding.read_vrs), _vr(cf.vrs(controller.reads)), ctypes.c_int(len(binding.read_vrs)),
                        _vr(cf.vrs(controller.writes)), _vr(binding.write_vrs), ctypes.c_int(len(binding.write_vrs)),
                        _vr(cf.vrs(controller.signal_names)), ctypes.c_int(len(controller.signal_names)),
                        _vr(binding.record_vrs), ctypes.c_int(len(binding.record_vrs)),
                        _vr(binding.track_vrs), ctypes.c_int(len(binding.track_vrs)),
                        (ctypes.c_int * max(1, len(bound_idx)))(*[b[0] for b in bound_idx]),
                        _ptr(self._lo), _ptr(self._hi), ctypes.c_int(len(bound_idx)))
        self.n = 0          #: the steps of the run so far
        self.ended = False  #: whether it ended normally at step n (it can then go on)

    def run(self, n: int, T, Y, Ui, S, Tt, D, watch=None) -> tuple[int, int, str, str]:
        """The run from its start over ``n`` steps into the arrays; ``(records, tracked steps,
        status, reason)``."""
        self._out[:] = 0
        return self._go(0, n, T, Y, Ui, S, Tt, D, watch)

    def extend_from(self, k_rec: int, k_trk: int, n: int, T, Y, Ui, S, Tt, D, watch=None) -> tuple[int, int, str, str]:
        """Go on from the end of the run (step :attr:`n`) to step ``n``; the arrays hold the
        run's first ``k_rec`` records and ``k_trk`` tracked rows. (A run records on its grid of
        ``record_every`` steps only, its end too, so the records of the run so far are the
        first records of the longer run.)"""
        if not self.ended or n <= self.n:
            raise ValueError(f"a compiled run goes on only after a normal end and to more steps "
                             f"(at {self.n}, asked {n})")
        self._out[:] = 0
        self._out[0], self._out[1], self._out[7] = k_rec, k_trk, 1
        return self._go(self.n, n, T, Y, Ui, S, Tt, D, watch)

    def _go(self, k_begin: int, n: int, T, Y, Ui, S, Tt, D, watch) -> tuple[int, int, str, str]:
        if not all(a.flags.c_contiguous for a in (T, Y, Ui, S, Tt, D)):
            raise ValueError("the result buffers must be C-contiguous")
        h, start_time, out = self.h, self.start_time, self._out
        fixed = (ctypes.c_long(n), ctypes.c_double(start_time), ctypes.c_double(h),
                 ctypes.c_long(self.record_every), ctypes.c_long(len(T)), *self._static,
                 _ptr(T), _ptr(Y), _ptr(Ui), _ptr(S), _ptr(Tt), _ptr(D), _ptr(self._y), _ptr(self._u), _ptr(out))
        piece = PIECE if watch is not None else n + 1
        self.ended = False
        while True:
            self._lib.closed_loop(ctypes.byref(self._P), ctypes.byref(self._C), ctypes.c_long(k_begin),
                                  ctypes.c_long(k_begin + piece), *fixed)
            k_rec, k_trk, k, end, call, st, _bad, _ = (int(v) for v in out)
            if end != _END_PAUSE:
                break
            why = watch(start_time + k * h)
            if why:
                return k_rec, k_trk, "failed", why
            k_begin = k
            out[7] = 0
        self.n, self.ended = k, end == _END_OK
        return (k_rec, k_trk, *self._outcome(k, end, call, st, T, Y, k_rec))

    def _outcome(self, k: int, end: int, call: int, st: int, T, Y, k_rec: int) -> tuple[str, str]:
        """(status, reason) of an end, the reason worded as the Python loop words it."""
        instance, controller, binding = self.instance, self.controller, self.binding
        h, start_time = self.h, self.start_time
        y, bound_idx = self._y, self.bound_idx
        t = start_time + k * h
        if end == _END_OK:
            return "ok", ""
        if end == _END_MEASUREMENT:
            bad = [nm for nm, v in zip(controller.reads, y) if not np.isfinite(v)]
            return "failed", f"non-finite measurement {', '.join(bad)} at t = {t:.6g} s"
        if end == _END_INPUT:
            return "failed", f"controller returned a non-finite input at t = {t:.6g} s"
        if end == _END_SAMPLE:
            return "failed", sample_problem(binding, Y[k_rec - 1], bound_idx, T[k_rec - 1])
        if end in (_END_TERMINATE, _END_TERMINATE_CONTROLLER):
            unit = instance if end == _END_TERMINATE else controller.inst
            return "failed", (f"FMU error: FMU {unit.fmu.name!r} requested termination in the step "
                               f"from t = {t:.9g} s")
        unit = instance if end == _END_PLANT else controller.inst
        what = call_name(unit.fmu.fmi_version, call)
        if call == CALL_STEP:
            t_step = t if unit is instance else start_time + (k + 1) * h - h
            what += f" at t = {t_step:.9g} s"
        try:
            unit._check(st, what)
        except FMUError as exc:
            return "failed", f"FMU error: {exc}"
        return "failed", f"FMU error: FMU {unit.fmu.name!r}: {what} returned status {st}"

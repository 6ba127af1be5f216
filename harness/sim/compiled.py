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

from harness.base.compiler import runtime_helper
from harness.base.errors import FMUError
from harness.fmi.fmu import FLOAT_CALLS
from harness.sim.binding import sample_problem
from harness.toolchain.ctlspec import FMUController

__all__ = ["applies", "run_compiled", "call_name"]


class _Unit(ctypes.Structure):
    _fields_ = [("comp", ctypes.c_void_p), ("fmi", ctypes.c_int), ("set", ctypes.c_void_p),
                ("get", ctypes.c_void_p), ("step", ctypes.c_void_p)]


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


def _unit(inst) -> _Unit:
    return _Unit(inst._f.component, inst.fmu.fmi_version, *inst.call_pointers())


def _vr(vrs) -> ctypes.Array:
    return (ctypes.c_uint * max(1, len(vrs)))(*vrs)


def run_compiled(instance, controller, binding, *, n: int, h: float, start_time: float, record_every: int,
                 bound_idx: list, T, Y, Ui, S, Tt, D, watch=None) -> tuple[int, int, str, str]:
    """Run the loop in C into the preallocated arrays of :func:`harness.sim.cosim.simulate`.

    Returns ``(records, tracked steps, status, reason)``, reason worded as the Python loop
    words it. The instances are set up (reset, initialised) by the caller. With ``watch``
    the run goes in pieces of :data:`PIECE` steps and ``watch(t)`` is called between them: a
    non-empty reason it returns ends the run there (a wall-clock limit), as in the Python loop.
    """

    lib = runtime_helper("closed_loop.c")
    P, C = _unit(instance), _unit(controller.inst)
    cf = controller.fmu
    y = np.zeros(max(1, len(binding.read_vrs)))
    u = np.zeros(max(1, len(binding.write_vrs)))
    out = np.zeros(7, dtype=np.int64)
    cols = (ctypes.c_int * max(1, len(bound_idx)))(*[b[0] for b in bound_idx])
    lo = np.array([b[2] for b in bound_idx] or [0.0], dtype=float)
    hi = np.array([b[3] for b in bound_idx] or [0.0], dtype=float)
    if not all(a.flags.c_contiguous for a in (T, Y, Ui, S, Tt, D)):
        raise ValueError("the result buffers must be C-contiguous")

    def ptr(a):
        return a.ctypes.data_as(ctypes.c_void_p)

    fixed = (ctypes.c_long(n), ctypes.c_double(start_time), ctypes.c_double(h),
             ctypes.c_long(record_every), ctypes.c_long(len(T)),
             _vr(binding.read_vrs), _vr(cf.vrs(controller.reads)), ctypes.c_int(len(binding.read_vrs)),
             _vr(cf.vrs(controller.writes)), _vr(binding.write_vrs), ctypes.c_int(len(binding.write_vrs)),
             _vr(cf.vrs(controller.signal_names)), ctypes.c_int(len(controller.signal_names)),
             _vr(binding.record_vrs), ctypes.c_int(len(binding.record_vrs)),
             _vr(binding.track_vrs), ctypes.c_int(len(binding.track_vrs)),
             cols, ptr(lo), ptr(hi), ctypes.c_int(len(bound_idx)),
             ptr(T), ptr(Y), ptr(Ui), ptr(S), ptr(Tt), ptr(D), ptr(y), ptr(u), ptr(out))
    k_begin, piece = 0, (PIECE if watch is not None else n + 1)
    while True:
        lib.closed_loop(ctypes.byref(P), ctypes.byref(C), ctypes.c_long(k_begin), ctypes.c_long(k_begin + piece),
                        *fixed)
        k_rec, k_trk, k, end, call, st, _bad = (int(v) for v in out)
        if end != _END_PAUSE:
            break
        why = watch(start_time + k * h)
        if why:
            return k_rec, k_trk, "failed", why
        k_begin = k
    t = start_time + k * h
    if end == _END_OK:
        return k_rec, k_trk, "ok", ""
    if end == _END_MEASUREMENT:
        bad = [nm for nm, v in zip(controller.reads, y) if not np.isfinite(v)]
        return k_rec, k_trk, "failed", f"non-finite measurement {', '.join(bad)} at t = {t:.6g} s"
    if end == _END_INPUT:
        return k_rec, k_trk, "failed", f"controller returned a non-finite input at t = {t:.6g} s"
    if end == _END_SAMPLE:
        return k_rec, k_trk, "failed", sample_problem(binding, Y[k_rec - 1], bound_idx, T[k_rec - 1])
    if end in (_END_TERMINATE, _END_TERMINATE_CONTROLLER):
        unit = instance if end == _END_TERMINATE else controller.inst
        return k_rec, k_trk, "failed", (f"FMU error: FMU {unit.fmu.name!r} requested termination in the step "
                                        f"from t = {t:.9g} s")
    unit = instance if end == _END_PLANT else controller.inst
    what = call_name(unit.fmu.fmi_version, call)
    if call == CALL_STEP:
        t_step = t if unit is instance else start_time + (k + 1) * h - h
        what += f" at t = {t_step:.9g} s"
    try:
        unit._check(st, what)
    except FMUError as exc:
        return k_rec, k_trk, "failed", f"FMU error: {exc}"
    return k_rec, k_trk, "failed", f"FMU error: FMU {unit.fmu.name!r}: {what} returned status {st}"


"""Lockstep co-simulation of many runs of one FMU with a vectorised controller.

The per-step cost of a single Python-driven run is dominated by the interpreter, not by
the FMU. Running B instances in lockstep lets one vectorised evaluation of the control law
(a system's ``batch`` controller: ``U = ctl(Y)`` on (B, n) arrays, ``ctl.observe(Y, h)``,
``ctl.signals()`` of shape (B, n_signals)) serve all of them, so the Python cost per run
and step shrinks roughly as 1/B while every instance
still takes its own ``doStep``. Results are the same :class:`~harness.sim.cosim.RunResult`
records as :func:`harness.sim.cosim.simulate` gives; a run that fails (FMU error, NaN, bound)
stops alone and the others go on.
"""
from __future__ import annotations

import ctypes
import time as _time
from typing import Any

import numpy as np

from harness.base.compiler import runtime_helper
from harness.base.errors import FMUError
from harness.fmi.fmu import Instance
from harness.sim.binding import Binding, bound_index, sample_problem
from harness.sim.compiled import call_name
from harness.sim.result import RunResult

__all__ = ["simulate_batch"]


def _helper() -> Any:
    """The compiled lockstep loop (built with the C compiler on first use, then cached)."""

    return runtime_helper("batch_helper.c")


class _Lockstep:
    """Set inputs, doStep and get measurements of every active instance in one C call."""

    def __init__(self, instances: list[Instance], binding: Binding):

        self.lib = _helper()
        self.version = instances[0].fmu.fmi_version
        self.set, self.get, self.step = instances[0].call_pointers()
        self.fmi = ctypes.c_int(self.version)
        B = len(instances)
        self.comps = (ctypes.c_void_p * B)(*[inst._f.component for inst in instances])
        self.wvr = (ctypes.c_uint * len(binding.write_vrs))(*binding.write_vrs)
        self.rvr = (ctypes.c_uint * len(binding.read_vrs))(*binding.read_vrs)
        self.tvr = (ctypes.c_uint * max(1, len(binding.track_vrs)))(*binding.track_vrs)
        self.nw, self.nr, self.nt = len(binding.write_vrs), len(binding.read_vrs), len(binding.track_vrs)
        self.Tr = np.zeros((len(instances), max(1, self.nt)))
        self.status = np.zeros(B, dtype=np.int32)
        self.recvr = (ctypes.c_uint * len(binding.record_vrs))(*binding.record_vrs)
        self.nrec = len(binding.record_vrs)
        self.R = np.zeros((B, max(1, self.nrec)))
        self.Trec = np.zeros((B, max(1, self.nt)))
        self.rstatus = np.zeros(B, dtype=np.int32)
        self.rcall = np.zeros(B, dtype=np.int32)
        self.B = B
        self.ct = ctypes

    def __call__(self, active: np.ndarray, U: np.ndarray, t: float, h: float, Y: np.ndarray) -> np.ndarray:
        """Set ``U``, read the tracked outputs into ``self.Tr``, doStep, read ``Y``."""
        ct = self.ct
        act = np.ascontiguousarray(active, dtype=np.int32)
        U = np.ascontiguousarray(U, dtype=np.float64)
        self.status[:] = 0
        self.lib.batch_step(
            self.fmi, ct.c_int(self.B), self.comps, act.ctypes.data_as(ct.c_void_p), self.set, self.step,
            self.get, self.wvr, ct.c_int(self.nw), U.ctypes.data_as(ct.c_void_p), ct.c_double(t),
            ct.c_double(h), self.rvr, ct.c_int(self.nr), Y.ctypes.data_as(ct.c_void_p),
            self.tvr, ct.c_int(self.nt), self.Tr.ctypes.data_as(ct.c_void_p),
            self.status.ctypes.data_as(ct.c_void_p))
        return self.status

    def record(self, active: np.ndarray, U: np.ndarray, tracked: bool) -> tuple[np.ndarray, np.ndarray]:
        """Set ``U`` and read the recorded outputs into ``self.R`` (and, if ``tracked``, the
        tracked ones into ``self.Trec``) of every active instance; (status, call) per instance."""
        ct = self.ct
        act = np.ascontiguousarray(active, dtype=np.int32)
        U = np.ascontiguousarray(U, dtype=np.float64)
        self.rstatus[:] = 0
        self.lib.batch_record(
            self.fmi, ct.c_int(self.B), self.comps, act.ctypes.data_as(ct.c_void_p), self.set, self.get,
            self.wvr, ct.c_int(self.nw), U.ctypes.data_as(ct.c_void_p), self.recvr, ct.c_int(self.nrec),
            self.R.ctypes.data_as(ct.c_void_p), self.tvr, ct.c_int(self.nt if tracked else 0),
            self.Trec.ctypes.data_as(ct.c_void_p), self.rstatus.ctypes.data_as(ct.c_void_p),
            self.rcall.ctypes.data_as(ct.c_void_p))
        return self.rstatus, self.rcall


def simulate_batch(instances: list[Instance], binding: Binding, scenarios: list, ctl: Any) -> list[RunResult]:
    """Run ``scenarios`` (same FMU, horizon, step, tolerance, recording) in lockstep with the
    vectorised controller ``ctl``."""
    s0 = scenarios[0]
    if any((s.horizon, s.step, s.record_every, s.tolerance, s.model, s.fmi_version) !=
           (s0.horizon, s0.step, s0.record_every, s0.tolerance, s0.model, s0.fmi_version) for s in scenarios):
        raise ValueError("a batch needs one horizon, step, tolerance and recording interval")
    B = len(scenarios)
    h, n, every = s0.step, int(round(s0.horizon / s0.step)), max(1, s0.record_every)
    bounds = bound_index(binding, s0.run_bounds(binding.record_names))
    wall = _time.perf_counter()
    nrec = n // every + 1
    T = np.arange(nrec) * every * h
    T[-1] = n * h
    Y = np.empty((B, nrec, len(binding.record_vrs)))
    Ui = np.empty((B, nrec, len(binding.write_vrs)))
    S = np.empty((B, nrec, len(ctl.signal_names)))
    nt = len(binding.track_vrs)
    D = np.empty((B, n + 1, nt))
    k_trk = np.zeros(B, dtype=int)
    status = ["ok"] * B
    reason = [""] * B
    k_rec = np.zeros(B, dtype=int)
    active = np.ones(B, dtype=bool)
    gets, recs, sets, steps, trks = [], [], [], [], []
    for i, (inst, s) in enumerate(zip(instances, scenarios)):
        inst.reset()
        try:
            inst.setup(start_time=0.0, tolerance=s.tolerance, values=s.start_values())
        except FMUError as exc:
            active[i], status[i], reason[i] = False, "failed", f"FMU error: {exc}"
        gets.append(inst.getter(binding.read_vrs))
        recs.append(inst.getter(binding.record_vrs))
        trks.append(inst.getter(binding.track_vrs) if nt else None)
        sets.append(inst.setter(binding.write_vrs))
        steps.append(inst.stepper())
    Yr = np.zeros((B, len(binding.read_vrs)))

    def fail(i: int, why: str) -> None:
        active[i] = False
        status[i], reason[i] = "failed", why

    for i in range(B):
        if active[i]:
            Yr[i] = gets[i]()
    lock = _Lockstep(instances, binding)
    for k in range(n + 1):
        t = k * h
        bad = ~np.isfinite(Yr).all(1) & active
        for i in map(int, np.nonzero(bad)[0]):
            fail(i, f"non-finite measurement at t = {t:.6g} s")
        U = ctl(Yr)
        if k % every == 0 or k == n:                 # outputs at t see u(t), as in simulate()
            sig = ctl.signals()
            was = active.copy()
            st, call = lock.record(active, U, tracked=bool(nt) and k == n)   # the last point: no doStep reads it
            for i in map(int, np.nonzero(was & (st > 1))[0]):
                try:
                    instances[i]._check(int(st[i]), call_name(lock.version, int(call[i])))
                except FMUError as exc:
                    fail(i, f"FMU error: {exc}")
            ok = np.nonzero(was & (st <= 1))[0]
            j = k_rec[ok]
            R = lock.R[ok, :lock.nrec]
            Y[ok, j], Ui[ok, j], S[ok, j] = R, U[ok], sig[ok]
            k_rec[ok] += 1
            if nt and k == n:
                D[ok, k_trk[ok]] = lock.Trec[ok, :nt]
                k_trk[ok] += 1
            good = np.isfinite(R).all(1)
            for col, _, lo, hi, _ in bounds:
                good &= (lo <= R[:, col]) & (R[:, col] <= hi)
            for i, row in zip(ok[~good], R[~good]):
                fail(i, sample_problem(binding, row, bounds, t))
        if k == n or not active.any():
            break
        was = active.copy()
        st = lock(active, U, t, h, Yr)           # set u, read tracked, doStep, get y for every active run
        if nt:
            idx = np.nonzero(was & (st <= 1))[0]
            D[idx, k_trk[idx]] = lock.Tr[idx, :nt]
            k_trk[idx] += 1
        for i in map(int, np.nonzero(active & (st > 1))[0]):
            fail(i, f"FMU error: doStep at t = {t:.9g} s returned status {st[i]}"
                    f"{instances[i]._log_tail()}")
        ctl.observe(Yr, h)
    wall = _time.perf_counter() - wall
    return [RunResult(t=T[:k_rec[i]].copy(), names=binding.record_names, values=Y[i, :k_rec[i]].copy(),
                      inputs=Ui[i, :k_rec[i]].copy(), input_names=tuple(ctl.writes), signals=S[i, :k_rec[i]].copy(),
                      signal_names=tuple(ctl.signal_names), status=status[i], reason=reason[i], wall_time=wall / B,
                      track_names=binding.track_names, track_t=np.arange(k_trk[i]) * h, track=D[i, :k_trk[i]].copy())
            for i in range(B)]

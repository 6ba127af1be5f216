"""Open-loop simulation of any FMU, in the style of ``fmpy simulate``.

:func:`simulate_fmu` runs an FMU (FMI 2.0 or 3.0, Co-Simulation or Model Exchange) from a
start time to a stop time on a fixed output grid, with optional input tables and start
values, and returns a :class:`SimulationResult`. It is the importer's test bench: the
Reference FMUs of the Modelica Association run through it in the tests.

Model Exchange uses :class:`MEIntegrator`: FMPy's CVode solver (BDF, root finding on the
event indicators) with the FMI event handling of the standard: time events
(``nextEventTime``), state events (event indicators), step events
(``completedIntegratorStep``), input events, and the event iteration. The closed-loop master
(:mod:`harness.sim.cosim`) uses the same integrator, so a plant with events is simulated
correctly there too. Input tables are applied by FMPy's ``Input`` (linear interpolation of
continuous inputs, discrete inputs changed in event mode).
"""
from __future__ import annotations

import csv
import ctypes
import difflib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from harness.base.compiler import array_ptr as ptr
from harness.base.compiler import runtime_helper, unit_of, vr_array
from harness.base.csvout import write_csv
from harness.base.errors import BindingError, FMUError
from harness.fmi.fmu import FMU, Instance, VariableInfo, _to_fmi

__all__ = ["MEIntegrator", "SimulationResult", "simulate_fmu", "read_input_csv"]


def _isclose(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-12 * max(1.0, abs(a), abs(b))


class _NoInput:
    """Stands in for FMPy's ``Input`` when the caller sets the inputs itself."""

    t = None

    def apply(self, time, continuous=True, discrete=True, after_event=False):
        pass

    def nextEvent(self, time):
        return float("inf")


class _ContinuousOnly:
    """FMPy's ``Input`` restricted to continuous inputs: CVode's root function applies its
    input at every evaluation, and discrete inputs may change only in event mode."""

    def __init__(self, inp):
        self.inp = inp

    def apply(self, time, continuous=True, discrete=True, after_event=False):
        self.inp.apply(time, continuous=continuous, discrete=False, after_event=after_event)


class MEIntegrator:
    """Integrates a Model Exchange instance in continuous-time mode, handling its events.

    Parameters
    ----------
    instance : Instance
        A Model Exchange instance after :meth:`Instance.setup` (continuous-time mode).
    rtol : float
        CVode's relative tolerance; the absolute tolerance is ``rtol`` times each state's nominal.
    inputs : fmpy.simulation.Input, optional
        Continuous inputs to apply inside the integration (open-loop tables).
    max_step : float
        CVode's largest internal step.
    """

    def __init__(self, instance: Instance, rtol: float = 1e-8, inputs=None, max_step: float = float("inf")):
        from fmpy.sundials import CVodeSolver

        if instance.kind != "ME":
            raise ValueError("MEIntegrator needs a Model Exchange instance")
        self.inst = instance
        md = instance.fmu.model_description
        f = instance._f
        self.inputs = inputs
        self.events = 0                          #: events handled so far (time, state, step)
        self.solver = CVodeSolver(
            nx=md.numberOfContinuousStates, nz=md.numberOfEventIndicators,
            get_x=f.getContinuousStates, set_x=f.setContinuousStates,
            get_dx=f.getContinuousStateDerivatives if instance.fmu.fmi_version == 3 else f.getDerivatives,
            get_z=f.getEventIndicators, get_nominals=f.getNominalsOfContinuousStates, set_time=f.setTime,
            input=_ContinuousOnly(inputs) if inputs is not None else _NoInput(), startTime=instance.time,
            maxStep=max_step, relativeTolerance=rtol, maxNumSteps=100_000)

    def reset(self) -> None:
        """Restart the integrator at the instance's time and states (after inputs jumped)."""
        self.solver.reset(self.inst.time)

    def handle_event(self, apply_discrete=None) -> None:
        """Event mode: optionally set discrete values, iterate, back to continuous time."""
        inst = self.inst
        inst.enter_event_mode()
        if apply_discrete is not None:
            apply_discrete()
        inst.event_iteration()
        self.events += 1
        if not inst.terminated:
            inst.enter_continuous_time_mode()
            self.reset()

    def advance(self, t_end: float) -> float:
        """Integrate to ``t_end`` (or to the FMU's request to terminate); returns the time reached."""
        inst = self.inst
        f = inst._f
        t = inst.time
        guard = 0
        while not inst.terminated and t < t_end and not _isclose(t, t_end):
            guard += 1
            if guard > 1_000_000:
                raise FMUError(f"FMU {inst.fmu.name!r}: more than 10^6 events before t = {t_end:.9g} s")
            t_next = t_end
            nte = inst.next_event_time
            if nte is not None and nte < t_next and not _isclose(nte, t_next):
                t_next = nte
            try:
                state_event, _roots, t_reached = self.solver.step(t, t_next)
            except RuntimeError as exc:
                raise FMUError(f"FMU {inst.fmu.name!r}: CVode failed after t = {t:.9g} s: {exc}") from None
            if _isclose(t_reached, t_next):
                t_reached = t_next
            inst.time = t_reached
            inst._call("setTime", f.setTime, t_reached)
            if self.inputs is not None:
                self.inputs.apply(t_reached, discrete=False)
            step_event = inst.completed_integrator_step()
            if inst.terminated:
                break
            time_event = nte is not None and _isclose(t_reached, nte)
            if state_event or step_event or time_event:
                self.handle_event()
            t = t_reached
        return inst.time


@dataclass(frozen=True)
class SimulationResult:
    """The recorded variables of one open-loop simulation."""

    t: np.ndarray                      #: output times [s]
    columns: dict                      #: column name -> list of values (arrays flattened as ``y[1]``, ...)
    interface: str                     #: ``"CS"`` or ``"ME"``
    fmi_version: int
    terminated_at: float | None = None  #: the time the FMU asked to terminate, if it did
    events: int = 0                    #: events handled (Model Exchange)

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "time":
            return self.t
        if name not in self.columns:

            close = difflib.get_close_matches(name, list(self.columns), n=5, cutoff=0.4)
            raise KeyError(f"no column {name!r}" + (f"; closest: {', '.join(close)}" if close else ""))
        return np.asarray(self.columns[name])

    def to_dataframe(self):
        import pandas as pd

        df = pd.DataFrame({k: list(v) for k, v in self.columns.items()})
        df.insert(0, "time", self.t)
        return df

    def to_csv(self, path) -> None:
        """time and the recorded columns; Booleans as true/false, Binary as hex."""
        df = self.to_dataframe()
        for c in df.columns:
            if len(df) and isinstance(df[c].iloc[0], (bool, np.bool_)):
                df[c] = df[c].map(lambda b: "true" if b else "false")
            elif len(df) and isinstance(df[c].iloc[0], bytes):
                df[c] = df[c].map(lambda b: b.hex())

        write_csv(df, path, index=False, float_format="%.17g")


def _column_names(v: VariableInfo) -> list[str]:
    if not v.shape:
        return [v.name]
    idx = np.ndindex(*v.shape)
    return [f"{v.name}[{','.join(str(i + 1) for i in ix)}]" for ix in idx]


#: numpy types of FMI types in an input table (Real/Float64 otherwise)
_NUMPY_TYPES = {"Float32": np.float32, "Boolean": np.bool_, "Int8": np.int8, "UInt8": np.uint8, "Int16": np.int16,
                "UInt16": np.uint16, "Int32": np.int32, "UInt32": np.uint32, "Int64": np.int64,
                "UInt64": np.uint64, "Integer": np.int32, "Enumeration": np.int64}


def read_input_csv(path, fmu: FMU) -> np.ndarray:
    """An input table (CSV: ``time`` then one column per FMU input) as FMPy's structured array.

    Raises
    ------
    BindingError
        A column that is not an input of the FMU, named with the closest names.
    """

    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise BindingError(f"{path}: cannot read the input table: {exc}") from None
    if not rows or not rows[0] or rows[0][0].strip() != "time":
        raise BindingError(f"{path}: an input table starts with a 'time' column")
    header = [h.strip() for h in rows[0]]
    dtype: list[tuple[str, Any]] = [("time", np.float64)]
    inputs = {n for n, v in fmu.variables.items() if v.causality == "input" or v.variability == "tunable"}
    for name in header[1:]:
        if name not in inputs:

            close = difflib.get_close_matches(name, sorted(inputs), n=5, cutoff=0.4)
            raise BindingError(f"{path}: column {name!r} is not an input of FMU {fmu.name!r} ({fmu.path.name})"
                               + (f"; closest: {', '.join(close)}" if close else ""))
        v = fmu.variables[name]
        if v.type in ("String", "Binary") or v.shape:
            raise BindingError(f"{path}: column {name!r}: {v.type}{' array' if v.shape else ''} inputs cannot "
                               "come from an input table (FMPy's Input supports numbers and Booleans)")
        dtype.append((name, _NUMPY_TYPES.get(v.type, np.float64)))

    data = []
    for i, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise BindingError(f"{path}:{i}: {len(row)} values for {len(header)} columns")
        try:
            vals = [float(row[0])] + [_to_fmi(fmu.variables[n].type, x) for n, x in zip(header[1:], row[1:])]
        except (TypeError, ValueError) as exc:
            raise BindingError(f"{path}:{i}: bad value ({exc})") from None
        data.append(tuple(vals))
    return np.array(data, dtype=dtype)


def simulate_fmu(path, interface: str = "CS", start_time: float | None = None, stop_time: float | None = None,
                 step: float | None = None, inputs: np.ndarray | None = None, start_values: dict | None = None,
                 outputs: list[str] | None = None, tolerance: float | None = None) -> SimulationResult:
    """Simulate an FMU open loop and record its outputs on a fixed grid.

    Parameters
    ----------
    path : str or Path or FMU
        The FMU.
    interface : {"CS", "ME"}
        Co-Simulation (the FMU's own solver, fixed communication step) or Model Exchange
        (CVode with event handling).
    start_time, stop_time, step : float, optional
        Default: the FMU's ``DefaultExperiment``. The step (the output grid, and a CS FMU's
        communication step) defaults to its ``stepSize`` or (stop − start)/500; a step of 0 is
        the same (the cross-check rules' "variable step": the FMU chooses, we record on that
        grid). A stop time equal to the start time is a run of no steps: one row at the start.
    inputs : structured array, optional
        ``time`` and one field per input (see :func:`read_input_csv`).
    start_values : dict, optional
        Parameters and start values, any FMI type; arrays as nested lists or numpy arrays.
    outputs : list of str, optional
        Variables to record (default: every output).
    tolerance : float, optional
        Relative tolerance (Model Exchange integrator; passed to a CS FMU as well).
        Default: the ``DefaultExperiment``'s, else 1e-6.
    """
    from fmpy.simulation import Input

    own = not isinstance(path, FMU)
    fmu = FMU(path) if own else path
    try:
        de = fmu.default_experiment
        t0 = float(start_time if start_time is not None else (de.startTime if de and de.startTime else 0.0))
        t1 = float(stop_time if stop_time is not None else (de.stopTime if de and de.stopTime else t0 + 1.0))
        if not t1 >= t0:
            raise ValueError(f"stop time {t1} is before the start time {t0}")
        if step is not None and not step >= 0:
            raise ValueError(f"the step must be positive, or 0 to let the FMU choose (got {step})")
        if step:
            h = float(step)
        else:        # none, or 0 ("variable step" in the cross-check rules): the FMU's own, else 500 intervals
            h = float(de.stepSize if de and de.stepSize else (t1 - t0) / 500 if t1 > t0 else 1.0)
        rtol = float(tolerance if tolerance is not None else (de.tolerance if de and de.tolerance else 1e-6))
        names = outputs if outputs is not None else fmu.outputs
        infos = [fmu.variable(n) for n in names]
        inst = fmu.instantiate(interface, fmu.name)
        try:
            return _run(fmu, inst, interface, t0, t1, h, inputs, start_values or {}, infos, rtol, Input)
        finally:
            inst.free()
    finally:
        if own:
            fmu.close()


#: ``BENCH_COMPILED_LOOP=0`` keeps every step in Python (as before issue 30)
_C_LOOP = os.environ.get("BENCH_COMPILED_LOOP", "1") != "0"
_REAL = {2: ("Real",), 3: ("Float64",)}


@dataclass(frozen=True)
class _Plan:
    """What the C loop sets and reads: scalar floats only, the inputs of every step precomputed."""

    u_vrs: tuple[int, ...]
    U: np.ndarray | None                #: (steps, inputs): what FMPy's Input sets at each step's start
    r_vrs: tuple[int, ...]


def _open_loop_plan(inst, infos, inp, grid: np.ndarray) -> _Plan | None:
    """The C loop's plan, or None where it cannot make the Python loop's calls: a recorded or an
    input variable that is not a scalar float (Integer, Boolean, Float32, FMI 3 arrays), or
    input derivatives."""
    real = _REAL[inst.fmu.fmi_version]
    r_vrs = tuple(v.value_reference for v in infos)
    if any(v.type not in real or v.shape for v in infos):
        return None
    if inp is None or inp.t is None:
        return _Plan((), None, r_vrs)
    groups = [(g.vrs, g.table, False) for g in inp.continuous] + [(g.vrs, g.table, True) for g in inp.discrete]
    if getattr(inp, "set_input_derivatives", False) or any(np.asarray(tab).dtype != np.float64 for _, tab, _ in groups):
        return None
    from fmpy.simulation import Input

    u_vrs = tuple(int(v) for vrs, _, _ in groups for v in vrs)
    if not u_vrs:
        return _Plan((), None, r_vrs)
    U = np.empty((len(grid) - 1, len(u_vrs)))
    for k in range(len(grid) - 1):        # what inp.apply(grid[k], after_event=True) sets, group after group
        U[k] = np.concatenate([np.asarray(Input.interpolate(time=grid[k], t=inp.t, table=tab, discrete=disc,
                                                            after_event=True)[0], dtype=np.float64).ravel()
                               for _, tab, disc in groups])
    return _Plan(u_vrs, U, r_vrs)


def _run_c(inst, grid, plan: _Plan, infos, cols: dict, T: list, record) -> None:
    """Steps 1 .. n of the CS loop in C (:file:`runtime/open_loop.c`); a step that is not plain
    (an FMU's request to terminate, an early return, an error) is finished by
    :meth:`~harness.fmi.fmu.Instance.finish_step`, then C goes on from the next."""
    lib = runtime_helper("open_loop.c")
    n = len(grid) - 1
    Y = np.zeros((n + 1, max(1, len(plan.r_vrs))))
    U = plan.U if plan.U is not None else np.zeros((1, 1))
    unit = unit_of(inst)
    u_vr, r_vr = vr_array(plan.u_vrs), vr_array(plan.r_vrs)
    out = np.zeros(5, dtype=np.int64)
    last = ctypes.c_double(0.0)
    g = np.ascontiguousarray(grid, dtype=np.float64)
    k0 = 1                            # the step C starts from
    while k0 <= n:
        lib.open_loop(ctypes.byref(unit), ctypes.c_long(k0), ctypes.c_long(n), ptr(g), u_vr,
                      ctypes.c_int(len(plan.u_vrs)), ptr(U), r_vr, ctypes.c_int(len(plan.r_vrs)), ptr(Y), ptr(out),
                      ctypes.byref(last))
        k, end, st, term, early = (int(v) for v in out)
        _flush(Y, k0, k - 1, infos, cols, T, grid)
        if end == 0:
            break
        t, h = float(grid[k - 1]), float(grid[k] - grid[k - 1])
        if end == 2:
            inst._check(st, f"fmi{inst.fmu.fmi_version}Set{_REAL[inst.fmu.fmi_version][0]}")
        if end == 3:
            inst._check(st, f"fmi{inst.fmu.fmi_version}Get{_REAL[inst.fmu.fmi_version][0]}")
            raise FMUError(f"FMU {inst.fmu.name!r}: reading the outputs failed with status {st}")
        reached = inst.finish_step(t, h, st, bool(term), bool(early), last.value)
        if inst.terminated:
            record(reached)
            return
        record(grid[k])
        k0 = k + 1


def _flush(Y, k_from: int, k_to: int, infos, cols: dict, T: list, grid) -> None:
    """Rows ``k_from .. k_to`` of the C loop's outputs into the result's columns, as ``record`` writes them."""
    if k_to < k_from:
        return
    for j, v in enumerate(infos):
        cols[v.name].extend(Y[k_from:k_to + 1, j].tolist())
    T.extend(grid[k_from:k_to + 1].astype(float).tolist())


def _run(fmu, inst, interface, t0, t1, h, inputs, start_values, infos, rtol, Input) -> SimulationResult:
    n = int(math.floor((t1 - t0) / h + 1e-9))
    grid = t0 + h * np.arange(n + 1)
    if grid[-1] < t1 and not _isclose(grid[-1], t1):
        grid = np.r_[grid, t1]
    cols: dict[str, list] = {c: [] for v in infos for c in _column_names(v)}
    T: list[float] = []
    names = [v.name for v in infos]

    def record(t):
        vals = inst.get_values(names)
        for v in infos:
            x = vals[v.name]
            for c, xi in zip(_column_names(v), np.ravel(x) if v.shape else [x]):
                cols[c].append(xi.item() if isinstance(xi, np.generic) else xi)
        T.append(float(t))

    inst.setup(start_time=t0, tolerance=rtol, values=start_values, stop_time=t1)
    inp = Input(inst._f, fmu.model_description, inputs) if inputs is not None else None
    events = 0
    if interface == "CS":
        if inp is not None:
            inp.apply(t0)
        record(t0)
        plan = _open_loop_plan(inst, infos, inp, grid) if _C_LOOP and len(grid) > 1 else None
        if plan is not None:                 # the steps from C, the same calls (issue 30 item 2)
            _run_c(inst, grid, plan, infos, cols, T, record)
        else:
            for k in range(1, len(grid)):
                if inp is not None:              # a jump at the step's start: the value after it, as FMPy takes
                    inp.apply(grid[k - 1], after_event=True)
                reached = inst.do_step(float(grid[k - 1]), float(grid[k] - grid[k - 1]))
                if inst.terminated:
                    record(reached)
                    break
                record(grid[k])
    else:
        integ = MEIntegrator(inst, rtol, inputs=inp, max_step=(t1 - t0) / 50)
        if inp is not None:                       # inputs at t0: continuous now, discrete in an event
            inp.apply(t0, discrete=False)
            integ.handle_event(lambda: inp.apply(t0, continuous=False, after_event=True))
        record(t0)
        for k in range(1, len(grid)):
            target = float(grid[k])
            while not inst.terminated:
                t_in = inp.nextEvent(inst.time) if inp is not None else float("inf")
                if inp is not None and t_in < target and not _isclose(t_in, target):
                    integ.advance(t_in)
                    integ.handle_event(lambda: inp.apply(inst.time, after_event=True))
                    continue
                integ.advance(target)
                if inp is not None and _isclose(t_in, target) and not inst.terminated:
                    integ.handle_event(lambda: inp.apply(inst.time, after_event=True))
                break
            record(inst.time if inst.terminated else target)
            if inst.terminated:
                break
        events = integ.events
    return SimulationResult(t=np.array(T), columns=cols, interface=interface, fmi_version=fmu.fmi_version,
                            terminated_at=float(T[-1]) if inst.terminated else None, events=events)

"""A controller's names bound to one FMU's value references, and the per-sample tests of a
run (non-finite values, stated bounds) that every master applies."""
from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from harness.base.controller import Controller
from harness.base.errors import BindingError
from harness.fmi.fmu import FMU
from harness.fmi.units import same_dimension

__all__ = ["Binding", "bind", "bound_index", "sample_problem", "finite", "closest"]


@dataclass(frozen=True)
class Binding:
    """A controller's names resolved to value references of one FMU."""

    read_vrs: tuple[int, ...]
    write_vrs: tuple[int, ...]
    record_names: tuple[str, ...]
    record_vrs: tuple[int, ...]
    track_names: tuple[str, ...] = ()     #: read at every communication step (RunResult.every_step)
    track_vrs: tuple[int, ...] = ()


def closest(name: str, pool: Iterable[str]) -> str:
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
                                   f"does not have{closest(name, pool or fmu.variables)}")
            v = fmu.variables[name]
            if v.causality != causality:
                raise BindingError(f"controller {verb} {name!r}, but in {where} it has causality "
                                   f"{v.causality!r}, not {causality!r}{closest(name, pool)}")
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
            raise BindingError(f"cannot record {name!r}: {where} has no such variable{closest(name, readable)}")
        if not scalar_real(name):
            raise BindingError(f"cannot record {name!r}: in {where} it is of type {fmu.variables[name].type}; "
                               "the closed loop records scalar Real/Float64 signals")
    return Binding(tuple(fmu.vrs(controller.reads)), tuple(fmu.vrs(controller.writes)), rec,
                   tuple(fmu.vrs(rec)), tuple(track), tuple(fmu.vrs(track)))


def finite(v: np.ndarray) -> bool:
    """Whether every value is finite: a Python sum first (NaN or ±inf anywhere makes it
    non-finite; about 0.4 µs against 3 µs for ``np.all(np.isfinite(v))`` on the loop's short
    vectors), the exact test only when the sum is not finite (it may overflow)."""
    return math.isfinite(sum(v.tolist())) or bool(np.all(np.isfinite(v)))


#: a bound on a recorded variable: ``(low, high)``, or ``(low, high, note)`` with what leaving it
#: means, added to the run's reason (``"diverged (divergence_bound = 1e+06)"``)
Bound = tuple[float, float] | tuple[float, float, str]


def bound_index(binding: Binding, bounds: dict[str, Bound] | None) -> list[tuple]:
    """``(column, name, low, high, note)`` of each bound; a bound must be on a recorded variable."""
    out = []
    for name, (lo, hi, *note) in (bounds or {}).items():
        if name not in binding.record_names:
            raise BindingError(f"bound on {name!r}, which is not recorded")
        out.append((binding.record_names.index(name), name, lo, hi, note[0] if note else ""))
    return out


def sample_problem(binding: Binding, vals: np.ndarray, bounds: list[tuple], t: float) -> str:
    """Why a recorded sample ends its run (non-finite value, bound left), or ``""``."""
    if not finite(vals):
        bad = [nm for nm, v in zip(binding.record_names, vals) if not np.isfinite(v)]
        return f"non-finite value of {', '.join(bad)} at t = {t:.6g} s"
    for col, nm, lo, hi, note in bounds:
        if not lo <= vals[col] <= hi:
            return f"{nm} = {vals[col]:.6g} left its bound [{lo:g}, {hi:g}] at t = {t:.6g} s" + (f": {note}" if note
                                                                                               else "")
    return ""

"""Tracing a Python law on CasADi symbols so that its C does what the interpreter does.

A law written against the bench's math interface (``law(y, p, I, mt)``) is evaluated once on
CasADi symbols to generate its C (:mod:`harness.toolchain.ctlfmu`). For the C to be
bit-identical to the interpreted law, every float operation must appear in the C as Python
performs it. :func:`exact_trace` sees to two things that would break that:

- CasADi simplifies expressions as it builds them (``(f - (f + x)) + x`` becomes ``0``,
  ``0 + x`` becomes ``x``): algebra, not IEEE arithmetic. The trace runs with that off
  (``GlobalOptions.setSimplificationOnTheFly(False)``), so each operation is recorded as written.
- The built-in ``sum``. Since Python 3.12 ``sum`` of floats is compensated (Neumaier's
  improvement of the Kahan-Babuška summation), while on symbols it falls back to plain ``+``:
  the two differ in the last bit now and then (the damping work W_c of eq (5) in 2 samples of
  1,000). The trace puts in place of the built-in a ``sum`` that writes, on symbols, the
  operations the interpreter performs on floats (:func:`python_sum` in plain Python, the
  reference the tests hold both to).

Assumed, as in the shipped laws: the summed values are Python floats (``y.tolist()``). On
``numpy.float64`` values the interpreter adds plainly; a law that sums those is caught by the
equivalence check made before a compiled law is used (:mod:`harness.toolchain.lawcache`).
"""
from __future__ import annotations

import builtins
import contextlib
import math
import sys
from collections.abc import Iterable, Iterator
from typing import Any

__all__ = ["COMPENSATED", "python_sum", "exact_trace"]

#: whether this interpreter's ``sum`` of floats is compensated (CPython 3.12 and later)
COMPENSATED = sys.version_info >= (3, 12)

_builtin_sum = builtins.sum


def _sum_as_python(xs: list, start: Any, select: Any, kept: Any) -> Any:
    """The interpreter's float ``sum`` with its two choices made by ``select(cond, a, b)``
    (``a if cond else b``) and ``kept(c)`` (``c and isfinite(c)``): on floats, or on symbols."""
    if not COMPENSATED or not xs:
        r = start
        for x in xs:
            r = r + x
        return r
    f, c = start + xs[0], 0.0
    for x in xs[1:]:
        t = f + x
        c = c + select(abs(f) >= abs(x), (f - t) + x, (x - t) + f)
        f = t
    return f if len(xs) == 1 else select(kept(c), f + c, f)


def python_sum(values: Iterable[float], start: float = 0) -> float:
    """``sum(values, start)`` of Python floats, written out as this interpreter computes it."""
    return _sum_as_python(list(values), start, lambda cond, a, b: a if cond else b,
                          lambda c: bool(c) and math.isfinite(c))


def _symbolic(x: Any) -> bool:
    return type(x).__module__.startswith("casadi")


def _sum(values: Iterable[Any], /, start: Any = 0) -> Any:
    xs = list(values)
    if not any(_symbolic(x) for x in [start, *xs]):
        return _builtin_sum(xs, start)
    import casadi as ca

    return _sum_as_python(xs, start, ca.if_else, lambda c: ca.logic_and(c != 0, ca.fabs(c) < ca.inf))


@contextlib.contextmanager
def exact_trace() -> Iterator[None]:
    """While the block runs, CasADi records every operation as written (no simplification on
    the fly) and the built-in ``sum`` on symbols writes what it does on floats."""
    import casadi as ca

    simplify = ca.GlobalOptions.getSimplificationOnTheFly()
    ca.GlobalOptions.setSimplificationOnTheFly(False)
    builtins.sum = _sum
    try:
        yield
    finally:
        builtins.sum = _builtin_sum
        ca.GlobalOptions.setSimplificationOnTheFly(simplify)

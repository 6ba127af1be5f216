"""Multi-rate sample and hold: the plant steps every h, the law is sampled every m steps and
its inputs are held over [t_jm, t_jm + m h) (``[master_options] m = M``; m = 1 is sample and hold).

The law's ``observe`` sees each of its own sampling intervals (length m h), as a law sampled
at m h would; outputs are recorded on the plant's grid t_k = start + k h.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from harness.sim.masters.base import Loop, Master

__all__ = ["MASTER", "run", "options"]


def options(given: Mapping[str, Any]) -> dict[str, Any]:
    """``m``: plant steps per law sample, a positive integer (default 1)."""
    extra = sorted(set(given) - {"m"})
    if extra:
        raise ValueError(f"takes only m (got {', '.join(extra)})")
    m = given.get("m", 1)
    if isinstance(m, bool) or not isinstance(m, int) or m < 1:
        raise ValueError(f"m must be a positive integer (got {m!r})")
    return {"m": m}


def run(loop: Loop, opts: Mapping[str, Any]) -> None:
    """The run of ``loop``, the law called every ``m`` communication steps."""
    m = options(opts)["m"]
    h, t0, law = loop.h, loop.start_time, loop.controller
    u = loop.first_input(t0)
    for j in range(0, loop.n + 1, m):              # the law's samples, t_j = start + j h
        held = loop.input_at(u, t0 + j * h)
        if held is None or _hold(loop, held, j, m):
            break
        t_next = t0 + (j + m) * h
        y = loop.measure(t_next, m * h)             # the law's own interval: m h
        if y is not None:
            u = np.asarray(law(t_next, y), dtype=float)
    loop.finish()


def _hold(loop: Loop, held: np.ndarray, j: int, m: int) -> bool:
    """The plant's steps j ... j + m - 1 with ``held`` applied, each sample recorded; True when
    the run ends in them (its last step, or a sample that stops it)."""
    loop.set_u(held)                                # held over [t_j, t_j + m h)
    for k in range(j, min(j + m, loop.n + 1)):
        t = loop.start_time + k * loop.h
        if loop.sample(k, t, held) or k == loop.n:
            return True
        loop.step(t, loop.h)
    return False


MASTER = Master("multirate", run, "the law every m plant steps, its inputs held over m h", options=options)

"""Sample and hold: at t_k the law reads the plant's outputs y_k and its inputs u_k = law(y_k)
are held over [t_k, t_k + h); t_k = start + k h. With a controller FMU on a Co-Simulation
plant the whole run goes through the C loop (:mod:`harness.sim.compiled`)."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from harness.sim.masters.base import Loop, Master

__all__ = ["MASTER", "run"]


def run(loop: Loop, options: Mapping[str, Any]) -> None:
    """The run of ``loop``, the law called at every communication step."""
    h, t0, law, n = loop.h, loop.start_time, loop.controller, loop.n
    input_at, set_u, sample, step, measure = loop.input_at, loop.set_u, loop.sample, loop.step, loop.measure
    u = loop.first_input(t0)
    for k in range(n + 1):
        t = t0 + k * h
        held = input_at(u, t)
        if held is None:
            break
        set_u(held)                         # held over [t, t + h); outputs at t now see u(t)
        if sample(k, t, held) or k == n:
            break
        step(t, h)
        t_next = t0 + (k + 1) * h
        y = measure(t_next, h)
        if y is not None:
            u = np.asarray(law(t_next, y), dtype=float)
    loop.finish()


MASTER = Master("sample-and-hold", run, "the law at every step, its inputs held over the next (zero-order hold)",
                compiled=True)

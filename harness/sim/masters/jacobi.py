"""libcosim's fixed-step algorithm: plant and controller both step from t_k, then the outputs
are exchanged.

The inputs over [t_k+1, t_k+2) are what the controller output at t_k+1 before it saw
y_k+1: a direct-feedthrough law acts one step later (u = law(y_k) over [t_k+1, t_k+2); at
t_0 the initial exchange gives law(y_0)). Time as libcosim counts it: integer nanoseconds,
t_k = (k · h_ns) / 1e9 and doStep's step h_ns / 1e9. A controller FMU
(:class:`~harness.toolchain.ctlspec.FMUController`) steps with the plant; a Python law sees
y_k at t_k, its output delayed by one step. Outputs are recorded as libcosim's observers see
them: after the step, before the exchange (an output with direct feedthrough of u, like λ,
still with the inputs of the step before). At t_0 they are observed after the initial
exchange, as libcosim's observers first see a system once it is initialised: the t_0 row
never holds the plant's input start values (which once gave the finger a contact force
f < 0 at t = 0 under this master, where OMSimulator and sample-and-hold give f = 0.48 N).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from harness.sim.masters.base import Loop, Master

__all__ = ["MASTER", "run"]


def run(loop: Loop, options: Mapping[str, Any]) -> None:
    """The run of ``loop`` on libcosim's nanosecond grid, the law's output one step late."""
    h_ns, t0_ns = int(round(loop.h * 1e9)), int(round(loop.start_time * 1e9))
    h, law = h_ns / 1e9, loop.controller
    fmu_ctl = getattr(law, "jacobi_step", None)
    u: np.ndarray | None = loop.first_input(t0_ns / 1e9)
    pending: np.ndarray | None = u
    for k in range(loop.n + 1):
        t = (t0_ns + k * h_ns) / 1e9
        held = loop.input_at(u, t)
        if held is None:
            break
        if k == 0:
            loop.set_u(held)                              # the initial exchange precedes the first observation
        if loop.sample(k, t, held) or k == loop.n:      # sampled before the exchange, as libcosim observes
            break
        loop.set_u(held)
        loop.step(t, h)
        t_next = (t0_ns + (k + 1) * h_ns) / 1e9
        if fmu_ctl is not None:
            u = np.asarray(fmu_ctl(t, h), dtype=float)     # still with y_k
            y = loop.get_y()
            loop.reason = loop.measured_problem(y, t_next)
            law.set_measurements(y)                        # type: ignore[attr-defined]
            continue
        seen = loop.measure(t_next, h)
        if seen is not None:                              # a Python law's output arrives one step later
            u, pending = pending, np.asarray(law(t_next, seen), dtype=float)
    loop.finish()


MASTER = Master("jacobi", run, "libcosim's fixed step: both units step, then exchange (a law acts one step later)")

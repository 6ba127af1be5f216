"""What a master algorithm is and what it works with: :class:`Master` and :class:`Loop`.

:func:`harness.sim.cosim.simulate` sets a run up (instance reset and initialised, getters and
setters of the bound value references, the arrays a run records into) and hands it to the
master's ``run`` as a :class:`Loop`. A master decides when the controller is called, when
its inputs reach the plant and on which time grid; the loop records, tracks and tests each
sample the same way for every master, so that results differ only by the algorithm.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from harness.base.controller import Controller
from harness.sim.binding import Binding, finite, sample_problem

__all__ = ["Master", "Loop", "WATCH_EVERY"]

#: steps between two calls of a run's watch (its wall-clock limit and progress)
WATCH_EVERY = 256


@dataclass(frozen=True)
class Master:
    """A master algorithm: one row of the table :data:`harness.sim.masters.MASTERS`."""

    name: str                                  #: the scenario's ``master`` value
    #: ``run(loop, options)``: the whole run over ``loop.n`` communication steps
    run: Callable[[Loop, Mapping[str, Any]], None]
    summary: str                               #: one line for the documentation and error messages
    #: ``options(given) -> dict``: the checked ``master_options`` of a scenario (``ValueError``
    #: naming the bad key); the default accepts none
    options: Callable[[Mapping[str, Any]], dict[str, Any]] = field(default=lambda given: _no_options(given))
    compiled: bool = False                     #: the C loop (``runtime/closed_loop.c``) implements it


def _no_options(given: Mapping[str, Any]) -> dict[str, Any]:
    if given:
        raise ValueError(f"takes no master_options (got {', '.join(sorted(given))})")
    return {}


@dataclass
class Loop:
    """One run in progress: the plant's accessors, the law, and what has been recorded.

    ``status`` and ``reason`` end as the run's (``"failed"`` with the reason the run stopped);
    ``k_rec`` and ``k_trk`` count the recorded and the tracked samples.
    """

    controller: Controller
    binding: Binding
    n: int                                    #: communication steps of the run
    h: float                                  #: communication step [s]
    start_time: float
    record_every: int
    bound_idx: list[tuple]
    get_y: Callable[[], np.ndarray]           #: the law's measurements
    get_rec: Callable[[], np.ndarray]         #: the recorded outputs
    get_trk: Callable[[], np.ndarray] | None  #: the outputs read at every step
    set_u: Callable[[np.ndarray], None]
    step: Callable[[float, float], Any]       #: the plant's doStep (t, h)
    T: np.ndarray
    Y: np.ndarray
    Ui: np.ndarray
    S: np.ndarray
    Tt: np.ndarray
    D: np.ndarray
    k_rec: int = 0
    k_trk: int = 0
    status: str = "ok"
    reason: str = ""
    #: ``watch(t) -> reason``, called every :data:`WATCH_EVERY` steps: a non-empty reason ends
    #: the run (a wall-clock limit); it may show progress (:class:`harness.studies.progress.RunWatch`)
    watch: Callable[[float], str] | None = None

    def measured_problem(self, y: np.ndarray, t: float) -> str:
        """Why the measurements ``y`` at ``t`` end the run (a non-finite value), or ``""``."""
        if not finite(y):
            bad = [nm for nm, v in zip(self.controller.reads, y) if not np.isfinite(v)]
            return f"non-finite measurement {', '.join(bad)} at t = {t:.6g} s"
        return ""

    def first_input(self, t0: float) -> np.ndarray | None:
        """The law's output at ``t0`` from the plant's initial outputs (None: ``reason`` says why)."""
        y = self.get_y()
        self.reason = self.measured_problem(y, t0)
        return None if self.reason else np.asarray(self.controller(t0, y), dtype=float)

    def input_at(self, u: np.ndarray | None, t: float) -> np.ndarray | None:
        """The law's input ``u`` to apply at ``t``, or None when the run ends there: a reason is
        pending, or the input is not finite."""
        if self.reason:
            self.status = "failed"
            return None
        if u is None or not finite(u):
            self.status, self.reason = "failed", f"controller returned a non-finite input at t = {t:.6g} s"
            return None
        return u

    def sample(self, k: int, t: float, u: np.ndarray) -> bool:
        """Track step ``k`` and record it when it is a recorded one; True when the run must stop."""
        if self.watch is not None and k % WATCH_EVERY == 0 and k:
            why = self.watch(t)
            if why:
                self.status, self.reason = "failed", why
                return True
        if self.get_trk is not None:           # every step, where the recorder would read them
            self.Tt[self.k_trk], self.D[self.k_trk] = t, self.get_trk()
            self.k_trk += 1
        if not (k % self.record_every == 0 or k == self.n):
            return False
        if self.k_rec == len(self.T):
            return True
        vals = self.get_rec()
        self.T[self.k_rec], self.Y[self.k_rec], self.Ui[self.k_rec], self.S[self.k_rec] = \
            t, vals, u, self.controller.signals()
        self.k_rec += 1
        problem = sample_problem(self.binding, vals, self.bound_idx, t)
        if problem:
            self.status, self.reason = "failed", problem
            return True
        return False

    def measure(self, t: float, h: float) -> np.ndarray | None:
        """The measurements after a step of ``h`` ending at ``t``, shown to the law's
        ``observe``; None when they end the run (``reason`` says why)."""
        y = self.get_y()
        self.controller.observe(t, y, h)
        self.reason = self.measured_problem(y, t)
        return None if self.reason else y

    def finish(self) -> None:
        """A pending reason fails the run."""
        if self.reason and self.status == "ok":
            self.status = "failed"

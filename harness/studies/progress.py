"""Progress of a study: runs done out of the total, elapsed time and ETA.

On a terminal a bar redrawn in place; elsewhere (CI logs, files) a plain line per finished
run. Used by the Monte-Carlo studies and by ``verify`` (so also by the main job).
"""
from __future__ import annotations

import logging
import math
import sys
import time

__all__ = ["Progress", "RunWatch", "TIMEOUT_S"]

#: the wall-clock limit of one run by default [s]: ``verify --timeout``, a study's
#: ``[execution] timeout_s``, the pytest plugin's ``--bench-timeout``
TIMEOUT_S = 300.0


def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min"


class Progress:
    """Runs done of ``total`` (``already`` of them before this start, e.g. a resumed study).

    Parameters
    ----------
    total, already : int
        Runs of the study, and how many were finished before (they count as done).
    stream : file, optional
        Where to write (default ``sys.stderr``). Nothing is written when the command line
        asked for quiet (``-q``: the ``harness`` logger above info level).
    label : str
        The study's name, at the head of each line.
    every_s : float
        Least seconds between two plain lines (0: a line per run); the last run always prints.
    verdicts : bool
        Whether ``update``'s flag is a verdict (every check held) to count; false where the
        checks come after the runs (the flag is then ignored).
    """

    def __init__(self, total: int, already: int = 0, stream=None, label: str = "", every_s: float = 0.0,
                 verdicts: bool = True):
        self.verdicts = verdicts
        self.total, self.done, self.failed = total, already, 0
        self.start_done = already
        self.stream = sys.stderr if stream is None else stream
        self.label = label
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.t0 = time.monotonic()
        self.last = -math.inf
        self.every = every_s
        level = logging.getLogger("harness").level        # NOTSET: not configured (a library call)
        self.enabled = level == logging.NOTSET or level <= logging.INFO

    def update(self, passed: bool) -> None:
        """One more run finished (``passed``: every check held)."""
        self.done += 1
        self.failed += 0 if passed else 1
        now = time.monotonic()
        if self.enabled and (self.tty or now - self.last >= self.every or self.done == self.total):
            self.last = now
            self._print(now)

    def tick(self, quiet_s: float = 8.0) -> None:
        """No run finished since the last call: say where the study is when nothing was written
        for ``quiet_s`` seconds (so that a study of long runs is never silent for long)."""
        now = time.monotonic()
        if self.enabled and now - max(self.last, self.t0) >= quiet_s:
            self.last = now
            self._print(now)

    def message(self, now: float | None = None) -> str:
        el = (time.monotonic() if now is None else now) - self.t0
        new = self.done - self.start_done
        rate = new / el if el > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        head = f"{self.label}: " if self.label else ""
        fails = f", {self.failed} not passing every check" if self.verdicts else ""
        return (f"{head}{self.done}/{self.total} runs{fails}, "
                f"{_duration(el)} elapsed, {rate:.2f} runs/s, {_duration(left)} left")

    def _print(self, now: float) -> None:
        msg = self.message(now)
        if self.tty:
            width = 30
            fill = int(width * self.done / max(1, self.total))
            self.stream.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {msg}   ")
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(f"progress: {msg}\n")
        self.stream.flush()


class RunWatch:
    """The watch over one run in progress: its wall-clock limit and its progress in simulated time.

    Called by the master's loop with the simulated time ``t`` every few hundred steps
    (:class:`harness.sim.masters.base.Loop`); returns the reason that ends the run (its
    wall-clock limit reached) or ``""``. A run that lasts longer than ``after_s`` shows where
    it is every ``every_s`` seconds (simulated time of the horizon, wall time, ETA), so no run
    is silent for longer than that.

    Parameters
    ----------
    label : str
        The run's name.
    start, stop : float
        Simulated start and stop time of the run [s].
    timeout_s : float
        Wall-clock limit of the run [s] (``inf``: none).
    stream : file, optional
        Where progress goes (default ``sys.stderr``); nothing under ``-q``.
    after_s, every_s : float
        First line after this many seconds, then one every ``every_s``.
    what : str
        How the limit is set, for the reason (``"verify --timeout"``).
    """

    def __init__(self, label: str, start: float, stop: float, timeout_s: float = math.inf, stream=None,
                 after_s: float = 5.0, every_s: float = 5.0, what: str = "--timeout"):
        self.label, self.start, self.stop = label, float(start), float(stop)
        self.timeout_s, self.after_s, self.every_s, self.what = float(timeout_s), after_s, every_s, what
        self.stream = sys.stderr if stream is None else stream
        self.t0 = time.monotonic()
        self.next = self.t0 + after_s
        level = logging.getLogger("harness").level
        self.enabled = level == logging.NOTSET or level <= logging.INFO
        self.lines = 0                         #: progress lines written

    def __call__(self, t: float) -> str:
        now = time.monotonic()
        el = now - self.t0
        span = max(self.stop - self.start, 1e-300)
        if el > self.timeout_s:
            return (f"wall-clock limit of {self.timeout_s:g} s reached at t = {t:.6g} s of {self.stop:g} s "
                    f"({100 * (t - self.start) / span:.0f} % simulated; {self.what} sets the limit)")
        if now >= self.next:
            self.next = now + self.every_s
            if self.enabled:
                frac = (t - self.start) / span
                left = el * (1 - frac) / frac if frac > 0 else math.inf
                self.stream.write(f"progress: {self.label}: t = {t:.4g} of {self.stop:g} s ({100 * frac:.0f} %), "
                                  f"{_duration(el)} elapsed, {_duration(left)} left\n")
                self.stream.flush()
                self.lines += 1
        return ""

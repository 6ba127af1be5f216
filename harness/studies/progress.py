"""Progress of a study: runs done out of the total, elapsed time and ETA.

On a terminal a bar redrawn in place; elsewhere (CI logs, files) a plain line per finished
run. Used by the Monte-Carlo studies and by ``verify`` (so also by the main job).
"""
from __future__ import annotations

import logging
import math
import sys
import time

__all__ = ["Progress"]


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

"""Logging of the bench: every module logs to ``logging.getLogger(__name__)`` (under
``harness``); the command line sets the level with ``-v`` / ``-q`` (:func:`configure`).

Results (verdict lines, tables) are printed to stdout by the commands; what the bench does
on the way (FMUs built, runs resumed, workers lost, progress) is logged to stderr. A library
user sees warnings only, until they configure logging themselves.
"""
from __future__ import annotations

import logging
import sys
from typing import TextIO

__all__ = ["configure", "verbosity_level"]

#: -q -q, -q, (default), -v, -v -v
_LEVELS = {-2: logging.ERROR, -1: logging.WARNING, 0: logging.INFO, 1: logging.DEBUG}


class _Format(logging.Formatter):
    """``message`` for info, ``warning: message`` and ``error: message`` above it; at debug
    level every line names its logger."""

    def __init__(self, debug: bool):
        super().__init__()
        self.debug = debug

    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        if record.exc_info and self.debug:
            msg += "\n" + self.formatException(record.exc_info)
        head = f"{record.name}: " if self.debug else ""
        if record.levelno >= logging.WARNING:
            head += f"{record.levelname.lower()}: "
        elif record.levelno < logging.INFO:
            head += "debug: "
        return head + msg


def verbosity_level(verbose: int = 0, quiet: int = 0) -> int:
    """The logging level of ``-v`` given ``verbose`` times and ``-q`` given ``quiet`` times."""
    return _LEVELS[max(-2, min(1, verbose - quiet))]


def configure(verbose: int = 0, quiet: int = 0, stream: TextIO | None = None) -> int:
    """Send the ``harness`` loggers to ``stream`` (stderr) at the level of ``-v``/``-q``; returns it."""
    level = verbosity_level(verbose, quiet)
    logger = logging.getLogger("harness")
    for h in list(logger.handlers):
        if getattr(h, "_bench", False):
            logger.removeHandler(h)
    handler = logging.StreamHandler(sys.stderr if stream is None else stream)
    handler.setFormatter(_Format(debug=level <= logging.DEBUG))
    handler._bench = True  # type: ignore[attr-defined]
    logger.addHandler(handler)
    logger.setLevel(level)
    logger.propagate = False
    return level

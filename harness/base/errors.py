"""Exception hierarchy of the verification bench.

Every error subclasses a built-in exception, so callers can catch either the precise
bench error or the familiar built-in (FMPy and python-control follow the same habit).
"""
from __future__ import annotations

__all__ = ["BenchError", "ModelicaSyntaxError", "UnsupportedConstructError", "CompilerNotFoundError",
           "BuildError", "FMUError", "BindingError", "ScenarioError", "UnsupportedFeatureError",
           "FMUModeError", "ThresholdError", "StorageError", "StudyLockedError", "StudyError"]


class BenchError(Exception):
    """Base class of all errors raised on purpose by the bench."""


class ModelicaSyntaxError(BenchError, SyntaxError):
    """A Modelica source file does not parse.

    ``filename``, ``lineno`` and ``offset`` (1-based column) are set like those of a
    Python :class:`SyntaxError`, and ``str()`` names all three.
    """

    def __init__(self, message: str, filename: str, lineno: int, offset: int, text: str = ""):
        SyntaxError.__init__(self, message, (filename, lineno, offset, text))
        self.reason = message

    def __str__(self) -> str:
        return f"{self.filename}:{self.lineno}:{self.offset}: syntax error: {self.reason}"


class UnsupportedConstructError(BenchError, NotImplementedError):
    """A Modelica construct that the front end or the FMU runtime cannot translate."""


class CompilerNotFoundError(BenchError, FileNotFoundError):
    """The C compiler needed to build the FMU binaries is missing."""


class BuildError(BenchError, RuntimeError):
    """Code generation or compilation of an FMU failed."""


class FMUError(BenchError, RuntimeError):
    """An FMU function returned an error, or the FMU archive is unusable."""


class BindingError(BenchError, KeyError):
    """A controller names an FMU variable that does not exist or does not fit."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class ScenarioError(BenchError, ValueError):
    """A scenario file has wrong types, unknown keys or values out of range."""


class UnsupportedFeatureError(FMUError, NotImplementedError):
    """An FMU needs a feature the importer does not implement (clocks, Scheduled Execution, ...).

    Raised before the run, naming the feature, so that no result is computed without it.
    """


class FMUModeError(BindingError):
    """A variable set in a state of the FMU where the FMI standard does not allow it."""


class ThresholdError(ScenarioError, KeyError):
    """A threshold name that no check has (from a scenario or the command line)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class StorageError(BenchError, OSError):
    """A result store or report cannot be written: disk full, read-only or missing folder.

    ``str()`` names the path and the cause; finished work is kept, and running the same
    command again once the cause is gone resumes it.
    """

    def __str__(self) -> str:
        return self.strerror or super().__str__()


class StudyLockedError(BenchError, RuntimeError):
    """Another live process is running the same study folder (the message names its pid)."""


class StudyError(BenchError, RuntimeError):
    """A study cannot go on (a Dask cluster without workers, ...); finished runs are kept."""

"""Loading and driving FMUs (FMI 2.0 and 3.0, Co-Simulation and Model Exchange).

A thin layer over FMPy's low-level classes that the rest of the bench uses:
:class:`FMU` reads and extracts an archive once; :meth:`FMU.instantiate` gives an
:class:`Instance` that can be reset and reused for many runs. Variable names are checked
against the modelDescription (:class:`~harness.base.errors.BindingError` names the variable,
the FMU and the closest existing names); FMI errors become :class:`~harness.base.errors.FMUError`
carrying the FMU's own log messages.
"""
from __future__ import annotations

import difflib
import logging
import lzma
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
import zlib
from collections.abc import Callable, Iterable, Sequence
from ctypes import POINTER, byref, c_double, c_int, c_uint, c_void_p, cast
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from harness.base.errors import BindingError, FMUError, FMUModeError, UnsupportedFeatureError
from harness.fmi.mdcheck import DEFAULT_LIMITS, ArchiveLimits, archive_problems, semantic_problems

log = logging.getLogger(__name__)


__all__ = ["shares_interpreter", "FLOAT_CALLS", "FLOAT_TYPES", "INT_TYPES", "VALUE_TYPES", "VariableInfo", "FMU",
           "settable", "Instance"]


def _unzip_errors() -> tuple[type[BaseException], ...]:
    """What reading a damaged or unusual zip member raises: a corrupt deflate stream (zlib.error),
    a compression method Python lacks (NotImplementedError), the encrypted flag (RuntimeError),
    a damaged LZMA stream (lzma.LZMAError), a truncated member (EOFError), a bad CRC (BadZipFile)."""

    return (zipfile.BadZipFile, OSError, EOFError, ValueError, zlib.error, NotImplementedError, RuntimeError,
            lzma.LZMAError)


def _check_archive(archive: Path, limits: ArchiveLimits) -> None:
    """Check the archive (:func:`~harness.fmi.mdcheck.archive_problems`) and its
    modelDescription.xml (:func:`~harness.fmi.mdcheck.semantic_problems`) before anything is
    decompressed beyond that one file."""

    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError) as exc:
        raise FMUError(f"{archive}: not a readable FMU archive ({exc})") from None
    with zf:
        bad = archive_problems(zf, limits, archive.stat().st_size)
        if bad:
            raise FMUError(f"{archive}: refusing the archive: {'; '.join(bad)}")
        try:
            xml = zf.read("modelDescription.xml")
        except KeyError:
            raise FMUError(f"{archive}: not an FMU: the archive has no modelDescription.xml") from None
        except _unzip_errors() as exc:
            raise FMUError(f"{archive}: cannot read modelDescription.xml from the archive "
                           f"({type(exc).__name__}: {exc})") from None
    try:
        bad = semantic_problems(xml)
    except ET.ParseError as exc:
        raise FMUError(f"{archive}: modelDescription.xml is not well-formed XML: {exc}") from None
    if bad:
        raise FMUError(f"{archive}: invalid modelDescription.xml: {'; '.join(bad)}")


def _safe_extract(archive: Path, dest: Path) -> None:
    """Extract an FMU already checked by :func:`_check_archive`."""
    member = "?"
    try:
        with zipfile.ZipFile(archive) as zf:
            for info in zf.infolist():
                member = info.filename
                zf.extract(info, dest)
    except _unzip_errors() as exc:
        raise FMUError(f"{archive}: cannot extract {member!r} from the archive ({type(exc).__name__}: "
                       f"{' '.join(str(exc).split())})") from None


#: FMUs loaded whose binary runs Python code in this interpreter (pythonfmu): their C++
#: statics are torn down by ``exit()`` after the interpreter is gone, which can corrupt the
#: heap ("corrupted double-linked list"); :func:`harness.cli.cli` then ends with ``_exit``
_SHARED_INTERPRETER: set[str] = set()


def shares_interpreter() -> bool:
    """Whether an FMU binary that runs in this Python interpreter was loaded (see above)."""
    return bool(_SHARED_INTERPRETER)


#: FMI 3 types (FMI 2's Real, Integer, Boolean, String and Enumeration map onto them)
FLOAT_TYPES = ("Real", "Float64", "Float32")
INT_TYPES = ("Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")
VALUE_TYPES = FLOAT_TYPES + INT_TYPES + ("Boolean", "String", "Binary")
#: the FMI functions the master's fast paths call directly, by FMI version: set and get of
#: Float64 (FMI 2: Real) values, doStep (the C loops take them by address: Instance.call_pointers)
FLOAT_CALLS = {2: ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep"), 3: ("fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep")}


@dataclass(frozen=True)
class VariableInfo:
    """What the bench needs to know about one FMU variable."""

    name: str
    value_reference: int
    causality: str
    variability: str
    unit: str
    description: str
    start: float | None
    type: str = "Real"                 #: FMI type name (``Real``, ``Float64``, ``Int8``, ``String`` ...)
    shape: tuple[int, ...] = ()        #: FMI 3 array dimensions (``()`` for a scalar)
    initial: str | None = None
    raw_start: str | None = None       #: the start attribute as written in the modelDescription

    @property
    def size(self) -> int:
        """Number of scalar values (1 for a scalar)."""
        n = 1
        for d in self.shape:
            n *= int(d)
        return n

    @property
    def is_float(self) -> bool:
        return self.type in FLOAT_TYPES

    @property
    def continuous(self) -> bool:
        return self.variability == "continuous" and self.is_float


class FMU:
    """An FMU archive, read and extracted once.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.
    limits : ArchiveLimits, optional
        Sizes beyond which the archive is refused unopened (zip bombs).
    """

    def __init__(self, path: str | os.PathLike[str], limits: ArchiveLimits = DEFAULT_LIMITS) -> None:
        import fmpy
        from fmpy.model_description import ValidationError

        self.path = Path(path)
        if not self.path.is_file():              # a FIFO or device would block or never end
            raise FMUError(f"{self.path}: no such FMU file" if not self.path.exists() else
                           f"{self.path}: not a regular file, so not an FMU archive")
        _check_archive(self.path, limits)
        try:
            self.model_description = fmpy.read_model_description(str(self.path), validate=True)
        except ValidationError as exc:
            raise FMUError(f"{self.path}: invalid modelDescription.xml: {exc}") from None
        except Exception as exc:
            raise FMUError(f"{self.path}: cannot read modelDescription.xml: {exc}") from None
        md = self.model_description
        self.fmi_version = int(md.fmiVersion.split(".")[0])
        self.name = md.modelName
        self.variables: dict[str, VariableInfo] = {}
        for v in md.modelVariables:
            start = None
            try:
                start = float(v.start) if v.start is not None else None
            except (TypeError, ValueError):
                pass
            unit = v.unit or (v.declaredType.unit if getattr(v, "declaredType", None) is not None else "") or ""
            self.variables[v.name] = VariableInfo(v.name, v.valueReference, v.causality, v.variability,
                                                  unit, v.description or "", start, v.type,
                                                  tuple(int(d) for d in (getattr(v, "shape", None) or ())),
                                                  v.initial, v.start)
        self._tmp: str | None = tempfile.mkdtemp(prefix="bench-fmu-")
        try:
            _safe_extract(self.path, Path(self._tmp))
        except FMUError:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None
            raise
        self.unzip_dir = self._tmp

    # -- variables ----------------------------------------------------------------------
    def variable(self, name: str) -> VariableInfo:
        """The variable ``name``; :class:`BindingError` with the closest names if missing."""
        try:
            return self.variables[name]
        except KeyError:
            close = difflib.get_close_matches(name, list(self.variables), n=5, cutoff=0.5)
            hint = f"; closest: {', '.join(close)}" if close else ""
            raise BindingError(f"FMU {self.name!r} ({self.path.name}) has no variable {name!r}{hint}") from None

    def vrs(self, names: Iterable[str]) -> list[int]:
        return [self.variable(n).value_reference for n in names]

    @property
    def inputs(self) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == "input"]

    @property
    def outputs(self) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == "output"]

    @property
    def parameters(self) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == "parameter"]

    @property
    def default_experiment(self) -> Any:
        return self.model_description.defaultExperiment

    def supports(self, kind: str) -> bool:
        md = self.model_description
        return (md.coSimulation if kind == "CS" else md.modelExchange) is not None

    def unsupported_features(self, kind: str) -> list[str]:
        """Features of this FMU that the importer does not implement for interface ``kind``.

        An FMU that needs one of them is refused before the run (:meth:`instantiate`), so
        that no run can end "ok" with a result the importer could not compute correctly.
        """
        md = self.model_description
        out = []
        if self.fmi_version not in (2, 3):
            out.append(f"FMI {md.fmiVersion} (only FMI 2.0 and 3.0 are supported)")
        if not self.supports(kind):
            have = [k for k in ("CS", "ME") if self.supports(k)]
            if getattr(md, "scheduledExecution", None) is not None:
                have.append("Scheduled Execution, which the bench does not support")
            out.append(f"the {'Co-Simulation' if kind == 'CS' else 'Model Exchange'} interface (the FMU offers "
                       f"{' and '.join(have) or 'no interface'})")
        clocks = [n for n, v in self.variables.items() if v.type == "Clock"]
        if clocks:
            out.append(f"clocks (FMI 3 Clock variables: {', '.join(clocks[:5])})")
        for n, v in self.variables.items():
            if v.type not in VALUE_TYPES + ("Clock",):
                out.append(f"variable {n!r} of type {v.type}")
        return out

    def require_supported(self, kind: str) -> None:
        """Raise :class:`UnsupportedFeatureError` naming every unsupported feature."""
        bad = self.unsupported_features(kind)
        if bad:
            raise UnsupportedFeatureError(f"{self.path}: not supported by the bench's importer: {'; '.join(bad)}")

    def instantiate(self, kind: str = "CS", name: str = "instance") -> "Instance":
        """Load the binary and create an instance (``kind``: ``"CS"`` or ``"ME"``)."""
        if kind not in ("CS", "ME"):
            raise ValueError(f"kind must be 'CS' or 'ME', not {kind!r}")
        self.require_supported(kind)
        return Instance(self, kind, name)

    def close(self) -> None:
        """Remove the extracted files."""
        if self._tmp:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self) -> FMU:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


def settable(v: VariableInfo, mode: str, fmi_version: int) -> bool:
    """Whether the FMI standard lets an importer set ``v`` in ``mode``.

    Modes: ``instantiated``, ``configuration``, ``initialization`` (before and during
    initialisation), ``continuousTime`` and ``event`` (Model Exchange), ``stepComplete``
    (Co-Simulation). FMI 2.0 section 3.2.3 / 4.2.4 and FMI 3.0 section 2.2.6 (tables of
    allowed calls per state).
    """
    if v.variability == "constant" or v.causality in ("independent", "calculatedParameter"):
        return False
    if v.causality == "structuralParameter":
        return mode == "configuration"
    if mode in ("instantiated", "initialization"):
        return (v.causality in ("parameter", "input") or v.initial in ("exact", "approx")
                or (v.initial is None and v.raw_start is not None and v.causality in ("local", "output")
                    and v.variability == "continuous"))
    if mode == "continuousTime":
        return v.causality == "input" and v.continuous
    if mode in ("event", "stepComplete"):
        return v.causality == "input" or (v.causality == "parameter" and v.variability == "tunable")
    return False


def _mode_rule(v: VariableInfo) -> str:
    if v.variability == "constant":
        return "a constant can never be set"
    if v.causality == "structuralParameter":
        return "a structural parameter only in configuration mode"
    if v.causality == "parameter" and v.variability == "fixed":
        return "a fixed parameter only before initialisation ends"
    if v.causality == "input" and not v.continuous:
        return "a discrete input only in event mode (Model Exchange) or between steps (Co-Simulation)"
    if v.causality in ("local", "output"):
        return "a local or output variable only as a start value before initialisation"
    return "see the FMI standard's table of allowed calls"


class Instance:
    """One instantiated FMU, reusable across runs through :meth:`reset`.

    Tracks the FMI state (``mode``) so that values are set only where the standard allows
    (:func:`settable`; :class:`~harness.base.errors.FMUModeError` otherwise).
    """

    def __init__(self, fmu: FMU, kind: str, name: str):
        from fmpy import fmi2, fmi3

        self.fmu = fmu
        self.kind = kind
        self.messages: list[str] = []
        md = fmu.model_description
        self._early = bool(kind == "CS" and fmu.fmi_version == 3
                           and getattr(md.coSimulation, "mightReturnEarlyFromDoStep", False))
        ident = (md.coSimulation if kind == "CS" else md.modelExchange).modelIdentifier
        common = dict(guid=md.guid, unzipDirectory=fmu.unzip_dir, modelIdentifier=ident, instanceName=name)
        try:
            if fmu.fmi_version == 2:
                cls = fmi2.FMU2Slave if kind == "CS" else fmi2.FMU2Model
                self._f = cls(**common)
                cb = fmi2.fmi2CallbackFunctions()
                cb.logger = fmi2.fmi2CallbackLoggerTYPE(self._log2)
                cb.allocateMemory = fmi2.defaultCallbacks.allocateMemory
                cb.freeMemory = fmi2.defaultCallbacks.freeMemory
                self._callbacks = cb
                self._f.instantiate(callbacks=cb)
            elif fmu.fmi_version == 3:
                cls = fmi3.FMU3Slave if kind == "CS" else fmi3.FMU3Model
                self._f = cls(**common)
                if kind == "CS":
                    self._f.instantiate(logMessage=self._log3, earlyReturnAllowed=self._early)
                else:
                    self._f.instantiate(logMessage=self._log3)
            else:
                raise FMUError(f"{fmu.path}: FMI version {fmu.fmi_version} is not supported")
        except FMUError:
            raise
        except Exception as exc:
            raise FMUError(f"{fmu.path}: cannot instantiate ({exc}){self._log_tail()}") from None
        self._initialized = False
        # pythonfmu binaries run their slave in this very interpreter: unloading one (FMPy's
        # freeInstance dlcloses the library) leaves Python objects whose code is gone, and the heap
        # is corrupted at exit ("corrupted double-linked list", seen with pythonfmu 0.7)
        self._keep_library = "pythonfmu" in (md.generationTool or "").lower()
        if self._keep_library:
            _SHARED_INTERPRETER.add(str(fmu.path))
        self.mode = "instantiated"
        self.terminated = False           #: the FMU asked to end the simulation
        self.next_event_time: float | None = None
        self.time = 0.0

    # -- logging ------------------------------------------------------------------------
    def _log2(self, env: Any, name: Any, status: int, category: Any, message: Any) -> None:
        self._message(status, category, message)

    def _log3(self, env: Any, status: int, category: Any, message: Any) -> None:
        self._message(status, category, message)

    def _message(self, status: int, category: Any, message: Any) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        self.messages.append(text)
        if log.isEnabledFor(logging.DEBUG):
            cat = category.decode("utf-8", "replace") if isinstance(category, bytes) else category
            log.debug("FMU %s [%s, status %s]: %s", self.fmu.name, cat, status, text)

    def _log_tail(self) -> str:
        return f": {' | '.join(self.messages[-3:])}" if self.messages else ""

    def _call(self, what: str, fn: Callable[..., Any], *args: Any) -> Any:
        try:
            return fn(*args)
        except Exception as exc:
            raise FMUError(f"FMU {self.fmu.name!r}: {what} failed ({exc}){self._log_tail()}") from None

    # -- life cycle ---------------------------------------------------------------------
    def setup(self, start_time: float = 0.0, tolerance: float | None = None,
              values: dict | None = None, stop_time: float | None = None) -> None:
        """Initialise: set ``values`` (parameters, start values) and leave initialisation mode.

        Structural parameters (FMI 3) are refused (:class:`UnsupportedFeatureError`). In Model Exchange
        the initial event iteration runs and the instance is left in continuous-time mode.
        """
        f = self._f
        values = dict(values or {})
        for n in values:
            self.fmu.variable(n)                     # BindingError with the closest names
        structural = {n: v for n, v in values.items() if self.fmu.variables[n].causality == "structuralParameter"}
        if structural:          # would change array sizes after the modelDescription was read
            raise UnsupportedFeatureError(f"FMU {self.fmu.name!r}: setting structural parameters "
                                          f"({', '.join(structural)}) is not supported: the bench keeps the "
                                          "array sizes of the modelDescription")
        rest = {n: v for n, v in values.items() if n not in structural}
        self.set_values(rest)
        if self.fmu.fmi_version == 2:
            self._call("fmi2SetupExperiment", f.setupExperiment, tolerance, start_time, stop_time)
            self._call("fmi2EnterInitializationMode", f.enterInitializationMode)
            self.mode = "initialization"
            self._call("fmi2ExitInitializationMode", f.exitInitializationMode)
        else:
            self._call("fmi3EnterInitializationMode", f.enterInitializationMode, tolerance, start_time, stop_time)
            self.mode = "initialization"
            self._call("fmi3ExitInitializationMode", f.exitInitializationMode)
        self.time = float(start_time)
        self.terminated = False
        self.next_event_time = None
        if self.kind == "ME":
            self.mode = "event"
            self.event_iteration()
            self.enter_continuous_time_mode()
        else:
            self.mode = "stepComplete"
        self._initialized = True

    def event_iteration(self) -> bool:
        """Model Exchange, in event mode: update discrete states until they settle (FMI 2
        ``fmi2NewDiscreteStates`` / FMI 3 ``fmi3UpdateDiscreteStates``).

        Sets :attr:`next_event_time` (or ``None``) and :attr:`terminated`; returns whether
        the continuous states were changed by the event (the integrator must restart).
        """
        f = self._f
        fn, name = ((f.newDiscreteStates, "fmi2NewDiscreteStates") if self.fmu.fmi_version == 2
                    else (f.updateDiscreteStates, "fmi3UpdateDiscreteStates"))
        changed = False
        for _ in range(10_000):
            need, term, _nominals, values_changed, defined, t_next = self._call(name, fn)
            changed = changed or bool(values_changed)
            if term:
                self.terminated = True
                break
            if not need:
                break
        else:
            raise FMUError(f"FMU {self.fmu.name!r}: event iteration did not converge at t = {self.time:.9g} s")
        self.next_event_time = float(t_next) if defined and not self.terminated else None
        return changed

    def enter_event_mode(self) -> None:
        self._call("enterEventMode", self._f.enterEventMode)
        self.mode = "event"

    def enter_continuous_time_mode(self) -> None:
        self._call("enterContinuousTimeMode", self._f.enterContinuousTimeMode)
        self.mode = "continuousTime"

    def completed_integrator_step(self) -> bool:
        """Model Exchange: tell the FMU an integrator step is done; True if it asks for an event."""
        md = self.fmu.model_description
        if self.fmu.fmi_version == 2 and not md.modelExchange.needsCompletedIntegratorStep:
            return False
        enter, term = self._call("completedIntegratorStep", self._f.completedIntegratorStep)
        if term:
            self.terminated = True
        return bool(enter)

    def reset(self) -> None:
        """Back to the instantiated state with the start values of the modelDescription."""
        self._call("reset", self._f.reset)
        self.messages.clear()
        self._initialized = False
        self.mode = "instantiated"
        self.terminated = False
        self.next_event_time = None

    def free(self) -> None:
        try:
            self._f.terminate()
        except Exception:
            pass
        try:
            if self._keep_library:     # free the instance, leave the binary loaded (see __init__)
                f = self._f
                (f.fmi2FreeInstance if self.fmu.fmi_version == 2 else f.fmi3FreeInstance)(f.component)
            else:
                self._f.freeInstance()
        except Exception:
            pass

    # -- values -------------------------------------------------------------------------
    def get(self, vrs: Sequence[int]) -> np.ndarray:
        f = self._f
        if self.fmu.fmi_version == 2:
            return np.asarray(self._call("fmi2GetReal", f.getReal, list(vrs)))
        return np.asarray(self._call("fmi3GetFloat64", f.getFloat64, list(vrs)))

    def set(self, vrs: Sequence[int], values: Sequence[float] | np.ndarray) -> None:
        f = self._f
        values = [float(v) for v in values]
        if self.fmu.fmi_version == 2:
            self._call("fmi2SetReal", f.setReal, list(vrs), values)
        else:
            self._call("fmi3SetFloat64", f.setFloat64, list(vrs), values)

    def _api_type(self, v: VariableInfo) -> str:
        """The name part of the FMI get/set function for ``v`` (``Real``, ``Float64``, ``Int64`` ...)."""
        if self.fmu.fmi_version == 2:
            return "Integer" if v.type == "Enumeration" else v.type
        return "Int64" if v.type == "Enumeration" else v.type

    def get_values(self, names: Iterable[str]) -> dict:
        """Values of ``names`` of any FMI type: float, int, bool, str, bytes, or a numpy array
        of the variable's shape for FMI 3 arrays."""
        out = {}
        groups: dict[str, list[VariableInfo]] = {}
        infos = [self.fmu.variable(n) for n in names]
        for v in infos:
            groups.setdefault(self._api_type(v), []).append(v)
        for api, vs in groups.items():
            fn = getattr(self._f, f"get{api}")
            vrs = [v.value_reference for v in vs]
            if self.fmu.fmi_version == 3:
                flat = self._call(f"fmi3Get{api}", fn, vrs, sum(v.size for v in vs))
            else:
                flat = self._call(f"fmi2Get{api}", fn, vrs)
            i = 0
            for v in vs:
                chunk = flat[i:i + v.size]
                i += v.size
                chunk = [_from_fmi(v.type, x) for x in chunk]
                out[v.name] = np.array(chunk).reshape(v.shape) if v.shape else chunk[0]
        return {n: out[n] for n in names}

    def set_values(self, values: dict) -> None:
        """Set variables of any FMI type, checking the standard's rules for the current mode."""
        groups: dict[str, list[tuple[VariableInfo, list]]] = {}
        for n, val in values.items():
            v = self.fmu.variable(n)
            if not settable(v, self.mode, self.fmu.fmi_version):
                raise FMUModeError(f"FMU {self.fmu.name!r}: cannot set {n!r} ({v.causality}, {v.variability}) "
                                   f"in {self.mode} mode: {_mode_rule(v)}")
            flat = list(np.asarray(val, dtype=object).ravel()) if v.shape else [val]
            if len(flat) != v.size:
                raise BindingError(f"FMU {self.fmu.name!r}: {n!r} has {v.size} values (shape {v.shape}), "
                                   f"got {len(flat)}")
            try:
                conv = [_to_fmi(v.type, x) for x in flat]
            except (TypeError, ValueError) as exc:
                raise BindingError(f"FMU {self.fmu.name!r}: {n!r} ({v.type}) cannot take {val!r}: {exc}") from None
            groups.setdefault(self._api_type(v), []).append((v, conv))
        for api, items in groups.items():
            fn = getattr(self._f, f"set{api}")
            vrs = [v.value_reference for v, _ in items]
            flat = [x for _, conv in items for x in conv]
            self._call(f"fmi{self.fmu.fmi_version}Set{api}", fn, vrs, flat)

    def do_step(self, t: float, h: float) -> float:
        """One Co-Simulation step from ``t`` over ``h``; returns the time reached.

        An FMI 3 FMU that returns early (``earlyReturn``) is stepped again from its
        ``lastSuccessfulTime`` until ``t + h``; a request to terminate (FMI 3
        ``terminateSimulation``, FMI 2 ``fmi2Discard`` with ``fmi2Terminated``) stops there
        and sets :attr:`terminated`.
        """
        f = self._f
        if self.fmu.fmi_version == 2:
            return self.finish_step(t, h, self._raw("fmi2DoStep")(f.component, t, h, 1))
        _event, term, early, last = self._call(f"fmi3DoStep at t = {t:.9g} s", f.doStep, t, h)
        return self.finish_step(t, h, 0, term, early, last)

    def finish_step(self, t: float, h: float, status: int, terminate: bool = False, early: bool = False,
                    last: float = 0.0) -> float:
        """The rest of :meth:`do_step` once the FMU's doStep from ``t`` over ``h`` returned
        ``status`` (FMI 3: and ``terminateSimulation``, ``earlyReturn``, ``lastSuccessfulTime``):
        a compiled loop that made the call hands the step back here. Returns the time reached."""
        end = t + h
        if self.fmu.fmi_version == 2:
            if status == 2 and _fmi2_status(self, "fmi2GetBooleanStatus", 3):      # fmi2Discard, fmi2Terminated
                self.terminated = True
                self.time = float(_fmi2_status(self, "fmi2GetRealStatus", 2, default=t))  # fmi2LastSuccessfulTime
                return self.time
            self._check(status, f"fmi2DoStep at t = {t:.9g} s")
            self.time = end
            return end
        if status > 1:
            label = ["ok", "warning", "discard", "error", "fatal"][status] if status < 5 else "illegal return code"
            raise FMUError(f"FMU {self.fmu.name!r}: fmi3DoStep at t = {t:.9g} s failed (fmi3DoStep failed with "
                           f"status {status} ({label}).){self._log_tail()}")
        for _ in range(100_000):
            if terminate:
                self.terminated = True
                self.time = float(last)
                return self.time
            if not early or last >= end:
                self.time = end
                return end
            cur, step = float(last), end - float(last)
            _event, terminate, early, last = self._call(f"fmi3DoStep at t = {cur:.9g} s", self._f.doStep, cur, step)
        raise FMUError(f"FMU {self.fmu.name!r}: doStep keeps returning early before t = {end:.9g} s")

    # -- fast paths for the master loop: raw FMI calls on preallocated buffers -----------
    def _raw(self, name: str) -> Any:
        return self._f._functions[name]

    def call_pointers(self) -> tuple:
        """Addresses (``ctypes.c_void_p``) of this FMU's set, get and doStep functions
        (:data:`FLOAT_CALLS`), for the compiled loops that call them without Python."""

        return tuple(cast(self._raw(n), c_void_p) for n in FLOAT_CALLS[self.fmu.fmi_version])

    def _check(self, status: int, what: str) -> None:
        if status > 1:
            raise FMUError(f"FMU {self.fmu.name!r}: {what} returned status {status}{self._log_tail()}")

    def getter(self, vrs: Sequence[int]) -> Callable[[], np.ndarray]:
        """A function that returns the values of ``vrs`` (one reused buffer; copy to keep)."""

        n = len(vrs)
        vr = (c_uint * n)(*vrs)
        buf = np.zeros(n)
        ptr = buf.ctypes.data_as(POINTER(c_double))
        comp = self._f.component
        if self.fmu.fmi_version == 2:
            fn = self._raw("fmi2GetReal")

            def get() -> np.ndarray:
                st = fn(comp, vr, n, ptr)
                if st > 1:
                    self._check(st, "fmi2GetReal")
                return buf
        else:
            fn = self._raw("fmi3GetFloat64")

            def get() -> np.ndarray:
                st = fn(comp, vr, n, ptr, n)
                if st > 1:
                    self._check(st, "fmi3GetFloat64")
                return buf
        return get

    def setter(self, vrs: Sequence[int]) -> Callable[[Sequence[float] | np.ndarray], None]:
        """A function ``set(values)`` for ``vrs``."""

        n = len(vrs)
        vr = (c_uint * n)(*vrs)
        buf = np.zeros(n)
        ptr = buf.ctypes.data_as(POINTER(c_double))
        comp = self._f.component
        name = FLOAT_CALLS[self.fmu.fmi_version][0]
        fn = self._raw(name)
        v2 = self.fmu.fmi_version == 2

        def set_(values: Sequence[float] | np.ndarray) -> None:
            buf[:] = values
            st = fn(comp, vr, n, ptr) if v2 else fn(comp, vr, n, ptr, n)
            if st > 1:
                self._check(st, name)
        return set_

    def stepper(self) -> Callable[[float, float], None]:
        """A function ``step(t, h)`` calling doStep directly."""
        comp = self._f.component
        if self.fmu.fmi_version == 2:
            fn = self._raw("fmi2DoStep")

            def step(t: float, h: float) -> None:
                st = fn(comp, t, h, 1)
                if st > 1:
                    self._check(st, f"fmi2DoStep at t = {t:.9g} s")
        else:

            from fmpy.fmi3 import fmi3Boolean, fmi3Float64

            fn = self._raw("fmi3DoStep")
            a, b, c, d = fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()
            ra, rb, rc, rd = byref(a), byref(b), byref(c), byref(d)

            def step(t: float, h: float) -> None:
                st = fn(comp, t, h, 1, ra, rb, rc, rd)
                if st > 1:
                    self._check(st, f"fmi3DoStep at t = {t:.9g} s")
                if b.value or c.value:          # terminateSimulation or earlyReturn: the slow, exact path
                    reached = self._finish_step(t, h, bool(b.value), float(d.value))
                    if self.terminated:
                        raise FMUError(f"FMU {self.fmu.name!r} requested termination at t = {reached:.9g} s")
        return step

    def _finish_step(self, t: float, h: float, terminated: bool, last: float) -> float:
        """After an FMI 3 doStep that returned early or asked to terminate (see :meth:`do_step`)."""
        if terminated:
            self.terminated = True
            self.time = last
            return last
        return self.do_step(last, t + h - last)

    # -- model exchange -----------------------------------------------------------------
    def set_time(self, t: float) -> None:
        self._call("setTime", self._f.setTime, t)

    def set_states(self, x: Sequence[float] | np.ndarray) -> None:

        x = np.ascontiguousarray(x, dtype=float)
        arr = (c_double * len(x))(*x)
        if self.fmu.fmi_version == 2:
            self._call("fmi2SetContinuousStates", self._f.setContinuousStates, arr, len(x))
        else:
            self._call("fmi3SetContinuousStates", self._f.setContinuousStates, arr, len(x))

    def derivatives(self, nx: int) -> np.ndarray:

        arr = (c_double * nx)()
        if self.fmu.fmi_version == 2:
            self._call("fmi2GetDerivatives", self._f.getDerivatives, arr, nx)
        else:
            self._call("fmi3GetContinuousStateDerivatives", self._f.getContinuousStateDerivatives, arr, nx)
        return np.ctypeslib.as_array(arr).astype(np.float64, copy=True)

    def states(self, nx: int) -> np.ndarray:

        arr = (c_double * nx)()
        self._call("getContinuousStates", self._f.getContinuousStates, arr, nx)
        return np.ctypeslib.as_array(arr).astype(np.float64, copy=True)

    def directional_derivative(self, unknowns: Sequence[int], knowns: Sequence[int],
                               seed: Sequence[float] | np.ndarray) -> np.ndarray:
        f = self._f
        if self.fmu.fmi_version == 2:
            return np.asarray(self._call("fmi2GetDirectionalDerivative", f.getDirectionalDerivative,
                                         list(unknowns), list(knowns), list(seed)))
        return np.asarray(self._call("fmi3GetDirectionalDerivative", f.getDirectionalDerivative,
                                     list(unknowns), list(knowns), list(seed)))


def _fmi2_status(inst: "Instance", fn: str, kind: int, default: Any = None) -> Any:
    """FMI 2 Co-Simulation status inquiry (``fmi2GetBooleanStatus`` / ``fmi2GetRealStatus``)."""

    val = c_int(0) if "Boolean" in fn else c_double(0.0)
    st = inst._raw(fn)(inst._f.component, kind, byref(val))
    if st > 1:
        return default
    return bool(val.value) if "Boolean" in fn else float(val.value)


def _from_fmi(typ: str, x: Any) -> Any:
    if typ in FLOAT_TYPES:
        return float(x)
    if typ == "Boolean":
        return bool(x)
    if typ == "String":
        return x.decode("utf-8", "replace") if isinstance(x, bytes) else ("" if x is None else str(x))
    if typ == "Binary":
        return bytes(x) if x is not None else b""
    return int(x)


def _to_fmi(typ: str, x: Any) -> Any:
    """A Python value as the FMI type ``typ`` (strings from a CSV or the command line too)."""
    if typ in FLOAT_TYPES:
        return float(x)
    if typ == "Boolean":
        if isinstance(x, str):
            low = x.strip().lower()
            if low not in ("true", "false", "1", "0"):
                raise ValueError("a Boolean is true, false, 1 or 0")
            return low in ("true", "1")
        return bool(x)
    if typ == "String":
        return str(x)
    if typ == "Binary":
        if isinstance(x, str):
            return bytes.fromhex(x)
        return bytes(x)
    if isinstance(x, str):
        x = x.strip()
        return int(x, 0) if x.lower().startswith(("0x", "-0x")) else int(x)
    if isinstance(x, float):
        if not x.is_integer():
            raise ValueError("not an integer")
        return int(x)
    return int(x)

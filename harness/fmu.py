"""Loading and driving FMUs (FMI 2.0 and 3.0, Co-Simulation and Model Exchange).

A thin layer over FMPy's low-level classes that the rest of the bench uses:
:class:`FMU` reads and extracts an archive once; :meth:`FMU.instantiate` gives an
:class:`Instance` that can be reset and reused for many runs. Variable names are checked
against the modelDescription (:class:`~harness.errors.BindingError` names the variable,
the FMU and the closest existing names); FMI errors become :class:`~harness.errors.FMUError`
carrying the FMU's own log messages.
"""
from __future__ import annotations

import difflib
import shutil
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np

from .errors import BindingError, FMUError


def _safe_extract(archive: Path, dest: Path) -> None:
    """Extract an FMU, refusing members that would land outside ``dest`` (zip-slip)."""
    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError) as exc:
        raise FMUError(f"{archive}: not a readable FMU archive ({exc})") from None
    with zf:
        for info in zf.infolist():
            name = info.filename
            parts = PurePosixPath(name.replace("\\", "/")).parts
            if name.startswith(("/", "\\")) or (parts and (":" in parts[0])) or ".." in parts:
                raise FMUError(f"{archive}: refusing archive member {name!r} (absolute path or '..')")
        zf.extractall(dest)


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


class FMU:
    """An FMU archive, read and extracted once.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.
    """

    def __init__(self, path):
        import fmpy
        from fmpy.model_description import ValidationError

        self.path = Path(path)
        if not self.path.is_file():
            raise FMUError(f"{self.path}: no such FMU file")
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
                                                  unit, v.description or "", start)
        self._tmp = tempfile.mkdtemp(prefix="bench-fmu-")
        _safe_extract(self.path, Path(self._tmp))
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

    def vrs(self, names) -> list[int]:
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
    def default_experiment(self):
        return self.model_description.defaultExperiment

    def supports(self, kind: str) -> bool:
        md = self.model_description
        return (md.coSimulation if kind == "CS" else md.modelExchange) is not None

    def instantiate(self, kind: str = "CS", name: str = "instance") -> "Instance":
        """Load the binary and create an instance (``kind``: ``"CS"`` or ``"ME"``)."""
        if kind not in ("CS", "ME"):
            raise ValueError(f"kind must be 'CS' or 'ME', not {kind!r}")
        if not self.supports(kind):
            raise FMUError(f"{self.path}: FMU has no {'Co-Simulation' if kind == 'CS' else 'Model Exchange'} interface")
        return Instance(self, kind, name)

    def close(self) -> None:
        """Remove the extracted files."""
        if self._tmp:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


class Instance:
    """One instantiated FMU, reusable across runs through :meth:`reset`."""

    def __init__(self, fmu: FMU, kind: str, name: str):
        from fmpy import fmi2, fmi3

        self.fmu = fmu
        self.kind = kind
        self.messages: list[str] = []
        md = fmu.model_description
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
                self._f.instantiate(logMessage=self._log3)
            else:
                raise FMUError(f"{fmu.path}: FMI version {fmu.fmi_version} is not supported")
        except FMUError:
            raise
        except Exception as exc:
            raise FMUError(f"{fmu.path}: cannot instantiate ({exc}){self._log_tail()}") from None
        self._initialized = False

    # -- logging ------------------------------------------------------------------------
    def _log2(self, env, name, status, category, message):
        self.messages.append(message.decode("utf-8", "replace") if message else "")

    def _log3(self, env, status, category, message):
        self.messages.append(message.decode("utf-8", "replace") if message else "")

    def _log_tail(self) -> str:
        return f": {' | '.join(self.messages[-3:])}" if self.messages else ""

    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except Exception as exc:
            raise FMUError(f"FMU {self.fmu.name!r}: {what} failed ({exc}){self._log_tail()}") from None

    # -- life cycle ---------------------------------------------------------------------
    def setup(self, start_time: float = 0.0, tolerance: float | None = None,
              values: dict[str, float] | None = None) -> None:
        """Initialise: set ``values`` (parameters, start values) and leave initialisation mode."""
        f = self._f
        values = values or {}
        names = list(values)
        for n in names:
            v = self.fmu.variable(n)
            if v.causality not in ("parameter", "input") and not (v.causality in ("output", "local")
                                                                     and v.variability == "continuous"):
                raise BindingError(f"FMU {self.fmu.name!r}: variable {n!r} ({v.causality}) cannot be set")
        vrs = self.fmu.vrs(names)
        vals = [float(values[n]) for n in names]
        if self.fmu.fmi_version == 2:
            self._call("fmi2SetupExperiment", f.setupExperiment, tolerance, start_time)
            if vrs:
                self._call("fmi2SetReal", f.setReal, vrs, vals)
            self._call("fmi2EnterInitializationMode", f.enterInitializationMode)
            self._call("fmi2ExitInitializationMode", f.exitInitializationMode)
        else:
            if vrs:
                self._call("fmi3SetFloat64", f.setFloat64, vrs, vals)
            self._call("fmi3EnterInitializationMode", f.enterInitializationMode, tolerance, start_time)
            self._call("fmi3ExitInitializationMode", f.exitInitializationMode)
        if self.kind == "ME":
            if self.fmu.fmi_version == 2:
                self._call("fmi2NewDiscreteStates", f.newDiscreteStates)
                self._call("fmi2EnterContinuousTimeMode", f.enterContinuousTimeMode)
            else:
                self._call("fmi3UpdateDiscreteStates", f.updateDiscreteStates)
                self._call("fmi3EnterContinuousTimeMode", f.enterContinuousTimeMode)
        self._initialized = True

    def reset(self) -> None:
        """Back to the instantiated state with the start values of the modelDescription."""
        self._call("reset", self._f.reset)
        self.messages.clear()
        self._initialized = False

    def free(self) -> None:
        try:
            self._f.terminate()
        except Exception:
            pass
        try:
            self._f.freeInstance()
        except Exception:
            pass

    # -- values -------------------------------------------------------------------------
    def get(self, vrs) -> np.ndarray:
        f = self._f
        if self.fmu.fmi_version == 2:
            return np.asarray(self._call("fmi2GetReal", f.getReal, list(vrs)))
        return np.asarray(self._call("fmi3GetFloat64", f.getFloat64, list(vrs)))

    def set(self, vrs, values) -> None:
        f = self._f
        values = [float(v) for v in values]
        if self.fmu.fmi_version == 2:
            self._call("fmi2SetReal", f.setReal, list(vrs), values)
        else:
            self._call("fmi3SetFloat64", f.setFloat64, list(vrs), values)

    def do_step(self, t: float, h: float) -> None:
        self._call(f"doStep at t = {t:.9g} s", self._f.doStep, t, h)

    # -- fast paths for the master loop: raw FMI calls on preallocated buffers -----------
    def _raw(self, name: str):
        return self._f._functions[name]

    def _check(self, status: int, what: str) -> None:
        if status > 1:
            raise FMUError(f"FMU {self.fmu.name!r}: {what} returned status {status}{self._log_tail()}")

    def getter(self, vrs):
        """A function that returns the values of ``vrs`` (one reused buffer; copy to keep)."""
        from ctypes import POINTER, c_double, c_uint

        n = len(vrs)
        vr = (c_uint * n)(*vrs)
        buf = np.zeros(n)
        ptr = buf.ctypes.data_as(POINTER(c_double))
        comp = self._f.component
        if self.fmu.fmi_version == 2:
            fn = self._raw("fmi2GetReal")

            def get():
                st = fn(comp, vr, n, ptr)
                if st > 1:
                    self._check(st, "fmi2GetReal")
                return buf
        else:
            fn = self._raw("fmi3GetFloat64")

            def get():
                st = fn(comp, vr, n, ptr, n)
                if st > 1:
                    self._check(st, "fmi3GetFloat64")
                return buf
        return get

    def setter(self, vrs):
        """A function ``set(values)`` for ``vrs``."""
        from ctypes import POINTER, c_double, c_uint

        n = len(vrs)
        vr = (c_uint * n)(*vrs)
        buf = np.zeros(n)
        ptr = buf.ctypes.data_as(POINTER(c_double))
        comp = self._f.component
        name = "fmi2SetReal" if self.fmu.fmi_version == 2 else "fmi3SetFloat64"
        fn = self._raw(name)
        v2 = self.fmu.fmi_version == 2

        def set_(values):
            buf[:] = values
            st = fn(comp, vr, n, ptr) if v2 else fn(comp, vr, n, ptr, n)
            if st > 1:
                self._check(st, name)
        return set_

    def stepper(self):
        """A function ``step(t, h)`` calling doStep directly."""
        comp = self._f.component
        if self.fmu.fmi_version == 2:
            fn = self._raw("fmi2DoStep")

            def step(t, h):
                st = fn(comp, t, h, 1)
                if st > 1:
                    self._check(st, f"fmi2DoStep at t = {t:.9g} s")
        else:
            from ctypes import byref
            from fmpy.fmi3 import fmi3Boolean, fmi3Float64

            fn = self._raw("fmi3DoStep")
            a, b, c, d = fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()
            ra, rb, rc, rd = byref(a), byref(b), byref(c), byref(d)

            def step(t, h):
                st = fn(comp, t, h, 1, ra, rb, rc, rd)
                if st > 1:
                    self._check(st, f"fmi3DoStep at t = {t:.9g} s")
        return step

    # -- model exchange -----------------------------------------------------------------
    def set_time(self, t: float) -> None:
        self._call("setTime", self._f.setTime, t)

    def set_states(self, x) -> None:
        from ctypes import c_double

        x = np.ascontiguousarray(x, dtype=float)
        arr = (c_double * len(x))(*x)
        if self.fmu.fmi_version == 2:
            self._call("fmi2SetContinuousStates", self._f.setContinuousStates, arr, len(x))
        else:
            self._call("fmi3SetContinuousStates", self._f.setContinuousStates, arr, len(x))

    def derivatives(self, nx: int) -> np.ndarray:
        from ctypes import c_double

        arr = (c_double * nx)()
        if self.fmu.fmi_version == 2:
            self._call("fmi2GetDerivatives", self._f.getDerivatives, arr, nx)
        else:
            self._call("fmi3GetContinuousStateDerivatives", self._f.getContinuousStateDerivatives, arr, nx)
        return np.frombuffer(arr, dtype=float).copy()

    def states(self, nx: int) -> np.ndarray:
        from ctypes import c_double

        arr = (c_double * nx)()
        self._call("getContinuousStates", self._f.getContinuousStates, arr, nx)
        return np.frombuffer(arr, dtype=float).copy()

    def directional_derivative(self, unknowns, knowns, seed) -> np.ndarray:
        f = self._f
        if self.fmu.fmi_version == 2:
            return np.asarray(self._call("fmi2GetDirectionalDerivative", f.getDirectionalDerivative,
                                         list(unknowns), list(knowns), list(seed)))
        return np.asarray(self._call("fmi3GetDirectionalDerivative", f.getDirectionalDerivative,
                                     list(unknowns), list(knowns), list(seed)))

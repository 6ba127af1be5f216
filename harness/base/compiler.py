"""The C compiler and the bench's C helpers (the closed loops in ``runtime/``), loaded without the
Modelica tool chain: a run needs them, a build needs more (:mod:`harness.toolchain.build`)."""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

from harness.base.errors import BuildError, CompilerNotFoundError

__all__ = ["RUNTIME", "Unit", "array_ptr", "find_compiler", "runtime_helper", "unit_of", "vr_array"]

#: the C runtime inside every FMU and the helpers' sources
RUNTIME = Path(__file__).resolve().parents[1] / "toolchain" / "runtime"


def find_compiler() -> str:
    """The C compiler: ``$CC`` or ``gcc`` or ``cc`` on the PATH."""
    candidates = [os.environ["CC"]] if os.environ.get("CC") else ["gcc", "cc"]
    for c in candidates:
        path = shutil.which(c)
        if path:
            return path
    raise CompilerNotFoundError(
        f"no C compiler found (looked for {', '.join(candidates)} on PATH); install gcc "
        "(e.g. 'apt-get install gcc') or set CC to the compiler's path")


_HELPERS: dict = {}


class Unit(ctypes.Structure):
    """One FMU instance as the C loops see it (``Unit`` of ``runtime/fmi_calls.h``): its component
    and FMI version and its own set, get and doStep functions."""

    _fields_ = [("comp", ctypes.c_void_p), ("fmi", ctypes.c_int), ("set", ctypes.c_void_p),
                ("get", ctypes.c_void_p), ("step", ctypes.c_void_p)]


def unit_of(inst: Any) -> Unit:
    """The :class:`Unit` of an FMU instance (:class:`harness.fmi.fmu.Instance`)."""
    return Unit(inst._f.component, inst.fmu.fmi_version, *inst.call_pointers())


def vr_array(vrs: Any) -> ctypes.Array:
    """Value references as a C array (never empty: a C loop is handed a pointer either way)."""
    return (ctypes.c_uint * max(1, len(vrs)))(*vrs)


def array_ptr(a: Any) -> ctypes.c_void_p:
    """A NumPy array's data as the ``void *`` a C loop writes into or reads from."""
    return a.ctypes.data_as(ctypes.c_void_p)


def runtime_helper(name: str) -> Any:
    """``harness/runtime/<name>`` (a C loop the master calls) as a loaded shared library.

    Compiled with the C compiler on first use and cached by content (the file and the runtime's
    headers) under
    ``$XDG_CACHE_HOME/manifold-bench`` (``~/.cache``), so every process after the first loads it.
    """

    if name in _HELPERS:
        return _HELPERS[name]
    src = RUNTIME / name
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in [src, *sorted(RUNTIME.glob("*.h"))])).hexdigest()[:16]
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "manifold-bench"
    cache.mkdir(parents=True, exist_ok=True)
    lib = cache / f"{src.stem}-{digest}.so"
    if not lib.exists():
        fd, tmp = tempfile.mkstemp(dir=cache, suffix=".so")
        os.close(fd)
        try:
            proc = subprocess.run([find_compiler(), "-O2", "-shared", "-fPIC", str(src), "-o", tmp, "-lm"],
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                raise BuildError(f"compiling {src} failed:\n{proc.stderr[-4000:]}")
            os.replace(tmp, lib)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    _HELPERS[name] = ctypes.CDLL(str(lib))
    return _HELPERS[name]

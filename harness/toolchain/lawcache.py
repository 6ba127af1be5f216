"""Python laws at C speed without asking: a scenario's law compiled once into a controller FMU.

A system declares its laws against the bench's math interface as
:class:`~harness.toolchain.ctlspec.ControllerFMU` records (``law(y, p, I, mt)``, the function its
Python controller calls with ``mt = math``). When a scenario runs its Python law (no
``controller_fmu``) on a Co-Simulation plant under the sample-and-hold master, the bench traces
that law on CasADi symbols into C (:mod:`harness.toolchain.trace`: every float operation as the
interpreter performs it), builds it as a controller FMU and runs the whole loop in C
(:mod:`harness.sim.compiled`). The results are bit-identical to the interpreted law's.

The FMU is built once and cached under ``$XDG_CACHE_HOME/manifold-bench/laws`` (``~/.cache``),
keyed by a hash of the law's sources (the bench's package and the folder of the module that
defines the law), the interpreter's ``sum`` semantics, CasADi's version and the FMI version; the
parameters are set per run, so one FMU serves every scenario of the law. A process that finds
the FMU in the cache neither imports CasADi nor compiles.

Before a compiled law is used for a scenario, it is held to the Python law at two samples (the
law's start values and a step later, so that the integrals are compared too): any difference in
any bit and the scenario keeps the interpreted loop. Every reason to keep the interpreted loop
(no traceable law, a law that does not trace, a master or interface the C loop does not run, a
difference) is logged once, at info level. ``law_mode = "interpreted"`` (a scenario key, or the
command line's ``--law-mode interpreted``) keeps the interpreted loop without trying (logged at
debug level only).
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib.metadata
import json
import logging
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness._version import __version__
from harness.toolchain.ctlspec import ControllerFMU, FMUController, parameters_for

log = logging.getLogger(__name__)

__all__ = ["LAW_MODES", "ASKED", "CompiledLaw", "cache_root", "law_key", "compiled_law", "agreement"]

#: the values of the scenario key ``law_mode``: compile the law where it can (the default), or not
LAW_MODES = ("auto", "interpreted")

#: the reason when the scenario asks for the interpreted law (not news: logged at debug level only)
ASKED = 'law_mode = "interpreted"'

_HARNESS = Path(__file__).resolve().parents[1]
_KEYS: dict[tuple, str] = {}

#: the keys a parent computed, handed to its sandbox children (:func:`keys_for_children`): a child
#: runs the parent's sources, and hashing them again cost each worker 30 ms of its start
KEYS_ENV = "MANIFOLD_BENCH_LAW_KEYS"


def keys_for_children() -> str:
    """The law keys computed in this process, as :data:`KEYS_ENV` carries them to a child."""
    return json.dumps([[list(ident), key] for ident, key in _KEYS.items()])


def _inherited() -> None:
    try:
        for ident, key in json.loads(os.environ.get(KEYS_ENV) or "[]"):
            _KEYS[tuple(ident)] = key
    except (ValueError, TypeError):       # not ours, or garbled: the keys are computed here
        pass


_inherited()


@dataclass(frozen=True)
class CompiledLaw:
    """A scenario's law as a built controller FMU."""

    spec: ControllerFMU      #: the law the system declares
    path: Path               #: the controller FMU in the cache
    key: str                 #: the hash it is cached under


def cache_root() -> Path:
    """``$MANIFOLD_BENCH_LAW_CACHE``, else ``$XDG_CACHE_HOME/manifold-bench/laws`` (``~/.cache``
    without it). A boxed sandbox child is given its parent's (it may read it, not write)."""
    if os.environ.get("MANIFOLD_BENCH_LAW_CACHE"):
        return Path(os.environ["MANIFOLD_BENCH_LAW_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "manifold-bench" / "laws"


#: folders a law's sources are not looked for in (a system folder that holds a virtual environment or
#: a build tree would otherwise be read whole at every start)
_SKIP = {"__pycache__", "site-packages", "node_modules", "build", "dist"}


def _sources(folder: Path) -> list[Path]:
    """The ``.py``, ``.c`` and ``.h`` files below ``folder``, hidden and :data:`_SKIP` folders left out."""
    out = []
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and d not in _SKIP)
        out += [Path(root) / f for f in files if f.endswith((".py", ".c", ".h"))]
    return sorted(out)


def law_key(spec: ControllerFMU, fmi_version: int) -> str:
    """The hash a law's FMU is cached under (see the module's docstring for what it covers)."""
    module = sys.modules.get(getattr(spec.law, "__module__", ""))
    home = Path(getattr(module, "__file__", "") or _HARNESS).resolve().parent
    ident = (spec.name, fmi_version, str(home))
    if ident not in _KEYS:
        h = hashlib.sha256()
        try:
            casadi = importlib.metadata.version("casadi")
        except importlib.metadata.PackageNotFoundError:
            casadi = "?"
        h.update(repr((__version__, spec.name, fmi_version, sys.version_info[:2], casadi)).encode())
        for folder in dict.fromkeys((_HARNESS, home)):
            for p in _sources(folder):
                h.update(str(p.relative_to(folder)).encode() + b"\0" + p.read_bytes() + b"\0")
        _KEYS[ident] = h.hexdigest()[:20]
    return _KEYS[ident]


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """One builder of a cache entry at a time (processes, xdist and Dask workers on one disk)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _why_not(scenario) -> str:
    """Why the scenario's law keeps the interpreted loop before any law is looked at, or ``""``."""
    if getattr(scenario, "law_mode", "auto") == "interpreted":
        return ASKED
    if scenario.interface != "CS":
        return "a Model Exchange plant: the compiled loop steps Co-Simulation plants"
    if scenario.master != "sample-and-hold":
        return f"master {scenario.master!r}: the compiled loop is sample-and-hold's"
    return ""


def compiled_law(scenario) -> tuple[CompiledLaw | None, str]:
    """The scenario's law as a controller FMU (built into the cache on first use), or ``(None,
    why)`` when it keeps the interpreted loop. A scenario that names a ``controller_fmu`` has one
    already: ``(None, "")``."""
    if scenario.controller_fmu:
        return None, ""
    why = _why_not(scenario)
    if why:
        return None, why
    sys_ = scenario.system_of()
    fits = [c for c in sys_.controller_fmus if c.implements(scenario)]
    if not fits:
        return None, (f"system {sys_.name!r} declares no law of the math interface (ControllerFMU) that implements "
                      f"this scenario's {type(scenario.make_controller()).__name__}")
    spec = fits[0]
    mine, declared = type(scenario.make_controller()), type(spec.python(parameters_for(spec, scenario)))
    if mine is not declared:                 # e.g. a subclass that adds to the law
        return None, (f"the scenario's law {mine.__qualname__} is not {declared.__qualname__}, the Python law of "
                      f"{spec.name}")
    key = law_key(spec, scenario.fmi_version)
    entry = cache_root() / key
    path = entry / f"fmi{scenario.fmi_version}" / f"{spec.name}.fmu"
    if not path.exists():
        try:
            with _locked(entry.with_suffix(".lock")):
                if not path.exists():
                    from harness.toolchain.ctlfmu import build_controller

                    build_controller(spec, entry, (scenario.fmi_version,))
                    log.info("compiled the law %s of system %r into %s", spec.name, sys_.name, path)
        except OSError as exc:              # a cache this process may not write (a boxed sandbox child)
            return None, f"law {spec.name} could not be compiled into {entry} ({exc.strerror or exc})"
        except Exception as exc:            # a law that does not trace (a branch on a symbol, numpy ...)
            first = (str(exc).strip().splitlines() or [""])[0]
            return None, f"law {spec.name} cannot be traced into C ({type(exc).__name__}: {first})"
    return CompiledLaw(spec, path, key), ""


def _probe(spec: ControllerFMU, scenario) -> tuple[np.ndarray, np.ndarray]:
    """Two measurement samples: the law's start values, and a step later with every value moved."""
    y0 = np.array([s.start for s in spec.inputs], dtype=float)
    y1 = y0 + 1e-3 * (1.0 + np.arange(len(y0))) * np.where(np.arange(len(y0)) % 2, -1.0, 1.0)
    return y0, y1


def agreement(law: CompiledLaw, scenario, ctl: FMUController) -> str:
    """``""`` when the compiled law ``ctl`` gives the Python law's inputs and signals to the bit at
    two samples (:func:`_probe`), else what differs. ``ctl`` is reset afterwards by its next run."""
    py = scenario.make_controller()
    y0, y1 = _probe(law.spec, scenario)
    h, t0 = float(scenario.step), 0.0
    ctl.parameters = parameters_for(law.spec, scenario)
    ctl.reset()
    py.reset()
    got, want = [], []
    for k, y in enumerate((y0, y1)):
        t = t0 + k * h
        if k:
            py.observe(t, y, h)
            ctl.observe(t, y, h)
        want.append(np.r_[np.asarray(py(t, y), dtype=float), py.signals()])
        got.append(np.r_[ctl(t, y), ctl.signals()])
    for k, (a, b) in enumerate(zip(want, got)):
        if a.shape != b.shape or not np.array_equal(a, b, equal_nan=True):
            d = np.max(np.abs(a - b)) if a.shape == b.shape else float("nan")
            return (f"the compiled law {law.spec.name} differs from the Python law at sample {k} "
                    f"(max |difference| {d:.3g})")
    return ""

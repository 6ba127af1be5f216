"""A child process that hosts FMU instances, so that a crashing or hanging FMU costs one
run, not the study.

``Sandbox.call(fn, args, timeout)`` sends a picklable call to the child and waits; when the
child dies (segfault, abort) or does not answer in time it is killed, the call is reported
as failed with the reason, and a fresh child is started for the next call. The child keeps
its FMU instances between calls (they are reset per run).

The child is a plain ``python -m harness.studies.sandbox`` subprocess talking length-prefixed
pickles over its stdin and stdout, so a sandbox can be started from daemonic processes too
(Dask workers run as daemons and may not use ``multiprocessing``).

With a :class:`Box` (``verify --isolate``, a study's ``[execution] isolate = true``) the
child is also boxed in for untrusted FMUs, before it imports anything but the standard
library:

* resource limits: address space, CPU time per call, file size, open files, no core files;
* no network: its own network namespace (only a loopback that is down), through
  ``unshare(CLONE_NEWNET)``, or a user namespace plus a network namespace where the
  process lacks the capability; where the kernel allows neither, Landlock's TCP rules
  (Linux 6.7+) block TCP bind and connect, and the sandbox says so;
* writes only below a private temporary working directory (its ``TMPDIR``, ``HOME`` and
  current directory), through Landlock (Linux 5.13+); it may read what the user can read;
* signals and abstract Unix sockets scoped to the box (Landlock ABI 6, Linux 6.12+), so
  that it cannot kill the process that started it;
* an environment of named variables only (locale, ``PATH``, thread counts, pydantic's plugin
  switch, the bench's own): credentials and tokens the user has in the environment never reach it.

What the box does not promise: secrecy of files the user can read, limits on the memory
bandwidth or threads it uses, or protection where the kernel lacks Landlock (the child
then runs with the limits and namespaces it could get, and :attr:`Sandbox.box_report`
says which parts are missing).
"""
from __future__ import annotations

import functools
import math
import os
import pickle
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import asdict, dataclass, fields
from pathlib import Path

_HEADER = struct.Struct("<Q")

#: environment variables a boxed child keeps (names, or prefixes ending in ``*``)
KEEP_ENV = ("PATH", "LANG", "LANGUAGE", "LC_*", "TZ", "TERM", "PYTHONPATH", "PYTHONHASHSEED", "PYTHONDONTWRITEBYTECODE",
            "VIRTUAL_ENV", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
            "MANIFOLD_BENCH_*", "BENCH_SYSTEM_PATHS", "PYDANTIC_DISABLE_PLUGINS")

_WARNED = False          #: the incomplete-box warning was printed (once per process)

_UNITS = {"": 1, "K": 1024, "M": 1024 ** 2, "G": 1024 ** 3, "T": 1024 ** 4}


__all__ = ["KEEP_ENV", "Box", "clean_env", "Outcome", "Sandbox", "box_info"]


@dataclass(frozen=True)
class Box:
    """Limits and confinement of a sandbox child that runs untrusted FMUs.

    Sizes in bytes, times in seconds; ``cpu_s`` is the CPU time of one call (one run).
    """

    address_space: int = 8 * 1024 ** 3     #: RLIMIT_AS
    cpu_s: float = 600.0                    #: RLIMIT_CPU, set afresh before each call
    file_size: int = 1024 ** 3              #: RLIMIT_FSIZE (largest file it may write)
    open_files: int = 256                   #: RLIMIT_NOFILE
    network: bool = False                   #: allow the network (default: none)

    @classmethod
    def parse(cls, items) -> "Box":
        """A box from ``NAME=VALUE`` strings or a mapping (sizes may end in K, M, G, T)."""
        names = tuple(f.name for f in fields(cls))
        kw: dict = {}
        pairs = items.items() if isinstance(items, dict) else (_split(x) for x in items or ())
        for name, value in pairs:
            if name not in names:
                import difflib

                close = difflib.get_close_matches(name, names, n=1)
                raise ValueError(f"unknown box limit {name!r}" + (f"; did you mean {close[0]!r}?" if close else
                                                                 f"; known: {', '.join(names)}"))
            kw[name] = _value(name, value)
        return cls(**kw)


def _split(item: str) -> tuple[str, str]:
    if "=" not in item:
        raise ValueError(f"box limit {item!r} is not NAME=VALUE")
    k, v = item.split("=", 1)
    return k.strip(), v.strip()


def _value(name: str, value):
    if name == "network":
        if isinstance(value, bool):
            return value
        if str(value).lower() in ("true", "yes", "1", "false", "no", "0"):
            return str(value).lower() in ("true", "yes", "1")
        raise ValueError(f"box limit network must be true or false, not {value!r}")
    text = str(value).strip().upper().removesuffix("B")
    unit = text[-1] if text and text[-1] in _UNITS else ""
    try:
        num = float(text[:-1] if unit else text) * _UNITS[unit]
    except ValueError:
        raise ValueError(f"box limit {name} must be a number (sizes may end in K, M, G, T), not {value!r}") from None
    if not (num > 0 and math.isfinite(num)):
        raise ValueError(f"box limit {name} must be a finite positive number, not {value!r}")
    return float(num) if name == "cpu_s" else int(num)


@functools.lru_cache(maxsize=1)
def _pydantic_plugins() -> bool:
    """Whether a pydantic plugin is installed (the ``pydantic`` entry points)."""
    from importlib.metadata import entry_points

    return bool(entry_points(group="pydantic"))


def _inherited_env() -> dict[str, str]:
    """What a child takes from this process instead of finding it again (about 60 ms of its start,
    in every study): the law keys this process hashed, the systems it found and checked
    (:data:`harness.spec.registry.CHECKED_ENV`), and, where no pydantic plugin is installed, that
    none is (pydantic looks for plugins among every installed package's entry points otherwise)."""
    out: dict[str, str] = {}
    lawcache = sys.modules.get("harness.toolchain.lawcache")
    if lawcache is not None:                          # the law keys this process has hashed already
        out[lawcache.KEYS_ENV] = lawcache.keys_for_children()
    registry = sys.modules.get("harness.spec.registry")
    if registry is not None and (checked := registry.checked_for_children()):
        out[registry.CHECKED_ENV] = checked
    if "PYDANTIC_DISABLE_PLUGINS" not in os.environ and not _pydantic_plugins():
        out["PYDANTIC_DISABLE_PLUGINS"] = "__all__"
    return out


def clean_env(env: dict, tmp: str) -> dict:
    """The environment of a boxed child: only :data:`KEEP_ENV`, with a private home."""
    def keep(k: str) -> bool:
        return any(k == p or (p.endswith("*") and k.startswith(p[:-1])) for p in KEEP_ENV)

    out = {k: v for k, v in env.items() if keep(k)}
    out.update(HOME=tmp, TMPDIR=tmp)
    return out


@dataclass(frozen=True)
class Outcome:
    ok: bool
    value: object = None
    reason: str = ""


def _write(f, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    f.write(_HEADER.pack(len(data)) + data)
    f.flush()


def _read_exact(f, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = f.read(n - len(buf))
        if not chunk:
            raise EOFError
        buf += chunk
    return buf


def _read(f):
    (n,) = _HEADER.unpack(_read_exact(f, _HEADER.size))
    return pickle.loads(_read_exact(f, n))


def _signal_name(code: int | None) -> str:
    if code is None:
        return "unknown"
    if code < 0:
        try:
            return f"killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


class Sandbox:
    """One worker process; restarted after a crash or a timeout.

    Parameters
    ----------
    fmu_dir : Path
        Folder of the FMUs the child's runner loads.
    box : Box, optional
        Box the child in (limits, no network, confined writes, clean environment).
    """

    def __init__(self, fmu_dir, box: Box | None = None):
        self.fmu_dir = os.path.abspath(fmu_dir)         # the boxed child runs in its own folder
        self.box = box
        self.proc: subprocess.Popen | None = None
        self.tmp = None
        self.restarts = 0
        self.box_report: dict | None = None

    def _start(self):
        import json

        self.tmp = tempfile.mkdtemp(prefix="bench-sandbox-")
        cmd = [sys.executable, "-m", "harness.studies.sandbox", self.fmu_dir]
        if self.box is None:
            env, cwd = dict(os.environ, TMPDIR=self.tmp), None
        else:
            env, cwd = clean_env(os.environ, self.tmp), self.tmp
        env.update(_inherited_env())
        if self.box is not None:
            # the child must find the harness package from its private working directory
            root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
            env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
            from harness.toolchain.lawcache import cache_root

            env["MANIFOLD_BENCH_LAW_CACHE"] = str(cache_root())   # the compiled laws, to read
            cmd.append(json.dumps(dict(asdict(self.box), tmp=self.tmp)))
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, cwd=cwd,
                                     start_new_session=True)
        if self.box is not None:
            ready, _, _ = select.select([self.proc.stdout], [], [], 60)
            try:
                if not ready:
                    raise EOFError
                kind, report = _read(self.proc.stdout)
            except (EOFError, OSError, pickle.UnpicklingError, ValueError):
                self._kill()
                raise RuntimeError("the boxed sandbox process did not start") from None
            global _WARNED
            if report.get("missing") and not _WARNED:
                _WARNED = True
                sys.stderr.write(f"warning: sandbox box incomplete on this machine: {'; '.join(report['missing'])}\n")
            self.box_report = report

    def _kill(self):
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.kill()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                pass
            for f in (self.proc.stdin, self.proc.stdout):
                try:
                    f.close()
                except OSError:
                    pass
            shutil.rmtree(self.tmp, ignore_errors=True)     # a killed child cannot clean up itself
        self.proc = None

    def _died(self) -> Outcome:
        proc = self.proc
        assert proc is not None
        code = proc.wait(5) if proc.poll() is None else proc.returncode
        self._kill()
        if self.box is not None and code == -signal.SIGXCPU:
            return Outcome(False, reason=f"worker process died (killed by signal SIGXCPU: the box's CPU time limit "
                                         f"of {self.box.cpu_s:g} s per run was exceeded)")
        return Outcome(False, reason=f"worker process died ({_signal_name(code)})")

    def call(self, fn, args: tuple, timeout: float) -> Outcome:
        """Run ``fn(runner, *args)`` in the child; never raises for the child's failures."""
        if self.proc is None or self.proc.poll() is not None:
            if self.proc is not None:
                self.restarts += 1
                self._kill()
            try:
                self._start()
            except (OSError, RuntimeError) as exc:
                self.proc = None
                if self.tmp:
                    shutil.rmtree(self.tmp, ignore_errors=True)
                return Outcome(False, reason=f"could not start the worker process: {exc}")
        proc = self.proc
        assert proc is not None and proc.stdin is not None and proc.stdout is not None
        try:
            _write(proc.stdin, (fn, args))
        except (BrokenPipeError, OSError):
            return self._died()
        deadline = time.monotonic() + timeout
        out = proc.stdout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                self._kill()
                return Outcome(False, reason=f"timeout: no result after {timeout:g} s (worker killed)")
            ready, _, _ = select.select([out], [], [], min(left, 0.5))
            if ready:
                try:
                    kind, value = _read(out)
                except (EOFError, OSError, pickle.UnpicklingError):
                    return self._died()
                return Outcome(True, value) if kind == "ok" else Outcome(False, reason=value)
            if proc.poll() is not None:
                return self._died()

    def close(self):
        if self.proc is not None and self.proc.poll() is None:
            try:
                _write(self.proc.stdin, None)
                self.proc.wait(5)
            except (BrokenPipeError, OSError, subprocess.TimeoutExpired):
                pass
        self._kill()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def _main(fmu_dir: str, box_json: str | None = None) -> None:
    """The child: protocol on the original stdout, anything else printed goes to stderr."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # the parent handles Ctrl-C
    box = None
    if box_json is not None:
        import json

        from harness.studies import confine  # standard library only: still one thread here

        box = json.loads(box_json)
        report = confine.apply(box)
    proto_out = os.fdopen(os.dup(1), "wb")
    if box is not None:
        _write(proto_out, ("ready", report))
    os.dup2(2, 1)                                     # stray prints from FMUs or libraries
    sys.stdout = sys.stderr
    proto_in = sys.stdin.buffer
    tempfile.tempdir = os.environ.get("TMPDIR") or None
    from harness.spec import registry as systems
    from harness.studies.runner import Runner

    systems.preload()          # systems the parent loaded by path, before any task is unpickled

    runner = Runner(Path(fmu_dir))
    try:
        while True:
            try:
                msg = _read(proto_in)
            except EOFError:
                break
            if msg is None:
                break
            fn, args = msg
            if box is not None:
                confine.cpu_budget(box["cpu_s"])
            try:
                _write(proto_out, ("ok", fn(runner, *args)))
            except Exception as exc:
                _write(proto_out, ("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}"))
    finally:
        runner.close()
    # Asked to stop, every answer written and the FMU instances freed: the interpreter's teardown
    # (0.1 s of module finalisation that frees nothing the OS does not) is what the parent's close
    # would wait for, at the end of every study. The logs and streams are flushed (the C library's
    # too: an FMU's printf into the redirected stdout), then the exit.
    import ctypes
    import logging

    logging.shutdown()
    for f in (proto_out, sys.stderr):
        f.flush()
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):          # no C library to ask (not a POSIX build)
        pass
    os._exit(0)


def box_info(runner) -> dict:
    """What a call inside the child sees: environment, working directory, limits, network
    interfaces (for tests and for ``--isolate`` users who want to know)."""
    import resource

    names = ("RLIMIT_AS", "RLIMIT_CPU", "RLIMIT_FSIZE", "RLIMIT_NOFILE", "RLIMIT_CORE")
    try:                                             # /proc/self/net is per network namespace
        lines = open("/proc/self/net/dev").read().splitlines()[2:]
        ifaces = sorted(ln.split(":")[0].strip() for ln in lines)
    except OSError:
        ifaces = []
    return {"env": dict(os.environ), "cwd": os.getcwd(), "tmpdir": tempfile.gettempdir(), "pid": os.getpid(),
            "limits": {n: resource.getrlimit(getattr(resource, n)) for n in names}, "interfaces": ifaces,
            "netns": os.readlink("/proc/self/ns/net")}


if __name__ == "__main__":
    _main(*sys.argv[1:3])

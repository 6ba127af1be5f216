"""A child process that hosts FMU instances, so that a crashing or hanging FMU costs one
run, not the study.

``Sandbox.call(fn, args, timeout)`` sends a picklable call to the child and waits; when the
child dies (segfault, abort) or does not answer in time it is killed, the call is reported
as failed with the reason, and a fresh child is started for the next call. The child keeps
its FMU instances between calls (they are reset per run).

The child is a plain ``python -m harness.sandbox`` subprocess talking length-prefixed
pickles over its stdin and stdout, so a sandbox can be started from daemonic processes too
(Dask workers run as daemons and may not use ``multiprocessing``).
"""
from __future__ import annotations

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
from dataclasses import dataclass

_HEADER = struct.Struct("<Q")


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
    """One worker process; restarted after a crash or a timeout."""

    def __init__(self, fmu_dir):
        self.fmu_dir = str(fmu_dir)
        self.proc: subprocess.Popen | None = None
        self.tmp = None
        self.restarts = 0

    def _start(self):
        self.tmp = tempfile.mkdtemp(prefix="bench-sandbox-")
        env = dict(os.environ, TMPDIR=self.tmp)
        self.proc = subprocess.Popen([sys.executable, "-m", "harness.sandbox", self.fmu_dir], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env, start_new_session=True)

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
        code = self.proc.wait(5) if self.proc.poll() is None else self.proc.returncode
        self._kill()
        return Outcome(False, reason=f"worker process died ({_signal_name(code)})")

    def call(self, fn, args: tuple, timeout: float) -> Outcome:
        """Run ``fn(runner, *args)`` in the child; never raises for the child's failures."""
        if self.proc is None or self.proc.poll() is not None:
            if self.proc is not None:
                self.restarts += 1
                self._kill()
            self._start()
        try:
            _write(self.proc.stdin, (fn, args))
        except (BrokenPipeError, OSError):
            return self._died()
        deadline = time.monotonic() + timeout
        out = self.proc.stdout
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
            if self.proc.poll() is not None:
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


def _main(fmu_dir: str) -> None:
    """The child: protocol on the original stdout, anything else printed goes to stderr."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # the parent handles Ctrl-C
    proto_out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)                                     # stray prints from FMUs or libraries
    sys.stdout = sys.stderr
    proto_in = sys.stdin.buffer
    tempfile.tempdir = os.environ.get("TMPDIR") or None
    from . import system as systems
    from .study import Runner

    systems.preload()          # systems the parent loaded by path, before any task is unpickled

    runner = Runner(fmu_dir)
    try:
        while True:
            try:
                msg = _read(proto_in)
            except EOFError:
                break
            if msg is None:
                break
            fn, args = msg
            try:
                _write(proto_out, ("ok", fn(runner, *args)))
            except Exception as exc:
                _write(proto_out, ("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}"))
    finally:
        runner.close()


if __name__ == "__main__":
    _main(sys.argv[1])

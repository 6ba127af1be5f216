"""A child process that hosts FMU instances, so that a crashing or hanging FMU costs one
run, not the study.

``Sandbox.call(task, timeout)`` sends a picklable task to the child and waits; when the
child dies (segfault, abort) or does not answer in time it is killed, the task is reported
as failed with the reason, and a fresh child is started for the next task. The child keeps
its FMU instances between tasks (they are reset per run).
"""
from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
import traceback
from dataclasses import dataclass


@dataclass(frozen=True)
class Outcome:
    ok: bool
    value: object = None
    reason: str = ""


def _child(conn, fmu_dir: str, tmp: str):
    # the parent handles Ctrl-C; a worker must not die of it mid-run
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import tempfile

    os.environ["TMPDIR"] = tmp          # extracted FMUs land where the parent can clean up
    tempfile.tempdir = tmp
    from .study import Runner

    runner = Runner(fmu_dir)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            break
        if msg is None:
            break
        fn, args = msg
        try:
            conn.send(("ok", fn(runner, *args)))
        except Exception as exc:
            conn.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}"))
    runner.close()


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

    def __init__(self, fmu_dir, start_method: str = "spawn"):
        self.fmu_dir = str(fmu_dir)
        self.ctx = mp.get_context(start_method)
        self.proc = None
        self.conn = None
        self.restarts = 0

    def _start(self):
        import tempfile

        parent, child = self.ctx.Pipe()
        self.tmp = tempfile.mkdtemp(prefix="bench-sandbox-")
        self.proc = self.ctx.Process(target=_child, args=(child, self.fmu_dir, self.tmp), daemon=True)
        self.proc.start()
        child.close()
        self.conn = parent

    def _kill(self):
        import shutil

        if self.proc is not None:
            if self.proc.is_alive():
                self.proc.kill()
            self.proc.join(5)
            self.conn.close()
            shutil.rmtree(self.tmp, ignore_errors=True)     # a killed child cannot clean up itself
        self.proc = None

    def call(self, fn, args: tuple, timeout: float) -> Outcome:
        """Run ``fn(runner, *args)`` in the child; never raises for the child's failures."""
        if self.proc is None or not self.proc.is_alive():
            if self.proc is not None:
                self.restarts += 1
            self._start()
        try:
            self.conn.send((fn, args))
        except (BrokenPipeError, OSError):
            self._kill()
            self._start()
            self.restarts += 1
            self.conn.send((fn, args))
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                self._kill()
                return Outcome(False, reason=f"timeout: no result after {timeout:g} s (worker killed)")
            if self.conn.poll(min(left, 0.5)):
                try:
                    kind, value = self.conn.recv()
                except (EOFError, OSError):
                    self.proc.join(5)
                    code = self.proc.exitcode
                    self._kill()
                    return Outcome(False, reason=f"worker process died ({_signal_name(code)})")
                return Outcome(True, value) if kind == "ok" else Outcome(False, reason=value)
            if not self.proc.is_alive():
                code = self.proc.exitcode
                self._kill()
                return Outcome(False, reason=f"worker process died ({_signal_name(code)})")

    def close(self):
        if self.proc is not None and self.proc.is_alive():
            try:
                self.conn.send(None)
                self.proc.join(5)
            except (BrokenPipeError, OSError):
                pass
        self._kill()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def worker_pid() -> int:
    return os.getpid()

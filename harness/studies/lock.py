"""One study folder, one running study: a lock file with the holder's pid.

Two processes started on the same study folder would both run the missing samples and
race on the results store. The second one is refused instead, with a message naming the
holder (pid, host, start time). The lock is a kernel ``flock`` on ``study.lock`` in the
study folder, so it dies with its process: a holder killed with ``kill -9`` leaves a lock
file with its pid in it but no lock, and the next run takes it over and says so.

``flock`` is per host. On a network filesystem, Linux's NFS client maps it onto NFS byte
range locks, which hold between hosts; other shared filesystems may not honour it.
"""
from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from pathlib import Path

from harness.base.atomic import storage_error
from harness.base.errors import StudyLockedError

__all__ = ["StudyLock"]


class StudyLock:
    """Held while a study runs; ``took_over`` names a stale holder that was replaced.

    Parameters
    ----------
    folder : Path
        The study folder; the lock file is ``folder/study.lock``.
    """

    def __init__(self, folder):
        self.path = Path(folder) / "study.lock"
        self.fd: int | None = None
        self.took_over: dict | None = None

    def _read(self, fd: int) -> dict | None:
        os.lseek(fd, 0, os.SEEK_SET)
        raw = os.read(fd, 4096)
        if not raw.strip():
            return None
        try:
            return json.loads(raw)
        except ValueError:
            return {"pid": "?", "raw": raw[:100].decode("utf-8", "replace")}

    def acquire(self) -> "StudyLock":
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise storage_error(self.path, exc, "create the study lock") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = self._read(fd) or {}
            os.close(fd)
            since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(holder["started"])) \
                if isinstance(holder.get("started"), (int, float)) else "?"
            raise StudyLockedError(
                f"{self.path.parent}: this study is already running (pid {holder.get('pid', '?')} on "
                f"{holder.get('host', '?')}, since {since}; lock {self.path}); wait for it to finish or stop it, "
                f"then run the same command again to resume") from None
        old = self._read(fd)
        if old is not None:
            self.took_over = old                  # written by a holder that died without releasing
        me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time()}
        try:
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, json.dumps(me).encode())
        except OSError as exc:
            os.close(fd)
            raise storage_error(self.path, exc) from None
        self.fd = fd
        return self

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            os.ftruncate(self.fd, 0)              # an empty lock file: released cleanly
        except OSError:
            pass
        fcntl.flock(self.fd, fcntl.LOCK_UN)
        os.close(self.fd)
        self.fd = None

    def __enter__(self) -> "StudyLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()

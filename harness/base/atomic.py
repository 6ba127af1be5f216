"""Writing reports so that a reader never sees half of one.

:func:`atomic_folder` builds a report in a staging folder beside its destination and
swaps it into place in one step: Linux's ``renameat2(RENAME_EXCHANGE)`` exchanges the two
folders atomically, so a process killed at any point leaves either the previous report
or the new one, complete. (Where the call is missing, two renames are used and the
window between them is a few microseconds long.) :func:`atomic_files` does the same file
by file, for a folder that holds more than the report: each file is written in a staging
folder beside it, then :func:`os.replace`-d into place.

Both protect against a killed process, not against power loss (nothing is fsync'ed).
Staging folders left by a killed writer are removed by the next writer of the same
destination.
"""
from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import shutil
import stat
import tempfile
from pathlib import Path

from harness.base.errors import StorageError

__all__ = ["atomic_folder", "atomic_files", "storage_error", "replace_file"]

_RENAME_EXCHANGE = 2
_STAGE = ".{name}.staging-{pid}-"


def storage_error(path, exc: OSError, what: str = "write") -> StorageError:
    """One clear error naming the path and the cause (disk full, read-only, permission...)."""
    cause = os.strerror(exc.errno) if exc.errno else str(exc)
    hint = " (free some space and run the same command again: finished work is kept)" \
        if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG) else ""
    return StorageError(exc.errno or 0, f"cannot {what} {path}: {cause}{hint}", str(path))


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically; False where the kernel or libc cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd = -100
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _clean_stale(final: Path) -> None:
    prefix = _STAGE.format(name=final.name, pid="")[:-1]
    for p in final.parent.glob(prefix + "*"):
        try:
            pid = int(p.name[len(prefix):].split("-")[0])
        except ValueError:
            continue
        if not _alive(pid):
            shutil.rmtree(p, ignore_errors=True)


@contextlib.contextmanager
def atomic_folder(final):
    """Yield a staging folder; on success it replaces ``final`` in one step.

    On an exception inside the block the staging folder is removed and ``final`` is left
    as it was. :class:`~harness.base.errors.StorageError` names the path when the disk is full
    or the folder cannot be written.
    """
    final = Path(final)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        _clean_stale(final)
        stage = Path(tempfile.mkdtemp(prefix=_STAGE.format(name=final.name, pid=os.getpid()), dir=final.parent))
    except OSError as exc:
        raise storage_error(final.parent, exc, "create a report in") from None
    try:
        yield stage
    except OSError as exc:
        shutil.rmtree(stage, ignore_errors=True)
        raise storage_error(final, exc) from None
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    try:
        if final.exists() and _exchange(stage, final):
            shutil.rmtree(stage, ignore_errors=True)          # now holds the previous report
        elif final.exists():
            old = stage.with_name(stage.name + "-old")
            os.rename(final, old)
            os.rename(stage, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(stage, final)
    except OSError as exc:
        shutil.rmtree(stage, ignore_errors=True)
        raise storage_error(final, exc, "replace") from None


@contextlib.contextmanager
def atomic_files(folder, last: str = "index.html"):
    """Yield a staging folder inside ``folder``; on success each file written there
    replaces its namesake in ``folder`` (``last`` last), each in one step.

    For folders that hold more than the report (a study's results store): every file is
    whole at every moment, though a killed writer may leave some files new and some old.
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        _clean_stale(folder / "report")
        stage = Path(tempfile.mkdtemp(prefix=_STAGE.format(name="report", pid=os.getpid()), dir=folder))
    except OSError as exc:
        raise storage_error(folder, exc, "create a report in") from None
    try:
        yield stage
        names = sorted((p.relative_to(stage) for p in stage.rglob("*") if p.is_file()),
                       key=lambda p: (str(p) == last, str(p)))
        for rel in names:
            (folder / rel).parent.mkdir(parents=True, exist_ok=True)
            os.replace(stage / rel, folder / rel)
    except OSError as exc:
        raise storage_error(folder, exc) from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def replace_file(out, what: str = "write"):
    """Yield a temporary path beside ``out``; on success it is renamed onto ``out`` (one step,
    in ``out``'s own folder). ``out`` must be absent or a regular file: a device, a folder, a
    link or anything else the bench did not write is refused (:class:`~harness.base.errors.StorageError`)
    and left as it is. Missing parent folders are created."""

    out = Path(out)
    try:
        st = os.lstat(out)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise storage_error(out, exc, what) from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "a link" if stat.S_ISLNK(st.st_mode) else \
            "not a regular file"
        raise StorageError(errno.EEXIST, f"cannot {what} {out}: it is {kind}; the bench replaces only regular files",
                           str(out))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.")
        os.close(fd)
    except OSError as exc:
        raise storage_error(out, exc, what) from None
    try:
        yield Path(tmp)
        os.replace(tmp, out)
    except OSError as exc:
        raise storage_error(out, exc, what) from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)

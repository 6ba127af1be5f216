"""Confinement of a sandbox child (:class:`harness.studies.sandbox.Box`), from the inside.

Called by the child first thing, while it is still one thread (a user namespace can only
be entered by a single-threaded process) and before it imports anything that is not in
the standard library. Linux only; every part that the kernel refuses is reported in
``missing`` instead of failing the child, and the parent prints that once.

Landlock is used through its system calls (``landlock_create_ruleset`` = 444,
``landlock_add_rule`` = 445, ``landlock_restrict_self`` = 446 on every architecture that
uses the generic system-call table, x86-64 included).
"""
from __future__ import annotations

import ctypes
import os
import resource

__all__ = ["apply", "cpu_budget", "landlock_abi"]

_libc = ctypes.CDLL(None, use_errno=True)

_CLONE_NEWUSER = 0x10000000
_CLONE_NEWNET = 0x40000000
_PR_SET_NO_NEW_PRIVS = 38
_SYS_CREATE, _SYS_ADD_RULE, _SYS_RESTRICT = 444, 445, 446
_RULE_PATH_BENEATH = 1

# filesystem rights (include/uapi/linux/landlock.h)
_FS_WRITE_FILE, _FS_REMOVE_DIR, _FS_REMOVE_FILE = 1 << 1, 1 << 4, 1 << 5
_FS_MAKE = sum(1 << b for b in range(6, 13))          # MAKE_CHAR ... MAKE_SYM
_FS_REFER, _FS_TRUNCATE = 1 << 13, 1 << 14
_NET_BIND_TCP, _NET_CONNECT_TCP = 1 << 0, 1 << 1
_SCOPE_ABSTRACT_UNIX, _SCOPE_SIGNAL = 1 << 0, 1 << 1


class _RulesetAttr(ctypes.Structure):
    _fields_ = [("handled_access_fs", ctypes.c_uint64), ("handled_access_net", ctypes.c_uint64),
                ("scoped", ctypes.c_uint64)]


class _PathBeneath(ctypes.Structure):
    _pack_ = 1
    _fields_ = [("allowed_access", ctypes.c_uint64), ("parent_fd", ctypes.c_int32)]


def _err() -> str:
    return os.strerror(ctypes.get_errno())


def landlock_abi() -> int:
    """The kernel's Landlock ABI version (0: none)."""
    r = _libc.syscall(_SYS_CREATE, None, ctypes.c_size_t(0), ctypes.c_uint32(1))
    return max(0, int(r))


def _limits(box: dict, applied: list[str], missing: list[str]) -> None:
    for name, res, value in (("address space", resource.RLIMIT_AS, box["address_space"]),
                             ("file size", resource.RLIMIT_FSIZE, box["file_size"]),
                             ("open files", resource.RLIMIT_NOFILE, box["open_files"]),
                             ("core files", resource.RLIMIT_CORE, 0)):
        try:
            hard = resource.getrlimit(res)[1]
            value = int(value) if hard == resource.RLIM_INFINITY else min(int(value), hard)
            resource.setrlimit(res, (value, value))
            applied.append(f"{name} {value}")
        except (ValueError, OSError) as exc:
            missing.append(f"{name} limit ({exc})")


def _write(path: str, text: str) -> None:
    with open(path, "w") as f:
        f.write(text)


def _no_network(applied: list[str], missing: list[str]) -> bool:
    """Own network namespace: directly with CAP_SYS_ADMIN, else inside a new user namespace
    that maps the caller's own uid and gid (so files keep their owner)."""
    if _libc.unshare(_CLONE_NEWNET) == 0:
        applied.append("network namespace")
        return True
    first = _err()
    uid, gid = os.getuid(), os.getgid()
    if _libc.unshare(_CLONE_NEWUSER | _CLONE_NEWNET) == 0:
        try:
            _write("/proc/self/setgroups", "deny")
            _write("/proc/self/uid_map", f"{uid} {uid} 1")
            _write("/proc/self/gid_map", f"{gid} {gid} 1")
        except OSError as exc:
            missing.append(f"uid map of the user namespace ({exc})")
        applied.append("user and network namespace")
        return True
    missing.append(f"network namespace (unshare: {first}; in a user namespace: {_err()})")
    return False


def _landlock(tmp: str, block_tcp: bool, applied: list[str], missing: list[str]) -> None:
    abi = landlock_abi()
    if abi < 1:
        missing.append(f"Landlock (not in this kernel: {_err()}): writes outside the private folder are not stopped")
        if block_tcp:
            missing.append("TCP is not blocked either")
        return
    fs = _FS_WRITE_FILE | _FS_REMOVE_DIR | _FS_REMOVE_FILE | _FS_MAKE
    fs |= _FS_REFER if abi >= 2 else 0
    fs |= _FS_TRUNCATE if abi >= 3 else 0
    attr = _RulesetAttr(fs, 0, 0)
    size, tcp = 8, False
    if abi >= 4 and block_tcp:
        attr.handled_access_net = _NET_BIND_TCP | _NET_CONNECT_TCP
        size, tcp = 16, True
    elif block_tcp:
        missing.append(f"TCP blocking (Landlock ABI {abi} < 4)")
    if abi >= 6:
        attr.scoped = _SCOPE_ABSTRACT_UNIX | _SCOPE_SIGNAL
        size = 24
    fd = _libc.syscall(_SYS_CREATE, ctypes.byref(attr), ctypes.c_size_t(size), ctypes.c_uint32(0))
    if fd < 0:
        missing.append(f"Landlock ruleset ({_err()})")
        return
    try:
        for path, rights in ((tmp, fs), ("/dev/null", _FS_WRITE_FILE | (_FS_TRUNCATE if abi >= 3 else 0))):
            pfd = os.open(path, os.O_PATH | os.O_CLOEXEC)
            try:
                rule = _PathBeneath(rights, pfd)
                if _libc.syscall(_SYS_ADD_RULE, fd, _RULE_PATH_BENEATH, ctypes.byref(rule), ctypes.c_uint32(0)) != 0:
                    missing.append(f"Landlock rule for {path} ({_err()})")
            finally:
                os.close(pfd)
        if _libc.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0 or _libc.syscall(_SYS_RESTRICT, fd, ctypes.c_uint32(0)):
            missing.append(f"Landlock restriction ({_err()})")
            return
    finally:
        os.close(fd)
    applied.append(f"Landlock ABI {abi}: writes only below {tmp}" + (", TCP blocked" if tcp else "")
                   + (", signals and abstract sockets scoped" if abi >= 6 else ""))


def apply(box: dict) -> dict:
    """Confine this process as ``box`` says; returns what was applied and what is missing."""
    applied: list[str] = []
    missing: list[str] = []
    _limits(box, applied, missing)
    netns = True if box.get("network") else _no_network(applied, missing)
    _landlock(box["tmp"], block_tcp=not netns, applied=applied, missing=missing)
    return {"applied": applied, "missing": missing}


def cpu_budget(seconds: float) -> None:
    """Allow ``seconds`` more CPU time from now (SIGXCPU after that): set before each call."""
    used = resource.getrusage(resource.RUSAGE_SELF)
    now = used.ru_utime + used.ru_stime
    hard = resource.getrlimit(resource.RLIMIT_CPU)[1]
    soft = int(now + seconds) + 1
    if hard != resource.RLIM_INFINITY:
        soft = min(soft, hard)
    resource.setrlimit(resource.RLIMIT_CPU, (soft, hard))

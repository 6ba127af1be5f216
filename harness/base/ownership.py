"""What the bench may replace: folders it wrote, and names that are one path component.

Every folder the bench replaces or deletes (a study's report folder, a Monte-Carlo study's
folder with its store, a region search, a replay) carries a marker file the bench wrote,
``.manifold-bench``, with the folder's kind (``verify``, ``mc``, ``region``, ``replay``) and
name. A folder that exists and holds anything else is refused with one line naming it, and
so is a folder of another kind (a ``verify`` never replaces a Monte-Carlo study's store). A
report folder written before the marker existed is recognised by its own files (a
``summary.json`` naming the folder's study, a ``results.sqlite`` store).

Names that become folder or file names (``verify --study``, a study's ``name``) must be one
path component of :data:`NAME_CHARS`: letters, digits and ``. _ = + -``, not starting with
``.`` or ``-``, at most 128 characters; anything else is refused naming the key.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from harness.base.errors import BenchError

__all__ = ["MARKER", "NAME_CHARS", "FolderError", "check_name", "check_folder", "write_marker", "marker_of"]

MARKER = ".manifold-bench"
#: the characters a name used as a path may have (one path component; no leading dot or dash)
NAME_CHARS = "A-Za-z0-9._=+-"
_NAME = re.compile(r"[A-Za-z0-9_=+][A-Za-z0-9._=+-]{0,127}")
#: files the bench itself puts into a folder before its marker exists (the study lock)
_OWN = {MARKER, "study.lock"}


class FolderError(BenchError, FileExistsError):
    """A folder the bench would replace or delete is not one it wrote (or is of another kind)."""


def check_name(name: object, key: str) -> str:
    """``name`` when it is one path component of :data:`NAME_CHARS`, else :class:`FolderError`
    (a ValueError-like refusal naming ``key``)."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise FolderError(f"{key} = {name!r}: names a folder, so it must be one path component of letters, digits "
                          f"and . _ = + - (not starting with . or -, at most 128 characters)")
    return name


def marker_of(folder: Path) -> dict | None:
    """The marker of ``folder`` (kind, name), or None when it has none (or an unreadable one)."""
    try:
        data = json.loads((Path(folder) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("kind"), str) else None


def _legacy_kind(folder: Path) -> str | None:
    """The kind of a report folder an older bench wrote without a marker, or None."""
    summary = folder / "summary.json"
    try:
        data = json.loads(summary.read_text(encoding="utf-8")) if summary.is_file() else None
    except (OSError, ValueError):
        data = None
    if (folder / "results.sqlite").is_file():
        with open(folder / "results.sqlite", "rb") as f:
            if f.read(16) == b"SQLite format 3\x00":
                return "mc"
    if (folder / "region.json").is_file():
        return "region"
    if isinstance(data, dict) and data.get("study") == folder.name and (folder / "index.html").is_file():
        return "verify"
    return None


def check_folder(folder: Path, kind: str, also: tuple[str, ...] = ()) -> None:
    """Refuse (:class:`FolderError`) to write ``folder`` as a folder of ``kind`` unless it is
    absent, empty (but for the bench's own lock), or the bench's of that kind (or of ``also``)."""
    folder = Path(folder)
    if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        raise FolderError(f"{folder}: exists and is not a folder the bench wrote; choose another name or remove it")
    if not folder.exists():
        return
    try:
        entries = {p.name for p in folder.iterdir()}
    except OSError as exc:
        raise FolderError(f"{folder}: cannot be read ({exc.strerror}); choose another name") from None
    if entries <= _OWN and MARKER not in entries:
        return
    mark = marker_of(folder)
    have = mark["kind"] if mark else _legacy_kind(folder)
    if have is None:
        raise FolderError(f"{folder}: exists and was not written by the bench (no {MARKER} marker): the bench "
                          "replaces only its own folders; choose another --study or --reports, or move it away")
    if have != kind and have not in also:
        raise FolderError(f"{folder}: is the bench's {have!r} folder, not a {kind!r} one: writing it would replace "
                          f"what the {have} wrote (a Monte-Carlo store, say); choose another name")


def write_marker(folder: Path, kind: str, name: str) -> None:
    """Mark ``folder`` as the bench's, of ``kind`` and ``name``."""
    (Path(folder) / MARKER).write_text(json.dumps({"kind": kind, "name": name, "by": "manifold-bench"}) + "\n",
                                       encoding="utf-8")

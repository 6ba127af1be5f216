"""Report exporters: the one table :data:`EXPORTERS`, format name -> :class:`Exporter`.

Every report writer (a verification study's, a Monte-Carlo study's, a region search's) and
``mc --export`` write their files through this table: tables (a pandas DataFrame) as
``csv``, ``parquet`` or ``npz``, documents (a JSON-able dict) as ``json``, JUnit suites as
``junit``, rendered pages as ``html``. A new format is a function here and its row.
"""
from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness.report.junit import write_junit

if TYPE_CHECKING:
    import pandas as pd

# The formats' libraries (pandas, numpy, pyarrow) are imported when a file is written, not
# here: the command line lists this table's names and must start without them.

__all__ = ["Exporter", "EXPORTERS", "TABLE_FORMATS", "write"]


@dataclass(frozen=True)
class Exporter:
    """One output format.

    Attributes
    ----------
    name : str
        The format's name (``--export NAME`` for a table format).
    suffix : str
        The file suffix it writes.
    kind : str
        What it writes: ``"table"`` (a DataFrame), ``"document"`` (a JSON-able dict),
        ``"junit"`` (``(name, suites)``), ``"page"`` (HTML text).
    write : callable
        ``write(payload, path)``.
    """

    name: str
    suffix: str
    kind: str
    write: Callable[[Any, Path], None]


def _csv(df: pd.DataFrame, path: Path) -> None:
    from harness.base.csvout import write_csv

    write_csv(df, path, index=False)          # text cells neutralised against formula injection


def _parquet(df: pd.DataFrame, path: Path) -> None:
    df.to_parquet(path, index=False)


def _npz(df: pd.DataFrame, path: Path) -> None:
    """One array per column, so that ``np.load`` needs no pickle: numbers as they are, a column
    of numbers and missing values as floats (missing: NaN), any other as unicode text."""
    import numpy as np
    import pandas as pd

    arrays = {}
    for col in df.columns:
        v = df[col]
        if v.dtype.kind in "biuf":
            arrays[str(col)] = v.to_numpy()
            continue
        num = pd.to_numeric(v, errors="coerce")
        if bool((num.notna() | v.isna()).all()):          # numbers and missing values only
            arrays[str(col)] = num.to_numpy(dtype=float)
        else:
            arrays[str(col)] = np.array(v.astype(str).tolist(), dtype=str)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def _json(doc: dict, path: Path) -> None:
    path.write_text(json.dumps(doc, indent=2, default=str))


def _junit(payload: tuple[str, list], path: Path) -> None:
    name, suites = payload
    write_junit(path, name, suites)


def _html(page: str, path: Path) -> None:
    path.write_text(page, encoding="utf-8")


#: every output format, by name
EXPORTERS: dict[str, Exporter] = {e.name: e for e in (
    Exporter("csv", ".csv", "table", _csv),
    Exporter("parquet", ".parquet", "table", _parquet),
    Exporter("npz", ".npz", "table", _npz),
    Exporter("json", ".json", "document", _json),
    Exporter("junit", ".xml", "junit", _junit),
    Exporter("html", ".html", "page", _html),
)}

#: the formats a table can be exported in (``mc --export`` choices)
TABLE_FORMATS = tuple(n for n, e in EXPORTERS.items() if e.kind == "table")


def write(fmt: str, payload: Any, path: str | Path) -> Path:
    """Write ``payload`` at ``path`` in format ``fmt``; ``ValueError`` naming the known formats otherwise."""
    if fmt not in EXPORTERS:
        raise ValueError(f"unknown export format {fmt!r}; known: {', '.join(EXPORTERS)}")
    EXPORTERS[fmt].write(payload, Path(path))
    return Path(path)

"""Every CSV the bench writes, through one function that neutralises spreadsheet formulas.

A text cell (or column name) beginning with ``=``, ``+``, ``-``, ``@``, a tab or a carriage
return is read as a formula by spreadsheet programs (OWASP, "CSV Injection"): a scenario name
or an FMU variable name chosen by someone else could run one on the reader's machine. Such
cells are written with a leading apostrophe, which the spreadsheet shows as text; numbers are
never touched (a negative number stays a number). The bench reads its own files back with
:func:`read_csv`, which removes that apostrophe again.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd  # only for annotations: pandas loads where a table is made (0.5 s)


__all__ = ["TRIGGERS", "neutralise", "write_csv", "read_csv"]

#: the first characters that make a spreadsheet read a cell as a formula
TRIGGERS = ("=", "+", "-", "@", "\t", "\r")


def neutralise(v: Any) -> Any:
    """``v`` with a leading apostrophe when it is text beginning with one of :data:`TRIGGERS`."""
    return "'" + v if isinstance(v, str) and v.startswith(TRIGGERS) else v


def _restore(v: Any) -> Any:
    return v[1:] if isinstance(v, str) and v.startswith("'") and v[1:].startswith(TRIGGERS) else v


def write_csv(df: pd.DataFrame, path: str | Path, **kw: Any) -> None:
    """``df.to_csv(path, **kw)`` with text cells and column names neutralised (:func:`neutralise`)."""
    import pandas as pd

    out = df.rename(columns={c: neutralise(c) for c in df.columns if isinstance(c, str)})
    text = [c for c in out.columns if not pd.api.types.is_numeric_dtype(out[c])]     # object or str dtype
    if text:
        out = out.assign(**{c: out[c].map(neutralise) for c in text})
    out.to_csv(path, **kw)


def read_csv(path: str | Path, **kw: Any) -> pd.DataFrame:
    """A CSV the bench wrote, with the neutralising apostrophes removed."""
    import pandas as pd

    df = pd.read_csv(path, **kw)
    df = df.rename(columns={c: _restore(c) for c in df.columns})
    for c in df.columns:
        if not pd.api.types.is_numeric_dtype(df[c]):
            df[c] = df[c].map(_restore)
    return df

"""The result store of a Monte-Carlo study: ``results.sqlite`` (samples and results tables,
the stored spec in ``meta``), written by one process in batches, read by reports and resumes."""
from __future__ import annotations

import errno
import json
import sqlite3
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness.base.atomic import atomic_files, storage_error
from harness.base.errors import ScenarioError, StudyError
from harness.checks import check_names
from harness.report import exporters

if TYPE_CHECKING:
    import pandas as pd  # only for annotations: pandas loads where a table is made (0.5 s)

__all__ = ["checks_of", "ResultStore", "BatchWriter", "export"]


def checks_of(spec: Any) -> tuple[str, ...]:
    """Names of the checks a run of this study gets (its system's, in report order)."""
    return check_names(spec.base)


# --------------------------------------------------------------------------------------
# the store: one SQLite file per study, a row per finished run
# --------------------------------------------------------------------------------------
def _store_error(path: Path, exc: Exception, what: str) -> Exception:
    """A failed write of the results store as one error naming the file and the cause."""

    if isinstance(exc, OSError):
        return storage_error(path, exc, what)
    name = getattr(exc, "sqlite_errorname", "")
    code = {"SQLITE_FULL": errno.ENOSPC, "SQLITE_READONLY": errno.EROFS, "SQLITE_CANTOPEN": errno.EACCES}.get(
        name, errno.EIO)
    return storage_error(path, OSError(code, str(exc)), what)


#: how a value is stored and read back: SQLite's declared type, and the Python type it reads as
_KINDS = {"bool": "INTEGER", "int": "INTEGER", "real": "REAL", "text": "TEXT", "json": "TEXT", "null": ""}


def _kind(v: object) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, int):
        return "int"
    if isinstance(v, float):
        return "real"
    return "text" if isinstance(v, str) else "json"


def _quote(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


class ResultStore:
    """Results of finished runs; a study started again skips them.

    Two tables, ``samples`` and ``results``, with a column per field of the rows (``run_id``
    the key; ``m1.metric``, ``q0_1``, ...): ``sqlite3`` and ``pandas.read_sql`` can query a
    study while it runs (WAL mode). Columns are added as new fields appear; the ``columns``
    table records each one's kind (bool, int, real, text) so that :meth:`samples` and
    :meth:`results` give back the types the rows had. A store of the older layout (a JSON row
    per run) is converted when opened.

    Every write is a transaction (:meth:`add_many` writes a batch of runs in one), so the
    file stays consistent when a write fails
    (full disk, read-only folder): :class:`~harness.base.errors.StorageError` names the file,
    and the runs already stored are kept for the next start.
    """

    TABLES = ("samples", "results")

    def __init__(self, path: Path, check: bool = False):
        """``check``: run SQLite's ``quick_check`` on an existing store first (a study that
        resumes does); a damaged store is refused with one line and left as it is."""
        self.path = Path(path)
        existed = self.path.is_file() and self.path.stat().st_size > 0
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.db = sqlite3.connect(str(self.path), timeout=60, isolation_level=None, check_same_thread=False)
            if check and existed:
                self._quick_check()
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=FULL")
            tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if "columns" not in tables:       # a new store, or one of the older layout: set up, in one transaction
                self._create()
            self.kinds: dict[str, dict[str, str]] = {t: {} for t in self.TABLES}
            self._load_kinds()
        except sqlite3.DatabaseError as exc:
            if existed and not isinstance(exc, sqlite3.OperationalError):
                raise StudyError(f"{self.path}: is not a readable results store ({exc}); it is left as it is: move "
                                 "it aside and run the same command again") from None
            raise _store_error(self.path, exc, "open the results store") from None
        except (sqlite3.Error, OSError) as exc:
            raise _store_error(self.path, exc, "open the results store") from None

    def _create(self) -> None:
        """The tables of a new store; a store of the older layout converted (whole, or not at all)."""
        self.db.execute("BEGIN IMMEDIATE")
        try:
            legacy = self._legacy_rows()
            self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
            self.db.execute("CREATE TABLE IF NOT EXISTS samples (run_id INTEGER PRIMARY KEY)")
            self.db.execute("CREATE TABLE IF NOT EXISTS results (run_id INTEGER PRIMARY KEY, passed INTEGER)")
            self.db.execute("CREATE TABLE IF NOT EXISTS columns (tbl TEXT, name TEXT, kind TEXT, "
                            "PRIMARY KEY (tbl, name))")
            self.db.execute("INSERT OR IGNORE INTO columns VALUES ('samples', 'run_id', 'int'), "
                            "('results', 'run_id', 'int'), ('results', 'passed', 'bool')")
            self.kinds = {t: {} for t in self.TABLES}
            self._load_kinds()
            if legacy is not None:
                self._insert("samples", "IGNORE", [smp for smp, _ in legacy if smp is not None])
                self._insert("results", "REPLACE", [res for _, res in legacy if res is not None])
            self.db.execute("COMMIT")
        except BaseException:
            if self.db.in_transaction:
                self.db.execute("ROLLBACK")
            raise

    def _load_kinds(self) -> None:
        self.kinds = {t: {} for t in self.TABLES}
        for tbl, name, kind in self.db.execute("SELECT tbl, name, kind FROM columns ORDER BY rowid"):
            self.kinds[tbl][name] = kind

    def _legacy_rows(self) -> list[tuple] | None:
        """The (sample, result) pairs of a store with the older layout (a JSON ``row`` column),
        its two tables dropped; None for any other store."""
        cols = [r[1] for r in self.db.execute("PRAGMA table_info(results)")]
        if "row" not in cols:
            return None
        smp = {r[0]: json.loads(r[1]) for r in self.db.execute("SELECT run_id, row FROM samples")}
        pairs = [(smp.pop(i, None), json.loads(row)) for i, row in self.db.execute("SELECT run_id, row FROM results")]
        pairs += [(s, None) for s in smp.values()]
        self.db.execute("DROP TABLE samples")
        self.db.execute("DROP TABLE results")
        return pairs

    def _write(self, sql: str, args: tuple) -> None:
        try:
            self.db.execute(sql, args)
        except (sqlite3.Error, OSError) as exc:
            raise _store_error(self.path, exc, "write to") from None

    def check_meta(self, key: str, value: str) -> None:
        cur = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        if cur is None:
            self._write("INSERT INTO meta VALUES (?, ?)", (key, value))
        elif cur[0] != value:
            what = {"thresholds": "thresholds (--threshold or the scenario's [thresholds]): its stored verdicts were "
                                  "judged by others, and a resume would mix the two"}.get(key, key)
            raise ScenarioError(f"{self.path}: holds a study with different {what}; use another --reports "
                                f"folder, or move {self.path} aside to start over")

    def done(self) -> set[int]:
        return {r[0] for r in self.db.execute("SELECT run_id FROM results")}

    def _columns(self, tbl: str, rows: list[dict]) -> list[str]:
        """The columns ``rows`` fill (added to the table where new), in the table's order."""
        kinds = self.kinds[tbl]
        for row in rows:
            for k, v in row.items():
                kind = _kind(v)
                if k not in kinds:
                    self.db.execute(f"ALTER TABLE {tbl} ADD COLUMN {_quote(k)} {_KINDS[kind]}")
                    self.db.execute("INSERT INTO columns VALUES (?, ?, ?)", (tbl, k, kind))
                    kinds[k] = kind
                elif kinds[k] == "null" and kind != "null":      # first value after NULLs: its kind
                    self.db.execute("UPDATE columns SET kind = ? WHERE tbl = ? AND name = ?", (kind, tbl, k))
                    kinds[k] = kind
        return [k for k in kinds if any(k in row for row in rows)]

    def _insert(self, tbl: str, verb: str, rows: list[dict]) -> None:
        if not rows:
            return
        cols = self._columns(tbl, rows)
        enc = [(lambda v: json.dumps(v) if v is not None else None) if self.kinds[tbl][c] == "json" else
               (lambda v: v) for c in cols]
        sql = (f"INSERT OR {verb} INTO {tbl} ({', '.join(map(_quote, cols))}) "
               f"VALUES ({', '.join('?' * len(cols))})")
        self.db.executemany(sql, [tuple(e(row.get(c)) for e, c in zip(enc, cols)) for row in rows])

    def add_many(self, pairs: list[tuple]) -> None:
        """``(sample or None, result or None)`` pairs in one transaction: all of them or none."""
        try:
            self.db.execute("BEGIN")
            try:
                self._insert("samples", "IGNORE", [smp for smp, _ in pairs if smp is not None])
                self._insert("results", "REPLACE", [{**res, "passed": bool(res.get("passed"))}
                                                    for _, res in pairs if res is not None])
                self.db.execute("COMMIT")
            except BaseException:
                if self.db.in_transaction:        # a failed COMMIT (full disk) may have rolled back already
                    try:
                        self.db.execute("ROLLBACK")
                    except sqlite3.Error:
                        pass
                self._load_kinds()                # the columns added in the transaction are gone with it
                raise
        except (sqlite3.Error, OSError) as exc:
            raise _store_error(self.path, exc, "write to") from None

    def _quick_check(self) -> None:
        try:
            verdict = "; ".join(str(r[0]) for r in self.db.execute("PRAGMA quick_check"))
        except sqlite3.DatabaseError as exc:
            verdict = str(exc)
        if verdict != "ok":
            self.db.close()
            raise StudyError(f"{self.path}: the results store is damaged (SQLite quick_check: {verdict[:200]}); it is "
                             "left as it is: move it aside (or restore it) and run the same command again")

    def integrity(self) -> str:
        """SQLite's own ``PRAGMA integrity_check`` (``"ok"`` when the file is sound)."""
        return "; ".join(r[0] for r in self.db.execute("PRAGMA integrity_check"))

    def _frame(self, tbl: str) -> pd.DataFrame:

        import pandas as pd
        df = pd.read_sql_query(f"SELECT * FROM {tbl} ORDER BY run_id", self.db)
        kinds = dict(self.db.execute("SELECT name, kind FROM columns WHERE tbl = ?", (tbl,)).fetchall())
        for c in df.columns:
            kind = kinds.get(c)
            if kind == "bool":
                df[c] = df[c].map({1: True, 0: False}).astype("boolean" if df[c].isna().any() else bool)
            elif kind == "json":
                df[c] = df[c].map(lambda v: json.loads(v) if isinstance(v, str) else v)
        return df

    def samples(self) -> pd.DataFrame:
        """The samples table (a DataFrame, a row per run)."""
        return self._frame("samples")

    def results(self) -> pd.DataFrame:
        """The results table (a DataFrame, a row per finished run)."""
        return self._frame("results")

    def _has_outcome(self) -> bool:
        return any(r[1] == "outcome" for r in self.db.execute("PRAGMA table_info(results)"))

    def counts(self) -> tuple[int, int]:
        """(runs stored, runs that fail); a store written before runs had three outcomes counts
        every run that did not pass as failed."""
        if self._has_outcome():
            n, f = self.db.execute("SELECT COUNT(*), COALESCE(SUM(COALESCE(outcome, "
                                   "CASE WHEN passed THEN 'pass' ELSE 'fail' END) = 'fail'), 0) FROM results"
                                   ).fetchone()
            return int(n), int(f)
        n, p = self.db.execute("SELECT COUNT(*), COALESCE(SUM(passed), 0) FROM results").fetchone()
        return int(n), int(n - p)

    def n_inconclusive(self) -> int:
        """Runs stored whose outcome is inconclusive (no check failed, one could not decide)."""
        if not self._has_outcome():
            return 0
        return int(self.db.execute("SELECT COUNT(*) FROM results WHERE outcome = 'inconclusive'").fetchone()[0])

    def close(self) -> None:
        self.db.close()


def export(folder: Path, fmt: str = "parquet") -> list[Path]:
    """Write a study's samples and results tables (its ``results.sqlite``) as ``samples.<fmt>``
    and ``results.<fmt>`` in ``folder``, ``fmt`` a table format of
    :data:`harness.report.exporters.EXPORTERS`; returns the two paths."""
    if fmt not in exporters.TABLE_FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; known: {', '.join(exporters.TABLE_FORMATS)}")
    suffix = exporters.EXPORTERS[fmt].suffix
    store = ResultStore(Path(folder) / "results.sqlite")
    try:
        tables = {"samples": store.samples(), "results": store.results()}
    finally:
        store.close()
    with atomic_files(Path(folder)) as stage:
        for name, df in tables.items():
            exporters.write(fmt, df, stage / f"{name}{suffix}")
    return [Path(folder) / f"{name}{suffix}" for name in tables]


class BatchWriter:
    """Results reach the store in batches: one transaction per ``max_rows`` runs or per
    ``max_age_s`` seconds, whichever comes first (a transaction with ``synchronous=FULL``
    costs a disk flush, which is most of a short run's cost when paid per run). A study
    stopped between two writes loses at most that batch, which the next start runs again."""

    def __init__(self, store: "ResultStore", max_rows: int = 256, max_age_s: float = 0.25):
        self.store, self.max_rows, self.max_age_s = store, max_rows, max_age_s
        self.rows: list[tuple] = []
        self.t = time.monotonic()

    def add(self, smp: dict | None, res: dict) -> None:
        self.rows.append((smp, res))
        if len(self.rows) >= self.max_rows or time.monotonic() - self.t >= self.max_age_s:
            self.flush()

    def flush(self) -> None:
        if self.rows:
            rows, self.rows = self.rows, []
            self.store.add_many(rows)
        self.t = time.monotonic()

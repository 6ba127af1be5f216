"""Monte-Carlo robustness studies around a system's reference state (Theorem 1).

The system's sampler draws each run's initial state (and perturbations) from the study's
neighbourhood (``r``, ``delta``) and perturbation sizes; the bench runs every sample in a worker process
(:mod:`harness.sandbox`: a crash or hang costs one run), checks it, and writes each
result to an SQLite file as it arrives. Running the same command again skips the runs
already finished. Execution is a local pool of sandboxes (default: one per core) or a Dask
cluster (``scheduler="tcp://host:port"``).
"""
from __future__ import annotations

import typing
from typing import TextIO

import numpy as np
import pandas as pd

if typing.TYPE_CHECKING:
    from .checks import CheckResult
    from .cosim import RunResult
    from .sandbox import Sandbox
    from .study import Runner
    from .system import System

import json
import logging
import math
import os
import queue as _queue
import sqlite3
import threading
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Annotated, Any, Callable

from pydantic import BaseModel, Field

from .errors import ScenarioError, StudyError
from .progress import Progress
from .sandbox import Box
from .scenario import ScenarioBase, load_scenario, parse_scenario
from .schema import (
    FORBID,
    Fraction,
    NonNeg,
    NonNegInt,
    PosInt,
    PosInterval,
    Positive,
    validate,
)

log = logging.getLogger(__name__)

__all__ = ["checks_of", "MonteCarloSpec", "StudyFile", "export", "draw_step", "ray_boundary", "load_study", "sample",
           "scenario_of",
           "run_sample", "batchable", "run_ids", "run_chunk", "ResultStore", "BatchWriter",
           "NO_WORKER_TIMEOUT_S", "StudyOutcome", "run_study", "replay"]


def checks_of(spec: "MonteCarloSpec") -> tuple[str, ...]:
    """Names of the checks a run of this study gets (its system's, in report order)."""
    from . import system as systems

    return tuple(systems.of(spec.base).check_names(spec.base))


# --------------------------------------------------------------------------------------
# the study specification
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MonteCarloSpec:
    """A Monte-Carlo study: a base scenario, a neighbourhood, perturbations and a seed."""

    name: str
    base: ScenarioBase
    runs: int = 100
    seed: int = 0
    # the neighbourhood and perturbations, as the system's sampler reads them
    r: float = 0.1                   #: configuration-space radius of the neighbourhood [rad]
    delta: float = 0.2               #: energy bound: V(0) ≤ δ² [√J]
    set: str = "theorem"             #: which neighbourhood the sampler draws from (the system's SETS)
    plant_mass_rel: float = 0.0      #: plant masses × (1 + U(−a, a))
    plant_length_rel: float = 0.0    #: plant lengths × (1 + U(−a, a))
    model_mass_rel: float = 0.0      #: controller's nominal masses × (1 + U(−a, a))
    gain_rel: float = 0.0            #: the law's gains × (1 + U(−a, a))
    step_range: tuple[float, float] | None = None   #: communication step, log-uniform [s]
    timeout_s: float = 300.0         #: wall-clock limit of one run
    batch_size: int = 1              #: runs simulated in lockstep per task, where the system allows (harness.batch)
    max_fail_fraction: float = 0.0   #: the study fails when more runs than this fail
    max_inconclusive_fraction: float = 1.0   #: ... or when more runs than this are inconclusive
    box: "Box | None" = None         #: run the FMUs in a boxed sandbox (harness.sandbox.Box), [execution] isolate
    description: str = ""
    source: str = ""


def draw_step(spec: "MonteCarloSpec", rng: np.random.Generator, base_step: float) -> float:
    """The communication step of one sample: log-uniform in ``spec.step_range`` (one draw from
    ``rng``), or ``base_step`` when the study has no range (no draw)."""
    import numpy as np

    if not spec.step_range:
        return base_step
    lo, hi = spec.step_range
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def ray_boundary(inside: Callable[[float], bool], start: float, cap: float = 10.0, iters: int = 40) -> float:
    """The largest ρ with ``inside(ρ)`` along a ray from an inside point (ρ = 0), by doubling
    from ``start`` up to ``cap`` and then ``iters`` bisection steps: how a sampler reaches the
    boundary of a star-shaped set (the theorem's N_6(δ) ∩ N^8(r)) without rejecting samples."""
    lo, hi = 0.0, start
    while inside(hi) and hi < cap:
        lo, hi = hi, 2 * hi
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if inside(mid) else (lo, mid)
    return lo


class _Table(BaseModel):
    model_config = FORBID


class _Sampling(_Table):
    r: NonNeg | None = None
    delta: NonNeg | None = None
    set: str | None = None


class _Perturb(_Table):
    plant_mass_rel: Fraction | None = None
    plant_length_rel: Fraction | None = None
    model_mass_rel: Fraction | None = None
    gain_rel: Fraction | None = None
    step_range: PosInterval | None = None


class _Execution(_Table):
    timeout_s: Positive | None = None
    batch_size: PosInt | None = None
    isolate: Annotated[bool, Field(strict=True)] = False
    #: the limits of the isolate box (harness.sandbox.Box: sizes may end in K, M, G, T)
    limits: dict[str, bool | int | float | str] = {}


class _Gate(_Table):
    max_fail_fraction: Annotated[float, Field(strict=True, ge=0, le=1)] | None = None
    max_inconclusive_fraction: Annotated[float, Field(strict=True, ge=0, le=1)] | None = None


class StudyFile(_Table):
    """The schema of a Monte-Carlo study file (its tables map to :class:`MonteCarloSpec`)."""

    name: str
    #: a scenario file (relative to the study file) or an inline scenario table
    scenario: str | dict[str, Any]
    runs: NonNegInt | None = None
    seed: Annotated[int, Field(strict=True, ge=0, lt=2 ** 63)] | None = None   #: stored as SQLite INTEGER
    #: the base scenario's max_horizon [s]: how long a run that has not settled is continued
    max_horizon: Positive | None = None
    description: str = ""
    sampling: _Sampling = _Sampling()
    perturb: _Perturb = _Perturb()
    execution: _Execution = _Execution()
    gate: _Gate = _Gate()
    #: the region search's table, read by :func:`harness.region.load_region`
    region: dict[str, Any] | None = None


def load_study(path: str | os.PathLike[str]) -> MonteCarloSpec:
    """Read a study file (TOML); the scenario path is relative to the study file."""
    from .limits import check_runs, load_toml

    path = Path(path)
    data = load_toml(path, "study")
    f = validate(StudyFile, data, str(path))
    if f.runs is not None:
        check_runs(f.runs, f"{path}")
    from .ownership import check_name

    check_name(f.name, f"{path}: name")
    base = load_scenario(path.parent / f.scenario) if isinstance(f.scenario, str) else parse_scenario(f.scenario,
                                                                                                        str(path))
    if base.sweep:
        raise ScenarioError(f"{path}: the base scenario {base.source or base.name} has a [sweep]; "
                            "a Monte-Carlo study needs a single run to perturb")
    if f.max_horizon is not None:
        if f.max_horizon < base.horizon:
            raise ScenarioError(f"{path}: max_horizon {f.max_horizon} is shorter than the scenario's horizon "
                                f"{base.horizon}")
        base = replace(base, max_horizon=f.max_horizon)
    kw: dict = {"name": f.name, "base": base, "source": str(path), "description": f.description,
                **f.model_dump(include={"runs", "seed"}, exclude_none=True)}
    for table in (f.sampling, f.perturb, f.execution, f.gate):
        kw.update(table.model_dump(exclude_none=True, exclude={"isolate", "limits"}))
    if f.execution.limits and not f.execution.isolate:
        raise ScenarioError(f"{path}: [execution.limits] are the limits of the isolate box: set "
                            f"execution.isolate = true too")
    if f.execution.isolate:
        try:
            kw["box"] = Box.parse(f.execution.limits)
        except ValueError as exc:
            raise ScenarioError(f"{path}: [execution.limits]: {exc}") from None
    spec = MonteCarloSpec(**kw)
    from . import system as systems

    sets = systems.of(base).sets
    if sets and spec.set not in sets:
        raise ScenarioError(f"{path}: sampling.set = {spec.set!r} is not a set the {base.system} system samples; "
                            f"choose one of {', '.join(sets)}")
    return spec


# --------------------------------------------------------------------------------------
# sampling: the system's sampler
# --------------------------------------------------------------------------------------
def _system(spec: "MonteCarloSpec") -> System:
    from . import system as systems

    sys_ = systems.of(spec.base)
    if sys_.sample is None or sys_.scenario_of is None:
        raise ScenarioError(f"{spec.source or spec.name}: system {sys_.name!r} has no Monte-Carlo sampler")
    return sys_


def sample(spec: "MonteCarloSpec", i: int) -> dict:
    """Sample ``i`` of the study (the system's sampler): the same (seed, i) always gives the same row."""
    sampler = _system(spec).sample
    assert sampler is not None
    return sampler(spec, i)


def scenario_of(spec: "MonteCarloSpec", row: dict) -> ScenarioBase:
    """The scenario of one sample row."""
    of = _system(spec).scenario_of
    assert of is not None
    return of(spec, row)


# --------------------------------------------------------------------------------------
# one run, executed inside a worker
# --------------------------------------------------------------------------------------
def run_sample(runner: Runner, spec: MonteCarloSpec, row: dict, overrides: dict | None = None) -> dict:
    """Simulate and check one sample; returns a flat result row (no trajectories)."""
    s = scenario_of(spec, row)
    return _result_row(runner, s, row, runner.run(s), overrides)


def batchable(spec: MonteCarloSpec) -> bool:
    """Whether the study's runs go in lockstep batches (the system says when its law allows it).

    Never with a controller FMU or libcosim's master: a lockstep batch runs the system's
    vectorised Python law under sample-and-hold, which would not be what the study names.
    """
    from . import system as systems

    sys_ = systems.of(spec.base)
    if spec.base.controller_fmu or spec.base.master != "sample-and-hold":
        return False
    return spec.batch_size > 1 and sys_.batch is not None and bool(sys_.batchable(spec))


def run_ids(runner: Runner, spec: MonteCarloSpec, ids: list[int], overrides: dict | None = None) -> list[tuple]:
    """Sample, simulate and check the runs ``ids`` (in the worker: tasks carry ids, not rows).

    Returns ``(sample row or None, result row)`` per id, in order; a sample the system's
    sampler refuses (``ValueError``) is a failed result without a sample.
    """
    out: list = [None] * len(ids)
    rows, where = [], []
    for k, i in enumerate(ids):
        try:
            row = sample(spec, i)
        except ValueError as exc:
            out[k] = (None, _failed_row(spec, i, f"sampling failed: {exc}"))
            continue
        rows.append(row)
        where.append(k)
    for k, row, res in zip(where, rows, run_chunk(runner, spec, rows, overrides) if rows else []):
        out[k] = (row, res)
    return out


def run_chunk(runner: Runner, spec: MonteCarloSpec, rows: list[dict], overrides: dict | None = None) -> list[dict]:
    """Several samples: in lockstep when the law allows it, else one after the other."""
    if len(rows) == 1 or not batchable(spec):
        return [run_sample(runner, spec, row, overrides) for row in rows]
    scen = [scenario_of(spec, row) for row in rows]
    results = runner.run_batch(scen)
    return [_result_row(runner, s, row, r, overrides) for s, row, r in zip(scen, rows, results)]


def _result_row(runner: Runner, s: ScenarioBase, row: dict, r: RunResult, overrides: dict | None) -> dict:
    from .checks import outcome, thresholds_for

    r, checks = runner.run_checked(s, thresholds_for(s, overrides), r)
    out = {"run_id": row["run_id"], "status": r.status, "reason": r.reason, "wall_s": r.wall_time,
           "t_end": float(r.t[-1]) if len(r.t) else 0.0, "pid": os.getpid(), "rss_kb": _rss_kb(),
           "open_fds": _open_fds(), "instantiations": runner.instantiations}
    for c in checks:
        out[f"{c.name}.pass"] = bool(c.passed)
        out[f"{c.name}.outcome"] = c.verdict
        out[f"{c.name}.metric"] = float(c.metric) if math.isfinite(c.metric) else None
        out[f"{c.name}.message"] = c.message
    for c in checks:          # every scalar detail (m1.x_err, posture.theta_err, ...) as its own column
        for key, v in c.details.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                out[f"{c.name}.{key}"] = float(v) if math.isfinite(v) else None
    out["outcome"] = outcome(checks)
    out["passed"] = out["outcome"] == "pass"
    return out


def _rss_kb() -> int | None:
    """Resident memory of this (worker) process [kB] (psutil)."""
    import psutil

    try:
        return int(psutil.Process().memory_info().rss // 1024)
    except psutil.Error:
        return None


def _open_fds() -> int | None:
    """Open file descriptors of this process (psutil; files, pipes and sockets alike)."""
    import psutil

    try:
        return int(psutil.Process().num_fds())
    except (psutil.Error, AttributeError):       # num_fds is POSIX-only
        return None


def _failed_row(spec: MonteCarloSpec, run_id: int, reason: str) -> dict:
    """The result row of a run that has no result: every check of the study failed with ``reason``."""
    out = {"run_id": run_id, "status": "failed", "reason": reason, "wall_s": None, "t_end": None,
           "outcome": "fail", "passed": False}
    for c in checks_of(spec):
        out[f"{c}.pass"] = False
        out[f"{c}.outcome"] = "fail"
        out[f"{c}.message"] = reason
    return out


# --------------------------------------------------------------------------------------
# the store: one SQLite file per study, a row per finished run
# --------------------------------------------------------------------------------------
def _store_error(path: Path, exc: Exception, what: str) -> Exception:
    """A failed write of the results store as one error naming the file and the cause."""
    import errno

    from .atomic import storage_error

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
    (full disk, read-only folder): :class:`~harness.errors.StorageError` names the file,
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
    and ``results.<fmt>`` in ``folder`` (pandas with pyarrow); returns the two paths."""
    if fmt != "parquet":
        raise ValueError(f"unknown export format {fmt!r}; known: parquet")
    from .atomic import atomic_files

    store = ResultStore(Path(folder) / "results.sqlite")
    try:
        tables = {"samples": store.samples(), "results": store.results()}
    finally:
        store.close()
    with atomic_files(Path(folder)) as stage:
        for name, df in tables.items():
            df.to_parquet(stage / f"{name}.parquet", index=False)
    return [Path(folder) / f"{name}.parquet" for name in tables]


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


# --------------------------------------------------------------------------------------
# execution
# --------------------------------------------------------------------------------------
def _chunks(spec: MonteCarloSpec, ids: list[int]) -> list[list[int]]:
    size = spec.batch_size if batchable(spec) else 1
    return [ids[i:i + size] for i in range(0, len(ids), size)]


def _lost(spec: MonteCarloSpec, i: int, reason: str) -> tuple[dict | None, dict]:
    """(sample, failed result) of run ``i`` whose worker gave no result (crashed, hung, killed):
    the sample is drawn again in the master for the store."""
    try:
        smp = sample(spec, i)
    except ValueError:
        smp = None
    return smp, _failed_row(spec, i, reason)


def _call_chunk(box: Sandbox, spec: MonteCarloSpec, ids: list[int], overrides: dict | None) -> list[tuple]:
    """A chunk in the sandbox; if it crashes or hangs, each run again alone, so that only
    the faulty runs fail (with their own reason)."""
    out = box.call(run_ids, (spec, ids, overrides), spec.timeout_s * len(ids))
    if out.ok:
        return typing.cast(list, out.value)
    if len(ids) == 1:
        return [_lost(spec, ids[0], out.reason)]
    results: list[tuple] = []
    for i in ids:
        one = box.call(run_ids, (spec, [i], overrides), spec.timeout_s)
        results.extend(typing.cast(list, one.value) if one.ok else [_lost(spec, i, one.reason)])
    return results


def _run_local(spec: MonteCarloSpec, ids: list[int], fmu_dir: Path, workers: int, overrides: dict | None,
               on_result: Callable[[dict | None, dict], None]) -> None:
    from .sandbox import Sandbox

    todo: _queue.Queue = _queue.Queue()
    for chunk in _chunks(spec, ids):
        todo.put(chunk)
    results: _queue.Queue = _queue.Queue()
    stop = threading.Event()

    def work() -> None:
        box = Sandbox(fmu_dir, box=spec.box)
        try:
            while not stop.is_set():
                try:
                    chunk = todo.get_nowait()
                except _queue.Empty:
                    return
                for res in _call_chunk(box, spec, chunk, overrides):
                    results.put(res)
        finally:
            box.close()

    threads = [threading.Thread(target=work, daemon=True) for _ in range(max(1, workers))]
    for t in threads:
        t.start()
    try:
        for _ in range(len(ids)):
            on_result(*results.get())
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=30)


_WORKER_SANDBOX: dict = {}


def _dask_task(system_paths: list[str], payload: bytes) -> list[tuple]:
    """Runs on a Dask worker: one sandbox per worker process, reused between tasks.

    The task arrives as a pickle of (spec, run ids, fmu_dir, overrides) beside the paths of
    the systems loaded by path, which the worker imports before it unpickles the spec; the
    worker draws the samples itself from the study's seed and the ids.
    """
    import pickle

    from . import system as systems
    from .sandbox import Sandbox

    systems.preload(system_paths)
    spec, ids, fmu_dir, overrides = pickle.loads(payload)
    box = _WORKER_SANDBOX.get((fmu_dir, spec.box))
    if box is None:
        box = _WORKER_SANDBOX[(fmu_dir, spec.box)] = Sandbox(fmu_dir, box=spec.box)
    return _call_chunk(box, spec, ids, overrides)


#: how long a Dask study waits for a cluster that has no worker at all before it stops [s]
NO_WORKER_TIMEOUT_S = 300.0


#: how long connecting to a Dask scheduler may take before the study stops with one line [s]
CONNECT_TIMEOUT_S = 30.0


def connect(scheduler: str, timeout_s: float = CONNECT_TIMEOUT_S) -> Any:
    """A ``distributed.Client`` of the scheduler at ``scheduler``, or :class:`StudyError` in one
    line: a malformed address at once, no answer (nothing listening, or a port that accepts
    and never speaks) after ``timeout_s``. The connection is made in a helper thread held to
    that deadline, so a handshake that never ends cannot hang the study."""
    import re

    if not isinstance(scheduler, str) or not re.fullmatch(r"(tcp|tls|ws|wss|inproc|ucx)://[^\s/]+", scheduler):
        raise StudyError(f"--scheduler {scheduler!r}: not a Dask scheduler address (e.g. tcp://127.0.0.1:8786)")
    import dask
    from distributed import Client

    box: dict[str, Any] = {}

    def work() -> None:
        try:
            with dask.config.set({"distributed.comm.timeouts.connect": f"{timeout_s}s"}):
                box["client"] = Client(scheduler, timeout=f"{timeout_s}s")
        except BaseException as exc:          # handed to the caller as one line
            box["error"] = exc

    t = threading.Thread(target=work, name="dask-connect", daemon=True)
    t.start()
    t.join(timeout_s + 5.0)
    if "client" in box:
        return box["client"]
    exc = box.get("error")
    why = f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}" if exc is not None else "no answer"
    raise StudyError(f"cannot connect to the Dask scheduler at {scheduler} within {timeout_s:g} s ({why}); check "
                     "the address and that the scheduler runs, or give --scheduler-timeout")


def _run_dask(spec: MonteCarloSpec, ids: list[int], fmu_dir: Path, scheduler: str, overrides: dict | None,
              on_result: Callable[[dict | None, dict], None], no_worker_timeout_s: float = NO_WORKER_TIMEOUT_S,
              connect_timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Runs on a Dask cluster, a task per chunk of run ids.

    Tasks carry the study and the ids; the workers sample, simulate and check. At most
    ``_INFLIGHT_PER_THREAD`` tasks per worker thread are on the cluster at a time, so the
    scheduler's and the master's memory do not grow with the study's size.

    A worker lost mid-task (killed, out of memory) is Dask's to handle: the scheduler
    gives the task to another worker. A task that was running on workers that died
    ``distributed.scheduler.allowed-failures`` times fails with ``KilledWorker`` (Dask
    blames every task a dying worker held, so an innocent run beside a culprit can be
    among them). Those runs are tried once more at the end, one at a time with nothing
    else on the cluster: a run that merely shared a worker with a culprit gets its result,
    and a run that takes its worker down every time is recorded as failed with the reason.
    The study never waits for ever: a cluster with no worker for ``no_worker_timeout_s``
    stops it with an error (the finished runs are kept).
    """
    import pickle

    from distributed import wait

    from . import system as systems

    paths = systems.loaded_paths()
    with connect(scheduler, connect_timeout_s) as client:
        def submit(chunk: list[int], attempt: int) -> Any:
            key = f"{spec.name}-{spec.seed}-{chunk[0]}-{attempt}-{time.time_ns()}"
            return client.submit(_dask_task, paths, pickle.dumps((spec, chunk, str(fmu_dir), overrides)),
                                 pure=False, key=key)

        def window() -> int:
            threads = sum(w.get("nthreads", 1) for w in client.scheduler_info().get("workers", {}).values())
            return max(4, _INFLIGHT_PER_THREAD * threads)

        pending = _chunks(spec, ids)[::-1]
        futures: dict = {}
        retry: list[int] = []
        no_workers_since = None
        limit, limit_t = window(), time.monotonic()
        while futures or retry or pending:
            if time.monotonic() - limit_t > 10.0:
                limit, limit_t = window(), time.monotonic()
            while pending and len(futures) < limit:
                chunk = pending.pop()
                futures[submit(chunk, 0)] = (chunk, 0)
            if not futures and not pending:
                i = retry.pop(0)
                futures[submit([i], 1)] = ([i], 1)
            try:
                done, _ = wait(list(futures), timeout=5.0, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = ()
            if not done:                              # the watchdog: a cluster without workers
                if client.scheduler_info().get("workers"):
                    no_workers_since = None
                elif no_workers_since is None:
                    no_workers_since = time.monotonic()
                elif time.monotonic() - no_workers_since > no_worker_timeout_s:
                    left = len(futures) + len(pending) + len(retry)
                    raise StudyError(f"the Dask cluster at {scheduler} has had no worker for "
                                     f"{no_worker_timeout_s:g} s with {left} task(s) left; the finished "
                                     f"runs are stored: start workers and run the same command again")
                continue
            for fut in done:
                chunk, attempt = futures.pop(fut)
                try:
                    results = fut.result()
                except Exception as exc:              # KilledWorker after repeated worker loss, ...
                    err = f"{type(exc).__name__}: {exc}"
                    if attempt == 0:
                        retry.extend(chunk)           # once more at the end, each run alone
                        continue
                    results = [_lost(spec, i, f"the run failed on the Dask cluster twice, each time after Dask's "
                                              f"own retries (does it take its worker down?): {err}") for i in chunk]
                for smp, res in results:
                    on_result(smp, res)
                fut.release()


#: tasks on a Dask cluster per worker thread at a time (enough to keep every worker busy)
_INFLIGHT_PER_THREAD = 3


@dataclass(frozen=True)
class StudyOutcome:
    spec: MonteCarloSpec
    folder: Path
    n_runs: int
    n_failed: int                 #: runs with a failing check
    wall_s: float
    n_inconclusive: int = 0       #: runs with no failing check and one that could not decide

    @property
    def n_passed(self) -> int:
        return self.n_runs - self.n_failed - self.n_inconclusive

    @property
    def fail_fraction(self) -> float:
        return self.n_failed / self.n_runs if self.n_runs else 0.0

    @property
    def inconclusive_fraction(self) -> float:
        return self.n_inconclusive / self.n_runs if self.n_runs else 0.0

    @property
    def passed(self) -> bool:
        """The gate: decided by fails (``max_fail_fraction``), and by inconclusive runs only
        as far as the study says (``max_inconclusive_fraction``, default 1: not at all)."""
        return (self.fail_fraction <= self.spec.max_fail_fraction
                and self.inconclusive_fraction <= self.spec.max_inconclusive_fraction)


def run_study(spec: MonteCarloSpec, fmu_dir: Path, reports_dir: Path, *, workers: int | None = None,
              scheduler: str | None = None, overrides: dict | None = None, stream: TextIO | None = None,
              write_html: bool = True, connect_timeout_s: float = CONNECT_TIMEOUT_S) -> StudyOutcome:
    """Run (or resume) a study; results go to ``reports_dir/<name>/results.sqlite``.

    The study folder is locked while it runs (:class:`~harness.lock.StudyLock`): a second
    process on the same folder gets :class:`~harness.errors.StudyLockedError` naming the
    holder. A full disk stops the study with :class:`~harness.errors.StorageError`; the
    runs stored until then are kept and the same call resumes it.
    """
    from .limits import check_runs
    from .lock import StudyLock
    from .ownership import MARKER, check_folder, check_name, write_marker

    check_runs(spec.runs, spec.source or spec.name)
    folder = Path(reports_dir) / check_name(spec.name, "study name")
    check_folder(folder, "mc")
    lock = StudyLock(folder).acquire()
    if not (folder / MARKER).exists():
        try:
            write_marker(folder, "mc", spec.name)
        except OSError as exc:
            lock.release()
            from .atomic import storage_error

            raise storage_error(folder, exc, "write the study folder's marker in") from None
    if lock.took_over:
        log.warning("took over the lock of %s from pid %s, which is no longer running; resuming its study", folder,
                    lock.took_over.get("pid"))
    try:
        outcome = _run_locked(spec, folder, fmu_dir, workers, scheduler, overrides, stream, connect_timeout_s)
        if write_html:
            from .mcreport import write_mc_report

            write_mc_report(outcome)
    finally:
        lock.release()
    return outcome


def _run_locked(spec: MonteCarloSpec, folder: Path, fmu_dir: Path, workers: int | None, scheduler: str | None,
                overrides: dict | None, stream: TextIO | None, connect_timeout_s: float = CONNECT_TIMEOUT_S
                ) -> StudyOutcome:
    store = ResultStore(folder / "results.sqlite", check=True)
    t0 = time.monotonic()
    try:
        key = json.dumps({k: v for k, v in asdict(spec).items() if k not in ("source", "description", "base", "box")},
                         sort_keys=True, default=str) + json.dumps(asdict(spec.base), sort_keys=True, default=str)
        store.check_meta("spec", key)
        from .checks import thresholds_for

        # the verdicts' thresholds (and, in the spec above, the gate) belong to the stored runs: a resume
        # with others would mix two sets of verdicts in one report
        store.check_meta("thresholds", json.dumps(thresholds_for(spec.base, overrides), sort_keys=True))
        done = store.done()
        ids = [i for i in range(spec.runs) if i not in done]
        if done:
            log.info("%s: %d of %d runs already stored in %s; running the other %d", spec.name, len(done), spec.runs,
                     folder, len(ids))
        log.debug("%s: %s, batches of %d", spec.name, f"Dask scheduler {scheduler}" if scheduler else
                  f"{workers or os.cpu_count() or 1} local worker processes", spec.batch_size)
        progress = Progress(spec.runs, len(done), stream, label=spec.name)
        writer = BatchWriter(store)

        def on_result(smp: dict | None, res: dict) -> None:
            writer.add(smp, res)
            progress.update(bool(res.get("passed")))

        try:
            if ids:
                if scheduler:
                    _run_dask(spec, ids, fmu_dir, scheduler, overrides, on_result,
                              connect_timeout_s=connect_timeout_s)
                else:
                    _run_local(spec, ids, fmu_dir, workers or os.cpu_count() or 1, overrides, on_result)
        finally:
            writer.flush()
        n, nf = store.counts()
        ni = store.n_inconclusive()
    finally:
        store.close()
    return StudyOutcome(spec, folder, n, nf, time.monotonic() - t0, ni)


def replay(folder: Path, run_id: int, fmu_dir: Path, spec: MonteCarloSpec
           ) -> tuple[ScenarioBase, RunResult, list[CheckResult]]:
    """Re-run one sample of a finished study in this process, with its full trajectory."""
    from .checks import thresholds_for
    from .study import Runner

    store = ResultStore(Path(folder) / "results.sqlite")
    try:
        rows = store.samples()
    finally:
        store.close()
    sel = rows[rows["run_id"] == run_id]
    row = sel.iloc[0].to_dict() if len(sel) else sample(spec, run_id)
    s = scenario_of(spec, row)
    with Runner(fmu_dir) as runner:
        r, checks = runner.run_checked(s, thresholds_for(s))
    return s, r, checks

"""Monte-Carlo robustness studies around a system's reference state (Theorem 1).

The system's sampler draws each run's initial state (and perturbations) from the study's
neighbourhood (``r``, ``delta``) and perturbation sizes; the bench runs every sample in a worker process
(:mod:`harness.studies.sandbox`: a crash or hang costs one run), checks it, and writes each
result to an SQLite file as it arrives. Running the same command again skips the runs
already finished. Execution is a local pool of sandboxes (default: one per core) or a Dask
cluster (``scheduler="tcp://host:port"``).
"""
from __future__ import annotations

import typing
from typing import TextIO

import numpy as np

if typing.TYPE_CHECKING:
    from harness.checks import CheckResult
    from harness.sim.cosim import RunResult
    from harness.spec.system import System
    from harness.studies.runner import Runner
    from harness.studies.sandbox import Sandbox

import json
import logging
import math
import os
import pickle
import queue as _queue
import re
import threading
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Annotated, Any, Callable

from pydantic import BaseModel, Field

from harness.base.atomic import storage_error
from harness.base.errors import ScenarioError, StudyError
from harness.base.limits import check_runs, load_toml
from harness.base.ownership import MARKER, check_folder, check_name, write_marker
from harness.base.schema import (
    FORBID,
    Fraction,
    NonNeg,
    NonNegInt,
    PosInt,
    PosInterval,
    Positive,
    validate,
)
from harness.checks import outcome, thresholds_for
from harness.spec import registry as systems
from harness.spec.registry import load_scenario, parse_scenario
from harness.spec.scenario import ScenarioBase
from harness.studies.lock import StudyLock
from harness.studies.progress import TIMEOUT_S, Progress, RunWatch
from harness.studies.runner import Runner
from harness.studies.sandbox import Box, Sandbox
from harness.studies.store import BatchWriter, ResultStore, checks_of, export
from harness.toolchain import lawcache

log = logging.getLogger(__name__)

__all__ = ["checks_of", "MonteCarloSpec", "StudyFile", "export", "draw_step", "ray_boundary", "load_study", "sample",
           "scenario_of",
           "run_sample", "batchable", "run_ids", "run_chunk", "ResultStore", "BatchWriter",
           "NO_WORKER_TIMEOUT_S", "StudyOutcome", "run_study", "replay"]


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
    timeout_s: float = TIMEOUT_S     #: wall-clock limit of one run
    batch_size: int = 1              #: runs per task: in lockstep where the law allows (sim.batch), else in turn
    max_fail_fraction: float = 0.0   #: the study fails when more runs than this fail
    max_inconclusive_fraction: float = 1.0   #: ... or when more runs than this are inconclusive
    box: "Box | None" = None         #: run the FMUs in a boxed sandbox (studies.sandbox.Box), [execution] isolate
    description: str = ""
    source: str = ""


def draw_step(spec: "MonteCarloSpec", rng: np.random.Generator, base_step: float) -> float:
    """The communication step of one sample: log-uniform in ``spec.step_range`` (one draw from
    ``rng``), or ``base_step`` when the study has no range (no draw)."""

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
    #: the limits of the isolate box (harness.studies.sandbox.Box: sizes may end in K, M, G, T)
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
    #: the region search's table, read by :func:`harness.studies.region.load_region`
    region: dict[str, Any] | None = None


def load_study(path: str | os.PathLike[str]) -> MonteCarloSpec:
    """Read a study file (TOML); the scenario path is relative to the study file."""

    path = Path(path)
    data = load_toml(path, "study")
    f = validate(StudyFile, data, str(path))
    if f.runs is not None:
        check_runs(f.runs, f"{path}")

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

    sets = systems.of(base).sets
    if sets and spec.set not in sets:
        raise ScenarioError(f"{path}: sampling.set = {spec.set!r} is not a set the {base.system} system samples; "
                            f"choose one of {', '.join(sets)}")
    return spec


# --------------------------------------------------------------------------------------
# sampling: the system's sampler
# --------------------------------------------------------------------------------------
def _system(spec: "MonteCarloSpec") -> System:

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
    vectorised Python law under sample-and-hold, which would not be what the study names. Nor
    when the law is compiled (:mod:`harness.toolchain.lawcache`): the C loop, one run after the
    other, is faster than a lockstep batch and bit-identical to the interpreted law.
    """

    sys_ = systems.of(spec.base)
    if spec.base.controller_fmu or spec.base.master != "sample-and-hold":
        return False
    if not (spec.batch_size > 1 and sys_.batch is not None and bool(sys_.batchable(spec))):
        return False
    return lawcache.compiled_law(spec.base)[0] is None     # a compiled law runs faster one run at a time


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


_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def _rss_kb() -> int | None:
    """Resident memory of this (worker) process [kB]: ``/proc/self/statm`` where there is one
    (what psutil reads on Linux, without its 20 ms import in every worker), else psutil."""
    try:
        with open("/proc/self/statm", "rb") as f:
            return int(f.read().split()[1]) * _PAGE // 1024
    except (OSError, ValueError, IndexError):
        pass
    import psutil

    try:
        return int(psutil.Process().memory_info().rss // 1024)
    except psutil.Error:
        return None


def _open_fds() -> int | None:
    """Open file descriptors of this process (files, pipes and sockets alike): the entries of
    ``/proc/self/fd`` where there is one (the number psutil gives), else psutil."""
    try:
        return len(os.listdir("/proc/self/fd"))       # with the one listdir opens, as psutil counts
    except OSError:
        pass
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
# execution
# --------------------------------------------------------------------------------------
def _chunks(spec: MonteCarloSpec, ids: list[int], workers: int = 1) -> list[list[int]]:
    """The tasks: ``batch_size`` runs each, in lockstep where :func:`batchable`, else one after the
    other in the same worker call (a task per run cost a short study 30 % on Dask: 200 tasks of
    0.15 s, each with the scheduler's, the worker's and the sandbox's round trip).

    Runs one after the other taper off towards the end (guided self-scheduling: never more than
    a ``2 * workers``-th of the runs left, down to one run), so that ``workers`` workers finish
    together instead of one waiting for the other's last whole task (on 2 workers, 200 runs of
    0.5 s in tasks of 10 lost a quarter of a task on average, 5 % of the study). A lockstep
    batch keeps its size: its members' numbers depend on it (:mod:`harness.sim.batch`), a run's
    alone do not.
    """
    size = max(1, spec.batch_size)
    if size == 1 or workers <= 1 or batchable(spec):
        return [ids[i:i + size] for i in range(0, len(ids), size)]
    out, i = [], 0
    while i < len(ids):
        k = max(1, min(size, math.ceil((len(ids) - i) / (2 * workers))))
        out.append(ids[i:i + k])
        i += k
    return out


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


#: how long the local pool waits for a result before the study says where it is (heartbeat) [s]
POLL_S = 2.0


def _run_local(spec: MonteCarloSpec, ids: list[int], fmu_dir: Path, workers: int, overrides: dict | None,
               on_result: Callable[[dict | None, dict], None], heartbeat: Callable[[], None] = lambda: None) -> None:

    todo: _queue.Queue = _queue.Queue()
    for chunk in _chunks(spec, ids, max(1, workers)):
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
        left = len(ids)
        while left:
            try:
                res = results.get(timeout=POLL_S)
            except _queue.Empty:
                heartbeat()                # no run finished for a while: the study says where it is
                continue
            on_result(*res)
            left -= 1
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
              connect_timeout_s: float = CONNECT_TIMEOUT_S, heartbeat: Callable[[], None] = lambda: None) -> None:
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

    from distributed import wait

    paths = systems.loaded_paths()
    with connect(scheduler, connect_timeout_s) as client:
        def submit(chunk: list[int], attempt: int) -> Any:
            key = f"{spec.name}-{spec.seed}-{chunk[0]}-{attempt}-{time.time_ns()}"
            return client.submit(_dask_task, paths, pickle.dumps((spec, chunk, str(fmu_dir), overrides)),
                                 pure=False, key=key)

        def threads() -> int:
            return sum(w.get("nthreads", 1) for w in client.scheduler_info().get("workers", {}).values())

        def window() -> int:
            return max(4, _INFLIGHT_PER_THREAD * threads())

        pending = _chunks(spec, ids, max(1, threads()))[::-1]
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
                done, _ = wait(list(futures), timeout=2.0, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = ()
            if not done:                              # the watchdog: a cluster without workers
                heartbeat()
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

    The study folder is locked while it runs (:class:`~harness.studies.lock.StudyLock`): a second
    process on the same folder gets :class:`~harness.base.errors.StudyLockedError` naming the
    holder. A full disk stops the study with :class:`~harness.base.errors.StorageError`; the
    runs stored until then are kept and the same call resumes it.
    """

    check_runs(spec.runs, spec.source or spec.name)
    folder = Path(reports_dir) / check_name(spec.name, "study name")
    check_folder(folder, "mc")
    lock = StudyLock(folder).acquire()
    if not (folder / MARKER).exists():
        try:
            write_marker(folder, "mc", spec.name)
        except OSError as exc:
            lock.release()

            raise storage_error(folder, exc, "write the study folder's marker in") from None
    if lock.took_over:
        log.warning("took over the lock of %s from pid %s, which is no longer running; resuming its study", folder,
                    lock.took_over.get("pid"))
    try:
        outcome = _run_locked(spec, folder, fmu_dir, workers, scheduler, overrides, stream, connect_timeout_s)
        if write_html:
            from harness.studies.mcreport import write_mc_report  # the report's modules: not a worker's

            write_mc_report(outcome)
    finally:
        lock.release()
    return outcome


def _base_key(base: ScenarioBase) -> dict:
    """The stored identity of a study's scenario: its fields, without empty master options, the
    default divergence bound and law mode (so that stores written before those keys keep their
    identity)."""
    key = asdict(base)
    if not key.get("master_options"):
        key.pop("master_options", None)
    if key.get("divergence_bound") == 1e6:      # the default bound, older than the key
        key.pop("divergence_bound", None)
    if key.get("law_mode") == "auto":           # the default, older than the key
        key.pop("law_mode", None)
    return key


def _run_locked(spec: MonteCarloSpec, folder: Path, fmu_dir: Path, workers: int | None, scheduler: str | None,
                overrides: dict | None, stream: TextIO | None, connect_timeout_s: float = CONNECT_TIMEOUT_S
                ) -> StudyOutcome:
    store = ResultStore(folder / "results.sqlite", check=True)
    t0 = time.monotonic()
    try:
        key = json.dumps({k: v for k, v in asdict(spec).items() if k not in ("source", "description", "base", "box")},
                         sort_keys=True, default=str) + json.dumps(_base_key(spec.base), sort_keys=True, default=str)
        store.check_meta("spec", key)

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
                lawcache.compiled_law(spec.base)      # compiled once here, before the workers look
                if scheduler:
                    _run_dask(spec, ids, fmu_dir, scheduler, overrides, on_result,
                              connect_timeout_s=connect_timeout_s, heartbeat=progress.tick)
                else:
                    _run_local(spec, ids, fmu_dir, workers or os.cpu_count() or 1, overrides, on_result,
                               heartbeat=progress.tick)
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

    store = ResultStore(Path(folder) / "results.sqlite")
    try:
        rows = store.samples()
    finally:
        store.close()
    sel = rows[rows["run_id"] == run_id]
    row = sel.iloc[0].to_dict() if len(sel) else sample(spec, run_id)
    s = scenario_of(spec, row)
    # one run, maybe long: its progress in simulated time, and the study's wall-clock limit
    with Runner(fmu_dir, watch=lambda sc: RunWatch(sc.name, 0.0, sc.horizon, spec.timeout_s,
                                                   what="the study's [execution] timeout_s")) as runner:
        r, checks = runner.run_checked(s, thresholds_for(s))
    return s, r, checks

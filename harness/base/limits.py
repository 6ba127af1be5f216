"""Bounds on what one input may make the bench do, checked before any work starts.

Each bound is stated here with its default; an environment variable of the same name raises
or lowers it (e.g. ``BENCH_MAX_RUNS=100000000``). An input beyond a bound is refused with one
line naming the file or key, the value and the bound.

================================  ============  ==============================================
bound                             default       what it stops
================================  ============  ==============================================
``BENCH_MAX_FILE_BYTES``          4 MiB         a scenario or study "file" that is /dev/zero
``BENCH_MAX_TOML_DEPTH``          32            TOML nested thousands deep (recursion)
``BENCH_MAX_RUNS``                10,000,000    ``runs = 1e15`` (a list of every run id)
``BENCH_MAX_STEPS``               20,000,000    communication steps of one run (horizon / step)
``BENCH_MAX_SAMPLES``             2,000,000     recorded samples of one run
================================  ============  ==============================================

Scenario, study and FMU paths must be regular files (a FIFO would block for ever).
"""
from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path
from typing import Any

from harness.base.errors import ScenarioError

__all__ = ["limit", "read_text_file", "load_toml", "check_run_size", "check_runs"]

_DEFAULTS = {"BENCH_MAX_FILE_BYTES": 4 << 20, "BENCH_MAX_TOML_DEPTH": 32, "BENCH_MAX_RUNS": 10_000_000,
             "BENCH_MAX_STEPS": 20_000_000, "BENCH_MAX_SAMPLES": 2_000_000}


def limit(name: str) -> int:
    """The bound ``name`` (its environment variable, else the default)."""
    raw = os.environ.get(name)
    if raw is None:
        return _DEFAULTS[name]
    try:
        v = int(float(raw))
    except ValueError:
        raise ScenarioError(f"{name}={raw!r}: not a number") from None
    if v <= 0:
        raise ScenarioError(f"{name}={raw!r}: must be positive")
    return v


def read_text_file(path: str | os.PathLike[str], what: str = "file") -> str:
    """The UTF-8 text of a regular file of at most ``BENCH_MAX_FILE_BYTES``; else one
    :class:`ScenarioError` naming the path (nothing is opened that is not a regular file)."""
    path = Path(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ScenarioError(f"{path}: cannot read {what}: not a regular file")
    cap = limit("BENCH_MAX_FILE_BYTES")
    if st.st_size > cap:
        raise ScenarioError(f"{path}: {what} of {st.st_size} bytes is larger than BENCH_MAX_FILE_BYTES = {cap}")
    try:
        with open(path, "rb") as f:
            raw = f.read(cap + 1)
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    if len(raw) > cap:
        raise ScenarioError(f"{path}: {what} is larger than BENCH_MAX_FILE_BYTES = {cap}")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: {what} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def _depth(value: Any) -> int:
    """Nesting depth of tables and arrays, without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        v, d = stack.pop()
        deepest = max(deepest, d)
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
    return deepest


def load_toml(path: str | os.PathLike[str], what: str = "file") -> dict:
    """A TOML file read within the bounds: regular, not too large, not too deep."""
    text = read_text_file(path, what)
    cap = limit("BENCH_MAX_TOML_DEPTH")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{path}: TOML nested too deeply (more than BENCH_MAX_TOML_DEPTH = {cap})") from None
    if _depth(data) > cap:
        raise ScenarioError(f"{path}: TOML nested {_depth(data)} deep, more than BENCH_MAX_TOML_DEPTH = {cap}")
    return data


def check_run_size(horizon: float, step: float, record_every: int, where: str) -> None:
    """Refuse a run whose steps or recorded samples exceed their bounds (before any allocation)."""
    steps = horizon / step
    if not steps <= limit("BENCH_MAX_STEPS"):
        raise ScenarioError(f"{where}: horizon {horizon:g} s at step {step:g} s is {steps:.3g} communication steps, "
                            f"more than BENCH_MAX_STEPS = {limit('BENCH_MAX_STEPS')}")
    samples = steps / max(1, int(record_every))
    if not samples <= limit("BENCH_MAX_SAMPLES"):
        raise ScenarioError(f"{where}: {samples:.3g} recorded samples (horizon / step / record_every), more than "
                            f"BENCH_MAX_SAMPLES = {limit('BENCH_MAX_SAMPLES')}")


def check_runs(runs: int, where: str) -> None:
    """Refuse a study of no runs or of more than ``BENCH_MAX_RUNS``."""
    cap = limit("BENCH_MAX_RUNS")
    if not 0 < runs <= cap:
        raise ScenarioError(f"{where}: runs = {runs}: a study needs at least 1 run and at most BENCH_MAX_RUNS = {cap}")

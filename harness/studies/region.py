"""An estimate of Theorem 1's constants: the largest neighbourhood every gated check holds on.

Theorem 1 asserts that δ1 > 0 and r1 > 0 exist such that every solution from
N_6(δ1) ∩ N^8(r1) converges to M1; it never says how large they are. ``harness region STUDY``
estimates them from a Monte-Carlo study file with a ``[region]`` table: a bisection on δ at
the study's r (and then, if asked, on r at the study's δ), ``runs_per_level`` runs per level,
a level passing when the 95 % Clopper–Pearson upper bound on the probability that a run fails
a gated check is at most ``max_fail_prob``.

Each level is an ordinary Monte-Carlo study (its own folder and SQLite store under the region
folder, the same seed at every level so that the samples are the same directions scaled), so
a region search resumes like every study: finished levels are read back, not run again.

``[region]`` keys: ``search`` (``["delta"]``, ``["r"]`` or both, in order), ``delta = [low,
high]`` and/or ``r = [low, high]`` (the brackets), ``levels`` (bisection steps after the
top of the bracket), ``runs_per_level``, ``max_fail_prob``, ``checks`` (the gated checks; a
run fails the level when it fails any of them or does not complete; default: all its checks).
"""
from __future__ import annotations

import os
import sys
import typing
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal, TextIO

import numpy as np
import pandas as pd
from pydantic import AfterValidator, BaseModel, Field

from harness.base.errors import ScenarioError
from harness.base.limits import load_toml
from harness.base.ownership import MARKER, check_folder, check_name, write_marker
from harness.base.pages import render, save_figure
from harness.base.schema import FORBID, NonNegInterval, PosInt, validate
from harness.report import exporters
from harness.spec import registry as systems
from harness.studies.mcreport import clopper_pearson_upper, outcomes
from harness.studies.montecarlo import MonteCarloSpec, load_study, run_study
from harness.studies.store import ResultStore, checks_of

__all__ = ["RegionSpec", "Level", "Search", "RegionResult", "load_region", "run_region", "clopper_pearson",
           "write_region_report"]

PARAMS = ("delta", "r")


def clopper_pearson(failures: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided exact binomial interval (Clopper–Pearson) on a failure probability
    (``scipy.stats.binomtest(...).proportion_ci(method="exact")``); (0, 1) without runs."""
    from scipy.stats import binomtest

    if n == 0:
        return 0.0, 1.0
    ci = binomtest(failures, n).proportion_ci(confidence, method="exact")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class RegionSpec:
    """A region search: a Monte-Carlo study and the ``[region]`` table of its file."""

    study: MonteCarloSpec
    search: tuple[str, ...] = ("delta",)
    brackets: dict = field(default_factory=dict)      #: parameter -> (low, high)
    levels: int = 6
    runs_per_level: int = 20
    max_fail_prob: float = 0.2
    checks: tuple[str, ...] = ()                      #: gated checks; () = every check of the run
    confidence: float = 0.95

    @property
    def name(self) -> str:
        return self.study.name


@dataclass(frozen=True)
class Level:
    """One level of a bisection: ``n`` runs at ``value`` of ``param``."""

    param: str
    value: float
    n: int
    failures: int
    upper: float            #: one-sided 95 % upper bound on the failure probability (the decision)
    band: tuple[float, float]   #: two-sided 95 % interval (the plot's band)
    passed: bool
    failed_checks: dict = field(default_factory=dict)   #: gated check -> runs failing it


@dataclass(frozen=True)
class Search:
    """The bisection on one parameter and its estimate."""

    param: str
    fixed: dict                      #: the other parameter's value
    levels: tuple[Level, ...]
    estimate: float                  #: the largest value that passed (0.0: none did)
    bracket: tuple[float, float]
    at_top: bool                     #: the top of the bracket passed: the estimate is a lower bound only
    resolution: float                #: the width of the last interval: the estimate is within it


@dataclass(frozen=True)
class RegionResult:
    spec: RegionSpec
    folder: Path
    searches: tuple[Search, ...]

    def to_dataframe(self) -> pd.DataFrame:

        return pd.DataFrame([{"param": lv.param, "value": lv.value, "n": lv.n, "failures": lv.failures,
                              "fail_fraction": lv.failures / lv.n if lv.n else float("nan"),
                              "upper_95": lv.upper, "band_low": lv.band[0], "band_high": lv.band[1],
                              "passed": lv.passed, **{f"fail.{k}": v for k, v in lv.failed_checks.items()}}
                             for s in self.searches for lv in s.levels])

    def estimates(self) -> dict:
        return {s.param: {"estimate": s.estimate, "resolution": s.resolution, "at_top_of_bracket": s.at_top,
                          "fixed": s.fixed} for s in self.searches}


def _unique(v: list[str]) -> list[str]:
    if len(set(v)) != len(v):
        raise ValueError("names a parameter twice")
    return v


class RegionTable(BaseModel):
    """The schema of a study file's ``[region]`` table (defaults: :class:`RegionSpec`)."""

    model_config = FORBID

    search: Annotated[list[Literal["delta", "r"]], Field(min_length=1), AfterValidator(_unique)] = ["delta"]
    #: the brackets [low, high] of the searched parameters
    delta: NonNegInterval | None = None
    r: NonNegInterval | None = None
    levels: PosInt | None = None
    runs_per_level: PosInt | None = None
    max_fail_prob: Annotated[float, Field(strict=True, gt=0, lt=1)] | None = None
    #: gated checks (names of checks of the study); empty: every check
    checks: list[str] = []


def load_region(path: str | os.PathLike[str]) -> RegionSpec:
    """Read a study file with a ``[region]`` table."""
    path = Path(path)
    study = load_study(path)

    data = load_toml(path, "study").get("region")
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: a region search needs a [region] table (see harness/region.py)")
    t = validate(RegionTable, data, str(path), prefix="region.")
    brackets = {}
    for p in t.search:
        if getattr(t, p) is None:
            raise ScenarioError(f"{path}: region.{p} = [low, high] is missing: the bracket of the search on {p}")
        brackets[p] = getattr(t, p)

    known = checks_of(study)
    bad = [c for c in t.checks if c not in known]
    if bad:
        raise ScenarioError(f"{path}: region.checks: {', '.join(map(repr, bad))} not a check of this study "
                            f"({', '.join(known)})")
    return RegionSpec(study=study, search=tuple(t.search), brackets=brackets, checks=tuple(t.checks),
                      **t.model_dump(include={"levels", "runs_per_level", "max_fail_prob"}, exclude_none=True))


def _level_name(param: str, value: float) -> str:
    return f"{param}={value:.6g}"


def _count(rspec: RegionSpec, folder: Path) -> tuple[int, int, dict]:
    """(runs, failures, failures per gated check) of one level's store."""

    store = ResultStore(folder / "results.sqlite")
    try:
        res = store.results()
    finally:
        store.close()
    if res.empty:
        return 0, 0, {}
    gated = rspec.checks or tuple(c[:-5] for c in res.columns if c.endswith(".pass"))
    failed = {c: outcomes(res, f"{c}.") == "fail"          # decided by fails: inconclusive runs do not count
              for c in dict.fromkeys(("run",) + tuple(gated)) if f"{c}.pass" in res}
    any_failed = pd.concat(list(failed.values()), axis=1).any(axis=1) if failed else pd.Series(False, index=res.index)
    return len(res), int(any_failed.sum()), {c: int(f.sum()) for c, f in failed.items()}


def _test(rspec: RegionSpec, param: str, value: float, fixed: dict, folder: Path, fmu_dir: Path,
          workers: int | None, scheduler: str | None, stream: TextIO, overrides: dict | None = None,
          connect_timeout_s: float = 30.0) -> Level:
    changes: dict[str, Any] = {param: value, **fixed}
    spec = replace(rspec.study, name=_level_name(param, value), runs=rspec.runs_per_level, **changes)
    run_study(spec, fmu_dir, folder, workers=workers, scheduler=scheduler, overrides=overrides,
              connect_timeout_s=connect_timeout_s,
              stream=typing.cast(TextIO, _Quiet(stream)),
              write_html=False)
    n, f, per = _count(rspec, folder / spec.name)
    up = clopper_pearson_upper(f, n, rspec.confidence)
    lv = Level(param, value, n, f, up, clopper_pearson(f, n, rspec.confidence), bool(up <= rspec.max_fail_prob), per)
    stream.write(f"  {param} = {value:.6g}: {f}/{n} runs fail, failure probability ≤ {up:.3g} (95 %) "
                 f"→ {'holds' if lv.passed else 'does not hold'}\n")
    stream.flush()
    return lv


class _Quiet:
    """A stream that passes on only the lines a level's study writes that are not progress."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream

    def write(self, text: str) -> None:
        if text.startswith("note:") or text.startswith("warning:"):
            self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()


def run_region(rspec: RegionSpec, fmu_dir: Path, reports_dir: Path, *, workers: int | None = None,
               scheduler: str | None = None, overrides: dict | None = None,
               stream: TextIO = sys.stderr, connect_timeout_s: float = 30.0) -> RegionResult:
    """Run (or resume) the region search; each level is a study under ``reports_dir/<name>/``.

    For each searched parameter: the top of its bracket first (when it holds, the estimate is
    that value, flagged as a lower bound); then ``levels`` bisection steps between the largest
    value that held (the bracket's low end at first) and the smallest that did not.
    """

    folder = Path(reports_dir) / check_name(rspec.name, "study name")
    check_folder(folder, "region")
    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / MARKER).exists():
        write_marker(folder, "region", rspec.name)
    searches = []
    for param in rspec.search:
        other = [p for p in PARAMS if p != param][0]
        fixed = {other: getattr(rspec.study, other)}
        lo, hi = rspec.brackets[param]
        stream.write(f"{rspec.name}: largest {param} with {other} = {fixed[other]:g}, {rspec.runs_per_level} runs "
                     f"per level, failure probability ≤ {rspec.max_fail_prob:g} at 95 %\n")
        levels = [_test(rspec, param, hi, fixed, folder, fmu_dir, workers, scheduler, stream, overrides,
                        connect_timeout_s)]
        at_top = levels[0].passed
        if not at_top:
            for _ in range(rspec.levels):
                mid = 0.5 * (lo + hi)
                lv = _test(rspec, param, mid, fixed, folder, fmu_dir, workers, scheduler, stream, overrides,
                           connect_timeout_s)
                levels.append(lv)
                lo, hi = (mid, hi) if lv.passed else (lo, mid)
        est = hi if at_top else lo
        searches.append(Search(param, fixed, tuple(levels), est, rspec.brackets[param], at_top,
                               0.0 if at_top else hi - lo))
        stream.write(f"{rspec.name}: {param}* = {est:.4g}" + (" (the top of the bracket: at least this)" if at_top
                     else f" (within {hi - lo:.2g} below the smallest value that failed)") + "\n")
    result = RegionResult(rspec, folder, tuple(searches))
    write_region_report(result)
    return result


def _plot(result: RegionResult, search: Search, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lv = sorted(search.levels, key=lambda x: x.value)
    x = np.array([v.value for v in lv])
    frac = np.array([v.failures / v.n if v.n else np.nan for v in lv])
    lo = np.array([v.band[0] for v in lv])
    hi = np.array([v.band[1] for v in lv])
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    ax.fill_between(x, lo, hi, step=None, alpha=0.25, color="C0", label="95 % Clopper–Pearson band")
    ax.plot(x, frac, "o-", color="C0", label="failure fraction")
    ax.plot(x, [v.upper for v in lv], "v", color="C3", ms=4, label="one-sided 95 % upper bound")
    ax.axhline(result.spec.max_fail_prob, color="k", ls=":", lw=0.8, label=f"level {result.spec.max_fail_prob:g}")
    ax.axvline(search.estimate, color="C2", ls="--", label=f"{search.param}* = {search.estimate:.4g}")
    sym = {"delta": "δ [√J]", "r": "r [√J]"}.get(search.param, search.param)
    other = ", ".join(f"{k} = {v:g}" for k, v in search.fixed.items())
    ax.set_xlabel(sym)
    ax.set_ylabel("probability of failing a gated check")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"{result.spec.name}: {other}, {result.spec.runs_per_level} runs per level", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    path = save_figure(fig, out / f"region_{search.param}.svg")
    plt.close(fig)
    return path


def write_region_report(result: RegionResult) -> Path:
    """``region.json``, ``region.csv``, a plot per search and ``index.html`` in the region folder."""

    out = result.folder
    spec = result.spec
    sys_ = systems.of(spec.study.base)
    sets_text = sys_.mc_text(spec.study)
    gated = ", ".join(spec.checks) if spec.checks else "every check"
    summary = {"study": spec.name, "description": spec.study.description, "set": spec.study.set,
               "sets": sets_text, "gated_checks": list(spec.checks) or "all", "runs_per_level": spec.runs_per_level,
               "max_fail_prob": spec.max_fail_prob, "confidence": spec.confidence, "estimates": result.estimates(),
               "levels": [asdict(lv) for s in result.searches for lv in s.levels]}
    exporters.write("json", summary, out / "region.json")

    exporters.write("csv", result.to_dataframe(), out / "region.csv")
    searches = []
    for s in result.searches:
        fixed = ", ".join(f"{k} = {v:g}" for k, v in s.fixed.items())
        est = (f"{s.param}* ≥ {s.estimate:.4g} (the top of the bracket held)" if s.at_top
               else f"{s.param}* = {s.estimate:.4g} (the next {s.resolution:.2g} up did not hold)")
        searches.append((s, _plot(result, s, out), fixed, est))
    page = render("region.html", spec=spec, sets_text=sets_text, gated=gated, searches=searches)
    exporters.write("html", page, out / "index.html")
    return out / "index.html"

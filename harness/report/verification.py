"""Study reports: ``reports/<study>/`` with ``index.html`` (self-contained), ``junit.xml``,
``summary.json`` and per-run CSV data.

The HTML page starts with the verdict table (one row per run, one column per check), then
the study's plots, the paper's figure reproductions, metric distributions when the study
has many runs, and the failing runs with links to their data.
"""
from __future__ import annotations

import hashlib
import re
import shutil
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness.base.atomic import atomic_folder
from harness.base.ownership import check_folder, write_marker
from harness.base.pages import render, save_figure
from harness.checks import OUTCOMES, CheckResult, outcome
from harness.checks.core import _num
from harness.report import exporters
from harness.report.junit import Case, Suite
from harness.sim.cosim import RunResult
from harness.spec import registry as systems
from harness.spec.scenario import ScenarioBase

if TYPE_CHECKING:
    import pandas as pd  # only for annotations: pandas loads where a table is made (0.5 s)

__all__ = ["RunRecord", "StudyReport", "safe_name", "study_plots", "by_system", "pyplot", "finish_grid",
           "write_report", "junit_suites"]


@dataclass(frozen=True)
class RunRecord:
    scenario: ScenarioBase
    result: RunResult
    checks: tuple[CheckResult, ...]

    @property
    def outcome(self) -> str:
        """``"pass"``, ``"fail"`` (a check fails) or ``"inconclusive"`` (none fails, one cannot decide)."""
        return outcome(self.checks)

    @property
    def passed(self) -> bool:
        """Every check passed."""
        return self.outcome == "pass"

    @property
    def fails(self) -> bool:
        return self.outcome == "fail"


@dataclass
class StudyReport:
    """Everything a report shows."""

    name: str
    description: str = ""
    runs: list[RunRecord] = field(default_factory=list)
    figures: list[tuple[str, Path]] = field(default_factory=list)     #: (caption, SVG or PNG file)
    tables: list[tuple[str, object]] = field(default_factory=list)    #: (caption, DataFrame)
    notes: list[str] = field(default_factory=list)
    thresholds: dict = field(default_factory=dict)
    #: files the report folder keeps beside its own (the paper's figures, CSV tables and JSON):
    #: copied into the staged folder, since the folder is replaced as a whole
    attachments: list[Path] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """The study's verdict, decided by fails: no run has a failing check (inconclusive runs
        are counted and reported, not failed)."""
        return not any(r.fails for r in self.runs)

    def counts(self) -> dict[str, int]:
        """Runs by outcome: ``{"pass": …, "fail": …, "inconclusive": …}``."""
        out = dict.fromkeys(OUTCOMES, 0)
        for r in self.runs:
            out[r.outcome] += 1
        return out

    def verdict_text(self) -> str:
        """e.g. ``"38 pass, 2 fail: contact 2; 0 inconclusive"``: counts, and the failing
        (and inconclusive) checks with how many runs each."""
        return verdict_counts(self.counts(), [[c.name for c in r.checks if c.fails] for r in self.runs],
                              [[c.name for c in r.checks if c.inconclusive] for r in self.runs])

    def to_dataframe(self) -> pd.DataFrame:

        import pandas as pd
        rows = []
        for r in self.runs:
            for c in r.checks:
                rows.append({"run": r.scenario.name, "check": c.name, "verdict": c.verdict, "criterion": c.criterion,
                             "metric": c.metric, "threshold": c.threshold, "where": c.where, "message": c.message})
        return pd.DataFrame(rows)


def verdict_counts(counts: dict[str, int], failing: Iterable[Iterable[str]],
                   inconclusive: Iterable[Iterable[str]] = ()) -> str:
    """``"38 pass, 2 fail: contact 2; 1 inconclusive: m1 1"`` from the outcome counts and, per
    run, the names of its failing and its inconclusive checks."""
    def causes(runs: Iterable[Iterable[str]]) -> str:
        tally: dict[str, int] = {}
        for names in runs:
            for n in names:
                tally[n] = tally.get(n, 0) + 1
        return ", ".join(f"{n} {k}" for n, k in sorted(tally.items(), key=lambda kv: (-kv[1], kv[0])))

    fail, inc = causes(failing), causes(inconclusive)
    return (f"{counts['pass']} pass, {counts['fail']} fail" + (f": {fail}" if fail and counts["fail"] else "")
            + f"; {counts['inconclusive']} inconclusive" + (f": {inc}" if inc and counts["inconclusive"] else ""))


def safe_name(name: str) -> str:
    """A file name for the run ``name``: itself when it is made of ``A-Za-z0-9_.=-`` only, else
    its cleaned form and 8 hex digits of its SHA-256, so that two names that clean up alike
    ("eq5 k=15", "eq5/k=15") never share one file."""

    clean = re.sub(r"[^A-Za-z0-9_.=-]+", "_", name).strip("_.") or "run"
    if clean == name:
        return name
    return f"{clean[:100]}-{hashlib.sha256(name.encode('utf-8', 'surrogatepass')).hexdigest()[:8]}"


def study_plots(rep: StudyReport, out: Path, max_runs: int = 12) -> list[tuple[str, Path]]:
    """The plots of each system in the study (its ``plots``), over its first ``max_runs`` runs."""
    figs = []
    for sys_, recs in by_system([r for r in rep.runs if len(r.result.t) > 1]):
        figs += sys_.plots(recs[:max_runs], out)
    return figs


def by_system(records: Iterable[RunRecord]) -> list[tuple]:
    """``records`` grouped by their scenario's system, in order of appearance: [(System, records)]."""

    groups: dict[str, list[RunRecord]] = {}
    for r in records:
        groups.setdefault(systems.of(r.scenario).name, []).append(r)
    return [(systems.get(name), recs) for name, recs in groups.items()]


def pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend (reports are written without a display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def finish_grid(plt: Any, fig: Any, axes: Any, titles: Iterable[str], path: Path) -> Path:
    """Titles, time axes and grids of a 2×2 signal figure (zero line on the force plot), saved as
    SVG (``path`` with the suffix .svg, returned)."""
    for ax, t in zip(axes.ravel(), titles):
        ax.set_title(t)
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
    axes[1, 0].axhline(0.0, color="r", lw=0.7)
    axes[0, 0].legend(fontsize=6)
    fig.tight_layout()
    path = save_figure(fig, path)
    plt.close(fig)
    return path


def write_report(rep: StudyReport, out: Path, kind: str = "verify") -> Path:
    """Write the report into ``out``; returns the path of ``index.html``.

    The report is built in a staging folder and swapped into place in one step
    (:func:`~harness.base.atomic.atomic_folder`): a process killed while writing leaves the
    previous report whole. ``out`` must be absent, empty or the bench's own folder of
    ``kind`` (:func:`~harness.base.ownership.check_folder`); the new one carries the marker.
    """

    check_folder(Path(out), kind)
    with atomic_folder(out) as stage:
        _write_report_files(rep, stage)
        write_marker(stage, kind, rep.name)
    return Path(out) / "index.html"


def _write_report_files(rep: StudyReport, out: Path) -> None:

    (out / "runs").mkdir(parents=True, exist_ok=True)
    for f in rep.attachments:
        shutil.copy2(f, out / Path(f).name)
    figures = list(rep.figures)
    figures = study_plots(rep, out) + figures
    # per-run data
    links = {}
    for rec in rep.runs:
        fname = f"runs/{safe_name(rec.scenario.name)}.csv"
        exporters.write("csv", rec.result.to_dataframe(), out / fname)
        links[rec.scenario.name] = fname
    # summary.json
    summary = {
        "study": rep.name, "description": rep.description, "passed": rep.passed,
        "n_runs": len(rep.runs), "n_failed_runs": rep.counts()["fail"],
        "n_inconclusive_runs": rep.counts()["inconclusive"], "verdict": rep.verdict_text(),
        "thresholds": {k: _num(v) for k, v in rep.thresholds.items()},
        "runs": [{"name": r.scenario.name, "status": r.result.status, "reason": r.result.reason,
                  "passed": r.passed, "outcome": r.outcome, "wall_time_s": r.result.wall_time,
                  "data": links[r.scenario.name],
                  "checks": [c.to_dict() for c in r.checks]} for r in rep.runs],
        "notes": rep.notes,
    }
    exporters.write("json", summary, out / "summary.json")
    exporters.write("junit", (rep.name, junit_suites(rep)), out / "junit.xml")
    exporters.write("csv", rep.to_dataframe(), out / "verdicts.csv")

    check_names: list[str] = []
    for r in rep.runs:
        check_names += [c.name for c in r.checks if c.name not in check_names]
    page = render("study.html", rep=rep, check_names=check_names, links=links, figures=figures,
                  n_pass=sum(r.passed for r in rep.runs), verdict=rep.verdict_text(),
                  system_notes=[n for sys_, recs in by_system(rep.runs) for n in sys_.notes(recs)],
                  regression=[(r, c) for r in rep.runs for c in r.checks
                              if c.name == "regression" and c.details.get("signals")],
                  failing=[r for r in rep.runs if r.fails],
                  inconclusive=[r for r in rep.runs if r.outcome == "inconclusive"])
    exporters.write("html", page, out / "index.html")


def _float(v: float | None) -> str:
    return "" if v is None else repr(float(v))


def junit_suites(rep: StudyReport) -> list[Suite]:
    """One suite per run, one case per check (and per signal of a regression check), metrics as
    properties."""
    suites = []
    for r in rep.runs:
        cls = f"{rep.name}.{r.scenario.name}"
        cases = []
        for c in r.checks:
            for sig in c.details.get("signals", []) if c.name == "regression" else []:
                cases.append(Case(cls, f"regression[{sig['name']}]",
                                  properties={k: _float(sig[k]) for k in ("max_abs_error", "nrmse", "width",
                                                                           "n_outside")},
                                  failure=None if sig["passed"] else sig["message"], failure_type="RegressionFailure"))
            cases.append(Case(cls, c.name, properties={"metric": _float(c.metric), "threshold": _float(c.threshold),
                                                      "where": _float(c.where), "criterion": c.criterion},
                              failure=c.message if c.fails else None,
                              skipped=c.message if c.inconclusive else None))
        suites.append(Suite(cls, tuple(cases), time=r.result.wall_time, properties={"status": r.result.status}))
    return suites

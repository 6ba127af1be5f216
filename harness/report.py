"""Study reports: ``reports/<study>/`` with ``index.html`` (self-contained), ``junit.xml``,
``summary.json`` and per-run CSV data.

The HTML page starts with the verdict table (one row per run, one column per check), then
the study's plots, the paper's figure reproductions, metric distributions when the study
has many runs, and the failing runs with links to their data.
"""
from __future__ import annotations

import base64
import html
import json
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from .checks import CheckResult, _num
from .cosim import RunResult
from .scenario import ScenarioBase


__all__ = ["RunRecord", "StudyReport", "safe_name", "study_plots", "by_system", "pyplot", "finish_grid", "CSS",
           "write_report", "write_junit"]


@dataclass(frozen=True)
class RunRecord:
    scenario: ScenarioBase
    result: RunResult
    checks: tuple[CheckResult, ...]

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)


@dataclass
class StudyReport:
    """Everything a report shows."""

    name: str
    description: str = ""
    runs: list[RunRecord] = field(default_factory=list)
    figures: list[tuple[str, Path]] = field(default_factory=list)     #: (caption, PNG file)
    tables: list[tuple[str, object]] = field(default_factory=list)    #: (caption, DataFrame)
    notes: list[str] = field(default_factory=list)
    thresholds: dict = field(default_factory=dict)
    #: files the report folder keeps beside its own (the paper's figures, CSV tables and JSON):
    #: copied into the staged folder, since the folder is replaced as a whole
    attachments: list[Path] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.runs)

    def to_dataframe(self):
        import pandas as pd

        rows = []
        for r in self.runs:
            for c in r.checks:
                rows.append({"run": r.scenario.name, "check": c.name, "verdict": c.verdict, "metric": c.metric,
                             "threshold": c.threshold, "where": c.where, "message": c.message})
        return pd.DataFrame(rows)


def safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=-]+", "_", name).strip("_") or "run"


def _png_data_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode()


def _fig_to_file(fig, path: Path) -> Path:
    fig.savefig(path, dpi=100)
    return path


def study_plots(rep: StudyReport, out: Path, max_runs: int = 12) -> list[tuple[str, Path]]:
    """The plots of each system in the study (its ``plots``), over its first ``max_runs`` runs."""
    figs = []
    for sys_, recs in by_system([r for r in rep.runs if len(r.result.t) > 1]):
        figs += sys_.plots(recs[:max_runs], out)
    return figs


def by_system(records) -> list[tuple]:
    """``records`` grouped by their scenario's system, in order of appearance: [(System, records)]."""
    from . import system as systems

    groups: dict[str, list[RunRecord]] = {}
    for r in records:
        groups.setdefault(systems.of(r.scenario).name, []).append(r)
    return [(systems.get(name), recs) for name, recs in groups.items()]


def pyplot():
    """matplotlib's pyplot on the Agg backend (reports are written without a display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def finish_grid(plt, fig, axes, titles, path: Path) -> Path:
    """Titles, time axes and grids of a 2×2 signal figure (zero line on the force plot), saved."""
    for ax, t in zip(axes.ravel(), titles):
        ax.set_title(t)
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
    axes[1, 0].axhline(0.0, color="r", lw=0.7)
    axes[0, 0].legend(fontsize=6)
    fig.tight_layout()
    _fig_to_file(fig, path)
    plt.close(fig)
    return path


CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;max-width:1200px;color:#222;padding:0 1em}
h1{margin-bottom:.2em} .sub{color:#555;margin-top:0}
table{border-collapse:collapse;margin:1em 0;font-size:13px}
th,td{border:1px solid #ccc;padding:4px 8px;text-align:left;vertical-align:top}
th{background:#f2f2f2} td.pass{background:#e3f6e3;color:#1a5d1a} td.fail{background:#fde2e2;color:#8b1a1a;font-weight:600}
.banner{padding:.8em 1em;border-radius:6px;font-size:1.2em;font-weight:600;margin:1em 0}
.banner.pass{background:#e3f6e3;color:#1a5d1a} .banner.fail{background:#fde2e2;color:#8b1a1a}
figure{margin:1.5em 0} figure img{max-width:100%;border:1px solid #ddd} figcaption{color:#444;font-size:14px}
code{background:#f5f5f5;padding:0 3px} .small{font-size:12px;color:#555}
"""


def _cell(c: CheckResult) -> str:
    tip = html.escape(f"{c.message} (metric {c.metric:.4g}, threshold {c.threshold:.4g}"
                      + (f", at t = {c.where:.4g} s)" if c.where is not None else ")"))
    return f'<td class="{c.verdict}" title="{tip}">{c.verdict}<br><span class="small">{c.metric:.3g}</span></td>'


def _table_html(df, max_rows: int = 200) -> str:
    return df.head(max_rows).to_html(index=False, float_format=lambda v: f"{v:.4g}", border=0)


def write_report(rep: StudyReport, out: Path) -> Path:
    """Write the report into ``out``; returns the path of ``index.html``.

    The report is built in a staging folder and swapped into place in one step
    (:func:`~harness.atomic.atomic_folder`): a process killed while writing leaves the
    previous report whole.
    """
    from .atomic import atomic_folder

    with atomic_folder(out) as stage:
        _write_report_files(rep, stage)
    return Path(out) / "index.html"


def _write_report_files(rep: StudyReport, out: Path) -> None:
    import shutil

    (out / "runs").mkdir(parents=True, exist_ok=True)
    for f in rep.attachments:
        shutil.copy2(f, out / Path(f).name)
    figures = list(rep.figures)
    figures = study_plots(rep, out) + figures
    # per-run data
    links = {}
    for rec in rep.runs:
        fname = f"runs/{safe_name(rec.scenario.name)}.csv"
        rec.result.to_dataframe().to_csv(out / fname, index=False)
        links[rec.scenario.name] = fname
    # summary.json
    summary = {
        "study": rep.name, "description": rep.description, "passed": rep.passed,
        "n_runs": len(rep.runs), "n_failed_runs": sum(not r.passed for r in rep.runs),
        "thresholds": {k: _num(v) for k, v in rep.thresholds.items()},
        "runs": [{"name": r.scenario.name, "status": r.result.status, "reason": r.result.reason,
                  "passed": r.passed, "wall_time_s": r.result.wall_time, "data": links[r.scenario.name],
                  "checks": [c.to_dict() for c in r.checks]} for r in rep.runs],
        "notes": rep.notes,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    write_junit(rep, out / "junit.xml")
    rep.to_dataframe().to_csv(out / "verdicts.csv", index=False)

    check_names = []
    for r in rep.runs:
        for c in r.checks:
            if c.name not in check_names:
                check_names.append(c.name)
    n_fail = sum(not r.passed for r in rep.runs)
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(rep.name)} — verification report</title>",
             f"<style>{CSS}</style></head><body>",
             f"<h1>{html.escape(rep.name)}</h1><p class='sub'>{html.escape(rep.description)}</p>",
             f"<div class='banner {'pass' if rep.passed else 'fail'}'>"
             f"{'PASS' if rep.passed else 'FAIL'}: {len(rep.runs) - n_fail} of {len(rep.runs)} runs pass every check</div>",
             "<h2>Verdicts</h2><table><tr><th>run</th>" + "".join(f"<th>{html.escape(n)}</th>" for n in check_names)
             + "<th>data</th></tr>"]
    for r in rep.runs:
        by = {c.name: c for c in r.checks}
        cells = "".join(_cell(by[n]) if n in by else "<td></td>" for n in check_names)
        parts.append(f"<tr><td>{html.escape(r.scenario.name)}</td>{cells}"
                     f"<td><a href='{links[r.scenario.name]}'>CSV</a></td></tr>")
    parts.append("</table>")
    parts.append("<p class='small'>Cells show the verdict and the metric; hover for the message, threshold and "
                 "where the worst value occurred.</p>")
    for sys_, recs in by_system(rep.runs):
        parts += [f"<p class='small'>{html.escape(n)}</p>" for n in sys_.notes(recs)]
    if rep.notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in rep.notes) + "</ul>")
    for caption, path in figures:
        parts.append(f"<figure><img alt='{html.escape(caption)}' src='{_png_data_uri(path)}'>"
                     f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    for caption, df in rep.tables:
        parts.append(f"<h3>{html.escape(caption)}</h3>{_table_html(df)}")
    reg = [(r, c) for r in rep.runs for c in r.checks if c.name == "regression" and c.details.get("signals")]
    if reg:
        parts.append("<h2>Regression against the baseline</h2><p class='small'>Every recorded signal against the "
                     "stored trajectory: tolerance tube (half-width w) and NRMSE.</p><table><tr><th>run</th>"
                     "<th>signal</th><th>verdict</th><th>max error</th><th>NRMSE</th><th>w</th>"
                     "<th>points outside</th><th>message</th></tr>")
        for r, c in reg:
            for sig in c.details["signals"]:
                v = "pass" if sig["passed"] else "fail"
                parts.append(f"<tr><td>{html.escape(r.scenario.name)}</td><td>{html.escape(sig['name'])}</td>"
                             f"<td class='{v}'>{v}</td><td>{sig['max_abs_error']:.3g}</td><td>{sig['nrmse']:.3g}</td>"
                             f"<td>{sig['width']:.3g}</td><td>{sig['n_outside']}</td><td>{html.escape(sig['message'])}</td></tr>")
        parts.append("</table>")
    failing = [r for r in rep.runs if not r.passed]
    parts.append(f"<h2>Failing runs ({len(failing)})</h2>")
    if failing:
        parts.append("<table><tr><th>run</th><th>failed checks</th><th>reason</th><th>data</th></tr>")
        for r in failing:
            bad = "; ".join(f"{c.name}: {c.message}" for c in r.checks if not c.passed)
            parts.append(f"<tr><td>{html.escape(r.scenario.name)}</td><td>{html.escape(bad)}</td>"
                         f"<td>{html.escape(r.result.reason)}</td><td><a href='{links[r.scenario.name]}'>CSV</a></td></tr>")
        parts.append("</table>")
    else:
        parts.append("<p>None.</p>")
    parts.append("<h2>Thresholds</h2><table><tr><th>name</th><th>value</th></tr>"
                 + "".join(f"<tr><td>{html.escape(k)}</td><td>{v:g}</td></tr>" for k, v in sorted(rep.thresholds.items()))
                 + "</table></body></html>")
    (out / "index.html").write_text("\n".join(parts), encoding="utf-8")


def write_junit(rep: StudyReport, path: Path) -> None:
    """One testcase per check per run, metrics as properties (JUnit/Surefire format)."""
    suites = ET.Element("testsuites", name=rep.name)
    def signals(c):
        return c.details.get("signals", []) if c.name == "regression" else []

    n_tests = sum(len(r.checks) + sum(len(signals(c)) for c in r.checks) for r in rep.runs)
    n_fail = sum(not c.passed for r in rep.runs for c in r.checks) + \
        sum(not s["passed"] for r in rep.runs for c in r.checks for s in signals(c))
    suites.set("tests", str(n_tests))
    suites.set("failures", str(n_fail))
    suites.set("errors", "0")
    for r in rep.runs:
        suite = ET.SubElement(suites, "testsuite", name=f"{rep.name}.{r.scenario.name}",
                              tests=str(len(r.checks) + sum(len(signals(c)) for c in r.checks)),
                              failures=str(sum(not c.passed for c in r.checks)
                                           + sum(not s["passed"] for c in r.checks for s in signals(c))),
                              errors="0", skipped="0", time=f"{r.result.wall_time:.3f}")
        props = ET.SubElement(suite, "properties")
        ET.SubElement(props, "property", name="status", value=r.result.status)
        for c in r.checks:
            for sig in c.details.get("signals", []) if c.name == "regression" else []:
                tc = ET.SubElement(suite, "testcase", classname=f"{rep.name}.{r.scenario.name}",
                                   name=f"regression[{sig['name']}]", time="0")
                tprops = ET.SubElement(tc, "properties")
                for k in ("max_abs_error", "nrmse", "width", "n_outside"):
                    ET.SubElement(tprops, "property", name=k, value=repr(float(sig[k])))
                if not sig["passed"]:
                    f = ET.SubElement(tc, "failure", message=sig["message"][:500], type="RegressionFailure")
                    f.text = sig["message"]
            tc = ET.SubElement(suite, "testcase", classname=f"{rep.name}.{r.scenario.name}", name=c.name, time="0")
            tprops = ET.SubElement(tc, "properties")
            for k, v in (("metric", c.metric), ("threshold", c.threshold), ("where", c.where)):
                ET.SubElement(tprops, "property", name=k, value="" if v is None else repr(float(v)))
            if not c.passed:
                f = ET.SubElement(tc, "failure", message=c.message[:500], type="VerificationFailure")
                f.text = c.message
    ET.indent(suites)
    path.write_bytes(ET.tostring(suites, encoding="UTF-8", xml_declaration=True))

"""Report of a Monte-Carlo study: pass fractions with Clopper-Pearson bounds, metric
distributions, initial states coloured by verdict, and the failing runs with a replay command."""
from __future__ import annotations

import math
import shlex
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from harness.base.atomic import atomic_files
from harness.base.pages import render, save_figure
from harness.report import exporters
from harness.report.junit import Case, Suite
from harness.report.verification import pyplot, verdict_counts
from harness.spec import registry as systems
from harness.studies.store import ResultStore, checks_of

if TYPE_CHECKING:
    import pandas as pd  # only for annotations: pandas loads where a table is made (0.5 s)

__all__ = ["clopper_pearson_upper", "write_mc_report"]


def clopper_pearson_upper(failures: int, n: int, confidence: float = 0.95) -> float:
    """One-sided upper confidence bound on a failure probability (exact binomial, Clopper–Pearson).

    The upper end of scipy's two-sided exact interval at confidence ``2 confidence − 1``
    (``scipy.stats.binomtest(...).proportion_ci(method="exact")``); 1 without runs.
    """
    from scipy.stats import binomtest

    if n == 0 or failures >= n:
        return 1.0
    return float(binomtest(failures, n).proportion_ci(2 * confidence - 1, method="exact").high)


def outcomes(res: pd.DataFrame, prefix: str = "") -> pd.Series:
    """Each row's outcome (pass, fail, inconclusive) of the check ``prefix`` (``"m1."``), or of the
    whole run (``""``); a store written before the three outcomes reads its pass flags."""
    import pandas as pd

    col, flag = f"{prefix}outcome", f"{prefix}pass" if prefix else "passed"
    old = res[flag].map(lambda v: "fail" if pd.isna(v) or not bool(v) else "pass") if flag in res else None
    if col in res:
        return res[col].where(res[col].notna(), old if old is not None else "fail")
    return old if old is not None else pd.Series(["fail"] * len(res), index=res.index)


def _plots(sys_, res, smp, out: Path) -> list[tuple[str, Path]]:
    """The distributions and initial-state scatter plots the system declares."""

    plt = pyplot()
    figs = []
    col = lambda name: np.asarray(res[name], dtype=float) if name in res else np.full(len(res), np.nan)
    series = [(title, c(res) if callable(c) else col(c), xlabel, logx) for title, c, xlabel, logx in sys_.mc_histograms]
    if series:
        fig, axes = plt.subplots(2, 2, figsize=(11, 7))
        for ax in axes.ravel()[len(series):]:
            ax.set_visible(False)
        for ax, (title, data, xlabel, logx) in zip(axes.ravel(), series):
            v = np.asarray(data, dtype=float)
            v = v[np.isfinite(v)]
            if logx:
                v = v[v > 0]
            if v.size:
                log_bins = logx and v.min() < v.max()
                bins = np.logspace(np.log10(v.min()), np.log10(v.max()) + 1e-9, 30) if log_bins else 30
                ax.hist(v, bins=bins, color="#4477aa")
                if logx:
                    ax.set_xscale("log")
            ax.set_title(title)
            ax.set_xlabel(xlabel)
            ax.set_ylabel("runs")
            ax.grid(True, alpha=0.3)
        fig.tight_layout()
        p = save_figure(fig, out / "mc_distributions.svg")
        plt.close(fig)
        figs.append(("Distributions over the runs: " + ", ".join(t for t, *_ in series), p))

    m = smp.merge(res[["run_id"]].assign(outcome=outcomes(res)), on="run_id", how="inner")
    kinds = (("pass", "#228833"), ("fail", "#cc3311"), ("inconclusive", "#ddaa33"))
    panels = [sc for sc in sys_.mc_scatter if sc[0] in m and sc[1] in m][:2]
    if panels:
        fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.2), squeeze=False)
        for ax, (xc, yc, xl, yl, title, yscale) in zip(axes[0], panels):
            for label, color in kinds:
                sel = m["outcome"] == label
                ax.scatter(m.loc[sel, xc], m.loc[sel, yc] * yscale, s=10, c=color, label=f"{label} ({int(sel.sum())})")
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
            ax.set_title(title)
            ax.grid(True, alpha=0.3)
        axes[0][0].legend()
        fig.tight_layout()
        p = save_figure(fig, out / "mc_initial_states.svg")
        plt.close(fig)
        figs.append(("Initial states coloured by verdict", p))
    energy = sys_.mc_energy
    if "h" in m and m["h"].nunique() > 1 and energy in m:
        fig, ax = plt.subplots(figsize=(6.5, 4))
        for label, color in kinds:
            sel = m["outcome"] == label
            ax.scatter(m.loc[sel, "h"] * 1e3, m.loc[sel, energy], s=10, c=color, label=label)
        ax.set_xscale("log")
        ax.set_xlabel("communication step h [ms]")
        ax.set_ylabel(f"{energy[:-1]}(0) [J]")
        ax.legend()
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title("verdict against the communication step")
        fig.tight_layout()
        p = save_figure(fig, out / "mc_step.svg")
        plt.close(fig)
        figs.append(("Verdict against the communication step", p))
    return figs


def write_mc_report(outcome) -> Path:
    """Write the study's report files beside its results store, each file replaced whole
    (:func:`~harness.base.atomic.atomic_files`); returns the path of ``index.html``."""

    store = ResultStore(outcome.folder / "results.sqlite")
    try:
        res = store.results()
        smp = store.samples()
    finally:
        store.close()
    with atomic_files(outcome.folder) as stage:
        _write_mc_files(outcome, res, smp, stage)
    return outcome.folder / "index.html"


def _write_mc_files(outcome, res, smp, out: Path) -> None:
    import pandas as pd

    spec = outcome.spec

    exporters.write("csv", smp, out / "samples.csv")
    exporters.write("csv", res, out / "results.csv")

    sys_ = systems.of(spec.base)
    names = checks_of(spec)
    n = len(res)
    table = []
    for c in names:
        if f"{c}.pass" not in res and f"{c}.outcome" not in res:
            continue
        o = outcomes(res, f"{c}.")
        fails, inc = int((o == "fail").sum()), int((o == "inconclusive").sum())
        table.append({"check": c, "runs": n, "pass": n - fails - inc,
                      "pass_fraction": (n - fails - inc) / n if n else 0.0,
                      "failures": fails, "inconclusive": inc, "failure_prob_upper_95": clopper_pearson_upper(fails, n),
                      "inconclusive_prob_upper_95": clopper_pearson_upper(inc, n)})
    run_outcome = outcomes(res) if n else pd.Series([], dtype=object)
    n_fail = int((run_outcome == "fail").sum())
    n_inc = int((run_outcome == "inconclusive").sum())
    summary = {"study": spec.name, "description": spec.description, "runs": n, "failed_runs": n_fail,
               "inconclusive_runs": n_inc, "passed_runs": n - n_fail - n_inc, "verdict": verdict_line(res, names),
               "fail_fraction": n_fail / n if n else 0.0, "max_fail_fraction": spec.max_fail_fraction,
               "inconclusive_fraction": n_inc / n if n else 0.0,
               "max_inconclusive_fraction": spec.max_inconclusive_fraction,
               "failure_prob_upper_95": clopper_pearson_upper(n_fail, n),
               "passed": outcome.passed, "seed": spec.seed, "r": spec.r, "delta": spec.delta,
               "wall_s": outcome.wall_s, "checks": table,
               "mean_run_wall_s": float(res["wall_s"].dropna().mean()) if n and "wall_s" in res else None}
    exporters.write("json", summary, out / "summary.json")
    exporters.write("junit", (spec.name, [Suite(spec.name, tuple(_junit_cases(spec.name, res, names)))]),
                    out / "junit.xml")
    figs = _plots(sys_, res, smp, out) if n else []
    failing = res[run_outcome != "pass"] if n else res
    study_file = spec.source or "STUDY.toml"
    sm = smp.set_index("run_id") if len(smp) else None
    rows = []
    for _, r in failing.head(200).iterrows():
        rid = int(r["run_id"])
        verdicts = outcomes(pd.DataFrame([r]), "")
        bad = "; ".join(f"{c} ({v}): {r.get(f'{c}.message', '')}" for c in names
                        for v in [outcomes(pd.DataFrame([r]), f"{c}.").iloc[0]]
                        if (f"{c}.pass" in r or f"{c}.outcome" in r) and v != "pass")
        init = ""
        if sm is not None and rid in sm.index:
            row = sm.loc[rid]
            init = ", ".join(f"{c} = {row[c]:.6g}" for c in sys_.mc_state if c in row)
        rows.append({"run_id": rid, "bad": bad, "init": init, "outcome": verdicts.iloc[0],
                     "replay": f"python -m harness replay {shlex.quote(study_file)} {rid}"})
    page = render("montecarlo.html", spec=spec, passed=outcome.passed, n=n, n_fail=n_fail, n_inc=n_inc,
                  verdict=summary["verdict"], table=table, figures=figs,
                  sampling=sys_.mc_text(spec), failing=rows, n_failing=len(failing))
    exporters.write("html", page, out / "index.html")


def verdict_line(res: pd.DataFrame, names) -> str:
    """``"38 pass, 2 fail: contact 2; 0 inconclusive"`` of a study's result rows."""

    if not len(res):
        return verdict_counts({"pass": 0, "fail": 0, "inconclusive": 0}, [])
    run = outcomes(res)
    per = {c: outcomes(res, f"{c}.") for c in names if f"{c}.pass" in res or f"{c}.outcome" in res}
    rows = range(len(res))
    return verdict_counts({k: int((run == k).sum()) for k in ("pass", "fail", "inconclusive")},
                          [[c for c, o in per.items() if o.iloc[i] == "fail"] for i in rows],
                          [[c for c, o in per.items() if o.iloc[i] == "inconclusive"] for i in rows])


def _junit_cases(name: str, res, checks) -> list[Case]:
    """One case per check per run (classname ``<study>.run<id>``), the metric as a property;
    an inconclusive check is a skipped case with its reason."""
    cases = []
    per = {c: outcomes(res, f"{c}.") for c in checks if f"{c}.pass" in res or f"{c}.outcome" in res}
    for i, (_, r) in enumerate(res.iterrows()):
        for c in checks:
            if c not in per:
                continue
            metric = r.get(f"{c}.metric")
            props = {} if metric is None or (isinstance(metric, float) and math.isnan(metric)) else \
                {"metric": repr(float(metric))}
            v, msg = per[c].iloc[i], str(r.get(f"{c}.message", ""))
            cases.append(Case(f"{name}.run{int(r['run_id'])}", c, properties=props,
                              failure=msg if v == "fail" else None, skipped=msg if v == "inconclusive" else None))
    return cases

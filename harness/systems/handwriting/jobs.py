"""The handwriting robot's parts of the main job: the paper's reproduction (informational) and
the default study, eq (5) with k = 15 from the CONVENTIONS posture (gating)."""
from __future__ import annotations

from harness.plugin import (
    Job,
    JobContext,
    Runner,
    StudyReport,
    check_folder,
    check_runs,
    load_all,
    thresholds_for,
    verify,
    write_marker,
    write_report,
)
from harness.systems.handwriting.paper import FIGURES, PAPER_FILES, reproduce

__all__ = ["JOBS", "paper", "default"]


def paper(ctx: JobContext) -> StudyReport:
    """Figs 5-8, Section 5 and the communication-step study, as a report of their own."""
    import pandas as pd

    paper_dir = ctx.reports / "paper"
    check_folder(paper_dir, "verify")             # the figures are written there before the report
    paper_dir.mkdir(parents=True, exist_ok=True)
    write_marker(paper_dir, "verify", "paper")
    summary, runs = reproduce(ctx.fmu_dir, paper_dir, ctx.scenarios)
    with Runner(ctx.fmu_dir) as runner:
        records = check_runs(runs, runner, ctx.overrides)
    st = summary["step_study"]
    rep = StudyReport(
        name="paper", description="Reproduction of Figs 5-8 and Section 5 (informational: its verdicts do not gate)",
        runs=records, thresholds=thresholds_for(None, ctx.overrides),
        figures=[(cap, paper_dir / f) for f, cap in FIGURES],
        attachments=[paper_dir / f for f in (*(f for f, _ in FIGURES), *PAPER_FILES)],
        tables=[("Communication-step study (errors against the continuous reference, 1 s)", pd.DataFrame(st["rows"])),
                ("k sweep", pd.DataFrame(summary["k_sweep"]["runs"])),
                ("Adaptive law", pd.DataFrame(summary["adaptive"]["runs"]))],
        notes=[f"Sampled loop linearised at the final equilibrium of k = 15: unstable above h = "
               f"{st['critical_step_ms']:.3f} ms; fastest pole {st['poles'][0][0]:.0f} 1/s.",
               "For the adaptive runs, E of eq (8) is not a Lyapunov function of the loop: gravity is "
               "compensated only through the estimate, so the identity of eq (7) does not hold; their "
               "lyapunov verdicts are informational. Their stability check linearises with Θ̂ frozen at its "
               "final value.",
               "Verdicts of this study do not gate the main job; k = 5 and 10 have not settled at 5 s and "
               "k = 30 makes λ dip below zero, which the contact check reports."])
    write_report(rep, paper_dir)
    return rep


def default(ctx: JobContext) -> StudyReport:
    """The gating study: eq (5), k = 15, from the CONVENTIONS posture."""
    return verify("default", load_all([ctx.scenarios / "handwriting_eq5.toml"]), ctx.fmu_dir, ctx.reports,
                  ctx.overrides)


JOBS = (
    Job("paper", paper, gates=False, order=10,
        informational="it reproduces the paper's runs as published: k = 5 and 10 have not settled at 5 s, "
                      "k = 30 makes lambda dip below zero and under the adaptive law lambda misses lambda_d; "
                      "each finding is in its report"),
    Job("default", default, order=20),
)

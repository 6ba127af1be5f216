"""The finger's part of the main job: the Section 3 study (gating)."""
from __future__ import annotations

from harness.plugin import Job, JobContext, StudyReport, load_all, verify

__all__ = ["JOBS", "finger"]


def finger(ctx: JobContext) -> StudyReport:
    """Eq (24) with β ∈ {0.5, 2} N/rad and θ_d = ±0.2 rad, and the stopping control of eq (29)."""
    return verify("finger", load_all([ctx.scenarios / f for f in ("finger_eq24.toml", "finger_eq29.toml")]),
                  ctx.fmu_dir, ctx.reports, ctx.overrides,
                  description="Section 3: posture control of the pivoted object, eq (24) with beta in {0.5, 2} "
                              "N/rad and theta_d = +-0.2 rad, and the stopping control of eq (29)")


JOBS = (Job("finger", finger, order=30),)

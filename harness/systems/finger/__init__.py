"""The 3-joint finger turning a pivoted object through a rolling contact (Section 3).

Model ``models/FingerObject.mo``; laws eqs (24) and (29); checks of :mod:`.checks`;
Monte-Carlo samples on Q = R = 0 with V(0) ≤ δ² (:mod:`.sampling`).
"""
from __future__ import annotations

from pathlib import Path

from harness.plugin import System, read_thresholds
from harness.systems.finger import checks, jobs, plots, sampling
from harness.systems.finger.fmus import CONTROLLER_FMUS, crosscheck_case
from harness.systems.finger.scenario import FingerScenario

SETS = {
    "theorem": "N_V(δ) ∩ N^M(r), Theorem 1's sets carried over to V of eq (27), around the reference state z⁰ "
               "(θ = θ_d, Y = 0, Q = R = 0, at rest): Q = R = 0, Q̇ = Ṙ = 0, "
               "V = ½q̇ᵀHq̇ + ½Iθ̇² + ½βlΔθ² + ½(f_d/r)Y² ≤ δ² and ½żᵀMż + ½ΔzᵀMΔz ≤ r², z = (q, θ), "
               "M = diag(H(q), I), Δz = z − z⁰, with δ = {delta:g} √J and r = {r:g} √J",
    "euclidean": "a Euclidean reading: (q, θ) within r = {r:g} rad of the base state, projected on Q = R = 0 "
                 "(eqs 15, 18), velocities with Q̇ = Ṙ = 0, V(0) of eq (27) ≤ δ², δ = {delta:g} √J",
}


__all__ = ["SETS", "SYSTEM"]


def _mc_text(spec) -> str:
    return "initial states in " + SETS[spec.set].format(r=spec.r, delta=spec.delta)


SYSTEM = System(
    name="finger",
    model="FingerObject",
    scenario=FingerScenario,
    checks=checks.CHECKS,
    thresholds=read_thresholds(Path(__file__).with_name("thresholds.toml")),
    model_file=Path(__file__).resolve().parents[3] / "models" / "FingerObject.mo",
    sample=sampling.sample,
    scenario_of=sampling.scenario_of,
    plots=plots.plots,
    notes=plots.notes,
    mc_histograms=(
        ("posture settle time (2 %)", "posture.settle_2pct_s", "settle time of θ (2 %) [s]", False),
        ("final angle error", "posture.theta_err", "final |θ − θ_d| [rad]", True),
        ("sampling work / dissipation", "lyapunov.S_over_D_max", "max S(t)/D(t): held input's work / dissipation",
         True),
        ("energy balance residual", "energy_balance.metric", "|ΔE_m − W_in + W_d − W_con| / largest term", True),
        ("friction needed", "friction.metric", "max |λ| / f", False)),
    mc_scatter=(("dz_norm", "V0", "‖(q, θ)(0) − (q⁰, θ⁰)‖ [rad]", "V(0) of eq (27) [J]",
                 "initial states with V(0) ≤ δ², on Q = R = 0", 1.0),
                ("theta0", "Y0", "θ(0) [rad]", "Y(0) [mm]", "initial object angle and contact position", 1e3)),
    mc_energy="V0",
    mc_state=tuple(f"q0_{j}" for j in (1, 2, 3)) + tuple(f"qd0_{j}" for j in (1, 2, 3)) + ("theta0", "thetad0"),
    mc_text=_mc_text,
    controller_fmus=CONTROLLER_FMUS,
    crosscheck=crosscheck_case,
    every_step=("f",),                 # the contact check's sign condition, at every step
    sets=SETS,
    jobs=jobs.JOBS,
)

"""The 4-joint handwriting robot (Sections 2, 4, 5): the pen held on the paper by φ(q) = 0.

Model ``models/HandwritingRobot.mo``; laws eq (5) and eqs (36)-(37); checks of
:mod:`.checks`; Monte-Carlo samples in N_6(δ) ∩ N^8(r) (:mod:`.sampling`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from harness.plugin import System, read_thresholds
from harness.systems.handwriting import checks, jobs, plots, sampling
from harness.systems.handwriting.batch import BatchEq5
from harness.systems.handwriting.fmus import CONTROLLER_FMUS, crosscheck_case
from harness.systems.handwriting.scenario import Scenario

SETS = {
    "theorem": "N_6(δ) ∩ N^8(r) of Theorem 1 as eqs (11) and (13) write them, around the reference state "
               "(q⁰, 0) ∈ M1 nearest the base posture in the H-metric: φ(q) = 0, J_φ(q)q̇ = 0, "
               "E = ½q̇ᵀH(q)q̇ + ½ΔxᵀKΔx ≤ δ² and ½q̇ᵀH(q)q̇ + ½ΔqᵀH(q)Δq ≤ r², Δq = q − q⁰, "
               "with δ = {delta:g} √J and r = {r:g} √J",
    "euclidean": "a Euclidean reading (not the paper's): q within a joint-space ball of radius r = {r:g} rad around "
                 "the base posture, projected onto φ = 0, J_φ(q)q̇ = 0 and E(0) = ½q̇ᵀHq̇ + ½ΔxᵀKΔx ≤ δ² "
                 "with δ = {delta:g} √J",
}


__all__ = ["SETS", "SYSTEM"]


def _mc_text(spec) -> str:
    return "initial states in " + SETS[spec.set].format(r=spec.r, delta=spec.delta)


SYSTEM = System(
    name="handwriting",
    model="HandwritingRobot",
    scenario=Scenario,
    checks=checks.CHECKS,
    thresholds=read_thresholds(Path(__file__).with_name("thresholds.toml")),
    model_file=Path(__file__).resolve().parents[3] / "models" / "HandwritingRobot.mo",
    sample=sampling.sample,
    scenario_of=sampling.scenario_of,
    plots=plots.plots,
    notes=plots.notes,
    mc_histograms=(
        ("m1.settle_2pct_s", "m1.settle_2pct_s", "settle time (2 %) [s]", False),
        ("final position error",
         lambda res: np.hypot(np.asarray(res["m1.x_err"], float), np.asarray(res["m1.y_err"], float))
         if "m1.x_err" in res else np.full(len(res), np.nan), "final |x − x_d| [m]", True),
        ("sampling work / dissipation", "lyapunov.S_over_D_max", "max S(t)/D(t): held input's work / dissipation",
         True),
        ("energy balance residual", "energy_balance.metric", "|ΔE_m − W_in + W_d − W_con| / largest term", True),
        ("null-space share", "nullspace.metric", "∫‖(I − J⁺J)q̇‖ / ∫‖q̇‖", False)),
    mc_scatter=(("dq_norm", "E0", "‖q(0) − q⁰‖ [rad]", "E(0) [J]", "initial states in N_6(δ) ∩ N^8(r)", 1.0),
                ("q0_2", "q0_3", "q2(0) [rad]", "q3(0) [rad]", "initial joint angles (projected on φ = 0)", 1.0)),
    mc_energy="E0",
    mc_state=tuple(f"q0_{j}" for j in range(1, 5)) + tuple(f"qd0_{j}" for j in range(1, 5)),
    mc_text=_mc_text,
    batch=BatchEq5,
    batchable=sampling.batchable,
    controller_fmus=CONTROLLER_FMUS,
    crosscheck=crosscheck_case,
    every_step=("lambda",),            # the contact check's sign condition, at every step
    sets=SETS,
    jobs=jobs.JOBS,
    default_scenario="handwriting_eq5.toml",
)

"""Everything a system's author uses, in one place: a system (the bench's own under
``harness/systems/`` or a user's folder) imports from here and from :mod:`harness.checks`,
never from the layers' modules, so that the layers may move without breaking it.

=====================  ========================================================================
declaring a system     :class:`System`, :class:`ScenarioBase`, :class:`Check`
the law                :class:`Controller`, :class:`DampingWork`, :class:`RunResult`
schema types           ``FORBID``, ``Finite``, ``NonNeg``, ``Positive``, ``Vec2`` ... ``PosVec4``
controller FMUs        :class:`ControllerFMU`, :class:`Parameter`, :class:`Signal`
cross-check folders    :class:`CrossCheckCase`, :func:`constant_inputs`
Monte-Carlo samplers   :func:`draw_step`, :func:`ray_boundary`
report figures         :func:`pyplot`, :func:`finish_grid`, :func:`save_figure`, :func:`write_csv`
the main job's parts   :class:`Job`, :class:`JobContext`, :func:`verify`, :func:`check_runs`,
                       :func:`load_all`, :class:`StudyReport`, :func:`write_report`,
                       :func:`check_folder`, :func:`write_marker`
extra jobs             :class:`Runner`, :class:`Run`, :class:`Progress`, :func:`load_scenario`,
                       :func:`thresholds_for`, :func:`read_thresholds`, :func:`linearize`, :func:`critical_step`,
                       :func:`spectral_radius`
errors                 :class:`ScenarioError`
=====================  ========================================================================
"""
from __future__ import annotations

from harness.base.controller import Controller, DampingWork
from harness.base.csvout import write_csv
from harness.base.errors import ScenarioError
from harness.base.ownership import check_folder, write_marker
from harness.base.pages import save_figure
from harness.base.schema import FORBID, Finite, NonNeg, Positive, PosVec3, PosVec4, Vec2, Vec3, Vec4
from harness.checks import Check, read_thresholds, thresholds_for
from harness.report.verification import StudyReport, finish_grid, pyplot, write_report
from harness.sim.linearize import critical_step, linearize, spectral_radius
from harness.sim.result import RunResult
from harness.spec.registry import load_scenario
from harness.spec.scenario import ScenarioBase
from harness.spec.system import Job, JobContext, System
from harness.studies.montecarlo import draw_step, ray_boundary
from harness.studies.progress import Progress
from harness.studies.runner import Run, Runner
from harness.studies.verify import check_runs, load_all, verify
from harness.toolchain.crosscheck import CrossCheckCase, constant_inputs
from harness.toolchain.ctlspec import ControllerFMU, Parameter, Signal

__all__ = ["System", "ScenarioBase", "Check", "Controller", "DampingWork", "RunResult", "FORBID", "Finite", "NonNeg",
           "Positive", "PosVec3", "PosVec4", "Vec2", "Vec3", "Vec4", "ControllerFMU", "Parameter", "Signal",
           "CrossCheckCase", "constant_inputs", "draw_step", "ray_boundary", "pyplot", "finish_grid", "save_figure",
           "write_csv", "Runner", "Run", "Progress", "load_scenario", "thresholds_for", "read_thresholds", "linearize",
           "critical_step", "spectral_radius", "ScenarioError", "Job", "JobContext", "StudyReport", "write_report",
           "check_folder", "write_marker", "verify", "check_runs", "load_all"]

"""Systems as plug-ins: a plant and everything the bench needs to verify it.

A :class:`System` bundles a model (a Modelica file, or only a name when its FMU comes from
another tool), the scenario schema, the checks with the signals they read, the Monte-Carlo
sampler, the plots and the report notes. The core (:mod:`~harness.fmi.fmu`, :mod:`~harness.sim.cosim`,
:mod:`~harness.sim.batch`, :mod:`~harness.studies.runner`, :mod:`~harness.studies.montecarlo`, :mod:`~harness.checks`,
:mod:`~harness.report.verification`) asks the scenario's system and never which plant it is.

Systems are found in two ways:

- **entry points** of the group ``manifold_bench.systems`` (``[project.entry-points]`` of a
  package), each naming a :class:`System` object; the bench's own two are registered so;
- **a path**: a scenario's ``system`` key names a folder (with ``system.py`` or
  ``__init__.py``) or a ``.py`` file that defines ``SYSTEM``, relative to the scenario file.
  Such a module is imported once under a name derived from its path; worker processes (the
  sandbox, Dask workers) import it again from that path before they unpickle a task
  (:func:`preload`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Callable

from pydantic import ConfigDict, Field, with_config

from harness.base.schema import Threshold
from harness.spec.scenario import ScenarioBase

__all__ = ["System", "Job", "JobContext", "ENTRY_POINT_GROUP", "PATHS_ENV"]

ENTRY_POINT_GROUP = "manifold_bench.systems"
#: folders of systems loaded by path, for worker processes (os.pathsep-separated)
PATHS_ENV = "MANIFOLD_BENCH_SYSTEM_PATHS"


def _none(*_a: object, **_k: object) -> list:
    return []


@dataclass(frozen=True)
class JobContext:
    """What the main job (``python -m harness run``) gives each system's job."""

    fmu_dir: Path                     #: the built FMUs (``--out``)
    reports: Path                     #: the reports folder (``--reports``)
    scenarios: Path                   #: the scenario files (``--scenarios``)
    overrides: dict | None = None     #: ``--threshold`` values


@dataclass(frozen=True)
class Job:
    """A part of the main job that a system declares (its default study, a reproduction ...).

    ``run(context) -> StudyReport`` writes its report under ``context.reports`` and returns
    it; the main job prints its verdict line. A job that does not gate (``gates=False``) says
    why in ``informational``. Jobs run in ``order`` (then by system name).
    """

    name: str
    run: Callable[[JobContext], Any]
    gates: bool = True
    informational: str = ""
    order: int = 100


@with_config(ConfigDict(extra="forbid", arbitrary_types_allowed=True, revalidate_instances="always"))
@dataclass(frozen=True)
class System:
    """A plant and what the bench needs to verify it.

    Attributes
    ----------
    name : str
        Registry name (``"handwriting"``); scenario classes carry it as ``system``.
    model : str
        Model name: the Modelica model and the FMU's file stem (``fmus/fmi2/<model>.fmu``).
    scenario : type
        The scenario schema: a frozen dataclass deriving from
        :class:`harness.spec.scenario.ScenarioBase` whose ``system`` class variable is ``name``.
    checks : tuple of harness.checks.Check, or callable
        The system's checks, each declared once (:class:`harness.checks.Check`): the names a
        run gets and the order they run in come from this list. Or, as before, a function
        ``checks(result, scenario, thresholds, linearizer) -> list[CheckResult]`` with
        ``check_names``.
    check_names : callable, optional
        ``check_names(scenario) -> tuple[str, ...]``: with a function as ``checks``, the checks
        a run of it gets, in report order.
    model_file : Path, optional
        The ``.mo`` file ``verify`` builds when no FMU is given.
    thresholds : dict
        Default thresholds of this system's checks (names ``<check>.<quantity>``), added to
        the shared ones of ``harness/thresholds.toml``.
    sample : callable, optional
        ``sample(spec, i) -> dict``: sample ``i`` of a Monte-Carlo study (a flat row, seeded
        by ``(spec.seed, i)``).
    scenario_of : callable, optional
        ``scenario_of(spec, row) -> scenario``: the run of a sample row.
    plots : callable
        ``plots(records, folder) -> [(caption, png)]`` for a study report.
    notes : callable
        ``notes(records) -> [str]``: what the report says about this system's checks.
    mc_histograms : tuple
        Distributions a Monte-Carlo report shows: ``(title, column, x label, log x)``, the
        column a result column (``"m1.settle_2pct_s"``) or a callable of the results table.
    mc_scatter : tuple
        Initial states coloured by verdict: ``(x column, y column, x label, y label, title,
        y scale)`` over the samples table, up to two panels.
    mc_energy : str
        The samples column holding the initial value of the Lyapunov-like function (plotted
        against the communication step when a study varies it).
    mc_state : tuple
        Sample columns that give a failing run's initial state in the report.
    mc_text : callable
        ``mc_text(spec) -> str``: how the study samples, in words, for its report.
    batch : callable, optional
        ``batch(scenarios) -> vectorised controller`` for lockstep runs
        (:func:`harness.sim.batch.simulate_batch`), or None.
    batchable : callable
        ``batchable(spec) -> bool``: whether a study's runs may go in lockstep.
    controller_fmus : tuple of harness.toolchain.ctlspec.ControllerFMU
        The system's laws as Co-Simulation FMUs (``build`` writes them next to the plant's;
        a scenario's ``controller_fmu`` runs one in the loop).
    crosscheck : callable, optional
        ``crosscheck() -> harness.toolchain.crosscheck.CrossCheckCase``: a driven open-loop run with its
        reference from an independent model, for the FMI cross-check folders ``build`` writes.
    every_step : tuple of str
        FMU outputs read at every communication step, not only at recorded samples, for
        the checks that need their true extremes (a contact force's sign):
        :meth:`harness.sim.cosim.RunResult.every_step`.
    sets : dict
        The neighbourhoods the sampler draws from, by the name a study's ``[sampling] set``
        gives (``"theorem"``, ``"euclidean"``), each with its statement in words and formulas
        for the report (``{r}`` and ``{delta}`` are filled in). Empty: the sampler has one.
    jobs : tuple of Job
        The system's parts of the main job (``python -m harness run``), e.g. its default study.
    default_scenario : str
        The scenario file (in ``--scenarios``) ``verify`` runs when given none.
    """

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z_][A-Za-z0-9_.-]*$")]
    model: Annotated[str, Field(min_length=1)]
    scenario: type[ScenarioBase]
    checks: Callable | tuple[Any, ...]
    check_names: Callable | None = None
    model_file: Path | None = None
    thresholds: dict[str, Threshold] = field(default_factory=dict)
    sample: Callable | None = None
    scenario_of: Callable | None = None
    plots: Callable = _none
    notes: Callable = _none
    mc_histograms: tuple[tuple[Any, ...], ...] = ()
    mc_scatter: tuple[tuple[Any, ...], ...] = ()
    mc_energy: str = ""
    mc_state: tuple[str, ...] = ()
    mc_text: Callable = lambda spec: ""
    batch: Callable | None = None
    batchable: Callable = lambda spec: False
    controller_fmus: tuple[Any, ...] = ()
    crosscheck: Callable | None = None
    every_step: tuple[str, ...] = ()
    sets: dict[str, Any] = field(default_factory=dict)
    jobs: tuple[Job, ...] = ()
    default_scenario: str = ""
    source: str = ""                  #: where it was found (entry point or path)

    def __post_init__(self) -> None:
        # the scenario class carries its system, so that nothing needs to look it up by name (the
        # registry sets the registered one; a copy made later with replace() does not take over)
        if self.scenario.__dict__.get("_SYSTEM") is None:
            type.__setattr__(self.scenario, "_SYSTEM", self)

"""Running scenarios: FMU instances are created once and reset between runs."""
from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from harness.base.controller import Controller
from harness.base.errors import BindingError, FMUError
from harness.checks import run_checks, with_linearised
from harness.fmi.fmu import FMU, Instance
from harness.sim.batch import simulate_batch
from harness.sim.cosim import Binding, Continuation, RunResult, bind, simulate_continuable
from harness.sim.linearize import linearize, linearize_cs, needs_cs_probing
from harness.spec import registry as systems
from harness.spec.scenario import ScenarioBase
from harness.toolchain import lawcache
from harness.toolchain.ctlspec import FMUController, controller_for, parameters_for, resolve

if TYPE_CHECKING:
    from harness.checks import CheckResult

log = logging.getLogger(__name__)
#: the reasons for an interpreted law already logged by this process (each is logged once)
_SAID: set[str] = set()


def _unsettled(checks: list[CheckResult]) -> bool:
    """Whether a convergence check of the run says it has not settled yet."""
    return any(c.details.get("settled") is False for c in checks)


__all__ = ["Run", "Runner"]


@dataclass(frozen=True)
class Run:
    """A scenario and what came of it."""

    scenario: ScenarioBase
    result: RunResult


class Runner:
    """Keeps one FMU instance per (model, FMI version, interface) and reuses it."""

    def __init__(self, fmu_dir: Path, on_run: Callable[[ScenarioBase, RunResult], None] | None = None,
                 watch: Callable[[ScenarioBase], Callable[[float], str]] | None = None) -> None:
        """``on_run(scenario, result)``, if given, is called after every run (progress);
        ``watch(scenario)``, if given, makes the watch of each run (its wall-clock limit and
        progress: :class:`~harness.studies.progress.RunWatch`)."""
        self.fmu_dir = Path(fmu_dir)
        self.on_run = on_run
        self.watch = watch
        self._fmus: dict[tuple, FMU] = {}
        self._instances: dict[tuple, Instance] = {}
        self._controllers: dict[tuple, FMUController] = {}
        self._agreed: dict[tuple, str] = {}     #: (law FMU, parameters, law, step) -> "" or what differs
        self.instantiations = 0     #: FMU instances created so far (reused across runs)
        #: the last run, when it can go on where it ended (run_checked continues it): (scenario, continuation)
        self._live: tuple[ScenarioBase, Continuation] | None = None
        #: whether run_checked continues a run that has not settled (False: it runs again from t = 0, as
        #: before; the numbers are the same to the bit)
        self.continue_runs = True

    def fmu(self, model: str, version: int) -> FMU:
        key = (model, version)
        if key not in self._fmus:
            self._fmus[key] = FMU(self.fmu_dir / f"fmi{version}" / f"{model}.fmu")
        return self._fmus[key]

    def fmu_of(self, s: ScenarioBase) -> FMU:
        """The plant of ``s``: its foreign ``fmu`` when it names one, else the built model."""
        if not s.fmu:
            return self.fmu(s.model, s.fmi_version)
        key = (str(Path(s.fmu).resolve()),)
        if key not in self._fmus:
            self._fmus[key] = FMU(s.fmu)
        return self._fmus[key]

    @staticmethod
    def _key(s: ScenarioBase, *rest: object) -> tuple:
        return (s.fmu or s.model, s.fmi_version, *rest)

    def instance(self, s: ScenarioBase) -> Instance:
        self._live = None            # whoever asks for the instance may change it: the last run cannot go on
        key = self._key(s, s.interface)
        if key not in self._instances:
            self._instances[key] = self.fmu_of(s).instantiate(s.interface, s.name)
            self.instantiations += 1
        return self._instances[key]

    def controller(self, s: ScenarioBase) -> Controller:
        """The scenario's controller FMU, or its Python law: compiled into C where it can be
        (:mod:`harness.toolchain.lawcache`, bit-identical), else interpreted (one instance per
        FMU, parameters per run)."""
        self._live = None            # the controller FMU's parameters may change: the last run cannot go on
        if not s.controller_fmu:
            ctl = self.compiled_controller(s)
            return ctl if ctl is not None else s.make_controller()

        spec, path = resolve(s, self.fmu_dir)
        key = (str(Path(path).resolve()),)
        ctl = self._controllers.get(key)
        if ctl is None:
            ctl = self._controllers[key] = controller_for(s, self.fmu_dir)
            self.instantiations += 1
        else:
            ctl.parameters = parameters_for(spec, s)
        return ctl

    def compiled_controller(self, s: ScenarioBase) -> FMUController | None:
        """The Python law of ``s`` compiled into a controller FMU and checked against the
        interpreted law to the bit, or None (the reason logged once per process)."""
        law, why = lawcache.compiled_law(s)
        ctl = None
        if law is not None:
            key = (str(law.path),)
            ctl = self._controllers.get(key)
            if ctl is None:
                py = s.make_controller()
                try:
                    ctl = FMUController(FMU(law.path), py.reads, py.writes, py.signal_names,
                                        parameters_for(law.spec, s), units=py.units)
                except (BindingError, FMUError) as exc:
                    why = f"the compiled law {law.spec.name} does not fit the Python law ({exc})"
                else:
                    self._controllers[key] = ctl
                    self.instantiations += 1
            if ctl is not None:
                params = parameters_for(law.spec, s)
                check = (key, repr(sorted(params.items())), repr(s.controller), s.step)
                if check not in self._agreed:
                    self._agreed[check] = lawcache.agreement(law, s, ctl)
                why = self._agreed[check]
                ctl.parameters = params
        if why:
            if why not in _SAID:
                _SAID.add(why)
                log.log(logging.DEBUG if why == lawcache.ASKED else logging.INFO,
                        "%s: the Python law runs interpreted: %s", s.name, why)
            return None
        return ctl

    def run(self, s: ScenarioBase, record: tuple[str, ...] | None = None) -> RunResult:

        controller = self.controller(s)
        fmu = self.fmu_of(s)
        binding: Binding = bind(fmu, controller, record, track=systems.of(s).every_step)
        r, live = simulate_continuable(
            self.instance(s), controller, binding, horizon=s.horizon, h=s.step, start_values=s.start_values(),
            tolerance=s.tolerance, record_every=s.record_every, bounds=s.run_bounds(binding.record_names),
            master=s.master, master_options=s.master_options, watch=self.watch(s) if self.watch is not None else None)
        self._live = (s, live) if live is not None else None
        if self.on_run is not None:
            self.on_run(s, r)
        return r

    def run_checked(self, s: ScenarioBase, th: dict, result: RunResult | None = None,
                    stability: bool = True) -> tuple[RunResult, list[CheckResult]]:
        """Run ``s`` (or take its ``result``), check it, and continue a run that has not settled.

        A run whose convergence check says it has not settled (``details["settled"]`` False:
        :func:`harness.checks.converges`) goes on over a longer horizon, up to the
        scenario's ``max_horizon`` (default 10 × horizon): to 1.2 × the projected settle
        time of its tail, or twice as long when there is no projection, at least 1.25 × as
        long, on whole recording intervals. A run of the C loop goes on from where it ended
        (:class:`~harness.sim.cosim.Continuation`: the FMI calls of a run made that long at
        once); any other is run again from t = 0 (deterministic in its step grid, so the
        samples it had come out again to the bit). Either way the checks see one run that
        simply extends. Returns the final run and its checks (stability on the final run only).
        """

        r = result if result is not None else self.run(s)
        checks = run_checks(r, s, th)           # the linearised checks once, on the final run
        # while the run goes on only the checks that decide it are judged (those that say whether it
        # settled), the whole set once on the final run: each check reads the run alone, so the results
        # are those of judging every check every time
        deciding = {c.name for c in checks if "settled" in c.details}
        H, H_max = s.horizon, s.max_horizon or 10.0 * s.horizon
        grid = s.step * s.record_every
        s_run = s
        while r.ok and H < H_max * (1 - 1e-12) and _unsettled(checks):
            proj = max((c.details.get("projected_settle_s", math.inf) for c in checks), default=math.inf)
            target = 1.2 * proj if math.isfinite(proj) else 2.0 * H
            target = max(target, 1.25 * H)
            H = min(H_max, math.ceil(target / grid - 1e-9) * grid)
            H = round(H / s.step) * s.step            # a whole number of steps
            s_prev, s_run = s_run, replace(s, horizon=H)
            live = self._live
            if self.continue_runs and live is not None and live[0] is s_prev and live[1].result is r:
                r, cont = live[1].extend(H, watch=self.watch(s_run) if self.watch is not None else None)
                self._live = (s_run, cont) if cont is not None else None
                if self.on_run is not None:
                    self.on_run(s_run, r)
            else:
                r = self.run(s_run)
            checks = run_checks(r, s_run, th, only=deciding)
        if s_run is not s:                      # it went on: the whole set on the final run
            checks = run_checks(r, s_run, th)
        if stability:
            checks = with_linearised(r, s_run, th, self.linearize, checks)
        return r, checks

    def linearize(self, s: ScenarioBase, controller: Controller, x: np.ndarray) -> Any:
        """Linearise the closed loop of ``s`` at state ``x`` on a cached ME instance (an FMU
        without ME and directional derivatives is probed through Co-Simulation instead)."""

        if needs_cs_probing(self.fmu_of(s)):
            key = self._key(s, "CS", "probe")
            if key not in self._instances:
                self._instances[key] = self.fmu_of(s).instantiate("CS", f"{s.model}-probe")
                self.instantiations += 1
            return linearize_cs(self.fmu_of(s), controller, x, s.start_values(), s.state_names(),
                                instance=self._instances[key])

        key = self._key(s, "ME")
        if key not in self._instances:
            self._instances[key] = self.fmu_of(s).instantiate("ME", f"{s.model}-linearize")
            self.instantiations += 1
        inst = self._instances[key]
        inst.reset()
        return linearize(self.fmu_of(s), controller, x, s.start_values(), instance=inst, state_names=s.state_names())

    def batch_instances(self, s: ScenarioBase, n: int) -> list[Instance]:
        """``n`` Co-Simulation instances of the scenario's FMU for lockstep runs (cached)."""
        out = []
        for i in range(n):
            key = self._key(s, "CS", "batch", i)
            if key not in self._instances:
                self._instances[key] = self.fmu_of(s).instantiate("CS", f"{s.model}-batch{i}")
                self.instantiations += 1
            out.append(self._instances[key])
        return out

    def run_batch(self, scenarios: list[ScenarioBase]) -> list[RunResult]:
        """Runs of one FMU in lockstep with the system's vectorised law (see :mod:`harness.sim.batch`)."""

        s0 = scenarios[0]
        self._live = None
        sys_ = systems.of(s0)
        if sys_.batch is None:
            raise ValueError(f"system {sys_.name!r} has no vectorised controller for lockstep batches")
        binding = bind(self.fmu_of(s0), s0.make_controller(), track=sys_.every_step)
        return simulate_batch(self.batch_instances(s0, len(scenarios)), binding, scenarios, sys_.batch(scenarios))

    def run_all(self, scenario: ScenarioBase) -> list[Run]:
        return [Run(s, self.run(s)) for s in scenario.expand()]

    def close(self) -> None:
        for ctl in self._controllers.values():
            ctl.close()
        self._controllers.clear()
        for inst in self._instances.values():
            inst.free()
        for f in self._fmus.values():
            f.close()
        self._instances.clear()
        self._fmus.clear()

    def __enter__(self) -> Runner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

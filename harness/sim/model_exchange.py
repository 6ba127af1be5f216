"""A Model Exchange plant under a co-simulation master: integrated between communication
points with its inputs held (:class:`MEStepper`)."""
from __future__ import annotations

import numpy as np

from harness.base.errors import FMUError
from harness.fmi.fmu import Instance
from harness.fmi.simulation import MEIntegrator

__all__ = ["MEStepper"]


class MEStepper:
    """Integrates a Model Exchange instance over one communication step, inputs held.

    FMPy's CVode with the FMU's events (:class:`~harness.fmi.simulation.MEIntegrator`); the
    integrator restarts at every communication point, where the held inputs jump. Discrete
    inputs are set in event mode, as the standard requires.
    """

    def __init__(self, instance: Instance, tolerance: float | None, write_vrs: list[int]) -> None:

        self.inst = instance
        # CVode's absolute tolerance is rtol x nominal; a hundredth of the FMI tolerance keeps the
        # restarted BDF (order 1 after each input jump) as accurate as the CS integrator
        self.integ = MEIntegrator(instance, 1e-2 * (tolerance or 1e-8))
        by_vr = {v.value_reference: v for v in instance.fmu.variables.values()}
        self.discrete = any(not by_vr[vr].continuous for vr in write_vrs)
        self._set = instance.setter(write_vrs)

    def set_inputs(self, u: np.ndarray) -> None:
        if self.discrete:
            self.integ.handle_event(lambda: self._set(u))
        else:
            self._set(u)

    def step(self, t: float, h: float) -> None:
        inst = self.inst
        self.integ.reset()
        reached = self.integ.advance(t + h)
        if inst.terminated:
            raise FMUError(f"FMU {inst.fmu.name!r} requested termination at t = {reached:.9g} s")

"""Controllers written against FMU inputs and outputs, by name.

A controller declares the FMU outputs it ``reads`` and the inputs it ``writes`` (with the
units it assumes); :mod:`harness.sim.cosim` binds those names to an FMU before the first step.
The controller is called as ``u = controller(t, y)`` with the measurements ``y`` in the
order of ``reads``, keeps its own state (an adaptive law integrates its estimate), and knows
nothing of FMI. A system's laws live in its folder (``harness/systems/*/controllers.py``).
"""
from __future__ import annotations

import abc

import numpy as np


class Controller(abc.ABC):
    """Base class: a sampled feedback law ``u = controller(t, y)``.

    Attributes
    ----------
    reads : tuple of str
        FMU outputs measured, in the order of ``y``.
    writes : tuple of str
        FMU inputs written, in the order of ``u``.
    units : dict
        Unit the controller assumes for each name it reads or writes.
    signal_names : tuple of str
        Controller-side signals recorded after every call (see :meth:`signals`).
    """

    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()
    units: dict[str, str] = {}
    signal_names: tuple[str, ...] = ()

    def reset(self) -> None:
        """Forget the state of the previous run."""

    def observe(self, t: float, y: np.ndarray, h: float) -> None:
        """Called once a communication step of length ``h`` is done (for integrators)."""

    @abc.abstractmethod
    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        """Inputs for the next communication step."""

    def signals(self) -> np.ndarray:
        """Values of :attr:`signal_names` after the last call."""
        return np.zeros(0)


class DampingWork:
    """Mixin: W_c = ∫ q̇ᵀ (c I) q̇ dt, the energy a damping feedback ``gains.c`` took out.

    Trapezoid per communication step; a system's Lyapunov check adds it to its Lyapunov-like
    function to test the energy identity. ``QD_SLICE`` locates q̇ in the measurements.
    """

    QD_SLICE: slice = slice(0, 0)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._w = 0.0
        self._p_last: float | None = None

    def _power(self, y: np.ndarray) -> float:
        return getattr(self, "gains").c * sum(v * v for v in y[self.QD_SLICE].tolist())

    def _start(self, y: np.ndarray) -> None:
        if self._p_last is None:
            self._p_last = self._power(y)

    def observe(self, t: float, y: np.ndarray, h: float) -> None:
        p = self._power(y)
        self._w += 0.5 * h * (p + (self._p_last if self._p_last is not None else p))
        self._p_last = p

    def signals(self) -> np.ndarray:
        return np.array([self._w])


__all__ = ["Controller", "DampingWork"]

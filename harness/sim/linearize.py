"""Linearisation of a closed loop at an equilibrium, continuous and sampled.

The plant's ``A = df/dx`` and ``B = df/du`` and the measurement map ``C = dy/dx`` come from
the FMU's directional derivatives (Model Exchange instance), or, for an FMU with neither Model
Exchange nor directional derivatives (e.g. a pythonfmu export), from :func:`linearize_cs`:
probing ``doStep`` from re-initialised states. The controller's
``K = du/dy`` from central differences of the control law. The continuous closed loop is a
python-control ``StateSpace``; the sampled loop (zero-order hold, step h) is
``x+ = (Φ + Γ K C) x`` with ``Φ = exp(A h)`` and ``Γ = ∫ exp(A s) ds B``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.base.controller import Controller
from harness.base.errors import BindingError
from harness.fmi.fmu import FMU

__all__ = ["Linearization", "linearize", "controller_gain", "spectral_radius", "critical_step",
           "needs_cs_probing", "linearize_cs"]


@dataclass(frozen=True)
class Linearization:
    """Plant and controller Jacobians at one operating point."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray         #: d(controller measurements)/dx
    K: np.ndarray         #: d(controller inputs)/d(measurements)
    x: np.ndarray         #: operating point (states)
    u: np.ndarray         #: operating point (inputs)
    state_names: tuple[str, ...]
    f: np.ndarray | None = None   #: the states' derivatives at (x, u): zero at an equilibrium

    @property
    def A_cl(self) -> np.ndarray:
        return self.A + self.B @ self.K @ self.C

    def state_space(self):
        """The continuous closed loop as a ``control.StateSpace`` (all states as outputs)."""
        import control

        n = self.A.shape[0]
        return control.ss(self.A_cl, np.zeros((n, 1)), np.eye(n), np.zeros((n, 1)))

    def sampled(self, h: float) -> np.ndarray:
        """Transition matrix of the sampled closed loop for communication step ``h``."""
        n, m = self.B.shape
        M = np.zeros((n + m, n + m))
        M[:n, :n] = self.A * h
        M[:n, n:] = self.B * h
        from scipy.linalg import expm

        E = expm(M)
        Phi, Gamma = E[:n, :n], E[:n, n:]
        return Phi + Gamma @ self.K @ self.C


def linearize(fmu: FMU, controller: Controller, x: np.ndarray, start_values: dict | None = None,
              eps: float = 1e-7, instance=None, state_names: tuple[str, ...] | None = None) -> Linearization:
    """Linearise plant (FMU, by directional derivatives) and controller at state ``x``.

    ``state_names``: the states ``x`` gives, a subset of the FMU's (default: all, in the
    order of its ModelStructure). The others keep their start values and are left out of
    the linearisation: they must not feed back into the named ones (e.g. the plant's work
    integrals W_in, ∫q̇ᵢ²dt, whose derivatives depend on the state but which no equation
    reads), so that the named states' poles are those of the whole loop minus their zero
    modes. ``instance``: a Model Exchange instance to reuse (reset by the caller); otherwise
    one is created and freed.
    """
    md = fmu.model_description
    ders = [d.variable for d in md.derivatives]
    states = [d.derivative for d in ders]
    all_names = tuple(s.name for s in states)
    names = all_names if state_names is None else tuple(state_names)
    missing = [n for n in names if n not in all_names]
    if missing:
        raise BindingError(f"FMU '{fmu.name}' has no continuous state named {', '.join(missing)}")
    pick = [all_names.index(n) for n in names]
    x_vr = [states[i].valueReference for i in pick]
    der_vr = [ders[i].valueReference for i in pick]
    u_vr = fmu.vrs(controller.writes)
    y_vr = fmu.vrs(controller.reads)
    own = instance is None
    inst = fmu.instantiate("ME", "linearize") if own else instance
    try:
        inst.setup(values=start_values)
        x_all = inst.states(len(all_names))
        x_all[pick] = np.asarray(x, dtype=float)
        inst.set_states(x_all)
        y = inst.get(y_vr)
        controller.reset()
        u = np.asarray(controller(0.0, y), dtype=float)
        inst.set(u_vr, u)
        f = inst.derivatives(len(all_names))[pick]
        n, m = len(x_vr), len(u_vr)
        A = np.column_stack([inst.directional_derivative(der_vr, [x_vr[j]], [1.0]) for j in range(n)])
        B = np.column_stack([inst.directional_derivative(der_vr, [u_vr[j]], [1.0]) for j in range(m)])
        C = np.column_stack([inst.directional_derivative(y_vr, [x_vr[j]], [1.0]) for j in range(n)])
    finally:
        if own:
            inst.free()
    return Linearization(A=A, B=B, C=C, K=controller_gain(controller, y, eps), x=np.asarray(x, float), u=u,
                         state_names=names, f=np.asarray(f, dtype=float))


def controller_gain(controller: Controller, y: np.ndarray, eps: float = 1e-7) -> np.ndarray:
    """K = du/dy of the control law at the measurements ``y`` (central differences, each from
    a freshly reset controller, so that its state does not enter)."""
    y = np.asarray(y, dtype=float)
    controller.reset()
    m = len(np.asarray(controller(0.0, y)))
    K = np.empty((m, len(y)))
    for j in range(len(y)):
        d = np.zeros(len(y))
        d[j] = eps * max(1.0, abs(y[j]))
        controller.reset()
        up = np.asarray(controller(0.0, y + d))
        controller.reset()
        um = np.asarray(controller(0.0, y - d))
        K[:, j] = (up - um) / (2 * d[j])
    controller.reset()
    return K


def spectral_radius(M: np.ndarray, exclude_unit: float = 1e-6) -> float:
    """Largest |eigenvalue| of M, leaving out eigenvalues within ``exclude_unit`` of 1
    (the directions along the equilibrium manifold M1)."""
    ev = np.linalg.eigvals(M)
    ev = ev[np.abs(ev - 1.0) > exclude_unit]
    return float(np.abs(ev).max()) if ev.size else 0.0


def critical_step(lin: Linearization, lo: float = 1e-5, hi: float = 5e-3, rel: float = 1e-3) -> float:
    """Smallest communication step at which the sampled loop has a mode outside the unit circle."""
    if spectral_radius(lin.sampled(hi)) <= 1.0:
        return float("inf")
    if spectral_radius(lin.sampled(lo)) > 1.0:
        return lo
    while hi - lo > rel * lo:
        mid = 0.5 * (lo + hi)
        if spectral_radius(lin.sampled(mid)) > 1.0:
            hi = mid
        else:
            lo = mid
    return hi


def needs_cs_probing(fmu: FMU) -> bool:
    """True when the FMU offers no Model Exchange interface with directional derivatives."""
    me = fmu.model_description.modelExchange
    return me is None or not getattr(me, "providesDirectionalDerivative", False)


def linearize_cs(fmu: FMU, controller: Controller, x: np.ndarray, start_values: dict | None,
                 state_names: tuple[str, ...], eps: float = 1e-5, delta: float = 1e-6,
                 instance=None) -> Linearization:
    """Linearise a Co-Simulation-only FMU at state ``x`` by probing.

    For each probe the FMU is initialised with the states (named ``state_names``, settable
    as start values) at ``x`` or ``x ± eps eᵢ``, the inputs are set, and two ``doStep`` of
    ``delta`` give f(x, u) ≈ (−3x + 4x(δ) − x(2δ)) / 2δ (second order in δ). A, B and
    C = dy/dx are then central differences in ``eps``: 2n + 2m + 2 probes in all, on one
    Co-Simulation instance (``instance``, or one created and freed here) reset between probes:
    some exporters' FMUs do not survive being instantiated again after an instance was freed
    (pythonfmu 0.7).
    """
    x = np.asarray(x, dtype=float)
    x_vr, u_vr, y_vr = fmu.vrs(state_names), fmu.vrs(controller.writes), fmu.vrs(controller.reads)
    base = dict(start_values or {})

    own = instance is None
    inst = fmu.instantiate("CS", "linearize-cs") if own else instance

    def probe(xp, u):
        inst.reset()
        inst.setup(values={**base, **dict(zip(state_names, map(float, xp)))})
        if u is not None:
            inst.set(u_vr, u)
        y = inst.get(y_vr)
        if u is None:
            return None, y
        inst.do_step(0.0, delta)
        x1 = inst.get(x_vr)
        inst.do_step(delta, delta)
        x2 = inst.get(x_vr)
        return (-3 * xp + 4 * x1 - x2) / (2 * delta), y

    try:
        return _probe_all(probe, controller, x, eps, state_names)
    finally:
        if own:
            inst.free()


def _probe_all(probe, controller, x, eps, state_names) -> Linearization:
    _, y0 = probe(x, None)
    controller.reset()
    u0 = np.asarray(controller(0.0, y0), dtype=float)
    n, m = len(x), len(u0)
    f0 = probe(x, u0)[0]
    A, C, B = np.empty((n, n)), np.empty((len(y0), n)), np.empty((n, m))
    for j in range(n):
        d = np.zeros(n)
        d[j] = eps
        fp, yp = probe(x + d, u0)
        fm, ym = probe(x - d, u0)
        A[:, j], C[:, j] = (fp - fm) / (2 * eps), (yp - ym) / (2 * eps)
    for j in range(m):
        d = np.zeros(m)
        d[j] = eps
        B[:, j] = (probe(x, u0 + d)[0] - probe(x, u0 - d)[0]) / (2 * eps)
    return Linearization(A=A, B=B, C=C, K=controller_gain(controller, y0), x=x, u=u0,
                         state_names=tuple(state_names), f=f0)

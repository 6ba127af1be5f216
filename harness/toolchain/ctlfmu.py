"""Controller laws as Co-Simulation FMUs, and controller FMUs in the closed loop.

A system declares its laws as :class:`ControllerFMU` records. The FMU's C code is generated
from the *same Python function* that the bench's Python law calls. That function is
evaluated once on CasADi symbols (``mt=casadi`` in place of :mod:`math`), and CasADi writes
the expression graph as C, which the bench's runtime (``harness/runtime``) wraps in FMI 2.0
and FMI 3.0 Co-Simulation. So the FMU and the Python law do the same floating-point
operations in the same order (:mod:`harness.toolchain.trace`): the closed loops are
bit-identical.

Why not Modelica? The law's integrators (Θ̂ of eq 37, the damping work W_c) are
discrete-time: trapezoid per communication step, as on a real controller and as the Python
law does. The Modelica path of the bench (pymoca) refuses discrete variables and ``when``.
Generating from the one nominal model also leaves no second copy of the law to drift.

Semantics of a sampled controller FMU (direct feedthrough):

- the outputs at a communication point t_k are ``law(y_k, I_k)``, with the inputs y_k the
  master set at t_k;
- each trapezoid integral is ``I_k = I_{k-1} + h/2 (r(y_{k-1}) + r(y_k))``, ``I_0`` a parameter,
  evaluated with the inputs of the current point;
- ``doStep(t_k, h)`` commits I_k and r(y_k); the next point's inputs give I_{k+1}.

This is the Python law's ``__call__``/``observe`` sequence under the bench's sample-and-hold
master, hence closed loops bit-identical to the Python law's (:class:`FMUController`).
"""
from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import numpy as np

from harness.base.errors import BuildError
from harness.toolchain.build import __version__, package_fmus
from harness.toolchain.ctlspec import (
    ControllerFMU,
    FMUController,
    Parameter,
    Signal,
    controller_fmu_path,
    controller_for,
    parameters_for,
    resolve,
)
from harness.toolchain.frontend import FlatModel, Variable
from harness.toolchain.symbolic import ExplicitModel
from harness.toolchain.trace import exact_trace

log = logging.getLogger(__name__)

__all__ = ["Signal", "Parameter", "ControllerFMU", "explicit_model", "build_controller", "FMUController",
           "controller_fmu_path", "build_system_controllers", "outputs_at_start", "resolve", "parameters_for",
           "controller_for"]


def explicit_model(spec: ControllerFMU):
    """The law as an :class:`~harness.toolchain.symbolic.ExplicitModel` with discrete states.

    No continuous states; outputs ``z = (u, I)``; discrete states
    ``d = (S, r_prev, h_last, started)`` with ``S`` the integrals at the last communication
    point and ``r_prev`` their integrands there.
    """
    with exact_trace():     # the C does each operation as the interpreted law does (bit-identical)
        return _explicit_model(spec)


def _explicit_model(spec: ControllerFMU):
    import casadi as ca

    y = {s.name: ca.SX.sym(s.name) for s in spec.inputs}
    p = {q.name: ca.SX.sym(q.name) for q in spec.parameters}
    I_sym = {s.name: ca.SX.sym(s.name) for s in spec.integrals}
    u, rates, I0 = spec.law(y, p, I_sym, ca)
    u, rates, I0 = list(u), list(rates), list(I0)
    nI = len(spec.integrals)
    if len(u) != len(spec.outputs) or len(rates) != nI or len(I0) != nI:
        raise ValueError(f"controller FMU {spec.name}: the law returned {len(u)} outputs, {len(rates)} "
                         f"integrands and {len(I0)} start values for {len(spec.outputs)} outputs and {nI} integrals")
    Iv = ca.vertcat(*I_sym.values()) if nI else ca.SX(0, 1)
    r = ca.vertcat(*rates) if nI else ca.SX(0, 1)
    if nI and ca.depends_on(r, Iv):
        raise ValueError(f"controller FMU {spec.name}: the integrands must not depend on the integrals")
    S = ca.SX.sym("S", nI)
    r_prev = ca.SX.sym("r_prev", nI)
    h_last = ca.SX.sym("h_last")
    started = ca.SX.sym("started")
    h = ca.SX.sym("h_step")
    S_eff = ca.vertcat(*[ca.if_else(started, S[i], I0[i]) for i in range(nI)]) if nI else ca.SX(0, 1)
    I_now = S_eff + 0.5 * h_last * (r_prev + r)        # trapezoid, as the Python law's observe()
    u_expr = ca.vertcat(*u)
    if nI:
        u_expr = ca.substitute(u_expr, Iv, I_now)
    z = ca.vertcat(u_expr, I_now)
    d = ca.vertcat(S, r_prev, h_last, started)
    d_next = ca.vertcat(I_now, r, h, ca.SX(1.0))
    t = ca.SX.sym("time")
    outs = spec.outputs + spec.integrals
    desc_hash = hashlib.sha256(repr((spec.name, spec.inputs, outs, spec.parameters, str(z), str(d_next))).encode())
    flat = FlatModel(
        name=spec.name, description=spec.description, source=Path(f"<controller {spec.name}>"),
        source_hash=desc_hash.hexdigest(), t=t, x=ca.SX(0, 1), dx=ca.SX(0, 1),
        z=ca.vertcat(*[ca.SX.sym(s.name) for s in outs]),
        u=ca.vertcat(*y.values()), p=ca.vertcat(*p.values()), residual=ca.SX(0, 1), calculated=ca.SX(0, 1),
        states=(),
        algebraics=tuple(Variable(s.name, "algebraic", unit=s.unit, description=s.description, is_output=True)
                         for s in outs),
        inputs=tuple(Variable(s.name, "input", unit=s.unit, description=s.description, start=float(s.start))
                     for s in spec.inputs),
        parameters=tuple(Variable(q.name, "parameter", unit=q.unit, description=q.description, start=q.value)
                         for q in spec.parameters),
        calculated_parameters=(),
        documentation=f"<p>Sampled controller: outputs with direct feedthrough of the inputs; "
                      f"integrals {', '.join(s.name for s in spec.integrals) or '(none)'} by the trapezoidal "
                      "rule per communication step.</p>")
    return ExplicitModel(flat=flat, xdot=ca.SX(0, 1), z=z, blocks=(), d=d, d_next=d_next, h_step=h,
                         d_start=(0.0,) * (2 * nI + 2))


def outputs_at_start(em: ExplicitModel) -> dict[str, float]:
    """The controller FMU's outputs at its inputs' and parameters' start values, as a master
    that reads them before its first exchange sees them."""
    import casadi as ca

    f = em.flat
    fn = ca.Function("z0", [f.t, f.u, f.p, em.d, em.h_step], [em.z])
    u0 = ca.DM([float(v.start or 0.0) for v in f.inputs])
    p0 = ca.DM([float(v.start or 0.0) for v in f.parameters])
    z0 = np.asarray(fn(0.0, u0, p0, ca.DM(list(em.d_start)), 0.0), dtype=float).ravel()
    return {v.name: float(x) for v, x in zip(f.algebraics, z0)}


def build_controller(spec: ControllerFMU, out_dir: Path, fmi_versions: tuple[int, ...] = (2, 3)) -> dict[int, Path]:
    """Write ``out_dir/fmi<N>/<spec.name>.fmu`` (Co-Simulation, C sources, x86_64-linux binary).

    Raises
    ------
    BuildError
        The law's outputs are not finite at the inputs' start values (a master may read them
        before its first exchange): the message names them and asks for start values at which
        the law is defined (:attr:`Signal.start`).
    """
    import casadi as ca

    em = explicit_model(spec)
    bad = {n: v for n, v in outputs_at_start(em).items() if not np.isfinite(v)}
    if bad:
        starts = ", ".join(f"{s.name} = {s.start:g}" for s in spec.inputs)
        raise BuildError(f"controller FMU {spec.name}: output(s) {', '.join(bad)} are not finite at the inputs' "
                         f"start values ({starts}); give the inputs start values at which the law is defined "
                         "(Signal(..., start=...), e.g. the plant's initial outputs)")
    tool = (f"manifold-stability bench {__version__} (controller FMU generated with CasADi "
            f"{getattr(ca, '__version__', '?')})")
    return package_fmus(em, out_dir, tool,
                        f"Generated from the bench's Python law by {tool}.", fmi_versions=fmi_versions,
                        model_exchange=False)


def build_system_controllers(systems, out_dir: Path) -> list[Path]:
    """Build the controller FMUs of ``systems`` (FMI 2 and 3) into ``out_dir``; returns the paths
    (each logged at info level)."""
    out = []
    for sys_ in systems:
        for spec in sys_.controller_fmus:
            for v, p in sorted(build_controller(spec, out_dir).items()):
                out.append(p)
                log.info("built %s (FMI %d.0, CS: controller %s of system %r)", p, v, spec.name, sys_.name)
    return out

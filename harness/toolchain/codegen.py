"""C code of an FMU: CasADi-generated model functions plus the model data header.

The generated functions (all with arguments ``t, x, u, p``):

``<model>_ode``
    ``der(x)``.
``<model>_jac``
    ``df/dx`` (dense, column-major) and ``df/dt``: the Jacobian used by the embedded
    integrator of ``doStep``.
``<model>_all``
    ``der(x)``, every algebraic variable and every calculated parameter.
``<model>_dd``
    ``d(der(x), z)/d(x, u)`` (dense): for ``GetDirectionalDerivative``.
``<model>_disc`` (only with discrete states ``d``)
    ``d`` after a communication step of size ``h`` (arguments ``t, x, u, p, d, h``).

The arguments also take the discrete states ``d`` (empty for a plant).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from harness.toolchain.symbolic import ExplicitModel

__all__ = ["Layout", "layout_of", "variables", "generate_sources", "quadrature_split", "dependencies",
           "initial_dependencies"]


@dataclass(frozen=True)
class Layout:
    """Value-reference layout of an FMU built by the bench."""

    n_p: int
    n_x: int
    n_u: int
    n_z: int
    n_cp: int
    n_d: int = 0               #: discrete states, after every declared variable (not in the modelDescription)

    @property
    def off_p(self) -> int:
        return 0

    @property
    def off_x(self) -> int:
        return self.n_p

    @property
    def off_dx(self) -> int:
        return self.off_x + self.n_x

    @property
    def off_u(self) -> int:
        return self.off_dx + self.n_x

    @property
    def off_z(self) -> int:
        return self.off_u + self.n_u

    @property
    def off_cp(self) -> int:
        return self.off_z + self.n_z

    @property
    def off_d(self) -> int:
        return self.off_cp + self.n_cp

    @property
    def n_vars(self) -> int:
        return self.off_d + self.n_d


def layout_of(em: ExplicitModel) -> Layout:
    f = em.flat
    return Layout(f.p.numel(), f.x.numel(), f.u.numel(), f.z.numel(), f.calculated.numel(), em.d.numel())


def variables(em: ExplicitModel):
    """``(value reference, Variable, kind)`` of every FMU variable, in value-reference order.

    kind: parameter, state, derivative (the Variable is its state), input, algebraic,
    calculated_parameter. The runtime's arrays and the modelDescription both follow it.
    """
    f = em.flat
    lay = layout_of(em)
    groups = ((lay.off_p, f.parameters, "parameter"), (lay.off_x, f.states, "state"),
              (lay.off_dx, f.states, "derivative"), (lay.off_u, f.inputs, "input"),
              (lay.off_z, f.algebraics, "algebraic"), (lay.off_cp, f.calculated_parameters, "calculated_parameter"))
    for off, vars_, kind in groups:
        for i, v in enumerate(vars_):
            yield off + i, v, kind


def _c_double(v: float) -> str:
    return repr(float(v)) if np.isfinite(v) else "0.0"


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def generate_sources(em: ExplicitModel, token: str, out_dir: Path) -> list[str]:
    """Write ``model_gen.c``, ``model_gen.h`` and ``model_data.h`` into ``out_dir``.

    Returns the names of the files written.
    """
    f = em.flat
    name = f.name
    args = em.args
    lay = layout_of(em)
    jac_x = ca.densify(ca.jacobian(em.xdot, f.x))
    dyn, quad = quadrature_split(em)
    jac_t = ca.densify(ca.jacobian(em.xdot, f.t))
    wz = ca.vertcat(em.xdot, em.z)
    dd = ca.densify(ca.jacobian(wz, ca.vertcat(f.x, f.u)))
    cp = f.calculated if f.calculated.numel() else ca.SX(0, 1)
    zx = [i for i, row in enumerate(_structure(em.z, f.u)) if not row] if em.z.numel() else []
    funcs = [
        ca.Function(f"{name}_ode", args, [ca.densify(em.xdot)]),
        ca.Function(f"{name}_jac", args, [jac_x, jac_t]),
        ca.Function(f"{name}_jt", args, [jac_t]),
        ca.Function(f"{name}_all", args, [ca.densify(em.xdot), ca.densify(em.z), ca.densify(cp)]),
        ca.Function(f"{name}_dd", args, [dd]),
    ]
    # each output of (t, x, p) alone as a function of its own: a read after a step evaluates only
    # what it reads (model_core.c, core_get)
    funcs += [ca.Function(f"{name}_zx{j}", args, [em.z[i]]) for j, i in enumerate(zx)]
    if lay.n_d:
        funcs.append(ca.Function(f"{name}_disc", args + [em.h_step], [ca.densify(em.d_next)]))
    gen = ca.CodeGenerator("model_gen.c", {"with_header": True, "casadi_real": "double",
                                           "casadi_int": "long long int", "verbose": False})
    for fn in funcs:
        gen.add(fn)
    out_dir.mkdir(parents=True, exist_ok=True)
    gen.generate(str(out_dir) + "/")

    all_vars = list(variables(em))
    starts = [(v.start or 0.0) if kind in ("parameter", "state", "input") else 0.0 for _, v, kind in all_vars]
    names = [f"der({v.name})" if kind == "derivative" else v.name for _, v, kind in all_vars]
    starts += [float(v) for v in em.d_start]
    names += [f"(discrete state {i + 1})" for i in range(lay.n_d)]
    nominals = [abs(v.nominal) if v.nominal else 1.0 for v in f.states]
    exp = f.experiment

    def arr(vals):
        return "{" + ", ".join(vals) + "}" if vals else "{0}"

    sz = {k: max(getattr(fn, f"sz_{k}")() for fn in funcs) for k in ("arg", "res", "iw", "w")}
    header = f"""/* Generated by the manifold-stability bench for model {name}. Do not edit. */
#ifndef BENCH_MODEL_DATA_H
#define BENCH_MODEL_DATA_H
#define MODEL_IDENTIFIER {name}
#define INSTANTIATION_TOKEN {_c_string(token)}
#define N_P {lay.n_p}
#define N_X {lay.n_x}
#define N_U {lay.n_u}
#define N_Z {lay.n_z}
#define N_CP {lay.n_cp}
#define N_D {lay.n_d}
#define N_XD {len(dyn)}
#define OFF_P {lay.off_p}
#define OFF_X {lay.off_x}
#define OFF_DX {lay.off_dx}
#define OFF_U {lay.off_u}
#define OFF_Z {lay.off_z}
#define OFF_CP {lay.off_cp}
#define OFF_D {lay.off_d}
#define N_VARS {lay.n_vars}
#define VR_TIME {lay.n_vars}
#define SZ_ARG {max(sz['arg'], 1)}
#define SZ_RES {max(sz['res'], 1)}
#define SZ_IW {max(sz['iw'], 1)}
#define SZ_W {max(sz['w'], 1)}
#define DEFAULT_TOLERANCE {_c_double(exp.get('Tolerance', 1e-6))}
#define DEFAULT_START_TIME {_c_double(exp.get('StartTime', 0.0))}
#define MODEL_ODE {name}_ode
#define MODEL_JAC {name}_jac
#define MODEL_JT {name}_jt
#define MODEL_ALL {name}_all
#define MODEL_DD {name}_dd
#define N_ZX {len(zx)}
{f"#define ZX_FUNCS {arr([f'{name}_zx{j}' for j in range(len(zx))])}" if zx else ""}
/* each output's index among the outputs of (t, x, p) alone, or -1 (it needs the whole model) */
static const int ZX_OF[{max(lay.n_z, 1)}] = {arr([str(zx.index(i)) if i in zx else "-1" for i in range(lay.n_z)])};
static const int ZX_IDX[{max(len(zx), 1)}] = {arr([str(i) for i in zx])};
{f"#define MODEL_DISC {name}_disc" if lay.n_d else ""}
static const double START_VALUES[{max(lay.n_vars, 1)}] = {arr([_c_double(v) for v in starts])};
static const double STATE_NOMINALS[{max(lay.n_x, 1)}] = {arr([_c_double(v) for v in nominals])};
/* states no derivative depends on (work integrals): the integrator solves for them by substitution */
static const int XD_IDX[{max(len(dyn), 1)}] = {arr([str(i) for i in dyn])};
static const int XQ_IDX[{max(len(quad), 1)}] = {arr([str(i) for i in quad])};
static const char *const VAR_NAMES[{max(lay.n_vars, 1)}] = {arr([_c_string(n) for n in names])};
#endif
"""
    (out_dir / "model_data.h").write_text(header)
    return ["model_gen.c", "model_gen.h", "model_data.h"]


def quadrature_split(em: ExplicitModel) -> tuple[list[int], list[int]]:
    """(dynamic, quadrature) state indices, 0-based.

    A quadrature state is one that no derivative depends on (its column of ``df/dx`` is
    structurally zero), such as the plants' work integrals ``W_in`` or ``qd2int``. The
    iteration matrix ``I - h J`` is then block lower triangular and the integrator factorises
    only its dynamic block.
    """
    f = em.flat
    nx = f.x.numel()
    sp = ca.jacobian(em.xdot, f.x).sparsity()
    used = set(sp.get_triplet()[1])
    return [j for j in range(nx) if j in used], [j for j in range(nx) if j not in used]


def _structure(expr: ca.SX, wrt: ca.SX) -> list[list[int]]:
    """For each element of ``expr``, the sorted indices of ``wrt`` it structurally depends on."""
    sp = ca.jacobian(expr, wrt).sparsity()
    rows: list[list[int]] = [[] for _ in range(sp.size1())]
    for r, c in zip(*sp.get_triplet()):
        rows[r].append(c)
    return [sorted(r) for r in rows]


def dependencies(em: ExplicitModel) -> tuple[list[list[int]], list[list[int]]]:
    """Structural dependencies of ``der(x)`` and ``z`` on ``(x, u)`` (0-based indices)."""
    f = em.flat
    rows = _structure(ca.vertcat(em.xdot, em.z), ca.vertcat(f.x, f.u))
    nx = f.x.numel()
    return rows[:nx], rows[nx:]


def initial_dependencies(em: ExplicitModel) -> tuple[list[list[int]], list[list[int]], list[list[int]]]:
    """Structural dependencies of ``der(x)``, ``z`` and the calculated parameters on the knowns of
    initialisation, ``(x, u, p)`` (0-based indices into that concatenation).

    The states start from ``initial="exact"`` values and the parameters are ``initial="exact"``,
    so with the inputs they are the knowns an ``InitialUnknown`` may depend on (FMI 2.0 §2.2.8,
    FMI 3.0 §2.4.8): listing them lets a master see that an output such as the pen position
    depends on the states only, not on the inputs, and find no algebraic loop.
    """
    f = em.flat
    cp = f.calculated if f.calculated.numel() else ca.SX(0, 1)
    rows = _structure(ca.vertcat(em.xdot, em.z, cp), ca.vertcat(f.x, f.u, f.p))
    nx, nz = f.x.numel(), em.z.numel()
    return rows[:nx], rows[nx:nx + nz], rows[nx + nz:]

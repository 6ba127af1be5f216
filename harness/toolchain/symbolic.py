"""Causalisation: from the implicit residual of a :class:`~harness.toolchain.frontend.FlatModel`
to an explicit ODE ``der(x) = f(t, x, u, p)`` with every algebraic variable as an
explicit function ``z = g(t, x, u, p)``.

The unknowns ``w = (der(x), z)`` are sorted into blocks with the Dulmage-Mendelsohn
block-triangular form of the incidence matrix (CasADi's ``Sparsity.btf``). Each block is
solved symbolically in order: a scalar block must be linear in its unknown; a larger block
(for a constrained mechanism: the accelerations and the constraint force) must be linear in
its unknowns and is solved with CasADi's symbolic linear solver. Nonlinear algebraic loops
are refused with the names of the variables in the loop.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from harness.base.errors import UnsupportedConstructError
from harness.toolchain.frontend import FlatModel

__all__ = ["ExplicitModel", "causalize"]


@dataclass(frozen=True)
class ExplicitModel:
    """The explicit form of a flat model.

    Attributes
    ----------
    flat : FlatModel
        The model it was derived from.
    xdot : casadi.SX
        ``der(x)`` as an expression of ``(t, x, u, p)``.
    z : casadi.SX
        Every algebraic variable as an expression of ``(t, x, u, p)``.
    blocks : tuple of tuple of str
        Names of the unknowns of each block, in solution order.
    d : casadi.SX
        Discrete (sampled) states, held between communication points; empty for a plant.
        A sampled controller keeps its integrators here (:mod:`harness.toolchain.ctlfmu`).
    d_next : casadi.SX
        ``d`` after a communication step, an expression of ``(t, x, u, p, d, h_step)``:
        the runtime evaluates it at the start of every ``doStep``.
    h_step : casadi.SX
        The symbol of the communication step size in ``d_next``.
    d_start : tuple of float
        Start values of ``d``.
    """

    flat: FlatModel
    xdot: ca.SX
    z: ca.SX
    blocks: tuple[tuple[str, ...], ...]
    d: ca.SX = ca.SX(0, 1)
    d_next: ca.SX = ca.SX(0, 1)
    h_step: ca.SX = ca.SX.sym("h_step")
    d_start: tuple[float, ...] = ()

    @property
    def args(self) -> list[ca.SX]:
        f = self.flat
        return [f.t, f.x, f.u, f.p, self.d]


def causalize(flat: FlatModel) -> ExplicitModel:
    """Solve the residual of ``flat`` for ``der(x)`` and the algebraic variables.

    Raises
    ------
    UnsupportedConstructError
        If the model is unbalanced, structurally singular, or has a nonlinear
        algebraic loop.
    """
    w = ca.vertcat(flat.dx, flat.z)
    names = [v.name for v in flat.states]
    names = [f"der({n})" for n in names] + [v.name for v in flat.algebraics]
    res = flat.residual
    n_eq, n_w = res.numel(), w.numel()
    src = flat.source
    if n_eq != n_w:
        raise UnsupportedConstructError(
            f"{src}: model {flat.name!r} is not balanced: {n_eq} scalar equations for "
            f"{n_w} unknowns ({flat.x.numel()} state derivatives, {flat.z.numel()} algebraic variables)")
    jac_sp = ca.jacobian(res, w).sparsity()
    if ca.sprank(jac_sp) < n_w:
        raise UnsupportedConstructError(
            f"{src}: model {flat.name!r} is structurally singular: some unknowns cannot be "
            "solved from the equations (a high-index DAE needs index reduction, which this "
            "front end does not do; write the constraint at acceleration level, e.g. Baumgarte)")
    nb, rowperm, colperm, rowblock, colblock, _, _ = jac_sp.btf()
    solved = ca.SX.zeros(n_w, 1)
    known_idx: list[int] = []
    blocks = []
    for b in range(nb):  # CasADi returns the blocks in solution (lower-triangular) order
        rows = list(rowperm[rowblock[b]:rowblock[b + 1]])
        cols = list(colperm[colblock[b]:colblock[b + 1]])
        wb = ca.vertcat(*[w[c] for c in cols])
        rb = ca.vertcat(*[res[r] for r in rows])
        if known_idx:
            wk = ca.vertcat(*[w[c] for c in known_idx])
            vk = ca.vertcat(*[solved[c] for c in known_idx])
            rb = ca.substitute(rb, wk, vk)
        A = ca.jacobian(rb, wb)
        if ca.depends_on(A, wb):
            loop = ", ".join(names[c] for c in cols)
            raise UnsupportedConstructError(
                f"{src}: nonlinear algebraic loop in {flat.name!r} involving {loop}; "
                "only linear algebraic blocks are supported")
        b0 = ca.substitute(rb, wb, ca.SX.zeros(wb.shape))
        if len(cols) == 1:
            sol = -b0 / A
        else:
            sol = -ca.solve(A, b0)
        for k, c in enumerate(cols):
            solved[c] = sol[k]
        known_idx.extend(cols)
        blocks.append(tuple(names[c] for c in cols))
    nx = flat.x.numel()
    xdot = solved[:nx]
    z = solved[nx:]
    if ca.depends_on(ca.vertcat(xdot, z), w):
        raise UnsupportedConstructError(f"{src}: causalisation of {flat.name!r} left unknowns unsolved")
    return ExplicitModel(flat=flat, xdot=xdot, z=z, blocks=tuple(blocks))

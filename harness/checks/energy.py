"""The plant's energy balance from its own work integrals: :func:`energy_balance`.
"""
from __future__ import annotations

import numpy as np

from harness.checks.core import CheckResult, _scale, _variation, _worst, balance_limit

__all__ = ["energy_balance"]


def energy_balance(t: np.ndarray, mechanical: np.ndarray, supplied: np.ndarray, dissipated: np.ndarray,
                   constraint_work: np.ndarray, th: dict, *, tolerance: float | None = None,
                   details: dict | None = None) -> CheckResult:
    """The plant's energy balance, for any input: E_m(t) − E_m(0) = W_in − W_d + W_con.

    A physics test of a plant FMU (ours or another tool's) from its own outputs: the
    mechanical energy E_m (kinetic plus potential) and the work integrals it integrates as
    states, so that nothing here depends on the communication step or the recording.

    Parameters
    ----------
    t : array
        Sample times.
    mechanical : array
        E_m(t), kinetic plus potential energy.
    supplied, dissipated, constraint_work : arrays
        ∫q̇ᵀu dt, ∫q̇ᵀC0q̇ dt and the work of the constraint forces (e.g. ∫λφ̇ dt), from t = 0.
    th : dict
        ``energy.balance_tol_factor``: the largest |residual| relative to the size of the
        terms, in units of the integrator's relative tolerance (:func:`balance_limit`).
    tolerance : float, optional
        The integrator's relative tolerance of the run (default :data:`DEFAULT_TOLERANCE`).

    Notes
    -----
    The size of the terms is the larger of their largest magnitude and the sum of their total
    variations (:func:`_variation`): a run where sampling pumps energy in and out has terms
    whose integration error grows with every swing, not with their final size.
    """
    dE = mechanical - mechanical[0]
    resid = dE - (supplied - dissipated + constraint_work)
    scale = max(_scale(dE, supplied, dissipated, constraint_work), _variation(dE, supplied, dissipated,
                                                                              constraint_work)) or 1.0
    j, rel = _worst(resid, scale)
    lim = balance_limit(th, "energy.balance_tol_factor", tolerance)
    return CheckResult("energy_balance", bool(rel <= lim), rel, lim, where=float(t[j]), criterion="balance",
                       message=f"ΔE_m = W_in − W_d + W_con to {rel:.3g} of the size of its terms ({scale:.3g} J; "
                               f"allowed {lim:.3g}); W_in {supplied[-1]:.4g} J, W_d {dissipated[-1]:.4g} J, "
                               f"W_con {constraint_work[-1]:.3g} J",
                       details={"residual_J": float(resid[j]), "scale_J": scale, "W_in_end": float(supplied[-1]),
                                "W_d_end": float(dissipated[-1]), "W_con_end": float(constraint_work[-1]),
                                **(details or {})})

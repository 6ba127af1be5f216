"""A Lyapunov-like function non-increasing, and the split of its change: :func:`lyapunov`,
:func:`lyapunov_split`.
"""
from __future__ import annotations

import numpy as np

from harness.checks.core import CheckResult, _decide, _not_positive, _rise, _scale, _variation, _worst, balance_limit

__all__ = ["lyapunov", "lyapunov_split"]


def lyapunov(t: np.ndarray, V: np.ndarray, dissipated: np.ndarray, th: dict, *, label: str = "V",
             sym: str = "V", note: str = "", details: dict | None = None) -> CheckResult:
    """``V`` positive and non-increasing, and its identity V(t) − V(0) + D(t) = 0 as a residual.

    Parameters
    ----------
    t, V : arrays
        Sample times and the Lyapunov-like function at them.
    dissipated : array
        D(t), the energy the system declares dissipated since t = 0 (e.g. ∫q̇ᵀCq̇ dt).
    th : dict
        ``lyapunov.max_rise_rel`` (largest rise V(t) − min_{s≤t} V(s)) and
        ``lyapunov.identity_residual_rel``, both relative to V(0).

    Returns
    -------
    CheckResult
        Criteria, in the order they decide: ``rise``, ``positive`` (V ≥ 0, V(0) > 0 unless
        at rest), ``identity``.
    """
    L0, k, rise_rel = _rise(V)
    j, res_rel = _worst(V - V[0] + dissipated, L0)
    neg = _not_positive(t, V, sym)
    lim_id = th["lyapunov.identity_residual_rel"]
    lim_rise = th["lyapunov.max_rise_rel"]
    return _decide("lyapunov", [("rise", rise_rel, lim_rise, rise_rel <= lim_rise)]
                   + ([("positive", float(np.min(V)), 0.0, False)] if neg else [])
                   + [("identity", res_rel, lim_id, res_rel <= lim_id)],
                   where=float(t[k]),
                   message=(neg + "; " if neg else "")
                   + f"max rise of {label} {rise_rel:.3g} {sym}(0), identity residual {res_rel:.3g} {sym}(0)" + note,
                   details={f"{sym}0": L0, f"{sym}_end": float(V[-1]), **(details or {}),
                            f"{sym}_min": float(np.min(V)), "rise_rel": rise_rel,
                            "identity_residual_rel": res_rel, "identity_residual_where": float(t[j]),
                            "identity_threshold": lim_id})


def lyapunov_split(t: np.ndarray, V: np.ndarray, dissipation: np.ndarray, sampling_work: np.ndarray,
                   constraint_work: np.ndarray, th: dict, *, model_work: np.ndarray | None = None,
                   tolerance: float | None = None, label: str = "V", sym: str = "V", note: str = "",
                   details: dict | None = None) -> CheckResult:
    """``V`` a Lyapunov function of the run: positive, non-increasing, its change split exactly
    into the flows that make it.

    V(t) − V(0) = −D(t) + S(t) + W_con(t) + G(t), with D the dissipation (∫q̇ᵀ(C + C0)q̇ dt),
    S = ∫q̇ᵀ(u_k − u(t)) dt the work of the held input against the continuous law (the effect
    of sampling), W_con the work of the constraint forces beyond the law's own (∫Δλφ̇ dt) and
    G the work of the law's model error (∫q̇ᵀ(ĝ − g) dt). Each term comes from the plant's
    work integrals and from functions of the state, not from a quadrature at the
    communication step, so the balance closes to the integrator's tolerance for any h.

    Parameters
    ----------
    t, V : arrays
        Sample times and the Lyapunov-like function at them.
    dissipation, sampling_work, constraint_work : arrays
        D(t), S(t), W_con(t) from t = 0.
    th : dict
        ``lyapunov.max_rise_rel``: the largest rise V(t) − min_{s≤t} V(s), relative to V(0);
        ``lyapunov.balance_tol_factor``: the largest |residual| of the split relative to the
        size of V(0) and the terms (:func:`energy_balance`'s scale), in units of the
        integrator's relative tolerance.
    model_work : array, optional
        G(t); zero when the law's model is the plant's.
    tolerance : float, optional
        The integrator's relative tolerance of the run.

    Returns
    -------
    CheckResult
        Criteria, in the order they decide: ``rise``, ``positive`` (V ≥ 0 at every sample,
        V(0) > 0 unless the run stays at rest), ``balance``; the metric and threshold are the
        deciding criterion's. ``details`` hold the balance residual, S and D at the end,
        ``S_over_D_end`` = S(T)/D(T) and ``S_over_D_max``, the largest S(t)/D(t) where D(t) is
        at least 1 % of D(T) (before that both are 0/0-like); both are NaN when D(T) ≤ 0.
    """
    G = np.zeros_like(V) if model_work is None else model_work
    L0, k, rise_rel = _rise(V)
    resid = (V - V[0]) - (-dissipation + sampling_work + constraint_work + G)
    scale = max(_scale(L0, dissipation, sampling_work, constraint_work, G),
                _variation(V, dissipation, sampling_work, constraint_work, G)) or 1.0
    j, bal = _worst(resid, scale)
    D_end, S_end = float(dissipation[-1]), float(sampling_work[-1])
    if D_end > 0:
        ratio_end = S_end / D_end
        grown = dissipation >= 0.01 * D_end
        ratio_max = float(np.max(sampling_work[grown] / dissipation[grown]))
        ratio_txt = f"S/D = {ratio_end:.3g}"
    else:
        ratio_end = ratio_max = float("nan")
        ratio_txt = "S/D undefined: D ≤ 0"
    lim_bal = balance_limit(th, "lyapunov.balance_tol_factor", tolerance)
    lim_rise = th["lyapunov.max_rise_rel"]
    neg = _not_positive(t, V, sym)
    crits = ([("rise", rise_rel, lim_rise, rise_rel <= lim_rise)]
             + ([("positive", float(np.min(V)), 0.0, False)] if neg else [])
             + [("balance", bal, lim_bal, bal <= lim_bal)])
    terms = (f"D = {D_end:.4g} J dissipated, S = {S_end:.3g} J sampling work, "
             f"W_con = {float(constraint_work[-1]):.3g} J"
             " constraint work" + (f", G = {float(G[-1]):.3g} J model-error work" if model_work is not None else ""))
    return _decide("lyapunov", crits, where=float(t[k]),
                   message=(neg + "; " if neg else "")
                   + f"max rise of {label} {rise_rel:.3g} {sym}(0); {sym}(T) − {sym}(0) = −D + S + W_con"
                   + (" + G" if model_work is not None else "") + f" with {terms} ({ratio_txt}), balance closed to "
                   f"{bal:.3g} (allowed {lim_bal:.3g})" + note,
                   details={f"{sym}0": L0, f"{sym}_end": float(V[-1]), f"{sym}_min": float(np.min(V)),
                            "rise_rel": rise_rel, **(details or {}),
                            "dissipation_end": D_end, "sampling_work_end": S_end,
                            "constraint_work_end": float(constraint_work[-1]), "model_work_end": float(G[-1]),
                            "S_over_D_end": ratio_end, "S_over_D_max": ratio_max,
                            "balance_rel": bal, "balance_where": float(t[j]), "balance_threshold": lim_bal})

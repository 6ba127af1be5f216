"""A signal's rate of change bounded over a run: :func:`rate_bounded`."""
from __future__ import annotations

import numpy as np

from harness.checks.core import CheckResult

__all__ = ["rate_bounded"]


def rate_bounded(t: np.ndarray, signals: dict[str, np.ndarray], limit: str, th: dict, *,
                 rates: dict[str, np.ndarray] | None = None, name: str = "rate", unit: str = "1/s") -> CheckResult:
    """max |dx/dt| of each signal against the threshold ``th[limit]`` (the largest decides).

    With ``rates`` (each signal's derivative as the plant outputs it, q̇ for q) the peak of
    |rate| over the samples decides. Without, the largest difference quotient |Δx/Δt| between
    consecutive samples: by the mean value theorem it never exceeds the true peak, so a quotient
    above the limit is a certain failure, and one below it is inconclusive (the rate may be
    higher between samples; give ``rates``).
    """
    lim = float(th[limit])
    exact = rates is not None
    if rates is not None:
        peak = {k: np.abs(np.asarray(rates[k], float)) for k in signals}
        tk = {k: np.asarray(t, float) for k in signals}
    else:
        dt = np.diff(np.asarray(t, float))
        peak = {k: np.abs(np.diff(np.asarray(v, float)) / dt) for k, v in signals.items()}
        tk = {k: np.asarray(t, float)[1:] for k in signals}
    worst_name = max(peak, key=lambda k: float(peak[k].max()) if len(peak[k]) else -np.inf)
    p = peak[worst_name]
    if not len(p):
        return CheckResult(name, False, float("nan"), lim, message="fewer than two samples: no rate",
                           inconclusive=True)
    k = int(np.argmax(p))
    value, where = float(p[k]), float(tk[worst_name][k])
    how = "|rate|" if exact else "|Δx/Δt| between samples"
    msg = f"max {how} of {worst_name} = {value:.3g} {unit} at t = {where:.4g} s (limit {lim:g})"
    details = {f"max_{n}": float(v.max()) for n, v in peak.items()}
    if value > lim or exact:
        return CheckResult(name, bool(value <= lim), value, lim, where=where, message=msg, details=details)
    return CheckResult(name, False, value, lim, where=where, inconclusive=True, details=details,
                       message=msg + "; between samples the rate may be higher: give the derivative signal")

"""Bounds over a run: :func:`bounded` (largest |residual|), :func:`stays_above` (a sign condition).
"""
from __future__ import annotations

import numpy as np

from harness.checks.core import CheckResult

__all__ = ["bounded", "stays_above"]


def bounded(t: np.ndarray, residuals: dict[str, np.ndarray], limit: str, th: dict, *, name: str = "constraint",
            unit: str = "m") -> CheckResult:
    """max |residual| over the run against the threshold ``limit`` (the largest of several decides)."""
    peak = {k: np.abs(v) for k, v in residuals.items()}
    worst = np.max(np.column_stack(list(peak.values())), axis=1)
    k = int(np.argmax(worst))
    lim = th[limit]
    msg = ", ".join(f"max |{n}| = {v.max():.3g} {unit}" for n, v in peak.items())
    details = {f"max_{n}": float(v.max()) for n, v in peak.items()} if len(peak) > 1 else {}
    return CheckResult(name, bool(worst[k] <= lim), float(worst[k]), lim, where=float(t[k]), message=msg,
                       details=details)


def stays_above(t: np.ndarray, signal: np.ndarray, lim: float, *, sym: str, what: str, unit: str = "N",
                name: str = "contact") -> CheckResult:
    """A signal that must stay above ``lim`` (a contact force): its minimum, and how long it was not.

    Give it the signal at every communication step (:meth:`~harness.sim.cosim.RunResult.every_step`)
    so that a dip between recorded samples is not missed; the time below counts each
    sample as held until the next one.
    """
    k = int(np.argmin(signal))
    below = signal <= lim
    t_below = float(np.diff(t, append=t[-1])[below].sum())
    ok = bool(signal[k] > lim)
    msg = (f"{sym} stays above {lim:g} {unit} (min {signal[k]:.4g} {unit})" if ok else
           f"{sym} <= {lim:g} {unit} for {t_below * 1e3:.3g} ms (min {signal[k]:.4g} {unit} at t = {t[k]:.4g} s): "
           f"{what}")
    return CheckResult(name, ok, float(signal[k]), lim, where=float(t[k]), message=msg,
                       details={"time_below_s": t_below,
                                "first_below_s": float(t[np.argmax(below)]) if below.any() else None,
                                "samples": len(t)})

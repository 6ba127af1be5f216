"""Trajectory comparison: tolerance tubes and NRMSE, as csv-compare and pyfunnel define them.

A tube around the reference curve y_ref(t): at each reference time the result must lie in
``[min y_ref - w, max y_ref + w]`` where the min and max run over ``[t - time_shift,
t + time_shift]`` and the half-width ``w = max(abs, rel · range(y_ref))`` (``rel`` relative
to the reference's range, csv-compare's convention; ``abs`` a floor for flat signals). The
result is linearly interpolated to the reference times. NRMSE is the root-mean-square error
divided by the reference's range (or by ``max(|y_ref|, abs)`` for a flat signal).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Tolerance", "SignalComparison", "compare_signal", "compare_table"]


@dataclass(frozen=True)
class Tolerance:
    """Half-width of a tube: ``max(abs, rel · range)``, widened by ``time_shift`` seconds along t."""

    abs: float = 1e-9
    rel: float = 1e-4
    time_shift: float = 0.0
    nrmse: float | None = None          #: also fail when the NRMSE exceeds this (None: report only)


@dataclass(frozen=True)
class SignalComparison:
    """One signal against its reference."""

    name: str
    passed: bool
    max_abs_error: float                #: max |y − y_ref| at the reference times
    max_violation: float                #: largest distance outside the tube (0 when inside)
    n_outside: int                      #: reference points where the result leaves the tube
    first_outside: float | None         #: first such time [s]
    nrmse: float
    width: float                        #: tube half-width w
    message: str = ""

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _windowed(t: np.ndarray, y: np.ndarray, shift: float, fn) -> np.ndarray:
    if shift <= 0:
        return y
    lo = np.searchsorted(t, t - shift, side="left")
    hi = np.searchsorted(t, t + shift, side="right")
    return np.array([fn(y[a:b]) for a, b in zip(lo, hi)])


def compare_signal(name: str, t_ref, y_ref, t, y, tol: Tolerance = Tolerance(),
                   time_resolution: float = 0.0) -> SignalComparison:
    """Compare ``y(t)`` with the reference ``y_ref(t_ref)`` (see the module docstring).

    ``time_resolution``: how far a reference time may lie from the true one because it was
    printed with few digits (half a unit of the last digit); the result covers the reference
    when it reaches its ends within it."""
    t_ref, y_ref = np.asarray(t_ref, float), np.asarray(y_ref, float)
    t, y = np.asarray(t, float), np.asarray(y, float)
    if len(t_ref) == 0 or len(t) == 0:
        return SignalComparison(name, False, np.inf, np.inf, len(t_ref), None, np.inf, 0.0, "no samples")
    slack0 = max(1e-12 * max(1, abs(t_ref[0])), time_resolution)
    slack1 = max(1e-9 * max(1.0, abs(t_ref[-1])), time_resolution)
    if t[0] > t_ref[0] + slack0 or t[-1] < t_ref[-1] - slack1:
        return SignalComparison(name, False, np.inf, np.inf, len(t_ref), float(t_ref[0]), np.inf, 0.0,
                                f"the result covers [{t[0]:.12g}, {t[-1]:.12g}] s, "
                                f"the reference [{t_ref[0]:.12g}, {t_ref[-1]:.12g}] s"
                                + (f" (its times to ±{time_resolution:.3g} s)" if time_resolution else ""))
    yi = y if (len(t) == len(t_ref) and np.array_equal(t, t_ref)) else np.interp(t_ref, t, y)
    span = float(np.max(y_ref) - np.min(y_ref))
    width = max(tol.abs, tol.rel * span)
    upper = _windowed(t_ref, y_ref, tol.time_shift, np.max) + width
    lower = _windowed(t_ref, y_ref, tol.time_shift, np.min) - width
    viol = np.maximum(yi - upper, lower - yi)
    bad = ~(viol <= 0)                              # NaN counts as outside
    err = np.abs(yi - y_ref)
    scale = span if span > 0 else max(float(np.max(np.abs(y_ref))), tol.abs)
    nrmse = float(np.sqrt(np.mean(err ** 2)) / scale) if scale > 0 else float(np.sqrt(np.mean(err ** 2)))
    n_out = int(bad.sum())
    passed = n_out == 0 and (tol.nrmse is None or nrmse <= tol.nrmse)
    first = float(t_ref[np.argmax(bad)]) if n_out else None
    msg = (f"{n_out} of {len(t_ref)} points outside the tube (w = {width:.3g}), first at t = {first:.6g} s, "
           f"worst {np.nanmax(viol):.3g} beyond it" if n_out else
           f"inside the tube (w = {width:.3g}); max error {np.max(err):.3g}")
    if n_out == 0 and not passed:
        msg += f"; NRMSE {nrmse:.3g} above {tol.nrmse:g}"
    return SignalComparison(name, passed, float(np.max(err)) if np.all(np.isfinite(err)) else np.inf,
                            float(np.nanmax(np.where(bad, np.abs(viol), 0.0))) if n_out else 0.0,
                            n_out, first, nrmse, width, msg)


def compare_table(t_ref, ref: dict, t, res, names, tol: Tolerance = Tolerance(),
                  time_resolution: float = 0.0) -> list[SignalComparison]:
    """Every signal of ``names``: ``ref[name]`` on ``t_ref`` against ``res[name]`` on ``t``."""
    out = []
    for n in names:
        try:
            y = res[n]
        except KeyError:
            out.append(SignalComparison(n, False, np.inf, np.inf, len(t_ref), None, np.inf, 0.0,
                                        "missing in the result"))
            continue
        out.append(compare_signal(n, t_ref, ref[n], t, y, tol, time_resolution))
    return out

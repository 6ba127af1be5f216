"""Trajectory comparison: tolerance tubes and NRMSE, as csv-compare and pyfunnel define them.

A tube around the reference curve y_ref(t): at each reference time the result must lie in
``[min y_ref - w, max y_ref + w]`` where the min and max run over ``[t - time_shift,
t + time_shift]`` and the half-width ``w = max(abs, rel · range(y_ref))`` (``rel`` relative
to the reference's range, csv-compare's convention; ``abs`` a floor for flat signals). The
result is linearly interpolated to the reference times. NRMSE is the root-mean-square error
divided by the reference's range (or by ``max(|y_ref|, abs)`` for a flat signal).

The FMI Cross-Check rules accept a result by a much wider band (:func:`compare_band`, the
validation the cross-check repository runs, FMPy's ``validate_signal``): the reference is
resampled to 1,000 points over its span, the band is its moving min and max over 20 of them
(2 % of the horizon) widened by 10 % of the reference's range (10 % of |y| for a constant
signal, 0.5 for a zero one), and a signal passes when at most 10 % of the result's samples
inside the span lie outside it. The bench's default tube (``rel = 1e-4``, no time shift, at
every reference point) is 1,000 times narrower and admits no outlier: it is meant for the
bench's own FMUs against their independent references, and fails a foreign result that is
right to 0.3 %; ``python -m harness crosscheck --criterion rules`` applies the rules'.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Tolerance", "SignalComparison", "compare_signal", "compare_band", "compare_table", "CRITERIA",
           "RULES_BAND"]

#: how a result is accepted: the bench's tube, or the FMI Cross-Check rules' band
CRITERIA = ("tube", "rules")
#: the cross-check rules' band: samples of the resampled reference, band width along time in
#: samples, half-width as a fraction of the range, the largest fraction of samples outside
RULES_BAND = {"num": 1000, "dx": 20, "dy": 0.1, "max_outside": 0.1}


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


def _uncovered(name: str, t_ref: np.ndarray, t: np.ndarray, time_resolution: float) -> SignalComparison | None:
    """The failed comparison of a result that does not cover the reference's span (or has no
    samples), or None."""
    if len(t_ref) == 0 or len(t) == 0:
        return SignalComparison(name, False, np.inf, np.inf, len(t_ref), None, np.inf, 0.0, "no samples")
    slack0 = max(1e-12 * max(1, abs(t_ref[0])), time_resolution)
    slack1 = max(1e-9 * max(1.0, abs(t_ref[-1])), time_resolution)
    if t[0] > t_ref[0] + slack0 or t[-1] < t_ref[-1] - slack1:
        return SignalComparison(name, False, np.inf, np.inf, len(t_ref), float(t_ref[0]), np.inf, 0.0,
                                f"the result covers [{t[0]:.12g}, {t[-1]:.12g}] s, "
                                f"the reference [{t_ref[0]:.12g}, {t_ref[-1]:.12g}] s"
                                + (f" (its times to ±{time_resolution:.3g} s)" if time_resolution else ""))
    return None


def compare_signal(name: str, t_ref, y_ref, t, y, tol: Tolerance = Tolerance(),
                   time_resolution: float = 0.0) -> SignalComparison:
    """Compare ``y(t)`` with the reference ``y_ref(t_ref)`` (see the module docstring).

    ``time_resolution``: how far a reference time may lie from the true one because it was
    printed with few digits (half a unit of the last digit); the result covers the reference
    when it reaches its ends within it."""
    t_ref, y_ref = np.asarray(t_ref, float), np.asarray(y_ref, float)
    t, y = np.asarray(t, float), np.asarray(y, float)
    uncovered = _uncovered(name, t_ref, t, time_resolution)
    if uncovered is not None:
        return uncovered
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


def compare_band(name: str, t_ref, y_ref, t, y, time_resolution: float = 0.0) -> SignalComparison:
    """Accept ``y(t)`` by the FMI Cross-Check rules' band around ``y_ref(t_ref)`` (module docstring).

    The coverage of the reference's span and the max error are those of :func:`compare_signal`;
    ``n_outside`` counts the result's samples outside the band and ``width`` is its half-width."""
    from fmpy.util import validate_signal

    t_ref, y_ref = np.array(t_ref, float), np.asarray(y_ref, float)
    t, y = np.asarray(t, float), np.asarray(y, float)
    uncovered = _uncovered(name, t_ref, t, time_resolution)
    if uncovered is not None:
        return uncovered
    tube = compare_signal(name, t_ref, y_ref, t, y, Tolerance(), time_resolution)    # its max error, NRMSE
    b = RULES_BAND
    if not np.all(np.isfinite(y)):
        return SignalComparison(name, False, np.inf, np.inf, int(np.sum(~np.isfinite(y))), None, np.inf, 0.0,
                                "non-finite values in the result")
    _, lo, hi, out = validate_signal(t, y, t_ref.copy(), y_ref, num=b["num"], dx=b["dx"], dy=b["dy"])
    n_out = int(np.sum(out))
    frac = n_out / float(len(out))
    lo_r, hi_r = float(np.min(y_ref)), float(np.max(y_ref))
    width = (0.5 if lo_r == 0 else abs(lo_r) * b["dy"]) if lo_r == hi_r else (hi_r - lo_r) * b["dy"]
    passed = frac <= b["max_outside"]
    first = float(t[np.argmax(out)]) if n_out else None
    msg = (f"{100 * frac:.3g} % of {len(out)} samples outside the cross-check rules' band (w = {width:.3g}, "
           f"at most {100 * b['max_outside']:g} %); max error {tube.max_abs_error:.3g}")
    return SignalComparison(name, passed, tube.max_abs_error, 0.0 if passed else frac, n_out, first, tube.nrmse,
                            width, msg)


def compare_table(t_ref, ref: dict, t, res, names, tol: Tolerance = Tolerance(),
                  time_resolution: float = 0.0, criterion: str = "tube") -> list[SignalComparison]:
    """Every signal of ``names``: ``ref[name]`` on ``t_ref`` against ``res[name]`` on ``t``, by the
    bench's tube ``tol`` or (``criterion="rules"``) by the cross-check rules' band."""
    if criterion not in CRITERIA:
        raise ValueError(f"unknown comparison criterion {criterion!r} ({' or '.join(CRITERIA)})")
    out = []
    for n in names:
        try:
            y = res[n]
        except KeyError:
            out.append(SignalComparison(n, False, np.inf, np.inf, len(t_ref), None, np.inf, 0.0,
                                        "missing in the result"))
            continue
        out.append(compare_signal(n, t_ref, ref[n], t, y, tol, time_resolution) if criterion == "tube"
                   else compare_band(n, t_ref, ref[n], t, y, time_resolution))
    return out

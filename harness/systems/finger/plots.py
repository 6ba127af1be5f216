"""Plots and report notes of the finger and the pivoted object."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from harness.plugin import finish_grid, pyplot
from harness.systems.finger.checks import finger_V

__all__ = ["plots", "notes"]


def plots(records, out: Path) -> list[tuple[str, Path]]:
    return [_finger_plots(pyplot(), records, out)]


def _finger_plots(plt, runs, out: Path) -> tuple[str, Path]:
    """θ, Y, f (with λ dashed) and V (eq 27) / V0 (eq 30) of the finger runs."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for rec in runs:
        r, s = rec.result, rec.scenario
        lab = s.name
        line, = axes[0, 0].plot(r.t, r["theta"], label=lab)
        if s.gains().beta:
            axes[0, 0].axhline(s.gains().theta_d, color=line.get_color(), lw=0.6, ls=":")
        axes[0, 1].plot(r.t, r["Y"] * 1e3, label=lab)
        axes[1, 0].plot(r.t, r["f"], color=line.get_color(), label=lab)
        axes[1, 0].plot(r.t, r["lambda"], color=line.get_color(), ls="--", lw=0.8)
        axes[1, 1].semilogy(r.t, np.maximum(finger_V(r, s), 1e-16), label=lab)
    path = finish_grid(plt, fig, axes, ("θ [rad] (dotted: θ_d)", "Y [mm]", "f [N] (dashed: λ [N])",
                                         "V of eq (27) / V0 of eq (30) [J]"), out / "finger_signals.svg")
    return ("Finger: object angle, contact position, contact forces and the Lyapunov-like function of each run",
            path)


def notes(records) -> list[str]:
    """The legend of the finger checks, and what V0 shows under eq (29)."""
    out = ["Finger (Section 3): lyapunov — V of eq (27), or V0 of eq (30) under eq (29), non-increasing with "
           "dV/dt = −q̇ᵀCq̇; posture — θ → θ_d, Y → 0, f → f_d (eq 24); rest — the object stops (eq 29); constraint — "
           "max |Q|, |R|; rolling — slip speed of the contact points, computed from the kinematics, not from R; "
           "contact — min f > 0 (the finger would lift off otherwise); friction — the friction coefficient "
           "max |λ|/f the rolling contact needs."]
    if any(r.scenario.gains().beta == 0 for r in records):
        out.append("Under the stopping control of eq (29), V0 of eq (30) has no term in θ: it is not positive definite "
                   "on the constraint manifold M4 of eq (28), so its decrease shows that the object comes to rest, "
                   "not that it reaches any particular angle.")
    return out

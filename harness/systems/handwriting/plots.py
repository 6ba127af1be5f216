"""Plots and report notes of the handwriting robot."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from harness.plugin import finish_grid, pyplot
from harness.systems.handwriting.checks import energy

__all__ = ["plots", "notes"]


def plots(records, out: Path) -> list[tuple[str, Path]]:
    """x − x_d, y − y_d, λ and E of eq (8) over time for the study's runs."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for rec in records:
        r, s = rec.result, rec.scenario
        g = s.gains()
        lab = s.name
        axes[0, 0].plot(r.t, r["x"] - g.x_d[0], label=lab)
        axes[0, 1].plot(r.t, r["y"] - g.x_d[1], label=lab)
        axes[1, 0].plot(r.t, r["lambda"], label=lab)
        axes[1, 1].semilogy(r.t, np.maximum(energy(r, s), 1e-16), label=lab)
    path = finish_grid(plt, fig, axes, ("x − x_d [m]", "y − y_d [m]", "λ [N]", "E of eq (8) [J]"),
                       out / "study_signals.svg")
    return [("Pen position error, constraint force and the Lyapunov-like function E of each run", path)]


def notes(records) -> list[str]:
    """The legend of the handwriting checks."""
    return ["Handwriting robot (Sections 2, 4, 5): run — reached the horizon; lyapunov — E of eq (8) non-increasing "
            "(max rise / E(0)), positive, and its change split exactly (eq 7); m1 — convergence to M1 (eq 10), runs "
            "continued up to max_horizon; constraint — max |φ|; contact — min λ > 0; nullspace — share and net drift "
            "of the joint path in the null space of [J_x; J_φ]; stability — poles of the loop linearised at the "
            "equilibrium nearest the final state. Inconclusive: the evidence cannot decide (the message says why)."]

"""Reproductions of the paper's handwriting results (Figs 5-8, Section 5) and the
communication-step study against the continuous-time reference.

``reproduce(fmu_dir, out_dir)`` writes PNG plots, per-run CSV data and summary tables.
"""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from harness.plugin import (
    Progress,
    Run,
    Runner,
    ScenarioBase,
    critical_step,
    linearize,
    load_scenario,
    save_figure,
    spectral_radius,
    thresholds_for,
    write_csv,
)
from harness.reference import handwriting as ref
from harness.systems.handwriting.checks import joints, lyapunov
from harness.systems.handwriting.kinematics import ArmModel
from harness.systems.handwriting.scenario import Scenario

STEPS_MS = (0.05, 0.1, 0.2, 0.25, 0.32, 0.4, 0.5, 1.0, 2.0)


__all__ = ["STEPS_MS", "nullspace_norms", "k_sweep", "adaptive", "step_study", "PAPER_FILES", "FIGURES",
           "reproduce"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def nullspace_norms(q: np.ndarray, model: ArmModel = ArmModel()) -> tuple[np.ndarray, np.ndarray]:
    """‖q‖² and ‖Δq‖² with Δq = (I − J⁺J) q (eq 32, Fig 8)."""
    dq = np.einsum("nij,nj->ni", model.nullspace_projector(q), q)
    return (q ** 2).sum(1), (dq ** 2).sum(1)


def _save_csv(run: Run, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_csv(run.result.to_dataframe(), path, index=False)


def _hw(s: ScenarioBase) -> Scenario:
    """A run's scenario, which here is always the handwriting robot's."""
    assert isinstance(s, Scenario), type(s)
    return s


def _load(path: Path) -> Scenario:
    return _hw(load_scenario(path))


def _label(s: Scenario) -> str:
    return s.name[s.name.find("[") + 1:-1] if "[" in s.name else s.name


def k_sweep(runner: Runner, scenario: Scenario, out: Path) -> tuple[dict, list[Run]]:
    """Figs 5-7 (x, y, λ for each k), Fig 8 (norms) and the pen's path."""
    plt = _plt()
    runs = runner.run_all(scenario)
    rows = []
    fig, axes = plt.subplots(3, 1, figsize=(7, 9), sharex=True)
    for run in runs:
        r, s = run.result, _hw(run.scenario)
        _save_csv(run, out / "data" / f"{s.name}.csv")
        xd, yd = s.target()
        for ax, key in zip(axes, ("x", "y", "lambda")):
            ax.plot(r.t, r[key], label=_label(s))
        rows.append({"run": s.name, "k": s.controller.k, "status": r.status, "reason": r.reason,
                     "x_err_end": float(r["x"][-1] - xd) if len(r.t) else None,
                     "y_err_end": float(r["y"][-1] - yd) if len(r.t) else None,
                     "lambda_end": float(r["lambda"][-1]) if len(r.t) else None,
                     "lambda_min": float(r["lambda"].min()) if len(r.t) else None,
                     "wall_s": round(r.wall_time, 3)})
    for ax, key, title in zip(axes, ("x", "y", "lambda"), ("Fig 5: x [m]", "Fig 6: y [m]", "Fig 7: λ [N]")):
        ax.set_ylabel(title)
        ax.grid(True, alpha=0.3)
    axes[0].axhline(_hw(runs[0].scenario).target()[0], color="k", lw=0.5, ls="--")
    axes[1].axhline(_hw(runs[0].scenario).target()[1], color="k", lw=0.5, ls="--")
    axes[2].axhline(_hw(runs[0].scenario).controller.lambda_d, color="k", lw=0.5, ls="--")
    axes[2].set_ylim(-0.5, 1.5)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    save_figure(fig, out / "fig5-7_x_y_lambda.svg")
    plt.close(fig)

    # Fig 8 and the pen path, for every k
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for run, row in zip(runs, rows):
        q, _ = joints(run.result)
        nq, ndq = nullspace_norms(q, _hw(run.scenario).arm_model())
        a1.plot(run.result.t, nq, label=f"‖q‖² {_label(_hw(run.scenario))}")
        a1.plot(run.result.t, ndq, ls="--", label=f"‖Δq‖² {_label(_hw(run.scenario))}")
        row["norm_q2_range"] = float(np.ptp(nq))
        row["norm_dq2_range"] = float(np.ptp(ndq))
        a2.plot(run.result["x"], run.result["y"], label=_label(_hw(run.scenario)))
    a1.set_xlabel("t [s]")
    a1.set_title("Fig 8: ‖q‖² and ‖Δq‖², Δq = (I − J⁺J) q")
    a1.legend(fontsize=6, ncol=2)
    a1.grid(True, alpha=0.3)
    xd, yd = _hw(runs[0].scenario).target()
    a2.plot([runs[0].result["x"][0]], [runs[0].result["y"][0]], "ko", label="start")
    a2.plot([xd], [yd], "k*", ms=10, label="x_d")
    a2.set_xlabel("x [m]")
    a2.set_ylabel("y [m]")
    a2.set_title("pen path on the paper")
    a2.axis("equal")
    a2.legend(fontsize=7)
    a2.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, out / "fig8_norms_and_pen_path.svg")
    plt.close(fig)
    return {"runs": rows}, runs


def adaptive(runner: Runner, scenario: Scenario, out: Path) -> tuple[dict, list[Run]]:
    """Section 5 from Θ̂(0) = 0 and 0.8 Θ: x, y, λ and Θ̂(t)."""
    plt = _plt()
    runs = runner.run_all(scenario)
    rows = []
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    theta = _hw(runs[0].scenario).arm_model().theta
    for run in runs:
        r, s = run.result, _hw(run.scenario)
        _save_csv(run, out / "data" / f"{s.name}.csv")
        xd, yd = s.target()
        lab = _label(s)
        axes[0, 0].plot(r.t, r["x"] - xd, label=f"x − x_d {lab}")
        axes[0, 0].plot(r.t, r["y"] - yd, ls="--", label=f"y − y_d {lab}")
        axes[0, 1].plot(r.t, r["lambda"], label=lab)
        for i in range(3):
            axes[1, i // 2 if i < 2 else 1].plot(r.t, r[f"theta_hat[{i + 1}]"] / theta[i],
                                                 label=f"Θ̂{i + 1}/Θ{i + 1} {lab}")
        rows.append({"run": s.name, "theta_hat0": s.gains().theta_hat0, "status": r.status, "reason": r.reason,
                     "x_err_end": float(r["x"][-1] - xd), "y_err_end": float(r["y"][-1] - yd),
                     "lambda_end": float(r["lambda"][-1]),
                     "theta_hat_end": [float(r[f"theta_hat[{i}]"][-1]) for i in (1, 2, 3)],
                     "theta": [float(v) for v in theta]})
    axes[0, 0].set_title("position error [m]")
    axes[0, 1].set_title("λ [N]")
    axes[0, 1].set_ylim(-0.5, 1.5)
    axes[0, 1].axhline(_hw(runs[0].scenario).controller.lambda_d, color="k", lw=0.5, ls="--")
    axes[1, 0].set_title("Θ̂1/Θ1, Θ̂2/Θ2 (eq 37)")
    axes[1, 1].set_title("Θ̂3/Θ3 (eq 37)")
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    save_figure(fig, out / "section5_adaptive.svg")
    plt.close(fig)
    return {"runs": rows}, runs


def step_study(runner: Runner, base: Scenario, out: Path, horizon: float = 1.0) -> dict:
    """Error of x, y, λ against the continuous reference for h in STEPS_MS, and the h at
    which the sampled damping feedback loses stability (linearised at the final equilibrium)."""

    plt = _plt()
    s0 = replace(base, horizon=horizon, record_every=1, sweep={})
    gains = s0.gains()
    t_ref = np.round(np.arange(0, horizon + 1e-12, 1e-3), 9)
    tr = ref.simulate_eq5(t_ref, k=gains.k, c=gains.c, lambda_d=gains.lambda_d, x_d=gains.x_d,
                          q0=np.asarray(s0.q0), qd0=np.asarray(s0.qd0))
    sig = tr.signals(u_of=lambda t, q, qd: ref.eq5_torque(q, qd, gains.k, gains.c, gains.lambda_d, gains.x_d))
    rows: list[dict[str, Any]] = []
    for h_ms in STEPS_MS:
        h = h_ms * 1e-3
        every = max(1, int(round(1e-3 / h)))
        s = replace(s0, step=h, record_every=every, name=f"{base.name}[h={h_ms:g}ms]")
        r = runner.run(s)
        row = {"h_ms": h_ms, "status": r.status, "reason": r.reason}
        if len(r.t) >= 2:      # the split of E's change, also over what a diverging run recorded
            lyap = lyapunov(r, s, thresholds_for(s))
            row.update({"E_rise_rel": lyap.metric, "sampling_work_J": lyap.details.get("sampling_work_end"),
                        "dissipation_J": lyap.details.get("dissipation_end"),
                        "S_over_D_end": lyap.details.get("S_over_D_end"),
                        "S_over_D_max": lyap.details.get("S_over_D_max")})
        on_grid = np.allclose(np.round(r.t, 9) * 1e3, np.round(np.round(r.t, 9) * 1e3))   # samples on the 1 ms grid
        if r.ok and on_grid:
            idx = np.searchsorted(t_ref, np.round(r.t, 9))
            late = r.t >= 0.05 - 1e-12
            row.update({"x_err": float(np.abs(r["x"] - sig["x"][idx]).max()),
                        "y_err": float(np.abs(r["y"] - sig["y"][idx]).max()),
                        "lambda_err_from_50ms": float(np.abs(r["lambda"][late] - sig["lambda"][idx][late]).max()),
                        "lambda_min": float(r["lambda"].min())})
        rows.append(row)
    # linearised sampled loop at the final equilibrium of the default run
    r_end = runner.run(replace(base, record_every=100, sweep={}))
    q, qd = joints(r_end)
    fmu = runner.fmu(base.model, base.fmi_version)
    lin = linearize(fmu, base.make_controller(), np.r_[q[-1], qd[-1]], base.start_values(),
                    state_names=base.state_names())
    poles = np.linalg.eigvals(lin.A_cl)
    h_crit = critical_step(lin)
    rho = {f"{h_ms:g}": spectral_radius(lin.sampled(h_ms * 1e-3)) for h_ms in STEPS_MS}

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    split = [r for r in rows                                             # "inf" is text
             if isinstance(r.get("S_over_D_max"), float) and np.isfinite(r["S_over_D_max"])]
    ax2.loglog([r["h_ms"] for r in split], [r["S_over_D_max"] for r in split], "o-",
               label="max S(t)/D(t): sampling work / dissipation")
    ax2.axhline(1.0, color="k", lw=0.8, ls=":", label="S = D: E no longer falls")
    ax2.axvline(h_crit * 1e3, color="r", ls="--", label=f"linearised sampled loop unstable above {h_crit * 1e3:.3f} ms")
    ax2.set_xlabel("communication step h [ms]")
    ax2.set_title("the work of the held input against the continuous law")
    ax2.legend(fontsize=7)
    ax2.grid(True, which="both", alpha=0.3)
    ok = [r for r in rows if "x_err" in r]
    for key, lab in (("x_err", "max |x − x_ref| [m]"), ("y_err", "max |y − y_ref| [m]"),
                     ("lambda_err_from_50ms", "max |λ − λ_ref| (t ≥ 50 ms) [N]")):
        ax.loglog([r["h_ms"] for r in ok], [r[key] for r in ok], "o-", label=lab)
    ax.axvline(h_crit * 1e3, color="r", ls="--", label=f"sampled loop unstable above {h_crit * 1e3:.3f} ms")
    ax.axhline(1e-5, color="k", lw=0.5, ls=":", label="1e-5 m")
    ax.set_xlabel("communication step h [ms]")
    ax.set_title(f"eq (5), k = {gains.k:g}: co-simulation vs continuous reference, {horizon:g} s")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    save_figure(fig, out / "communication_step_study.svg")
    plt.close(fig)
    return {"horizon_s": horizon, "rows": rows, "critical_step_ms": h_crit * 1e3,
            "spectral_radius": rho,
            "poles": [[float(p.real), float(p.imag)] for p in sorted(poles, key=lambda p: p.real)]}


#: the tables ``reproduce`` writes beside its figures
PAPER_FILES = ("k_sweep_summary.csv", "adaptive_summary.csv", "communication_step_study.csv", "paper_summary.json")

FIGURES = (
    ("fig5-7_x_y_lambda.svg", "Figs 5-7: x(t), y(t) and λ(t) under eq (5) for k = 5, 10, 15, 20, 30 N/m, c = 0.02"),
    ("fig8_norms_and_pen_path.svg", "Fig 8: ‖q‖² and ‖Δq‖² with Δq = (I − J⁺J) q, and the pen's path on the paper"),
    ("section5_adaptive.svg", "Section 5: adaptive gravity compensation (eqs 36-37) from Θ̂(0) = 0 and 0.8 Θ"),
    ("communication_step_study.svg",
     "Error of the co-simulation against the continuous-time reference vs the communication step"),
)


def reproduce(fmu_dir: Path, out_dir: Path, scenarios_dir: Path = Path("scenarios"),
              stream=None) -> tuple[dict, list[Run]]:
    """Run the paper's handwriting scenarios and write plots and tables into ``out_dir``.

    Returns the summary and the runs of the k sweep and the adaptive law. Progress (runs
    done of the total, elapsed, ETA) goes to ``stream`` (``sys.stderr``); the verdicts come
    later, so the lines do not count failures.
    """
    import pandas as pd

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = {}
    ks = _load(scenarios_dir / "handwriting_k_sweep.toml")
    ad = _load(scenarios_dir / "handwriting_adaptive.toml")
    total = len(ks.expand()) + len(ad.expand()) + len(STEPS_MS) + 1          # + the step study's final run
    progress = Progress(total, stream=stream, label="paper", verdicts=False)
    with Runner(fmu_dir, on_run=lambda s, r: progress.update(r.ok)) as runner:
        summary["k_sweep"], sweep_runs = k_sweep(runner, ks, out_dir)
        summary["adaptive"], adaptive_runs = adaptive(runner, ad, out_dir)
        summary["step_study"] = step_study(runner, _load(scenarios_dir / "handwriting_eq5.toml"), out_dir)
    write_csv(pd.DataFrame(summary["k_sweep"]["runs"]), out_dir / "k_sweep_summary.csv", index=False)
    write_csv(pd.DataFrame(summary["adaptive"]["runs"]), out_dir / "adaptive_summary.csv", index=False)
    write_csv(pd.DataFrame(summary["step_study"]["rows"]), out_dir / "communication_step_study.csv", index=False)
    (out_dir / "paper_summary.json").write_text(json.dumps(summary, indent=2))
    return summary, sweep_runs + adaptive_runs

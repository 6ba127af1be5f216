"""The third system, examples/planar_reach: a user's plant and law added without touching harness/.

- the core names no such system (``grep -ri planar harness/`` finds nothing);
- its Modelica plant agrees with an independent numpy/scipy model (H from centre-of-mass
  Jacobians, Coriolis terms from Christoffel symbols of a finite-difference ∂H/∂q);
- ``verify`` builds its FMU and passes; a check of it can fail (flipped damping, a tight
  threshold);
- its Monte-Carlo study runs on a local pool and on a real Dask cluster with the same results.
"""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import solve_ivp

from harness.checks import run_checks, thresholds_for
from harness.fmi.fmu import FMU
from harness.spec.registry import load_scenario
from harness.studies.montecarlo import load_study, run_study
from harness.studies.runner import Runner

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "planar_reach"


def test_the_core_names_no_planar_system():
    # the core knows nothing of the example (new-system writes a planar arm of its own, by template)
    hits = [str(p.relative_to(ROOT)) for p in (ROOT / "harness").rglob("*")
            if p.is_file() and p.suffix in (".py", ".toml", ".c", ".h")
            and any(w in p.read_text(errors="replace").lower() for w in ("planar_reach", "planarreach", "reach3"))]
    assert hits == []


@pytest.fixture(scope="module")
def reach_fmus(tmp_path_factory):
    from harness.toolchain.build import build_model

    out = tmp_path_factory.mktemp("reach_fmus")
    build_model(EXAMPLE / "PlanarReach.mo", out)
    return out


def _reference_rhs(arm, u_of):
    """q̈ = H⁻¹(u − C(q, q̇)q̇ − g(q)), C from Christoffel symbols of a central-difference ∂H/∂q."""
    def dH(q, eps=1e-6):
        out = np.empty((3, 3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = eps
            out[k] = (arm.inertia(q + e) - arm.inertia(q - e)) / (2 * eps)
        return out

    def f(t, z):
        q, qd = z[:3], z[3:]
        D = dH(q)                     # D[k, i, j] = ∂H_ij/∂q_k
        c = np.array([sum((D[k, i, j] - 0.5 * D[i, j, k]) * qd[j] * qd[k] for j in range(3) for k in range(3))
                      for i in range(3)])
        qdd = np.linalg.solve(arm.inertia(q), u_of(t) - c - arm.gravity(q))
        return np.r_[qd, qdd]
    return f


@pytest.mark.parametrize("version", [2, 3])
def test_plant_matches_the_independent_numpy_model(reach_fmus, version):
    from harness.spec.registry import load_path

    mod_arm = load_path(EXAMPLE).scenario("x").arm()
    rng = np.random.default_rng(7)
    U = rng.uniform(-3, 3, size=(20, 3))            # piecewise-constant torques, 20 pieces of 25 ms
    u_of = lambda t: U[min(int(t / 0.025), 19)]
    h, n = 0.005, 100
    with FMU(reach_fmus / f"fmi{version}" / "PlanarReach.fmu") as f:
        inst = f.instantiate("CS")
        try:
            inst.setup(tolerance=1e-10)
            vx = f.vrs(["q[1]", "q[2]", "q[3]", "qd[1]", "qd[2]", "qd[3]"])
            vo = f.vrs(["x", "y", "Ekin", "Epot"])
            vu = f.vrs(["u[1]", "u[2]", "u[3]"])
            X, O = [inst.get(vx)], [inst.get(vo)]
            for k in range(n):
                inst.set(vu, u_of(k * h))
                inst.do_step(k * h, h)
                X.append(inst.get(vx))
                O.append(inst.get(vo))
        finally:
            inst.free()
    X, O = np.array(X), np.array(O)
    z0 = np.r_[1.2, -0.9, -0.6, 0, 0, 0]
    t = np.arange(n + 1) * h
    ref = np.empty_like(X)
    ref[0] = z0
    for k in range(n):                                # the same zero-order hold, piece by piece
        sol = solve_ivp(_reference_rhs(mod_arm, lambda _t, u=u_of(k * h): u), (t[k], t[k + 1]), ref[k],
                        method="DOP853", rtol=1e-11, atol=1e-12)
        ref[k + 1] = sol.y[:, -1]
    scale = np.maximum(np.abs(ref).max(axis=0), 1e-3)
    assert float((np.abs(X - ref).max(axis=0) / scale).max()) < 1e-6
    tips = np.array([mod_arm.tip(z[:3]) for z in ref])
    assert np.abs(O[:, :2] - tips).max() < 1e-7
    ekin = np.array([0.5 * z[3:] @ mod_arm.inertia(z[:3]) @ z[3:] for z in ref])
    assert np.abs(O[:, 2] - ekin).max() < 1e-6 * max(1.0, ekin.max())


def _verify(*args, cwd=ROOT, timeout=600):
    return subprocess.run([sys.executable, "-m", "harness", "verify", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def test_verify_builds_and_passes(tmp_path):
    p = _verify(EXAMPLE / "reach.toml", "--study", "reach", "--out", tmp_path / "fmus", "--reports", tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "fmus" / "fmi2" / "PlanarReach.fmu").is_file()
    summary = json.loads((tmp_path / "reach" / "summary.json").read_text())
    checks = {c["name"]: c for c in summary["runs"][0]["checks"]}
    assert set(checks) == {"run", "energy_balance", "lyapunov", "reach", "nullspace", "speed", "stability"}
    assert all(c["verdict"] == "pass" for c in checks.values())
    # speed (the rate check this system declares): the largest |qd_i| of the recorded run
    run = pd.read_csv(next((tmp_path / "reach" / "runs").glob("*.csv")))
    peak = max(run[f"qd[{i}]"].abs().max() for i in (1, 2, 3))
    assert checks["speed"]["metric"] == pytest.approx(peak, rel=1e-12) and 0 < peak < 20.0
    assert checks["stability"]["details"]["zero_modes"] == 1            # the 1-D set of x = x_d at rest
    assert checks["nullspace"]["metric"] < 0.25
    # the same from another working directory: the scenario finds its system relative to itself
    p = _verify(EXAMPLE / "reach.toml", "--study", "reach2", "--no-build", "--out", tmp_path / "fmus",
                "--reports", tmp_path, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    # a threshold the run cannot meet fails the check: exit status 1 (a tight reach.x_err no longer does:
    # the run is continued until it settles to it, as converging runs are)
    p = _verify(EXAMPLE / "reach.toml", "--study", "tight", "--no-build", "--threshold",
                "energy.balance_tol_factor=1e-9", "--out", tmp_path / "fmus", "--reports", tmp_path)
    assert p.returncode == 1 and "energy_balance 1" in p.stderr, p.stderr


def test_flipped_damping_fails_lyapunov(reach_fmus):
    s = load_scenario(EXAMPLE / "reach.toml")
    s = replace(s, horizon=1.0, controller=replace(s.controller, fault="flip_damping"),
                bounds={"qd[3]": (-100.0, 100.0)})
    with Runner(reach_fmus) as rn:
        r = rn.run(s)
        checks = {c.name: c for c in run_checks(r, s, thresholds_for(s))}
    assert not checks["lyapunov"].passed and checks["lyapunov"].metric > 1e-3     # E rises


def test_monte_carlo_local_and_dask(reach_fmus, dask_cluster, tmp_path):
    spec = replace(load_study(EXAMPLE / "mc_reach.toml"), runs=4)
    spec = replace(spec, base=replace(spec.base, horizon=4.0))
    local = run_study(spec, reach_fmus, tmp_path / "local", workers=2)
    dask = run_study(spec, reach_fmus, tmp_path / "dask", scheduler=dask_cluster)
    a = pd.read_csv(local.folder / "results.csv").sort_values("run_id").reset_index(drop=True)
    b = pd.read_csv(dask.folder / "results.csv").sort_values("run_id").reset_index(drop=True)
    cols = [c for c in a.columns if c.endswith((".pass", ".metric")) or c in ("run_id", "status", "t_end")]
    assert len(a) == 4 and a["status"].eq("ok").all()
    pd.testing.assert_frame_equal(a[cols], b[cols])
    assert b["pid"].nunique() == 2                     # both Dask workers ran a sandbox
    assert (local.folder / "index.html").is_file() and "reach" in (local.folder / "index.html").read_text()


def _variant(tmp_path, name, *, horizon: float | None = None, controller: str = "") -> Path:
    """reach.toml with another horizon (never continued) and more [controller] lines, its
    system named by path."""
    text = (EXAMPLE / "reach.toml").read_text().replace('system = "."', f'system = "{EXAMPLE}"')
    text = text.replace('name = "planar_reach"', f'name = "{name}"')
    if horizon is not None:
        text = text.replace("horizon = 10.0", f"horizon = {horizon}\nmax_horizon = {horizon}")
    text = text.replace("[controller]\n", f"[controller]\n{controller}\n")
    out = tmp_path / f"{name}.toml"
    out.write_text(text)
    return out


def test_an_unstable_law_ends_at_the_default_divergence_bound(reach_fmus, tmp_path):
    # issue 29: an unstable variant printed nothing for 906 s; now the states' default bound
    # (±1e6, SI) stops it with the reason, and the report goes under the scenario's name
    sc = _variant(tmp_path, "unstable", horizon=2000.0, controller='fault = "flip_damping"')
    p = _verify(sc, "--no-build", "--out", reach_fmus, "--reports", tmp_path / "r", timeout=120)
    assert p.returncode == 1, p.stderr
    run = json.loads((tmp_path / "r" / "unstable" / "summary.json").read_text())["runs"][0]
    assert run["status"] == "failed" and "diverged (divergence_bound = 1e+06)" in run["reason"], run["reason"]
    assert float(run["reason"].split("at t = ")[1].split(" s")[0]) < 1.0


def test_a_long_run_shows_progress_and_ends_at_its_timeout(reach_fmus, tmp_path):
    sc = _variant(tmp_path, "long", horizon=1000.0)
    p = _verify(sc, "--no-build", "--out", reach_fmus, "--reports", tmp_path / "r", "--timeout", "7", timeout=120)
    assert p.returncode == 1, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("progress: long: t = ")]
    assert lines and "of 1000 s" in lines[0]                      # simulated time, at 5 s and every 5 s
    run = json.loads((tmp_path / "r" / "long" / "summary.json").read_text())["runs"][0]
    assert run["status"] == "failed" and run["reason"].startswith("wall-clock limit of 7 s reached at t = ")
    assert 0 < float(run["reason"].split("at t = ")[1].split(" s")[0]) < 1000


def test_an_unreachable_target_is_refused_in_one_line(tmp_path):
    sc = _variant(tmp_path, "far", controller="x_d = [0.9, 0.1]")
    p = _verify(sc, "--no-build", "--reports", tmp_path / "r", timeout=120)
    assert p.returncode == 2 and p.stderr.count("\n") == 1, p.stderr
    assert "out of reach: |x_d| = 0.9055 m > l1 + l2 + l3 = 0.7 m" in p.stderr and str(sc) in p.stderr
    assert not (tmp_path / "r").exists()

"""Small drivers of the plant FMU used by several tests."""
from __future__ import annotations

import numpy as np

from harness.fmi.fmu import FMU

Q = [f"q[{i}]" for i in range(1, 5)]
QD = [f"qd[{i}]" for i in range(1, 5)]
U = [f"u[{i}]" for i in range(1, 5)]


def run_cs(path, t_end, h, u_of_t, tolerance=1e-10, values=None, outputs=("Ekin", "Epot", "z", "lambda")):
    """Co-simulate with inputs u_of_t(t) held over each step; returns t, states, outputs."""
    with FMU(path) as fmu:
        inst = fmu.instantiate("CS")
        try:
            inst.setup(tolerance=tolerance, values=values)
            vx = fmu.vrs(Q + QD)
            vu = fmu.vrs(U)
            vy = fmu.vrs(list(outputs))
            n = int(round(t_end / h))
            ts = np.arange(n + 1) * h
            X = np.empty((n + 1, 8))
            Y = np.empty((n + 1, len(outputs)))
            X[0], Y[0] = inst.get(vx), inst.get(vy)
            for k in range(n):
                inst.set(vu, u_of_t(ts[k]))
                inst.do_step(ts[k], h)
                X[k + 1], Y[k + 1] = inst.get(vx), inst.get(vy)
        finally:
            inst.free()
    return ts, X, dict(zip(outputs, Y.T))


def rel_err(a, b, floor=1e-3):
    """Largest error of a column relative to the column's largest magnitude in ``b``.

    The magnitude is floored at ``floor`` (1e-3 rad or rad/s) so that a signal that stays
    at zero (an equilibrium) is compared absolutely instead of against round-off.
    """
    a, b = np.asarray(a), np.asarray(b)
    scale = np.maximum(np.abs(b).max(axis=0), floor)
    return float((np.abs(a - b).max(axis=0) / scale).max())


def plant_variant(tmp_path_factory, model: str, old: str, new: str):
    """``models/<model>.mo`` with ``old`` replaced by ``new`` (it must occur), built as an FMI 2.0
    FMU in a temporary folder: a plant with one deliberate defect. Returns the FMU's path."""
    from pathlib import Path

    from harness.toolchain.build import build_model

    src = (Path(__file__).resolve().parents[1] / "models" / f"{model}.mo").read_text()
    bad = src.replace(old, new)
    assert bad != src, f"{old!r} is not in {model}.mo"
    d = tmp_path_factory.mktemp(f"{model}_variant")
    (d / f"{model}.mo").write_text(bad)
    build_model(d / f"{model}.mo", d / "out", fmi_versions=(2,))
    return d / "out" / "fmi2" / f"{model}.fmu"


def run_in_each(fmu_dirs, s):
    """The same scenario run with the FMUs of each folder (builds of one plant compared); each
    run must complete."""
    from harness.studies.runner import Runner

    out = []
    for d in fmu_dirs:
        with Runner(d) as R:
            r = R.run(s)
            assert r.ok, r.reason
            out.append(r)
    return out


def pole_matching(a, b):
    """The two pole sets ``a`` and ``b`` (complex arrays of one length) matched one to one so
    that the total distance is smallest (order does not matter): pairs (a_i, b_j)."""
    from scipy.optimize import linear_sum_assignment

    a, b = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
    assert len(a) == len(b), (a, b)
    i, j = linear_sum_assignment(np.abs(a[:, None] - b[None, :]))
    return list(zip(a[i], b[j]))


def poles_of(details):
    """The complex poles of a stability check's details."""
    return np.array([complex(*p) for p in details["poles"]])


def run_law(runner, s, ctl):
    """Scenario ``s`` on the runner's instance with the law ``ctl`` (λ tracked every step); must complete."""
    from harness.sim.cosim import bind, simulate

    b = bind(runner.fmu_of(s), ctl, track=("lambda",))
    r = simulate(runner.instance(s), ctl, b, horizon=s.horizon, h=s.step, start_values=s.start_values(),
                 tolerance=s.tolerance, record_every=s.record_every)
    assert r.ok, r.reason
    return r


def twin_steps(fmu, steps: int, seed: int, scale: float, at_step, at_end):
    """Two Co-Simulation instances of ``fmu`` set up and stepped side by side (h = 0.1 ms) with
    the same random inputs (normal, ``scale``): ``at_step(k, a, b)`` after step k's inputs are set
    and before its doStep; returns ``at_end(a, b)`` after the last step. Both are freed."""
    vr_u = fmu.vrs([v.name for v in fmu.model_description.modelVariables if v.causality == "input"])
    a, b = fmu.instantiate("CS", "twin-a"), fmu.instantiate("CS", "twin-b")
    rng = np.random.default_rng(seed)
    try:
        for inst in (a, b):
            inst.setup()
        for k in range(steps):
            u = rng.normal(scale=scale, size=len(vr_u))
            for inst in (a, b):
                inst.set(vr_u, u)
            at_step(k, a, b)
            for inst in (a, b):
                inst.do_step(k * 1e-4, 1e-4)
        return at_end(a, b)
    finally:
        a.free()
        b.free()

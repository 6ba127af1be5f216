"""The theorem's sets as written (issue 16, item 3), and the region search (item 4).

Membership of every sample is checked with the plant FMU's own outputs, not with the numpy
model the sampler uses: E from Ekin, x, y of the FMU at the sampled state, and the H-metric
term ½ΔqᵀH(q)Δq as the FMU's Ekin with q̇ set to Δq.
"""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness.base.errors import ScenarioError
from harness.fmi.fmu import FMU
from harness.studies.montecarlo import load_study, sample, scenario_of

ROOT = Path(__file__).resolve().parents[1]
Q = tuple(f"q[{i}]" for i in range(1, 5))
QD = tuple(f"qd[{i}]" for i in range(1, 5))


def _outputs(inst, values: dict, names) -> np.ndarray:
    inst.reset()
    inst.setup(values=values)
    return inst.get_values(names)


@pytest.fixture(scope="module")
def instances(fmu_dir):
    """One Co-Simulation instance of each plant, reset for every state they are asked about."""
    made = {m: FMU(fmu_dir / "fmi2" / f"{m}.fmu").instantiate("CS", "sets")
            for m in ("HandwritingRobot", "FingerObject")}
    yield made
    for inst in made.values():
        inst.free()


@pytest.fixture(scope="module")
def arm(instances):
    return instances["HandwritingRobot"]


@pytest.fixture(scope="module")
def finger(instances):
    return instances["FingerObject"]


@pytest.mark.parametrize("r,delta", [(0.006, 0.12), (0.006, 0.01), (0.002, 0.2)])
def test_handwriting_samples_lie_in_both_sets_of_theorem_1(arm, r, delta):
    spec = replace(load_study(ROOT / "studies" / "mc_eq5.toml"), r=r, delta=delta)
    assert spec.set == "theorem"
    from harness.reference.handwriting import ArmParameters
    from harness.systems.handwriting.sampling import reference_state

    base = spec.base
    xd = base.target()
    q_ref = reference_state(base.q0, xd, ArmParameters())
    ref = _outputs(arm, dict(zip(Q + QD, [*q_ref, 0, 0, 0, 0])), ("x", "y", "z"))
    assert abs(ref["x"] - xd[0]) < 1e-12 and abs(ref["y"] - xd[1]) < 1e-12 and abs(ref["z"]) < 1e-12   # (q⁰, 0) ∈ M1
    for i in range(25):
        row = sample(spec, i)
        s = scenario_of(spec, row)
        q, qd = np.array(s.q0), np.array(s.qd0)
        o = _outputs(arm, dict(zip(Q + QD, [*q, *qd])), ("Ekin", "x", "y", "z", "phid"))
        E = o["Ekin"] + 0.5 * row["k"] * ((o["x"] - xd[0]) ** 2 + (o["y"] - xd[1]) ** 2)          # eq (8)
        assert abs(o["z"]) < 1e-12 and abs(o["phid"]) < 1e-12                                        # φ = 0, J_φ q̇ = 0
        assert E <= delta ** 2 * (1 + 1e-9)                                                          # N_6(δ), eq (13)
        metric = _outputs(arm, dict(zip(Q + QD, [*q, *(q - q_ref)])), ("Ekin",))["Ekin"]            # ½ΔqᵀH(q)Δq
        assert o["Ekin"] + metric <= r ** 2 * (1 + 1e-9)                                            # N^8(r), eq (11)
        assert row["tries"] == 1


def test_the_conventions_posture_lies_in_the_mc_eq5_sets(arm):
    """The shipped study's N_6(0.12) ∩ N^8(0.006) holds the paper's start (δ 0.116, r 0.0058)."""
    from harness.reference.handwriting import ArmParameters
    from harness.systems.handwriting.sampling import reference_state, set_measures

    spec = load_study(ROOT / "studies" / "mc_eq5.toml")
    base = spec.base
    q_ref = reference_state(base.q0, base.target(), ArmParameters())
    d, r = set_measures(np.array(base.q0), np.zeros(4), q_ref, base.controller.k, base.target(), ArmParameters())
    assert d <= spec.delta and r <= spec.r


def test_finger_samples_lie_in_both_sets(finger):
    spec = replace(load_study(ROOT / "studies" / "mc_finger.toml"), plant_mass_rel=0.0)
    assert spec.set == "theorem"
    g = spec.base.gains()
    pm = spec.base.plant_model()
    from harness.systems.finger.sampling import _finger_parameters, reference_state

    z_ref = reference_state(spec.base, _finger_parameters(spec, np.random.default_rng(0)))
    for i in range(15):
        row = sample(spec, i)
        s = scenario_of(spec, row)
        vals = {**s.start_values()}
        o = _outputs(finger, vals, ("Ekin", "Y", "Q", "R", "Qd", "Rd", "theta"))
        V = o["Ekin"] + 0.5 * g.beta * pm.l_obj * (o["theta"] - g.theta_d) ** 2 + 0.5 * g.f_d / pm.r * o["Y"] ** 2
        assert max(abs(o["Q"]), abs(o["R"]), abs(o["Qd"]), abs(o["Rd"])) < 1e-11
        assert V <= spec.delta ** 2 * (1 + 1e-9)
        dz = np.r_[np.array(s.q0) - z_ref[:3], s.theta0 - z_ref[3]]
        moved = {**vals, **{f"qd[{j}]": dz[j - 1] for j in (1, 2, 3)}, "thetad": dz[3]}
        metric = _outputs(finger, moved, ("Ekin",))["Ekin"]                                          # ½ΔzᵀMΔz
        assert o["Ekin"] + metric <= spec.r ** 2 * (1 + 1e-9)


def test_the_euclidean_reading_stays_available(tmp_path):
    spec = load_study(ROOT / "studies" / "mc_eq5_euclidean.toml")
    assert spec.set == "euclidean"
    rows = [sample(spec, i) for i in range(10)]
    assert all(r["dq_norm"] <= 2 * spec.r and r["E0"] <= spec.delta ** 2 for r in rows)
    text = (ROOT / "studies" / "mc_eq5.toml").read_text().replace('set = "theorem"', 'set = "ball"')
    (tmp_path / "bad.toml").write_text(text.replace('"../scenarios/', f'"{ROOT}/scenarios/'))
    with pytest.raises(ScenarioError, match=r"bad.toml: sampling.set = 'ball' .* choose one of theorem, euclidean"):
        load_study(tmp_path / "bad.toml")


# ---- the region search ------------------------------------------------------------------------

def test_clopper_pearson_equals_the_beta_quantiles():
    """Both bounds (now scipy's binomtest) against the Clopper–Pearson formulas written with the
    beta distribution's quantiles, as the bench computed them before: lower a/2 quantile of
    Beta(k, n − k + 1), upper 1 − a/2 quantile of Beta(k + 1, n − k); one-sided: the
    ``confidence`` quantile of Beta(k + 1, n − k)."""
    from scipy.stats import beta

    from harness.studies.mcreport import clopper_pearson_upper
    from harness.studies.region import clopper_pearson

    for n in (1, 2, 13, 20, 60, 1000):
        for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
            for conf in (0.9, 0.95, 0.99):
                a = 1 - conf
                lo = 0.0 if k == 0 else beta.ppf(a / 2, k, n - k + 1)
                hi = 1.0 if k == n else beta.ppf(1 - a / 2, k + 1, n - k)
                got = clopper_pearson(k, n, conf)
                assert abs(got[0] - lo) < 1e-12 and abs(got[1] - hi) < 1e-12, (k, n, conf, got, lo, hi)
                up = 1.0 if k == n else beta.ppf(conf, k + 1, n - k)
                assert abs(clopper_pearson_upper(k, n, conf) - up) < 1e-12, (k, n, conf)
    assert clopper_pearson(0, 0) == (0.0, 1.0) and clopper_pearson_upper(0, 0) == 1.0


def _tiny_region(tmp_path) -> Path:
    import re

    text = (ROOT / "studies" / "region" / "eq5_k15_contact.toml").read_text()
    for key, value in (("name", '"tiny"'), ("horizon", "0.05\nmax_horizon = 0.05"), ("runs_per_level", "6"),
                       ("runs", "6"),
                       ("levels", "2"), ("search", '["delta"]'), ("max_fail_prob", "0.6")):
        text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, count=1, flags=re.M)
        assert n == 1, key
    p = tmp_path / "tiny.toml"
    p.write_text(text)
    return p


def test_region_search_bisects_resumes_and_reports(fmu_dir, tmp_path):
    """Three levels of six runs each: the values follow the bisection of the verdicts, a
    second call runs nothing again (same result), and the report states the sets."""
    import json

    from harness.studies.montecarlo import ResultStore
    from harness.studies.region import load_region, run_region

    rspec = load_region(_tiny_region(tmp_path))
    out = tmp_path / "out"
    res = run_region(rspec, fmu_dir, out, workers=2)
    (s,) = res.searches
    lo, hi = rspec.brackets["delta"]
    assert s.levels[0].value == hi
    if not s.at_top:                                 # replay the bisection from the verdicts
        for lv in s.levels[1:]:
            assert lv.value == pytest.approx(0.5 * (lo + hi))
            lo, hi = (lv.value, hi) if lv.passed else (lo, lv.value)
        assert s.estimate == lo
    for lv in s.levels:
        assert lv.n == 6 and lv.passed == (lv.upper <= 0.6)
    stores = {p: ResultStore(p).counts() for p in out.glob("tiny/*/results.sqlite")}
    again = run_region(rspec, fmu_dir, out, workers=2)
    assert again.estimates() == res.estimates()
    assert {p: ResultStore(p).counts() for p in out.glob("tiny/*/results.sqlite")} == stores
    summary = json.loads((out / "tiny" / "region.json").read_text())
    assert "N_6(δ) ∩ N^8(r)" in summary["sets"] and summary["estimates"]["delta"]["estimate"] == s.estimate
    page = (out / "tiny" / "index.html").read_text()
    assert "Clopper" in page and "data:image/svg+xml;base64," in page


def test_region_cli_refuses_a_study_without_a_region_table(tmp_path):
    p = subprocess.run([sys.executable, "-m", "harness", "region", str(ROOT / "studies" / "mc_eq5.toml"),
                        "--no-build", "--reports", str(tmp_path)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "needs a [region] table" in p.stderr


def test_the_scalar_constraint_is_the_reference_to_the_bit():
    """The sampler's projection onto φ = 0 evaluates φ and J_φ in plain floats (50 times
    faster than the reference's complex arrays): the same bits on random postures, the array
    path where a zero angle could carry a sign, and the same samples either way."""
    import harness.systems.handwriting.sampling as sm
    from harness.reference import handwriting as hw

    rng = np.random.default_rng(3)
    P = hw.ArmParameters(l=(0.05, 0.081, 0.049, 0.03))
    for _ in range(3000):
        q = hw.Q0 + rng.normal(scale=0.4, size=4)
        got = sm._phi_scalar(q, P)
        phi, J = hw.constraint_position(q, P)
        assert got is not None and got[0] == phi and np.array_equal(got[1], J), q
        assert got[1][0] == 0.0 == J[0]
    assert sm._phi_scalar(np.array([0.0, *hw.Q0[1:]]), P) is None          # the base yaw exactly 0
    spec = load_study(ROOT / "studies" / "mc_eq5.toml")
    euclid = replace(spec, set="euclidean", r=0.1, delta=0.2)
    for sp in (spec, euclid):
        fast = [sample(sp, i) for i in range(8)]
        try:
            sm.SCALAR_PHI = False
            slow = [sample(sp, i) for i in range(8)]
        finally:
            sm.SCALAR_PHI = True
        assert repr(fast) == repr(slow)

"""Every check can be seen to fail: runs of the handwriting robot built to violate exactly
one criterion of one check, while that check's other criterion still holds, and the
generic checks on signals built to break one criterion each."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from plant_helpers import plant_variant, run_law

from harness import checks as C
from harness.checks import thresholds_for
from harness.fmi.fmu import FMU
from harness.sim.cosim import bind, simulate
from harness.spec.registry import load_scenario
from harness.studies.runner import Runner
from harness.systems.handwriting import checks as hw
from harness.systems.handwriting.controllers import Eq5Controller

ROOT = Path(__file__).resolve().parents[1]
EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"




@pytest.fixture(scope="module")
def runner(fmu_dir):
    with Runner(fmu_dir) as r:
        yield r


class Injecting(Eq5Controller):
    """Eq (5) plus a smooth torque pulse on joint 1 that does work on the arm, and that work
    reported in W_c (so W_c = ∫q̇ᵀC1q̇ dt − ∫q̇ᵀτ dt): E rises, the balance closes. (Negative
    damping would do the same in principle, but it destabilises the loop's fast mode at
    −c/I ≈ 500 1/s within a fraction of a second.)"""

    A, T0, T1 = 0.05, 0.3, 0.5           #: [N m], [s], [s]: E rises by 0.12 E(0)

    def tau(self, t: float) -> np.ndarray:
        on = self.T0 <= t <= self.T1
        return np.array([self.A * np.sin(np.pi * (t - self.T0) / (self.T1 - self.T0)) ** 2 if on else 0.0, 0, 0, 0])

    def reset(self) -> None:
        super().reset()
        self._inj, self._qd, self._tau = 0.0, None, np.zeros(4)

    def __call__(self, t, y):
        u = super().__call__(t, y)
        self._qd, self._tau = np.asarray(y[4:8], dtype=float), self.tau(t)
        return u + self._tau

    def observe(self, t, y, h):
        super().observe(t, y, h)
        qd = np.asarray(y[4:8], dtype=float)
        self._inj += 0.5 * h * float((self._qd + qd) @ self._tau)      # the held torque's work over the step

    def signals(self) -> np.ndarray:
        return np.array([self._w - self._inj])


def test_lyapunov_fails_on_a_rise_alone(runner):
    """Energy put in by a torque pulse and reported: E rises, the balance closes."""
    s = replace(load_scenario(EQ5), horizon=1.0)
    c = hw.lyapunov(run_law(runner, s, Injecting(gains=s.gains(), model=s.arm_model())), s, thresholds_for(s))
    assert c.fails
    assert c.metric > 10 * c.threshold                                   # the rise criterion fails
    assert c.details["balance_rel"] <= c.details["balance_threshold"]   # the balance holds
    assert c.details["sampling_work_end"] > 0.1 * c.details["E0"]      # the pulse shows as work of the held input


@pytest.fixture(scope="module")
def silent_damping(tmp_path_factory):
    """The handwriting plant with joint damping C0 that it leaves out of its W_damp output."""
    return FMU(plant_variant(tmp_path_factory, "HandwritingRobot", "der(W_damp) = C0_1 *", "der(W_damp) = 0 * C0_1 *"))


def test_lyapunov_fails_on_an_open_balance_alone(runner, silent_damping):
    """Unreported joint damping: E falls (faster), the split does not close."""
    base = load_scenario(EQ5)
    s = replace(base, horizon=1.0, plant={**base.plant, **{f"C0_{i}": 0.005 for i in range(1, 5)}})
    ctl = s.make_controller()
    inst = silent_damping.instantiate("CS", "silent")
    try:
        r = simulate(inst, ctl, bind(silent_damping, ctl), horizon=s.horizon, h=s.step,
                     start_values=s.start_values(), tolerance=s.tolerance, record_every=s.record_every)
    finally:
        inst.free()
    assert r.ok, r.reason
    c = hw.lyapunov(r, s, thresholds_for(s))
    assert c.fails and c.criterion == "balance"
    assert c.details["rise_rel"] <= thresholds_for(s)["lyapunov.max_rise_rel"]   # E never rises
    assert c.details["balance_rel"] > 1e3 * c.details["balance_threshold"]


def test_constraint_fails_with_a_weak_baumgarte_gain(runner):
    """γ_f = 2 1/s and a start velocity across the paper (J_φ q̇(0) ≠ 0): φ leaves 0."""
    base = load_scenario(EQ5)
    s = replace(base, horizon=1.0, qd0=(0.0, 0.0, 0.05, 0.0), plant={**base.plant, "gamma_f": 2.0})
    strong = replace(s, plant={**base.plant, "gamma_f": 1000.0})
    th = thresholds_for(s)
    weak_c = hw.constraint(run_law(runner, s, s.make_controller()), s, th)
    strong_c = hw.constraint(run_law(runner, strong, strong.make_controller()), strong, th)
    assert weak_c.fails and weak_c.metric > 100 * weak_c.threshold
    assert strong_c.metric < weak_c.metric / 100                        # the gain is what made it fail


def test_nullspace_fails_on_null_space_motion(runner):
    """A joint spring along the null space of J = [J_x; J_φ]: the pen converges, the arm folds."""
    s = replace(load_scenario(EQ5), horizon=2.0)
    model = s.arm_model()
    q_ref = np.asarray(s.q0) + np.array([0.0, 0.3, -0.3, 0.3])

    class NullSpring(Eq5Controller):
        def __call__(self, t, y):
            q = np.asarray(y[0:4])
            N = model.nullspace_projector(q[None, :])[0]
            return super().__call__(t, y) - N @ (0.05 * (q - q_ref) + 0.005 * np.asarray(y[4:8]))

    ctl = NullSpring(gains=s.gains(), model=model)
    th = thresholds_for(s)
    r = run_law(runner, s, ctl)
    c = hw.nullspace(r, s, th)
    plain = hw.nullspace(run_law(runner, s, s.make_controller()), s, th)
    assert plain.passed
    assert c.fails and c.metric > th["nullspace.share_max"]


# ---- the generic checks, one criterion at a time, on signals ------------------------------------
T = np.linspace(0.0, 1.0, 1001)
TH = {"lyapunov.max_rise_rel": 1e-3, "lyapunov.identity_residual_rel": 1e-2, "lyapunov.balance_tol_factor": 10,
      "energy.balance_tol_factor": 10, "nullspace.share_max": 0.25,
      "nullspace.drift_max": 0.1, "nullspace.min_path": 1e-8, "constraint.max_phi": 1e-6, "m1.x_err": 1e-4,
      "m1.y_err": 1e-4}


def test_generic_lyapunov_criteria_each_fail_alone():
    V = 1.0 + 0.1 * np.sin(6 * T)                       # rises and falls; D balances it exactly
    c = C.lyapunov(T, V, -(V - V[0]), TH)
    assert c.fails and c.metric > TH["lyapunov.max_rise_rel"] and c.details["identity_residual_rel"] < 1e-12
    V = np.exp(-T)                                      # falls; nothing declared dissipated
    c = C.lyapunov(T, V, np.zeros_like(T), TH)
    assert c.fails and c.criterion == "identity" and c.metric == c.details["identity_residual_rel"] > 0.5
    c = C.lyapunov(T, V, 1.0 - V, TH)                   # falls and balances: passes
    assert c.passed


def test_generic_lyapunov_split_criteria_each_fail_alone():
    z = np.zeros_like(T)
    V = 1.0 + 0.1 * np.sin(6 * T)                      # rises and falls, all of it sampling work: closes
    c = C.lyapunov_split(T, V, z, V - V[0], z, TH)
    assert c.fails and c.metric > TH["lyapunov.max_rise_rel"] and c.details["balance_rel"] < 1e-12
    V = np.exp(-T)                                     # falls; the dissipation reported is 1 % short
    c = C.lyapunov_split(T, V, 0.99 * (1.0 - V), z, z, TH)
    assert c.fails and c.criterion == "balance" and c.metric == c.details["balance_rel"] > 1e-3
    c = C.lyapunov_split(T, V, 1.2 * (1.0 - V), 0.2 * (1.0 - V), z, TH)   # closes with S/D = 1/6
    assert c.passed and abs(c.details["S_over_D_end"] - 1 / 6) < 1e-12
    c = C.lyapunov_split(T, V, 1.0 - V, z, z, TH, model_work=1e-3 * T)    # an unaccounted model-error work
    assert c.fails and c.criterion == "balance" and c.details["V_min"] > 0


def test_generic_energy_balance_fails_on_a_missing_term():
    Em = 0.5 * np.sin(3 * T) ** 2
    Win, Wd = Em + 0.1 * T, 0.1 * T
    assert C.energy_balance(T, Em, Win, Wd, np.zeros_like(T), TH).passed
    c = C.energy_balance(T, Em, Win, Wd * (1 + 1e-5), np.zeros_like(T), TH)
    assert c.fails and 1e-7 < c.metric < 1e-5


def test_generic_nullspace_criteria_each_fail_alone():
    P = np.diag([1.0, 0.0])                             # null space: the first coordinate
    proj = lambda q: np.repeat(P[None], len(q), axis=0)
    # share alone: fast null-space oscillation of small amplitude on a large task-space ramp
    q = np.column_stack([0.05 * np.sin(400 * T), 10 * T])
    qd = np.column_stack([20 * np.cos(400 * T), 10 * np.ones_like(T)])
    c = C.nullspace(T, q, qd, proj, TH)
    assert c.fails and c.criterion == "share" and c.metric > TH["nullspace.share_max"] and c.details["drift"] <= 0.1
    assert c.message.startswith("share fails")
    # drift alone: a slow null-space offset, a fast task-space motion
    q = np.column_stack([1.0 + 0.5 * T, 0.1 * np.sin(50 * T)])
    qd = np.column_stack([0.5 * np.ones_like(T), 5 * np.cos(50 * T)])
    c = C.nullspace(T, q, qd, proj, TH)
    assert c.fails and c.criterion == "drift" and c.details["share"] <= TH["nullspace.share_max"]
    assert c.metric == c.details["drift"] > 0.1 and c.threshold == 0.1 and c.message.startswith("drift fails")
    c = C.nullspace(T, np.column_stack([np.zeros_like(T), T]), np.column_stack([np.zeros_like(T), np.ones_like(T)]),
                    proj, TH)
    assert c.passed and c.metric == 0.0


def test_generic_bounded_stays_above_and_converges_fail():
    phi = np.where(T > 0.5, 2e-6, 0.0)
    c = C.bounded(T, {"phi": phi}, "constraint.max_phi", TH)
    assert c.fails and c.metric == 2e-6 and c.where > 0.5
    assert C.bounded(T, {"phi": phi / 4}, "constraint.max_phi", TH).passed
    lam = 0.5 - np.where((T > 0.3) & (T < 0.31), 1.0, 0.0)
    c = C.stays_above(T, lam, 0.0, sym="lambda", what="lift-off")
    assert c.fails and c.metric == -0.5 and np.isclose(c.details["time_below_s"], 0.009, atol=1.5e-3)
    assert C.stays_above(T, lam + 1.0, 0.0, sym="lambda", what="lift-off").passed
    for worst in ("x_err", "y_err"):
        finals = {"x_err": 1e-5, "y_err": 1e-5, worst: 2e-4}
        c = C.converges(T, finals, "m1", TH)
        assert c.fails and c.details["worst"] == worst
    assert C.converges(T, {"x_err": 1e-5, "y_err": 1e-5}, "m1", TH).passed


# ---- the finger: one criterion at a time -------------------------------------------------------
EQ24 = ROOT / "scenarios" / "finger_eq24.toml"


def _finger(fmu, s):
    ctl = s.make_controller()
    inst = fmu.instantiate("CS", "finger")
    try:
        return simulate(inst, ctl, bind(fmu, ctl), horizon=s.horizon, h=s.step, start_values=s.start_values(),
                        tolerance=s.tolerance, record_every=s.record_every)
    finally:
        inst.free()


@pytest.fixture(scope="module")
def finger_silent_damping(tmp_path_factory):
    """The finger plant with joint damping C0 that it leaves out of its W_damp output."""
    return FMU(plant_variant(tmp_path_factory, "FingerObject", "der(W_damp) = C0_1 *", "der(W_damp) = 0 * C0_1 *"))


def test_finger_lyapunov_fails_on_a_rise_alone(fmu_dir):
    """Flipped damping (−C): V rises, and the split closes (the negative dissipation is reported)."""
    from harness.systems.finger import checks as fc

    s = load_scenario(EQ24).expand()[2]
    # 0.2 s: V has risen by 3e7 V(0) by then; at 1 s the FMU ground for 75 s and stopped at t = 0.46 s
    s = replace(s, horizon=0.2, step=1e-3, record_every=1, controller=replace(s.controller, fault="flip_damping"))
    with FMU(fmu_dir / "fmi2" / "FingerObject.fmu") as fmu:
        r = _finger(fmu, s)
    c = fc.lyapunov(r, s, thresholds_for(s))
    assert c.fails and c.metric > 0.1
    assert c.details["balance_rel"] <= c.details["balance_threshold"]
    assert c.details["dissipation_end"] < 0


def test_finger_lyapunov_fails_on_an_open_balance_alone(finger_silent_damping):
    from harness.systems.finger import checks as fc

    s = load_scenario(EQ24).expand()[2]
    s = replace(s, horizon=2.0, plant={f"C0_{i}": 0.002 for i in (1, 2, 3)})
    r = _finger(finger_silent_damping, s)
    assert r.ok, r.reason
    th = thresholds_for(s)
    c = fc.lyapunov(r, s, th)
    assert c.fails and c.criterion == "balance"
    assert c.details["rise_rel"] <= th["lyapunov.max_rise_rel"]       # V never rises
    assert c.details["balance_rel"] > 1e3 * c.details["balance_threshold"]
    assert fc.energy_balance(r, s, th).fails                     # the plant's own balance is open too


def test_finger_posture_is_inconclusive_alone_when_the_horizon_is_too_short(fmu_dir):
    """β = 0.5 has an 8 s time constant: after 3 s θ has not reached θ_d but is converging, so
    the posture check cannot decide (its projection is given); nothing else fails."""

    s = replace(load_scenario(EQ24).expand()[0], horizon=3.0)
    with FMU(fmu_dir / "fmi2" / "FingerObject.fmu") as fmu:
        r = _finger(fmu, s)
    th = thresholds_for(s)
    c = {ch.name: ch for ch in C.run_checks(r, s, th)}
    p = c["posture"]
    assert p.verdict == "inconclusive" and "theta_err" in p.message and "converging, projected" in p.message
    assert p.details["settled"] is False and 3.0 < p.details["projected_settle_s"] < 60.0
    assert p.details["tail_rate_upper"] < 0
    assert all(c[n].passed for n in ("run", "energy_balance", "lyapunov", "constraint", "rolling", "contact"))

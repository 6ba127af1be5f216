"""Exact energy accounting of the sampled loop (issue 16, items 1 and 2).

- ``energy_balance``: both plants integrate the work of their inputs, their damping and their
  constraint forces as states; kinetic plus potential energy balances against them for any
  input, and a plant with one wrong inertia term fails.
- ``lyapunov``: E (eq 8) and V (eq 27) split into dissipation, sampling work, constraint work
  and model-error work. The closed-form continuous-law work is compared with an independent
  quadrature of q̇ᵀu_c(y) over densely recorded samples, and the sampling-to-dissipation
  ratio is seen to cross 1 where the sampled loop goes unstable.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from plant_helpers import plant_variant
from scipy.integrate import cumulative_trapezoid

from harness.base.controller import Controller
from harness.checks import thresholds_for
from harness.sim.cosim import bind, simulate
from harness.spec.registry import load_scenario
from harness.studies.runner import Runner
from harness.systems.finger import checks as fc
from harness.systems.handwriting import checks as hc

ROOT = Path(__file__).resolve().parents[1]
EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"
ADAPTIVE = ROOT / "scenarios" / "handwriting_adaptive.toml"
EQ24 = ROOT / "scenarios" / "finger_eq24.toml"


@pytest.fixture(scope="module")
def runner(fmu_dir):
    with Runner(fmu_dir) as r:
        yield r


def _run(runner, s, ctl, fmu=None, instance=None):
    b = bind(fmu or runner.fmu_of(s), ctl)
    return simulate(instance or runner.instance(s), ctl, b, horizon=s.horizon, h=s.step,
                    start_values=s.start_values(), tolerance=s.tolerance, record_every=s.record_every)


@dataclass
class RandomTorques(Controller):
    """A base law plus band-limited random torques (sums of sines with random phases)."""

    base: Controller = None
    amp: float = 0.02
    seed: int = 0
    reads: tuple = ()
    writes: tuple = ()
    units: dict = None

    def __post_init__(self):
        self.reads, self.writes, self.units = self.base.reads, self.base.writes, {}
        rng = np.random.default_rng(self.seed)
        m = len(self.writes)
        self.f = rng.uniform(0.5, 20.0, (m, 5))
        self.ph = rng.uniform(0, 2 * np.pi, (m, 5))

    def reset(self):
        self.base.reset()

    def __call__(self, t, y):
        return self.base(t, y) + self.amp * np.sin(2 * np.pi * self.f * t + self.ph).sum(1) / 5

    def observe(self, t, y, h):
        self.base.observe(t, y, h)


@pytest.mark.parametrize("seed", [1, 2])
def test_handwriting_energy_balances_under_random_torques(runner, seed):
    s = replace(load_scenario(EQ5), horizon=1.0)
    r = _run(runner, s, RandomTorques(base=s.make_controller(), amp=0.03, seed=seed))
    assert r.ok, r.reason
    c = hc.energy_balance(r, s, thresholds_for(s))
    assert abs(r["W_in"]).max() > 1e-3                   # the inputs did real work
    assert c.passed and c.metric <= 1e-7, c.message


@pytest.mark.parametrize("seed", [1, 2])
def test_finger_energy_balances_under_random_torques(runner, seed):
    s = replace(load_scenario(EQ24), horizon=2.0, plant={"C0_1": 0.001, "C0_2": 0.002})
    r = _run(runner, s, RandomTorques(base=s.make_controller(), amp=0.01, seed=seed))
    assert r.ok, r.reason
    c = fc.energy_balance(r, s, thresholds_for(s))
    assert r["W_damp"][-1] > 0 and abs(r["W_in"]).max() > 1e-5     # the inputs and the damping did work
    assert c.passed and c.metric <= 1e-7, c.message


@pytest.fixture(scope="module")
def wrong_inertia(tmp_path_factory):
    """The handwriting plant with one inertia term of its dynamics 5 % off (mu44 of the pen
    link's equation), while its Ekin output keeps the right one."""
    return plant_variant(tmp_path_factory, "HandwritingRobot", "  mu44 * a4 + mu24 *", "  1.05 * mu44 * a4 + mu24 *")


def test_a_plant_with_a_wrong_inertia_term_fails_the_energy_balance(runner, wrong_inertia):
    from harness.fmi.fmu import FMU

    s = replace(load_scenario(EQ5), horizon=1.0)
    fmu = FMU(wrong_inertia)
    inst = fmu.instantiate("CS", "wrong")
    try:
        r = _run(runner, s, RandomTorques(base=s.make_controller(), amp=0.03, seed=1), fmu=fmu, instance=inst)
    finally:
        inst.free()
    assert r.ok, r.reason
    th = thresholds_for(s)
    c = hc.energy_balance(r, s, th)
    # 3.5e-5 of the terms' total variation (the old scale, the largest term, read 1e-4): 350 × the threshold
    assert c.fails and c.metric > 100 * c.threshold, c.message
    ly = hc.lyapunov(r, s, th)
    assert ly.fails and ly.details["balance_rel"] > 100 * ly.details["balance_threshold"]   # nor can the split


def _hw_quadrature_error(runner, s):
    """max |W_u − trapezoid of q̇ᵀu_c(y)| over a run recorded at every step, and max |W_u|."""
    r = _run(runner, s, s.make_controller())
    assert r.ok
    Wu, _, _ = hc.continuous_law_work(r, s)
    ctl = s.make_controller()
    y, qd = r.stack(ctl.reads), r.stack(hc.QD)
    theta = r.stack(("theta_hat[1]", "theta_hat[2]", "theta_hat[3]")) if "theta_hat[1]" in r.signal_names else None
    p = np.empty(len(r.t))
    for i in range(len(r.t)):
        ctl.reset()
        if theta is not None:
            ctl.theta_hat = theta[i]
        p[i] = qd[i] @ np.asarray(ctl(r.t[i], y[i]))
    quad = cumulative_trapezoid(p, r.t, initial=0.0)
    return float(np.abs(Wu - quad).max()), float(np.abs(Wu).max())


@pytest.mark.parametrize("path", [EQ5, ADAPTIVE])
def test_handwriting_continuous_law_work_against_a_quadrature(runner, path):
    """W_u = ∫q̇ᵀu_c dt in closed form (potentials and the plant's ∫q̇ᵢ²) against the trapezoid
    of q̇ᵀu_c(y(t)) over every communication step, u_c evaluated by the law itself. The
    quadrature converges to the closed form at second order (the fast joint mode at the start
    makes it the less accurate of the two)."""
    base = replace(load_scenario(path), horizon=0.5, record_every=1)
    coarse, scale = _hw_quadrature_error(runner, replace(base, step=1e-4))
    fine, _ = _hw_quadrature_error(runner, replace(base, step=1e-5))
    assert scale > 1e-3
    assert fine <= coarse / 30                  # order 2: 100x for 10x smaller h
    assert fine <= 1e-6 * scale


def _finger_quadrature_error(runner, s):
    r = _run(runner, s, s.make_controller())
    assert r.ok
    exact, small, _ = fc._split_terms(r, s)
    ctl = s.make_controller()
    y, qd = r.stack(ctl.reads), r.stack(fc.QD3)
    p = np.array([qd[i] @ np.asarray(ctl(r.t[i], y[i])) for i in range(len(r.t))])
    quad = cumulative_trapezoid(p, r.t, initial=0.0)
    return float(np.abs(exact + small - quad).max()), float(np.abs(exact).max()), float(np.abs(small).max())


def test_finger_continuous_law_work_against_a_quadrature(runner):
    base = replace(load_scenario(EQ24), horizon=0.5, record_every=1)
    coarse, scale, small = _finger_quadrature_error(runner, replace(base, step=1e-4))
    fine, _, _ = _finger_quadrature_error(runner, replace(base, step=1e-5))
    assert scale > 1e-5
    assert fine <= coarse / 30
    assert fine <= 1e-6 * scale
    assert small <= 1e-6 * scale          # the constraint-residual products are tiny here


@pytest.mark.parametrize("h,stable", [(1e-4, True), (2e-4, True), (5e-4, False)])
def test_sampling_work_overtakes_dissipation_where_the_loop_goes_unstable(runner, h, stable):
    """Below the critical step (≈0.3 ms for k = 15) the held input's work is a small fraction
    of the dissipation; above it S/D reaches 1 and E rises, with the balance still closed."""
    base = load_scenario(EQ5)
    s = replace(base, horizon=2.0, step=h, record_every=max(1, round(1e-3 / h)))
    r = _run(runner, s, s.make_controller())
    th = thresholds_for(s)
    c = hc.lyapunov(r, s, th)
    assert c.details["balance_rel"] <= c.details["balance_threshold"]
    if stable:
        assert c.passed and c.details["S_over_D_max"] < 0.1
    else:
        assert c.fails and c.details["S_over_D_max"] > 1.0 and c.metric > 1.0

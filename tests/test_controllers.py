"""Controllers of eq (5) and eqs (36)-(37) against values computed by hand on the
independent reference model, and the regressor of Section 5."""
from __future__ import annotations

import numpy as np
import pytest

from harness.reference import handwriting as hw
from harness.systems.handwriting.controllers import AdaptiveController, Eq5Controller, HandwritingGains
from harness.systems.handwriting.kinematics import ArmModel

RNG = np.random.default_rng(7)
STATES = [hw.Q0] + [hw.Q0 + RNG.normal(0, 0.2, 4) for _ in range(3)]


@pytest.mark.parametrize("q", STATES)
def test_kinematics_match_the_geometric_model(q):
    m = ArmModel()
    assert np.allclose(m.position(q), hw.tip(q), atol=1e-15)
    Jx, Jphi = m.jacobians(q)
    Jt = hw.jacobian_tip(q)
    assert np.allclose(Jx, Jt[:2], atol=1e-14)
    assert np.allclose(Jphi, Jt[2], atol=1e-14)


@pytest.mark.parametrize("q", STATES)
def test_regressor_reproduces_gravity_and_the_printed_one_does_not(q):
    m = ArmModel()
    g = hw.gravity(q)
    assert np.allclose(m.regressor(q) @ m.theta, g, rtol=1e-12, atol=1e-15)
    # eq (33) as printed (cosines) is not the gravity torque with the angles of eq (3)
    assert np.abs(m.regressor_printed(q) @ m.theta - g).max() > 1e-3 * np.abs(g).max()


@pytest.mark.parametrize("q", STATES)
def test_eq5_by_hand(q):
    qd = np.array([0.1, -0.2, 0.3, -0.4])
    gains = HandwritingGains(k=15.0, c=0.02, lambda_d=0.5, x_d=(0.03, 0.1212))
    pos = hw.tip(q)
    y = np.r_[q, qd, pos[:2]]
    u = Eq5Controller(gains=gains)(0.0, y)
    Jt = hw.jacobian_tip(q)
    expected = (hw.gravity(q) - 0.02 * qd - Jt[:2].T @ (15.0 * (pos[:2] - np.array([0.03, 0.1212])))
                - Jt[2] * 0.5)
    assert np.allclose(u, expected, rtol=1e-12, atol=1e-15)


def test_eq5_at_the_start_posture_numbers():
    """At q(0), at rest: u = g(q0) − J_xᵀ K Δx − J_φᵀ λ_d, with Δx = (−0.03, −0.03) m."""
    y = np.r_[hw.Q0, np.zeros(4), 0.0, 0.0912]
    u = Eq5Controller()(0.0, y)
    Jt = hw.jacobian_tip(hw.Q0)
    by_hand = hw.gravity(hw.Q0) + 15.0 * 0.03 * (Jt[0] + Jt[1] * (0.1212 - 0.0912) / 0.03) - 0.5 * Jt[2]
    assert np.allclose(u, by_hand, atol=1e-12)
    assert u[0] != 0.0            # the x error turns the base joint


def test_adaptive_law_rate_and_trapezoid_update():
    q = STATES[1]
    qd = np.array([0.05, -0.1, 0.2, 0.1])
    gains = HandwritingGains(theta_hat0=(0.0, 0.0, 0.0))
    c = AdaptiveController(gains=gains)
    y = np.r_[q, qd, hw.tip(q)[:2]]
    u = c(0.0, y)
    m = ArmModel()
    Z = m.regressor(q)
    Jx, Jphi = m.jacobians(q)
    P = np.eye(4) - np.outer(Jphi, Jphi) / (Jphi @ Jphi)
    dx = hw.tip(q)[:2] - np.array(gains.x_d)
    rate = -(Z.T @ (qd + 50.0 * P @ Jx.T @ (15.0 * dx))) / 500.0      # eq (37)
    assert np.allclose(u, -0.02 * qd - Jx.T @ (15.0 * dx) - Jphi * 0.5)  # Θ̂ = 0: no gravity term
    c.observe(1e-3, y, 1e-3)
    assert np.allclose(c.signals()[1:], 1e-3 * rate, rtol=1e-12)      # same y: trapezoid = Euler
    assert np.isclose(c.signals()[0], 1e-3 * 0.02 * qd @ qd)            # W_c = ∫ qd' C1 qd dt
    c.reset()
    assert np.all(c.signals() == 0.0)

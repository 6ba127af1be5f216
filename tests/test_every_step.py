"""Sign checks read the contact force at every communication step, not only at the
recorded samples: a dip between two samples fails the contact check with its true minimum
and its true time below zero."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from harness.checks import thresholds_for
from harness.sim.cosim import bind, simulate
from harness.spec.registry import load_scenario
from harness.studies.runner import Runner
from harness.systems.handwriting import checks as hw_checks

ROOT = Path(__file__).resolve().parents[1]
EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"


class PenLift:
    """The eq (5) law plus a torque on joint 3 over ``n`` steps from ``t1``: it pulls the pen
    off the paper (λ < 0) for those steps only."""

    def __init__(self, base, t1: float, n: int, h: float, tau3: float):
        self.base, self.t1, self.t2, self.tau = base, t1 - 1e-9, t1 + (n - 1) * h + 1e-9, np.array([0, 0, tau3, 0])
        self.reads, self.writes, self.units, self.signal_names = base.reads, base.writes, base.units, base.signal_names

    def reset(self):
        self.base.reset()

    def observe(self, t, y, h):
        self.base.observe(t, y, h)

    def signals(self):
        return self.base.signals()

    def __call__(self, t, y):
        u = np.asarray(self.base(t, y), dtype=float)
        return u + self.tau if self.t1 <= t <= self.t2 else u


def _run(runner, s, record_every: int, track=("lambda",)):
    ctl = PenLift(s.make_controller(), t1=0.1003, n=3, h=s.step, tau3=-2.0)
    binding = bind(runner.fmu_of(s), ctl, track=track)
    return simulate(runner.instance(s), ctl, binding, horizon=s.horizon, h=s.step, start_values=s.start_values(),
                    tolerance=s.tolerance, record_every=record_every)


def test_a_dip_between_recorded_samples_fails_the_contact_check(fmu_dir):
    s = replace(load_scenario(EQ5), horizon=0.2)
    assert s.record_every == 10 and s.step == 1e-4           # samples at 0.1000 and 0.1010; the dip between
    th = thresholds_for(s)
    with Runner(fmu_dir) as runner:
        sparse = _run(runner, s, 10)
        dense = _run(runner, s, 1, track=())                 # the independent reading: every step recorded
    assert sparse.ok and dense.ok
    assert sparse["lambda"].min() > 0.1                      # the recorded samples never see it
    lam = dense["lambda"]
    n_below = int((lam <= 0).sum())
    assert lam.min() < -1.0 and 1 <= n_below <= 3             # within the pulse, between two samples
    c = hw_checks.contact(sparse, s, th)
    assert not c.passed
    assert c.metric == lam.min() and np.isclose(c.where, dense.t[np.argmin(lam)], atol=1e-12)
    assert np.isclose(c.details["time_below_s"], n_below * s.step, rtol=1e-9)
    assert c.details["samples"] == len(dense.t) == int(round(s.horizon / s.step)) + 1
    np.testing.assert_array_equal(sparse.every_step("lambda")[1], lam)


def test_lockstep_batches_track_the_same_signal(fmu_dir):
    s = replace(load_scenario(EQ5), horizon=0.05)
    runs = [replace(s, q0=tuple(np.asarray(s.q0) + d)) for d in (0.0, 0.01)]
    with Runner(fmu_dir) as runner:
        single = [runner.run(x) for x in runs]
        batch = runner.run_batch(runs)
    for a, b in zip(single, batch):
        assert a.track_names == b.track_names == ("lambda",)
        assert len(a.track_t) == len(b.track_t) == 501
        np.testing.assert_allclose(a.track_t, b.track_t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.track, b.track, rtol=1e-9, atol=1e-12)
        # the tracked values at the recorded times are the recorded ones
        np.testing.assert_array_equal(a.track[::s.record_every, 0], a["lambda"])

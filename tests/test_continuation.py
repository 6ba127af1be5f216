"""A run that has not settled goes on where it ended (issue 30 item 4, mc_eq5's time).

``Runner.run_checked`` lengthens a run whose convergence check says it has not settled. A run of
the C loop is continued from its end (``harness.sim.cosim.Continuation``: the instances as the
run left them, the FMI calls of one run made that long at once) instead of being run again from
t = 0. The tests hold the continued run against a run made to the longer horizon at once, to
the bit, on every shipped system (records on and off the recording grid), and a study's rows
against the rows of the runs made again; they count the plant's resets to show that the
first part is not simulated twice; and they show that a stale continuation is never used.
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness.checks import run_checks, thresholds_for, with_linearised
from harness.fmi.fmu import Instance
from harness.sim.cosim import bind, simulate_continuable
from harness.spec import registry as systems
from harness.spec.registry import load_scenario
from harness.studies.montecarlo import load_study, run_ids, sample, scenario_of
from harness.studies.runner import Runner

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("t", "values", "inputs", "signals", "track_t", "track")
MACHINE = ("wall_s", "rss_kb", "open_fds", "instantiations", "pid")


def _same(a, b):
    assert (a.status, a.reason) == (b.status, b.reason)
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        assert np.array_equal(x, y, equal_nan=True), name


@pytest.mark.parametrize("scenario,record_every,first,longer", [
    ("handwriting_eq5", 10, 0.5, 0.8),          # on the recording grid
    ("handwriting_eq5", 7, 0.5003, 0.9),        # the end off the grid (the run records no sample there)
    ("handwriting_adaptive", 3, 0.4, 0.61),
    ("finger_eq24", 3, 0.5, 1.1)])
def test_a_continued_run_is_the_run_made_that_long_at_once(scenario, record_every, first, longer, fmu_dir):
    s = replace(load_scenario(ROOT / "scenarios" / f"{scenario}.toml"), record_every=record_every)
    with Runner(fmu_dir) as R:
        ctl = R.controller(s)
        b = bind(R.fmu_of(s), ctl, None, track=systems.of(s).every_step)
        kw = dict(h=s.step, start_values=s.start_values(), tolerance=s.tolerance, record_every=s.record_every,
                  bounds=s.run_bounds(b.record_names))
        h1, h2 = round(first / s.step) * s.step, round(longer / s.step) * s.step
        r1, cont = simulate_continuable(R.instance(s), ctl, b, horizon=h1, **kw)
        assert r1.ok and cont is not None and math.isclose(cont.horizon, h1)
        r2, cont2 = cont.extend(h2, watch=lambda t: "")          # watched: in pieces, as a study runs it
        assert cont2 is not None
        with pytest.raises(ValueError, match="used already"):
            cont.extend(h2 + s.step)
        whole, _ = simulate_continuable(R.instance(s), R.controller(s), b, horizon=h2, **kw)
    assert len(r2.t) > len(r1.t) and np.array_equal(r2.t[:len(r1.t)], r1.t)
    _same(r2, whole)


def test_a_python_loop_is_not_continued(fmu_dir):
    """The interpreted law runs the Python loop: no continuation (run_checked runs it again)."""
    s = replace(load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml"), law_mode="interpreted", horizon=0.05)
    with Runner(fmu_dir) as R:
        ctl = R.controller(s)
        b = bind(R.fmu_of(s), ctl, None)
        r, cont = simulate_continuable(R.instance(s), ctl, b, horizon=s.horizon, h=s.step,
                                       start_values=s.start_values(), tolerance=s.tolerance)
    assert r.ok and cont is None


def _unsettled_sample():
    """A sample of mc_eq5 whose run is continued past its 5 s (the first of the study's ids)."""
    spec = load_study(ROOT / "studies" / "mc_eq5.toml")
    return spec, replace(spec, base=replace(spec.base, max_horizon=2 * spec.base.horizon))


def test_run_checked_continues_without_simulating_the_first_part_again(fmu_dir, monkeypatch):
    _, spec = _unsettled_sample()
    resets = []
    orig = Instance.reset
    monkeypatch.setattr(Instance, "reset", lambda self: (resets.append((self.fmu.name, self.kind)), orig(self))[1])
    rows = {}
    for mode in (True, False):
        resets.clear()
        with Runner(fmu_dir) as R:
            R.continue_runs = mode
            out = run_ids(R, spec, [0])
        cs = resets.count(("HandwritingRobot", "CS"))          # the plant's Co-Simulation instance
        rows[mode] = out[0][1]
        assert rows[mode]["t_end"] > spec.base.horizon * 1.2, "sample 0 settles in 5 s: pick another"
        assert cs == (1 if mode else 2), (mode, resets)       # once: the run; again: the run made again
    for k, v in rows[True].items():
        if k not in MACHINE:
            assert v == rows[False][k] or (v != v and rows[False][k] != rows[False][k]), k


def test_a_study_continued_gives_the_rows_of_the_runs_made_again(fmu_dir):
    spec = load_study(ROOT / "studies" / "mc_eq5.toml")
    spec = replace(spec, base=replace(spec.base, horizon=1.0, max_horizon=3.0))
    ids = list(range(6))
    got = {}
    for mode in (True, False):
        with Runner(fmu_dir) as R:
            R.continue_runs = mode
            got[mode] = run_ids(R, spec, ids)
    continued = sum(r["t_end"] > 1.0 + 1e-9 for _, r in got[True])
    assert continued >= 3                           # most runs have not settled at 1 s
    for (smp_a, a), (smp_b, b) in zip(got[True], got[False]):
        assert smp_a == smp_b
        assert {k: v for k, v in a.items() if k not in MACHINE} == {k: v for k, v in b.items() if k not in MACHINE}


def test_a_stale_result_is_run_again_not_continued(fmu_dir):
    """After another run the instances are not where the first run left them: run_checked on
    the first run's result must run it again (and get what a fresh runner gets)."""
    spec, _ = _unsettled_sample()
    base = replace(spec.base, horizon=1.0, max_horizon=2.0)
    spec = replace(spec, base=base)
    sa, sb = scenario_of(spec, sample(spec, 0)), scenario_of(spec, sample(spec, 1))
    th = thresholds_for(sa)
    with Runner(fmu_dir) as R:
        ra = R.run(sa)
        R.run(sb)                                     # the plant now holds sample 1's end
        stale, checks = R.run_checked(sa, th, ra, stability=False)
    with Runner(fmu_dir) as R:
        fresh, checks_f = R.run_checked(sa, th, stability=False)
    assert stale.t[-1] > 1.0 + 1e-9                   # it was lengthened
    _same(stale, fresh)
    assert [c.metric for c in checks] == [c.metric for c in checks_f]


def test_the_linearised_checks_added_afterwards_are_those_of_one_pass(fmu_dir):
    s = replace(load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml"), horizon=1.0)
    th = thresholds_for(s)
    with Runner(fmu_dir) as R:
        r = R.run(s)
        once = run_checks(r, s, th, R.linearize)
        later = with_linearised(r, s, th, R.linearize, run_checks(r, s, th))
    assert [c.name for c in once] == [c.name for c in later]
    assert "stability" in [c.name for c in later]
    for a, b in zip(once, later):
        assert (a.verdict, a.message) == (b.verdict, b.message), a.name


def test_while_a_run_goes_on_only_the_checks_that_decide_it_are_judged(fmu_dir, monkeypatch):
    """The checks of a continued run are those of judging the final run whole (every verdict,
    metric, message and detail), and the checks that do not say whether the run settled (the
    null-space share, say) are judged once, on the final run, not at every extension."""
    from harness import checks as C

    spec = load_study(ROOT / "studies" / "mc_eq5.toml")
    spec = replace(spec, base=replace(spec.base, horizon=1.0, max_horizon=6.0))     # 1 s, 2 s, 4 s, 6 s
    s = scenario_of(spec, sample(spec, 0))
    th = thresholds_for(s)
    calls = []
    orig = C.nullspace
    monkeypatch.setattr(C, "nullspace", lambda *a, **k: (calls.append(1), orig(*a, **k))[1])
    runs = []
    with Runner(fmu_dir) as R:
        R.on_run = lambda s_, r_: runs.append(float(r_.t[-1]))
        r, checks = R.run_checked(s, th)
        assert len(runs) >= 3, runs                       # the run and at least two extensions
        assert len(calls) == 2                            # the first horizon's, the final run's
        final = replace(s, horizon=round(float(r.t[-1]) / s.step) * s.step)
        whole = run_checks(r, final, th, R.linearize)
    assert [c.name for c in checks] == [c.name for c in whole]
    for a, b in zip(checks, whole):
        assert (a.verdict, a.message, a.criterion) == (b.verdict, b.message, b.criterion), a.name
        assert a.metric == b.metric or (a.metric != a.metric and b.metric != b.metric), a.name
        assert a.details.keys() == b.details.keys(), a.name
        for k in a.details:
            x, y = a.details[k], b.details[k]
            assert x == y or (x != x and y != y), (a.name, k)

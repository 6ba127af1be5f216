"""Python laws at C speed without asking (issue 30 item 1).

A scenario that runs its Python law (no ``controller_fmu``) on a Co-Simulation plant under
sample-and-hold gets the law compiled into a controller FMU (harness.toolchain.lawcache) and the
whole loop in C. Each shipped law and the example's is run both ways (``law_mode =
"interpreted"`` the reference): outputs, inputs, controller signals and every-step tracks equal
to the bit. Before the trace ran without CasADi's simplification and with the interpreter's
``sum``, the damping work W_c of eq (5) differed in the last bit at 2 of 1,001 samples.
"""
from __future__ import annotations

import logging
import math
import random
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness.base.controller import Controller
from harness.sim import compiled
from harness.spec import registry as systems
from harness.spec.registry import load_scenario
from harness.studies.runner import Runner
from harness.toolchain import lawcache
from harness.toolchain.ctlspec import FMUController
from harness.toolchain.trace import COMPENSATED, exact_trace, python_sum

ROOT = Path(__file__).resolve().parents[1]
PLANAR = ROOT / "examples" / "planar_reach"
FIELDS = ("t", "values", "inputs", "signals", "track_t", "track")


def _same(a, b):
    assert (a.status, a.reason) == (b.status, b.reason)
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        assert np.array_equal(x, y, equal_nan=True), (name, np.nanmax(np.abs(x - y)))


@pytest.fixture(scope="module")
def reach_fmus(tmp_path_factory):
    from harness.toolchain.build import build_model

    out = tmp_path_factory.mktemp("reach_fmus")
    build_model(PLANAR / "PlanarReach.mo", out, fmi_versions=(2,))
    return out


@pytest.mark.parametrize("scenario,version,horizon", [
    ("scenarios/handwriting_eq5.toml", 2, 1.0),
    ("scenarios/handwriting_eq5.toml", 3, 0.3),
    ("scenarios/handwriting_adaptive.toml", 2, 1.0),
    ("scenarios/finger_eq24.toml", 2, 1.0),
    ("scenarios/finger_eq29.toml", 2, 1.0),
    ("examples/planar_reach/reach.toml", 2, 1.0)])
def test_every_shipped_law_and_the_examples_runs_compiled_bit_identical(scenario, version, horizon, fmu_dir,
                                                                        reach_fmus):
    base = load_scenario(ROOT / scenario)
    s = replace(base.expand()[-1], fmi_version=version, horizon=horizon)
    where = reach_fmus if "planar" in scenario else fmu_dir
    with Runner(where) as R:
        ctl = R.controller(s)
        assert isinstance(ctl, FMUController)                      # compiled, without asking
        assert compiled.applies(R.instance(s), ctl, s.master)      # and the whole loop in C
        auto = R.run(s)
        interp = R.run(replace(s, law_mode="interpreted"))
        assert not isinstance(R.controller(replace(s, law_mode="interpreted")), FMUController)
    assert auto.ok and len(auto.t) > 10
    assert np.ptp(auto.signals[:, 0]) > 0                          # W_c grows: the integrals are compared too
    _same(auto, interp)


def test_the_interpreters_sum_is_what_the_trace_writes():
    """python_sum (the reference, in plain Python) and the traced sum (on CasADi symbols) are
    the built-in sum of this interpreter to the bit, on sums that cancel; CasADi's own
    simplification would turn the compensation into 0."""
    import casadi as ca

    rng = random.Random(7)
    for k in (1, 2, 3, 5):
        xs = [ca.SX.sym(f"x{i}") for i in range(k)]
        with exact_trace():
            f = ca.Function("f", xs, [sum(v * v for v in xs), sum(xs)])
        differs = 0
        for _ in range(3000):
            vals = [rng.uniform(-1, 1) * 10.0 ** rng.randint(-8, 8) for _ in range(k)]
            got = [float(v) for v in f(*vals)]
            want = [sum(v * v for v in vals), sum(vals)]
            assert got == want and python_sum(vals) == want[1], (vals, got, want)
            differs += want[1] != math.fsum(vals) or want[1] != _naive(vals)
        assert k < 3 or differs > 0              # the sums are ones where the algorithm shows
    assert sum([1.0, 1e100, 1.0, -1e100]) == (2.0 if COMPENSATED else 0.0) == python_sum([1.0, 1e100, 1.0, -1e100])


def _naive(vals):
    r = 0
    for v in vals:
        r = r + v
    return r


# ---- laws that keep the interpreted loop, and say why once --------------------------------
class _Sys:
    """The handwriting system with other laws declared (the scenario class is told so)."""


def _with_laws(monkeypatch, s, *specs):
    sys_ = replace(systems.get("handwriting"), controller_fmus=specs)
    monkeypatch.setattr(type(s), "_SYSTEM", sys_)


def _branching_law(y, p, I, mt):
    from harness.systems.handwriting.fmus import EQ5

    u, rates, I0 = EQ5.law(y, p, I, mt)
    if y["x"] > 0:                               # a branch on a measured value: not traceable
        u = [v + 0.0 for v in u]
    return u, rates, I0


def _scaled_law(y, p, I, mt):
    from harness.systems.handwriting.fmus import EQ5

    u, rates, I0 = EQ5.law(y, p, I, mt)
    return [1.0000001 * v for v in u], rates, I0   # not the Python law: the check before use must see it


@pytest.mark.parametrize("law,name,said", [
    (_branching_law, "BranchingEq5", "cannot be traced into C (RuntimeError"),
    (_scaled_law, "ScaledEq5", "differs from the Python law at sample 0")])
def test_a_law_that_cannot_run_compiled_runs_interpreted_and_says_why_once(law, name, said, fmu_dir, monkeypatch,
                                                                            tmp_path, caplog):
    from harness.systems.handwriting.fmus import EQ5

    monkeypatch.setenv("MANIFOLD_BENCH_LAW_CACHE", str(tmp_path / "laws"))
    s = replace(load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml"), horizon=0.05)
    _with_laws(monkeypatch, s, replace(EQ5, name=name, law=law))
    with caplog.at_level(logging.INFO, logger="harness"), Runner(fmu_dir) as R:
        runs = [R.run(s), R.run(replace(s, name="again"))]
        assert not isinstance(R.controller(s), FMUController)
        ref = R.run(replace(s, law_mode="interpreted"))
    lines = [r.getMessage() for r in caplog.records if "runs interpreted" in r.getMessage()]
    assert len(lines) == 1 and said in lines[0] and name in lines[0], lines
    for r in runs:
        _same(r, ref)


def test_a_law_no_spec_implements_runs_interpreted(fmu_dir, caplog):
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    s = replace(s, horizon=0.05, controller=replace(s.controller, fault="drop_gravity"))
    with caplog.at_level(logging.INFO, logger="harness"), Runner(fmu_dir) as R:
        assert isinstance(R.controller(s), Controller) and not isinstance(R.controller(s), FMUController)
        assert R.run(s).ok
    assert any("declares no law of the math interface" in r.getMessage() for r in caplog.records)


def test_model_exchange_and_jacobi_keep_the_interpreted_loop():
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    assert lawcache.compiled_law(replace(s, interface="ME")) == (None, "a Model Exchange plant: the compiled loop "
                                                                       "steps Co-Simulation plants")
    assert "master 'jacobi'" in lawcache.compiled_law(replace(s, master="jacobi"))[1]
    assert lawcache.compiled_law(replace(s, law_mode="interpreted")) == (None, 'law_mode = "interpreted"')


# ---- the cache ----------------------------------------------------------------------------
def test_the_cache_builds_once_and_a_warm_run_needs_no_casadi(fmu_dir, tmp_path):
    """The first verify compiles the law into the cache; the second finds it there: the same FMU
    (untouched), and its process imports neither CasADi nor pymoca (issue 30 item 3)."""
    sc = tmp_path / "s.toml"
    sc.write_text((ROOT / "scenarios" / "handwriting_eq5.toml").read_text().replace(
        "horizon = 5.0", "horizon = 0.05\nmax_horizon = 0.05"))
    env = {"XDG_CACHE_HOME": str(tmp_path / "cache"), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    code = ("import sys\nfrom harness.cli import main\ntry:\n    rc = main(sys.argv[1:])\nexcept SystemExit as e:\n"
            "    rc = e.code\nprint('exit', rc)\n"
            "print('heavy:', sorted(m for m in ('casadi', 'pymoca') if m in sys.modules))")
    argv = ["verify", "--no-build", "--out", str(fmu_dir), "--reports", str(tmp_path / "r"), str(sc), "-v"]
    first = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, cwd=tmp_path,
                           env=env, timeout=300)
    # 0.05 s is too short for m1 (exit 1): the same verdict both times, no usage error (2)
    assert "exit 1" in first.stdout and "heavy: ['casadi'" in first.stdout, first.stdout + first.stderr
    built = list((tmp_path / "cache" / "manifold-bench" / "laws").glob("*/fmi2/HandwritingEq5.fmu"))
    assert len(built) == 1 and "compiled the law HandwritingEq5" in first.stderr
    stamp = built[0].stat().st_mtime_ns
    second = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, cwd=tmp_path,
                            env=env, timeout=300)
    assert "exit 1" in second.stdout and "heavy: []" in second.stdout, second.stdout + second.stderr
    verdict = [ln for ln in first.stderr.splitlines() if ln.startswith("handwriting_eq5: FAIL")]
    assert verdict and verdict == [ln for ln in second.stderr.splitlines() if ln.startswith("handwriting_eq5: FAIL")]
    assert "compiled the law" not in second.stderr and "compiled loop" in second.stderr
    assert built[0].stat().st_mtime_ns == stamp


def test_the_key_follows_the_sources(tmp_path, monkeypatch):
    """A change of any source of the law's folder makes a new key (a stale FMU is never used)."""
    from harness.systems.handwriting.fmus import EQ5

    k1 = lawcache.law_key(EQ5, 2)
    assert k1 == lawcache.law_key(EQ5, 2) and k1 != lawcache.law_key(EQ5, 3)
    folder = tmp_path / "mysys"
    folder.mkdir()
    (folder / "law.py").write_text("def law(y, p, I, mt):\n    return [y['x']], [], []\n")
    sys.path.insert(0, str(tmp_path))
    try:
        import mysys.law as m

        spec = replace(EQ5, name="Mine", law=m.law)
        a = lawcache.law_key(spec, 2)
        (folder / "helper.py").write_text("K = 2.0\n")
        lawcache._KEYS.clear()
        b = lawcache.law_key(spec, 2)
        assert b != a
        for skipped in (".venv/lib", "build", "sub/__pycache__"):     # never read: a venv, a build tree
            (folder / skipped).mkdir(parents=True)
            (folder / skipped / "x.py").write_text("X = 1\n")
        lawcache._KEYS.clear()
        assert lawcache.law_key(spec, 2) == b
        (folder / "sub" / "y.py").write_text("Y = 1\n")                # a subpackage is a source
        lawcache._KEYS.clear()
        assert lawcache.law_key(spec, 2) != b
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("mysys.law", None)
        sys.modules.pop("mysys", None)
        lawcache._KEYS.clear()

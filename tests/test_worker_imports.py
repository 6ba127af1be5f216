"""What a worker of a study imports (issue 30 item 4: a sandbox started 3.7 s before its first
result, 3.3 s of it imports: python-control with matplotlib for the poles, scipy.stats for one
quantile, scipy.integrate for a cumulative trapezoid, pandas through the system's jobs).

The checks now compute those numbers with NumPy as the libraries do; the tests hold each
against the library itself, to the bit, and run two runs of a study in a fresh interpreter to
show that none of those libraries is imported.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from harness.checks.convergence import T975, _t975
from harness.checks.core import trapezoid
from harness.checks.stability import closed_loop_poles
from harness.spec.registry import load_scenario
from harness.studies.runner import Runner

ROOT = Path(__file__).resolve().parents[1]
SLOW = ("pandas", "control", "matplotlib", "scipy.stats", "scipy.integrate", "scipy.special", "scipy.signal",
        "jinja2", "harness.studies.mcreport")        # the last two: the report's, 45 ms of a worker's start


def test_the_trapezoid_is_scipys_cumulative_trapezoid():
    from scipy.integrate import cumulative_trapezoid

    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 17, 5001):
        t = np.cumsum(rng.uniform(1e-5, 1e-3, n))
        for f in (rng.normal(size=n), rng.normal(size=(n, 4)) * 1e3):
            want = cumulative_trapezoid(f, t, axis=0, initial=0.0)
            got = trapezoid(t, f)
            assert got.shape == want.shape and np.array_equal(got, want)


def test_the_t_quantiles_are_scipys():
    from scipy.stats import t as student

    for dof in range(1, 40):
        assert _t975(dof) == float(student.ppf(0.975, dof))
    assert set(T975) >= set(range(1, 9))                # every dof of a ten-window tail fit


def test_the_poles_are_python_controls(fmu_dir):
    import control

    s = replace(load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml"), horizon=0.5)
    with Runner(fmu_dir) as R:
        r = R.run(s)
        x = np.array([r[n][-1] for n in s.state_names()])
        lin = R.linearize(s, s.make_controller(), x)
    want = np.asarray(control.poles(lin.state_space()))
    got = closed_loop_poles(lin)
    assert got.dtype == want.dtype and np.array_equal(got, want)
    rng = np.random.default_rng(2)
    for n in (1, 3, 8):
        A = rng.normal(size=(n, n))
        lin_r = type("L", (), {"A_cl": A, "state_space": lambda self: control.ss(A, np.zeros((n, 1)), np.eye(n),
                                                                                 np.zeros((n, 1)))})()
        assert np.array_equal(closed_loop_poles(lin_r), control.poles(lin_r.state_space()))


def test_a_worker_imports_none_of_the_slow_libraries(fmu_dir):
    code = f"""
import json, sys
from dataclasses import replace
from pathlib import Path
from harness.studies.montecarlo import load_study, run_ids
from harness.studies.runner import Runner
spec = load_study({str(ROOT / 'studies' / 'mc_eq5.toml')!r})
spec = replace(spec, base=replace(spec.base, horizon=0.3, max_horizon=0.6))
with Runner(Path({str(fmu_dir)!r})) as R:
    out = run_ids(R, spec, [0, 1])
print(json.dumps({{"rows": [r["outcome"] for _, r in out], "modules": sorted(sys.modules)}}))
"""
    run = lambda: subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                                 env={**os.environ, "MPLBACKEND": "Agg"}, timeout=600)
    run()                                          # the first may compile the law (CasADi): not a worker's lot
    p = run()
    assert p.returncode == 0, p.stderr[-2000:]
    got = json.loads(p.stdout.strip().splitlines()[-1])
    assert len(got["rows"]) == 2 and all(o in ("pass", "fail", "inconclusive") for o in got["rows"])
    loaded = [m for m in SLOW if m in got["modules"]]
    assert not loaded, f"a worker imported {loaded}"


def test_the_workers_memory_and_descriptor_columns_are_psutils():
    """A worker reads its resident memory and open descriptors from /proc, without importing
    psutil: the numbers psutil gives, descriptors opened and closed in between."""
    import psutil

    from harness.studies.montecarlo import _open_fds, _rss_kb

    me = psutil.Process()
    files = []
    for _ in range(3):
        assert _open_fds() == me.num_fds()
        files.append(open(__file__))
    for f in files:
        f.close()
    assert _open_fds() == me.num_fds()
    block = np.ones(4_000_000)                      # 32 MB more resident
    assert abs(_rss_kb() - me.memory_info().rss // 1024) < 1024 and _rss_kb() > block.nbytes // 1024


def _child_environment(fmu_dir) -> dict[str, str]:
    """The environment a sandbox child of this process starts with (read from /proc)."""
    from harness.studies.sandbox import Sandbox

    box = Sandbox(fmu_dir)
    try:
        box._start()
        raw = open(f"/proc/{box.proc.pid}/environ", "rb").read().split(b"\0")
    finally:
        box.close()
    return dict(e.decode().split("=", 1) for e in raw if b"=" in e)


def test_a_worker_takes_the_law_keys_its_parent_hashed(fmu_dir):
    """A sandbox child is handed the law keys its parent hashed (the same sources: 30 ms of each
    worker's start); anything else in that variable is ignored and the keys are hashed again."""
    from harness.toolchain import lawcache

    code = "from harness.toolchain import lawcache; print(sorted(lawcache._KEYS.items()))"
    run = lambda v: subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                                   env={**os.environ, lawcache.KEYS_ENV: v}, timeout=120).stdout.strip()
    assert run(json.dumps([[["Law", 2, "/x"], "0123abcd"]])) == "[(('Law', 2, '/x'), '0123abcd')]"
    assert run("not json") == run('{"a": 1}') == "[]"
    s = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml")
    law, _ = lawcache.compiled_law(s)
    assert law is not None and lawcache._KEYS
    sent = _child_environment(fmu_dir)[lawcache.KEYS_ENV]
    assert sent == lawcache.keys_for_children() and law.key in sent


def test_a_worker_that_exits_early_still_flushes_what_was_printed(tmp_path, monkeypatch, capfd, fmu_dir):
    """The sandbox child skips the interpreter's teardown when it stops (os._exit): what an FMU
    printed through the C library without a newline, and what was logged, still comes out."""
    (tmp_path / "bench_printer.py").write_text(
        "import ctypes, logging\n"
        "def emit(runner, text):\n"
        "    ctypes.CDLL(None).printf(text.encode() + b' (C, no newline)')\n"
        "    logging.getLogger('harness').warning(text + ' (logged)')\n"
        "    return 'done'\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("PYTHONUNBUFFERED", raising=False)     # the child's C streams buffered, as by default
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    import bench_printer

    from harness.studies.sandbox import Sandbox

    box = Sandbox(fmu_dir)
    try:
        assert box.call(bench_printer.emit, ("said by the FMU",), 60).value == "done"
    finally:
        box.close()
    err = capfd.readouterr().err
    assert "said by the FMU (C, no newline)" in err and "said by the FMU (logged)" in err


def test_a_worker_takes_the_systems_its_parent_checked(fmu_dir, monkeypatch):
    """A sandbox child registers the systems its parent found and validated without scanning the
    installed packages or validating their records again (40 ms of each worker's start); a record
    that is not a System is still refused, and anything but a JSON table is ignored."""
    from harness.spec import registry
    from harness.studies import sandbox

    code = ("from harness.spec import registry as r; reg = r.registry(); "
            "print(r.found_by(), sorted((n, s.source, s.model) for n, s in reg.items()))")
    run = lambda v: subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                                   env={**os.environ, registry.CHECKED_ENV: v}, timeout=120)
    scanned = run("")
    assert scanned.stdout.startswith("entry points [") and "handwriting" in scanned.stdout
    registry.registry()
    sent = registry.checked_for_children()
    assert sent is not None and json.loads(sent)["handwriting"] == "harness.systems.handwriting:SYSTEM"
    taken = run(sent)
    assert taken.stdout == scanned.stdout.replace("entry points [", "parent [", 1)
    assert run("not json").stdout == run('["a"]').stdout == scanned.stdout
    bad = run(json.dumps({"handwriting": "harness.systems.handwriting:SYSTEM", "dumps": "json:dumps"}))
    assert "entry point dumps = json:dumps" in bad.stderr
    assert "does not define a harness.spec.system.System" in bad.stderr

    def child_env(plugins: bool) -> dict[str, str]:
        monkeypatch.setattr(sandbox, "_pydantic_plugins", lambda: plugins)
        return _child_environment(fmu_dir)

    monkeypatch.delenv("PYDANTIC_DISABLE_PLUGINS", raising=False)
    env = child_env(plugins=False)
    assert env[registry.CHECKED_ENV] == sent and env["PYDANTIC_DISABLE_PLUGINS"] == "__all__"
    assert "PYDANTIC_DISABLE_PLUGINS" not in child_env(plugins=True)      # a plugin installed: pydantic loads it
    monkeypatch.setenv("PYDANTIC_DISABLE_PLUGINS", "logfire")
    assert child_env(plugins=False)["PYDANTIC_DISABLE_PLUGINS"] == "logfire"   # the user's own choice

"""The library API: the documentation's example runs as written, and every public name resolves."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _example() -> str:
    text = (ROOT / "docs" / "reference" / "api.md").read_text()
    section = text.split("## Use as a library", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_library_example_runs(fmu_dir):
    code = _example().replace('Path("fmus")', f"Path({str(fmu_dir)!r})")
    assert 'Path("fmus")' in _example() and str(fmu_dir) in code       # only the FMU folder is swapped
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    from harness.spec.registry import load_scenario

    x, y = map(float, re.match(r"ok: x = (\S+) m, y = (\S+) m at t = 5 s", lines[0]).groups())
    x_d, y_d = load_scenario(ROOT / "scenarios" / "handwriting_eq5.toml").target()
    assert abs(x - x_d) < 1e-4 and abs(y - y_d) < 1e-4, (lines[0], x_d, y_d)       # the pen reached x_d
    assert {ln.split()[0] for ln in lines[1:]} >= {"energy_balance", "lyapunov", "m1", "contact", "nullspace"}


def test_every_public_name_resolves_and_modules_declare_all():
    import importlib
    import pkgutil

    import harness

    for name in harness.__all__:
        assert getattr(harness, name) is not None, name
    for m in pkgutil.walk_packages(harness.__path__, "harness."):
        mod = importlib.import_module(m.name)
        assert hasattr(mod, "__all__"), m.name
        assert all(hasattr(mod, n) for n in mod.__all__), m.name
    assert (Path(harness.__file__).parent / "py.typed").exists()


#: harness.__all__ before the layers became packages (issue 28): every name must stay public
BEFORE_THE_LAYERS = (
    "BenchError", "Binding", "BindingError", "BuildError", "CheckResult", "CompilerNotFoundError", "Controller", "FMU",
    "FMUError", "FMUModeError", "Instance", "ModelicaSyntaxError", "MonteCarloSpec", "Run", "RunRecord", "RunResult",
    "Runner", "ScenarioBase", "ScenarioError", "StorageError", "StudyError", "StudyLockedError", "StudyOutcome",
    "StudyReport", "System", "ThresholdError", "UnsupportedConstructError", "UnsupportedFeatureError", "__version__",
    "bind", "bounded", "build_all", "build_model", "converges", "default_thresholds", "energy_balance", "load_all",
    "load_region", "load_scenario", "load_study", "lyapunov", "lyapunov_split", "nullspace", "parse_scenario",
    "run_checks", "run_completed", "run_region", "run_study", "simulate", "simulate_batch", "stability",
    "stays_above", "thresholds_for", "verify", "write_report")


def test_the_public_names_of_before_the_layers_are_all_still_public():
    import harness

    assert set(BEFORE_THE_LAYERS) <= set(harness.__all__)
    assert harness.RunResult is harness.sim.result.RunResult and harness.Check is harness.checks.Check

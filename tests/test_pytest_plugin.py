"""The bench inside pytest (``pytest --bench FILE.toml``): one item per run and check, failing
with the check's message, inconclusive as skipped, with -k and --junitxml as for any test."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import junitparser

from harness.checks import check_names
from harness.spec.registry import load_scenario

ROOT = Path(__file__).resolve().parents[1]
EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"


def _pytest(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", *args],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


def _variant(tmp_path: Path, name: str, **controller: object) -> Path:
    text = EQ5.read_text().replace('name = "handwriting_eq5"', f'name = "{name}"')
    text = text.replace("horizon = 5.0", "horizon = 1.0\nmax_horizon = 1.0")
    for k, v in controller.items():
        line = f"{k} = {v!r}".replace("'", '"')
        lines = text.splitlines()
        at = next((i for i, ln in enumerate(lines) if ln.startswith(f"{k} = ")), None)
        if at is None:
            lines.insert(lines.index("[controller]") + 1, line)
        else:
            lines[at] = line
        text = "\n".join(lines) + "\n"
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def test_the_default_scenario_is_one_passing_item_per_check(fmu_dir, tmp_path):
    p = _pytest(tmp_path, "--bench", str(EQ5), "--bench-fmus", str(fmu_dir), f"--junitxml={tmp_path / 'j.xml'}")
    assert p.returncode == 0, p.stdout + p.stderr
    names = check_names(load_scenario(EQ5))
    assert f"{len(names)} passed" in p.stdout
    cases = [(c.classname.rsplit(".", 1)[-1], c.name) for s in junitparser.JUnitXml.fromfile(str(tmp_path / "j.xml"))
             for c in s]
    assert cases == [("handwriting_eq5", n) for n in names]


def test_a_broken_law_fails_naming_the_check_and_k_selects(fmu_dir, tmp_path):
    broken = _variant(tmp_path, "flipped", fault="flip_damping")
    p = _pytest(tmp_path, "--bench", str(broken), "--bench-fmus", str(fmu_dir))
    assert p.returncode == 1, p.stdout + p.stderr
    assert "flipped.toml::flipped::lyapunov" in p.stdout and "lyapunov failed:" in p.stdout, p.stdout
    p = _pytest(tmp_path, "--bench", str(broken), "--bench-fmus", str(fmu_dir), "-k", "constraint")
    assert p.returncode == 0 and "1 passed" in p.stdout, p.stdout     # the constraint still holds


def test_an_inconclusive_check_is_skipped_with_its_reason(fmu_dir, tmp_path):
    slow = _variant(tmp_path, "slow", k=5.0)              # k = 5 has not settled at 1 s: converging
    p = _pytest(tmp_path, "--bench", str(slow), "--bench-fmus", str(fmu_dir), "-rs")
    assert "skipped" in p.stdout and "inconclusive: " in p.stdout, p.stdout
    assert "slow.toml::slow::m1" not in [ln.split()[0] for ln in p.stdout.splitlines() if "FAILED" in ln]


def test_a_scenario_that_cannot_be_read_is_a_collection_error_naming_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(EQ5.read_text().replace("k = 15.0", "k = -1.0"))
    p = _pytest(tmp_path, "--bench", str(bad))
    assert p.returncode != 0 and "controller.k" in p.stdout and "Traceback" not in p.stdout, p.stdout

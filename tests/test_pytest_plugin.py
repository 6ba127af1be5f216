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


def test_a_study_is_one_item_per_run_and_check_and_its_gate(fmu_dir, tmp_path):
    # issue 29 item 4: studies too, beside a scenario, under pytest-xdist: each worker simulates the
    # runs its items need; a study's second worker waits for the first's lock and resumes the
    # stored study instead of running it again
    study = tmp_path / "mc_tiny.toml"
    study.write_text((ROOT / "studies" / "mc_eq5.toml").read_text()
                     .replace('name = "mc_eq5"', 'name = "mc_tiny"')
                     .replace('"../scenarios/handwriting_eq5.toml"', f'"{EQ5}"')
                     .replace("runs = 1000", "runs = 3"))
    p = _pytest(tmp_path, "-n", "2", "--bench", str(EQ5), str(study), "--bench-fmus", str(fmu_dir),
                "--bench-reports", "r", "--bench-workers", "1", f"--junitxml={tmp_path / 'j.xml'}")
    names = check_names(load_scenario(EQ5))
    assert p.returncode == 0 and f"{4 * len(names) + 1} passed" in p.stdout, p.stdout + p.stderr
    assert "bringing up nodes" in p.stdout                      # xdist's workers ran them
    cases = {(c.classname.rsplit(".", 1)[-1], c.name) for s in junitparser.JUnitXml.fromfile(str(tmp_path / "j.xml"))
             for c in s}
    assert {("mc_tiny#0", names[0]), ("mc_tiny#2", names[-1]), ("mc_tiny", "gate"),
            ("handwriting_eq5", names[0])} <= cases and len(cases) == 4 * len(names) + 1
    assert (tmp_path / "r" / "mc_tiny" / "results.sqlite").is_file()
    # a threshold no run meets: every run fails that check, and the gate (max_fail_fraction 0) fails
    p = _pytest(tmp_path, "--bench", str(study), "--bench-fmus", str(fmu_dir), "--bench-reports", "r2",
                "--bench-workers", "1", "--bench-threshold", "energy.balance_tol_factor=1e-12", "-k",
                "energy_balance or gate")
    assert p.returncode == 1 and "4 failed" in p.stdout and "gate failed: 3 of 3 runs fail" in p.stdout, p.stdout


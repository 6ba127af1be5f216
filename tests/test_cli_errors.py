"""At the command line a user error is one line on stderr and exit status 2, not a traceback;
``--debug`` shows the traceback; failing checks keep exit status 1 (tests/test_verify_report.py)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from cli_helpers import one_line, run

ROOT = Path(__file__).resolve().parents[1]


def test_unknown_model_is_refused(tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_text('name = "s"\nmodel = "HandwritingRobbot"\n')
    one_line(run("verify", "--no-build", "--out", tmp_path, "--reports", tmp_path, sc),
             str(sc), "HandwritingRobbot", "closest: HandwritingRobot")


@pytest.mark.parametrize("body, words", [
    ('name = "s"\nmodel = "HandwritingRobot"\nhorizon = "long"\n', ["horizon", "number"]),
    ('name = "s"\nmodel = "HandwritingRobot"\n[controller]\nkk = 1.0\n', ["kk", "controller"]),
    ('name = "s"\nhorizon = 1.0\n[[', ["not valid TOML"]),
    ('name = "s"\nhorizon = 1.0\n', ["missing key 'model'"]),
])
def test_bad_scenario_is_one_line(tmp_path, body, words):
    sc = tmp_path / "s.toml"
    sc.write_text(body)
    one_line(run("verify", "--no-build", "--out", tmp_path, "--reports", tmp_path, sc), str(sc), *words)


def test_missing_files_and_bad_options(tmp_path):
    one_line(run("verify", "--no-build", "--out", tmp_path, "--reports", tmp_path, tmp_path / "nope.toml"), "nope.toml")
    one_line(run("mc", "--no-build", tmp_path / "nope.toml"), "nope.toml")
    one_line(run("verify", "--no-build", "--threshold", "m1.x_er=1", "--out", tmp_path, "--reports", tmp_path),
             "m1.x_er", "closest: m1.x_err")
    one_line(run("simulate", tmp_path / "x.fmu"), "x.fmu")


def test_broken_modelica_names_file_line_column(tmp_path):
    (tmp_path / "m").mkdir()
    mo = tmp_path / "m" / "Bad.mo"
    mo.write_text("model Bad\n  Real x\nequation\n  der(x) = -x;\nend Bad;\n")
    p = run("build", "--models", tmp_path / "m", "--out", tmp_path / "o")
    assert p.returncode == 2 and "Bad.mo:3:" in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_debug_shows_the_traceback(tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_text('name = "s"\nmodel = "Nope"\n')
    p = run("verify", "--debug", "--no-build", "--out", tmp_path, "--reports", tmp_path, sc)
    assert p.returncode != 0 and "Traceback" in p.stderr and "ScenarioError" in p.stderr


def test_unknown_system_path_is_refused(tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_text('name = "s"\nsystem = "no_such_folder"\n')
    one_line(run("verify", "--no-build", "--out", tmp_path, "--reports", tmp_path, sc),
             str(sc), "no_such_folder", "no such system folder")


def test_help_names_one_program_and_version_has_one_source():
    """``--help`` names the program as it was started, and only that name; ``--version`` is the
    installed distribution's version, which pyproject reads from harness/_version.py."""
    import importlib.metadata

    from harness._version import __version__

    script = Path(sys.executable).with_name("manifold-bench")
    for cmd, name, other in (([sys.executable, "-m", "harness"], "python -m harness", "manifold-bench"),
                             ([str(script)], "manifold-bench", "python -m harness")):
        if not Path(cmd[0]).exists():
            pytest.fail(f"{cmd[0]} is not installed (pip install -e . installs the console script)")
        p = subprocess.run([*cmd, "--help"], capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert p.returncode == 0 and p.stdout.startswith(f"usage: {name} "), p.stdout[:200]
        assert other not in p.stdout
        v = subprocess.run([*cmd, "--version"], capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert v.stdout.strip() == f"{name} {__version__}"
    assert importlib.metadata.version("manifold-bench") == __version__


def test_verbosity_flags_set_what_is_logged(fmu_dir, tmp_path):
    """-q leaves the verdict line only (a verdict is a result, not a log message); the default
    adds progress; -v adds debug lines naming their module (here the co-simulation's choice of loop)."""
    sc = tmp_path / "s.toml"
    sc.write_text((ROOT / "scenarios" / "handwriting_eq5.toml").read_text().replace(
        "horizon = 5.0", "horizon = 0.05\nmax_horizon = 0.05"))
    out = {}
    for flag in ("-q", None, "-v"):
        p = run("verify", "--no-build", "--out", fmu_dir, "--reports", tmp_path / "r", sc, "--threshold",
                "contact.min_lambda=10", *([flag] if flag else []))
        assert p.returncode == 1, p.stderr            # lambda ≈ 0.5 N < 10 N: the verdict is FAIL
        out[flag] = [ln for ln in p.stderr.splitlines() if ln.strip()]
    # the study is named after the one scenario file (its name), so its report is reports/handwriting_eq5
    assert len(out["-q"]) == 1 and out["-q"][0].startswith("handwriting_eq5: FAIL (0 pass, 1 fail: contact 1")
    assert any(ln.startswith("progress: handwriting_eq5: 1/1 runs") for ln in out[None]) and len(out[None]) == 2
    assert (tmp_path / "r" / "handwriting_eq5" / "summary.json").is_file() and not (tmp_path / "r" / "default").exists()
    debug = [ln for ln in out["-v"] if ln.startswith("harness.sim.cosim: debug: HandwritingRobot with FMUController")]
    assert debug and "compiled loop" in debug[0] and set(out[None]) - {out[None][0]} <= set(out["-v"])
    # --law-mode interpreted: the Python law in the Python loop (issue 30: the law is compiled by default)
    p = run("verify", "--no-build", "--out", fmu_dir, "--reports", tmp_path / "r", sc, "--study", "i", "-v",
            "--law-mode", "interpreted")
    assert p.returncode == 1 and "i: FAIL (0 pass, 1 fail: m1 1" in p.stderr, p.stderr      # 0.05 s: m1 unsettled
    assert any(ln.startswith("harness.sim.cosim: debug: HandwritingRobot with Eq5Controller") and "Python loop" in ln
               for ln in p.stderr.splitlines()), p.stderr


@pytest.mark.parametrize("argv", [
    ["--version"], ["--help"], ["verify", "--help"], ["nope"], ["crosscheck", "no-such-dir"],
    ["simulate", "no-such.fmu"],
    ["verify", "--no-build", "--out", "no-fmus", "--reports", "r", str(ROOT / "scenarios" / "handwriting_eq5.toml")],
    ["mc", "--no-build", "--out", "no-fmus", "--reports", "r", str(ROOT / "studies" / "mc_eq5.toml"), "--runs", "1"]])
def test_the_command_line_starts_without_casadi_or_pymoca(argv, tmp_path):
    # issue 30 item 3: --version imported CasADi (0.35-0.55 s) through the build module's table of
    # integrators, verify and mc through the controller FMUs' builder; a command that builds
    # nothing does not load the Modelica tool chain (here each ends at a missing file: exit 2)
    code = ("import sys\nfrom harness.cli import main\ntry:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            "print('heavy:', sorted(m for m in ('casadi', 'pymoca') if m in sys.modules))")
    p = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert "heavy: []" in p.stdout, p.stdout + p.stderr
    if "--no-build" in argv:                    # the plant FMU is missing: one line, exit 2, nothing written
        assert "no-fmus/fmi2/HandwritingRobot.fmu: no such FMU file" in p.stderr and p.stderr.count("\n") == 1
        assert list(tmp_path.iterdir()) == []

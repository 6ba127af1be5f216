"""Bad input to the build: clear errors naming file, line and column; nothing partial left."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from harness.base.errors import CompilerNotFoundError, ModelicaSyntaxError, UnsupportedConstructError
from harness.toolchain.build import build_model

GOOD = """model Decay "first-order decay"
  parameter Real k(unit = "1/s") = 2 "rate";
  output Real x(unit = "m", start = 1, fixed = true) "state";
equation
  der(x) = -k * x;
  annotation(experiment(StopTime = 1));
end Decay;
"""


def write(dir_: Path, name: str, text: str) -> Path:
    dir_.mkdir(parents=True, exist_ok=True)
    p = dir_ / f"{name}.mo"
    p.write_text(text)
    return p


def test_syntax_error_names_file_line_and_column(tmp_path):
    bad = GOOD.replace("der(x) = -k * x;", "der(x) = -k * ;")
    mo = write(tmp_path / "models", "Decay", bad)
    out = tmp_path / "fmus"
    with pytest.raises(ModelicaSyntaxError) as info:
        build_model(mo, out)
    err = info.value
    assert isinstance(err, SyntaxError)
    assert err.filename == str(mo) and err.lineno == 5 and err.offset == 17  # the ";" is column 17
    assert f"{mo}:5:17" in str(err)
    assert not out.exists() or not any(out.rglob("*"))


def test_cli_build_reports_the_broken_file_and_keeps_the_others(tmp_path):
    models = tmp_path / "models"
    write(models, "Decay", GOOD)
    write(models, "Broken", GOOD.replace("Decay", "Broken").replace("der(x) = -k", "der(x) = = -k"))
    out = tmp_path / "fmus"
    proc = subprocess.run([sys.executable, "-m", "harness", "build", "--models", str(models), "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2                              # bad input, not a failed check
    assert f"{models / 'Broken.mo'}:5:" in proc.stderr
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert files == ["fmi2/Decay.fmu", "fmi3/Decay.fmu"]     # no partial Broken FMU


def test_a_good_small_model_builds_and_runs(tmp_path):
    from harness.fmi.fmu import FMU

    res = build_model(write(tmp_path, "Decay", GOOD), tmp_path / "out")
    for version, path in res.fmus.items():
        with FMU(path) as fmu:
            inst = fmu.instantiate("CS")
            inst.setup(tolerance=1e-10)
            for k in range(100):
                inst.do_step(k * 0.01, 0.01)
            (x,) = inst.get(fmu.vrs(["x"]))
            inst.free()
        assert abs(x - 2.718281828459045 ** -2) < 1e-9


@pytest.mark.parametrize("snippet, words", [
    ("  when x < 0.5 then\n    reinit(x, 1);\n  end when;\n", ["when-equations", ":6:"]),
    ("algorithm\n  y := 1;\n", ["algorithm"]),
])
def test_unsupported_constructs_are_named(tmp_path, snippet, words):
    text = GOOD.replace("  annotation(", snippet + "  annotation(")
    if "y :=" in snippet:
        text = text.replace('"state";', '"state";\n  Real y(unit = "1") "other";')
    mo = write(tmp_path, "Decay", text)
    with pytest.raises(UnsupportedConstructError) as info:
        build_model(mo, tmp_path / "out")
    for w in words:
        assert w in str(info.value)
    assert str(mo) in str(info.value)


def test_nonlinear_algebraic_loop_is_named(tmp_path):
    text = GOOD.replace('"state";', '"state";\n  Real a(unit = "1") "loop a";\n  Real b(unit = "1") "loop b";')
    text = text.replace("der(x) = -k * x;", "der(x) = -k * x * a;\n  a * a + b = 2;\n  b * a = 1;")
    with pytest.raises(UnsupportedConstructError) as info:
        build_model(write(tmp_path, "Decay", text), tmp_path / "out")
    msg = str(info.value)
    assert "nonlinear algebraic loop" in msg and "a" in msg and "b" in msg


def test_unbalanced_model_is_refused(tmp_path):
    text = GOOD.replace('"state";', '"state";\n  Real y(unit = "1") "free";')
    with pytest.raises(UnsupportedConstructError, match="not balanced"):
        build_model(write(tmp_path, "Decay", text), tmp_path / "out")


def test_missing_c_compiler_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    out = tmp_path / "out"
    with pytest.raises(CompilerNotFoundError) as info:
        build_model(write(tmp_path, "Decay", GOOD), out)
    assert isinstance(info.value, FileNotFoundError)
    assert "no C compiler" in str(info.value) and "no-such-compiler-xyz" in str(info.value)
    assert not out.exists()

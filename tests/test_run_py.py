"""run.py picks the newest supported interpreter it finds and says clearly when none fits."""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run_py():
    spec = importlib.util.spec_from_file_location("run_py_under_test", ROOT / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fake(folder: Path, version: str, works: bool = True) -> Path:
    """A stand-in interpreter that answers ``import sys; print(*sys.version_info[:2])``."""
    major, minor = version.split(".")[:2]
    exe = folder / "versions" / version / "bin" / f"python{major}.{minor}"
    exe.parent.mkdir(parents=True)
    body = f"echo {major} {minor}\n" if works else "echo 'pyenv: no version' >&2\nexit 127\n"
    exe.write_text("#!/bin/sh\n" + body)
    exe.chmod(0o755)
    return exe


def test_the_newest_supported_interpreter_is_chosen(tmp_path, monkeypatch):
    run = _run_py()
    _fake(tmp_path, "3.12.1")
    newest = _fake(tmp_path, "3.13.0")
    unsupported = _fake(tmp_path, "3.14.0")     # not supported: ignored
    monkeypatch.setenv("PYENV_ROOT", str(tmp_path))
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.setattr(run.sys, "executable", str(unsupported))    # not the Python running the tests
    found = run.interpreters()
    assert found[(3, 13)] == str(newest.resolve()) and (3, 14) not in found
    assert run.newest() == ((3, 13), str(newest.resolve()))


def test_no_supported_interpreter_is_one_clear_line(tmp_path):
    """Started by an unsupported Python, with nothing else found: exit status 1, one line naming
    what is needed (exit status 2)."""
    _fake(tmp_path, "3.10.4")
    _fake(tmp_path, "3.13.0", works=False)      # a pyenv shim without a version selected
    fake_py = tmp_path / "versions" / "3.10.4" / "bin" / "python3.10"
    env = dict(os.environ, PYENV_ROOT=str(tmp_path), PATH="/nonexistent")
    code = ("import runpy, sys; sys.executable = sys.argv[1]; sys.argv = ['run.py', 'main'];"
            f"runpy.run_path({str(ROOT / 'run.py')!r}, run_name='__main__')")
    p = subprocess.run([sys.executable, "-c", code, str(fake_py)], capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "no supported Python found" in lines[0] and "python3.11 or python3.12 or python3.13" \
        in lines[0], p.stderr

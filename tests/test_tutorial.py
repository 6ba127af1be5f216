"""The tutorial (docs/tutorial.md), followed word for word: every ``$ `` command of its console
blocks runs, in order, in a fresh folder, and does what the page says (issue 29: a new 4-link
system verified and a 20-run study, with no step that needs the source); then the edit the page
suggests, a flipped damping, fails."""
from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "tutorial.md"


def commands() -> list[str]:
    """The ``$ `` lines of the page's console blocks, in order."""
    blocks = re.findall(r"```console\n(.*?)```", PAGE.read_text(), re.S)
    return [ln[2:].strip() for b in blocks for ln in b.splitlines() if ln.startswith("$ ")]


def test_the_tutorial_runs_as_written(tmp_path):
    cmds = commands()
    assert [c.split()[:3] for c in cmds] == [["python", "-m", "harness"]] * 3 + [["pytest", "--bench",
                                                                                   "my_arm/my_arm.toml"]]
    env = dict(os.environ, PATH=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))
    out = []
    for c in cmds:                        # the venv's python and pytest, as after `. .venv/bin/activate`
        p = subprocess.run(shlex.split(c), capture_output=True, text=True, cwd=tmp_path, env=env, timeout=1200)
        assert p.returncode == 0, (c, p.stdout[-2000:], p.stderr[-2000:])
        out.append(p.stdout + p.stderr)
    # what the page says each step does
    written = {q.name for q in (tmp_path / "my_arm").iterdir()} - {"__pycache__"}
    assert written == {"MyArm.mo", "system.py", "my_arm.toml",
                                                                 "mc_my_arm.toml", "README.md"}
    assert "my_arm: PASS (1 pass, 0 fail; 0 inconclusive)" in out[1]
    assert (tmp_path / "fmus" / "fmi2" / "MyArm.fmu").is_file() and (tmp_path / "reports" / "my_arm" /
                                                                      "index.html").is_file()
    run = json.loads((tmp_path / "reports" / "my_arm" / "summary.json").read_text())["runs"][0]
    checks = {c["name"]: c for c in run["checks"]}
    assert set(checks) == {"run", "energy_balance", "lyapunov", "reach", "nullspace", "stability"}
    assert checks["stability"]["details"]["zero_modes"] == 2           # the 2-D set of the page
    assert "mc_my_arm: PASS (20 pass, 0 fail; 0 inconclusive" in out[2]
    assert (tmp_path / "reports" / "mc_my_arm" / "results.sqlite").is_file()
    assert "6 passed" in out[3]
    # the page's "things to try": a flipped damping fails, naming lyapunov (issue 29 item 1)
    folder = tmp_path / "my_arm"
    (folder / "broken.toml").write_text((folder / "my_arm.toml").read_text()
                                        .replace('name = "my_arm"', 'name = "broken"')
                                        .replace("[controller]\n", '[controller]\nfault = "flip_damping"\n'))
    p = subprocess.run([sys.executable, "-m", "harness", "verify", "my_arm/broken.toml", "--no-build"],
                       capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600)
    assert p.returncode == 1 and "broken: FAIL" in p.stderr, p.stderr
    run = json.loads((tmp_path / "reports" / "broken" / "summary.json").read_text())["runs"][0]
    assert {c["name"]: c["verdict"] for c in run["checks"]}["lyapunov"] == "fail"

#!/usr/bin/env python3
"""Set up and run the bench with nothing but python3 and gcc on the machine.

    python3 run.py main     # build FMUs into fmus/, run the default study, write reports/
    python3 run.py test     # run the test suite through tox

Both create ``.venv/`` on first use (pinned dependencies from pyproject.toml) and reuse it.
"""
from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
PY = VENV / "bin" / "python"
STAMP = VENV / ".installed"


def sh(*cmd: str | os.PathLike) -> None:
    print("+", " ".join(map(str, cmd)), flush=True)
    subprocess.run([str(c) for c in cmd], check=True, cwd=ROOT)


def ensure_venv(extra: tuple[str, ...] = ()) -> None:
    key = (ROOT / "pyproject.toml").read_text() + repr(extra)
    if PY.exists() and STAMP.exists() and STAMP.read_text() == key:
        return
    if not PY.exists():
        venv.EnvBuilder(with_pip=True, clear=True).create(VENV)
    sh(PY, "-m", "pip", "install", "--quiet", "--upgrade", "pip==25.3")
    sh(PY, "-m", "pip", "install", "--quiet", "-e", ".[test]", *extra)
    STAMP.write_text(key)


def ensure_chromium() -> None:
    """The report's screenshot test renders the page in Debian's headless Chromium."""
    import shutil

    if shutil.which("chromium") or shutil.which("chromium-browser"):
        return
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        print("warning: chromium is missing and cannot be installed here (needs root and apt-get); "
              "the browser screenshot test will fail", file=sys.stderr)
        return
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    subprocess.run(["apt-get", "update", "-qq"], check=True, env=env)
    subprocess.run(["apt-get", "install", "-y", "-qq", "--no-install-recommends", "chromium"], check=True, env=env)


def ensure_sundials() -> None:
    """The optional CVODE cross-check build (``harness.build``, integrator "cvode") links SUNDIALS
    statically: unpack Debian's libsundials-dev (its headers and static libraries, none of its
    dependencies) into .venv/sundials. Best effort: without it that one test is skipped."""
    import shutil

    dest = VENV / "sundials"
    if (dest / "usr" / "include" / "cvode" / "cvode.h").exists() or Path("/usr/include/cvode/cvode.h").exists():
        return
    if not (shutil.which("apt-get") and shutil.which("dpkg-deb")):
        print("warning: apt-get/dpkg-deb missing: the CVODE cross-check test will be skipped", file=sys.stderr)
        return
    debs = VENV / "sundials-deb"
    debs.mkdir(parents=True, exist_ok=True)
    get = ["apt-get", "download", "-qq", "libsundials-dev"]
    if subprocess.run(get, cwd=debs, capture_output=True).returncode != 0 and os.geteuid() == 0:
        subprocess.run(["apt-get", "update", "-qq"], capture_output=True)
        subprocess.run(get, cwd=debs, capture_output=True)
    found = sorted(debs.glob("libsundials-dev_*.deb"))
    if not found:
        print("warning: could not download libsundials-dev: the CVODE cross-check test will be skipped",
              file=sys.stderr)
        return
    subprocess.run(["dpkg-deb", "-x", str(found[-1]), str(dest)], check=True)


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("main", "test"):
        print(__doc__)
        return 2
    if argv[0] == "main":
        ensure_venv()
        return subprocess.run([str(PY), "-m", "harness", "run", *argv[1:]], cwd=ROOT).returncode
    ensure_venv(("tox==4.68.3",))
    ensure_chromium()
    ensure_sundials()
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([str(PY), "-m", "tox", "-e", "py311", "--", *argv[1:]], cwd=ROOT, env=env).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

#!/usr/bin/env python3
"""Set up and run the bench with nothing but python3 and gcc on the machine.

    python3 run.py main     # build FMUs into fmus/, run the default study, write reports/
    python3 run.py test     # run the test suite through tox

Both create ``.venv/`` on first use, with the newest supported Python found (3.11 to 3.13:
this interpreter, ``python3.13`` ... on PATH, pyenv's versions) and the exact versions of
``constraints.txt``, and reuse it. ``test`` runs tox: the full suite on the newest supported Python and, beside
it (two environments at a time, ``BENCH_TOX_PARALLEL=1`` for one), the lint (ruff, mypy), the
docs build, the main job on 3.11 and the gating studies as pytest items (the bench's plugin) on
3.12.
``BENCH_TOX_ENVS=py313,lint python3 run.py test`` runs only some of them.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
PY = VENV / "bin" / "python"
STAMP = VENV / ".installed"
#: the Python versions the bench supports (pyproject.toml: requires-python >= 3.11)
SUPPORTED = ((3, 11), (3, 12), (3, 13))
#: tox environments of `run.py test`: the lint, the docs, the full suite on the newest, smoke runs on the others
TOX_ENVS = "py313,lint,docs,py311,py312"
#: tox environments run at once (BENCH_TOX_PARALLEL): the suite on one, the others after each other beside it
TOX_PARALLEL = "2"


def sh(*cmd: str | os.PathLike) -> None:
    print("+", " ".join(map(str, cmd)), flush=True)
    subprocess.run([str(c) for c in cmd], check=True, cwd=ROOT)


def _version(python: str) -> tuple[int, int] | None:
    """(major, minor) of an interpreter, or None when it does not run (a pyenv shim without a
    version selected answers with an error)."""
    try:
        out = subprocess.run([python, "-c", "import sys; print(*sys.version_info[:2])"], capture_output=True,
                             text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    parts = out.stdout.split()
    return (int(parts[0]), int(parts[1])) if out.returncode == 0 and len(parts) == 2 else None


def interpreters() -> dict[tuple[int, int], str]:
    """The supported interpreters found: this one, ``python3.X`` on PATH, pyenv's versions."""
    import glob
    import shutil

    pyenv = os.environ.get("PYENV_ROOT") or str(Path.home() / ".pyenv")
    cands = [sys.executable]
    for major, minor in SUPPORTED:
        cands += sorted(glob.glob(f"{pyenv}/versions/{major}.{minor}.*/bin/python{major}.{minor}"), reverse=True)
        cands.append(shutil.which(f"python{major}.{minor}") or "")
    found: dict[tuple[int, int], str] = {}
    for c in filter(None, cands):
        v = _version(c)
        if v in SUPPORTED and v not in found:
            found[v] = str(Path(c).resolve()) if "/shims/" not in c else c
    return found


def newest() -> tuple[tuple[int, int], str]:
    found = interpreters()
    if not found:
        names = " or ".join(f"python{a}.{b}" for a, b in SUPPORTED)
        print(f"error: no supported Python found: the bench needs {names} "
              f"(looked at {sys.executable}, PATH and pyenv's versions)", file=sys.stderr)
        sys.exit(2)
    v = max(found)
    return v, found[v]


def ensure_venv(extra: tuple[str, ...] = ()) -> None:
    version, python = newest()
    print(f"run.py: Python {version[0]}.{version[1]} ({python})", flush=True)
    key = (ROOT / "pyproject.toml").read_text() + (ROOT / "constraints.txt").read_text() + repr(extra) + python
    if PY.exists() and STAMP.exists() and STAMP.read_text() == key and _version(str(PY)) == version:
        return
    if not PY.exists() or _version(str(PY)) != version:
        subprocess.run([python, "-m", "venv", "--clear", str(VENV)], check=True)
    sh(PY, "-m", "pip", "install", "--quiet", "--upgrade", "pip==25.3")
    sh(PY, "-m", "pip", "install", "--quiet", "-c", "constraints.txt", "-e", ".[test]", *extra)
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
    """The optional CVODE cross-check build (``harness.toolchain.build``, integrator "cvode") links SUNDIALS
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
    ensure_venv(("tox",))
    ensure_chromium()
    ensure_sundials()
    env = dict(os.environ, MPLBACKEND="Agg")
    found = interpreters()
    for (major, minor), python in found.items():     # tox.ini names them by these variables
        env[f"BENCH_PY{major}{minor}"] = python
    # tox's packaging environments look interpreters up by version (cpython313) on PATH, where
    # pyenv's shims answer only with PYENV_VERSION set: their own folders, after everything else
    extra = [str(Path(p).parent) for p in found.values() if "/shims/" not in p]
    env["PATH"] = os.pathsep.join([env.get("PATH", ""), *dict.fromkeys(extra)])
    envs = os.environ.get("BENCH_TOX_ENVS", TOX_ENVS)
    missing = [f"{a}.{b}" for a, b in SUPPORTED if f"py{a}{b}" in envs and (a, b) not in found]
    if missing:
        print(f"error: no Python {', '.join(missing)} found for the tox environments {envs} "
              f"(BENCH_TOX_ENVS selects fewer)", file=sys.stderr)
        return 2
    par = os.environ.get("BENCH_TOX_PARALLEL", TOX_PARALLEL)
    cmd = [str(PY), "-m", "tox", *(["-p", par, "--parallel-live"] if par not in ("", "0", "1") else []), "-e", envs]
    return subprocess.run([*cmd, "--", *argv[1:]], cwd=ROOT, env=env).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

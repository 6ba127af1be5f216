"""Mutation testing of the checks with mutmut (not in CI: it takes minutes to hours).

Copies the tracked files of the checkout to ``build/mutation/``, writes a mutmut
configuration there, mutates ``harness/checks/*.py`` (the generic checks; ``--system`` adds the
handwriting and finger checks) and runs the tests that exercise them on each mutant. Prints
the surviving mutants and writes them to ``build/mutation/survivors.txt``.

    python benchmarks/mutation.py [--system] [--max-children N]

mutmut (3.8.1 from PyPI) is installed into the running environment when missing.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTMUT = "mutmut==3.8.1"

#: fast: the generic checks on made-up signals; system: the one-criterion runs on the FMUs too
TESTS = {"fast": ["tests/test_checks_exact.py", "tests/test_checks_can_fail.py", "tests/test_verdicts.py", "-k",
                  "generic or checks_exact or converges_on_series or three_outcomes or negative_gain"],
         "system": ["tests/test_checks_exact.py", "tests/test_checks_can_fail.py", "tests/test_energy_split.py"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--system", action="store_true", help="also mutate the systems' checks (slow: FMU runs per mutant)")
    ap.add_argument("--max-children", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args(argv)
    try:
        import mutmut  # noqa: F401
    except ImportError:
        subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", MUTMUT], check=True)
    work = ROOT / "build" / "mutation"
    if work.exists():
        shutil.rmtree(work)
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    for f in files:
        (work / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, work / f)
    generic = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "harness" / "checks").glob("*.py"))
    mutate = generic + (["harness/systems/handwriting/checks.py", "harness/systems/finger/checks.py"]
                        if args.system else [])
    tests = TESTS["system" if args.system else "fast"]
    (work / "setup.cfg").write_text("[mutmut]\nsource_paths = harness\nonly_mutate =\n"
                                    + "".join(f"    {m}\n" for m in mutate)
                                    + "also_copy =\n    scenarios\n    models\n    studies\n    examples\n"
                                    + "pytest_add_cli_args_test_selection =\n" + "".join(f"    {t}\n" for t in tests))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    rc = subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", str(args.max_children)],
                        cwd=work, env=env).returncode
    res = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=work, env=env,
                         capture_output=True, text=True)
    if res.returncode != 0:             # older mutmut: no --all
        res = subprocess.run([sys.executable, "-m", "mutmut", "results"], cwd=work, env=env, capture_output=True,
                             text=True)
    counts: dict[str, int] = {}
    for ln in res.stdout.splitlines():
        if ": " in ln:
            counts[ln.rsplit(": ", 1)[1].strip()] = counts.get(ln.rsplit(": ", 1)[1].strip(), 0) + 1
    survivors = [ln.strip() for ln in res.stdout.splitlines() if ln.strip().endswith(": survived")]
    (work / "survivors.txt").write_text("\n".join(survivors) + "\n")
    for s in survivors:
        name = s.split(":")[0]
        diff = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=work, env=env,
                              capture_output=True, text=True).stdout
        print(diff)
    print(f"{len(survivors)} surviving mutants (list: {work / 'survivors.txt'}); by status: {counts}; "
          f"mutmut exit status {rc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Command line of the bench: ``python -m harness <command>``.

Commands
--------
build
    Compile every model in ``models/`` into FMI 2.0 and 3.0 FMUs in ``fmus/``.
run
    The main job: build, then run the default studies and write their reports.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path.cwd()


def _cmd_build(args) -> int:
    from .build import build_all

    results, errors = build_all(Path(args.models), Path(args.out))
    if errors:
        print(f"{len(errors)} model(s) failed to build", file=sys.stderr)
        return 1
    if not results:
        print(f"no .mo files in {args.models}", file=sys.stderr)
        return 1
    return 0


def _cmd_run(args) -> int:
    rc = _cmd_build(args)
    if rc:
        return rc
    from .paper import reproduce

    out = Path(args.reports) / "paper"
    reproduce(Path(args.out), out, Path(args.scenarios))
    print(f"wrote {out}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m harness", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    for name, fn, help_ in (("build", _cmd_build, "build FMUs from models/"),
                            ("run", _cmd_run, "main job: build, run the default studies, write reports")):
        sp = sub.add_parser(name, help=help_)
        sp.add_argument("--models", default="models", help="folder of .mo files (default: models)")
        sp.add_argument("--out", default="fmus", help="folder for the FMUs (default: fmus)")
        sp.add_argument("--reports", default="reports", help="folder for reports (default: reports)")
        sp.add_argument("--scenarios", default="scenarios", help="folder of scenario files (default: scenarios)")
        sp.set_defaults(func=fn)
    args = p.parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

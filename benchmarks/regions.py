"""Run the shipped region searches (studies/region/*.toml) and keep their results.

Each search is resumable (its levels are Monte-Carlo studies with SQLite stores under
``build/region/``); the estimates, the plots and the level tables are copied to
``reports/region/<study>/`` (kept in git: the README's table of δ* quotes them), and
``reports/region/summary.md`` gets the table. Takes about an hour on 2 cores.

    python benchmarks/regions.py [STUDY.toml ...] [--workers N]
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from harness.studies.region import load_region, run_region  # noqa: E402

KEEP = ("region.json", "region.csv", "region_delta.svg", "region_r.svg")   # the HTML page stays in build/region


def _row(s: dict, param: str, e: dict) -> str:
    """One line of the summary table: the estimate, the failures at it and at the smallest
    level that did not hold."""
    frac = lambda lv: f"{lv['failures']}/{lv['n']}"
    levels = [lv for lv in s["levels"] if lv["param"] == param]
    at = [lv for lv in levels if lv["value"] == e["estimate"]]
    failing = sorted((lv for lv in levels if not lv["passed"]), key=lambda lv: lv["value"])
    gated = ", ".join(s["gated_checks"]) if isinstance(s["gated_checks"], list) else "all"
    fixed = ", ".join(f"{k} = {v:g}" for k, v in e["fixed"].items())
    est = f"≥ {e['estimate']:.4g}" if e["at_top_of_bracket"] else f"{e['estimate']:.4g} (+{e['resolution']:.2g})"
    at_est = frac(at[0]) if at else "–"
    first_fail = f"{frac(failing[0])} at {failing[0]['value']:.4g}" if failing else "–"
    return (f"| {s['study']} | {gated} | {param}* at {fixed} | {est} | {at_est} | {first_fail} "
            f"| {s['runs_per_level']}, ≤ {s['max_fail_prob']:g} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("studies", nargs="*", type=Path)
    ap.add_argument("--workers", type=int)
    ap.add_argument("--fmus", type=Path, default=ROOT / "fmus")
    ap.add_argument("--summary-only", action="store_true", help="only rewrite reports/region/summary.md")
    args = ap.parse_args(argv)
    files = [] if args.summary_only else (args.studies or sorted((ROOT / "studies" / "region").glob("*.toml")))
    scratch, keep = ROOT / "build" / "region", ROOT / "reports" / "region"
    for f in files:
        rspec = load_region(f)
        t0 = time.monotonic()
        res = run_region(rspec, args.fmus, scratch, workers=args.workers)
        dest = keep / rspec.name
        dest.mkdir(parents=True, exist_ok=True)
        for name in KEEP:
            if (res.folder / name).exists():
                shutil.copy(res.folder / name, dest / name)
        summary = json.loads((dest / "region.json").read_text())
        summary["wall_s_this_sitting"] = round(time.monotonic() - t0, 1)
        (dest / "region.json").write_text(json.dumps(summary, indent=2))
    rows = [_row(json.loads(d.read_text()), param, e)
            for d in sorted(keep.glob("*/region.json")) for param, e in json.loads(d.read_text())["estimates"].items()]
    table = ("| study | gated checks | estimate | value [√J] | failures at the estimate | smallest failing level "
             "| runs per level, level |\n|---|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n")
    (keep / "summary.md").write_text(table)
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Command line of the manifold-stability bench (``manifold-bench``, or ``python -m harness``).

Commands
--------
build
    Compile every model in ``models/`` into FMI 2.0 and 3.0 FMUs in ``fmus/``.
verify
    Run scenario files, check every run, write ``reports/<study>/``; exit 1 if a check fails.
run
    The main job: build, then every system's jobs (:attr:`harness.spec.system.System.jobs`):
    the handwriting robot's reproduction of the paper (``reports/paper``, informational) and
    default study (``reports/default``), the finger study of Section 3 (``reports/finger``);
    the exit code is 1 when a gating job fails.
simulate
    Simulate any FMU open loop (CS or ME, with events) and write a CSV of its outputs.

Exit status: 0 success, 1 a check failed, 2 bad input (one line on stderr naming the file,
key or variable; ``--debug`` shows the traceback).

Verdict lines and results are printed whatever the level; what the bench does on the way
(FMUs built, progress, warnings) is logged to stderr: ``-v`` adds debug messages (each
naming its module, FMUs' own log messages among them), ``-q`` leaves warnings and errors
only, ``-q -q`` errors only.
"""
from __future__ import annotations

import argparse
import logging
import math
import sys
import typing
from pathlib import Path

from harness.report.exporters import TABLE_FORMATS
from harness.studies.progress import TIMEOUT_S
from harness.toolchain import INTEGRATORS

log = logging.getLogger("harness.cli")

ROOT = Path.cwd()


__all__ = ["ROOT", "UsageError", "main", "USER_ERRORS", "cli"]


def _cmd_build(args) -> int:
    from harness.toolchain.build import build_all

    if not Path(args.models).is_dir():
        raise UsageError(f"--models {args.models}: no such folder")
    results, errors = build_all(Path(args.models), Path(args.out), integrator=getattr(args, "integrator", "limex"))
    if errors:                    # each broken model is one "error: file:line:col: ..." line above
        return 2
    if not results:
        raise UsageError(f"no .mo files in {args.models}")
    from harness.toolchain.crosscheck import write_system_cases
    from harness.toolchain.ctlfmu import build_system_controllers

    found = _systems_in(Path(args.models))
    build_system_controllers(found, Path(args.out))
    write_system_cases(found, Path(args.out))
    return 0


def _systems_in(folder: Path) -> list:
    """The systems whose model lives in ``folder``: registered ones, and a ``system.py`` there."""
    from harness.spec import registry as systems

    folder = folder.resolve()
    found = [s for s in systems.registry().values()
             if s.model_file is not None and Path(s.model_file).resolve().parent == folder]
    if (folder / "system.py").exists():
        s = systems.load_path(folder, str(folder / "system.py"))
        if s not in found:
            found.append(s)
    return found


def _parse_thresholds(items) -> dict[str, float]:
    """``--threshold NAME=VALUE`` items; names are checked against the known thresholds (the
    shared ones and those of every system loaded so far: parse after loading the scenarios)."""
    from harness.checks import thresholds_for

    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--threshold takes NAME=VALUE, got {item!r}")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise UsageError(f"--threshold {name}: {value!r} is not a number") from None
        if not math.isfinite(out[name.strip()]):
            raise UsageError(f"--threshold {name}: {value!r} is not a finite number (a NaN or inf threshold would "
                             "decide every verdict the same way)")
    thresholds_for(None, out)          # ThresholdError naming an unknown one and the closest names
    return out


class UsageError(ValueError):
    """A command-line argument that does not fit (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors as one line on stderr and exit status 2 (no usage block)."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"error: {self.prog}: {' '.join(message.split())} (see --help)\n")


def _parse_starts(items, fmu) -> dict:
    """``--start NAME=VALUE``: arrays as space- or comma-separated values."""
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--start takes NAME=VALUE, got {item!r}")
        v = fmu.variable(name.strip())            # BindingError naming the FMU and the closest names
        out[v.name] = value.replace(",", " ").split() if v.shape else value
    return out


def _cmd_simulate(args) -> int:
    from harness.fmi.fmu import FMU
    from harness.fmi.simulation import read_input_csv, simulate_fmu

    with FMU(args.fmu) as fmu:
        inputs = read_input_csv(args.input, fmu) if args.input else None
        outputs = [n.strip() for n in args.outputs.split(",")] if args.outputs else None
        try:
            res = simulate_fmu(fmu, args.interface, args.start_time, args.stop_time, args.step, inputs,
                               _parse_starts(args.start, fmu), outputs, args.tolerance)
        except ValueError as exc:            # an experiment that cannot be run: the user's numbers
            raise UsageError(f"{args.fmu}: {exc}") from None
    out = Path(args.output or f"{Path(args.fmu).stem}_out.csv")
    from harness.base.atomic import replace_file

    with replace_file(out, "write the simulation result") as tmp:
        res.to_csv(tmp)
    end = f"; the FMU asked to terminate at t = {res.terminated_at:g} s" if res.terminated_at is not None else ""
    print(f"{args.fmu}: {args.interface}, {len(res.t)} output points from t = {res.t[0]:g} to {res.t[-1]:g} s, "
          f"{res.events} events{end}; wrote {out}", file=sys.stderr)
    return 0


def _verdict(rep, reports: str, informational: str = "") -> int:
    """The study's verdict line; ``informational``: why its verdict does not gate the exit status."""
    why = f"; informational, does not gate the exit status: {informational}" if informational else ""
    print(f"{rep.name}: {'PASS' if rep.passed else 'FAIL'} ({rep.verdict_text()}{why}); "
          f"report: {Path(reports) / rep.name / 'index.html'}", file=sys.stderr)
    return 0 if rep.passed else 1


def _build_systems(scenarios, out: Path, controllers: bool = False) -> None:
    """Build the model of each system the scenarios name (its ``model_file``) into ``out``, and
    its controller FMUs when ``controllers`` or a scenario names one of them."""
    from harness.spec import registry as systems
    from harness.toolchain.build import build_model

    files = {}
    for s in scenarios:
        sys_ = systems.of(s)
        if sys_.model_file is None:
            raise UsageError(f"{s.source or s.name}: system {sys_.name!r} has no model to build; give --fmu or a "
                             "scenario 'fmu'")
        files[str(sys_.model_file)] = sys_.model_file
    for mo in files.values():
        res = build_model(Path(mo), out)
        for v, p in sorted(res.fmus.items()):
            log.info("built %s (FMI %d.0, ME+CS)", p, v)
    named = {systems.of(s).name: systems.of(s) for s in scenarios
             if controllers or (s.controller_fmu and not s.controller_fmu.endswith(".fmu"))}
    if named:
        from harness.toolchain.ctlfmu import build_system_controllers

        build_system_controllers(named.values(), out)


def _cmd_verify(args) -> int:
    from dataclasses import replace

    from harness.studies.verify import load_all, verify

    scen = [_with_law_mode(s, args) for s in load_all(args.scenario or _default_scenarios(args.scenarios))]
    if args.fmu:                           # a plant exported by another tool: nothing to build
        if not Path(args.fmu).is_file():
            raise UsageError(f"--fmu {args.fmu}: no such FMU file")
        scen = [replace(s, fmu=str(Path(args.fmu).resolve())) for s in scen]
    overrides = _parse_thresholds(args.threshold)     # the systems of the scenarios are loaded now
    if not args.no_build:
        _build_systems([s for s in scen if not s.fmu], Path(args.out))
    if any(s.fmu for s in scen):           # a missing or mistyped signal: BindingError before any run
        from harness.fmi.fmu import FMU
        from harness.sim.cosim import bind

        for s in scen:
            if s.fmu:
                with FMU(s.fmu) as f:
                    bind(f, s.make_controller())
    box = _box(args)
    for s in scen:
        _require_plant(s, args)
    if args.accept and not args.baseline:
        raise UsageError("--accept writes the baseline: give --baseline DIR too")
    study = args.study if args.study is not None else (scen[0].name if len(scen) == 1 else "verify")
    rep = verify(study, scen, Path(args.out), Path(args.reports), overrides, isolate=box,
                 timeout_s=args.timeout, baseline=Path(args.baseline) if args.baseline else None,
                 accept=args.accept)
    if args.accept:
        log.info("accepted %d run(s) as the baseline in %s", len(rep.runs), args.baseline)
    return _verdict(rep, args.reports)


def _require_plant(s, args) -> None:
    """A plant FMU that is missing fails every run: a usage error, before any run is started."""
    plant = s.plant_fmu(args.out)
    if not plant.is_file():
        raise UsageError(f"{plant}: no such FMU file" + (" (drop --no-build to build it, or give --out)"
                                                         if args.no_build else ""))


def _default_scenarios(folder: str) -> list[str]:
    """The scenario ``verify`` runs when given none: the first system's (in name order) that names one."""
    from harness.spec import registry as systems

    named = [s.default_scenario for _, s in sorted(systems.registry().items()) if s.default_scenario]
    if not named:
        raise UsageError("verify: give a scenario file (no system names a default one)")
    return [str(Path(folder) / named[0])]


def _box(args):
    """``--isolate`` with its ``--limit`` options: False, or the Box to run FMUs in."""
    from harness.studies.sandbox import Box

    if args.limit and not args.isolate:
        raise UsageError("--limit sets a limit of the --isolate box: give --isolate too")
    if not args.isolate:
        return False
    try:
        return Box.parse(args.limit or ())
    except ValueError as exc:
        raise UsageError(f"--limit: {exc}") from None


def _cmd_run(args) -> int:
    """Main job: build, then every system's jobs (their reports and verdict lines); the exit
    status is 1 when a gating job fails."""
    rc = _cmd_build(args)
    if rc:
        return rc
    from harness.spec import registry as systems
    from harness.spec.system import JobContext

    ctx = JobContext(fmu_dir=Path(args.out), reports=Path(args.reports), scenarios=Path(args.scenarios),
                     overrides=_parse_thresholds(args.threshold))
    jobs = sorted(((job.order, s.name, job) for s in systems.registry().values() for job in s.jobs),
                  key=lambda x: (x[0], x[1]))
    for _, _, job in jobs:
        rep = job.run(ctx)
        failed = _verdict(rep, args.reports, informational="" if job.gates else job.informational)
        if job.gates:
            rc = max(rc, failed)
    return rc


def _cmd_mc(args) -> int:
    from dataclasses import replace

    from harness.studies.montecarlo import load_study, run_study

    spec = load_study(args.study_file)
    if args.runs is not None:
        from harness.base.limits import check_runs

        check_runs(args.runs, "--runs")
        spec = replace(spec, runs=args.runs)
    box = _box(args)
    if box:
        spec = replace(spec, box=box)
    spec = replace(spec, base=_with_law_mode(spec.base, args))
    overrides = _parse_thresholds(args.threshold)
    if not args.no_build and not spec.base.fmu:
        _build_systems([spec.base], Path(args.out))
    if not args.scheduler:                  # a cluster's workers may see another file system
        _require_plant(spec.base, args)
    out = run_study(spec, Path(args.out), Path(args.reports), workers=args.workers, scheduler=args.scheduler,
                    overrides=overrides, write_html=not args.no_report, connect_timeout_s=args.scheduler_timeout)
    for fmt in args.export or ():
        from harness.studies.montecarlo import export

        for p in export(out.folder, fmt):
            log.info("wrote %s", p)
    where = (f"results: {out.folder / 'results.sqlite'} (no report written)" if args.no_report
             else f"report: {out.folder / 'index.html'}")
    from harness.studies.mcreport import verdict_line
    from harness.studies.montecarlo import ResultStore, checks_of

    store = ResultStore(out.folder / "results.sqlite")
    try:
        text = verdict_line(store.results(), checks_of(spec))
    finally:
        store.close()
    gate = f"the gate allows a failure fraction of {spec.max_fail_fraction:g}" + (
        f" and an inconclusive fraction of {spec.max_inconclusive_fraction:g}" if spec.max_inconclusive_fraction < 1
        else "")
    print(f"{spec.name}: {'PASS' if out.passed else 'FAIL'} ({text}; {gate}; {out.wall_s:.1f} s); {where}",
          file=sys.stderr)
    return 0 if out.passed else 1


def _cmd_region(args) -> int:
    from harness.studies.region import load_region, run_region

    rspec = load_region(args.study_file)
    if not args.no_build and not rspec.study.base.fmu:
        _build_systems([rspec.study.base], Path(args.out))
    res = run_region(rspec, Path(args.out), Path(args.reports), workers=args.workers, scheduler=args.scheduler,
                     overrides=_parse_thresholds(args.threshold), connect_timeout_s=args.scheduler_timeout)
    for s in res.searches:
        print(f"{rspec.name}: {s.param}* {'>=' if s.at_top else '='} {s.estimate:.4g} "
              f"({', '.join(f'{k} = {v:g}' for k, v in s.fixed.items())})")
    log.info("report: %s", res.folder / "index.html")
    return 0


def _positive(text: str) -> float:
    """An argparse type: a finite positive number."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite positive number")
    return v


def _cmd_replay(args) -> int:
    from harness.report.verification import RunRecord, StudyReport, write_report
    from harness.studies.montecarlo import load_study, replay

    spec = load_study(args.study_file)
    if not 0 <= args.run_id < spec.runs:
        raise UsageError(f"run id {args.run_id}: {spec.name} has runs 0 to {spec.runs - 1}")
    folder = Path(args.reports) / spec.name
    s, r, checks = replay(folder, args.run_id, Path(args.out), spec)
    rep = StudyReport(name=f"{spec.name}-replay-{args.run_id}",
                      description=f"replay of run {args.run_id} of {spec.name}",
                      runs=[RunRecord(s, r, tuple(checks))])
    index = write_report(rep, folder / "replays" / str(args.run_id), kind="replay")
    for c in checks:
        print(f"{c.name:11s} {c.verdict}  {c.message}")
    log.info("trajectory and report: %s", index.parent)
    return 0 if rep.passed else 1


def _cmd_export_ssp(args) -> int:
    from dataclasses import replace

    from harness.spec.registry import load_scenario
    from harness.toolchain.ssp import export_ssp

    s = load_scenario(args.scenario)
    if args.controller_fmu:
        s = replace(s, controller_fmu=args.controller_fmu)
    if not args.no_build:
        _build_systems([] if s.fmu else [s], Path(args.out), controllers=True)
    out = Path(args.output) if args.output else Path(f"{s.name}.ssp")
    exp = export_ssp(s, Path(args.out), out, version=args.ssp_version)
    for w in exp.warnings:
        log.warning("%s", w)
    log.info("wrote %s (SSP %s: %s + %s, %d connections, %g s at h = %g s)", exp.path, exp.version, exp.plant_fmu,
             exp.controller_fmu, len(exp.connections), exp.stop_time, exp.step)
    return 0


def _cmd_schemas(args) -> int:
    from harness.studies.schemas import write_schemas

    for path in write_schemas(Path(args.out)):
        print(f"wrote {path}", file=sys.stderr)
    return 0


def _cmd_new_system(args) -> int:
    from harness.studies.newsystem import new_system

    folder = new_system(args.name, args.joints, Path(args.dir))
    print(f"wrote {folder}/: {', '.join(sorted(p.name for p in folder.iterdir()))}", file=sys.stderr)
    print(f"next: python -m harness verify {folder.as_posix()}/{args.name}.toml", file=sys.stderr)
    return 0


def _cmd_crosscheck(args) -> int:
    from harness.fmi.compare import Tolerance
    from harness.toolchain.crosscheck import check_tree

    tol = Tolerance(abs=args.abs, rel=args.rel, time_shift=args.time_shift)
    results = check_tree(Path(args.dir), tol, report=Path(args.report), criterion=args.criterion)
    for r in results:
        if r.signals:
            worst = max(c.max_abs_error for c in r.signals)
            print(f"{r.verdict:7s}  {r.folder}  ({r.interface}; {r.message}; max error {worst:.3g})")
        else:
            print(f"{r.verdict:7s}  {r.folder}  ({r.interface}; {r.message})")
        for c in r.signals:
            if not c.passed:
                print(f"      {c.name}: {c.message}")
    n = {v: sum(r.verdict == v for r in results) for v in ("PASS", "FAIL", "SKIPPED", "ERROR")}
    print(f"{n['PASS']}/{len(results)} cross-check folders pass, {n['FAIL']} fail, {n['SKIPPED']} skipped, "
          f"{n['ERROR']} cannot be checked; verdicts in {Path(args.report) / 'crosscheck.json'} and a "
          "passed/failed file in each folder", file=sys.stderr)
    return 1 if any(r.fails for r in results) else 0


def _isolate_options(sp) -> None:
    sp.add_argument("--isolate", action="store_true",
                    help="run FMUs in a boxed process (untrusted FMUs): a crash fails one run; limits on memory, CPU, "
                         "files; no network; writes only to a private folder; a clean environment")
    sp.add_argument("--limit", action="append", metavar="NAME=VALUE",
                    help="a limit of the --isolate box: address_space=8G, cpu_s=600 (per run), file_size=1G, "
                         "open_files=256, network=false")


def _prog() -> str:
    """The program's name as it was started: ``python -m harness`` or the console script."""
    arg0 = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else ""
    return "python -m harness" if arg0 in ("__main__.py", "-c", "") else arg0


#: the scenario key law_mode's values (harness.toolchain.lawcache.LAW_MODES; written out so that
#: --help does not load the runtime)
LAW_MODES = ("auto", "interpreted")


def _law_mode_option(sp) -> None:
    sp.add_argument("--law-mode", choices=LAW_MODES,
                    help="how a Python law runs, for every scenario (default: each scenario's law_mode, 'auto': "
                         "compiled into C where it can be, bit-identical; 'interpreted': in Python)")


def _with_law_mode(s, args):
    """The scenario with ``--law-mode`` applied (unchanged without it)."""
    from dataclasses import replace

    return replace(s, law_mode=args.law_mode) if getattr(args, "law_mode", None) else s


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line's parser (the CLI reference of the docs is generated from it)."""
    from harness._version import __version__

    p = _Parser(prog=prog or _prog(), description="Command line of the manifold-stability verification bench.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True)
    for name, fn, help_ in (("build", _cmd_build, "build FMUs from models/"),
                            ("run", _cmd_run, "main job: build, run the default studies, write reports"),
                            ("verify", _cmd_verify, "run scenarios, check them, write a report; exit 1 on failure")):
        sp = sub.add_parser(name, help=help_)
        sp.add_argument("--threshold", action="append", metavar="NAME=VALUE", help="override a check threshold")
        if name == "build":
            sp.add_argument("--integrator", choices=INTEGRATORS, default="limex",
                            help="doStep's integrator: limex (default), limex-dense (the same method with the "
                                 "dense LU of every state, the default before issue 14) or cvode (SUNDIALS, "
                                 "linked statically; a cross-check build, needs libsundials-dev)")
        if name == "verify":
            sp.add_argument("scenario", nargs="*",
                            help="scenario files (default: the one a system names: handwriting_eq5.toml)")
            sp.add_argument("--study", help="study name: the report goes to reports/<study> (default: the scenario's "
                                             "name for one scenario file, 'verify' for several)")
            sp.add_argument("--no-build", action="store_true", help="use the FMUs already in --out")
            sp.add_argument("--fmu", help="a plant FMU exported by another tool, used instead of building the model")
            _isolate_options(sp)
            _law_mode_option(sp)
            sp.add_argument("--baseline", metavar="DIR",
                            help="also compare every run's trajectories with the baseline stored in DIR")
            sp.add_argument("--accept", action="store_true", help="write the runs as the baseline in --baseline DIR")
            sp.add_argument("--timeout", type=_positive, default=TIMEOUT_S, metavar="S",
                            help="wall-clock limit of one run [s]: a run still going then fails with that reason "
                                 f"and the others go on (default {TIMEOUT_S:g}, as a Monte-Carlo run's)")
        sp.add_argument("--models", default="models", help="folder of .mo files (default: models)")
        sp.add_argument("--out", default="fmus", help="folder for the FMUs (default: fmus)")
        sp.add_argument("--reports", default="reports", help="folder for reports (default: reports)")
        sp.add_argument("--scenarios", default="scenarios", help="folder of scenario files (default: scenarios)")
        sp.set_defaults(func=fn)
    sp = sub.add_parser("mc", help="run (or resume) a Monte-Carlo study file")
    sp.add_argument("study_file")
    sp.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786 (default: local processes)")
    sp.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    sp.add_argument("--runs", type=int, help="override the number of runs")
    sp.add_argument("--no-build", action="store_true", help="use the FMUs already in --out")
    sp.add_argument("--no-report", action="store_true",
                    help="only run and store (results.sqlite); no HTML, CSV or JUnit report")
    sp.add_argument("--export", action="append", choices=TABLE_FORMATS,
                    help="also write the samples and results tables as samples.parquet and results.parquet")
    _isolate_options(sp)
    _law_mode_option(sp)
    sp.set_defaults(func=_cmd_mc)
    sp3 = sub.add_parser("region", help="estimate the largest delta (and r) on which every gated check holds, by "
                                        "bisection with Clopper-Pearson bounds (a study file with a [region] table)")
    sp3.add_argument("study_file")
    sp3.add_argument("--scheduler", help="Dask scheduler address (default: local processes)")
    sp3.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    sp3.add_argument("--no-build", action="store_true", help="use the FMUs already in --out")
    sp3.set_defaults(func=_cmd_region)
    for sp_ in (sp, sp3):
        sp_.add_argument("--scheduler-timeout", type=_positive, default=30.0, metavar="S",
                         help="how long connecting to the Dask scheduler may take [s] (default 30)")
    sp2 = sub.add_parser("replay", help="re-run one sample of a Monte-Carlo study with its full trajectory")
    sp2.add_argument("study_file")
    sp2.add_argument("run_id", type=int)
    sp2.set_defaults(func=_cmd_replay)
    for sp_ in (sp, sp2, sp3):
        sp_.add_argument("--out", default="fmus", help="folder of the FMUs (default: fmus)")
        sp_.add_argument("--models", default="models")
        sp_.add_argument("--reports", default="reports", help="folder for reports (default: reports)")
        sp_.add_argument("--threshold", action="append", metavar="NAME=VALUE")
    sp = sub.add_parser("export-ssp", help="write a scenario's closed loop (plant + controller FMU) as an SSP archive")
    sp.add_argument("scenario", help="scenario file (one run: no [sweep])")
    sp.add_argument("-o", "--output", help="the .ssp to write (default: <scenario name>.ssp)")
    sp.add_argument("--ssp-version", choices=("1.0", "2.0"), default="1.0",
                    help="SSP version (1.0: what libcosim reads)")
    sp.add_argument("--controller-fmu",
                    help="a controller FMU name of the system, or a path (default: the one for the law)")
    sp.add_argument("--out", default="fmus", help="folder of the FMUs (default: fmus)")
    sp.add_argument("--no-build", action="store_true", help="use the FMUs already in --out")
    sp.set_defaults(func=_cmd_export_ssp)
    sp = sub.add_parser("new-system", help="write a working system folder to edit: a Modelica plant, system.py, "
                                           "a scenario, a small Monte-Carlo study, a README")
    sp.add_argument("name", help="the system's name (lower case, e.g. my_arm): the folder NAME/ and its files")
    sp.add_argument("--joints", type=int, default=3, help="joints of the planar arm (2 to 8; default 3)")
    sp.add_argument("--dir", default=".", help="the folder to write NAME/ into (default: the current one)")
    sp.set_defaults(func=_cmd_new_system)
    sp = sub.add_parser("schemas", help="write the JSON Schemas of scenario and study files (editors validate TOML "
                        "with a '#:schema PATH' line)")
    sp.add_argument("--out", default="schemas", help="folder to write them to (default: schemas)")
    sp.set_defaults(func=_cmd_schemas)
    sp = sub.add_parser("crosscheck", help="check every FMU of a folder tree that ships FMI cross-check files")
    sp.add_argument("dir", help="a folder in the FMI cross-check layout (<Model>.fmu, _in.csv, _ref.csv, _ref.opt)")
    sp.add_argument("--rel", type=float, default=1e-4, help="tube half-width relative to each signal's range (1e-4)")
    sp.add_argument("--abs", type=float, default=1e-9, help="tube half-width floor (1e-9)")
    sp.add_argument("--time-shift", type=float, default=0.0, help="tube widening along time [s] (0)")
    sp.add_argument("--criterion", choices=("tube", "rules"), default="tube",
                    help="tube (default): every reference point within max(--abs, --rel x range), 1,000 times "
                         "narrower than the FMI Cross-Check rules, for the bench's own FMUs; rules: the rules' "
                         "band (10 %% of the range, 2 %% of the horizon, at most 10 %% of the samples outside), "
                         "for FMUs of other tools")
    sp.add_argument("--report", default="reports/crosscheck", help="folder for crosscheck.json (reports/crosscheck)")
    sp.set_defaults(func=_cmd_crosscheck)
    sp = sub.add_parser("simulate",
                        help="simulate any FMU open loop and write a CSV of its outputs (like fmpy simulate)")
    sp.add_argument("fmu", help="the .fmu file")
    sp.add_argument("--interface", choices=("CS", "ME"), default="CS", help="Co-Simulation (default) or Model Exchange")
    sp.add_argument("--start-time", type=float, help="default: the FMU's DefaultExperiment, else 0")
    sp.add_argument("--stop-time", type=float, help="default: the FMU's DefaultExperiment, else start + 1")
    sp.add_argument("--step", type=float, help="output (and communication) step; default (and 0, the cross-check "
                    "rules' variable step): stepSize or (stop-start)/500")
    sp.add_argument("--tolerance", type=float, help="relative tolerance (default: DefaultExperiment, else 1e-6)")
    sp.add_argument("--input", help="CSV input table: time, then one column per input")
    sp.add_argument("--output", help="CSV to write (default: <model>_out.csv)")
    sp.add_argument("--outputs", help="comma-separated variables to record (default: every output)")
    sp.add_argument("--start", action="append", metavar="NAME=VALUE", help="a parameter or start value (repeatable)")
    sp.set_defaults(func=_cmd_simulate)
    for sp_ in sub.choices.values():
        sp_.add_argument("--debug", action="store_true", help="show the traceback of an error")
        sp_.add_argument("-v", "--verbose", action="count", default=0,
                         help="log more: debug messages, each naming its module (FMUs' own messages among them)")
        sp_.add_argument("-q", "--quiet", action="count", default=0,
                         help="log less: no progress or FMUs built, only warnings and errors (-qq: errors only)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from harness.base.log import configure

    configure(args.verbose, args.quiet)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        return 130
    except USER_ERRORS as exc:
        if getattr(args, "debug", False):
            raise
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return 2


def _one_line(exc: BaseException) -> str:
    msg = str(exc) if not isinstance(exc, KeyError) or type(exc).__str__ is not KeyError.__str__ else str(exc.args[0])
    return " ".join(msg.split()) or type(exc).__name__


def _user_errors() -> tuple:
    from harness.base.errors import BenchError

    return (BenchError, UsageError, FileNotFoundError, IsADirectoryError, PermissionError)


USER_ERRORS = _user_errors()


def cli(argv: list[str] | None = None) -> int:
    """The program (``manifold-bench``, ``python -m harness``): :func:`main`, then exit.

    When an FMU whose binary runs Python in this interpreter was loaded (pythonfmu), the
    process ends with ``os._exit`` after flushing its output: that binary's C++ statics
    would otherwise be destroyed after the interpreter and corrupt the heap at exit. All of
    the bench's own clean-up has run by then (FMU folders, reports, stores, Dask clients).
    """
    rc = main(argv)
    from harness.fmi.fmu import shares_interpreter

    if shares_interpreter():
        import logging
        import os

        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc


#!/usr/bin/env python3
"""Cost of a closed-loop co-simulation, measured side by side in one process and sitting.

    python benchmarks/bench_cosim.py [--fmus fmus] [--horizon 5] [--throughput-runs 200]

1. the limit: the FMU's doStep driven from a small C program, inputs from a table;
2. the harness: the full closed loop of eq (5) as a study runs it;
3. a plain FMPy loop (FMU2Slave, numpy controller), as FMPy's examples do it;
4. the continuous reference: scipy's solve_ivp (Radau) on the numpy model;
5. throughput: runs per second with 1 and 2 local workers and a 2-worker Dask cluster (the best
   of 3 studies each, alternated), beside the machine's own scaling (two copies of the limit's C
   program at once), and the peak memory of a 10,000-run study;
6. the goals of issue 30, each beside its reference in this sitting: the default verify run with
   the Python law as shipped (compiled without asking) per step against the limit, 8 such runs,
   mc_eq5 as shipped on 2 workers (with a profile of where a worker's time goes, on 20 of its
   runs, and the limit of those runs' own trajectories: each run's inputs replayed from its own
   initial state), ``simulate`` beside FMPy's ``simulate_fmu`` on the same FMU
   (``bench_simulate.py``), ``--version``, and the 2-worker scaling of short runs.

Figures and ratios are printed and written to benchmarks/results.json (``goals_issue_30``).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from harness.fmi.fmu import FMU  # noqa: E402
from harness.sim.cosim import bind, simulate  # noqa: E402
from harness.spec.registry import load_scenario  # noqa: E402
from harness.systems.handwriting.kinematics import ArmModel  # noqa: E402

EQ5 = ROOT / "scenarios" / "handwriting_eq5.toml"


def _driver(tmp: Path, fmu_path: Path, inputs: np.ndarray, h: float, tol: float, u_vrs,
            start: dict[int, float] | None = None) -> list[str]:
    """The limit driver built in ``tmp`` for the FMU, and its command line."""
    import fmpy

    with zipfile.ZipFile(fmu_path) as zf:
        zf.extractall(tmp)
    md = fmpy.read_model_description(str(fmu_path))
    exe = tmp / "limit_driver"
    inc = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(["gcc", "-O2", f"-I{inc}", str(ROOT / "benchmarks" / "limit_driver.c"), "-o", str(exe), "-ldl"],
                   check=True)
    (tmp / "u.bin").write_bytes(np.ascontiguousarray(inputs, dtype=np.float64).tobytes())
    so = tmp / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    extra = []
    if start:
        (tmp / "start.bin").write_bytes(np.array([[vr, v] for vr, v in start.items()], dtype=np.float64).tobytes())
        extra = [str(tmp / "start.bin")]
    return [str(exe), str(so), md.guid, str(tmp / "u.bin"), str(len(inputs)), repr(h), repr(tol),
            str(len(u_vrs)), *map(str, u_vrs), *extra]


def limit(fmu_path: Path, inputs: np.ndarray, h: float, tol: float, u_vrs,
          start: dict[int, float] | None = None, track=(), reads=()) -> float:
    """Seconds for len(inputs) doSteps from C (from the start values ``start``, value
    reference to value, when given: a Monte-Carlo run's own initial state). With ``track`` and
    ``reads`` (value references) the plant's side of the closed loop instead: each step also reads
    the tracked signals before its doStep and the measurements after it, as the compiled loop does."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-limit-"))
    try:
        cmd = _driver(tmp, fmu_path, inputs, h, tol, u_vrs, start)
        env = dict(os.environ, LIMIT_TRACK=",".join(map(str, track)), LIMIT_READS=",".join(map(str, reads)))
        return float(subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout.strip())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def two_at_once(fmu_path: Path, inputs: np.ndarray, h: float, tol: float, u_vrs, repeat: int = 4) -> dict:
    """The machine's own scaling of CPU-bound work on two cores: the limit driver alone and two
    copies of it at once, alternated ``repeat`` times (the minimum of each). What two workers of a
    study can reach at best in this sitting: the cores share caches, memory and (in a VM) the
    host's scheduling."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-pair-"))
    try:
        cmd = _driver(tmp, fmu_path, inputs, h, tol, u_vrs)
        alone, pair = [], []
        for _ in range(repeat):
            alone.append(float(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout))
            procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True) for _ in range(2)]
            pair.append(max(float(p.communicate()[0]) for p in procs))
        return {"alone_s": min(alone), "two_at_once_s (the slower)": min(pair), "scaling": 2 * min(alone) / min(pair)}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def build_integrators(out: Path) -> dict[str, Path]:
    """The plant built with today's default integrator and with the one before issue 14."""
    from harness.toolchain.build import build_model

    paths = {}
    for integ in ("limex", "limex-dense"):
        build_model(ROOT / "models" / "HandwritingRobot.mo", out / integ, fmi_versions=(2,), integrator=integ)
        paths[integ] = out / integ / "fmi2" / "HandwritingRobot.fmu"
    return paths


def profile(fmu_path: Path, integrator: str, inputs: np.ndarray, h: float, tol: float, u_vrs) -> dict:
    """Where a doStep's time goes (benchmarks/profile_dostep.c compiled against the FMU's sources)."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-prof-"))
    try:
        with zipfile.ZipFile(fmu_path) as zf:
            zf.extractall(tmp)
        src = tmp / "sources"
        exe = tmp / "profile_dostep"
        flags = ["-DBENCH_DENSE_LU"] if integrator == "limex-dense" else []
        subprocess.run(["gcc", "-O2", "-std=c99", "-D_POSIX_C_SOURCE=200809L", *flags, f"-I{src}",
                        str(ROOT / "benchmarks" / "profile_dostep.c"), str(src / "model_gen.c"), str(src / "linalg.c"),
                        "-lm", "-o", str(exe)], check=True)
        (tmp / "u.bin").write_bytes(np.ascontiguousarray(inputs, dtype=np.float64).tobytes())
        out = subprocess.run([str(exe), str(tmp / "u.bin"), str(len(inputs)), repr(h), repr(tol), str(len(u_vrs)),
                              *map(str, u_vrs)], check=True, capture_output=True, text=True)
        res = json.loads(out.stdout)
        res.pop("sink", None)
        by_kind = res["us_per_doStep_by_kind"]
        res["us_per_doStep_rest"] = res["us_per_doStep"] - sum(by_kind.values())
        return res
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def plain_fmpy(fmu_path: Path, s, horizon: float) -> tuple[float, np.ndarray]:
    """What a user writes without the bench: FMPy's FMU2Slave and a numpy controller."""
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    md = fmpy.read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = fmpy.extract(str(fmu_path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="plain")
    g = s.gains()
    model = ArmModel()
    vq = [vr[f"q[{i}]"] for i in range(1, 5)] + [vr[f"qd[{i}]"] for i in range(1, 5)] + [vr["x"], vr["y"]]
    vu = [vr[f"u[{i}]"] for i in range(1, 5)]
    vrec = [vr["x"], vr["y"], vr["lambda"]]
    h = s.step
    n = int(round(horizon / h))
    t0 = time.perf_counter()
    fmu.instantiate()
    fmu.setupExperiment(tolerance=s.tolerance, startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    rec = []
    for k in range(n):
        y = np.array(fmu.getReal(vq))
        q, qd, pos = y[:4], y[4:8], y[8:10]
        Jx, Jphi = model.jacobians(q)
        u = model.gravity(q) - g.c * qd - g.k * Jx.T @ (pos - np.array(g.x_d)) - Jphi * g.lambda_d
        fmu.setReal(vu, list(u))
        if k % s.record_every == 0:
            rec.append(fmu.getReal(vrec))
        fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    rec.append(fmu.getReal(vrec))
    dt = time.perf_counter() - t0
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(unzip, ignore_errors=True)
    return dt, np.array(rec)


def _free_port() -> int:
    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        return so.getsockname()[1]


def _completed(outcome) -> int:
    from harness.studies.montecarlo import ResultStore

    st = ResultStore(outcome.folder / "results.sqlite")
    try:
        return int((st.results()["status"] == "ok").sum())
    finally:
        st.close()


#: lockstep batch of the throughput runs: 200 runs make 20 batches, 10 per worker (with 16 the
#: 13 batches split 7 : 6, which alone bounds 2 workers at 13/7 = 1.86 x)
THROUGHPUT_BATCH = 10


def _each_process(roots, do) -> None:
    """``do(process)`` for every process of the trees under ``roots`` (psutil), skipping those
    that end while they are visited."""
    import psutil

    for root in roots:
        try:
            procs = [psutil.Process(root)] + psutil.Process(root).children(recursive=True)
        except psutil.Error:
            continue
        for pr in procs:
            try:
                do(pr)
            except psutil.Error:
                pass


def _cpu_by_role(roots) -> dict[str, float]:
    """CPU seconds (user + system) so far of the process trees under ``roots``, by role."""
    out = {"sandboxes": 0.0, "dask scheduler": 0.0, "dask workers and nannies": 0.0}

    def add(pr) -> None:
        cmd = " ".join(pr.cmdline())
        t = pr.cpu_times()
        role = ("sandboxes" if "harness.studies.sandbox" in cmd else "dask scheduler" if " scheduler" in cmd
                else "dask workers and nannies")
        out[role] += t.user + t.system

    _each_process(roots, add)
    return out


def _cluster_signal(roots, sig: int) -> None:
    """``sig`` to every process of the trees under ``roots`` (scheduler, workers, nannies and the
    sandboxes the workers hold)."""
    _each_process(roots, lambda pr: pr.send_signal(sig))


def _idle_cpu_per_s(roots, seconds: float = 3.0) -> float:
    """CPU seconds per second the idle cluster under ``roots`` takes (its heartbeats and monitors)."""
    c0 = sum(_cpu_by_role(roots).values())
    time.sleep(seconds)
    return (sum(_cpu_by_role(roots).values()) - c0) / seconds


def throughput(fmu_dir: Path, runs: int, horizon: float, repeat: int = 3) -> dict:
    """Runs per second of ``runs`` short runs on 1 and 2 local workers and on a 2-worker Dask
    cluster: the best of ``repeat`` studies each, the three kinds alternated (the machines are
    noisy; a study's figure is its own wall time, sandbox start included).

    The Dask cluster is stopped (SIGSTOP) while the local studies run and continued for its own:
    idle, its scheduler, workers and nannies take about a tenth of a core (heartbeats, memory
    monitors; measured and written beside the figures), which on 2 busy cores is a load beside the
    2 local workers that a user running locally would not have (it cost their figure 5 %)."""
    from harness.studies.montecarlo import MonteCarloSpec, run_study

    # short runs: not continued past their horizon (a run that has not settled would be continued
    # up to 10 x, which is not what "200 runs of 0.5 s" measures)
    base = replace(load_scenario(EQ5), horizon=horizon, max_horizon=horizon)
    out: dict = {}
    tmp = Path(tempfile.mkdtemp(prefix="bench-tp-"))

    def study(label: str, n: int, **kw) -> None:
        spec = MonteCarloSpec(name=f"{label.replace(' ', '_').replace(',', '')}_{n}", base=base, runs=runs, seed=1,
                              max_fail_fraction=1.0, batch_size=THROUGHPUT_BATCH)
        roots = kw.pop("roots", [])
        t0, c0, r0 = time.perf_counter(), os.times(), _cpu_by_role(roots)
        o = run_study(spec, fmu_dir, tmp, write_html=False, stream=open(os.devnull, "w"), **kw)
        wall, c1, r1 = time.perf_counter() - t0, os.times(), _cpu_by_role(roots)
        if runs / wall > out.get(label, 0.0):
            out[label] = runs / wall
            out[f"{label} runs completed"] = _completed(o)
            cpu = {"master": c1.user + c1.system - c0.user - c0.system}
            if roots:
                cpu.update({k: r1[k] - r0[k] for k in r1})
            else:
                cpu["sandboxes"] = c1.children_user + c1.children_system - c0.children_user - c0.children_system
            out[f"{label} CPU s, best of {repeat} (2 cores)"] = {"wall": wall, **cpu}
        out.setdefault(f"{label}, runs per s of each study", []).append(runs / wall)

    try:
        port = _free_port()
        addr = f"tcp://127.0.0.1:{port}"
        dask = str(Path(sys.executable).parent / "dask")
        procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
        time.sleep(2)
        for i in range(2):
            procs.append(subprocess.Popen([dask, "worker", addr, "--nworkers", "1", "--nthreads", "1",
                                           "--no-dashboard"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        try:
            from distributed import Client

            with Client(addr, timeout="60s") as c:
                c.wait_for_workers(2, timeout=120)
            roots = [p.pid for p in procs]
            time.sleep(1.0)
            out["idle Dask cluster, CPU s per s"] = _idle_cpu_per_s(roots)
            for k in range(repeat):
                _cluster_signal(roots, signal.SIGSTOP)
                study("1 worker", k, workers=1)
                study("2 workers", k, workers=2)
                _cluster_signal(roots, signal.SIGCONT)
                time.sleep(1.0)                       # its overdue heartbeats, before the clock starts
                study("Dask, 2 workers", k, scheduler=addr, roots=roots)
        finally:
            for p in procs[::-1]:
                _cluster_signal([p.pid], signal.SIGCONT)    # a stopped process would not see the TERM
                p.terminate()
            for p in procs:
                p.wait(30)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out["Dask runs completed"] = out.pop("Dask, 2 workers runs completed")
    return out


def peak_memory(fmu_dir: Path, runs: int) -> dict:
    """Peak RSS of a study (master and workers), sampled with psutil while it runs."""
    code = (f"import sys; sys.path.insert(0, {str(ROOT)!r});"
            "from dataclasses import replace; from pathlib import Path;"
            "from harness.studies.montecarlo import MonteCarloSpec, run_study;"
            "from harness.spec.registry import load_scenario;"
            f"b = replace(load_scenario({str(EQ5)!r}), horizon=0.002);"
            f"s = MonteCarloSpec(name='mem', base=b, runs={runs}, seed=3, max_fail_fraction=1.0, set='euclidean', "
            "r=0.1, delta=0.2);"
            f"run_study(s, Path({str(fmu_dir)!r}), Path(sys.argv[1]), workers=2, write_html=False)")
    tmp = tempfile.mkdtemp(prefix="bench-mem-")
    proc = subprocess.Popen([sys.executable, "-c", code, tmp], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    peak, samples, t0 = 0, [], time.perf_counter()

    def tree_rss(pid):
        rss: list[int] = []
        _each_process([pid], lambda p: rss.append(p.memory_info().rss))
        return sum(rss) / 2**20, len(rss)

    while proc.poll() is None:
        m, count = tree_rss(proc.pid)
        peak = max(peak, m)
        if count >= 3:                      # master + both workers up (sampling comes first)
            samples.append((time.perf_counter() - t0, m))
        time.sleep(1.0)
    shutil.rmtree(tmp, ignore_errors=True)
    n = len(samples)
    first = np.median([m for _, m in samples[n // 10: n // 5]]) if n > 10 else float("nan")
    last = np.median([m for _, m in samples[-n // 10:]]) if n > 10 else float("nan")
    return {"runs": runs, "peak_mb_master_and_workers": peak, "rss_mb_10_20pct_of_running": float(first),
            "rss_mb_last_10pct": float(last), "wall_s": time.perf_counter() - t0}


def goal_row(figure: str, measured: float, goal: float, note: str, higher: bool = False) -> dict:
    return {"figure": figure, "measured": float(measured), "goal": goal, "higher": higher,
            "met": bool(measured >= goal if higher else measured <= goal), "note": note}


def version_time(repeat: int = 5) -> float:
    """Wall time of ``python -m harness --version`` (the minimum of ``repeat``)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "harness", "--version"], check=True, capture_output=True, cwd=ROOT)
        best = min(best, time.perf_counter() - t0)
    return best


def timed_study(spec, fmu_dir: Path, out: Path, **kw) -> tuple[float, "object"]:
    """Wall time of a Monte-Carlo study (no report) and its results table."""
    from harness.studies.montecarlo import ResultStore, run_study

    t0 = time.perf_counter()
    o = run_study(spec, fmu_dir, out, write_html=False, stream=open(os.devnull, "w"), **kw)
    wall = time.perf_counter() - t0
    st = ResultStore(o.folder / "results.sqlite")
    try:
        return wall, st.results()
    finally:
        st.close()


def mc_eq5(fmu_dir: Path, runs: int, workers: int) -> dict:
    """studies/mc_eq5.toml as shipped (the Python law, compiled without asking), ``runs`` runs."""
    from harness.studies.montecarlo import load_study

    spec = replace(load_study(ROOT / "studies" / "mc_eq5.toml"), runs=runs)
    tmp = Path(tempfile.mkdtemp(prefix="bench-mc-"))
    try:
        wall, df = timed_study(spec, fmu_dir, tmp, workers=workers)
        # a run that has not settled at 5 s is continued (up to 10 x): the steps made, not the horizon's
        return {"runs": runs, "workers": workers, "wall_s": wall, "s_per_run": wall / runs,
                "simulated_s_per_run": float(df["t_end"].mean()), "horizon_s": spec.base.horizon,
                "continued_runs": int((df["t_end"] > spec.base.horizon * (1 + 1e-9)).sum()),
                "loop_s_per_run (in the workers)": float(df["wall_s"].mean()),
                "passed": int(df["passed"].sum()), "completed": int((df["status"] == "ok").sum())}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


PLANT_SIDE = "the plant's side of the loop / the limit"
REST = "the rest of the loop (controller FMU, the run's set-up and result) / the limit"


def mc_profile(fmu_dir: Path, ids: list[int], default_inputs: np.ndarray, default_horizon: float) -> dict:
    """Where a worker's time goes in mc_eq5, in this process on the runs ``ids``: drawing the
    sample, the closed loop in C (the run and its continuation; the better of two, as the limit
    is), the checks, the linearised check; and the plant's own cost on those runs' trajectories
    (each run's inputs replayed into the plant's doStep from C from the run's initial state, as
    the limit is measured), each beside the default run's limit measured at the same moment
    (their ratio does not drift with the machine's speed)."""
    from harness.checks import thresholds_for, with_linearised
    from harness.spec import registry as systems
    from harness.studies.montecarlo import load_study, sample, scenario_of
    from harness.studies.runner import Runner

    spec = load_study(ROOT / "studies" / "mc_eq5.toml")
    plant = fmu_dir / "fmi2" / "HandwritingRobot.fmu"
    tot = {"sampling": 0.0, "closed loop (C)": 0.0, "checks": 0.0, "linearised check": 0.0}
    simulated = limit_s = default_s = plant_side_s = 0.0
    with Runner(fmu_dir) as R:
        R.run(replace(scenario_of(spec, sample(spec, ids[0])), horizon=0.01))        # warm
        for i in ids:
            t0 = time.perf_counter()
            row = sample(spec, i)
            t1 = time.perf_counter()
            s = scenario_of(spec, row)
            th = thresholds_for(s)
            r, checks = R.run_checked(s, th, R.run(s), stability=False)
            t2 = time.perf_counter()
            with_linearised(r, replace(s, horizon=float(r.t[-1])), th, R.linearize, checks)
            t3 = time.perf_counter()
            n = int(round(r.t[-1] / s.step))
            # the loop timed as the limit is, the better of two: the run as the study made it (continued
            # where it had not settled) and the same run made to its final horizon at once
            again = R.run(replace(s, horizon=n * s.step)).wall_time
            tot["sampling"] += t1 - t0
            tot["closed loop (C)"] += min(r.wall_time, again)
            tot["checks"] += t2 - t1 - r.wall_time
            tot["linearised check"] += t3 - t2
            every = R.run(replace(s, horizon=n * s.step, record_every=1))            # the inputs of every step
            fmu = R.fmu_of(s)
            start = dict(zip(fmu.vrs(list(s.start_values())), s.start_values().values()))
            u_vrs = fmu.vrs(s.make_controller().writes)
            limit_s += min(limit(plant, every.inputs[:n], s.step, s.tolerance, u_vrs, start) for _ in range(2))
            b = bind(fmu, s.make_controller(), None, track=systems.of(s).every_step)
            plant_side_s += min(limit(plant, every.inputs[:n], s.step, s.tolerance, u_vrs, start, b.track_vrs,
                                      b.read_vrs) for _ in range(2))
            default_s += (min(limit(plant, default_inputs, s.step, s.tolerance, u_vrs) for _ in range(2))
                          * float(r.t[-1]) / default_horizon)
            simulated += float(r.t[-1])
    per_run = {k: v / len(ids) for k, v in tot.items()}
    return {"runs": len(ids), "simulated_s_per_run": simulated / len(ids),
            "limit_s_per_simulated_s (these trajectories)": limit_s / simulated,
            "these trajectories' limit / the default run's, per simulated s, same moments": limit_s / default_s,
            "s_per_run": per_run, "share_of_the_runs_limit": {k: v / limit_s * len(ids) for k, v in per_run.items()},
            # the loop's own parts: the plant's (doStep, the inputs set, the tracked signals and the
            # measurements read, as the loop makes those calls) and the rest (the controller FMU: the law)
            PLANT_SIDE: plant_side_s / limit_s, REST: (tot["closed loop (C)"] - plant_side_s) / limit_s}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmus", default=str(ROOT / "fmus"))
    ap.add_argument("--horizon", type=float, default=5.0)
    ap.add_argument("--throughput-runs", type=int, default=200)
    ap.add_argument("--throughput-horizon", type=float, default=0.5)
    ap.add_argument("--memory-runs", type=int, default=10_000)
    ap.add_argument("--skip-reference", action="store_true")
    ap.add_argument("--mc-runs", type=int, default=1000, help="runs of mc_eq5 on 2 workers (0: skip)")
    ap.add_argument("--mc-profile-runs", type=int, default=20, help="runs of mc_eq5 profiled in this process")
    ap.add_argument("--simulate-steps", type=int, default=200_000, help="open-loop steps beside FMPy (0: skip)")
    args = ap.parse_args()
    fmu_dir = Path(args.fmus)
    fmu_path = fmu_dir / "fmi2" / "HandwritingRobot.fmu"
    s = replace(load_scenario(EQ5), horizon=args.horizon)
    n = int(round(s.horizon / s.step))
    res: dict = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                             "platform": platform.platform()},
                 "scenario": {"horizon_s": s.horizon, "h_s": s.step, "steps": n, "tolerance": s.tolerance}}

    # 2. the harness (also gives the input table for the limit)
    with FMU(fmu_path) as fmu:
        inst = fmu.instantiate("CS")
        ctl = s.make_controller()
        b = bind(fmu, ctl)
        simulate(inst, ctl, b, horizon=0.01, h=s.step, start_values=s.start_values(), tolerance=s.tolerance)  # warm
        t0 = time.perf_counter()
        r = simulate(inst, ctl, b, horizon=s.horizon, h=s.step, start_values=s.start_values(),
                     tolerance=s.tolerance, record_every=1)
        t_harness = time.perf_counter() - t0
        u_vrs = fmu.vrs(ctl.writes)
        inst.free()
        # 2b. the harness in lockstep: B copies of the run, one vectorised controller, one C loop
        from harness.sim.batch import simulate_batch
        from harness.spec import registry as systems

        B = 32
        insts = [fmu.instantiate("CS", f"lock{i}") for i in range(B)]
        t0 = time.perf_counter()
        rb = simulate_batch(insts, b, [s] * B, systems.of(s).batch([s] * B))
        t_batch = time.perf_counter() - t0
        for i in insts:
            i.free()
        batch_dev = float(max(abs(rb[0]["x"][-1] - r["x"][-1]), abs(rb[-1]["y"][-1] - r["y"][-1])))
        # 2c. the compiled closed loop: plant FMU and controller FMU stepped from C (issue 14)
        from harness.studies.runner import Runner

        sc = replace(s, controller_fmu="HandwritingEq5")
        with Runner(fmu_dir) as R:
            R.run(replace(sc, horizon=0.01))                                     # warm (compiles the loop)
            t0 = time.perf_counter()
            rc = R.run(sc)
            t_comp = time.perf_counter() - t0
            Bc = 8
            t0 = time.perf_counter()
            rcs = [R.run(sc) for _ in range(Bc)]
            t_comp_batch = (time.perf_counter() - t0) / Bc
        comp_dev = float(max(abs(rc["x"][-1] - r["x"][-1]), abs(rc["y"][-1] - r["y"][-1])))
        assert all(x.ok for x in [rc, *rcs]), rc.reason
        # 2d. the default verify run as a user gets it: the Python law as shipped (compiled without
        # asking, issue 30), one run and 8 one after another, beside the same law interpreted
        with Runner(fmu_dir) as R:
            R.run(replace(s, horizon=0.01))                                      # warm (compiles the law)
            assert type(R.controller(s)).__name__ == "FMUController", "the Python law was not compiled"
            t_verify = float("inf")
            for _ in range(3):                     # the minimum of 3, as the limit's
                t0 = time.perf_counter()
                rv = R.run(s)
                t_verify = min(t_verify, time.perf_counter() - t0)
            t0 = time.perf_counter()
            rvs = [R.run(s) for _ in range(Bc)]
            t_verify_batch = (time.perf_counter() - t0) / Bc
            si = replace(s, law_mode="interpreted")
            R.run(replace(si, horizon=0.01))
            t0 = time.perf_counter()
            ri = R.run(si)
            t_interp = time.perf_counter() - t0
        assert all(x.ok for x in [rv, *rvs, ri])
        law_identical = all(np.array_equal(getattr(rv, f), getattr(ri, f))
                            for f in ("t", "values", "inputs", "signals"))
    inputs = r.inputs[:n]
    # 1. the limit, with today's integrator and the one before issue 14, alternated
    tmp_int = Path(tempfile.mkdtemp(prefix="bench-int-"))
    try:
        variants = build_integrators(tmp_int)
        lims: dict[str, list[float]] = {k: [] for k in variants}
        # the verify figures alternated with the limits (the machine's speed drifts within a sitting)
        with Runner(fmu_dir) as R:
            R.run(replace(s, horizon=0.01))
            for _ in range(3):
                for integ, p in variants.items():
                    lims[integ].append(limit(p, inputs, s.step, s.tolerance, u_vrs))
                t0 = time.perf_counter()
                R.run(s)
                t_verify = min(t_verify, time.perf_counter() - t0)
                t0 = time.perf_counter()
                for _ in range(Bc):
                    R.run(s)
                t_verify_batch = min(t_verify_batch, (time.perf_counter() - t0) / Bc)
        res["dostep_profile"] = {integ: profile(p, integ, inputs, s.step, s.tolerance, u_vrs)
                                 for integ, p in variants.items()}
    finally:
        shutil.rmtree(tmp_int, ignore_errors=True)
    t_limit = min(lims["limex"])
    t_limit_old = min(lims["limex-dense"])
    # 3. plain FMPy loop
    t_plain, rec = plain_fmpy(fmu_path, s, s.horizon)
    xd, yd = s.target()
    plain_err = float(max(abs(rec[-1][0] - r["x"][-1]), abs(rec[-1][1] - r["y"][-1])))
    res["per_step_us"] = {"limit (C driver)": 1e6 * t_limit / n,
                          "limit, integrator before issue 14 (limex-dense)": 1e6 * t_limit_old / n,
                          "compiled closed loop (plant + controller FMU from C)": 1e6 * t_comp / n,
                          f"compiled closed loop, {Bc} runs one after another (per run)": 1e6 * t_comp_batch / n,
                          "harness": 1e6 * t_harness / n,
                          f"harness, lockstep B={B} (per run)": 1e6 * t_batch / (B * n),
                          "plain FMPy loop": 1e6 * t_plain / n}
    res["wall_s"] = {"limit (C driver)": t_limit, "harness": t_harness,
                     f"harness, lockstep B={B} (per run)": t_batch / B, "plain FMPy loop": t_plain}
    res["per_step_us"].update({"verify, Python law as shipped (compiled), one run": 1e6 * t_verify / n,
                               f"verify, Python law as shipped (compiled), {Bc} runs (per run)":
                                   1e6 * t_verify_batch / n,
                               "verify, Python law interpreted (law_mode = interpreted), one run": 1e6 * t_interp / n})
    res["compiled_law_bit_identical_to_interpreted"] = law_identical
    res["lockstep_vs_single_final_xy_diff_m"] = batch_dev
    res["compiled_loop_vs_python_law_final_xy_diff_m"] = comp_dev
    res["plain_vs_harness_final_xy_diff_m"] = plain_err
    # 4. continuous reference
    if not args.skip_reference:
        from harness.reference import handwriting as hw

        g = s.gains()
        t0 = time.perf_counter()
        tr = hw.simulate_eq5(np.linspace(0, s.horizon, 501), k=g.k, c=g.c, lambda_d=g.lambda_d, x_d=g.x_d)
        t_ref = time.perf_counter() - t0
        res["wall_s"]["scipy solve_ivp (Radau) reference"] = t_ref
        tip = hw.tip(tr.q[-1])
        res["reference_vs_harness_final_xy_diff_m"] = float(max(abs(tip[0] - r["x"][-1]), abs(tip[1] - r["y"][-1])))
    w = res["wall_s"]
    lk = f"harness, lockstep B={B} (per run)"
    res["ratios"] = {"limit / limit before issue 14": t_limit / t_limit_old,
                     "compiled closed loop / limit": t_comp / t_limit,
                     "compiled closed loop, batch / limit": t_comp_batch / t_limit,
                     "harness / limit": w["harness"] / w["limit (C driver)"],
                     "harness lockstep / limit": w[lk] / w["limit (C driver)"],
                     "plain FMPy / harness": w["plain FMPy loop"] / w["harness"],
                     "plain FMPy / harness lockstep": w["plain FMPy loop"] / w[lk]}
    if "scipy solve_ivp (Radau) reference" in w:
        res["ratios"]["scipy reference / harness"] = w["scipy solve_ivp (Radau) reference"] / w["harness"]
        res["ratios"]["scipy reference / harness lockstep"] = w["scipy solve_ivp (Radau) reference"] / w[lk]
    # 5. throughput and memory
    if args.throughput_runs:
        tp = throughput(fmu_dir, args.throughput_runs, args.throughput_horizon)
        res["throughput_runs_per_s"] = {"horizon_s": args.throughput_horizon, "runs": args.throughput_runs, **tp}
        res["machine_two_at_once"] = two_at_once(fmu_path, inputs, s.step, s.tolerance, u_vrs)
        res["ratios"]["2 workers / 1 worker"] = tp["2 workers"] / tp["1 worker"]
        res["ratios"]["Dask 2 workers / 1 worker"] = tp["Dask, 2 workers"] / tp["1 worker"]
    if args.memory_runs:
        res["memory"] = peak_memory(fmu_dir, args.memory_runs)
    # the goals of issue 30, each ratio measured in this sitting
    goals = [goal_row("default verify with a Python law, per step / plant C limit", t_verify / t_limit, 1.3,
                      f"interpreted in this sitting: {t_interp / t_limit:.2f}"),
             goal_row("compiled batch of Python-law runs (8 one after another), per run-step / limit",
                      t_verify_batch / t_limit, 1.25,
                      f"interpreted lockstep B={B} in this sitting: {w[lk] / w['limit (C driver)']:.2f}")]
    if args.mc_runs:
        # the limit just before and just after the study (a study takes minutes; the machine drifts)
        before = min(limit(fmu_path, inputs, s.step, s.tolerance, u_vrs) for _ in range(3))
        mc = mc_eq5(fmu_dir, args.mc_runs, workers=2)
        after = min(limit(fmu_path, inputs, s.step, s.tolerance, u_vrs) for _ in range(3))
        t_lim_mc = 0.5 * (before + after)
        prof = mc_profile(fmu_dir, list(range(0, args.mc_runs, max(1, args.mc_runs // args.mc_profile_runs))),
                          inputs, s.horizon)
        res["mc_eq5"] = {**mc, "limit_s_per_run": t_lim_mc, "limit_before_and_after_s": [before, after],
                         "profile": prof}
        per_run_limit = t_lim_mc * mc["simulated_s_per_run"] / s.horizon     # the limit of the steps a run made
        own = per_run_limit * prof["these trajectories' limit / the default run's, per simulated s, same moments"]
        sh = prof["share_of_the_runs_limit"]
        # drift-free: the study's time over its workers' own loop time (both taken as the study ran)
        # times the loop's cost over its trajectories' limit (profiled, the same moments)
        around = 2 * mc["s_per_run"] / mc["loop_s_per_run (in the workers)"]
        steady = around * sh["closed loop (C)"]
        res["mc_eq5"]["study / its workers' loop time"] = around
        goals.append(goal_row(f"mc_eq5, {args.mc_runs:,} runs on 2 workers, s per run / (limit per run / workers)",
                              steady, 1.15,
                              f"the study's time over its workers' loop time {around:.3f} x the loop over its "
                              f"trajectories' limit {sh['closed loop (C)']:.3f} (each ratio taken at one moment); "
                              f"against the limit measured before and after the study instead: "
                              f"{mc['s_per_run'] / (per_run_limit / 2):.2f}; "
                              f"{mc['passed']} of {mc['runs']} pass every check; {mc['continued_runs']} runs "
                              f"continued past 5 s, {mc['simulated_s_per_run']:.2f} s simulated per run; "
                              f"against the 5 s limit: {mc['s_per_run'] / (t_lim_mc / 2):.2f}; against the limit "
                              f"of the runs' own trajectories: {mc['s_per_run'] / (own / 2):.2f}; in a worker, per "
                              f"run, of that limit: loop {sh['closed loop (C)']:.2f}, sampling {sh['sampling']:.2f}, "
                              f"checks {sh['checks']:.2f}, linearised check {sh['linearised check']:.2f}; the loop: "
                              f"the plant's side {prof[PLANT_SIDE]:.2f} (doStep and the reads the loop makes), "
                              f"the rest {prof[REST]:.2f} (the controller FMU with the law, the run's set-up) "
                              f"({prof['runs']} runs profiled)"))
    if args.simulate_steps:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from bench_simulate import REFERENCE, bench

        for v in (2, 3):
            row = bench(REFERENCE / f"fmi{v}" / "VanDerPol.fmu", args.simulate_steps, 3)
            goals.append(goal_row(f"simulate / FMPy simulate_fmu, VanDerPol FMI {v} CS, {args.simulate_steps:,} steps",
                                  row["ratio"], 0.7, f"{row['bench_s']:.3f} s vs {row['fmpy_s']:.3f} s"))
    t_version = version_time()
    goals.append(goal_row("python -m harness --version [s]", t_version, 0.15, "min of 5"))
    if args.throughput_runs:
        ceiling = (f"the machine in this sitting: 2 copies of the plant's C loop at once "
                   f"{res['machine_two_at_once']['scaling']:.2f} x one; best of 3 studies")
        goals.append(goal_row(f"2 workers / 1 on {args.throughput_runs} x {args.throughput_horizon} s runs",
                              res["ratios"]["2 workers / 1 worker"], 1.85, ceiling, higher=True))
        goals.append(goal_row(f"Dask 2 workers / 1 local on {args.throughput_runs} x {args.throughput_horizon} s runs",
                              res["ratios"]["Dask 2 workers / 1 worker"], 1.8,
                              ceiling + " (the cluster started once: its first study pays the workers' start)",
                              higher=True))
    res["goals_issue_30"] = goals
    for g in goals:
        print(f"{g['figure']}: {g['measured']:.3g} (goal {'>=' if g['higher'] else '<='} {g['goal']:g}: "
              f"{'met' if g['met'] else 'MISSED'}) {g['note']}")
    print(json.dumps(res, indent=2))
    path = ROOT / "benchmarks" / "results.json"
    allres = json.loads(path.read_text()) if path.exists() else {}
    allres.update(res)                       # keeps the figures of bench_mc.py and bench_dask_100k.py
    path.write_text(json.dumps(allres, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

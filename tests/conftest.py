"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    from harness import system as systems
    from harness.build import build_model
    from harness.ctlfmu import build_system_controllers

    out = tmp_path_factory.mktemp("fmus")
    for mo in sorted(MODELS.glob("*.mo")):
        build_model(mo, out)
    build_system_controllers([systems.get("handwriting"), systems.get("finger")], out)
    return out


@pytest.fixture(scope="session")
def handwriting_fmus(fmu_dir) -> dict[int, Path]:
    return {v: fmu_dir / f"fmi{v}" / "HandwritingRobot.fmu" for v in (2, 3)}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def dask_cluster(tmp_path_factory):
    """A real dask-scheduler and two dask-worker processes on 127.0.0.1."""
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    logs = tmp_path_factory.mktemp("dask")
    bindir = Path(sys.executable).parent
    env = dict(os.environ)              # default Dask settings: workers run as daemons
    dask = str(bindir / "dask")
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=open(logs / "s.log", "w"), stderr=subprocess.STDOUT, env=env)]
    time.sleep(2)
    for i in range(2):
        procs.append(subprocess.Popen([dask, "worker", addr, "--nworkers", "1", "--nthreads", "1",
                                       "--no-dashboard", "--name", f"w{i}"], stdout=open(logs / f"w{i}.log", "w"),
                                      stderr=subprocess.STDOUT, env=env))
    from distributed import Client

    with Client(addr, timeout="60s") as c:
        c.wait_for_workers(2, timeout=120)
    yield addr
    for p in procs[::-1]:
        p.terminate()
    for p in procs:
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()

"""A real Dask cluster on 127.0.0.1 for the tests: dask-scheduler plus two dask-worker processes."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def dask_cluster(logs: Path, nanny: bool = True, allowed_failures: int | None = None):
    """Yield ``(address, worker processes)``; everything is stopped afterwards.

    ``nanny=False`` starts workers that stay dead when killed; ``allowed_failures`` sets the
    scheduler's ``distributed.scheduler.allowed-failures`` (Dask's default: 3).
    """
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    dask = str(Path(sys.executable).parent / "dask")
    env = dict(os.environ)              # default Dask settings: workers run as daemons
    if allowed_failures is not None:
        env["DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES"] = str(allowed_failures)
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=open(logs / "s.log", "w"), stderr=subprocess.STDOUT, env=env)]
    workers = []
    try:
        time.sleep(2)
        for i in range(2):
            cmd = [dask, "worker", addr, "--nworkers", "1", "--nthreads", "1", "--no-dashboard", "--name", f"w{i}"]
            cmd += [] if nanny else ["--no-nanny"]
            workers.append(subprocess.Popen(cmd, stdout=open(logs / f"w{i}.log", "w"), stderr=subprocess.STDOUT,
                                            env=env, start_new_session=True))
        procs += workers
        from distributed import Client

        with Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
        yield addr, workers
    finally:
        for p in procs[::-1]:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()

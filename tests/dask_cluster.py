"""A real Dask cluster on loopback for the fleet tests and benchmark: ``dask scheduler`` and
``dask worker`` processes, started and stopped by the caller (every process it started is
ended, by PID, and waited for).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import processes

START_TIMEOUT = 60.0


def _dask() -> list[str]:
    exe = shutil.which(
        "dask", path=os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"]
    )
    if exe is None:  # pragma: no cover - distributed without its script
        return [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    return [exe]


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        kids = processes.children(todo.pop())
        out += kids
        todo += kids
    return out


def _stop(proc: subprocess.Popen[bytes], timeout: float = 20.0) -> list[int]:
    """SIGTERM ``proc`` (then SIGKILL); returns the PIDs it and its children had."""
    pids = [proc.pid, *_descendants(proc.pid)]
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
    for pid in pids[1:]:
        if not processes.wait_gone(pid, timeout):
            processes.kill(pid)
    return pids


@contextlib.contextmanager
def loopback_cluster(folder: Path, workers: int = 1) -> Iterator[dict[str, object]]:
    """``dask scheduler`` + ``workers`` ``dask worker`` processes (one thread each) on 127.0.0.1.

    Every server of theirs is bound to loopback: ``--host 127.0.0.1`` binds the Dask
    connections, and ``--dashboard-address 127.0.0.1:0`` their HTTP servers (distributed
    2026.11 serves ``/health`` and metrics on 0.0.0.0 otherwise, ``--no-dashboard`` or not).

    Yields ``{"address": "tcp://127.0.0.1:PORT", "pids": [...], "scheduler": Popen,
    "workers": [Popen, ...]}``; on exit every process is stopped and its PIDs are in
    ``"pids"`` (for the caller to check they are gone).
    """
    folder.mkdir(parents=True, exist_ok=True)
    info = folder / "scheduler.json"
    # the workers' profiler grows its history with every task (docs/fleet.md)
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED="False")
    log = open(folder / "cluster.log", "wb")  # noqa: SIM115 - closed below
    started: list[subprocess.Popen[bytes]] = []
    state: dict[str, object] = {"pids": []}
    try:
        sched = subprocess.Popen(
            [*_dask(), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--dashboard-address", "127.0.0.1:0",
             "--scheduler-file", str(info)],
            stdout=log, stderr=subprocess.STDOUT, env=env, cwd=folder,
        )  # fmt: skip
        started.append(sched)
        deadline = time.monotonic() + START_TIMEOUT
        while not info.is_file() or not info.read_text().strip().endswith("}"):
            if time.monotonic() > deadline or sched.poll() is not None:
                raise RuntimeError(
                    f"dask scheduler did not start: {(folder / 'cluster.log').read_text()}"
                )
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        for k in range(workers):
            started.append(
                subprocess.Popen(
                    [
                        *_dask(),
                        "worker",
                        address,
                        "--nthreads",
                        "1",
                        "--nworkers",
                        "1",
                        "--host",
                        "127.0.0.1",
                        "--no-dashboard",
                        "--dashboard-address",  # its HTTP server, else on 0.0.0.0
                        "127.0.0.1:0",
                        "--death-timeout",
                        "60",
                        "--local-directory",
                        str(folder / f"worker-{k}"),
                    ],
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    env=env,
                    cwd=folder,
                )  # fmt: skip
            )
        state.update(address=address, scheduler=sched, workers=started[1:])
        yield state
    finally:
        pids: list[int] = []
        for proc in reversed(started):
            pids += _stop(proc)
        state["pids"] = pids
        log.close()

"""Fleet throughput against workers: 1 and 2 local workers, a real Dask cluster, a process pool.

A simulated fleet (``kalibrot-pin fleet simulate``, UR5 / Panda / Kinova in turn, campaigns of
300 configurations) is calibrated from scratch (``--force``) by whole ``kalibrot-pin fleet
calibrate`` processes:

* ``--workers 1`` and ``--workers 2`` (Dask's ``LocalCluster``, the default engine);
* ``--scheduler`` on a real cluster on loopback: ``dask scheduler`` and two ``dask worker``
  processes (one thread each) started here (``tests/dask_cluster.py``) and stopped after;
* the process pool engine (``engine="processes"``, what runs without Dask), 2 workers.

Every figure is a ratio to the ``--workers 1`` run of the same round (rounds alternate the
order); ``worker_cpu_share`` (CPU over wall seconds of a campaign) says how much of a core
each worker had (1: a core of its own; less: other processes took the rest). Also: the
engines' start-up (a ``LocalCluster`` of 2 workers until it runs a first
task that imports the CLI, against a spawned process pool doing the same), each worker's
peak memory (``VmHWM`` of the worker process, from the campaign records), CPU seconds per
campaign, and whether every run gives the same numbers (RESULT.json parameters and
covariance, 1e-9).

``python benchmarks/bench_fleet.py --json benchmarks/results/fleet.json`` (a few minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the loopback cluster helper (and its /proc helpers)

import processes  # noqa: E402
from dask_cluster import loopback_cluster  # noqa: E402

from kalibrot_pin.fleet import read_summary  # noqa: E402
from kalibrot_pin.results import read_result  # noqa: E402

POOL = """
import sys
from kalibrot_pin.cli._fleet import calibrate_here
from kalibrot_pin.fleet import calibrate_fleet
calibrate_fleet(sys.argv[1], sys.argv[2], calibrate=calibrate_here, engine="processes",
                workers=int(sys.argv[3]), force=True)
"""

STARTUP = """
import sys, time
def probe(_):
    import kalibrot_pin.cli  # what a worker imports before its first campaign
    return 1
if __name__ == "__main__":
    kind, n = sys.argv[1], int(sys.argv[2])
    t0 = time.perf_counter()
    if kind == "dask":
        import logging
        import distributed
        with distributed.LocalCluster(n_workers=n, threads_per_worker=1, host="127.0.0.1",
                                      scheduler_port=0, dashboard_address="127.0.0.1:0",
                                      silence_logs=logging.ERROR) as c, distributed.Client(c) as cl:
            cl.gather(cl.map(probe, range(n), pure=False))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as ex:
            list(ex.map(probe, range(n)))
    print(time.perf_counter() - t0)
"""


def _kp(*args: str) -> list[str]:
    return [sys.executable, "-m", "kalibrot_pin", *args]


def _timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return time.perf_counter() - t0


def _run(kind: str, fleet: Path, out: Path, address: str | None) -> dict[str, Any]:
    """One run from scratch; its wall time (the whole process) and its records."""
    base = ["fleet", "calibrate", str(fleet), "--out", str(out), "--force", "--quiet"]
    if kind == "workers 1":
        wall = _timed(_kp(*base, "--workers", "1"))
    elif kind == "workers 2":
        wall = _timed(_kp(*base, "--workers", "2"))
    elif kind == "dask cluster (2 workers)":
        assert address is not None
        wall = _timed(_kp(*base, "--scheduler", address))
    else:
        wall = _timed([sys.executable, "-c", POOL, str(fleet), str(out), "2"])
    summary = read_summary(out)
    records = summary["campaigns"]
    peaks: dict[str, int] = {}
    for r in records:
        if r.get("max_rss"):
            peaks[r["worker"]] = max(peaks.get(r["worker"], 0), r["max_rss"])
    return {
        "wall": wall,
        "run_wall": summary["wall_time"],
        "campaigns": len(records),
        "cpu_per_campaign": sum(r["cpu_seconds"] for r in records) / len(records),
        "worker_seconds_per_campaign": sum(r["seconds"] for r in records) / len(records),
        "workers_seen": len(peaks),
        "worker_peak_rss_MB": sorted(round(v / 2**20, 1) for v in peaks.values()),
    }


def _same(a: Path, b: Path) -> float:
    """Largest difference of two runs' results: parameters [m, rad], covariances (relative)."""
    worst = 0.0
    for ra in sorted(a.glob("*/*/result.json")):
        rb = b / ra.relative_to(a)
        sa, sb = read_result(ra), read_result(rb)
        va = {p["name"]: p["final"] for p in sa.payload["parameters"]}
        vb = {p["name"]: p["final"] for p in sb.payload["parameters"]}
        worst = max(worst, max(abs(va[k] - vb[k]) for k in va))
        scale = float(np.max(np.abs(sa.covariance)))
        worst = max(worst, float(np.max(np.abs(sa.covariance - sb.covariance))) / scale)
    return worst


def main(argv: list[str] | None = None) -> int:
    """Command line of the benchmark."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robots", type=int, default=4)
    p.add_argument("--campaigns", type=int, default=3)
    p.add_argument("--points", type=int, default=300)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--dir", type=Path, help="working folder (default: a temporary one)")
    p.add_argument("--json", type=Path, help="write the figures here")
    args = p.parse_args(argv)
    work = args.dir or Path(tempfile.mkdtemp(prefix="bench-fleet-"))
    fleet = work / "FLEET"
    if not fleet.exists():
        subprocess.run(
            _kp("fleet", "simulate", str(fleet), "--robots", str(args.robots), "--campaigns",
                str(args.campaigns), "--points", str(args.points)),
            check=True, capture_output=True,
        )  # fmt: skip
    kinds = ["workers 1", "workers 2", "dask cluster (2 workers)", "process pool (2 workers)"]
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in kinds}
    startup: dict[str, list[float]] = {"dask LocalCluster (2)": [], "process pool (2)": []}
    with loopback_cluster(work / "cluster", workers=2) as cluster:
        address = str(cluster["address"])
        for rnd in range(args.rounds):
            order = kinds if rnd % 2 == 0 else kinds[::-1]
            for kind in order:
                out = work / f"R-{kinds.index(kind)}"
                runs[kind].append(_run(kind, fleet, out, address))
                print(f"round {rnd + 1}: {kind}: {runs[kind][-1]['wall']:.1f} s", file=sys.stderr)
            script = work / "startup.py"  # a file: spawned workers import its functions
            script.write_text(STARTUP)
            for label, kind in (("dask LocalCluster (2)", "dask"), ("process pool (2)", "pool")):
                out = subprocess.run([sys.executable, str(script), kind, "2"],
                                     capture_output=True, text=True, check=True)  # fmt: skip
                startup[label].append(float(out.stdout.strip().splitlines()[-1]))
    # ended (a zombie counts as ended: this container's init does not reap orphans)
    gone = not any(processes.alive(pid) for pid in cluster["pids"])  # type: ignore[attr-defined]
    base = statistics.median(r["wall"] for r in runs["workers 1"])
    figures: dict[str, Any] = {
        "settings": {k: str(v) for k, v in vars(args).items()},
        "load_average_after": os.getloadavg(),
        "cpus": os.cpu_count(),
        "campaigns": runs["workers 1"][0]["campaigns"],
        "runs": {},
        "startup_seconds": {k: statistics.median(v) for k, v in startup.items()},
        "same_numbers_max_difference": {
            k: _same(work / "R-0", work / f"R-{i}") for i, k in enumerate(kinds) if i
        },
        "cluster_processes_gone": gone,
    }
    for kind in kinds:
        wall = statistics.median(r["wall"] for r in runs[kind])
        figures["runs"][kind] = {
            "wall_seconds": wall,
            "throughput_ratio_to_1_worker": base / wall,
            "campaigns_per_second": runs[kind][0]["campaigns"] / wall,
            "cpu_seconds_per_campaign": statistics.median(
                r["cpu_per_campaign"] for r in runs[kind]
            ),
            "worker_seconds_per_campaign": statistics.median(
                r["worker_seconds_per_campaign"] for r in runs[kind]
            ),
            # CPU over wall time of a campaign: 1 when each worker has a core of its own
            "worker_cpu_share": statistics.median(
                r["cpu_per_campaign"] / r["worker_seconds_per_campaign"] for r in runs[kind]
            ),
            "worker_peak_rss_MB": max(r["worker_peak_rss_MB"] for r in runs[kind]),
            "rounds": runs[kind],
        }
    text = json.dumps(figures, indent=1, default=lambda v: None if v != v else v)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    return (
        0 if gone and all(v <= 1e-9 for v in figures["same_numbers_max_difference"].values()) else 1
    )


if __name__ == "__main__":
    sys.exit(main())

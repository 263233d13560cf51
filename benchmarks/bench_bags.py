"""Benchmark: importing an hour of recording, against rosbags merely reading its messages.

The bag: a simulated UR5 campaign (``docs/scripts/bag_campaign.py``) of one hour,
``/joint_states`` at 100 Hz (6 joints in another order and a gripper joint) and a tracker's
``PointStamped`` at 100 Hz (lagged 0.05 s, three poses in a hundred occluded): 720,000
messages, written once into ``benchmarks/data/`` (ignored by git; sqlite3, or mcap with
``--storage mcap``) and reused. Times in the same run, best of ``--repeat``:

* ``iterate``: ``AnyReader.messages()`` over the two topics, the raw bytes only (for scale);
* ``deserialize``: the same and ``reader.deserialize`` of every message, the baseline;
* ``import``: :func:`kalibrot_pin.data.bags.import_bag` (reading, decoding, still windows,
  averages, spreads, the clock estimate), split into its reading (``read_bag``) and the
  numeric rest.

Reports seconds, messages per second and the ratio import / deserialize. Usage::

    python benchmarks/bench_bags.py [--hours 1] [--storage sqlite3|mcap] [--repeat 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "benchmarks" / "data"


def _campaign_script():
    path = ROOT / "docs" / "scripts" / "bag_campaign.py"
    spec = importlib.util.spec_from_file_location("_bag_campaign", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def best(fn, repeat: int):
    """Best time of ``repeat`` runs and the output of that run."""
    out, t_best = None, np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        value = fn()
        dt = time.perf_counter() - t0
        if dt < t_best:
            out, t_best = value, dt
    return t_best, out


def make_bag(hours: float, storage: str) -> tuple[Path, tuple[str, ...], float]:
    """The hour's bag (written once), the robot's joint names, and the seconds it took."""
    from kalibrot_pin.urdf import load_robot_chain

    names = load_robot_chain("ur5").model.joint_names
    path = DATA / f"bag_{hours:g}h_{storage}"
    if path.exists():
        return path, names, 0.0
    bc = _campaign_script()
    n_poses = int(round(560 * hours))  # ~6.4 s per pose: still 1.5 s, moves of ~4.9 s
    _, _, c = bc.ur5_campaign(n_poses, seed=11, occluded=tuple(range(7, n_poses, 33)))
    DATA.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tmp = path.with_name(path.name + ".partial")
    if tmp.exists():
        import shutil

        shutil.rmtree(tmp)
    bc.write_bag(tmp, c, storage=storage)
    tmp.rename(path)
    return path, names, time.perf_counter() - t0


def read_only(path: Path, deserialize: bool) -> int:
    """Rosbags reading the two topics (and deserializing every message): the message count."""
    from rosbags.highlevel import AnyReader

    n = 0
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/joint_states", "/tracker/point")]
        if deserialize:
            des = reader.deserialize
            for conn, _, raw in reader.messages(connections=conns):
                des(raw, conn.msgtype)
                n += 1
        else:
            for _ in reader.messages(connections=conns):
                n += 1
    return n


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print (and optionally write) its figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)

    from kalibrot_pin.data.bags import MeasureTopic, import_bag
    from kalibrot_pin.data.bags._read import read_bag

    path, names, t_write = make_bag(args.hours, args.storage)
    size = sum(p.stat().st_size for p in path.iterdir())
    t_iter, n = best(lambda: read_only(path, False), args.repeat)
    t_des, _ = best(lambda: read_only(path, True), args.repeat)
    t_read, _ = best(
        lambda: read_bag(path, "/joint_states", [MeasureTopic("/tracker/point")], names),
        args.repeat,
    )
    t_imp, res = best(
        lambda: import_bag(path, "/joint_states", ["/tracker/point"], robot_joint_names=names),
        args.repeat,
    )
    figures = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        },  # fmt: skip
        "bag": {
            "path": str(path),
            "storage": args.storage,
            "MB": size / 1e6,
            "messages": n,
            "hours": args.hours,
            "written_s": t_write or None,
        },  # fmt: skip
        "iterate_s": t_iter,
        "deserialize_s": t_des,
        "read_bag_s": t_read,
        "import_s": t_imp,
        "numeric_s": t_imp - t_read,
        "ratio_import_to_deserialize": t_imp / t_des,
        "ratio_read_bag_to_deserialize": t_read / t_des,
        "messages_per_s_import": n / t_imp,
        "rows": res.data.n_samples,
        "windows": len(res.windows),
        "offset_estimate": res.offset_estimates[0].offset,
    }
    print(f"bag: {n} messages, {size / 1e6:.0f} MB ({args.storage}), {args.hours:g} h")
    print(f"iterate (raw bytes)       {t_iter:7.2f} s")
    print(f"deserialize (baseline)    {t_des:7.2f} s")
    print(f"import_bag                {t_imp:7.2f} s  = {t_imp / t_des:.2f} x the baseline")
    print(f"  of which reading        {t_read:7.2f} s  = {t_read / t_des:.2f} x")
    print(f"  numeric part            {t_imp - t_read:7.2f} s")
    print(
        f"rows {res.data.n_samples} of {len(res.windows)} windows; offset {res.offset_estimates[0].offset:+.4f} s"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(figures, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

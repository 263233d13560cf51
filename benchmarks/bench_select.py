"""Benchmark: the model chosen by cross-validation against one fit, whole ``calibrate`` runs.

Two data sets, each through ``kalibrot-pin calibrate`` in a fresh process, alternating
(default, one fit / one fit, default, ...) round after round so that the host's load affects
both alike:

* ``demo``: the size of ``kalibrot-pin demo`` (the example-robot-data UR5, 300 training and
  100 held-out configurations of one marker seen by a tracker, 0.05 mm; ``bench_report.py``'s
  data);
* ``mukca``: MUKCa's panda_2, one placement (62 seatings) with the 50 mm distance and
  ``--inertias panda`` (four candidates: offsets, geometry, geometry with a prior, geometry +
  compliance).

Reported: each run's wall time, the ratio default / one fit per round (median, min-max), the
candidates and the chosen one. The default selects on both (at most 5000 configurations);
one fit is ``--select off``.

Usage::

    python benchmarks/bench_select.py [--rounds 3] [--json out.json]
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

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_report  # noqa: E402  (the demo's data)

ROOT = Path(__file__).resolve().parents[1]
MUKCA = ROOT / "tests" / "data" / "mukca"


def _demo_args(folder: Path) -> list[str]:
    from kalibrot_pin.data.csv import write_measurements

    _, train, test = bench_report.demo_data()
    write_measurements(folder / "train.csv", train, force=True)
    write_measurements(folder / "test.csv", test, force=True)
    return [
        "--robot",
        "ur5",
        "--data",
        str(folder / "train.csv"),
        "--test",
        str(folder / "test.csv"),
    ]


def _mukca_args(folder: Path) -> list[str]:
    return [
        "--urdf", str(MUKCA / "panda.urdf"), "--tip", "ball_link",
        "--sockets", str(MUKCA / "panda_2" / "front_center"),
        "--distance", "hole_0:hole_1=0.050", "--inertias", "panda",
    ]  # fmt: skip


def _run(args: list[str], result: Path) -> float:
    cmd = [sys.executable, "-m", "kalibrot_pin", "calibrate", *args, "--result", str(result),
           "--force", "--quiet"]  # fmt: skip
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(cmd)}: exit {proc.returncode}\n{proc.stderr}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    out: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for name, make in (("demo", _demo_args), ("mukca", _mukca_args)):
            base = make(folder)
            walls: dict[str, list[float]] = {"default": [], "one_fit": []}
            for r in range(args.rounds):
                order = ("default", "one_fit") if r % 2 == 0 else ("one_fit", "default")
                for variant in order:
                    extra = [] if variant == "default" else ["--select", "off"]
                    walls[variant].append(_run(base + extra, folder / f"{variant}.json"))
            ratios = [d / o for d, o in zip(walls["default"], walls["one_fit"], strict=True)]
            sel = json.loads((folder / "default.json").read_text(encoding="utf-8"))["selection"]
            out[name] = {
                "wall_s": {
                    k: {"median": statistics.median(v), "min": min(v), "max": max(v)}
                    for k, v in walls.items()
                },  # fmt: skip
                "ratio": {
                    "median": statistics.median(ratios),
                    "min": min(ratios),
                    "max": max(ratios),
                },  # fmt: skip
                "candidates": [c["name"] for c in sel["candidates"]],
                "chosen": sel["chosen"],
            }
            print(
                f"{name:<6} default {statistics.median(walls['default']):.2f} s, one fit "
                f"{statistics.median(walls['one_fit']):.2f} s: ratio {statistics.median(ratios):.2f} "
                f"({min(ratios):.2f}-{max(ratios):.2f}); {len(sel['candidates'])} candidates, "
                f"chosen {sel['chosen']}"
            )
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()

"""Benchmark: planning 50 of 20,000 candidates for a 7-DOF arm, against one FK sweep of them.

For the Panda (example-robot-data, 7 joints, 17 collision objects, its SRDF) and the KUKA
iiwa 14 of ``urdf/`` (7 joints, no collision geometry), times in the same run:

* ``fk``: one vectorised forward-kinematics sweep of 20,000 configurations
  (:func:`kalibrot_pin.model.forward_kinematics`), the baseline;
* ``pin_loop``: a plain Python loop of Pinocchio's ``framesForwardKinematics`` over the same
  configurations (for scale);
* ``plan``: :func:`kalibrot_pin.analysis.plan_campaign` of 50 configurations from a pool of
  20,000 (points, D-optimal, exchange on), with its split: the candidates (sampling and the
  self-collision check), their Jacobians, the selection (greedy and exchange), the
  prediction.

Reports seconds (best of ``--repeat``) and the ratio of the plan to the FK sweep. Usage::

    python benchmarks/bench_plan.py [--pool 20000] [--count 50] [--repeat 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def best(fn, repeat: int):
    """Best time of ``repeat`` runs and the output of that run."""
    out, t_best = None, np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        value = fn()
        dt = time.perf_counter() - t0
        if dt < t_best:
            t_best, out = dt, value
    return t_best, out


def pin_loop(chain, q) -> None:
    import pinocchio as pin

    pm = chain.pinocchio_model()
    data = pm.createData()
    Q = chain.pinocchio_configuration(q)
    for row in Q:
        pin.framesForwardKinematics(pm, data, row)


def bench(name: str, chain, pool: int, count: int, repeat: int) -> dict:
    from kalibrot_pin.analysis import plan_campaign, planning_limits
    from kalibrot_pin.data import random_configurations
    from kalibrot_pin.model import forward_kinematics

    q = random_configurations(planning_limits(chain.model, 0.02), pool, 0)
    t_fk, _ = best(lambda: forward_kinematics(chain.model, q), max(repeat, 3))
    t_pin, _ = best(lambda: pin_loop(chain, q), 1)
    t_plan, plan = best(lambda: plan_campaign(chain, count, pool_size=pool, rng=0), repeat)
    return {
        "robot": name,
        "joints": chain.model.n_joints,
        "pool": pool,
        "count": count,
        "collision_note": plan.notes[0],
        "candidates": plan.candidates,
        "identifiable": len(plan.identifiable),
        "fk_s": t_fk,
        "pin_loop_s": t_pin,
        "plan_s": t_plan,
        "plan_split_s": plan.timings,
        "plan_over_fk": t_plan / t_fk,
        "plan_over_pin_loop": t_plan / t_pin,
        "predicted_model_rms_mm": plan.predicted_model_rms * 1e3,
        "random_model_rms_mm": plan.random_model_rms * 1e3,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pool", type=int, default=20000)
    parser.add_argument("--count", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    from kalibrot_pin.urdf import dh_from_urdf, load_robot_chain

    robots = {
        "panda": load_robot_chain("panda"),
        "kuka_iiwa14 (no collision geometry)": dh_from_urdf(
            ROOT / "urdf" / "kuka_iiwa14.urdf", "tool"
        ),
    }
    rows = [bench(n, c, args.pool, args.count, args.repeat) for n, c in robots.items()]
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(
        f"{'robot':<38} {'FK sweep':>9} {'pin loop':>9} {'plan':>8} {'plan/FK':>8} "
        f"{'candidates':>10} {'Jacobians':>9} {'selection':>9} {'prediction':>10}"
    )
    for r in rows:
        s = r["plan_split_s"]
        print(
            f"{r['robot']:<38} {r['fk_s']:>8.3f}s {r['pin_loop_s']:>8.3f}s {r['plan_s']:>7.2f}s "
            f"{r['plan_over_fk']:>8.0f} {s['candidates']:>9.2f}s {s['jacobians']:>8.2f}s "
            f"{s['selection']:>8.2f}s {s['prediction']:>9.2f}s"
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()

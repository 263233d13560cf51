"""Benchmark: batched DH forward kinematics and the analytic Jacobian vs a Pinocchio loop.

For a 7-DOF arm (the KUKA iiwa 14 of the Kalibrot paper, Table III) and M configurations,
times in the same run:

* ``pin_loop``: a plain Python loop of ``pinocchio.forwardKinematics`` +
  ``updateFramePlacement`` over the M configurations (the baseline);
* ``fk``: :func:`kalibrot_pin.forward_kinematics` (one vectorised pass);
* ``fk_jac``: FK + the full analytic Jacobian (6 rows x 28 + 12 columns),
  :func:`kalibrot_pin.pose_jacobian`.

Reports seconds, the ratio to the baseline and the peak memory (tracemalloc) of each
call. Usage::

    python benchmarks/bench_kinematics.py [--sizes 1000 10000 63500 100000 1000000] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time
import tracemalloc

import numpy as np

from kalibrot_pin.model import DHModel, forward_kinematics, pose_jacobian, to_pinocchio_model


def iiwa() -> DHModel:
    p = np.pi / 2
    d = [0.36, 0.0, 0.42, 0.0, 0.40, 0.0, 0.126]
    th = [np.pi, np.pi, 0.0, np.pi, 0.0, np.pi, 0.0]
    al = [p, p, p, p, p, p, 0.0]
    params = np.column_stack([d, th, np.zeros(7), al])
    return DHModel(params, "rrrrrrr", name="iiwa14")


def timed(fn, repeat: int = 1):
    best = np.inf
    peak = 0
    for _ in range(repeat):
        tracemalloc.start()
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        peak = max(peak, tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        best = min(best, dt)
    return best, peak


def pin_loop(pm, q):
    import pinocchio as pin

    data = pm.createData()
    fid = pm.getFrameId("tool")
    for row in q:  # the bare loop: no copy of the result, the fastest baseline
        pin.forwardKinematics(pm, data, row)
        pin.updateFramePlacement(pm, data, fid)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 63500, 100000, 1000000])
    ap.add_argument("--json", help="write the results to this JSON file")
    args = ap.parse_args()
    model = iiwa()
    pm = to_pinocchio_model(model)
    rng = np.random.default_rng(0)
    rows = []
    print(
        f"{'M':>9} {'pin loop s':>11} {'fk s':>8} {'fk/pin':>7} {'fk+jac s':>9} {'fkjac/pin':>9} {'peak MB':>8}"
    )
    for M in args.sizes:
        q = rng.uniform(-np.pi, np.pi, (M, 7))
        rep = 3 if M <= 100000 else 1
        t_pin, _ = timed(lambda q=q: pin_loop(pm, q), 1)
        t_fk, m_fk = timed(lambda q=q: forward_kinematics(model, q), rep)
        t_jac, m_jac = timed(
            lambda q=q: (forward_kinematics(model, q), pose_jacobian(model, q)), rep
        )
        row = {
            "M": M,
            "pin_loop_s": t_pin,
            "fk_s": t_fk,
            "fk_jac_s": t_jac,
            "fk_ratio": t_fk / t_pin,
            "fk_jac_ratio": t_jac / t_pin,
            "fk_peak_MB": m_fk / 1e6,
            "fk_jac_peak_MB": m_jac / 1e6,
        }
        rows.append(row)
        print(
            f"{M:>9} {t_pin:>11.3f} {t_fk:>8.4f} {t_fk / t_pin:>7.3f} {t_jac:>9.4f} "
            f"{t_jac / t_pin:>9.3f} {m_jac / 1e6:>8.0f}"
        )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(
                {"benchmark": "kinematics", "robot": "iiwa14 DH (7 joints)", "rows": rows},
                f,
                indent=1,
            )


if __name__ == "__main__":
    main()

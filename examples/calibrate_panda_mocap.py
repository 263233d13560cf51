# /// script
# requires-python = ">=3.10"
# dependencies = ["kalibrot-pin"]
# ///
"""Calibrate a Franka Panda with motion capture measuring the full pose of a rigid body.

A motion-capture system (frame of unknown pose) tracks a rigid body bolted to the Panda's
hand: its position (0.2 mm noise) and orientation (0.1 deg noise). The body sits 5 cm from
the TCP with an unknown orientation. The script simulates a "true" robot off the nominal
URDF (example-robot-data ``panda``, tip ``panda_hand_tcp``) by about 1 mm / 0.15 deg,
calibrates on 150 poses with the rotation-vector residual, and checks the calibrated model
on 100 held-out poses against the noise floor, in position and orientation. It writes the
CSVs, RESULT.json and the calibrated URDF into ``--out``.

Run: ``python examples/calibrate_panda_mocap.py --out panda-out`` (a few seconds).
"""

from __future__ import annotations

import argparse
import json
import math
import warnings
from pathlib import Path

import numpy as np

from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
from kalibrot_pin.data.csv import write_measurements
from kalibrot_pin.geometry import matrix_from_rpy, transform
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import calibrate
from kalibrot_pin.urdf import load_robot_chain, write_calibrated_urdf

NOISE_POSITION = 2e-4  # [m]
NOISE_ANGLE = math.radians(0.1)  # std of each rotation-vector component [rad]
BODY = transform(matrix_from_rpy(np.array([0.3, -0.1, 0.8])), np.array([0.0, 0.03, 0.04]))
MOCAP = transform(matrix_from_rpy(np.array([0.0, 0.0, -1.2])), np.array([-1.5, 0.8, -0.9]))


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("panda-mocap-out"), metavar="DIR")
    parser.add_argument("--train", type=int, default=150, help="training poses")
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--show", action="store_true", help="plot the test errors in a window")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)

    chain = load_robot_chain("panda", convention="modified")
    print(
        f"Panda chain {chain.base_link} -> {chain.tip}: {chain.model.n_joints} joints, "
        f"{chain.model.convention} DH, Hayati links {list(chain.hayati_links)}"
    )
    true = perturb_model(chain.model, rng=rng)
    sets = {}
    for name, m in (("train", args.train), ("test", 100)):
        q = random_configurations(chain.model, m, rng)
        sets[name] = simulate_measurements(
            true,
            q,
            measurement_frame=MOCAP,
            markers=[BODY],
            orientation=True,
            noise_position=NOISE_POSITION,
            noise_orientation=NOISE_ANGLE,
            rng=rng,
        )
        write_measurements(args.out / f"{name}.csv", sets[name], force=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = calibrate(
            chain.model, sets["train"], problem=ProblemOptions(orientation="log"), test=sets["test"]
        )
    for w in caught:
        print(f"warning: {w.message}")
    print(result.summary().split("\n  parameter")[0])
    te = result.test_errors
    pos_floor = NOISE_POSITION * math.sqrt(3.0)
    ang_floor = NOISE_ANGLE * math.sqrt(3.0)
    print(
        f"test position RMS {te.position_rms * 1e3:.4f} mm vs floor {pos_floor * 1e3:.4f} mm "
        f"(ratio {te.position_rms / pos_floor:.3f})"
    )
    print(
        f"test rotation RMS {math.degrees(te.orientation_rms):.4f} deg vs floor "
        f"{math.degrees(ang_floor):.4f} deg (ratio {te.orientation_rms / ang_floor:.3f})"
    )
    write_calibrated_urdf(
        chain,
        result.model,
        args.out / "panda_calibrated.urdf",
        markers=list(result.markers),
        force=True,
    )
    (args.out / "result.json").write_text(json.dumps(result.to_dict(), indent=1) + "\n")
    print(f"wrote train.csv, test.csv, panda_calibrated.urdf, result.json into {args.out}/")
    if args.show:
        import matplotlib.pyplot as plt

        e = np.linalg.norm(result.residuals(sets["test"])[:, :3], axis=1) * 1e3
        plt.hist(e, bins=30)
        plt.xlabel("test position error [mm]")
        plt.show()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

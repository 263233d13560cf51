# /// script
# requires-python = ">=3.10"
# dependencies = ["kalibrot-pin"]
# ///
"""Calibrate a UR5 from its URDF with a laser tracker (positions of one reflector).

The UR5 URDF of example-robot-data is turned into a DH chain (its parallel joints 2-3-4
make standard DH rank-deficient, so the chain uses modified DH with Hayati's beta).
A "true" robot is simulated off the nominal by about 1 mm and 0.15 deg, with joint zero
offsets of about 0.2 deg; a tracker of unknown pose, 2 m away, measures a reflector 10 cm
from the flange with 0.05 mm noise at 200 training and 100 test configurations. The
calibration estimates the DH parameters, the tracker pose and the reflector offset;
the script prints the identifiability, the test RMS against the noise floor, and writes
the data, the calibrated URDF and RESULT.json into ``--out``.

Run: ``python examples/calibrate_ur5_tracker.py --out ur5-out`` (a few seconds).
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings
from pathlib import Path

import numpy as np

from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
from kalibrot_pin.data.csv import write_measurements
from kalibrot_pin.geometry import matrix_from_rpy, transform
from kalibrot_pin.solvers import calibrate
from kalibrot_pin.urdf import load_robot_chain, write_calibrated_urdf

NOISE = 5e-5  # tracker noise per coordinate [m]
MARKER = np.array([0.01, -0.02, 0.10])  # reflector in the tool frame [m]
TRACKER = transform(matrix_from_rpy(np.array([0.02, -0.03, 2.4])), np.array([2.1, -0.6, 0.35]))


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("ur5-tracker-out"), metavar="DIR")
    parser.add_argument("--train", type=int, default=200, help="training configurations")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--show", action="store_true", help="plot the residuals in a window")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)

    chain = load_robot_chain("ur5", convention="modified")
    print(
        f"UR5 chain {chain.base_link} -> {chain.tip}: {chain.model.n_joints} joints, "
        f"{chain.model.convention} DH, Hayati links {list(chain.hayati_links)}"
    )
    true = perturb_model(chain.model, rng=rng)
    sets = {}
    for name, m in (("train", args.train), ("test", 100)):
        q = random_configurations(chain.model, m, rng)
        sets[name] = simulate_measurements(
            true, q, measurement_frame=TRACKER, markers=[MARKER], noise_position=NOISE, rng=rng
        )
        write_measurements(args.out / f"{name}.csv", sets[name], force=True)

    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = calibrate(chain.model, sets["train"], test=sets["test"], solver="pinv")
    elapsed = time.perf_counter() - t0
    for w in caught:
        print(f"warning: {w.message}")
    print(result.summary().split("\n  parameter")[0])
    floor = NOISE * math.sqrt(3.0)
    test_rms = result.test_errors.position_rms
    print(
        f"requested {len(result.problem.estimated_names)} parameters (DH + tracker pose + "
        f"reflector), rank {result.rank}, estimated {len(result.estimated_names)}"
    )
    print(
        f"test position RMS {test_rms * 1e3:.4f} mm, noise floor sqrt(3) sigma "
        f"{floor * 1e3:.4f} mm, ratio {test_rms / floor:.3f}; solved in {elapsed:.2f} s"
    )
    write_calibrated_urdf(
        chain,
        result.model,
        args.out / "ur5_calibrated.urdf",
        markers=list(result.markers),
        force=True,
    )
    (args.out / "result.json").write_text(json.dumps(result.to_dict(), indent=1) + "\n")
    print(f"wrote train.csv, test.csv, ur5_calibrated.urdf, result.json into {args.out}/")
    if args.show:
        import matplotlib.pyplot as plt

        e = np.linalg.norm(result.residuals(sets["test"])[:, :3], axis=1) * 1e3
        plt.hist(e, bins=30)
        plt.xlabel("test position error [mm]")
        plt.show()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

# /// script
# requires-python = ">=3.10"
# dependencies = ["kalibrot-pin"]
# ///
"""Regenerate the URDFs of the paper's robots in this folder from their DH tables.

* ``planar_3r.urdf``: planar 3R robot, paper Table Ia true values (a = 1, 0.5, 2 m).
* ``stanford_arm.urdf``: 6-DOF Stanford arm, paper Table Ib true values (joint 3 prismatic).
* ``kuka_iiwa14.urdf``: KUKA LBR iiwa 14, paper Table IIIa real values.

All use the standard DH convention; joint limits are assumptions of this package (the paper
does not list them): +-pi rad for the planar and Stanford revolute joints, [0, 1] m for the
Stanford prismatic joint, the KUKA datasheet limits for the iiwa.

Usage: ``python urdf/generate.py [--check]`` (``--check`` only compares, exit code 1 when a
shipped file differs from what this script generates).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from kalibrot_pin.model import DHModel
from kalibrot_pin.urdf import urdf_from_dh

HERE = Path(__file__).resolve().parent
PI = math.pi


def paper_models() -> dict[str, DHModel]:
    """The DH models of the paper's robots, by output file name."""
    planar = DHModel(
        [[0, 0, 1.0, 0], [0, 0, 0.5, 0], [0, 0, 2.0, 0]],
        "rrr",
        joint_names=("joint_1", "joint_2", "joint_3"),
        joint_limits=[[-PI, PI]] * 3,
        name="planar_3r",
    )
    stanford = DHModel(
        [
            [1.0, -PI / 2, 0, -PI / 2],
            [1.5, PI, 0, -PI / 2],
            [0.0, 0.0, 0, 0.0],
            [0.5, -PI / 2, 0, PI / 2],
            [0.0, -PI / 2, 0, -PI / 2],
            [0.1, 0.0, 0, 0.0],
        ],
        "rrprrr",
        joint_names=tuple(f"joint_{i}" for i in range(1, 7)),
        joint_limits=[[-PI, PI], [-PI, PI], [0.0, 1.0], [-PI, PI], [-PI, PI], [-PI, PI]],
        name="stanford_arm",
    )
    deg = PI / 180
    iiwa_lim = np.array([170, 120, 170, 120, 170, 120, 175]) * deg
    iiwa = DHModel(
        np.column_stack(
            [
                [0.36, 0, 0.42, 0, 0.40, 0, 0.126],
                [PI, PI, 0, PI, 0, PI, 0],
                np.zeros(7),
                [PI / 2] * 6 + [0.0],
            ]
        ),
        "rrrrrrr",
        joint_names=tuple(f"iiwa_joint_{i}" for i in range(1, 8)),
        joint_limits=np.column_stack([-iiwa_lim, iiwa_lim]),
        name="kuka_iiwa14",
    )
    return {"planar_3r.urdf": planar, "stanford_arm.urdf": stanford, "kuka_iiwa14.urdf": iiwa}


def generated_texts() -> dict[str, str]:
    """The URDF text of each shipped file, as this script generates it."""
    return {fname: urdf_from_dh(model) for fname, model in paper_models().items()}


def main(argv: list[str] | None = None) -> int:
    """Write (or with ``--check`` compare) the shipped URDFs; return the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare only, do not write")
    args = parser.parse_args(argv)
    status = 0
    for fname, text in generated_texts().items():
        path = HERE / fname
        if args.check:
            same = path.is_file() and path.read_text(encoding="utf-8") == text
            print(f"{fname}: {'up to date' if same else 'DIFFERS'}")
            status |= 0 if same else 1
        else:
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path}")
    return status


if __name__ == "__main__":
    sys.exit(main())

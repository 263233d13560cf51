"""``kalibrot-pin diff``: the joint-origin changes between a nominal and a calibrated URDF."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from kalibrot_pin.exceptions import ProblemError


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``diff`` command to ``sub``."""
    diff = sub.add_parser(
        "diff",
        help="list the joint origins a calibrated URDF changed, in mm and degrees",
        description="Compare a calibrated URDF with its nominal one joint by joint: per changed "
        "joint origin dx dy dz [mm] (parent link frame), the rotation [deg] (for a revolute "
        "joint, the tilt of its axis) and the zero offset [deg]; then the joints the "
        "calibrated URDF added (e.g. the marker links) or removed.",
    )
    diff.add_argument(
        "urdfs",
        nargs="+",
        type=Path,
        metavar="URDF",
        help="NOMINAL.urdf CALIBRATED.urdf (or only CALIBRATED.urdf with --robot)",
    )
    diff.add_argument(
        "--robot", metavar="NAME", help="the nominal URDF of an example-robot-data robot (ur5, ...)"
    )
    diff.add_argument(
        "--tip", metavar="LINK", help="only the joints from the root down to this link or joint"
    )
    diff.add_argument("--json", action="store_true", help="print the changes as JSON (SI units)")
    diff.set_defaults(func=_cmd_diff)


def _cmd_diff(args: argparse.Namespace) -> int:
    from kalibrot_pin.urdf import format_origin_changes, urdf_origin_changes

    files = list(args.urdfs)
    if args.robot is not None:
        if len(files) != 1:
            raise ProblemError(
                f"diff --robot {args.robot}: give only the calibrated URDF, got {len(files)} files"
            )
        from kalibrot_pin.urdf import load_robot_description

        files.insert(0, load_robot_description(args.robot).urdf_path)
    elif len(files) != 2:
        raise ProblemError(
            f"diff: give NOMINAL.urdf CALIBRATED.urdf (or --robot NAME CALIBRATED.urdf), got "
            f"{len(files)} file(s)"
        )
    changes = urdf_origin_changes(files[0], files[1], tip=args.tip)
    if args.json:
        print(json.dumps([c.to_dict() for c in changes], indent=1, allow_nan=False))
    else:
        print(f"{files[1]} against {files[0]}:")
        print(format_origin_changes(changes))
    return 0

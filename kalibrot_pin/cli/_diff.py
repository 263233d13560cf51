"""``kalibrot-pin diff``: the joint-origin changes between a nominal and a calibrated URDF.

The nominal robot is given as for the other commands (``--urdf FILE`` or ``--robot NAME``)
and the calibrated URDF with ``--calibrated`` (as for ``view``); the older positional form
``diff NOMINAL.urdf CALIBRATED.urdf`` (or ``diff --robot NAME CALIBRATED.urdf``) still works.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import examples
from kalibrot_pin.exceptions import ProblemError

EXAMPLES = (
    "kalibrot-pin diff --robot ur5 --calibrated kalibrot-demo/ur5_calibrated.urdf",
    "kalibrot-pin diff --urdf kalibrot-demo/ur5_true.urdf --calibrated "
    "kalibrot-demo/ur5_calibrated.urdf --tip wrist_3_link --json",
    "kalibrot-pin diff kalibrot-demo/ur5_true.urdf kalibrot-demo/ur5_calibrated.urdf  "
    "# the positional form: NOMINAL.urdf CALIBRATED.urdf",
)
"""The command lines that end ``diff --help`` (run by tests/test_help_examples.py)."""

USAGE = (
    "kalibrot-pin diff (--urdf NOMINAL.urdf | --robot NAME) --calibrated CALIBRATED.urdf "
    "[--tip LINK] [--json]\n"
    "       kalibrot-pin diff NOMINAL.urdf CALIBRATED.urdf [--tip LINK] [--json]"
)


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``diff`` command to ``sub``."""
    diff = sub.add_parser(
        "diff",
        help="list the joint origins a calibrated URDF changed, in mm and degrees",
        usage=USAGE,
        description="Compare a calibrated URDF with its nominal one joint by joint: per changed "
        "joint origin dx dy dz [mm] (parent link frame), the rotation [deg] (for a revolute "
        "joint, the tilt of its axis) and the zero offset [deg] (revolute) or [mm] "
        "(prismatic); then the joints the calibrated URDF added (e.g. the marker links) or "
        "removed.",
        **examples(*EXAMPLES),
    )
    g = diff.add_argument_group("nominal robot (one of --urdf, --robot, or the first URDF)")
    src = g.add_mutually_exclusive_group()
    src.add_argument("--urdf", type=Path, metavar="NOMINAL.urdf", help="the nominal URDF file")
    src.add_argument(
        "--robot", metavar="NAME", help="the nominal URDF of an example-robot-data robot (ur5, ...)"
    )
    diff.add_argument(
        "--calibrated",
        type=Path,
        metavar="CALIBRATED.urdf",
        help="the calibrated URDF (what calibrate --out wrote)",
    )
    diff.add_argument(
        "urdfs",
        nargs="*",
        default=[],
        type=Path,
        metavar="URDF",
        help="the older form: NOMINAL.urdf CALIBRATED.urdf (or only CALIBRATED.urdf with "
        "--urdf / --robot)",
    )
    diff.add_argument(
        "--tip", metavar="LINK", help="only the joints from the root down to this link or joint"
    )
    diff.add_argument("--json", action="store_true", help="print the changes as JSON (SI units)")
    diff.set_defaults(func=_cmd_diff)


def _files(args: argparse.Namespace) -> tuple[Path, Path]:
    """(nominal, calibrated) URDF files of the options and the positional URDFs."""
    files = list(args.urdfs)
    nominal: Path | None = args.urdf
    if args.robot is not None:
        from kalibrot_pin.urdf import load_robot_description

        nominal = load_robot_description(args.robot).urdf_path
    given = [f for f in (nominal, *files, args.calibrated) if f is not None]
    if len(given) != 2:
        raise ProblemError(
            "diff: give one nominal and one calibrated URDF (--urdf NOMINAL.urdf or --robot "
            f"NAME, and --calibrated CALIBRATED.urdf; or NOMINAL.urdf CALIBRATED.urdf), got "
            f"{_described(args)}"
        )
    return given[0], given[1]


def _described(args: argparse.Namespace) -> str:
    """What was given, for the message: e.g. ``--robot ur5 and 2 URDF file(s)``."""
    parts = [f"--urdf {args.urdf}"] if args.urdf is not None else []
    parts += [f"--robot {args.robot}"] if args.robot is not None else []
    parts += [f"--calibrated {args.calibrated}"] if args.calibrated is not None else []
    parts += [f"{len(args.urdfs)} URDF file(s)"] if args.urdfs else []
    return " and ".join(parts) if parts else "nothing"


def _cmd_diff(args: argparse.Namespace) -> int:
    from kalibrot_pin.urdf import format_origin_changes, urdf_origin_changes

    nominal, calibrated = _files(args)
    changes = urdf_origin_changes(nominal, calibrated, tip=args.tip)
    if args.json:
        print(json.dumps([c.to_dict() for c in changes], indent=1, allow_nan=False))
    else:
        print(f"{calibrated} against {nominal}:")
        print(format_origin_changes(changes))
    return 0

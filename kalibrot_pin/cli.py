"""The ``kalibrot-pin`` command line: parses arguments, calls the library, writes files.

Every subcommand exits 0 on success and, on bad input, prints one line
``kalibrot-pin: error: ...`` to stderr and exits 2 (no traceback).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from kalibrot_pin._version import __version__


def _cmd_demo(args: argparse.Namespace) -> int:
    import numpy as np

    from kalibrot_pin import DHModel, forward_kinematics, pose_jacobian

    p = np.pi / 2
    model = DHModel(
        [
            [1, -p, 0, -p],
            [1.5, np.pi, 0, -p],
            [0, 0, 0, 0],
            [0.5, -p, 0, p],
            [0, -p, 0, -p],
            [0.1, 0, 0, 0],
        ],
        "rrprrr",
        name="stanford",
    )
    q = np.random.default_rng(0).uniform(-1, 1, (5, 6))
    fk = forward_kinematics(model, q)
    J = pose_jacobian(model, q)
    print(f"{model}: tool positions [m] of 5 configurations")
    print(np.array2string(fk.positions, precision=4))
    print(f"pose Jacobian: shape {J.shape} (samples, rows, 4n + 12 parameters)")
    return 0


def get_argument_parser() -> argparse.ArgumentParser:
    """The argument parser of ``kalibrot-pin`` with all subcommands."""
    parser = argparse.ArgumentParser(
        prog="kalibrot-pin",
        description="Robot kinematic calibration on DH models and URDFs, checked with Pinocchio.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    demo = sub.add_parser("demo", help="run the bundled example end to end")
    demo.set_defaults(func=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = get_argument_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    from kalibrot_pin.exceptions import KalibrotError

    try:
        return int(args.func(args))
    except KalibrotError as err:
        print(f"kalibrot-pin: error: {err}", file=sys.stderr)
        return 2

"""``kalibrot-pin demo``: the bundled UR5 example, simulated and calibrated end to end."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``demo`` command to ``sub``."""
    demo = sub.add_parser(
        "demo",
        help="calibrate the bundled example end to end",
        description="Simulate a UR5 (example-robot-data) off by ~1 mm and 0.2 deg, measured by a "
        "laser tracker of unknown pose with a marker 10 cm from the flange; calibrate it and write "
        "the data, the calibrated URDF, RESULT.json and the report into --out.",
    )
    demo.add_argument("--out", type=Path, default=Path("kalibrot-demo"), metavar="DIR")
    demo.add_argument("--solver", choices=("pinv", "qp"), default="pinv")
    demo.add_argument("--no-report", action="store_true", help="skip the HTML report")
    demo.add_argument("--force", action="store_true", help="replace a previous demo in --out")
    demo.set_defaults(func=_cmd_demo)


def _cmd_demo(args: argparse.Namespace) -> int:
    from kalibrot_pin.demo import run_demo

    t0 = time.perf_counter()
    summary = run_demo(args.out, force=args.force, solver=args.solver, report=not args.no_report)
    print(summary)
    print(f"demo finished in {time.perf_counter() - t0:.1f} s; outputs in {args.out}/")
    return 0

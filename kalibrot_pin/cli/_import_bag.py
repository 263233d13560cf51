"""``kalibrot-pin import-bag``: a ROS bag's still windows as a measurement CSV."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import (
    _add_robot_options,
    _check_ranges,
    _load_robot,
    _positive,
    examples,
    integer,
    limit,
    number,
)
from kalibrot_pin.files import OutputTransaction

_BAG = (
    "examples/data/ur5_campaign --joints /joint_states --measure /tracker/point --robot ur5 "
    "--out data.csv"
)
EXAMPLES = (
    f"kalibrot-pin import-bag {_BAG}",
    f"kalibrot-pin import-bag {_BAG} --time-offset auto --force --json",
)
"""``--help``'s examples: the bundled bag (tests/test_help_examples.py runs them)."""


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``import-bag`` command to ``sub``."""
    from kalibrot_pin.data.bags import (
        MARGIN,
        MAX_ANGLE_SPREAD,
        MAX_OFFSET,
        MAX_SPREAD,
        MIN_STILL,
        MIN_WINDOW_SAMPLES,
        STILL_SPEED,
    )

    p = sub.add_parser(
        "import-bag",
        help="turn a ROS bag (joint states + a tracker) into a measurement CSV",
        description="Read a ROS 1 or ROS 2 bag (sqlite3 or mcap, with rosbags: pip install -e "
        "'.[ros]'), find the windows where the robot is still, and write one row per window: "
        "the joints and each measurement averaged over it (docs/ros.md). A summary goes to "
        "stderr: windows found, kept, left out and why, spreads, the clock offset estimated.",
        **examples(*EXAMPLES),
    )
    p.add_argument("bag", type=Path, metavar="BAG", help="a ROS 2 bag folder or a ROS 1 .bag file")
    p.add_argument(
        "--joints", required=True, metavar="TOPIC", help="the sensor_msgs/JointState topic"
    )
    p.add_argument(
        "--measure",
        action="append",
        default=[],
        metavar="TOPIC",
        help="a measurement topic (PointStamped, PoseStamped, TransformStamped, or "
        "/tf:PARENT->CHILD); repeat for markers 2, 3, ... in one frame",
    )
    p.add_argument(
        "--out", type=Path, required=True, metavar="DATA.csv", help="the measurement CSV"
    )
    p.add_argument(
        "--windows",
        type=Path,
        metavar="FILE",
        help="every still window with its spreads and verdict (default DATA.windows.csv)",
    )
    _add_robot_options(p, trees=False)
    g = p.add_argument_group("still windows")
    g.add_argument("--speed", type=number, default=STILL_SPEED, metavar="RAD/S",
                   help=f"every joint slower than this is still (default {STILL_SPEED:g})")  # fmt: skip
    g.add_argument("--min-still", type=number, default=MIN_STILL, metavar="SECONDS",
                   help=f"shortest still window (default {MIN_STILL:g})")  # fmt: skip
    g.add_argument("--margin", type=number, default=MARGIN, metavar="SECONDS",
                   help=f"cut from both ends of a window before averaging (default {MARGIN:g})")  # fmt: skip
    g.add_argument("--max-spread", type=limit, default=MAX_SPREAD, metavar="METRES",
                   help=f"leave out windows whose points spread more (default {MAX_SPREAD:g}; inf: keep all)")  # fmt: skip
    g.add_argument("--max-angle-spread", type=limit, default=MAX_ANGLE_SPREAD, metavar="RAD",
                   help=f"the same for orientations (default {MAX_ANGLE_SPREAD:g})")  # fmt: skip
    g.add_argument("--min-samples", type=integer, default=MIN_WINDOW_SAMPLES, metavar="N",
                   help=f"fewer measurement samples: no measurement (default {MIN_WINDOW_SAMPLES})")  # fmt: skip
    g.add_argument("--speed-from", choices=("positions", "velocity"), default="positions",
                   help="joint speed from position differences (default) or the velocity field")  # fmt: skip
    c = p.add_argument_group("clocks")
    c.add_argument(
        "--time-offset",
        type=_offset,
        default=0.0,
        metavar="SECONDS",
        help="the measurements' stamps are late by this many seconds (default 0), or 'auto': "
        "each topic's estimate",
    )
    c.add_argument("--max-offset", type=number, default=MAX_OFFSET, metavar="SECONDS",
                   help=f"largest offset the estimate searches (default {MAX_OFFSET:g})")  # fmt: skip
    c.add_argument("--clock", choices=("header", "receive"), default="header",
                   help="header stamps (default; receive time where 0) or the bag's receive times")  # fmt: skip
    lab = p.add_argument_group("ball in sockets")
    lab.add_argument("--point", action="append", default=[], metavar="LABEL@T0:T1",
                     help="the windows in this time range [s since the bag's start] are fixed point LABEL")  # fmt: skip
    lab.add_argument(
        "--point-topic", metavar="TOPIC", help="a std_msgs/String topic of point labels"
    )
    p.add_argument("--positions-only", action="store_true", help="leave the orientations out")
    p.add_argument("--json", action="store_true", help="print the import's figures as JSON")
    p.add_argument("--force", action="store_true", help="replace existing outputs")
    p.set_defaults(func=_cmd_import_bag)


def _offset(text: str) -> float | str:
    """--time-offset: seconds, or ``auto``."""
    return "auto" if text.strip().lower() == "auto" else number(text)


_RANGES = (
    ("--speed", "speed", True, _positive, "a speed > 0 [rad/s]"),
    ("--min-still", "min_still", True, _positive, "a duration > 0 [s]"),
    ("--margin", "margin", True, lambda v: math.isfinite(v) and v >= 0, "a duration >= 0 [s]"),
    ("--max-spread", "max_spread", True, lambda v: v > 0, "a length > 0 [m] (or inf)"),
    (
        "--max-angle-spread",
        "max_angle_spread",
        True,
        lambda v: v > 0,
        "an angle > 0 [rad] (or inf)",
    ),
    ("--min-samples", "min_samples", True, lambda v: v >= 1, "an integer >= 1"),
    ("--max-offset", "max_offset", True, _positive, "a duration > 0 [s]"),
)


def _cmd_import_bag(args: argparse.Namespace) -> int:
    from kalibrot_pin.data.bags import StillOptions, bag_files, import_bag, windows_path

    _check_ranges(args, _RANGES)
    options = StillOptions(
        speed=args.speed, min_duration=args.min_still, margin=args.margin,
        max_spread=args.max_spread, max_angle_spread=args.max_angle_spread,
        min_samples=args.min_samples, speed_from=args.speed_from,
    )  # fmt: skip
    robot = _load_robot(args, trees=False)
    side = args.windows if args.windows is not None else windows_path(args.out)
    with OutputTransaction(force=args.force, hint="--force") as tx:
        tx.add_inputs([*bag_files(args.bag), *robot.inputs])
        tx.add_file(args.out, label="--out")
        tx.add_file(side, label="--windows")
        tx.reserve()  # before reading the bag
        result = import_bag(
            args.bag, args.joints, args.measure, robot_joint_names=robot.model.joint_names,
            point_ranges=args.point, point_topic=args.point_topic, options=options,
            time_offset=args.time_offset, max_offset=args.max_offset, clock=args.clock,
            positions_only=args.positions_only,
        )  # fmt: skip
        result.write(args.out, side, transaction=tx)
        tx.commit()
    _report(args, result, side)
    return 0


def _report(args: argparse.Namespace, result: Any, side: Path) -> None:
    """The summary on stderr; the outputs (or the JSON figures) on stdout."""
    print(result.summary(), file=sys.stderr)
    for topic, est, used in zip(
        result.measure_topics, result.offset_estimates, result.time_offsets, strict=True
    ):
        # an offset of a fair part of the margin puts moving samples in the averages
        if est.reliable and abs(est.offset - used) > max(2 * est.step, 0.25 * args.margin):
            print(
                f"hint: {topic}: the data suggest --time-offset {est.offset:.3f} (or --time-offset auto)",
                file=sys.stderr,
            )
    if args.json:
        payload = result.to_dict()
        payload["outputs"] = {"csv": str(args.out), "windows": str(side)}
        print(json.dumps(payload, indent=1, allow_nan=False))
        return
    print(f"wrote {args.out}: {result.data.n_samples} rows ({len(result.windows)} still windows)")
    print(f"wrote {side}: the windows, their spreads and verdicts")

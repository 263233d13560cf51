"""``kalibrot-pin plan``: which configurations to measure, and the accuracy they will give."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import (
    _add_robot_options,
    _check_ranges,
    _floats,
    _load_robot,
    _positive,
    _RangeCheck,
    _Robot,
    examples,
    integer,
    number,
)
from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.files import OutputTransaction

EXAMPLES = (
    "kalibrot-pin plan --robot ur5 --count 30 --out poses.csv --result plan.json",
    "kalibrot-pin plan --robot panda --tip panda_hand --target-rms 1e-4 --pool 1000 --out "
    "panda_poses.csv --quiet",
    "kalibrot-pin plan --robot ur5 --measure fixed-points --count 20 --pool 1000 --out "
    "sockets.csv --quiet",
)
"""The command lines that end ``plan --help`` (run by tests/test_help_examples.py)."""

PLAN_FORMAT = "kalibrot-pin/plan@1"
"""The ``format`` of the ``--result`` file."""


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``plan`` command to ``sub``."""
    p = sub.add_parser(
        "plan",
        help="choose the configurations of a measurement campaign",
        description="Choose N configurations to measure (feasible: joint limits less a margin, "
        "no self-collision on the URDF's collision geometry, the marker in a working volume) that "
        "maximise the information on the identifiable parameters, write them in visiting order as "
        "a CSV of joint values, and predict the held-out accuracy of the calibrated model.",
        **examples(*EXAMPLES),
    )
    _add_robot_options(p, trees=False)
    size = p.add_mutually_exclusive_group(required=True)
    size.add_argument("--count", type=integer, metavar="N", help="number of configurations")
    size.add_argument(
        "--target-rms",
        type=number,
        metavar="M",
        help="instead of --count: the fewest configurations whose predicted held-out position "
        "RMS [m] is at most M (the model's own error for fixed points and planes)",
    )
    p.add_argument(
        "--measure",
        choices=("points", "pose", "fixed-points", "plane"),
        default="points",
        help="what will be measured: a marker's position in a sensor frame (default), with the "
        "orientation (pose), a ball seated in sockets (fixed-points), probe contacts with a plane",
    )
    p.add_argument(
        "--noise",
        type=number,
        default=5e-5,
        metavar="SIGMA",
        help="position noise per coordinate [m] (seating / contact noise; default 5e-5)",
    )
    p.add_argument(
        "--orientation-noise",
        type=number,
        default=1e-3,
        metavar="RAD",
        help="orientation noise per component [rad] for --measure pose (default 1e-3)",
    )
    p.add_argument("--seed", type=integer, default=0, help="seed of the candidate pool (default 0)")
    p.add_argument(
        "--out", type=Path, required=True, metavar="POSES.csv", help="the configurations"
    )
    p.add_argument(
        "--result", type=Path, metavar="PLAN.json", help="the plan and its predicted accuracy"
    )
    p.add_argument(
        "--criterion",
        choices=("D", "E"),
        default="D",
        help="D-optimal (log det, O1; default) or E-optimal (smallest eigenvalue, O3)",
    )
    p.add_argument(
        "--margin",
        type=number,
        default=0.02,
        metavar="F",
        help="keep off the joint limits by this fraction of each joint's range (default 0.02)",
    )
    vol = p.add_mutually_exclusive_group()
    vol.add_argument(
        "--box",
        metavar="X0,Y0,Z0,X1,Y1,Z1",
        help="the marker stays in this box [m] (world frame: the URDF root link)",
    )
    vol.add_argument(
        "--cone",
        metavar="X,Y,Z,AX,AY,AZ,DEG[,FAR]",
        help="the marker stays in the line of sight of a sensor at X,Y,Z looking along AX,AY,AZ "
        "(half angle DEG degrees, up to FAR metres) [m, world frame]",
    )
    p.add_argument(
        "--marker",
        metavar="X,Y,Z",
        help="marker position in the tip frame [m] (default 0.05,0,0.1)",
    )
    p.add_argument(
        "--socket-positions",
        metavar="X,Y,Z[;X,Y,Z...]",
        help="where the sockets will be [m, world frame], for --measure fixed-points (default: two, 0.2 m "
        "apart, in front of the robot; their distances are taken as known)",
    )
    p.add_argument(
        "--distance-std",
        type=number,
        default=5e-5,
        metavar="M",
        help="accuracy [m] of the known distances between the sockets (default 5e-5)",
    )
    p.add_argument(
        "--plane",
        metavar="NX,NY,NZ,D",
        help="the plane n . p = D [m, world frame] for --measure plane (default: horizontal, "
        "within reach)",
    )
    p.add_argument(
        "--pool",
        type=integer,
        default=5000,
        metavar="N",
        help="number of candidate configurations (default 5000)",
    )
    p.add_argument(
        "--start", metavar="Q1,...,QN", help="the configuration the tour starts from (default zero)"
    )
    p.add_argument("--srdf", type=Path, metavar="FILE", help="SRDF of collision pairs to ignore")
    p.add_argument("--no-collision-check", action="store_true", help="do not check self-collision")
    p.add_argument("--force", action="store_true", help="replace existing outputs")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_cmd_plan)


def _cmd_plan(args: argparse.Namespace) -> int:
    with OutputTransaction(force=args.force, hint="--force") as tx:
        return _run(args, tx)


def _margin_fraction(value: Any) -> bool:
    return math.isfinite(value) and 0 <= value < 0.5


def _pool_size(value: Any) -> bool:
    return bool(value >= 10)


def _at_least_one(value: Any) -> bool:
    return bool(value >= 1)


_NUMBER_CHECKS: tuple[_RangeCheck, ...] = (
    ("--noise", "noise", True, _positive, "a number > 0 [m]"),
    ("--orientation-noise", "orientation_noise", True, _positive, "a number > 0 [rad]"),
    ("--margin", "margin", True, _margin_fraction, "a fraction in [0, 0.5)"),
    ("--pool", "pool", True, _pool_size, "an integer >= 10"),
    ("--distance-std", "distance_std", True, _positive, "a number > 0 [m]"),
    ("--count", "count", False, _at_least_one, "an integer >= 1"),
    ("--target-rms", "target_rms", False, _positive, "a number > 0 [m]"),
)
"""The ranges of the numeric options (option, attribute, checked when not given, accepted,
expected)."""


def _check(args: argparse.Namespace) -> None:
    """Reject out-of-range numeric options before any work."""
    _check_ranges(args, _NUMBER_CHECKS)
    if args.socket_positions is not None and args.measure != "fixed-points":
        raise ProblemError("--socket-positions applies to --measure fixed-points only")
    if args.plane is not None and args.measure != "plane":
        raise ProblemError("--plane applies to --measure plane only")


def _volume(args: argparse.Namespace) -> Any:
    from kalibrot_pin.analysis import WorkingVolume

    if args.box is not None:
        v = _floats(args.box, 6, "--box")
        return WorkingVolume.box(v[:3], v[3:])
    if args.cone is not None:
        parts = args.cone.split(",")
        v = _floats(args.cone, 8 if len(parts) == 8 else 7, "--cone")
        far = v[7] if len(v) == 8 else math.inf
        return WorkingVolume.cone(v[:3], v[3:6], math.radians(v[6]), far=far)
    return None


SOCKET_GAP = 1e-3
"""[m] Two planned sockets closer than this are one socket given twice."""


def _sockets(value: str | None) -> Any:
    if value is None:
        return None
    groups = [g for g in value.split(";") if g.strip()]
    if not groups:
        raise ProblemError(f"--socket-positions: expected X,Y,Z[;X,Y,Z...] [m], got {value!r}")
    sockets = [_floats(g, 3, "--socket-positions") for g in groups]
    _check_distinct_sockets(sockets)
    return sockets


def _check_distinct_sockets(sockets: list[list[float]]) -> None:
    """No two sockets closer than :data:`SOCKET_GAP` (one socket given twice)."""
    for i, a in enumerate(sockets):
        for j in range(i):
            gap = sum((u - v) ** 2 for u, v in zip(a, sockets[j], strict=True)) ** 0.5
            if gap < SOCKET_GAP:
                raise ProblemError(
                    f"--socket-positions: sockets {j + 1} and {i + 1} are the same place "
                    f"({', '.join(f'{v:g}' for v in a)}; {gap * 1e3:.3g} mm apart); give "
                    "each socket once"
                )


def _plane(value: str | None) -> Any:
    """--plane NX,NY,NZ,D: a unit normal and the offset [m]."""
    if value is None:
        return None
    plane = _floats(value, 4, "--plane")
    norm = sum(v * v for v in plane[:3]) ** 0.5
    if abs(norm - 1.0) > 1e-6:
        raise ProblemError(
            f"--plane: the normal ({', '.join(f'{v:g}' for v in plane[:3])}) has length "
            f"{norm:.6g}; expected a unit normal NX,NY,NZ and the offset D [m] of n . p = D"
        )
    return plane


def _run(args: argparse.Namespace, tx: OutputTransaction) -> int:
    _check(args)
    design = _design(args)
    robot = _load_robot(args, trees=False)
    start = None
    if args.start is not None:
        start = _floats(args.start, robot.model.n_joints, "--start")
    _reserve(args, robot, tx)  # before the work
    plan = _plan(args, robot, design, start)
    _write_poses(args.out, plan, tx)
    if args.result is not None:
        payload = {"format": PLAN_FORMAT, "robot": robot.describe(), **plan.to_dict()}
        tx.write_text(args.result, json.dumps(payload, indent=1, allow_nan=False) + "\n")
    tx.commit()
    if not args.quiet:
        unit = "rad and m" if any(robot.model.is_prismatic) else "rad"
        print(summary(plan, robot.model.name, args.out, args.result, unit))
    return 0


def _design(args: argparse.Namespace) -> dict[str, Any]:
    """The geometry of the campaign: working volume, marker (None: the default), sockets, plane."""
    volume = _volume(args)
    marker = _floats(args.marker, 3, "--marker") if args.marker else None
    sockets = _sockets(args.socket_positions)
    plane = _plane(args.plane)
    return {"volume": volume, "marker": marker, "sockets": sockets, "planes": plane}


def _reserve(args: argparse.Namespace, robot: _Robot, tx: OutputTransaction) -> None:
    """Check --srdf and reserve --out and --result (no input may be an output)."""
    if args.srdf is not None and not args.srdf.is_file():
        raise ProblemError(f"--srdf: file not found: {args.srdf}")
    chain_urdf = robot.chain.urdf_path if robot.chain is not None else None
    tx.add_inputs([*robot.inputs, chain_urdf, args.srdf])
    tx.add_file(args.out, label="--out")
    tx.add_file(args.result, label="--result")
    tx.reserve()


def _plan(args: argparse.Namespace, robot: _Robot, design: dict[str, Any], start: Any) -> Any:
    """:func:`kalibrot_pin.analysis.plan_campaign` with the options."""
    from kalibrot_pin.analysis import DEFAULT_MARKER, plan_campaign

    marker = design["marker"]
    return plan_campaign(
        robot.chain if robot.chain is not None else robot.model,
        args.count,
        measure=args.measure,
        noise=args.noise,
        orientation_noise=args.orientation_noise,
        target_rms=args.target_rms,
        criterion=args.criterion,
        marker=marker if marker is not None else DEFAULT_MARKER,
        sockets=design["sockets"],
        distance_std=args.distance_std,
        planes=design["planes"],
        volume=design["volume"],
        margin=args.margin,
        pool_size=args.pool,
        collisions=not args.no_collision_check,
        srdf=str(args.srdf) if args.srdf is not None else None,
        start=start,
        rng=args.seed,
    )


def _write_poses(path: Path, plan: Any, tx: OutputTransaction) -> None:
    """POSES.csv: a header of the joint names, one row per configuration in visiting order.

    Radians (metres for prismatic joints), full precision. Fixed points and planes: the
    ``point`` (``plane``) label column too, so that the file, with the joint values recorded
    at each seating, is the measurement CSV ``calibrate`` reads.
    """
    if plan.measure in ("fixed-points", "plane"):
        import numpy as np

        from kalibrot_pin.data import MeasurementSet
        from kalibrot_pin.data.csv import write_measurements

        column = "point" if plan.measure == "fixed-points" else "plane"
        data = MeasurementSet(
            q=plan.q,
            joint_names=plan.joint_names,
            points=np.zeros((plan.count, 0, 3)),
            labels={column: tuple(plan.labels)},
        )
        write_measurements(path, data, transaction=tx)
        return
    lines = [",".join(plan.joint_names)]
    lines += [",".join(map(repr, q)) for q in plan.q.tolist()]
    tx.write_text(path, "\n".join(lines) + "\n")


def summary(plan: Any, name: str, out: Path, result: Path | None, unit: str = "rad") -> str:
    """What ``plan`` prints."""
    c = dict(plan.candidates)
    drawn, kept = c.pop("drawn"), c.pop("kept")
    rejected = "; rejected: " + ", ".join(f"{n} {why}" for why, n in c.items()) if c else ""
    lines = [
        f"planned {plan.count} configurations of {name} ({plan.measure}, {plan.criterion}-optimal "
        f"over {len(plan.identifiable)} identifiable parameters, rank {plan.rank}): wrote {out}"
        + (f" and {result}" if result is not None else ""),
        f"candidates: {drawn} tried, {kept} kept{rejected}",
        *plan.notes,
        _prediction_line(plan),
        *_distance_lines(plan),
        *_orientation_lines(plan),
        f"random {plan.count} from the same pool: the model's error {_mm(plan.random_model_rms)}",
    ]
    un = ", ".join(plan.unidentifiable) if plan.unidentifiable else "none"
    lines.append(f"unidentifiable with this design (held at nominal): {un}")
    if plan.gauge:
        lines.append("not determined by this measurement type: " + ", ".join(plan.gauge))
    lines.append(
        f"tour: {plan.travel:.4g} {unit} of joint travel (the sum over the moves of every "
        f"joint's |dq|) from the start configuration through the {plan.count} configurations in "
        f"the order of {out.name}; {plan.travel_unordered:.4g} {unit} in the order they were chosen"
    )
    return "\n".join(lines)


def _mm(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v * 1e3:.4g} mm"


def _prediction_line(plan: Any) -> str:
    """The predicted held-out position RMS, or the model's own error (fixed points, planes)."""
    if plan.predicted_rms is not None:
        floor = math.sqrt(3.0) * plan.noise
        return (
            f"predicted held-out position RMS: {_mm(plan.predicted_rms)} against measurements "
            f"with {_mm(plan.noise)} noise per coordinate (noise floor {_mm(floor)}); the "
            f"model's own error over the working volume: {_mm(plan.predicted_model_rms)}"
        )
    return (
        f"predicted error of the calibrated model over the working volume: "
        f"{_mm(plan.predicted_model_rms)} (after the rigid motion"
        + (" and scale" if plan.alignment == "similarity" else "")
        + " the measurements cannot fix)"
    )


def _distance_lines(plan: Any) -> list[str]:
    """Fixed points: the known distances between the planned sockets, as --distance options."""
    if plan.measure != "fixed-points" or len(plan.targets) <= 1:
        return []
    labels = list(plan.targets)
    pairs = " ".join(
        f"--distance {a}:{b}={_norm(plan.targets[a], plan.targets[b]):.6g}"
        for i, a in enumerate(labels)
        for b in labels[i + 1 :]
    )
    return [f"calibrate the recorded file with the known distances: {pairs}"]


def _orientation_lines(plan: Any) -> list[str]:
    if plan.predicted_orientation_rms is None:
        return []
    return [
        f"predicted held-out orientation RMS: {math.degrees(plan.predicted_orientation_rms):.4g}"
        " deg"
    ]


def _norm(a: Any, b: Any) -> float:
    return math.dist([float(v) for v in a], [float(v) for v in b])

"""``kalibrot-pin evaluate``: errors of a calibrated model (URDF, RESULT.json) on other data."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import (
    _add_robot_options,
    _load_robot,
    _read_data,
    _require_file,
    _root_from_base,
)
from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.results import RESULT_FORMAT


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``evaluate`` command to ``sub``."""
    ev = sub.add_parser(
        "evaluate",
        help="errors of a calibrated model on other data",
        description="Predict p = measurement_frame * FK_tip(q) * marker from a calibrated URDF and "
        "RESULT.json, and report the errors on a measurement CSV.",
    )
    _add_robot_options(ev)
    ev.add_argument("--result", type=Path, required=True, metavar="RESULT.json")
    ev.add_argument("--data", type=Path, required=True, metavar="TEST.csv")
    ev.add_argument("--length-unit", choices=("m", "cm", "mm"), default="m")
    ev.add_argument("--angle-unit", choices=("rad", "deg"), default="rad")
    ev.add_argument("--positions-only", action="store_true", help="ignore orientation columns")
    ev.add_argument("--use-markers", metavar="LIST", help="CSV marker numbers to use")
    ev.add_argument("--exclude-rows", metavar="LINES", help="leave out these CSV line numbers")
    ev.add_argument("--json", action="store_true", help="print the errors as JSON")
    ev.set_defaults(func=_cmd_evaluate)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    import numpy as np

    from kalibrot_pin.geometry import pose_from_xyz_quat
    from kalibrot_pin.problem import CalibrationProblem
    from kalibrot_pin.results import compute_errors

    robot = _load_robot(args)
    _require_file(args.result, "--result")
    from kalibrot_pin.data import read_json  # strict: duplicate keys, NaN, depth, huge integers

    payload = read_json(args.result, "--result", error=ProblemError)
    if not isinstance(payload, dict) or payload.get("format") != RESULT_FORMAT:
        raise ProblemError(f"--result {args.result}: expected a {RESULT_FORMAT!r} file")
    try:
        frame = pose_from_xyz_quat(
            payload["measurement_frame"]["xyz"], payload["measurement_frame"]["quat_xyzw"]
        )
        markers = [pose_from_xyz_quat(m["xyz"], m["quat_xyzw"]) for m in payload["markers"]]
        if not markers:
            raise ValueError("no marker")
    except (KeyError, TypeError, ValueError) as err:
        raise ProblemError(
            f"--result {args.result}: missing or malformed 'measurement_frame'/'markers' ({err})"
        ) from err
    T_root_base = _root_from_base(robot)
    if T_root_base is not None:
        frame = np.asarray(frame) @ T_root_base  # root pose -> base-link pose in the sensor
    data = _read_data(args.data, robot, args, "--data")
    if data.n_markers != len(markers) and not (data.n_markers == 0 and len(markers) == 1):
        raise ProblemError(
            f"--data {args.data} has {data.n_markers} markers but --result {args.result} has {len(markers)}"
        )
    orient = "log" if data.has_orientation else "none"
    problem = CalibrationProblem.create(
        robot.model,
        n_markers=data.n_markers,
        orientation=orient,
        measurement_frame=frame,
        markers=[np.asarray(T) for T in markers],
        identifiable_only=False,
    )
    obs = problem.observations(data)
    errors = compute_errors(problem, problem.initial_state(obs), obs)
    report = errors.to_dict()
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print(f"{args.data}: {errors.n_samples} samples")
        if errors.position_rms is not None:
            worst = errors.max_position_error or 0.0
            print(f"  position RMS {errors.position_rms * 1e3:.4f} mm, max {worst * 1e3:.4f} mm")
        if errors.orientation_rms is not None:
            print(f"  rotation RMS {math.degrees(errors.orientation_rms):.4f} deg")
        for k, v in errors.mse.items():
            unit = "mm^2" if k in ("x", "y", "z") else "rad^2"
            scale = 1e6 if k in ("x", "y", "z") else 1.0
            print(f"  MSE {k}: {v * scale:.6g} {unit}")
    return 0

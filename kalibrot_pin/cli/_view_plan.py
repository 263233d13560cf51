"""``kalibrot-pin view`` of a plan: the configurations ``plan`` wrote, with what it assumed.

``--data POSES.csv`` of joint values only (what ``plan`` writes), or ``--plan PLAN.json``
(its configurations, marker, sockets or planes and notes), or both (the CSV's rows, the
plan's assumptions): the nominal robot steps through the configurations with the marker
where it will be, the sockets or planes the plan assumed, and the plan's notes under the
legend.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path
from typing import Any

from kalibrot_pin.exceptions import DatasetError, ProblemError

NO_PLAN_NOTE = (
    "no --plan: the default marker (0.05, 0, 0.1 m in the tip frame) is drawn; give --plan "
    "PLAN.json for the plan's own marker, sockets or planes"
)


def is_plan_view(args: argparse.Namespace, data_error: DatasetError | None) -> bool:
    """Whether ``view`` shows a plan: ``--plan``, or a ``--data`` without measurements."""
    if getattr(args, "plan", None) is not None:
        return True
    return data_error is not None and "no measurement columns" in str(data_error)


def read_plan(path: Path, joint_names: tuple[str, ...]) -> dict[str, Any]:
    """PLAN.json (``kalibrot-pin plan --result``), checked against the robot's joints.

    Raises:
        ProblemError: Unreadable, not a plan, or a plan of other joints.
    """
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ProblemError(f"--plan {path}: cannot read it as JSON ({err})") from err
    if not isinstance(record, dict) or "configurations" not in record or "measure" not in record:
        raise ProblemError(
            f"--plan {path}: not a plan (expected the JSON that plan --result writes, "
            "with configurations and measure)"
        )
    names = tuple(record.get("joint_names") or ())
    if names != joint_names:
        raise ProblemError(
            f"--plan {path}: planned for the joints {list(names)}, not the robot's "
            f"{list(joint_names)}"
        )
    return record


def plan_inputs(args: argparse.Namespace, robot: Any) -> dict[str, Any]:
    """The configurations (M, n) and the plan's marker, sockets, planes and notes."""
    names = tuple(robot.model.joint_names)
    plan = read_plan(args.plan, names) if args.plan is not None else None
    if args.data is None and plan is None:
        raise ProblemError("view: give --data POSES.csv or --plan PLAN.json")
    q = _joint_rows(args, robot) if args.data is not None else plan["configurations"]  # type: ignore[index]
    if plan is None:
        return {"q": q, "notes": (NO_PLAN_NOTE,)}
    return {"q": q, **_assumed(plan)}


def _assumed(plan: dict[str, Any]) -> dict[str, Any]:
    """The marker, sockets or planes and notes a plan assumed."""
    targets = plan.get("targets") or {}
    measure = plan["measure"]
    return {
        "marker": plan.get("marker") or (0.05, 0.0, 0.1),
        "sockets": targets if measure == "fixed-points" else None,
        "planes": targets if measure == "plane" else None,
        "notes": tuple(str(n) for n in plan.get("notes") or ()),
    }


def _joint_rows(args: argparse.Namespace, robot: Any) -> Any:
    """The joint columns of ``--data`` (a label column of a socket or plane plan ignored)."""
    from kalibrot_pin.data.csv import read_configurations

    model = robot.model
    prismatic = [n for n, t in zip(model.joint_names, model.joint_types, strict=True) if t == "p"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the point / plane label column of such a plan
        rows = read_configurations(
            args.data, joint_names=model.joint_names, prismatic_joints=prismatic,
            length_unit=args.length_unit or "m", angle_unit=getattr(args, "angle_unit", None) or "rad",
        )  # fmt: skip
    return rows.q


def plan_view_scene(viewer: Any, args: argparse.Namespace, robot: Any, nominal: Any) -> Any:
    """The plan's scene (:func:`kalibrot_pin.viewer.plan_scene`)."""
    inputs = plan_inputs(args, robot)
    return viewer.plan_scene(nominal, robot.model, inputs.pop("q"), **inputs)

"""``kalibrot-pin compensate``: the commands that put the calibrated arm on its targets.

Reads RESULT.json (:func:`kalibrot_pin.results.read_result`), the targets (``--data``:
configurations as the nominal model understands them; ``--poses``: tool poses in the robot's
root frame, with optional joint columns as the starting configurations) and writes
COMMANDS.csv: the chain's joint columns (the commands, full precision, in the input's units),
then ``position_error`` and ``rotation_error`` (the predicted residual, in ``--length-unit``
and ``--angle-unit``), ``correction`` (the largest change of a joint from its target or seed,
in the joint columns' units), ``converged`` (1, or 0 for a row not reached) and ``reason``
(empty, or why the row was not reached: its status first, ``joint limit``, ``singular``,
``correction limit`` or ``unreachable``, then the joints; values in SI units). The rows not
reached are also named in one warning. The joint limits are those of RESULT.json's
``robot.source`` when it can be read (RESULT.json records none). The method is
:mod:`kalibrot_pin.results.compensation`'s. Exit status 0 when COMMANDS.csv is written (every
row flagged), 2 on bad input (nothing written).
"""

from __future__ import annotations

import argparse
import math
import warnings
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import (
    ANGLE_UNIT_CHOICES,
    LENGTH_UNIT_CHOICES,
    _floats,
    _require_file,
    examples,
    integer,
    number,
)
from kalibrot_pin.exceptions import DataWarning, ProblemError, URDFError
from kalibrot_pin.files import OutputTransaction

UNIT_SLIP_REACH = 5.0
"""A pose further from the base than this many times the arm's reach is in another unit."""
LIMIT_SLACK = 1e-9
"""[rad, m] A target this far beyond a joint limit is still within it (rounding)."""
COLUMNS = ("position_error", "rotation_error", "correction", "converged", "reason")
"""The columns COMMANDS.csv adds after the joints."""
LENGTHS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
"""Metres per length unit."""
ANGLES = {"rad": 1.0, "deg": math.pi / 180.0}
"""Radians per angle unit."""

DESCRIPTION = """\
Turn desired joint configurations (as the nominal model understands them: the target is
their tool pose on the nominal robot) or tool poses in the robot's root frame into the
commands that put the calibrated, deflected arm of RESULT.json there, by inverse
kinematics on the calibrated model (joint compliance and payload included), within the
joint limits, and write them with the predicted residual of each row and why a row was
not reached. Exit status 0 when COMMANDS.csv is written (the rows not reached are flagged
and named in a warning), 2 on bad input (nothing written)."""

_DEMO = "--result kalibrot-demo/result.json --data kalibrot-demo/test.csv"
EXAMPLES = (
    f"kalibrot-pin compensate {_DEMO} --out commands.csv",
    f"kalibrot-pin compensate {_DEMO} --marker 1 --positions-only --out tcp-commands.csv",
    f"kalibrot-pin compensate {_DEMO} --max-correction inf --out exact-commands.csv",
)
"""The epilog of ``--help``: command lines that run after ``kalibrot-pin demo``."""


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``compensate`` command to ``sub``."""
    p = sub.add_parser(
        "compensate",
        help="commands that reach desired configurations or poses on the calibrated arm",
        description=DESCRIPTION,
        **examples(*EXAMPLES),
    )
    p.add_argument(
        "--result", type=Path, required=True, metavar="RESULT.json", help="the calibration"
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--data",
        type=Path,
        metavar="TARGETS.csv",
        help="desired configurations: one column per joint of the chain (other columns are "
        "ignored with a warning)",
    )
    src.add_argument(
        "--poses",
        type=Path,
        metavar="POSES.csv",
        help="desired tool poses x,y,z,qx,qy,qz,qw in the robot's root frame (not the sensor "
        "frame), optionally with every joint column (the starting configuration of the row)",
    )
    p.add_argument("--out", type=Path, required=True, metavar="COMMANDS.csv", help="the commands")
    p.add_argument(
        "--marker",
        type=integer,
        metavar="K",
        help="the tool is marker K of RESULT.json (1 = the first, the parameters marker1_*), "
        "fixed to the tip (default: the tip frame, robot.tip)",
    )
    p.add_argument(
        "--max-correction",
        metavar="X",
        help="with --data: largest change of a joint from its desired value, in --angle-unit "
        "(prismatic joints: --length-unit; inf: no bound); a target that needs more is near a "
        "singularity and flagged (default 0.1 rad, 0.1 m); with --poses: from the seed "
        "(default: no bound)",
    )
    p.add_argument(
        "--angle-unit",
        choices=ANGLE_UNIT_CHOICES,
        help="unit of the joint columns in and out and of rotation_error (default: RESULT.json's "
        "units.input_angle_unit, or rad)",
    )
    p.add_argument(
        "--length-unit",
        choices=LENGTH_UNIT_CHOICES,
        help="unit of x,y,z, of prismatic joints and of position_error (default: RESULT.json's "
        "units.input_length_unit, or m)",
    )
    p.add_argument(
        "--seed",
        metavar="Q1,...,QN",
        help="with --poses: the starting configuration of every row, in --angle-unit (default: "
        "zero, moved within the joint limits)",
    )
    p.add_argument(
        "--positions-only",
        action="store_true",
        help="reach the tool positions only (an arm of fewer than 6 joints; a 6-joint arm keeps "
        "the smallest correction)",
    )
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_cmd_compensate)


def _cmd_compensate(args: argparse.Namespace) -> int:
    with OutputTransaction(force=args.force, hint="--force") as tx:
        return _run(args, tx)


def _run(args: argparse.Namespace, tx: OutputTransaction) -> int:
    from kalibrot_pin.results import compensate

    saved, target = _prepare(args, tx)
    limits, note = _source_limits(saved)
    table = _read_targets(args, saved, target)
    _check_targets(args, saved, table, limits, target)
    comp = compensate(
        saved,
        q=table.q if args.poses is None else None,
        poses=None if args.poses is None else _poses(table),
        seed=_seed(args, saved, table, target),
        marker=None if args.marker is None else args.marker - 1,
        limits=limits,
        max_correction=_bound(args, saved.model),
        positions_only=args.positions_only,
        warn=False,  # the rows not reached are named below, by their lines
    )
    if not comp.converged.all():
        warnings.warn(_not_reached(target, table.rows, comp, args.out), DataWarning, stacklevel=2)
    tx.write_text(args.out, commands_text(comp, saved.model, args.angle_unit, args.length_unit))
    tx.commit()
    if not args.quiet:
        print(summary(comp, target, args, note, saved))
    return 0


def _prepare(args: argparse.Namespace, tx: OutputTransaction) -> tuple[Any, Path]:
    """(RESULT.json, the targets' file): options checked, units set, --out reserved."""
    from kalibrot_pin.results import read_result

    if args.seed is not None and args.poses is None:
        raise ProblemError(
            "--seed applies to --poses only (the configurations of --data start at themselves)"
        )
    target = args.data if args.data is not None else args.poses
    _require_file(args.result, "--result")
    _require_file(target, "--data" if args.data is not None else "--poses")
    tx.add_inputs([args.result, target])
    tx.add_file(args.out, label="--out")
    saved = read_result(args.result)
    tx.add_inputs([_source_file(saved)])
    args.angle_unit = args.angle_unit or saved.angle_unit or "rad"
    args.length_unit = args.length_unit or saved.length_unit or "m"
    _check_marker(args, saved)
    tx.reserve()  # before the work
    return saved, target


def _check_marker(args: argparse.Namespace, saved: Any) -> None:
    """``--marker K`` names one of RESULT.json's markers."""
    if args.marker is not None and not 1 <= args.marker <= len(saved.markers):
        raise ProblemError(
            f"--marker {args.marker}: {args.result} has {len(saved.markers)} marker(s); give "
            f"1 to {len(saved.markers)}"
        )


# ------------------------------------------------------------------------- the inputs
def _scales(model: Any, angle_unit: str, length_unit: str) -> list[float]:
    """SI units per column unit of each joint (rad or m)."""
    return [
        LENGTHS[length_unit] if t == "prismatic" else ANGLES[angle_unit] for t in model.joint_types
    ]


def _read_targets(args: argparse.Namespace, saved: Any, path: Path) -> Any:
    """The rows of --data or --poses, in SI units."""
    from kalibrot_pin.data.csv import read_configurations

    model = saved.model
    return read_configurations(
        path,
        joint_names=model.joint_names,
        poses=args.poses is not None,
        length_unit=args.length_unit,
        angle_unit=args.angle_unit,
        prismatic_joints=[
            n for n, t in zip(model.joint_names, model.joint_types, strict=True) if t == "prismatic"
        ],
    )


def _poses(table: Any) -> Any:
    """The target poses (M, 4, 4) [m] of a poses file."""
    import numpy as np

    T = np.zeros((table.n_rows, 4, 4))
    T[:, :3, :3] = table.rotations
    T[:, :3, 3] = table.positions
    T[:, 3, 3] = 1.0
    return T


def _seed(args: argparse.Namespace, saved: Any, table: Any, path: Path) -> Any:
    """The starting configurations of --poses: the file's joint columns, or --seed, or None."""
    if args.poses is None:
        return None
    if args.seed is None:
        return table.q
    if table.q is not None:
        raise ProblemError(
            f"--seed: {path} has joint columns (a starting configuration per row); give one of them"
        )
    model = saved.model
    values = _floats(args.seed, model.n_joints, "--seed")
    scale = _scales(model, args.angle_unit, args.length_unit)
    return [v * s for v, s in zip(values, scale, strict=True)]


def _bound(args: argparse.Namespace, model: Any) -> Any:
    """``--max-correction`` per joint [rad, m], or None (the library's default)."""
    if args.max_correction is None:
        return None
    text = args.max_correction.strip()
    try:
        value = math.inf if text.lower() in ("inf", "infinity") else number(text)
    except ValueError:
        value = math.nan
    if not value > 0:  # NaN too
        raise ProblemError(
            f"--max-correction: expected a number > 0 (or inf), got {args.max_correction!r}"
        )
    scale = _scales(model, args.angle_unit, args.length_unit)
    return [value * s for s in scale]


def _check_targets(
    args: argparse.Namespace, saved: Any, table: Any, limits: Any, path: Path
) -> None:
    """Refuse configurations beyond the joint limits and poses far beyond the arm's reach."""
    if table.q is not None and limits is not None:
        _check_limits(args, saved.model, table, limits, path)
    if table.positions is not None:
        _check_reach(args, saved.model, table, path)


def _check_limits(
    args: argparse.Namespace, model: Any, table: Any, limits: Any, path: Path
) -> None:
    """Each joint value within its limits (a hint when the values look like degrees)."""
    import numpy as np

    q = table.q
    out = (q < limits[:, 0] - LIMIT_SLACK) | (q > limits[:, 1] + LIMIT_SLACK)
    if not out.any():
        return
    r, j = (int(v) for v in np.argwhere(out)[0])
    revolute = model.joint_types[j] != "prismatic"
    unit = args.angle_unit if revolute else args.length_unit
    scale = ANGLES[unit] if revolute else LENGTHS[unit]
    hint = ""
    as_deg = q[:, j] * math.pi / 180.0
    if revolute and unit == "rad" and np.all((as_deg >= limits[j, 0]) & (as_deg <= limits[j, 1])):
        hint = " (the values look like degrees: give --angle-unit deg)"
    lo, hi = limits[j, 0] / scale, limits[j, 1] / scale
    raise ProblemError(
        f"{path}, row {table.rows[r]}, column {model.joint_names[j]!r}: {q[r, j] / scale:.6g} "
        f"{unit} is beyond the joint limits [{lo:.6g}, {hi:.6g}] {unit}{hint}"
    )


def _reach(model: Any) -> float:
    """An upper bound [m] of the tool's distance from the base origin."""
    import numpy as np

    d = np.where(np.array(model.hayati), 0.0, np.abs(model.params[:, 0]))
    return float(np.sum(d + np.abs(model.params[:, 2])) + np.linalg.norm(model.tool[:3, 3]))


def _check_reach(args: argparse.Namespace, model: Any, table: Any, path: Path) -> None:
    """A pose far beyond the reach: the positions are in another unit."""
    import numpy as np

    reach = max(_reach(model), 1e-3)
    far = np.linalg.norm(table.positions - model.base[:3, 3], axis=1)
    r = int(np.argmax(far))
    if far[r] > UNIT_SLIP_REACH * reach:
        raise ProblemError(
            f"{path}, row {table.rows[r]}: the pose is {far[r]:.4g} m from the robot's base, "
            f"more than {UNIT_SLIP_REACH:g} times its reach ({reach:.3g} m): x,y,z are read in "
            f"{args.length_unit}; give --length-unit with the file's unit (mm, cm), and poses "
            "in the robot's root frame, not the sensor's"
        )


def _source_file(saved: Any) -> Path | None:
    """RESULT.json's ``robot.source`` when it is a file (an input of the run), else None."""
    src = saved.source
    if src is None or src.startswith("robot:") or not Path(src).is_file():
        return None
    return Path(src)


def _source_limits(saved: Any) -> tuple[Any, str]:
    """(joint limits (n, 2) [rad, m] of RESULT.json's ``robot.source``, or None; where from).

    A source that cannot be read (moved, another robot) gives none, with a warning.
    """
    src = saved.source
    if src is None:
        return None, f"none ({saved.path} names no robot.source)"
    try:
        limits, problem = _limits_of(src, saved.model.joint_names)
    except (URDFError, ProblemError, OSError) as err:
        limits, problem = None, str(err)
    if problem:
        warnings.warn(
            f"{saved.path}: robot.source {src}: {problem}; the commands are not checked "
            "against the joint limits",
            DataWarning,
            stacklevel=3,
        )
        return None, f"none (robot.source {src}: {problem})"
    if limits is None:
        return None, f"none ({src} gives none)"
    return limits, f"from {src}"


def _limits_of(src: str, joints: tuple[str, ...]) -> tuple[Any, str]:
    """(the limits (n, 2) of the chain's joints in a robot (URDF, DH file, name), problem)."""
    import numpy as np

    from kalibrot_pin.urdf import load_robot_description, parse_urdf

    if src.startswith("robot:"):
        path = Path(load_robot_description(src.removeprefix("robot:")).urdf_path)
    else:
        path = Path(src)
        if not path.is_file():
            return None, "the file is not there any more"
    if path.suffix.lower() == ".json":
        from kalibrot_pin.data.model_file import read_dh_model

        model = read_dh_model(path).model
        if tuple(model.joint_names) != tuple(joints):
            return None, f"its joints {list(model.joint_names)} are not the result's"
        return model.joint_limits, ""
    tree = parse_urdf(path.read_text(encoding="utf-8"), str(path))
    missing = [j for j in joints if j not in tree.joints]
    if missing:
        return None, f"it has no joint(s) {missing} of the result's chain"
    return np.array([tree.joints[j].limits for j in joints], dtype=float), ""


# ------------------------------------------------------------------------ the outputs
def commands_text(comp: Any, model: Any, angle_unit: str, length_unit: str) -> str:
    """COMMANDS.csv: the joints (full precision), the residual, the correction, the flags.

    Revolute joints and ``rotation_error`` in ``angle_unit``, prismatic joints and
    ``position_error`` in ``length_unit``; ``correction`` is the largest ``|q_c - q_ref|``
    over the joints in their columns' units; ``converged`` is 1 or 0 and ``reason`` empty or
    why (no comma, values in SI units).
    """
    import numpy as np

    scale = 1.0 / np.array(_scales(model, angle_unit, length_unit))
    angle, length = 1.0 / ANGLES[angle_unit], 1.0 / LENGTHS[length_unit]
    q = comp.commands * scale
    corr = np.abs(comp.correction * scale).max(axis=1)
    lines = [",".join([*model.joint_names, *COLUMNS])]
    for k in range(comp.n_rows):
        cells = [repr(float(v)) for v in q[k]]
        cells += [
            repr(float(comp.position_error[k] * length)),
            repr(float(comp.rotation_error[k] * angle)),
            repr(float(corr[k])),
            "1" if comp.converged[k] else "0",
            comp.reasons[k].replace(",", ";"),
        ]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def _not_reached(path: Path, rows: Any, comp: Any, out: Path) -> str:
    """The warning naming the rows not reached (their line numbers) and why."""
    bad = [k for k in range(comp.n_rows) if not comp.converged[k]]
    shown = ", ".join(f"row {int(rows[k])} ({comp.status[k]})" for k in bad[:10])
    more = f" and {len(bad) - 10} more" if len(bad) > 10 else ""
    n = comp.commands.shape[1]
    hint = f" (a {n}-joint arm cannot reach every pose: --positions-only)" if n < 6 else ""
    return (
        f"{path}: {len(bad)} of {comp.n_rows} target(s) not reached{hint}: {shown}{more}; their "
        f"commands in {out} are the closest found, with converged = 0, the predicted residual "
        "and the reason"
    )


def summary(comp: Any, path: Path, args: argparse.Namespace, limits_note: str, saved: Any) -> str:
    """What ``compensate`` prints."""
    import collections

    import numpy as np

    angle = 1.0 / ANGLES[args.angle_unit]
    n_ok = int(comp.converged.sum())
    reached = np.abs(comp.correction[comp.converged]).max(initial=0.0) * angle
    counts = collections.Counter(s for s in comp.status if s != "reached")
    flagged = "".join(f", {n} {s}" for s, n in sorted(counts.items()))
    lines = [
        f"compensated {comp.n_rows} target(s) of {path} with {args.result} (tool: {comp.tool}): "
        f"wrote {args.out}",
        f"reached {n_ok} of {comp.n_rows}{flagged}; on the reached rows: predicted residual up "
        f"to {comp.position_error[comp.converged].max(initial=0.0) * 1e3:.3g} mm and "
        f"{math.degrees(comp.rotation_error[comp.converged].max(initial=0.0)):.3g} deg, joint "
        f"corrections up to {reached:.4g} {args.angle_unit}",
        f"joint limits: {limits_note}",
    ]
    if np.any(comp.deflection):
        lines.append(
            f"joint compliance: deflections up to {np.abs(comp.deflection).max() * 1e3:.3g} mrad "
            f"at the commands ({comp.rounds} rounds of torques)"
        )
    held = _not_determined(saved)
    if held:
        lines.append(
            f"not corrected (the calibration could not determine them, held nominal): {held}"
        )
    return "\n".join(lines)


def _not_determined(saved: Any) -> str:
    """The robot parameters RESULT.json's data could not determine (gauge, unidentifiable)."""
    names: list[str] = []
    for key in ("gauge", "unidentifiable"):
        value = saved.payload.get(key)
        items = (
            value.keys() if isinstance(value, dict) else value if isinstance(value, list) else ()
        )
        names += [str(n) for n in items if str(n) in saved.model.parameter_names]
    return ", ".join(dict.fromkeys(names))


__all__ = ["add_parser", "commands_text", "summary"]

"""``kalibrot-pin evaluate``: did the calibration help? Both models of a RESULT.json on new data.

RESULT.json holds all a prediction needs: the calibrated DH model (``model``; for a URDF
chain its world frame is the URDF root), ``measurement_frame`` and ``markers``, and, when
the command line wrote it, the robot (``robot``: source, tip, base link), the units of
the training CSV (``units``) and the nominal robot with its own set-up fitted on the same
training data (``nominal``). Every field used is checked (types, finite and plausible
numbers, unit quaternions, proper rigid transforms) with one line naming the file and the
key. The tip, base, DH convention and CSV units default to RESULT.json's; an explicit option
that disagrees is an error naming both. The command predicts the data with both models
(:func:`kalibrot_pin.results.compare_models`) and prints them side by side with a verdict.
A robot option is recognised as RESULT.json's nominal robot (its ``robot.source``, or a
chain that reproduces the nominal model) or as its calibrated model (the calibrated URDF
or DH file), and names that model; any other robot is refused, saying what it is. The
data go through the same reader and the same checks
(:func:`kalibrot_pin.analysis.check_data`: unit slips, quaternion order, swapped joints) as
``calibrate``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from kalibrot_pin.cli._common import (
    ANGLE_UNIT_CHOICES,
    EXIT_NOT_A_CALIBRATION,
    LENGTH_UNIT_CHOICES,
    _add_robot_options,
    _calibrated_tip_chain,
    _load_robot,
    _read_data,
    _Robot,
    examples,
)
from kalibrot_pin.cli._measurements import add_measurement_options, measurement_values
from kalibrot_pin.exceptions import DatasetError, DataWarning, ProblemError

MATCH_TOL = 1e-6
"""A robot option reproduces RESULT.json's model when the tip poses agree to this [m, rad]."""
SUSPICIOUS_RATIO = 10.0
"""Warn when RESULT.json's frame and markers predict this many times worse than the same
model registered afresh on the data (with at least :data:`SUSPICIOUS_MIN` [m])."""
SUSPICIOUS_MIN = 1e-3

DESCRIPTION = """\
Did calibration help? Predict p = measurement_frame * FK_tip(q) * marker on a measurement
CSV (or socket recordings) with the two models of RESULT.json: the nominal robot with its
own sensor frame and markers fitted on the same training data (RESULT.json's nominal),
and the calibrated model. Both side by side: position and rotation RMS and max in mm and
deg, RMS per axis, the ratio to the noise level the fit estimated, and a verdict (better,
no better, worse; the rule is in --json's verdict_rule).

The robot, tip, DH convention and CSV units default to those of RESULT.json. A robot
option must be RESULT.json's nominal robot (its robot.source, or the same chains) or its
calibrated model (the calibrated URDF); it names that model.
"""

_DEMO = "--result kalibrot-demo/result.json --data kalibrot-demo/test.csv"
EXAMPLES = (
    f"kalibrot-pin evaluate {_DEMO}",
    f"kalibrot-pin evaluate {_DEMO} --json",
    f"kalibrot-pin evaluate --urdf kalibrot-demo/ur5_calibrated.urdf {_DEMO}",
    f"kalibrot-pin evaluate --robot ur5 {_DEMO}",
)
"""``--help``'s examples: runnable after ``kalibrot-pin demo --out kalibrot-demo``."""

if TYPE_CHECKING:
    from kalibrot_pin.results import ModelComparison, SavedResult


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``evaluate`` command to ``sub``."""
    ev = sub.add_parser(
        "evaluate",
        help="did calibration help? the nominal and the calibrated model on other data",
        description=DESCRIPTION,
        **examples(*EXAMPLES),
    )
    _add_robot_options(ev, optional="default: the models of RESULT.json")
    ev.set_defaults(convention=None)  # None: RESULT.json's
    defaults = {
        "tip": "tip link or frame of the chain (default: RESULT.json's robot.tip)",
        "base": "base link of the chain (default: RESULT.json's robot.base_link)",
        "convention": "DH convention of a URDF chain (default: RESULT.json's model.convention)",
    }
    for action in ev._actions:
        action.help = defaults.get(action.dest, action.help)
    ev.add_argument(
        "--result", type=Path, required=True, metavar="RESULT.json", help="the calibration"
    )
    src = ev.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--data", type=Path, metavar="TEST.csv", help="held-out measurements (not the training)"
    )
    src.add_argument(
        "--sockets",
        nargs="+",
        type=Path,
        metavar="DIR",
        help="held-out ball-in-socket recordings (one folder per placement): reports the "
        "consistency and the distance error",
    )
    ev.add_argument(
        "--length-unit",
        choices=LENGTH_UNIT_CHOICES,
        help="unit of the CSV positions (default: RESULT.json's units.input_length_unit, or m)",
    )
    ev.add_argument(
        "--angle-unit",
        choices=ANGLE_UNIT_CHOICES,
        help="unit of the CSV angles (default: RESULT.json's units.input_angle_unit, or rad)",
    )
    ev.add_argument("--positions-only", action="store_true", help="ignore orientation columns")
    ev.add_argument("--use-markers", metavar="LIST", help="CSV marker numbers to use")
    ev.add_argument("--exclude-rows", metavar="LINES", help="leave out these CSV line numbers")
    ev.add_argument(
        "--json",
        action="store_true",
        help="print the comparison as JSON (nominal and calibrated entries, SI units)",
    )
    add_measurement_options(ev, evaluation=True)
    ev.set_defaults(func=_cmd_evaluate)


# ------------------------------------------------------------------- options vs RESULT
def _agree(given: str | None, saved: str | None, option: str, path: Path, key: str) -> str | None:
    """The option's value, or RESULT.json's; an error if both are given and differ."""
    if given is not None and saved is not None and given != saved:
        raise ProblemError(
            f"{option} {given} disagrees with {path}: {key} is {saved!r} "
            f"(leave {option} out to use it)"
        )
    return given if given is not None else saved


def _robot_option(args: argparse.Namespace) -> tuple[str, str] | None:
    for option, value in (("--urdf", args.urdf), ("--robot", args.robot), ("--dh", args.dh)):
        if value is not None:
            return option, str(value)
    return None


def _is_saved_robot(option: str, value: str, saved: SavedResult) -> bool:
    """The robot option names RESULT.json's ``robot.source`` (the robot calibrated)."""
    src = saved.source
    if src is None:
        return False
    if option == "--robot":
        return src.lower() == f"robot:{value.strip().lower()}"
    try:
        return src == value or Path(src).resolve() == Path(value).resolve()
    except (OSError, ValueError):  # pragma: no cover - a path the OS cannot resolve
        return False


def _max_pose_gap(a: Any, b: Any, q: Any) -> tuple[float, float]:
    """Largest tip position [m] and rotation [rad] gap between two models over ``q``."""
    import numpy as np

    from kalibrot_pin.model import forward_kinematics

    fa, fb = forward_kinematics(a, q), forward_kinematics(b, q)
    dp = float(np.linalg.norm(fa.positions - fb.positions, axis=1).max())
    R = np.einsum("mji,mjk->mik", fa.rotations, fb.rotations)
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return dp, float(np.arccos(cos).max())


def _chain_q(data: Any, model: Any) -> Any:
    """The columns (M, n) of ``model``'s joints in ``data`` (absent ones at zero)."""
    import numpy as np

    names = list(data.joint_names)
    q = np.zeros((data.n_samples, model.n_joints))
    for j, name in enumerate(model.joint_names):
        if name in names:
            q[:, j] = np.asarray(data.q)[:, names.index(name)]
    return q


def _gap_text(gap: tuple[float, float]) -> str:
    return f"{gap[0] * 1e3:.4g} mm and {math.degrees(gap[1]):.4g} deg"


def _within(gap: tuple[float, float] | None) -> bool:
    return gap is not None and gap[0] <= MATCH_TOL and gap[1] <= MATCH_TOL


def _extra_chains(robot: _Robot) -> dict[str, Any]:
    """The robot option's chains besides the main one: its sensor's and its branches'."""
    extra = {"sensor": robot.sensor_chain, **(robot.branches or {})}
    return {name: chain for name, chain in extra.items() if chain is not None}


def _check_chain_joints(args: argparse.Namespace, robot: _Robot, saved: SavedResult) -> None:
    """Each extra chain of the robot option has the joints of RESULT.json's chain."""
    for name, chain in _extra_chains(robot).items():
        cal = saved.chains[name]
        if tuple(chain.model.joint_names) != tuple(cal.joint_names):
            raise ProblemError(
                f"the chain {name!r} of the robot option has joints {list(chain.model.joint_names)} "
                f"but {args.result}: chains.{name}.joint_names are {list(cal.joint_names)}"
            )


def _gap(robot: _Robot, models: SavedResult, data: Any, *, mount: bool) -> tuple[float, float]:
    """Largest tip gap [m, rad] of the robot option's chains from ``models``' over ``data``.

    ``mount``: the sensor chain's mount counts (False for the nominal model, whose mount
    is fitted: the nominal URDF's differs from it).
    """
    dp, dr = _max_pose_gap(robot.model, models.model, _chain_q(data, models.model))
    for name, chain in _extra_chains(robot).items():
        ref = models.chains[name]
        if name == "sensor" and not mount:
            ref = ref.replace(tool=chain.model.tool)
        p, r = _max_pose_gap(chain.model, ref, _chain_q(data, ref))
        dp, dr = max(dp, p), max(dr, r)
    return dp, dr


def _recognise(
    args: argparse.Namespace, robot: _Robot, saved: SavedResult, data: Any
) -> tuple[str, str]:
    """(which, name) of the robot option: RESULT.json's nominal robot or its calibrated model.

    The nominal robot: RESULT.json's ``robot.source``, or chains that reproduce the recorded
    nominal model. The calibrated model: chains that reproduce the calibrated one (the
    calibrated URDF or DH file). Anything else is refused, saying what it is.
    """
    given = _robot_option(args)
    assert given is not None
    option, value = given
    what = f"{option} {value}"
    if robot.chain is not None:
        what += f" (chain {robot.chain.base_link!r} -> {robot.chain.tip!r})"
    _check_joints(what, robot.model, saved, args.result)
    _check_chain_joints(args, robot, saved)
    if _is_saved_robot(option, value, saved):
        return (
            "nominal",
            f"{value} ({option}: the nominal robot of {args.result}, its robot.source)",
        )
    cal = _gap(robot, saved, data, mount=True)
    if _within(cal):
        return "calibrated", f"{value} ({option}: the calibrated model of {args.result})"
    nom = None if saved.nominal is None else _gap(robot, saved.nominal, data, mount=False)
    if _within(nom):
        return "nominal", f"{value} ({option}: the nominal robot of {args.result})"
    raise _other_model(args, saved, what, cal, nom)


def _check_joints(what: str, model: Any, saved: SavedResult, path: Path) -> None:
    """The robot option's joints (names, then types) must be RESULT.json's model's."""
    if model.joint_names != saved.model.joint_names:
        raise ProblemError(
            f"{what} has joints {list(model.joint_names)} but {path}: "
            f"model.joint_names are {list(saved.model.joint_names)}"
        )
    if model.joint_types != saved.model.joint_types:
        raise ProblemError(
            f"{what} has joint types {list(model.joint_types)} but {path}: "
            f"model.joint_types are {list(saved.model.joint_types)}"
        )


def _other_model(
    args: argparse.Namespace,
    saved: SavedResult,
    what: str,
    cal: tuple[float, float],
    nom: tuple[float, float] | None,
) -> ProblemError:
    """The error of a robot option that is neither model of RESULT.json (``cal``, ``nom``: how far off)."""
    gap = _gap_text(cal)
    if args.tip is not None and saved.tip is not None and args.tip != saved.tip:
        return ProblemError(
            f"--tip {args.tip} disagrees with {args.result}: robot.tip is {saved.tip!r} (the "
            f"chain to {args.tip!r} is up to {gap} off its calibrated model on {args.data})"
        )
    if saved.source is None and nom is None:
        return ProblemError(
            f"{what} is not the calibrated model of {args.result}: their tip poses differ "
            f"by up to {gap} on {args.data}; give the calibrated URDF written with this result "
            "(and its tip), or no robot option"
        )
    src = "" if saved.source is None else f" (robot.source {saved.source!r})"
    off = "" if nom is None else f", and by up to {_gap_text(nom)} from the nominal model's"
    return ProblemError(
        f"{what} is neither the calibrated model of {args.result} nor its nominal robot{src}: "
        f"their tip poses differ by up to {gap} from the calibrated model's{off} on "
        f"{args.data}; give the calibrated URDF written with this result or the robot it "
        "calibrated (and its tip), or no robot option"
    )


def _check_chains(args: argparse.Namespace, robot: _Robot, saved: SavedResult, data: Any) -> None:
    """The robot option must be RESULT.json's nominal robot or its calibrated model (``view``).

    A tree (a sensor on the robot, branches) is checked chain by chain on its own joints.
    """
    _recognise(args, robot, saved, data)


def _load_given_robot(args: argparse.Namespace, saved: SavedResult) -> _Robot | None:
    """The robot of --urdf / --robot / --dh with RESULT.json's tip, base and convention."""
    given = _robot_option(args)
    if given is None:
        _confirm_saved_chain(args, saved)
        return None
    _check_robot_source(args, saved, *given)
    explicit_tip = args.tip is not None
    _result_defaults(args, saved)
    robot = _load_robot(args)
    if robot.chain is None or explicit_tip:
        return robot
    chain = _calibrated_tip_chain(
        robot.chain.urdf_text,
        robot.chain.urdf_text,
        robot.chain,
        robot.chain.base_link,
        convention=robot.chain.model.convention,
    )
    if chain is None:
        return robot
    return _Robot(chain.model, chain=chain, source=robot.source, inputs=robot.inputs)


def _confirm_saved_chain(args: argparse.Namespace, saved: SavedResult) -> None:
    """No robot option: RESULT.json's model is the robot; --tip / --base can only confirm it."""
    for option, value, known, key in (
        ("--tip", args.tip, saved.tip, "robot.tip"),
        ("--base", args.base, saved.base_link, "robot.base_link"),
    ):
        if value is not None and known is None:
            raise ProblemError(
                f"{option} {value}: {args.result} names no {key}; give the calibrated "
                "URDF with --urdf to choose a chain"
            )
        _agree(value, known, option, args.result, key)


def _check_robot_source(
    args: argparse.Namespace, saved: SavedResult, option: str, value: str
) -> None:
    """--robot NAME must be RESULT.json's robot when that is an example-robot-data robot."""
    if (
        option == "--robot"
        and saved.source is not None
        and saved.source.startswith("robot:")
        and not _is_saved_robot(option, value, saved)
    ):
        raise ProblemError(
            f"--robot {value} disagrees with {args.result}: robot.source is {saved.source!r}"
        )


def _result_defaults(args: argparse.Namespace, saved: SavedResult) -> None:
    """RESULT.json's tip, base link, sensor and convention, where no option gave them.

    An option that disagrees with RESULT.json is an error naming both.
    """
    if args.dh is None:
        if args.tip is None:
            args.tip = saved.tip
        args.base = args.base if args.base is not None else saved.base_link
    given = getattr(args, "sensor", None)
    if given is not None or saved.sensor_link is not None:
        if saved.sensor_link is None:
            raise ProblemError(
                f"--sensor {args.sensor}: {args.result} calibrated no sensor on the robot "
                "(no robot.sensor); leave --sensor out"
            )
        args.sensor = _agree(given, saved.sensor_link, "--sensor", args.result, "robot.sensor.link")
    args.convention = _agree(
        args.convention, saved.model.convention, "--convention", args.result, "model.convention"
    )


@dataclass(frozen=True)
class _Bare:
    """A chain known by its DH model only (RESULT.json ``chains``), for reading the data."""

    model: Any  # DHModel


# ------------------------------------------------------------------------------ command
def _cmd_evaluate(args: argparse.Namespace) -> int:
    from kalibrot_pin.results import compare_models, read_result

    saved = read_result(args.result)
    _agree_units(args, saved)
    given = _load_given_robot(args, saved)
    reader = _reader(saved, args)
    measurements = measurement_values(args, args.length_unit)
    data = _read_evaluation_data(args, reader)
    _check_markers(args, data, saved)
    names = {}
    if given is not None:
        which, name = _recognise(args, given, saved, data)
        names[which] = name
    problem = _evaluation_problem(saved, data, measurements)
    diagnosis = _check_evaluation_data(args, problem, data)
    comparison = compare_models(saved, data, measurements, names=names)
    errors = comparison.calibrated.errors
    values = [v for v in (errors.position_rms, errors.orientation_rms) if v is not None]
    if not all(math.isfinite(v) for v in values):  # pragma: no cover - the fields are bounded
        raise ProblemError(f"--result {args.result}: the prediction is not finite")
    _warn_if_suspicious(args, errors.position_rms, diagnosis.position_residual)
    if args.json:
        print(json.dumps(comparison.to_dict(), indent=1))
    else:
        _print_comparison(args.data, comparison)
    return _beyond_noise(args, problem, problem.observations(data), errors)


def _agree_units(args: argparse.Namespace, saved: SavedResult) -> None:
    """--length-unit / --angle-unit: RESULT.json's units of the training CSV by default."""
    args.length_unit = _agree(
        args.length_unit, saved.length_unit, "--length-unit", args.result, "units.input_length_unit"
    )
    args.angle_unit = _agree(
        args.angle_unit, saved.angle_unit, "--angle-unit", args.result, "units.input_angle_unit"
    )


def _reader(saved: SavedResult, args: argparse.Namespace) -> _Robot:
    """RESULT.json's chains as a robot, for reading the data (their joints)."""
    sensor = saved.chains.get("sensor")
    return _Robot(
        saved.model,
        source=str(args.result),
        sensor_chain=None if sensor is None else _Bare(sensor),
        branches={c: _Bare(m) for c, m in saved.chains.items() if c != "sensor"} or None,
    )


def _read_evaluation_data(args: argparse.Namespace, reader: _Robot) -> Any:
    """The --data CSV, or the --sockets recordings (then ``args.data`` names their folders)."""
    if args.sockets is None:
        return _read_data(args.data, reader, args, "--data")
    from kalibrot_pin.cli._calibrate import _read_sockets

    data = _read_sockets(args.sockets, reader, args, "--sockets")
    args.data = ", ".join(str(f) for f in args.sockets)
    return data


def _check_markers(args: argparse.Namespace, data: Any, saved: SavedResult) -> None:
    """The data hold RESULT.json's markers (or none, for orientations alone of one marker)."""
    if data.n_markers != len(saved.markers) and not (
        data.n_markers == 0 and len(saved.markers) == 1
    ):
        raise ProblemError(
            f"--data {args.data} has {data.n_markers} markers but --result {args.result} has {len(saved.markers)}"
        )


def _evaluation_problem(saved: SavedResult, data: Any, measurements: dict[str, Any]) -> Any:
    """The problem of ``data`` with everything at RESULT.json's values and nothing estimated."""
    return saved.problem_for(data, measurements)


def _check_evaluation_data(args: argparse.Namespace, problem: Any, data: Any) -> Any:
    """The data checks of ``calibrate`` (unit slips, quaternion order, swapped joints).

    A unit slip names the file as the remedy: evaluate reads it in RESULT.json's unit.
    """
    from kalibrot_pin.analysis import check_data

    try:
        return check_data(problem, data)
    except DatasetError as err:
        text = str(err)
        if ": pass length_unit=" not in text:
            raise
        head, _, tail = text.partition(": pass length_unit=")
        unit = tail.split("'")[1] if "'" in tail else "?"
        raise DatasetError(
            f"{head}: evaluate reads {args.data} in {args.length_unit} (RESULT.json's "
            f"units.input_length_unit); the file looks like {unit}: convert it "
            f"(kalibrot_pin.data.csv.write_measurements(..., length_unit='{args.length_unit}'))"
        ) from None


def _warn_if_suspicious(args: argparse.Namespace, rms: float | None, fresh: float | None) -> None:
    """Warn when RESULT.json predicts far worse (``rms``) than a fresh registration (``fresh``)."""
    if rms is None or fresh is None:
        return
    if rms > max(SUSPICIOUS_RATIO * fresh, SUSPICIOUS_MIN):
        warnings.warn(
            f"{args.data}: the measurement frame and markers of {args.result} predict the points "
            f"with {rms * 1e3:.4g} mm RMS, while the same model registered "
            f"afresh on these data fits them to {fresh * 1e3:.4g} mm: the sensor or the "
            "markers moved since the calibration, or the result belongs to other data",
            DataWarning,
            stacklevel=3,  # the line that runs the command, as before the split
        )


# ----------------------------------------------------------------------------- output
_WIDTH = 30
"""Least width of the figure's name in the table."""


def _print_comparison(where: Any, c: ModelComparison) -> None:
    """The comparison as text: which models, the table side by side, the noise, the verdict."""
    print(f"{where}: {c.n_samples} samples")
    entries = [e for e in (c.nominal, c.calibrated) if e is not None]
    if c.nominal is None:
        print(f"  nominal     {c.nominal_model}")
    for e in entries:
        print(f"  {e.which:<11} {e.model}: {e.setup}")
    for note in c.notes:
        print(f"  {note}")
    table = _table(entries)
    width = max([_WIDTH, *(len(label) + 2 for label, _ in table)])
    print(f"  {'':<{width}}" + "".join(f"{e.which:>14}" for e in entries))
    for label, values in table:
        print(f"  {label:<{width}}{''.join(_cell(v) for v in values)}")
    print(f"  {_noise_words(c.noise)}")
    print(f"  {c.verdict_line()}")


def _cell(value: float | None) -> str:
    """A table cell: the value with 4 decimals, or ``-``."""
    return f"{'-' if value is None else f'{value:.4f}':>14}"


def _table(entries: list[Any]) -> list[tuple[str, list[float | None]]]:
    """The table's rows: (figure [unit], one value per entry)."""
    reports = [e.errors for e in entries]
    rows: list[tuple[str, list[float | None]]] = []

    def row(label: str, get: Any, scale: float) -> None:
        values = [get(r) for r in reports]
        if any(v is not None for v in values):
            rows.append((label, [None if v is None else v * scale for v in values]))

    deg = math.degrees(1.0)
    row("position RMS [mm]", lambda r: r.position_rms, 1e3)
    row("position max [mm]", lambda r: r.max_position_error, 1e3)
    for k in ("x", "y", "z"):
        row(f"  {k} RMS [mm]", lambda r, k=k: r.rms.get(k), 1e3)
    row("rotation RMS [deg]", lambda r: r.orientation_rms, deg)
    row("rotation max [deg]", lambda r: r.max_orientation_error, deg)
    for k in reports[-1].components[3:]:
        unit, scale = ("deg", deg) if k.startswith("r") else ("-", 1.0)
        row(f"  {k} RMS [{unit}]", lambda r, k=k: r.rms.get(k), scale)
    for key in _metric_order(reports[-1].metrics):
        row(f"{_metric_name(key)} [mm]", lambda r, key=key: r.metrics.get(key), 1e3)
    for group, label in (("position", "position RMS"), ("orientation", "rotation RMS"),
                         ("fixed_point", "consistency")):  # fmt: skip
        row(f"{label} / noise level", lambda r, g=group, e=entries: _ratio(e, r, g), 1.0)
    return rows


def _ratio(entries: list[Any], report: Any, group: str) -> float | None:
    """The noise ratio of ``group`` of the entry whose report is ``report``."""
    for e in entries:
        if e.errors is report:
            return e.noise_ratio.get(group)  # type: ignore[no-any-return]
    return None  # pragma: no cover - every report is an entry's


def _metric_order(metrics: dict[str, float]) -> list[str]:
    """The metric keys: each pooled figure, its maximum, then its figures per label."""
    pooled = [k for k in metrics if ":" not in k and not k.endswith("_max")]
    out = [k for key in pooled for k in _metric_group(metrics, key)]
    return out + [k for k in metrics if k not in out]


def _metric_group(metrics: dict[str, float], key: str) -> list[str]:
    """A pooled metric's keys: itself, its maximum, its figures per label."""
    head = [k for k in (key, f"{key}_max") if k in metrics]
    return head + [k for k in metrics if k.startswith(f"{key}:")]


def _metric_name(key: str) -> str:
    """A metric key in words: ``consistency``, ``  consistency front/hole_0``, ``... max``."""
    from kalibrot_pin.problem import measurement_types

    labels = {k: v for cls in measurement_types() for k, v in cls.metric_labels.items()}
    head, _, label = key.partition(":")
    if head.endswith("_max"):
        return labels.get(head[:-4], head[:-4].replace("_", " ")) + " max"
    name = labels.get(head, head.replace("_", " "))
    if head == "distance_error" and not label:
        name += " (mean |error|)"
    return f"  {name} {label.replace(':', '-')}" if label else name


def _noise_words(noise: dict[str, float]) -> str:
    """The noise level the fit estimated, in mm and deg per coordinate, and the ratios' rule."""
    if not noise:
        return "noise level: none estimated by the fit (no ratio to it)"
    parts = []
    for group, sigma in noise.items():
        if group == "orientation":
            parts.append(f"orientation {math.degrees(sigma):.3g} deg")
        else:
            parts.append(f"{group.replace('_', ' ')} {sigma * 1e3:.3g} mm")
    return (
        f"noise level estimated by the fit: {', '.join(parts)} per coordinate (a ratio is "
        "RMS / (sqrt(3) sigma), consistency / (sqrt(8/pi) sigma): 1 is the noise itself)"
    )


def _beyond_noise(args: argparse.Namespace, problem: Any, obs: Any, errors: Any) -> int:
    """0, or exit 4 with one line when the errors are far beyond any sensor noise.

    The position limit of ``calibrate``'s plausibility check: not a model of these data.
    Rotations are not judged here: RESULT.json does not say which components the
    calibration used (a fit of the positions alone leaves the rotation unconstrained).
    """
    from kalibrot_pin.analysis import reach_bound
    from kalibrot_pin.problem import measurement_types
    from kalibrot_pin.solvers import MAX_RESIDUAL, MAX_RESIDUAL_FRACTION

    limit = min(MAX_RESIDUAL, MAX_RESIDUAL_FRACTION * reach_bound(problem, obs.q))
    parts = []
    if errors.position_rms is not None and errors.position_rms > limit:
        parts.append(f"position RMS {errors.position_rms * 1e3:.4g} mm > {limit * 1e3:.4g} mm")
    labels = {k: v for cls in measurement_types() for k, v in cls.metric_labels.items()}
    for key, value in errors.metrics.items():  # the measurement types' figures, all lengths
        if ":" not in key and not key.endswith("_max") and abs(value) > limit:
            what = labels.get(key, key.replace("_", " "))
            parts.append(f"{what} {abs(value) * 1e3:.4g} mm > {limit * 1e3:.4g} mm")
    if not parts:
        return 0
    print(
        f"kalibrot-pin: error: {args.data}: {'; '.join(parts)}, far beyond any plausible sensor "
        f"noise: the calibration of {args.result} does not predict these data (another sensor "
        "frame, robot, tip or markers, or another unit or joint order)",
        file=sys.stderr,
    )
    return EXIT_NOT_A_CALIBRATION

"""``kalibrot-pin evaluate``: errors of a calibrated model (RESULT.json, URDF) on other data.

RESULT.json holds all a prediction needs: the calibrated DH model (``model``; for a URDF
chain its world frame is the URDF root), ``measurement_frame`` and ``markers``, and, when
the command line wrote it, the robot (``robot``: source, tip, base link) and the units of
the training CSV (``units``). Every field used is checked (types, finite and plausible
numbers, unit quaternions, proper rigid transforms) with one line naming the file and the
key. The tip, base, DH convention and CSV units default to RESULT.json's; an explicit option
that disagrees is an error naming both. A robot option is accepted if it is RESULT.json's
robot, or if its chain reproduces RESULT.json's model (the calibrated URDF or DH file);
the prediction always uses RESULT.json's model. The data go through the same reader and the
same checks (:func:`kalibrot_pin.analysis.check_data`: unit slips, quaternion order,
swapped joints) as ``calibrate``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import (
    EXIT_NOT_A_CALIBRATION,
    _add_robot_options,
    _load_robot,
    _read_data,
    _require_file,
    _Robot,
)
from kalibrot_pin.cli._measurements import add_measurement_options, measurement_values
from kalibrot_pin.exceptions import DatasetError, DataWarning, KalibrotError, ProblemError

QUAT_TOL = 1e-4
"""A quaternion whose norm is further than this from 1 is refused (closer: normalised)."""
ROT_TOL = 1e-6
"""A 4 x 4 transform whose rotation block is further than this from orthonormal is refused."""
MAX_LENGTH = 1e6
"""Largest length [m] accepted in RESULT.json (no robot or sensor is 1000 km away)."""
MAX_ANGLE = 1e3
"""Largest DH angle [rad] accepted in RESULT.json."""
MATCH_TOL = 1e-6
"""A robot option reproduces RESULT.json's model when the tip poses agree to this [m, rad]."""
SUSPICIOUS_RATIO = 10.0
"""Warn when RESULT.json's frame and markers predict this many times worse than the same
model registered afresh on the data (with at least :data:`SUSPICIOUS_MIN` [m])."""
SUSPICIOUS_MIN = 1e-3

_LENGTH_UNITS = ("m", "cm", "mm")
_ANGLE_UNITS = ("rad", "deg")


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``evaluate`` command to ``sub``."""
    ev = sub.add_parser(
        "evaluate",
        help="errors of a calibrated model on other data",
        description="Predict p = measurement_frame * FK_tip(q) * marker with the calibrated model "
        "of RESULT.json and report the errors on a measurement CSV. The robot, tip, DH "
        "convention and CSV units default to those of RESULT.json; a robot option must be "
        "RESULT.json's robot or reproduce its calibrated model (the calibrated URDF).",
    )
    _add_robot_options(ev, optional="default: the calibrated model of RESULT.json")
    ev.set_defaults(convention=None)  # None: RESULT.json's
    defaults = {
        "tip": "tip link or frame of the chain (default: RESULT.json's robot.tip)",
        "base": "base link of the chain (default: RESULT.json's robot.base_link)",
        "convention": "DH convention of a URDF chain (default: RESULT.json's model.convention)",
    }
    for action in ev._actions:
        action.help = defaults.get(action.dest, action.help)
    ev.add_argument("--result", type=Path, required=True, metavar="RESULT.json")
    src = ev.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", type=Path, metavar="TEST.csv")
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
        choices=_LENGTH_UNITS,
        help="unit of the CSV positions (default: RESULT.json's units.input_length_unit, or m)",
    )
    ev.add_argument(
        "--angle-unit",
        choices=_ANGLE_UNITS,
        help="unit of the CSV angles (default: RESULT.json's units.input_angle_unit, or rad)",
    )
    ev.add_argument("--positions-only", action="store_true", help="ignore orientation columns")
    ev.add_argument("--use-markers", metavar="LIST", help="CSV marker numbers to use")
    ev.add_argument("--exclude-rows", metavar="LINES", help="leave out these CSV line numbers")
    ev.add_argument("--json", action="store_true", help="print the errors as JSON")
    add_measurement_options(ev, evaluation=True)
    ev.set_defaults(func=_cmd_evaluate)


def _load_result_json(path: Path) -> Any:
    """The decoded JSON of ``--result`` (the one place RESULT.json is read)."""
    _require_file(path, "--result")
    from kalibrot_pin.data import read_json  # strict: duplicate keys, NaN, depth, huge integers

    return read_json(path, "--result", error=ProblemError)


# ------------------------------------------------------------------------ RESULT.json
@dataclass(frozen=True)
class _Saved:
    """The validated fields of RESULT.json that ``evaluate`` uses."""

    model: Any  # DHModel
    frame: Any  # (4, 4) T_sensor_world
    markers: list[Any]  # (4, 4) T_tip_marker each
    source: str | None  # robot.source
    tip: str | None  # robot.tip
    base_link: str | None  # robot.base_link
    length_unit: str | None  # units.input_length_unit
    angle_unit: str | None  # units.input_angle_unit
    chains: dict[str, Any] = dataclasses.field(default_factory=dict)  # name -> DHModel


@dataclass(frozen=True)
class _Bare:
    """A chain known by its DH model only (RESULT.json ``chains``), for reading the data."""

    model: Any  # DHModel


class _Fields:
    """Checks of decoded JSON values; every error names the file and the key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, what: str) -> ProblemError:
        return ProblemError(f"{self.path}: {key}: {what}")

    def get(self, obj: Any, key: str, name: str, *, required: bool = True) -> Any:
        if not isinstance(obj, dict):
            raise self.fail(name.rsplit(".", 1)[0] or name, f"expected an object, got {_kind(obj)}")
        if key not in obj:
            if required:
                raise self.fail(name, "missing")
            return None
        return obj[key]

    def number(self, value: Any, key: str, bound: float | None = None, unit: str = "") -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"expected a number, got {_kind(value)}")
        try:
            out = float(value)
        except OverflowError:
            raise self.fail(key, "number out of range") from None
        if not math.isfinite(out):
            raise self.fail(key, f"expected a finite number, got {out}")
        if bound is not None and abs(out) > bound:
            raise self.fail(key, f"{out:g} {unit} is out of range (at most {bound:g} {unit})")
        return out

    def numbers(self, value: Any, key: str, n: int, bound: float, unit: str) -> list[float]:
        if not isinstance(value, list) or len(value) != n:
            raise self.fail(key, f"expected a list of {n} numbers, got {_kind(value)}")
        return [self.number(v, f"{key}[{i}]", bound, unit) for i, v in enumerate(value)]

    def string(self, value: Any, key: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"expected a non-empty string, got {_kind(value)}")
        if choices is not None and value not in choices:
            raise self.fail(key, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def strings(self, value: Any, key: str, n: int | None = None) -> list[str]:
        if not isinstance(value, list) or (n is not None and len(value) != n):
            what = "a list of strings" if n is None else f"a list of {n} strings"
            raise self.fail(key, f"expected {what}, got {_kind(value)}")
        return [self.string(v, f"{key}[{i}]") for i, v in enumerate(value)]

    def pose(self, value: Any, key: str) -> Any:
        """``{"xyz": [3], "quat_xyzw": [4]}`` -> (4, 4); a unit quaternion within QUAT_TOL."""
        import numpy as np

        from kalibrot_pin.geometry import pose_from_xyz_quat

        xyz = self.numbers(self.get(value, "xyz", f"{key}.xyz"), f"{key}.xyz", 3, MAX_LENGTH, "m")
        quat = np.array(
            self.numbers(
                self.get(value, "quat_xyzw", f"{key}.quat_xyzw"), f"{key}.quat_xyzw", 4, 2.0, ""
            )
        )
        norm = float(np.linalg.norm(quat))
        if abs(norm - 1.0) > QUAT_TOL:
            raise self.fail(f"{key}.quat_xyzw", f"not a unit quaternion (norm {norm:.6g})")
        return pose_from_xyz_quat(np.array(xyz), quat / norm)

    def matrix(self, value: Any, key: str) -> Any:
        """A proper rigid (4, 4) transform as nested lists."""
        import numpy as np

        if not isinstance(value, list) or len(value) != 4:
            raise self.fail(key, f"expected 4 rows of 4 numbers, got {_kind(value)}")
        T = np.array(
            [self.numbers(r, f"{key}[{i}]", 4, MAX_LENGTH, "") for i, r in enumerate(value)]
        )
        R = T[:3, :3]
        err = float(np.abs(R.T @ R - np.eye(3)).max())
        if err > ROT_TOL or np.linalg.det(R) < 0 or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-12:
            raise self.fail(
                key, f"not a rigid transform (rotation off orthonormal by {err:.3g}, "
                f"det {np.linalg.det(R):.3g}, last row {T[3].tolist()})"
            )  # fmt: skip
        return T

    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(key, f"expected true or false, got {_kind(value)}")
        return value


def _kind(value: Any) -> str:
    """A short description of a JSON value for messages."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, (int, float)):
        return repr(value) if len(repr(value)) <= 30 else "a number"
    if isinstance(value, str):
        return repr(value) if len(value) <= 40 else "a string"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    return "an object"


def _saved_model(f: _Fields, payload: dict[str, Any], key: str = "model") -> Any:
    """RESULT.json ``model`` (or a ``chains`` entry) -> DHModel (every entry checked)."""
    import numpy as np

    from kalibrot_pin.model import CONVENTIONS, DHModel

    m = f.get(payload, key.rsplit(".", 1)[-1], key)
    if not isinstance(m, dict):
        raise f.fail(key, f"expected an object, got {_kind(m)}")
    types = f.get(m, "joint_types", f"{key}.joint_types")
    if not isinstance(types, list) or not types:
        raise f.fail(f"{key}.joint_types", f"expected a non-empty list, got {_kind(types)}")
    n = len(types)
    for i, t in enumerate(types):
        f.string(t, f"{key}.joint_types[{i}]", ("revolute", "prismatic"))
    names = f.strings(f.get(m, "joint_names", f"{key}.joint_names"), f"{key}.joint_names", n)
    if len(set(names)) != n:
        raise f.fail(f"{key}.joint_names", f"names repeat: {names}")
    hay_raw = f.get(m, "hayati", f"{key}.hayati")
    if not isinstance(hay_raw, list) or len(hay_raw) != n:
        raise f.fail(f"{key}.hayati", f"expected a list of {n} booleans, got {_kind(hay_raw)}")
    hay = [f.boolean(h, f"{key}.hayati[{i}]") for i, h in enumerate(hay_raw)]
    rows = f.get(m, "params", f"{key}.params")
    if not isinstance(rows, list) or len(rows) != n:
        raise f.fail(
            f"{key}.params", f"expected {n} rows [d or beta, theta, a, alpha], got {_kind(rows)}"
        )
    params = []
    for i, row in enumerate(rows):
        where = f"{key}.params[{i}]"
        if not isinstance(row, list) or len(row) != 4:
            raise f.fail(where, f"expected [d or beta, theta, a, alpha], got {_kind(row)}")
        bounds = (MAX_ANGLE if hay[i] else MAX_LENGTH, MAX_ANGLE, MAX_LENGTH, MAX_ANGLE)
        units = ("rad" if hay[i] else "m", "rad", "m", "rad")
        params.append(
            [
                f.number(v, f"{where}[{j}]", b, u)
                for j, (v, b, u) in enumerate(zip(row, bounds, units, strict=True))
            ]
        )
    convention = f.string(
        f.get(m, "convention", f"{key}.convention"), f"{key}.convention", CONVENTIONS
    )
    name = f.get(m, "name", f"{key}.name", required=False)
    try:
        return DHModel(
            params=np.array(params),
            joint_types=tuple(types),
            convention=convention,
            hayati=tuple(hay),
            base=f.matrix(f.get(m, "base", f"{key}.base"), f"{key}.base"),
            tool=f.matrix(f.get(m, "tool", f"{key}.tool"), f"{key}.tool"),
            joint_names=tuple(names),
            name=name if isinstance(name, str) and name else "robot",
        )
    except KalibrotError as err:
        raise f.fail(key, str(err)) from err


def _read_saved(path: Path, payload: Any) -> _Saved:
    """Validate the fields of RESULT.json that ``evaluate`` uses."""
    from kalibrot_pin.results import RESULT_FORMAT

    f = _Fields(path)
    if not isinstance(payload, dict) or payload.get("format") != RESULT_FORMAT:
        raise ProblemError(f"--result {path}: expected a {RESULT_FORMAT!r} file")
    model = _saved_model(f, payload)
    frame = f.pose(f.get(payload, "measurement_frame", "measurement_frame"), "measurement_frame")
    raw = f.get(payload, "markers", "markers")
    if not isinstance(raw, list) or not raw:
        raise f.fail("markers", f"expected a non-empty list of poses, got {_kind(raw)}")
    markers = [f.pose(mk, f"markers[{k}]") for k, mk in enumerate(raw)]
    source = tip = base = length = angle = None
    robot = f.get(payload, "robot", "robot", required=False)
    if robot is not None:
        if not isinstance(robot, dict):
            raise f.fail("robot", f"expected an object, got {_kind(robot)}")
        source = f.string(f.get(robot, "source", "robot.source"), "robot.source")
        if "tip" in robot:
            tip = f.string(robot["tip"], "robot.tip")
        if "base_link" in robot:
            base = f.string(robot["base_link"], "robot.base_link")
        if "joint_names" in robot:
            names = f.strings(robot["joint_names"], "robot.joint_names")
            if tuple(names) != model.joint_names:
                raise f.fail(
                    "robot.joint_names",
                    f"{names} disagree with model.joint_names {list(model.joint_names)}",
                )
        if "convention" in robot:
            conv = f.string(robot["convention"], "robot.convention")
            if conv != model.convention:
                raise f.fail(
                    "robot.convention",
                    f"{conv!r} disagrees with model.convention {model.convention!r}",
                )
    units = f.get(payload, "units", "units", required=False)
    if units is not None:
        if not isinstance(units, dict):
            raise f.fail("units", f"expected an object, got {_kind(units)}")
        f.string(f.get(units, "length", "units.length"), "units.length", ("m",))
        f.string(f.get(units, "angle", "units.angle"), "units.angle", ("rad",))
        if "input_length_unit" in units:
            length = f.string(units["input_length_unit"], "units.input_length_unit", _LENGTH_UNITS)
        if "input_angle_unit" in units:
            angle = f.string(units["input_angle_unit"], "units.input_angle_unit", _ANGLE_UNITS)
    raw_chains = payload.get("chains", {})
    if not isinstance(raw_chains, dict):
        raise f.fail("chains", f"expected an object, got {_kind(raw_chains)}")
    chains = {str(c): _saved_model(f, raw_chains, f"chains.{c}") for c in raw_chains}
    return _Saved(model, frame, markers, source, tip, base, length, angle, chains)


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


def _is_saved_robot(option: str, value: str, saved: _Saved) -> bool:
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


def _check_robot(args: argparse.Namespace, robot: _Robot, saved: _Saved, q: Any) -> None:
    """A robot option must be RESULT.json's robot or reproduce its calibrated model."""
    given = _robot_option(args)
    assert given is not None
    option, value = given
    what = f"{option} {value}"
    if robot.chain is not None:
        what += f" (chain {robot.chain.base_link!r} -> {robot.chain.tip!r})"
    if robot.model.joint_names != saved.model.joint_names:
        raise ProblemError(
            f"{what} has joints {list(robot.model.joint_names)} but {args.result}: "
            f"model.joint_names are {list(saved.model.joint_names)}"
        )
    if robot.model.joint_types != saved.model.joint_types:
        raise ProblemError(
            f"{what} has joint types {list(robot.model.joint_types)} but {args.result}: "
            f"model.joint_types are {list(saved.model.joint_types)}"
        )
    if _is_saved_robot(option, value, saved):
        return  # the nominal robot of the calibration: the prediction uses RESULT.json's model
    dp, dr = _max_pose_gap(robot.model, saved.model, q)
    if dp <= MATCH_TOL and dr <= MATCH_TOL:
        return  # the calibrated URDF / DH file of this result
    gap = f"{dp * 1e3:.4g} mm and {math.degrees(dr):.4g} deg"
    if args.tip is not None and saved.tip is not None and args.tip != saved.tip:
        raise ProblemError(
            f"--tip {args.tip} disagrees with {args.result}: robot.tip is {saved.tip!r} (the "
            f"chain to {args.tip!r} is up to {gap} off its calibrated model on {args.data})"
        )
    src = "" if saved.source is None else f" nor its robot.source {saved.source!r}"
    neither = "is not" if saved.source is None else "is neither"
    raise ProblemError(
        f"{what} {neither} the calibrated model of {args.result}{src}: their tip poses differ "
        f"by up to {gap} on {args.data}; give the calibrated URDF written with this result "
        "(and its tip), or no robot option"
    )


def _load_given_robot(args: argparse.Namespace, saved: _Saved) -> _Robot | None:
    """The robot of --urdf / --robot / --dh with RESULT.json's tip, base and convention."""
    if _robot_option(args) is None:
        # RESULT.json's model is the robot: --tip / --base can only confirm its robot fields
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
        return None
    option, value = _robot_option(args) or ("", "")
    if (
        option == "--robot"
        and saved.source is not None
        and saved.source.startswith("robot:")
        and not _is_saved_robot(option, value, saved)
    ):
        raise ProblemError(
            f"--robot {value} disagrees with {args.result}: robot.source is {saved.source!r}"
        )
    explicit_tip = args.tip is not None
    if args.dh is None:
        if not explicit_tip:
            args.tip = saved.tip
        args.base = args.base if args.base is not None else saved.base_link
    args.convention = _agree(
        args.convention, saved.model.convention, "--convention", args.result, "model.convention"
    )
    robot = _load_robot(args)
    calibrated_tip = "" if robot.chain is None else f"{robot.chain.tip_link}_calibrated"
    if (
        robot.chain is not None
        and not explicit_tip
        and any(f"{c}{calibrated_tip}{c}" in robot.chain.urdf_text for c in "\"'")
    ):
        # a tip that is the child of the last moving joint got a "<tip>_calibrated" link
        # carrying the calibrated tool in the calibrated URDF: use it when it is there
        from kalibrot_pin.exceptions import FrameNotFound, URDFError
        from kalibrot_pin.urdf import dh_from_urdf

        try:
            chain = dh_from_urdf(
                robot.chain.urdf_text,
                calibrated_tip,
                robot.chain.base_link,
                convention=robot.chain.model.convention,
            )
        except (FrameNotFound, URDFError):
            chain = None
        if chain is not None and chain.joint_names == robot.chain.joint_names:
            robot = _Robot(chain.model, chain=chain, source=robot.source, inputs=robot.inputs)
    return robot


# ------------------------------------------------------------------------------ command
def _cmd_evaluate(args: argparse.Namespace) -> int:

    from kalibrot_pin.analysis import check_data
    from kalibrot_pin.model import KinematicTree
    from kalibrot_pin.problem import CalibrationProblem, ProblemOptions
    from kalibrot_pin.results import compute_errors

    payload = _load_result_json(args.result)
    saved = _read_saved(args.result, payload)
    args.length_unit = _agree(
        args.length_unit, saved.length_unit, "--length-unit", args.result, "units.input_length_unit"
    )
    args.angle_unit = _agree(
        args.angle_unit, saved.angle_unit, "--angle-unit", args.result, "units.input_angle_unit"
    )
    given = _load_given_robot(args, saved)
    sensor = saved.chains.get("sensor")
    reader = _Robot(
        saved.model,
        source=str(args.result),
        sensor_chain=None if sensor is None else _Bare(sensor),
        branches={c: _Bare(m) for c, m in saved.chains.items() if c != "sensor"} or None,
    )
    measurements = measurement_values(args, args.length_unit)
    if args.sockets is not None:
        from kalibrot_pin.cli._calibrate import _read_sockets

        data = _read_sockets(args.sockets, reader, args, "--sockets")
        args.data = ", ".join(str(f) for f in args.sockets)
    else:
        data = _read_data(args.data, reader, args, "--data")
    if data.n_markers != len(saved.markers) and not (
        data.n_markers == 0 and len(saved.markers) == 1
    ):
        raise ProblemError(
            f"--data {args.data} has {data.n_markers} markers but --result {args.result} has {len(saved.markers)}"
        )
    if given is not None:
        _check_robot(args, given, saved, data.q)
    tree = KinematicTree(
        saved.model,
        saved.chains.get("sensor"),
        {c: m for c, m in saved.chains.items() if c != "sensor"},
    )
    options = ProblemOptions(
        estimate=[],
        measurement_frame="identity" if "sensor" in saved.chains else saved.frame,
        # orientations only (or fixed points): the first pose carries the marker
        markers=saved.markers[0] if data.n_markers == 0 else list(saved.markers),
        identifiable_only=False,
        measurements=measurements,
    )
    problem = CalibrationProblem.for_data(tree, data, options)
    try:
        diagnosis = check_data(problem, data)  # unit slips, quaternion order, swapped joints
    except DatasetError as err:
        # evaluate reads the CSV in RESULT.json's unit: the remedy is the file, not an option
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
    obs = problem.observations(data)
    errors = compute_errors(problem, problem.initial_state(obs), obs)
    report = errors.to_dict()
    values = [v for v in (errors.position_rms, errors.orientation_rms) if v is not None]
    if not all(math.isfinite(v) for v in values):  # pragma: no cover - the fields are bounded
        raise ProblemError(f"--result {args.result}: the prediction is not finite")
    fresh = diagnosis.position_residual
    if (
        errors.position_rms is not None
        and fresh is not None
        and errors.position_rms > max(SUSPICIOUS_RATIO * fresh, SUSPICIOUS_MIN)
    ):
        warnings.warn(
            f"{args.data}: the measurement frame and markers of {args.result} predict the points "
            f"with {errors.position_rms * 1e3:.4g} mm RMS, while the same model registered "
            f"afresh on these data fits them to {fresh * 1e3:.4g} mm: the sensor or the "
            "markers moved since the calibration, or the result belongs to other data",
            DataWarning,
            stacklevel=2,
        )
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print(f"{args.data}: {errors.n_samples} samples")
        if errors.position_rms is not None:
            worst = errors.max_position_error or 0.0
            print(f"  position RMS {errors.position_rms * 1e3:.4f} mm, max {worst * 1e3:.4f} mm")
        if errors.orientation_rms is not None:
            print(f"  rotation RMS {math.degrees(errors.orientation_rms):.4f} deg")
        if errors.consistency is not None:
            print(f"  fixed-point consistency {errors.consistency * 1e3:.4f} mm (mean distance of "
                  "the predicted points from their socket's mean)")  # fmt: skip
            for key, v in errors.metrics.items():
                if key.startswith("consistency:"):
                    print(f"    {key.split(':', 1)[1]}: {v * 1e3:.4f} mm")
        if errors.distance_error is not None:
            print(f"  distance error {errors.distance_error * 1e3:.4f} mm (mean |error|; max "
                  f"{errors.metrics['distance_error_max'] * 1e3:.4f} mm)")  # fmt: skip
        for k, v in errors.mse.items():
            unit = "mm^2" if k in ("x", "y", "z") else "rad^2"
            scale = 1e6 if k in ("x", "y", "z") else 1.0
            print(f"  MSE {k}: {v * scale:.6g} {unit}")
    return _beyond_noise(args, problem, obs, errors)


def _beyond_noise(args: argparse.Namespace, problem: Any, obs: Any, errors: Any) -> int:
    """0, or exit 4 with one line when the errors are far beyond any sensor noise.

    The position limit of ``calibrate``'s plausibility check: not a model of these data.
    Rotations are not judged here: RESULT.json does not say which components the
    calibration used (a fit of the positions alone leaves the rotation unconstrained).
    """
    from kalibrot_pin.analysis import reach_bound
    from kalibrot_pin.solvers import MAX_RESIDUAL, MAX_RESIDUAL_FRACTION

    limit = min(MAX_RESIDUAL, MAX_RESIDUAL_FRACTION * reach_bound(problem, obs.q))
    parts = []
    if errors.position_rms is not None and errors.position_rms > limit:
        parts.append(f"position RMS {errors.position_rms * 1e3:.4g} mm > {limit * 1e3:.4g} mm")
    if not parts:
        return 0
    print(
        f"kalibrot-pin: error: {args.data}: {'; '.join(parts)}, far beyond any plausible sensor "
        f"noise: the calibration of {args.result} does not predict these data (another sensor "
        "frame, robot, tip or markers, or another unit or joint order)",
        file=sys.stderr,
    )
    return EXIT_NOT_A_CALIBRATION

"""RESULT.json: the one writer and the one reader of a calibration's result file.

:func:`result_record` is the content ``calibrate`` writes (format ``kalibrot-pin/result@1``):
:meth:`CalibrationResult.to_dict` (with the measurement models' own records in
``measurements``), the robot it calibrated, the units of its input files and what the
measurement frame means for the URDF. :func:`write_result` writes it (one transaction with
the other outputs when given one). :func:`read_result` reads a file back into a
:class:`SavedResult`, checking every field it uses (types, finite and plausible numbers, unit
quaternions, proper rigid transforms, the chains of a tree against the robot they belong to,
every measurement model through the registry) with one line naming the file and the key.
``evaluate``, ``view`` and a Python user read results through it.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kalibrot_pin.data.csv import ANGLE_UNITS, LENGTH_UNITS
from kalibrot_pin.exceptions import KalibrotError, ProblemError
from kalibrot_pin.geometry import pose_from_xyz_quat, xyz_quat_from_pose
from kalibrot_pin.model import CONVENTIONS, SENSOR_CHAIN, DHModel, KinematicTree
from kalibrot_pin.problem import MEASUREMENT_TYPES, MeasurementModel
from kalibrot_pin.results.nominal import fit_nominal, sensor_frames
from kalibrot_pin.results.result import RESULT_FORMAT, CalibrationResult

QUAT_TOL = 1e-4
"""A quaternion whose norm is further than this from 1 is refused (closer: normalised)."""
ROT_TOL = 1e-6
"""A 4 x 4 transform whose rotation block is further than this from orthonormal is refused."""
MAX_LENGTH = 1e6
"""Largest length [m] accepted in RESULT.json (no robot or sensor is 1000 km away)."""
MAX_ANGLE = 1e3
"""Largest DH angle [rad] accepted in RESULT.json."""
UNIT_TOL = 1e-6
"""A plane normal further than this from unit length is refused."""


class Fields:
    """Checks of decoded JSON values; every error names the file and the key.

    Every check returns the value (converted) or raises :class:`ProblemError` with one line
    ``<file>: <key>: <what was wrong>``.
    """

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, what: str) -> ProblemError:
        """The error of ``key``."""
        return ProblemError(f"{self.path}: {key}: {what}")

    def get(self, obj: Any, key: str, name: str, *, required: bool = True) -> Any:
        """The value of ``key`` in the object ``obj`` (``name``: its full key)."""
        if not isinstance(obj, dict):
            raise self.fail(
                name.rsplit(".", 1)[0] or name, f"expected an object, got {kind_of(obj)}"
            )
        if key not in obj:
            if required:
                raise self.fail(name, "missing")
            return None
        return obj[key]

    def number(self, value: Any, key: str, bound: float | None = None, unit: str = "") -> float:
        """A finite number, at most ``bound`` in magnitude."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"expected a number, got {kind_of(value)}")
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
        """A list of ``n`` numbers, each at most ``bound`` in magnitude."""
        if not isinstance(value, list) or len(value) != n:
            raise self.fail(key, f"expected a list of {n} numbers, got {kind_of(value)}")
        return [self.number(v, f"{key}[{i}]", bound, unit) for i, v in enumerate(value)]

    def string(self, value: Any, key: str, choices: tuple[str, ...] | None = None) -> str:
        """A non-empty string, one of ``choices`` if given."""
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"expected a non-empty string, got {kind_of(value)}")
        if choices is not None and value not in choices:
            raise self.fail(key, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def strings(self, value: Any, key: str, n: int | None = None) -> list[str]:
        """A list of non-empty strings (``n`` of them if given)."""
        if not isinstance(value, list) or (n is not None and len(value) != n):
            what = "a list of strings" if n is None else f"a list of {n} strings"
            raise self.fail(key, f"expected {what}, got {kind_of(value)}")
        return [self.string(v, f"{key}[{i}]") for i, v in enumerate(value)]

    def pose(self, value: Any, key: str) -> Any:
        """``{"xyz": [3], "quat_xyzw": [4]}`` -> (4, 4); a unit quaternion within QUAT_TOL."""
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
        if not isinstance(value, list) or len(value) != 4:
            raise self.fail(key, f"expected 4 rows of 4 numbers, got {kind_of(value)}")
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
        """True or false."""
        if not isinstance(value, bool):
            raise self.fail(key, f"expected true or false, got {kind_of(value)}")
        return value


def kind_of(value: Any) -> str:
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


def _saved_model(f: Fields, payload: dict[str, Any], key: str = "model") -> Any:
    """RESULT.json ``model`` (or a ``chains`` entry) -> DHModel (every entry checked)."""
    m = f.get(payload, key.rsplit(".", 1)[-1], key)
    if not isinstance(m, dict):
        raise f.fail(key, f"expected an object, got {kind_of(m)}")
    types = _joint_types(f, m, key)
    n = len(types)
    names = f.strings(f.get(m, "joint_names", f"{key}.joint_names"), f"{key}.joint_names", n)
    if len(set(names)) != n:
        raise f.fail(f"{key}.joint_names", f"names repeat: {names}")
    hay_raw = f.get(m, "hayati", f"{key}.hayati")
    if not isinstance(hay_raw, list) or len(hay_raw) != n:
        raise f.fail(f"{key}.hayati", f"expected a list of {n} booleans, got {kind_of(hay_raw)}")
    hay = [f.boolean(h, f"{key}.hayati[{i}]") for i, h in enumerate(hay_raw)]
    params = _dh_rows(f, m, key, hay)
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


def _joint_types(f: Fields, m: dict[str, Any], key: str) -> list[Any]:
    """``<key>.joint_types``: a non-empty list of ``revolute`` / ``prismatic``."""
    types = f.get(m, "joint_types", f"{key}.joint_types")
    if not isinstance(types, list) or not types:
        raise f.fail(f"{key}.joint_types", f"expected a non-empty list, got {kind_of(types)}")
    for i, t in enumerate(types):
        f.string(t, f"{key}.joint_types[{i}]", ("revolute", "prismatic"))
    return types


def _dh_rows(f: Fields, m: dict[str, Any], key: str, hay: list[bool]) -> list[list[float]]:
    """``<key>.params``: per joint ``[d or beta, theta, a, alpha]`` [m, rad], in range.

    A Hayati joint's first entry is the angle beta [rad], else the length d [m].
    """
    n = len(hay)
    rows = f.get(m, "params", f"{key}.params")
    if not isinstance(rows, list) or len(rows) != n:
        raise f.fail(
            f"{key}.params", f"expected {n} rows [d or beta, theta, a, alpha], got {kind_of(rows)}"
        )
    params = []
    for i, row in enumerate(rows):
        where = f"{key}.params[{i}]"
        if not isinstance(row, list) or len(row) != 4:
            raise f.fail(where, f"expected [d or beta, theta, a, alpha], got {kind_of(row)}")
        bounds = (MAX_ANGLE if hay[i] else MAX_LENGTH, MAX_ANGLE, MAX_LENGTH, MAX_ANGLE)
        units = ("rad" if hay[i] else "m", "rad", "m", "rad")
        params.append(
            [
                f.number(v, f"{where}[{j}]", b, u)
                for j, (v, b, u) in enumerate(zip(row, bounds, units, strict=True))
            ]
        )
    return params


# --------------------------------------------------------------------------- the reader
@dataclass(frozen=True, eq=False)
class SavedResult:
    """What a RESULT.json says, checked (immutable).

    Attributes:
        path: The file.
        model: The calibrated main chain (its world frame: the URDF root, or the common
            ancestor of the sensor and the tip).
        frame: ``T_sensor_world`` (4, 4) of the default sensor (identity for a sensor on the
            robot: the measurements are in its frame).
        markers: Marker poses (4, 4) in the tip frame, in the CSV order.
        chains: The calibrated extra chains by name (``"sensor"``, branch names).
        source: The robot calibrated (``robot.source``: a file, ``robot:<name>``), or None.
        tip: ``robot.tip`` (``A,B`` for branches), or None.
        base_link: ``robot.base_link``, or None.
        sensor_link: ``robot.sensor.link`` (a sensor on the robot), or None.
        length_unit: The input CSV's length unit (``units.input_length_unit``), or None.
        angle_unit: The input CSV's angle unit, or None.
        points: Fixed points by label: position (3,) [m] in the world frame.
        planes: Planes by label: (unit normal (3,), offset [m]).
        measurements: The calibration's measurement models (``measurements``), rebuilt
            through the registry; empty for files written before they were recorded.
        compliance: The main chain's joint compliances by joint [rad/(N·m), m/N]
            (``compliance.joints``), empty without joint compliance.
        covariance: The covariance (P, P) of the estimated parameters (``covariance``: the
            values' units, m and rad; NaN where the file has null), or None for a file
            written before it was recorded.
        covariance_names: The P names of its rows (``covariance.names``), () without it.
        payload: The decoded JSON (of the ``nominal`` entry for :attr:`nominal`).
        nominal: The nominal robot with its set-up fitted on the training data (RESULT.json
            ``nominal``: its model, chains, frame, markers, points and planes; no
            compliance; the rest as here), or None in files written without it.
    """

    path: Path
    model: DHModel
    frame: Any
    markers: tuple[Any, ...]
    chains: Mapping[str, DHModel] = field(default_factory=dict)
    source: str | None = None
    tip: str | None = None
    base_link: str | None = None
    sensor_link: str | None = None
    length_unit: str | None = None
    angle_unit: str | None = None
    points: Mapping[str, Any] = field(default_factory=dict)
    planes: Mapping[str, tuple[Any, float]] = field(default_factory=dict)
    measurements: tuple[MeasurementModel, ...] = ()
    compliance: Mapping[str, float] = field(default_factory=dict)
    covariance: Any = None
    covariance_names: tuple[str, ...] = ()
    payload: Mapping[str, Any] = field(default_factory=dict)
    nominal: SavedResult | None = None

    def gravity(self) -> Any:
        """The inertial model of the compliances, or None without compliance.

        A :class:`~kalibrot_pin.urdf.GravityModel` rebuilt from ``compliance.inertias``.

        Raises:
            URDFError: The inertial model cannot be found again or lacks the joints.
        """
        if not self.compliance:
            return None
        from kalibrot_pin.urdf import gravity_from_record

        return gravity_from_record(self.payload["compliance"]["inertias"], str(self.path))

    def problem_for(self, data: Any, measurements: Mapping[str, Any] | None = None) -> Any:
        """The problem of ``data`` with every block at this calibration's values.

        Nothing is estimated: its predictions are the calibration's, compliance included.

        Args:
            data: Measurements (:class:`~kalibrot_pin.data.MeasurementSet`) of the robot.
            measurements: Measurement options (known distances...), SI values.

        Returns:
            A :class:`~kalibrot_pin.problem.CalibrationProblem` whose ``initial`` state is
            the calibration (``compute_errors(problem, problem.initial_state(obs), obs)``).
        """
        from kalibrot_pin.problem import COMPLIANCE_BLOCK, CalibrationProblem, ProblemOptions

        gravity = self.gravity()
        options = ProblemOptions(
            estimate=[],
            measurement_frame="identity" if SENSOR_CHAIN in self.chains else self.frame,
            # orientations only (or fixed points): the first pose carries the marker
            markers=self.markers[0] if data.n_markers == 0 else list(self.markers),
            identifiable_only=False,
            compliance=gravity is not None,
            gravity=gravity,
            measurements=dict(measurements or {}),
        )
        problem = CalibrationProblem.for_data(self.tree, data, options)
        if gravity is None:
            return problem
        c = np.array([self.compliance[j] for j in self.model.joint_names], dtype=float)
        return problem.replace(initial=problem.initial.replace(**{COMPLIANCE_BLOCK: c}))

    @property
    def tree(self) -> KinematicTree:
        """The calibrated robot's chains."""
        return KinematicTree(
            self.model,
            self.chains.get(SENSOR_CHAIN),
            {c: m for c, m in self.chains.items() if c != SENSOR_CHAIN},
        )


def read_result(path: str | Path, option: str = "--result") -> SavedResult:
    """Read and check a RESULT.json (format ``kalibrot-pin/result@1``).

    Args:
        path: The file.
        option: How the caller names the file in messages (a command-line option).

    Raises:
        ProblemError: Not such a file, or a field that is missing, malformed, implausible
            or inconsistent with the others (the message names the file and the key).
    """
    from kalibrot_pin.data import read_json  # strict: duplicate keys, NaN, depth, huge integers

    path = Path(path)
    if not path.is_file():
        raise ProblemError(f"{option}: file not found: {path}")
    payload = read_json(path, option, error=ProblemError)
    f = Fields(path)
    if not isinstance(payload, dict) or payload.get("format") != RESULT_FORMAT:
        raise ProblemError(f"{option} {path}: expected a {RESULT_FORMAT!r} file")
    model = _saved_model(f, payload)
    frame = f.pose(f.get(payload, "measurement_frame", "measurement_frame"), "measurement_frame")
    raw = f.get(payload, "markers", "markers")
    if not isinstance(raw, list) or not raw:
        raise f.fail("markers", f"expected a non-empty list of poses, got {kind_of(raw)}")
    markers = tuple(f.pose(mk, f"markers[{k}]") for k, mk in enumerate(raw))
    robot = _robot_fields(f, payload, model)
    units = _unit_fields(f, payload)
    raw_chains = payload.get("chains", {})
    if not isinstance(raw_chains, dict):
        raise f.fail("chains", f"expected an object, got {kind_of(raw_chains)}")
    chains = {str(c): _saved_model(f, raw_chains, f"chains.{c}") for c in raw_chains}
    _check_tree(f, payload, chains)
    measurements = _measurement_fields(f, payload, chains, len(markers))
    saved = SavedResult(
        path=path, model=model, frame=frame, markers=markers, chains=chains, **robot, **units,
        points=_point_fields(f, payload), planes=_plane_fields(f, payload),
        measurements=measurements, compliance=_compliance_fields(f, payload, model),
        **_covariance_fields(f, payload), payload=payload,
    )  # fmt: skip
    return dataclasses.replace(saved, nominal=_saved_nominal(f, payload, saved))


def _saved_nominal(f: Fields, payload: dict[str, Any], saved: SavedResult) -> SavedResult | None:
    """``nominal``: the nominal model and its fitted set-up, checked against the calibrated."""
    raw = payload.get("nominal")
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise f.fail("nominal", f"expected an object, got {kind_of(raw)}")
    model = _saved_model(f, raw, "nominal.model")
    for key in ("joint_names", "joint_types"):
        if getattr(model, key) != getattr(saved.model, key):
            raise f.fail(
                f"nominal.model.{key}",
                f"{list(getattr(model, key))} disagree with model.{key} "
                f"{list(getattr(saved.model, key))}",
            )
    key = "nominal.measurement_frame"
    frame = f.pose(f.get(raw, "measurement_frame", key), key)
    markers = raw.get("markers")
    if not isinstance(markers, list) or len(markers) != len(saved.markers):
        raise f.fail(
            "nominal.markers", f"expected {len(saved.markers)} poses, got {kind_of(markers)}"
        )
    chains = _nominal_chains(f, raw, saved)
    return dataclasses.replace(
        saved, model=model, frame=frame,
        markers=tuple(f.pose(mk, f"nominal.markers[{k}]") for k, mk in enumerate(markers)),
        chains=chains, points=_point_fields(f, raw, "nominal.points"),
        planes=_plane_fields(f, raw, "nominal.planes"), compliance={}, payload=raw, nominal=None,
        covariance=None, covariance_names=(),
    )  # fmt: skip


def _nominal_chains(f: Fields, raw: dict[str, Any], saved: SavedResult) -> dict[str, DHModel]:
    """``nominal.chains``: the calibrated model's chains, each with the same joints."""
    chains = raw.get("chains", {})
    if not isinstance(chains, dict) or set(chains) != set(saved.chains):
        raise f.fail("nominal.chains", f"expected the chains {sorted(saved.chains)}")
    out = {str(c): _saved_model(f, chains, f"nominal.chains.{c}") for c in chains}
    for c, m in out.items():
        if m.joint_names != saved.chains[c].joint_names:
            raise f.fail(
                f"nominal.chains.{c}.joint_names",
                f"{list(m.joint_names)} disagree with chains.{c}.joint_names "
                f"{list(saved.chains[c].joint_names)}",
            )
    return out


MAX_COVARIANCE = 1e12
"""Largest covariance entry accepted in RESULT.json (in m^2, rad^2 or their product)."""
SYMMETRY_TOL = 1e-9
"""Relative asymmetry of ``covariance.matrix`` above which it is refused."""


def _covariance_fields(f: Fields, payload: dict[str, Any]) -> dict[str, Any]:
    """``covariance``: unique parameter names and a symmetric (P, P) matrix of numbers or null.

    Every name must be one of ``parameters``' names (when the file lists them).
    """
    raw = payload.get("covariance")
    if raw is None:
        return {"covariance": None, "covariance_names": ()}
    names = _covariance_names(f, raw, payload)
    rows = f.get(raw, "matrix", "covariance.matrix")
    n = len(names)
    if not isinstance(rows, list) or len(rows) != n:
        raise f.fail("covariance.matrix", f"expected {n} rows of {n} numbers, got {kind_of(rows)}")
    C = np.array([_covariance_row(f, r, i, n) for i, r in enumerate(rows)]).reshape(n, n)
    finite = np.isfinite(C)
    gap = np.where(finite & finite.T, np.abs(C - C.T), 0.0)
    scale = np.where(finite, np.abs(C), 0.0).max(initial=0.0)
    if gap.max(initial=0.0) > SYMMETRY_TOL * max(scale, 1e-300):
        raise f.fail("covariance.matrix", "not symmetric")
    return {"covariance": C, "covariance_names": tuple(names)}


def _covariance_names(f: Fields, raw: Any, payload: dict[str, Any]) -> list[str]:
    """``covariance.names``: distinct, each one of the file's parameters."""
    names = f.strings(f.get(raw, "names", "covariance.names"), "covariance.names")
    if len(set(names)) != len(names):
        raise f.fail("covariance.names", "a name is given twice")
    known = [p.get("name") for p in payload.get("parameters", []) if isinstance(p, dict)]
    unknown = [n for n in names if known and n not in known]
    if unknown:
        raise f.fail("covariance.names", f"{unknown[0]!r} is not one of the parameters")
    return names


def _covariance_row(f: Fields, row: Any, i: int, n: int) -> list[float]:
    """Row ``i`` of ``covariance.matrix``: ``n`` numbers (null read as NaN)."""
    key = f"covariance.matrix[{i}]"
    if not isinstance(row, list) or len(row) != n:
        raise f.fail(key, f"expected a list of {n} numbers, got {kind_of(row)}")
    return [
        math.nan if v is None else f.number(v, f"{key}[{j}]", MAX_COVARIANCE, "")
        for j, v in enumerate(row)
    ]


def _compliance_fields(f: Fields, payload: dict[str, Any], model: DHModel) -> dict[str, float]:
    """``compliance.joints``: one finite compliance per joint of the main chain.

    And the inertial model's record (``compliance.inertias.source``, ``.joints``).
    """
    from kalibrot_pin.problem import COMPLIANCE_BOUND

    raw = payload.get("compliance")
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise f.fail("compliance", f"expected an object, got {kind_of(raw)}")
    joints = f.get(raw, "joints", "compliance.joints")
    if not isinstance(joints, dict) or list(joints) != list(model.joint_names):
        raise f.fail(
            "compliance.joints",
            f"expected one compliance per joint of the chain, {list(model.joint_names)}",
        )
    out = {
        j: f.number(v, f"compliance.joints.{j}", bound=100 * COMPLIANCE_BOUND, unit="rad/(N m)")
        for j, v in joints.items()
    }
    inertias = f.get(raw, "inertias", "compliance.inertias")
    if not isinstance(inertias, dict) or not isinstance(inertias.get("source"), str):
        raise f.fail("compliance.inertias", "expected an object with the inertial model's source")
    if inertias.get("joints") != list(model.joint_names):
        raise f.fail("compliance.inertias.joints", f"expected {list(model.joint_names)}")
    return out


def _robot_fields(f: Fields, payload: dict[str, Any], model: DHModel) -> dict[str, Any]:
    """``robot``: source, tip, base link, sensor link; joint names and convention checked."""
    out: dict[str, Any] = {"source": None, "tip": None, "base_link": None, "sensor_link": None}
    robot = f.get(payload, "robot", "robot", required=False)
    if robot is None:
        return out
    if not isinstance(robot, dict):
        raise f.fail("robot", f"expected an object, got {kind_of(robot)}")
    out["source"] = f.string(f.get(robot, "source", "robot.source"), "robot.source")
    for key, name in (("tip", "tip"), ("base_link", "base_link")):
        if name in robot:
            out[key] = f.string(robot[name], f"robot.{name}")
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
                "robot.convention", f"{conv!r} disagrees with model.convention {model.convention!r}"
            )
    sensor = robot.get("sensor")
    if sensor is not None:
        out["sensor_link"] = f.string(
            f.get(sensor, "link", "robot.sensor.link"), "robot.sensor.link"
        )
    return out


def _unit_fields(f: Fields, payload: dict[str, Any]) -> dict[str, Any]:
    """``units``: SI inside; the input files' length and angle units."""
    out: dict[str, Any] = {"length_unit": None, "angle_unit": None}
    units = f.get(payload, "units", "units", required=False)
    if units is None:
        return out
    if not isinstance(units, dict):
        raise f.fail("units", f"expected an object, got {kind_of(units)}")
    f.string(f.get(units, "length", "units.length"), "units.length", ("m",))
    f.string(f.get(units, "angle", "units.angle"), "units.angle", ("rad",))
    if "input_length_unit" in units:
        out["length_unit"] = f.string(
            units["input_length_unit"], "units.input_length_unit", tuple(LENGTH_UNITS)
        )
    if "input_angle_unit" in units:
        out["angle_unit"] = f.string(
            units["input_angle_unit"], "units.input_angle_unit", tuple(ANGLE_UNITS)
        )
    return out


def _check_tree(f: Fields, payload: dict[str, Any], chains: Mapping[str, DHModel]) -> None:
    """The chains of a tree and the robot they belong to must tell the same story.

    ``robot.sensor`` (a sensor on the robot) needs ``chains.sensor`` with the same joints;
    ``robot.branches`` needs a chain per branch with its joints; and a chain the robot does
    not name is refused.
    """
    robot = payload.get("robot") if isinstance(payload.get("robot"), dict) else None
    if robot is None:
        return
    named = _named_chains(f, robot)
    for name, info in named.items():
        _check_chain(f, name, info, chains)
    extra = sorted(set(chains) - set(named))
    if extra:
        raise f.fail(
            f"chains.{extra[0]}",
            "a chain the robot record names neither as its sensor nor as a branch",
        )


def _named_chains(f: Fields, robot: dict[str, Any]) -> dict[str, Any]:
    """The chains the robot record names: its sensor's and its branches', with their records."""
    named: dict[str, Any] = {}
    if robot.get("sensor") is not None:
        named[SENSOR_CHAIN] = robot["sensor"]
    branches = robot.get("branches")
    if branches is not None:
        if not isinstance(branches, dict):
            raise f.fail("robot.branches", f"expected an object, got {kind_of(branches)}")
        named.update(branches)
    return named


def _check_chain(f: Fields, name: str, info: Any, chains: Mapping[str, DHModel]) -> None:
    """The chain ``name`` the robot record names is recorded, with the record's joints."""
    key = "robot.sensor" if name == SENSOR_CHAIN else f"robot.branches.{name}"
    if name not in chains:
        raise f.fail(
            f"chains.{name}", f"missing: {key} is calibrated, so its chain must be recorded"
        )
    if not isinstance(info, dict):
        raise f.fail(key, f"expected an object, got {kind_of(info)}")
    joints = f.strings(f.get(info, "joint_names", f"{key}.joint_names"), f"{key}.joint_names")
    if tuple(joints) != chains[name].joint_names:
        raise f.fail(
            f"chains.{name}.joint_names",
            f"{list(chains[name].joint_names)} disagree with {key}.joint_names {joints}",
        )


def _measurement_fields(
    f: Fields, payload: dict[str, Any], chains: Mapping[str, DHModel], n_markers: int
) -> tuple[MeasurementModel, ...]:
    """``measurements``: each model rebuilt by its registered type.

    Each is checked against the chains and the markers of the file.
    """
    raw = payload.get("measurements")
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise f.fail("measurements", f"expected a list, got {kind_of(raw)}")
    out: list[MeasurementModel] = []
    for i, entry in enumerate(raw):
        key = f"measurements[{i}]"
        model = _saved_measurement(f, entry, key)
        _check_measurement(f, model, key, chains, n_markers)
        out.append(model)
    return tuple(out)


def _saved_measurement(f: Fields, entry: Any, key: str) -> MeasurementModel:
    """One ``measurements`` entry, rebuilt by the registered type of its ``kind``."""
    kind = f.string(f.get(entry, "kind", f"{key}.kind"), f"{key}.kind")
    cls = MEASUREMENT_TYPES.get(kind)
    if cls is None:
        raise f.fail(
            f"{key}.kind",
            f"unknown measurement kind {kind!r}; registered: {', '.join(MEASUREMENT_TYPES)} "
            "(a type defined outside the package must be registered before reading)",
        )
    try:
        return cls.from_json(entry, f"{f.path}: {key}")
    except (KalibrotError, TypeError, ValueError) as err:
        raise f.fail(key, str(err)) from None


def _check_measurement(
    f: Fields, model: MeasurementModel, key: str, chains: Mapping[str, DHModel], n_markers: int
) -> None:
    """A model measures through chains the file holds, and markers it records."""
    for chain in (*getattr(model, "tip_chains", ()), *getattr(model, "sensor_chains", ())):
        if chain and chain not in chains:
            raise f.fail(key, f"measures through the chain {chain!r}, which chains does not hold")
    columns = getattr(model, "columns", ())
    if columns and max(columns) >= n_markers:
        raise f.fail(key, f"measures marker {max(columns) + 1}, but markers holds {n_markers}")


def _point_fields(f: Fields, payload: dict[str, Any], name: str = "points") -> dict[str, Any]:
    """``points`` (``name``: its full key): label -> position (3,) [m]."""
    raw = f.get(payload, "points", name, required=False)
    if raw is not None and not isinstance(raw, dict):
        raise f.fail(name, f"expected an object, got {kind_of(raw)}")
    out: dict[str, Any] = {}
    for label, value in (raw or {}).items():
        key = f"{name}.{label}.xyz"
        out[label] = np.array(f.numbers(f.get(value, "xyz", key), key, 3, MAX_LENGTH, "m"))
    return out


def _plane_fields(
    f: Fields, payload: dict[str, Any], name: str = "planes"
) -> dict[str, tuple[Any, float]]:
    """``planes`` (``name``: its full key): label -> (unit normal (3,), offset [m])."""
    raw = f.get(payload, "planes", name, required=False)
    if raw is not None and not isinstance(raw, dict):
        raise f.fail(name, f"expected an object, got {kind_of(raw)}")
    out: dict[str, tuple[Any, float]] = {}
    for label, value in (raw or {}).items():
        key = f"{name}.{label}"
        normal = np.array(
            f.numbers(f.get(value, "normal", f"{key}.normal"), f"{key}.normal", 3, 2.0, "")
        )
        if abs(float(np.linalg.norm(normal)) - 1.0) > UNIT_TOL:
            raise f.fail(f"{key}.normal", f"not a unit normal (norm {np.linalg.norm(normal):.6g})")
        offset = f.number(f.get(value, "offset", f"{key}.offset"), f"{key}.offset", MAX_LENGTH, "m")
        out[label] = (normal, offset)
    return out


# --------------------------------------------------------------------------- the writer
def _pose(T: Any) -> dict[str, list[float]]:
    xyz, quat = xyz_quat_from_pose(np.asarray(T, dtype=float))
    return {"xyz": [float(v) for v in xyz], "quat_xyzw": [float(v) for v in quat]}


def result_record(
    result: CalibrationResult,
    *,
    robot: Mapping[str, Any] | None = None,
    chain: Any = None,
    sensor_chain: Any = None,
    length_unit: str = "m",
    angle_unit: str = "rad",
    elapsed: float | None = None,
    data: Any = None,
) -> dict[str, Any]:
    """RESULT.json content: ``result.to_dict()`` with the robot, the units and named frames.

    With the training ``data``, ``nominal`` holds the nominal robot with its set-up fitted
    on them (:func:`~kalibrot_pin.results.fit_nominal`): what ``evaluate`` compares the
    calibrated model with.

    With several sensors (``--sensor-per-file``), ``measurement_frames`` maps each sensor
    label to its frame and ``measurement_frame`` is the default sensor's.

    ``measurement_frame`` is ``result.measurement_frame`` unchanged: the pose of the DH
    model's world frame in the measurement frame, which for a URDF chain is the URDF ROOT
    link (so that ``p = measurement_frame * FK_root_tip(q) * markers[k]`` with the calibrated
    URDF in Pinocchio, joints off the chain at zero); ``measurement_frame_base_link`` is the
    pose of the chain's base link in the measurement frame.

    Args:
        result: The calibration.
        robot: The robot calibrated (``robot``: source, tip, base link, joints, convention;
            ``sensor``: link and joints; ``branches``: per tip its joints), or None.
        chain: The main URDF chain (:class:`~kalibrot_pin.urdf.URDFChain`), or None.
        sensor_chain: The URDF chain to a sensor on the robot, or None.
        length_unit: The length unit of the input files.
        angle_unit: Their angle unit.
        elapsed: The run's wall time [s], or None.
        data: The training data (:class:`~kalibrot_pin.data.MeasurementSet`: the rows the
            calibration was fitted on), or None (no ``nominal`` entry).
    """
    payload = result.to_dict()
    payload["format"] = RESULT_FORMAT
    if robot is not None:
        payload["robot"] = dict(robot)
    payload["units"] = {
        "length": "m", "angle": "rad", "input_length_unit": length_unit,
        "input_angle_unit": angle_unit,
    }  # fmt: skip
    if elapsed is not None:
        payload["wall_time"] = elapsed
    T_sensor_root = np.asarray(result.measurement_frame, dtype=float)
    frames = sensor_frames(result.problem, result.state)
    default = result.problem.sensor
    if frames and default is not None:  # several sensors: each one's frame, by label
        payload["measurement_frames"] = {s: _pose(T) for s, T in frames.items()}
        T_sensor_root = frames[default.sensor]  # the default sensor's, also when all labelled
        payload["measurement_frame"] = _pose(T_sensor_root)
    payload["measurement_frame_meaning"] = _frame_meaning(
        payload, T_sensor_root, chain, sensor_chain
    )
    if frames and default is not None:
        payload["measurement_frame_meaning"] += (
            f"; it is the frame of sensor {default.sensor!r}, and measurement_frames holds "
            "every sensor's frame (the same meaning), by sensor label"
        )
    payload["markers_meaning"] = "pose of each marker in the tip frame, in the CSV marker order"
    payload.update(_compliance_record(result))
    if data is not None:
        payload["nominal"] = fit_nominal(result, data).record()
    return payload


def _compliance_record(result: CalibrationResult) -> dict[str, Any]:
    """``compliance`` (the joints' compliances, the inertial model) and ``payload``, if used.

    The compliances are also parameters (``compliance_<joint>``, with their std); the
    inertial model's record rebuilds the torques for ``evaluate`` and ``view``.
    """
    from kalibrot_pin.problem import COMPLIANCE_BLOCK

    problem = result.problem
    if COMPLIANCE_BLOCK not in problem.layout:
        return {}
    gravity = problem.options.gravity
    values = np.asarray(result.state.values[COMPLIANCE_BLOCK], dtype=float)
    out: dict[str, Any] = {
        "compliance": {
            "joints": {j: float(c) for j, c in zip(problem.model.joint_names, values, strict=True)},
            "unit": "rad/(N m) (m/N for a prismatic joint)",
            "meaning": "the joint value the geometry sees is q + c * tau(q), tau the gravity "
            "torque of the inertial model at the nominal geometry (a motor's holding torque: "
            "a joint that sags has c < 0, stiffness -1/c)",
            "inertias": gravity.record(),
        }
    }
    payload = out["compliance"]["inertias"]["payload"]
    if payload is not None:
        out["payload"] = {"mass": payload["mass"], "com": payload["com"]}
    return out


def _frame_meaning(
    payload: dict[str, Any], T_sensor_root: Any, chain: Any, sensor_chain: Any
) -> str:
    """What ``measurement_frame`` means (and the root and base link fields it needs)."""
    if sensor_chain is not None:
        payload["root_link"] = chain.root_link
        payload["sensor_link"] = sensor_chain.tip_link
        return (
            f"pose of the sensor link {sensor_chain.tip_link!r} in the measurement frame "
            "(identity: the measurements are in its frame and the mount is in the calibrated "
            "URDF): p = measurement_frame * inv(FK_root_sensor(q)) * FK_root_tip(q) * markers[k]"
        )
    if chain is not None:
        payload["root_link"] = chain.root_link
        payload["measurement_frame_base_link"] = _pose(T_sensor_root @ chain.base_link_pose)
        return (
            f"pose of the URDF root link {chain.root_link!r} in the measurement frame: "
            "p = measurement_frame * FK_root_tip(q) * markers[k] (joints off the chain at 0); "
            "measurement_frame_base_link is the pose of the chain's base link "
            f"{chain.base_link!r}"
        )
    return (
        "pose of the DH model's world frame in the measurement frame: "
        "p = measurement_frame * FK_tool(q) * markers[k]"
    )


def write_result(path: str | Path, record: Mapping[str, Any], *, transaction: Any = None) -> None:
    """Write a :func:`result_record` as JSON (strict: no NaN), atomically.

    With ``transaction`` (an :class:`~kalibrot_pin.files.OutputTransaction`), the file is
    one of its outputs (written at its commit, with the others or not at all).
    """
    text = json.dumps(dict(record), indent=1, allow_nan=False) + "\n"
    if transaction is not None:
        transaction.write_text(Path(path), text)
        return
    from kalibrot_pin.files import write_text_atomic

    write_text_atomic(Path(path), text)


__all__ = [
    "MAX_ANGLE",
    "MAX_COVARIANCE",
    "MAX_LENGTH",
    "QUAT_TOL",
    "ROT_TOL",
    "SYMMETRY_TOL",
    "Fields",
    "SavedResult",
    "kind_of",
    "read_result",
    "result_record",
    "write_result",
]

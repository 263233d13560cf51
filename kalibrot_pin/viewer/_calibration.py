"""The scene of a calibration result on data: everything in the robot's frame.

:func:`calibration_scene` draws, in the URDF root frame (the DH world frame, where the
robots stand):

- sensor rows: the measured points brought into the root frame,
  ``inv(measurement_frame) · p_sensor``, the points the calibrated model predicts,
  ``FK_root_tip(q) · markers[k]``, and a red segment from each measured point to its
  prediction;
- fixed-point rows (a ``point`` label): the predicted ball centres ``FK · markers[0]``, the
  estimated fixed points (``points``), and a segment from each centre to its point;
- plane rows (a ``plane`` label): the predicted contacts, the estimated planes as square
  patches around the contacts, and a segment from each contact to the plane.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import DatasetError, KalibrotWarning, ModelError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import SENSOR_CHAIN, DHModel, forward_kinematics
from kalibrot_pin.viewer._scene import CalibrationScene
from kalibrot_pin.viewer._show import _build_scene, _check_frame, _Overlay, drawn_rows
from kalibrot_pin.viewer._style import CALIBRATED_COLOR, NOMINAL_COLOR

FloatArray = NDArray[np.float64]

_DISPLAY = {
    "nominal_color": NOMINAL_COLOR,
    "calibrated_color": CALIBRATED_COLOR,
    "max_frames": 60,
    "fps": 2.0,
    "play": False,
    "frame_triads": True,
    "background": (1.0, 1.0, 1.0),
    "camera": None,
    "center_view": True,
    "grid": False,
    "title": "kalibrot-pin calibration",
    "max_points": None,
    "max_triangles": None,
    "dots": False,
    "error_scale": 1.0,
    "compact": False,
}
"""The display options of :func:`show_calibration`, with their defaults."""


DEFLECTED_LABELS = {
    "calibrated": "calibrated, at q + c·τ(q): its joints deflected by their compliance "
    "(the nominal robot at the measured q)",
    "predicted": "predicted points (at q + c·τ(q))",
}
"""The legend's words of a calibration with joint compliance."""
DEFLECTED_NOTE = (
    "The calibrated robot is drawn at q + c·τ(q), the joint values its geometry sees (joint "
    "compliance: the measured q deflected by the gravity torques τ); the nominal robot at q."
)
"""The legend's sentence of a calibration with joint compliance."""


def _rigid(T: ArrayLike, name: str) -> FloatArray:
    return _check_frame(T, name)


@dataclass(frozen=True, eq=False)
class CalibratedSetup:
    """What a scene needs of a calibration besides the robots (immutable).

    Attributes:
        model: The calibrated DH model; its world frame is the URDF root (the robots'
            world frame in the scene).
        measurement_frame: ``T_sensor_root`` (4, 4): the pose of the URDF root in the
            sensor's frame, as in ``RESULT.json`` (identity: points given in the root frame).
        markers: Marker poses ``T_tip_marker`` (4, 4) each, in the data's marker order.
        points: Estimated fixed points by label, (3,) each [m], in the root frame.
        planes: Estimated planes by label, ``(normal (3,), offset [m])``: the plane
            ``normal · p = offset`` in the root frame.
        sensor_model: For a sensor on the robot (a head camera), the calibrated chain from
            the root to the sensor's frame: the measurements are in that moving frame
            (``measurement_frame`` is then the identity). None: a sensor in the world.
        branches: For several tips on one trunk (``model``), the calibrated chains from the
            trunk's tool to each tip, in the data's marker order (marker k on branch k).
        compliance: The joint compliances (n,) of ``model``'s joints [rad/(N·m), m/N], or
            None (a rigid robot): the calibrated geometry sees the joint values
            ``q + c * tau(q)`` (:mod:`kalibrot_pin.problem.compliance`), and the scene draws
            the calibrated robot and its predictions there.
        gravity: The torques ``tau`` of the compliances: an object with ``joint_names`` and
            ``torques(q) -> (M, n)`` [N·m, N] (a :class:`~kalibrot_pin.urdf.GravityModel`,
            e.g. ``SavedResult.gravity()``); needed with ``compliance``.
    """

    model: DHModel
    measurement_frame: FloatArray = field(default_factory=lambda: np.eye(4))
    markers: tuple[FloatArray, ...] = field(default_factory=lambda: (np.eye(4),))
    points: Mapping[str, FloatArray] = field(default_factory=dict)
    planes: Mapping[str, tuple[FloatArray, float]] = field(default_factory=dict)
    sensor_model: DHModel | None = None
    branches: Mapping[str, DHModel] = field(default_factory=dict)
    compliance: FloatArray | None = None
    gravity: Any = None

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The joints of every chain: the model's, the sensor chain's, the branches'."""
        out = tuple(self.model.joint_names)
        if self.sensor_model is not None:
            out += tuple(self.sensor_model.joint_names)
        for m in self.branches.values():
            out += tuple(m.joint_names)
        return out

    def __post_init__(self) -> None:
        _check_models(self.model, self.sensor_model, self.branches)
        frame = _rigid(self.measurement_frame, "measurement_frame")
        markers = tuple(_rigid(m, f"markers[{k}]") for k, m in enumerate(self.markers))
        if not markers:
            raise ModelError("`markers` must hold at least one marker pose")
        points = {str(label): _checked_point(label, p) for label, p in self.points.items()}
        planes = {str(label): _checked_plane(label, pl) for label, pl in self.planes.items()}
        object.__setattr__(self, "measurement_frame", frame)
        object.__setattr__(self, "markers", markers)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "planes", planes)
        object.__setattr__(self, "compliance", _checked_compliance(self))

    @property
    def deflects(self) -> bool:
        """Whether a joint has a non-zero compliance (the calibrated joints are deflected)."""
        return self.compliance is not None and bool(np.any(self.compliance))

    def joint_values(self, q: ArrayLike) -> FloatArray:
        """The joint values (M, n) the calibrated geometry sees at measured ``q`` (M, n).

        ``q + c * tau(q)``, ``tau`` the torques of :attr:`gravity` at ``q`` (columns of
        ``model``'s joints); ``q`` itself without compliance. The same deflection as the
        calibration's predictions (:func:`kalibrot_pin.problem.compliance.deflected`).
        """
        qa = np.atleast_2d(np.asarray(q, dtype=float))
        if not self.deflects:
            return qa
        assert self.compliance is not None
        names = list(self.gravity.joint_names)
        order = [names.index(j) for j in self.model.joint_names]
        qg = np.zeros((qa.shape[0], len(names)))
        qg[:, order] = qa
        tau = np.asarray(self.gravity.torques(qg), dtype=float)[:, order]
        return qa + tau * self.compliance[None, :]

    @classmethod
    def from_result(cls, result: Any) -> CalibratedSetup:
        """The set-up of a :class:`~kalibrot_pin.results.CalibrationResult`.

        Its ``model``, ``measurement_frame`` and ``markers``, and the fixed points and planes
        of its ``to_dict()`` (the ``points`` and ``planes`` of ``RESULT.json``).
        """
        for attr in ("model", "measurement_frame", "markers"):
            if not hasattr(result, attr):
                raise ModelError(
                    "`result` must be a CalibrationResult or a CalibratedSetup, got "
                    f"{type(result).__name__} (no `{attr}`)"
                )
        payload = result.to_dict() if hasattr(result, "to_dict") else {}
        points = {k: v["xyz"] for k, v in (payload.get("points") or {}).items()}
        planes = {k: (v["normal"], v["offset"]) for k, v in (payload.get("planes") or {}).items()}
        chains = _result_chains(result)
        compliance, gravity = _result_compliance(result)
        return cls(
            model=result.model,
            measurement_frame=np.asarray(result.measurement_frame, dtype=float),
            markers=tuple(np.asarray(m, dtype=float) for m in result.markers),
            points=points,
            planes=planes,
            sensor_model=chains.pop(SENSOR_CHAIN, None),
            branches=chains,
            compliance=compliance,
            gravity=gravity,
        )


def _result_compliance(result: Any) -> tuple[FloatArray | None, Any]:
    """The compliances (n,) of a result with joint compliance and its torques' model."""
    from kalibrot_pin.problem import COMPLIANCE_BLOCK

    problem: Any = getattr(result, "problem", None)
    layout = getattr(problem, "layout", None)
    if problem is None or layout is None or COMPLIANCE_BLOCK not in layout:
        return None, None
    c = np.asarray(result.state.values[COMPLIANCE_BLOCK], dtype=float)
    return c, problem.options.gravity


def _checked_compliance(setup: CalibratedSetup) -> FloatArray | None:
    """The compliances (n,) of ``setup.model``'s joints, checked (None: a rigid robot).

    Raises:
        ModelError: Not one finite value per joint; no torques' model (``gravity``) for
            them, or one without the model's joints; joint compliance with several chains.
    """
    if setup.compliance is None:
        return None
    c = np.asarray(setup.compliance, dtype=float).reshape(-1)
    n = setup.model.n_joints
    if c.shape != (n,) or not np.all(np.isfinite(c)):
        raise ModelError(f"`compliance` must be {n} finite values, one per joint of `model`")
    names = set(getattr(setup.gravity, "joint_names", ()) or ())
    if not hasattr(setup.gravity, "torques") or not names >= set(setup.model.joint_names):
        raise ModelError(
            "`compliance` needs `gravity`: a model of the torques with the joints "
            f"{list(setup.model.joint_names)} (a GravityModel)"
        )
    if setup.sensor_model is not None or setup.branches:
        raise ModelError("`compliance` is modelled on one chain: no sensor_model or branches")
    return c


def _check_models(model: Any, sensor_model: Any, branches: Mapping[str, Any]) -> None:
    """Refuse a chain that is not a :class:`~kalibrot_pin.model.DHModel`."""
    if not isinstance(model, DHModel):
        raise ModelError(f"`model` must be a DHModel, got {type(model).__name__}")
    for name, m in [("sensor_model", sensor_model), *branches.items()]:
        if m is not None and not isinstance(m, DHModel):
            raise ModelError(f"`{name}` must be a DHModel, got {type(m).__name__}")


def _checked_point(label: str, p: ArrayLike) -> FloatArray:
    """A fixed point (3,) [m], checked."""
    arr = np.asarray(p, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ModelError(f"`points[{label!r}]` must be a finite (3,) position [m]")
    return arr


def _checked_plane(label: str, pl: Any) -> tuple[FloatArray, float]:
    """A plane ``(normal, offset)``, checked and scaled to a unit normal."""
    try:
        normal, offset = pl
        n = np.asarray(normal, dtype=float).reshape(-1)
        d = float(offset)
    except (TypeError, ValueError) as err:
        raise ModelError(f"`planes[{label!r}]` must be (normal (3,), offset): {err}") from err
    norm = float(np.linalg.norm(n)) if n.shape == (3,) else 0.0
    if not (norm > 0 and np.isfinite(norm) and np.isfinite(d)):
        raise ModelError(f"`planes[{label!r}]`: the normal must be a finite non-zero (3,)")
    return n / norm, d / norm


def _result_chains(result: Any) -> dict[str, DHModel]:
    """The calibrated chains of a tree result besides its main one, by chain name."""
    problem = getattr(result, "problem", None)
    if problem is None or not hasattr(problem, "chain_models"):
        return {}
    return {c: result.state.chain_model(c) for c in problem.chain_models}


def _labels(data: Any, column: str) -> NDArray[np.str_]:
    lab = data.label(column)
    return np.full(data.n_samples, "", dtype=object) if lab is None else lab.astype(object)


def _columns(data: Any, model: DHModel) -> FloatArray:
    names = list(data.joint_names)
    return np.asarray(data.q)[:, [names.index(n) for n in model.joint_names]]


def _predicted(setup: CalibratedSetup, data: Any) -> FloatArray:
    """The markers the calibrated model predicts, (M, K, 3) in the root frame.

    At the joint values its geometry sees (:meth:`CalibratedSetup.joint_values`).
    """
    q = setup.joint_values(_columns(data, setup.model))
    fk = forward_kinematics(setup.model, q).transforms()  # T_root_tip
    mk = np.stack(setup.markers)[:, :, 3]  # (K, 4) marker origins in the tip frame
    if not setup.branches:
        return np.einsum("mij,kj->mki", fk, mk)[:, :, :3]
    # marker k on branch k, which hangs from the trunk's tool
    return np.stack(
        [
            (fk @ forward_kinematics(m, _columns(data, m)).transforms() @ mk[k])[:, :3]
            for k, m in enumerate(setup.branches.values())
        ],
        axis=1,
    )


def _sensor_frames(
    setup: CalibratedSetup, data: Any, T_root_sensor: FloatArray
) -> FloatArray | None:
    """``T_root_sensor(q)`` (M, 4, 4) of a sensor on the robot; None for one in the world."""
    if setup.sensor_model is None:
        return None
    chain = setup.sensor_model
    return forward_kinematics(chain, _columns(data, chain)).transforms() @ T_root_sensor


def _sensor_rows(
    setup: CalibratedSetup, data: Any, contact: NDArray[np.bool_]
) -> NDArray[np.bool_]:
    """The rows of the default sensor's points (other sensors' rows: a warning, not drawn).

    Raises:
        DatasetError: The data have another number of markers than the result.
    """
    sensor = _labels(data, "sensor")
    rows = data.sensor_rows & ~contact & (data.n_markers > 0)
    other = rows & (sensor != "")
    if np.any(other):
        names = sorted(set(sensor[other]))
        warnings.warn(
            f"{data.source or 'data'}: rows of sensor(s) {', '.join(names)} are not drawn "
            "(the result holds the frame of the default sensor only)",
            KalibrotWarning,
            stacklevel=4,
        )
        rows &= ~other
    K = data.n_markers
    if np.any(rows) and K != len(setup.markers):
        raise DatasetError(
            f"{data.source or 'data'} has {K} markers but the result has {len(setup.markers)}"
        )
    return rows


@dataclass
class _Parts:
    """The overlay's measured and predicted points (N, 3) and segments (S, 2, 3), by part."""

    measured: list[FloatArray] = field(default_factory=list)
    predicted: list[FloatArray] = field(default_factory=list)
    segments: list[FloatArray] = field(default_factory=list)

    def fill(self, out: _Overlay) -> None:
        """Put the parts, joined, into ``out`` (what has none stays None)."""
        if self.measured:
            out.measured = np.concatenate(self.measured)
        if self.predicted:
            out.predicted = np.concatenate(self.predicted)
        if self.segments:
            out.segments = np.concatenate(self.segments)


def _add_sensor(
    out: _Overlay,
    parts: _Parts,
    points: FloatArray,
    predicted: FloatArray,
    T_root_sensor: FloatArray,
    moving: FloatArray | None,
) -> FloatArray:
    """The sensor rows' points in the root frame, their predictions and error segments.

    ``points`` (Mr, K, 3) are the measurements in the sensor's frame, ``moving`` the sensor's
    frames of those rows (a sensor on the robot) or None (``T_root_sensor``, drawn as the
    overlay's frame). Returns the measured points (Mr, K, 3) in the root frame.
    """
    if moving is None:
        meas = points.reshape(-1, 3) @ T_root_sensor[:3, :3].T + T_root_sensor[:3, 3]
        out.frame = T_root_sensor
    else:  # the sensor moves with the robot: its frame at each configuration
        meas = np.einsum("mij,mkj->mki", moving[:, :3, :3], points) + moving[:, None, :3, 3]
        meas = meas.reshape(-1, 3)
    pred = predicted.reshape(-1, 3)
    parts.measured.append(meas)
    parts.predicted.append(pred)
    parts.segments.append(np.stack([meas, pred], axis=1))
    return meas.reshape(points.shape)


def _add_fixed_points(
    out: _Overlay, parts: _Parts, setup: CalibratedSetup, labels: NDArray[Any], centres: FloatArray
) -> None:
    """The predicted ball centres (N, 3), a segment from each to its point, the points.

    ``labels`` (N,) name each row's fixed point; a label the set-up does not know has no
    segment.
    """
    parts.predicted.append(centres)
    known = np.array([lab in setup.points for lab in labels])
    if np.any(known):
        targets = np.array([setup.points[lab] for lab in labels[known]])
        parts.segments.append(np.stack([centres[known], targets], axis=1))
    out.fixed_points = np.array([setup.points[k] for k in sorted(setup.points)]).reshape(-1, 3)


def _add_planes(
    out: _Overlay, parts: _Parts, setup: CalibratedSetup, labels: NDArray[Any], contacts: FloatArray
) -> None:
    """The predicted contacts (N, 3), a segment from each to its plane, the planes.

    Each plane the set-up knows (``labels`` (N,) name each row's) is a square patch around
    the feet of its contacts.
    """
    parts.predicted.append(contacts)
    for lab in sorted(set(labels)):
        if lab not in setup.planes:
            continue
        n, d = setup.planes[lab]
        c = contacts[labels == lab]
        feet = c - np.outer(c @ n - d, n)
        parts.segments.append(np.stack([c, feet], axis=1))
        centre = feet.mean(axis=0)
        half = max(1.15 * float(np.max(np.abs(feet - centre))), 0.05)
        out.planes.append((centre, n, half))


def _predicted_words(ball: bool, touch: bool) -> str:
    """The legend of the predictions without sensor rows: ball centres, contacts or points."""
    if ball and touch:
        return "predicted points"
    return "predicted ball centres" if ball else "predicted contacts"


def _overlay(setup: CalibratedSetup, data: Any) -> _Overlay:
    """Measured / predicted points, segments, fixed points and planes, in the root frame."""
    predicted = _predicted(setup, data)
    T_root_sensor = se3.inverse(setup.measurement_frame)
    moving = _sensor_frames(setup, data, T_root_sensor)
    fixed, plane = _labels(data, "point"), _labels(data, "plane")
    ball, touch = fixed != "", plane != ""
    rows = _sensor_rows(setup, data, ball | touch)
    out, parts = _Overlay(), _Parts()
    current = predicted[:, 0].copy()
    if np.any(rows):
        K = data.n_markers
        meas = _add_sensor(
            out, parts, data.points[rows], predicted[rows, :K], T_root_sensor,
            None if moving is None else moving[rows],
        )  # fmt: skip
        if moving is not None:
            out.frames = moving
        current[rows] = meas[:, 0]
    if np.any(ball):
        _add_fixed_points(out, parts, setup, fixed[ball], predicted[ball, 0])
    if np.any(touch):
        _add_planes(out, parts, setup, plane[touch], predicted[touch, 0])
    parts.fill(out)
    if not np.any(rows):
        words = _predicted_words(bool(np.any(ball)), bool(np.any(touch)))
        out.labels["predicted"] = words
        out.labels["current"] = f"large sphere: the {words[:-1]} of the configuration shown"
    out.current = current if (np.any(rows) or np.any(ball | touch)) else None
    return out


def _in_order(data: Any, names: tuple[str, ...]) -> Any:
    """``data`` with its joint columns in the set-up's order.

    Raises:
        DatasetError: Data of other joints.
    """
    if tuple(data.joint_names) == names:
        return data
    if sorted(data.joint_names) != sorted(names):
        raise DatasetError(
            f"{data.source or 'data'}: joints {list(data.joint_names)} are not the "
            f"result's {list(names)}"
        )
    return data.reorder_joints(names)


def calibration_scene(
    nominal: Any,
    calibrated: Any | None,
    result: Any,
    data: Any | None = None,
    **options: Any,
) -> CalibrationScene:
    """The scene of a calibration result on data, in the robot's (URDF root) frame.

    The robots step through the configurations of ``data``; the measured points are brought
    into the robot's frame with the result's measurement frame, next to the calibrated
    model's predictions and the error segments between them; fixed points and planes are
    drawn with the predicted ball centres and contacts (see the module's docstring).

    Args:
        nominal: The nominal robot (a :class:`SceneRobot` from :func:`urdf_scene_robots`
            draws the URDF's meshes, a :class:`~kalibrot_pin.model.DHModel` cylinders; any
            robot :func:`show_calibration` takes).
        calibrated: The calibrated robot (same kinds), or None for ``result``'s DH model.
        result: A :class:`~kalibrot_pin.results.CalibrationResult` or a
            :class:`CalibratedSetup` (e.g. from a ``RESULT.json``).
        data: A :class:`~kalibrot_pin.data.MeasurementSet` whose joints are the model's
            (None: the robots at zero, no points).
        **options: The display options of :func:`show_calibration` (``max_frames``,
            ``fps``, ``play``, ``camera``, ``title``, colours, ...).

    Returns:
        A :class:`CalibrationScene`.

    Raises:
        ModelError: A bad robot, result or option.
        DatasetError: Data whose joints or markers are not the result's.
    """
    unknown = sorted(set(options) - set(_DISPLAY))
    if unknown:
        raise ModelError(
            f"unknown option(s) {', '.join(unknown)}; expected some of {', '.join(_DISPLAY)}"
        )
    setup = result if isinstance(result, CalibratedSetup) else CalibratedSetup.from_result(result)
    if calibrated is None:
        calibrated = setup.model
    display = {**_DISPLAY, **options}
    max_points = display.pop("max_points")
    if data is None:
        return _build_scene(nominal, calibrated, None, _Overlay(), joint_names=None, **display)
    names = setup.joint_names
    data = _in_order(data, names)
    rows = drawn_rows(data.n_samples, max_points)
    drawn = None if rows is None else (len(rows), data.n_samples)
    if rows is not None:  # a subsample of the configurations, said in the legend
        data = data.subset(rows)
    overlay = _overlay(setup, data)
    q_calibrated = None
    if setup.deflects:  # the calibrated robot where its geometry sees the joints
        q_calibrated = setup.joint_values(data.q)
        overlay.labels.update(DEFLECTED_LABELS)
        overlay.notes.append(DEFLECTED_NOTE)
    return _build_scene(
        nominal, calibrated, data.q, overlay, joint_names=names, q_calibrated=q_calibrated,
        drawn=drawn, **display,
    )  # fmt: skip

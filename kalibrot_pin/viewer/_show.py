"""The public entries: :func:`show_calibration` builds the scene; static page or live server."""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import DatasetError, ModelError
from kalibrot_pin.files import OutputTransaction, joined
from kalibrot_pin.geometry import se3
from kalibrot_pin.viewer._geometry import _robot_drawing
from kalibrot_pin.viewer._meshes import dots_object, planes_mesh, spheres_mesh
from kalibrot_pin.viewer._scene import CalibrationScene, LiveViewer, _Command, _pack
from kalibrot_pin.viewer._style import (
    CALIBRATED_COLOR,
    ERROR_COLOR,
    FIXED_POINT_COLOR,
    MAX_SPHERES,
    MEASURED_COLOR,
    NOMINAL_COLOR,
    PLANE_COLOR,
    PREDICTED_COLOR,
    RGBA,
    ROOT,
    _check_rgba,
    _import_meshcat,
    _material,
)

FloatArray = NDArray[np.float64]
logger = logging.getLogger("kalibrot_pin.viewer")
VISIBLE_SEGMENT = 1.5
"""``error_scale="auto"``: the median error segment is drawn at least this many times the
points' size unit (2 % of the scene's extent, a point's diameter), so that it shows."""  # one logger for the package, as before


def _as_points(value: Any, name: str) -> FloatArray | None:
    if value is None:
        return None
    pts = getattr(value, "points", value)
    try:
        arr = np.array(pts, dtype=float)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"`{name}` must be a numeric (M, K, 3) or (M, 3) array: {err}") from err
    if arr.ndim == 2 and arr.shape[1] == 3:
        arr = arr[:, None, :]
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise DatasetError(f"`{name}` must have shape (M, K, 3) or (M, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        r = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise DatasetError(f"`{name}` sample {r}: point is not finite")
    return arr


def _check_frame(T: ArrayLike | None, name: str) -> FloatArray:
    if T is None:
        return np.eye(4)
    arr = np.array(T, dtype=float)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise ModelError(f"`{name}` must be a finite (4, 4) transform, got shape {arr.shape}")
    R = arr[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or not np.allclose(arr[3], [0, 0, 0, 1]):
        raise ModelError(f"`{name}` is not a rigid transform")
    return arr


def _pose_keys(T: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Position (M, 3), quaternion (M, 4) xyzw and scale (M, 3) of (M, 4, 4) transforms."""
    scale = np.linalg.norm(T[:, :3, :3], axis=1)
    R = T[:, :3, :3] / np.where(scale > 0, scale, 1.0)[:, None, :]
    return T[:, :3, 3], se3.quat_from_matrix(R), scale


def show_calibration(
    nominal: Any,
    calibrated: Any | None = None,
    *,
    q: ArrayLike | None = None,
    measured: Any | None = None,
    predicted: ArrayLike | None = None,
    measurement_frame: ArrayLike | None = None,
    nominal_color: Sequence[float] = NOMINAL_COLOR,
    calibrated_color: Sequence[float] = CALIBRATED_COLOR,
    max_frames: int = 60,
    fps: float = 2.0,
    play: bool = False,
    frame_triads: bool = True,
    background: Sequence[float] | None = (1.0, 1.0, 1.0),
    camera: ArrayLike | None = None,
    center_view: bool = True,
    grid: bool = False,
    title: str = "kalibrot-pin calibration",
    max_points: int | None = None,
    max_triangles: int | None = None,
    dots: bool = False,
    error_scale: float | str = 1.0,
    compact: bool = False,
) -> CalibrationScene:
    """Build the scene of a calibration: two robots, measured and predicted points.

    Points are given in the measurement frame and placed with ``measurement_frame``; for a
    calibration result on data, :func:`calibration_scene` does that from the result.

    Args:
        nominal: The nominal robot: a :class:`DHModel`, a :class:`SceneRobot` (a URDF's
            meshes and the chain's joints, from :func:`urdf_scene_robots`), a
            ``(pinocchio.Model, pinocchio.GeometryModel)`` pair or an object with ``model`` /
            ``visual_model``.
        calibrated: The calibrated robot (same kinds), or None to show only ``nominal``.
        q: Joint values, shape (M, n) or (n,) [rad, m]. A :class:`SceneRobot` puts them on
            its chain's joints (continuous joints as ``(cos, sin)``, the other joints at
            their neutral values); so does a Pinocchio pair when ``measured`` is a
            ``MeasurementSet`` (its ``joint_names``). Otherwise a ``q`` of ``nq`` columns is
            a Pinocchio configuration, and a shorter one holds the model's first joints
            (e.g. Panda's 7 arm joints; the fingers neutral). Default: ``measured.q`` if
            ``measured`` is a :class:`~kalibrot_pin.data.measurements.MeasurementSet`, else
            the zero configuration.
        measured: Measured points in the measurement frame, shape (M, K, 3) or (M, 3) [m],
            or a ``MeasurementSet`` (its ``points``).
        predicted: Points the calibrated model predicts, same shape as ``measured`` [m], in
            the measurement frame; red segments join each measured point to its prediction.
        measurement_frame: ``T_world_measurement`` (4, 4): pose of the measurement frame in
            the robots' world frame, drawn as a triad. Default identity.
        nominal_color: RGBA in [0, 1] of the nominal robot (default grey, alpha 0.45).
        calibrated_color: RGBA of the calibrated robot (default solid orange).
        max_frames: At most this many configurations are animated (evenly sub-sampled).
        fps: Configurations per second of the animation.
        play: Start the animation when the page opens (otherwise scrub it in the controls).
        frame_triads: Draw base and tool triads of DH robots.
        background: RGB of the page background (None: meshcat's default gradient).
        camera: Camera position [m] relative to the view centre (meshcat 0.3 orbits about
            the origin). Default: in front of and above the scene, framing it.
        center_view: Shift the whole scene (robots, points and grid, by one transform on
            ``/meshcat``) so that the middle of its bounding box is at the orbit centre.
        grid: Show meshcat's ground grid (hidden by default: it renders poorly on white).
        title: Title of the page and of its legend.
        max_points: At most this many configurations are drawn (evenly spaced rows; the
            legend says how many of how many), None: all. A page's size grows with them.
        max_triangles: Each robot's meshes simplified to about this many triangles in all
            (vertex clustering), None: as loaded (a URDF's meshes weigh megabytes).
        dots: Points as shaded round sprites (12 bytes each) instead of small spheres
            (about a kilobyte each); more than :data:`MAX_SPHERES` points are always dots.
        error_scale: Factor by which the error segments are drawn longer (from the measured
            point towards the prediction; the legend gives it), or ``"auto"``: the smallest
            of 1, 2, 5, 10, 20, ... that makes the median segment
            :data:`VISIBLE_SEGMENT` times the points' size.
        compact: The animation's keys as float32 arrays (three.js's flat form: a third of
            the size, 1e-7 m at a metre from the origin) instead of meshcat's key lists, and
            no track for a scale that does not change.

    Returns:
        A :class:`CalibrationScene` (``.html()``, ``.write_html(path)``, ``.serve()``).

    Raises:
        ModelError: A robot of an unknown kind, a bad colour or measurement frame.
        DatasetError: Joint values or points of the wrong shape, or not finite.
    """
    Tm = _check_frame(measurement_frame, "measurement_frame")
    from_set = hasattr(measured, "q")  # a MeasurementSet: its joint values and names
    if q is None and measured is not None and from_set:
        q = measured.q
    meas = _as_points(measured, "measured")
    pred = _as_points(predicted, "predicted")
    qa = None if q is None else np.atleast_2d(np.asarray(q, dtype=float))
    _check_samples(meas, pred, qa)
    (qa, meas, pred), drawn = _subsample((qa, meas, pred), max_points)
    overlay = _points_overlay(meas, pred, Tm)
    if measurement_frame is not None or meas is not None:
        overlay.frame = Tm
    return _build_scene(
        nominal,
        calibrated,
        qa,
        overlay,
        joint_names=getattr(measured, "joint_names", None) if from_set else None,
        drawn=drawn,
        max_triangles=max_triangles,
        dots=dots,
        error_scale=error_scale,
        compact=compact,
        nominal_color=nominal_color,
        calibrated_color=calibrated_color,
        max_frames=max_frames,
        fps=fps,
        play=play,
        frame_triads=frame_triads,
        background=background,
        camera=camera,
        center_view=center_view,
        grid=grid,
        title=title,
    )


def drawn_rows(M: int, max_points: int | None) -> NDArray[np.int64] | None:
    """The rows (evenly spaced, first and last included) drawn of ``M``; None: all of them.

    Raises:
        ModelError: ``max_points`` < 1.
    """
    if max_points is None:
        return None
    if max_points < 1:
        raise ModelError(f"`max_points` must be >= 1 or None, got {max_points}")
    if M <= max_points:
        return None
    return np.unique(np.linspace(0, M - 1, max_points).round().astype(np.int64))


def _subsample(
    arrays: tuple[FloatArray | None, ...], max_points: int | None
) -> tuple[tuple[FloatArray | None, ...], tuple[int, int] | None]:
    """The rows :func:`drawn_rows` keeps of each array (None stays None), and (drawn, of)."""
    M = max([a.shape[0] for a in arrays if a is not None], default=1)
    rows = drawn_rows(M, max_points)
    if rows is None:
        return arrays, None
    return tuple(None if a is None else a[rows] for a in arrays), (len(rows), M)


def _check_samples(meas: FloatArray | None, pred: FloatArray | None, qa: FloatArray | None) -> None:
    """Refuse points (M, K, 3) of another count of samples than ``q`` or of each other."""
    M = 1 if qa is None else qa.shape[0]
    for arr, name in ((meas, "measured"), (pred, "predicted")):
        if arr is not None and qa is not None and arr.shape[0] != M:
            raise DatasetError(f"`{name}` has {arr.shape[0]} samples but `q` has {M} rows")
    if meas is not None and pred is not None and meas.shape != pred.shape:
        raise DatasetError(
            f"`predicted` has shape {pred.shape} but `measured` has shape {meas.shape}"
        )


def _points_overlay(meas: FloatArray | None, pred: FloatArray | None, Tm: FloatArray) -> _Overlay:
    """Measured and predicted points (M, K, 3) in the world frame, and the error segments.

    ``Tm`` is ``T_world_measurement``; the marked point of each configuration is its first
    measured point.
    """

    def world(arr: FloatArray) -> FloatArray:
        return arr @ Tm[:3, :3].T + Tm[:3, 3]

    overlay = _Overlay()
    if meas is not None:
        overlay.measured = world(meas.reshape(-1, 3))
        overlay.current = world(meas[:, 0])
    if pred is not None:
        overlay.predicted = world(pred.reshape(-1, 3))
    if overlay.measured is not None and overlay.predicted is not None:
        overlay.segments = np.stack([overlay.measured, overlay.predicted], axis=1)
    return overlay


@dataclass
class _Overlay:
    """What is drawn besides the robots, in the robots' world frame [m].

    ``measured`` / ``predicted``: points (N, 3); ``segments``: error segments (S, 2, 3);
    ``fixed_points``: estimated fixed points (P, 3); ``planes``: (centre (3,), unit normal
    (3,), half side [m]) each; ``current``: the point (M, 3) marked at each configuration;
    ``frame``: ``T_world_sensor`` drawn as a triad; ``frames``: (M, 4, 4) the same at each
    configuration, for a sensor that moves with the robot (a head camera); ``labels``: the
    legend's words for some parts; ``notes``: sentences under the legend.
    """

    measured: FloatArray | None = None
    predicted: FloatArray | None = None
    segments: FloatArray | None = None
    fixed_points: FloatArray | None = None
    planes: list[tuple[FloatArray, FloatArray, float]] = field(default_factory=list)
    current: FloatArray | None = None
    frame: FloatArray | None = None
    frames: FloatArray | None = None
    labels: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def positions(self) -> list[FloatArray]:
        """Every drawn point (for the view's centre and the camera)."""
        out = [a for a in (self.measured, self.predicted, self.fixed_points) if a is not None]
        out += [c[None, :] for c, _, _ in self.planes]
        return [a for a in out if a.size]


_LABELS = {
    "measured": "measured points",
    "predicted": "predicted points",
    "fixed_points": "estimated fixed points",
    "errors": "error segments",
    "planes": "estimated planes",
    "current": "large sphere: the measured point of the configuration shown",
}
"""The legend's words of the overlay's parts (an overlay's ``labels`` override them)."""


@dataclass
class _Recorder:
    """The scene's commands as they are built, the animated nodes and the legend."""

    commands: list[_Command] = field(default_factory=list)
    tracks: dict[str, FloatArray] = field(default_factory=dict)
    legend: dict[str, RGBA] = field(default_factory=dict)
    configurations: dict[str, FloatArray | None] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    error_scale: float = 1.0
    simplified: bool = False

    def add(self, command: Any) -> None:
        """Record a meshcat command (``SetObject``, ``SetTransform``, ``SetProperty``)."""
        self.commands.append(_pack(command.lower()))

    def place(self, rel: str, obj: Any, poses: FloatArray | None = None) -> None:
        """Set ``obj`` at ``/meshcat/<rel>``; with poses (F, 4, 4), its first pose.

        Over several frames, the poses are the node's animation track.
        """
        from meshcat.commands import SetObject, SetTransform

        p = _mpath(rel)
        self.add(SetObject(obj, path=p))
        if poses is None:
            return
        self.add(SetTransform(poses[0], p))
        if _moves(poses):
            self.tracks[p.lower()] = poses


def _moves(poses: FloatArray) -> bool:
    """Whether a node's poses (F, 4, 4) change over the frames (else no animation track)."""
    return poses.shape[0] > 1 and not np.array_equal(poses, np.broadcast_to(poses[0], poses.shape))


def _mpath(rel: str) -> Any:
    """The meshcat path of ``rel`` (``a/b``) under the scene's root."""
    from meshcat.path import Path as MPath

    return MPath((*ROOT, *rel.split("/")))


def _check_display(
    nominal_color: Sequence[float], calibrated_color: Sequence[float], max_frames: int, fps: float
) -> tuple[RGBA, RGBA]:
    """The robots' colours, after the display options are checked."""
    ncol = _check_rgba(nominal_color, "nominal_color")
    ccol = _check_rgba(calibrated_color, "calibrated_color")
    if max_frames < 1:
        raise ModelError(f"`max_frames` must be >= 1, got {max_frames}")
    if not fps > 0:
        raise ModelError(f"`fps` must be positive, got {fps}")
    return ncol, ccol


def _draw_robots(
    rec: _Recorder,
    robots: Sequence[tuple[str, Any, RGBA, FloatArray | None]],
    *,
    triads: bool,
    joint_names: Sequence[str] | None,
    labels: Mapping[str, str],
    max_triangles: int | None = None,
) -> list[FloatArray]:
    """Each robot's objects and poses under its root; returns every pose track (F, 4, 4).

    ``robots``: (root, robot, colour, joint values (F, n) of the frames shown or None).
    """
    from meshcat.commands import SetObject, SetTransform

    cache: dict[tuple[Any, ...], Any] = {}
    all_poses: list[FloatArray] = []
    for root, robot, rgba, q_shown in robots:
        drawing = _robot_drawing(
            robot, q_shown, rgba, root, triads=triads, cache=cache, joint_names=joint_names,
            max_triangles=max_triangles,
        )  # fmt: skip
        for rel, obj in drawing.objects.items():
            rec.add(SetObject(obj, path=_mpath(f"{root}/{rel}")))
        for rel, poses in drawing.poses.items():
            all_poses.append(poses)
            p = _mpath(f"{root}/{rel}")
            rec.add(SetTransform(poses[0], p))
            if _moves(poses):
                rec.tracks[p.lower()] = poses
        rec.legend[labels.get(root, root)] = rgba
        rec.simplified |= drawing.simplified
        rec.configurations[root] = None if q_shown is None else np.array(q_shown)
    return all_poses


def _point_size(drawn: Sequence[FloatArray]) -> float:
    """The size unit [m] of the drawn points: 2 % of the overlay's extent, within limits."""
    if not drawn:
        return 0.01
    pts_all = np.concatenate(drawn)
    extent = float(np.ptp(pts_all, axis=0).max()) if pts_all.shape[0] > 1 else 1.0
    return min(max(0.02 * extent, 0.006), 0.04)


def _points_object(arr: FloatArray, rgba: RGBA, radius: float, dots: bool) -> Any:
    """Spheres of ``radius`` [m] at the points (N, 3), or shaded dots (``dots``, or many)."""
    mg = _import_meshcat().geometry
    if dots or arr.shape[0] > MAX_SPHERES:
        return dots_object(arr, rgba, radius)
    return mg.Mesh(spheres_mesh(arr, radius), _material(rgba))


def _nice_factor(value: float) -> float:
    """The smallest of 1, 2, 5, 10, 20, 50, ... at or above ``value`` (at most 1e6)."""
    if not value > 1.0:
        return 1.0
    decade = 10.0 ** math.floor(math.log10(value))
    for step in (1.0, 2.0, 5.0, 10.0):
        if step * decade >= value * (1.0 - 1e-12):
            return min(step * decade, 1e6)
    return min(10.0 * decade, 1e6)  # pragma: no cover - 10 * decade >= value


def segment_scale(segments: FloatArray, size: float, error_scale: float | str) -> float:
    """The factor the error segments (S, 2, 3) are drawn longer by (see ``error_scale``).

    Raises:
        ModelError: ``error_scale`` neither ``"auto"`` nor a number > 0.
    """
    if isinstance(error_scale, str):
        if error_scale != "auto":
            raise ModelError(f"`error_scale` must be a number > 0 or 'auto', got {error_scale!r}")
        lengths = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1)
        median = float(np.median(lengths)) if lengths.size else 0.0
        return _nice_factor(VISIBLE_SEGMENT * size / median) if median > 0 else 1.0
    if not (math.isfinite(float(error_scale)) and float(error_scale) > 0):
        raise ModelError(f"`error_scale` must be a number > 0 or 'auto', got {error_scale!r}")
    return float(error_scale)


def _draw_segments(
    rec: _Recorder, segments: FloatArray, size: float, error_scale: float | str, label: str
) -> None:
    """The red error segments, drawn ``segment_scale`` times longer (said in the legend)."""
    mg = _import_meshcat().geometry
    factor = segment_scale(segments, size, error_scale)
    seg = segments.copy()
    seg[:, 1] = seg[:, 0] + factor * (seg[:, 1] - seg[:, 0])
    obj = mg.LineSegments(
        mg.PointsGeometry(seg.reshape(-1, 3).astype(np.float32).T), _material(ERROR_COLOR, "line")
    )
    rec.place("measurements/errors", obj)
    if factor != 1.0:
        label = f"{label} ×{factor:g} (drawn {factor:g} times longer than the errors)"
    rec.legend[label] = ERROR_COLOR
    rec.error_scale = factor


def _draw_overlay(
    rec: _Recorder,
    overlay: _Overlay,
    scale: float,
    frames_idx: NDArray[np.int64],
    *,
    dots: bool = False,
    error_scale: float | str = 1.0,
) -> None:
    """The points, planes, error segments, the marked point and the sensor's frame."""
    mg = _import_meshcat().geometry
    labels = {**_LABELS, **overlay.labels}
    for arr, name, rgba, size in (
        (overlay.measured, "measured", MEASURED_COLOR, 0.5),
        (overlay.predicted, "predicted", PREDICTED_COLOR, 0.5),
        (overlay.fixed_points, "fixed_points", FIXED_POINT_COLOR, 1.2),
    ):
        if arr is not None and arr.size:
            rec.place(f"measurements/{name}", _points_object(arr, rgba, size * scale, dots))
            rec.legend[labels[name]] = rgba
    if overlay.planes:
        rec.place(
            "measurements/planes", mg.Mesh(planes_mesh(overlay.planes), _material(PLANE_COLOR))
        )
        rec.legend[labels["planes"]] = PLANE_COLOR
    if overlay.segments is not None and overlay.segments.size:
        _draw_segments(rec, overlay.segments, scale, error_scale, labels["errors"])
    _draw_current(rec, overlay, scale, frames_idx, labels["current"])
    _draw_frame(rec, overlay, frames_idx)


def _draw_current(
    rec: _Recorder, overlay: _Overlay, scale: float, frames_idx: NDArray[np.int64], label: str
) -> None:
    """A sphere on the point of the configuration shown (animated; one frame: nothing)."""
    if overlay.current is None or len(frames_idx) <= 1:
        return
    mg = _import_meshcat().geometry
    T = np.tile(np.eye(4), (len(frames_idx), 1, 1))
    T[:, :3, 3] = overlay.current[frames_idx]
    rec.place("measurements/current", mg.Mesh(mg.Sphere(1.6 * scale), _material(MEASURED_COLOR)), T)
    rec.legend[label] = MEASURED_COLOR


def _draw_frame(rec: _Recorder, overlay: _Overlay, frames_idx: NDArray[np.int64]) -> None:
    """The sensor's frame as a triad: fixed, or moving with the robot (a head camera)."""
    mg = _import_meshcat().geometry
    if overlay.frame is not None:
        rec.place("measurements/frame", mg.triad(0.15), overlay.frame[None])
    if overlay.frames is not None:  # a sensor on the robot: its frame moves along
        rec.place("measurements/frame", mg.triad(0.1), overlay.frames[frames_idx])


def _draw_view(
    rec: _Recorder,
    pts: FloatArray,
    *,
    center_view: bool,
    grid: bool,
    camera: ArrayLike | None,
    background: Sequence[float] | None,
) -> None:
    """The scene's shift to the orbit centre, the grid, the camera and the background."""
    from meshcat.commands import SetProperty, SetTransform
    from meshcat.path import Path as MPath

    # meshcat 0.3 orbits about the world origin: shift the scene (and the grid) so that
    # the middle of what is drawn sits there. `scene_shift` is reported in the docs.
    center = np.zeros(3)
    if center_view and pts.size:
        center = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    shift = np.eye(4)
    shift[:3, 3] = -center
    for node in (ROOT, ("Grid",), ("Axes",)):
        rec.add(SetTransform(shift, MPath(node)))
    if not grid:
        rec.add(SetProperty("visible", False, MPath(("Grid",))))
    cam = _default_camera(pts - center) if camera is None else _check_camera(camera)
    cam_path = MPath(("Cameras", "default", "rotated", "<object>"))
    # three.js frame of the rotated camera group: (x, z_up, -y) of the scene
    rec.add(SetProperty("position", [float(cam[0]), float(cam[2]), float(-cam[1])], cam_path))
    if background is not None:
        bg = list(_check_rgba(background, "background")[:3])
        for key in ("top_color", "bottom_color"):
            rec.add(SetProperty(key, bg, MPath(("Background",))))


def _check_camera(camera: ArrayLike) -> FloatArray:
    """A camera position (3,) [m], checked."""
    cam = np.asarray(camera, dtype=float).reshape(-1)
    if cam.shape != (3,) or not np.all(np.isfinite(cam)):
        raise ModelError(f"`camera` must be a finite position (3,) [m], got {camera!r}")
    return cam


def _build_scene(
    nominal: Any,
    calibrated: Any | None,
    qa: FloatArray | None,
    overlay: _Overlay,
    *,
    joint_names: Sequence[str] | None,
    q_calibrated: FloatArray | None = None,
    drawn: tuple[int, int] | None = None,
    max_triangles: int | None = None,
    dots: bool = False,
    error_scale: float | str = 1.0,
    compact: bool = False,
    nominal_color: Sequence[float],
    calibrated_color: Sequence[float],
    max_frames: int,
    fps: float,
    play: bool,
    frame_triads: bool,
    background: Sequence[float] | None,
    camera: ArrayLike | None,
    center_view: bool,
    grid: bool,
    title: str,
) -> CalibrationScene:
    """The scene's commands: robots at the configurations ``qa`` (M, n), then ``overlay``.

    ``q_calibrated`` (M, n): the calibrated robot's own joint values (those its geometry
    sees, with joint compliance), else ``qa``. ``drawn``: (configurations drawn, of how many)
    when ``qa`` and the overlay are a subsample. The other options: :func:`show_calibration`.
    """
    ncol, ccol = _check_display(nominal_color, calibrated_color, max_frames, fps)
    M = 1 if qa is None else qa.shape[0]
    frames_idx = np.unique(np.linspace(0, M - 1, min(M, max_frames)).round().astype(int))
    q_shown = None if qa is None else qa[frames_idx]
    robots: list[tuple[str, Any, RGBA, FloatArray | None]] = [("nominal", nominal, ncol, q_shown)]
    if calibrated is not None:
        q_cal = q_shown if q_calibrated is None else q_calibrated[frames_idx]
        robots.append(("calibrated", calibrated, ccol, q_cal))
    _import_meshcat()
    rec = _Recorder()
    all_poses = _draw_robots(
        rec, robots, triads=frame_triads, joint_names=joint_names, labels=overlay.labels,
        max_triangles=max_triangles,
    )  # fmt: skip
    points = overlay.positions()
    _draw_overlay(rec, overlay, _point_size(points), frames_idx, dots=dots,
                  error_scale=error_scale)  # fmt: skip
    rec.notes.extend(overlay.notes)
    if drawn is not None:
        rec.notes.append(f"{drawn[0]:,} of {drawn[1]:,} configurations drawn (evenly spaced rows)")
    if max_triangles is not None and rec.simplified:
        rec.notes.append(f"meshes simplified to about {max_triangles:,} triangles per robot")
    pts = np.concatenate([P[:, :3, 3] for P in all_poses] + points)
    _draw_view(rec, pts, center_view=center_view, grid=grid, camera=camera, background=background)
    if rec.tracks:
        command = _animation_command(rec.tracks, fps=fps, play=play, compact=compact)
        rec.commands.append(_pack(command))
    logger.debug("scene: %d commands, %d animated nodes", len(rec.commands), len(rec.tracks))
    return CalibrationScene(
        commands=rec.commands, legend=rec.legend, n_frames=len(frames_idx), title=title,
        configurations=rec.configurations, notes=rec.notes, drawn=drawn,
        error_scale=rec.error_scale,
    )  # fmt: skip


def _default_camera(points: FloatArray) -> FloatArray:
    """A camera position [m] that frames ``points`` (N, 3), looking at the origin."""
    radius = float(np.max(np.linalg.norm(points, axis=1))) if points.size else 1.0
    radius = max(radius, 0.1)
    direction = np.array([1.0, -0.8, 0.5])
    return 1.9 * radius * direction / np.linalg.norm(direction)


def _clip_track(name: str, jstype: str, values: FloatArray, compact: bool) -> dict[str, Any]:
    """One animated property (``.position``...) over the frames, as three.js parses it.

    ``compact``: float32 ``times`` and ``values`` arrays (three.js's flat form, a third of
    the size) instead of meshcat's list of ``{time, value}`` keys.
    """
    if not compact:
        keys = [{"time": k, "value": [float(v) for v in row]} for k, row in enumerate(values)]
        return {"name": name, "type": jstype, "keys": keys}
    import umsgpack

    times = np.arange(values.shape[0], dtype=np.float32)
    return {
        "name": name,
        "type": jstype,
        "times": umsgpack.Ext(0x17, times.tobytes()),
        "values": umsgpack.Ext(0x17, np.ascontiguousarray(values, dtype=np.float32).tobytes()),
    }


def _animation_command(
    tracks: dict[str, FloatArray], *, fps: float, play: bool, compact: bool = False
) -> dict[str, Any]:
    """A meshcat ``set_animation`` command: per node, position / quaternion / scale tracks."""
    animations = []
    for path, T in tracks.items():
        pos, quat, scl = _pose_keys(T)
        clip_tracks = [
            _clip_track(f".{name}", jstype, values, compact)
            for name, jstype, values in (
                ("position", "vector3", pos),
                ("quaternion", "quaternion", quat),
                ("scale", "vector3", scl),
            )
            # compact: a constant scale (a mesh's) is the node's own, set with its pose
            if not (compact and name == "scale" and np.allclose(values, values[0], atol=1e-12))
        ]
        animations.append(
            {"path": path, "clip": {"fps": float(fps), "name": "default", "tracks": clip_tracks}}
        )
    return {
        "type": "set_animation",
        "animations": animations,
        "options": {"play": bool(play), "repetitions": 1},
        "path": "",
    }


def static_html(nominal: Any, calibrated: Any | None = None, **options: Any) -> str:
    """Self-contained HTML of :func:`show_calibration` (same arguments); works offline."""
    return show_calibration(nominal, calibrated, **options).html()


def write_static_html(
    path: str | os.PathLike[str],
    nominal: Any,
    calibrated: Any | None = None,
    *,
    force: bool = False,
    transaction: OutputTransaction | None = None,
    **options: Any,
) -> Path:
    """Write :func:`static_html` to ``path`` atomically (``force`` to overwrite); returns it.

    The output is checked and reserved before the (costly) scene is built; with
    ``transaction`` (an :class:`~kalibrot_pin.files.OutputTransaction`) it is committed by
    the transaction's owner with the other outputs.
    """
    out = Path(path)
    with joined(transaction) as tx:
        tx.ensure_file(out, force=force, parents=True)
        tx.reserve()
        show_calibration(nominal, calibrated, **options).write_html(out, transaction=tx)
    return out


def start_viewer(
    nominal: Any,
    calibrated: Any | None = None,
    *,
    open: bool = False,  # noqa: A002
    zmq_url: str | None = None,
    host: str = "127.0.0.1",
    port: int | None = None,
    **options: Any,
) -> LiveViewer:
    """Show :func:`show_calibration`'s scene (same options) in a live meshcat server.

    Never opens a browser unless ``open`` is True. The page listens on ``host`` only
    (loopback by default) and the server exits with this process (see
    :meth:`CalibrationScene.serve`). Returns a :class:`LiveViewer`: its ``url`` to visit,
    and ``close()`` (or a ``with`` block) to stop the server subprocess.
    """
    scene = show_calibration(nominal, calibrated, **options)
    return scene.serve(open=open, zmq_url=zmq_url, host=host, port=port)

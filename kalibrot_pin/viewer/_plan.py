"""The scene of a measurement plan: the robot stepping through the configurations to measure.

What ``kalibrot-pin plan`` writes is joint values only; this scene draws the nominal robot at
each of them with what the plan assumed: the marker (ball, probe tip) where the nominal robot
puts it at each configuration, the sockets of a fixed-point plan, the planes of a contact
plan, and the plan's notes (its assumptions) under the legend. Nothing is measured yet, so
there is no calibrated robot and no error segment.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from kalibrot_pin.exceptions import ModelError
from kalibrot_pin.model import DHModel, forward_kinematics
from kalibrot_pin.viewer._calibration import _DISPLAY
from kalibrot_pin.viewer._scene import CalibrationScene
from kalibrot_pin.viewer._show import _build_scene, _Overlay, drawn_rows

PLAN_LABELS = {
    "predicted": "the marker at each planned configuration (nominal robot)",
    "current": "large sphere: the marker at the configuration shown",
    "fixed_points": "sockets the plan assumed",
    "planes": "planes the plan assumed",
}
"""The legend's words of a plan's scene."""


def _display(options: Mapping[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(options) - set(_DISPLAY))
    if unknown:
        raise ModelError(f"unknown option(s) {', '.join(unknown)}")
    return {**_DISPLAY, "title": "kalibrot-pin plan", **options}


def _checked(model: DHModel, q: ArrayLike, marker: ArrayLike) -> tuple[Any, Any]:
    """The configurations (M, n) and the marker (3,), checked."""
    qa = np.atleast_2d(np.asarray(q, dtype=float))
    if qa.ndim != 2 or qa.shape[1] != model.n_joints:
        raise ModelError(f"q must have shape (M, {model.n_joints}), got {qa.shape}")
    mk = np.asarray(marker, dtype=float).reshape(-1)
    if mk.shape != (3,) or not np.all(np.isfinite(mk)):
        raise ModelError(f"marker must be 3 finite numbers [m], got {marker!r}")
    return qa, mk


def _patch(plane: Any, at: Any) -> tuple[Any, Any, float]:
    """A square patch of the plane ``n . p = d`` (4,) around the feet of the points ``at``."""
    pl = plane.reshape(4)
    norm = float(np.linalg.norm(pl[:3]))
    n, d = pl[:3] / norm, pl[3] / norm
    feet = at - np.outer(at @ n - d, n)
    centre = feet.mean(axis=0)
    return centre, n, max(1.15 * float(np.max(np.abs(feet - centre))), 0.05)


def marker_positions(model: DHModel, q: ArrayLike, marker: ArrayLike) -> Any:
    """The marker (3,) [m, tip frame] at the configurations ``q`` (M, n): (M, 3) [m], root frame."""
    fk = forward_kinematics(model, np.atleast_2d(np.asarray(q, dtype=float))).transforms()
    return fk[:, :3, :3] @ np.asarray(marker, dtype=float) + fk[:, :3, 3]


def plan_scene(
    nominal: Any,
    model: DHModel,
    q: ArrayLike,
    *,
    marker: ArrayLike = (0.05, 0.0, 0.1),
    sockets: Mapping[str, ArrayLike] | None = None,
    planes: Mapping[str, ArrayLike] | None = None,
    notes: Sequence[str] = (),
    **options: Any,
) -> CalibrationScene:
    """The nominal robot at the planned configurations, with the marker, sockets and planes.

    Args:
        nominal: The robot drawn (a :class:`SceneRobot`, a :class:`DHModel`, ... as for
            :func:`show_calibration`).
        model: The chain's DH model (the marker's positions are its forward kinematics).
        q: The planned configurations (M, n) [rad, m], in ``model``'s joint order.
        marker: The marker (3,) [m] in the tip frame.
        sockets: Fixed points (label -> (3,) [m] in the root frame) of a fixed-point plan.
        planes: Planes (label -> (n_x, n_y, n_z, d), ``n . p = d`` [m], root frame).
        notes: Sentences under the legend (the plan's assumptions).
        **options: The display options of :func:`show_calibration`.

    Raises:
        ModelError: Configurations of another shape, a marker that is not 3 finite numbers.
    """
    display = _display(options)
    qa, mk = _checked(model, q, marker)
    rows = drawn_rows(qa.shape[0], display.pop("max_points"))
    drawn = None if rows is None else (len(rows), qa.shape[0])
    if rows is not None:
        qa = qa[rows]
    at = marker_positions(model, qa, mk)
    out = _Overlay(predicted=at, current=at, labels=dict(PLAN_LABELS), notes=list(notes))
    if sockets:
        out.fixed_points = np.array([np.asarray(sockets[k], dtype=float) for k in sorted(sockets)])
    out.planes = [
        _patch(np.asarray(pl, dtype=float), at) for _, pl in sorted((planes or {}).items())
    ]
    return _build_scene(
        nominal, None, qa, out, joint_names=model.joint_names, drawn=drawn, **display
    )

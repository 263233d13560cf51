"""Where the iterations start: sensor frames and markers by registration, then the rest.

No guess is needed for the pose of the robot in a sensor's frame: the nominal model's
points are registered onto the measured ones (Kabsch), alternating with the marker
positions in closed form. Measured orientations give the tracked frame's rotation in
closed form too. The blocks a measurement model brings (a fixed point, a plane) are then
started by the model itself from the nominal predictions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.geometry import kabsch, project_rotation, transform
from kalibrot_pin.problem._protocols import ProblemLike
from kalibrot_pin.problem.measurements import MeasurementModel, SensorMeasurement
from kalibrot_pin.problem.state import (
    MARKER_ROTATION_BLOCK,
    CalibrationState,
    Observations,
    marker_block,
)

FloatArray = NDArray[np.float64]

REGISTRATION_SAMPLES = 8192
"""Most configurations the initial registration uses (a strided subset beyond)."""


def initial_state(problem: ProblemLike, obs: Observations) -> CalibrationState:
    """Starting point: nominal model, registered (or given) frames, markers, points, planes.

    For each sensor whose frame is to be registered, rigid registration (Kabsch) of the
    nominal model's points onto its measurements, alternated with the markers in closed form
    (when they are estimated); the tracked frame's rotation in closed form when it is
    estimated. Uses at most :data:`REGISTRATION_SAMPLES` configurations per sensor (a strided
    subset). Then each measurement model starts the blocks it brings.

    Args:
        problem: The problem (nominal model, initial frames and markers, what is estimated).
        obs: Its observations.

    Returns:
        The initial :class:`CalibrationState`.
    """
    state = problem.initial
    est_mk, est_rx = _estimated_markers(problem)
    for i, model in enumerate(problem.measurements):
        rows = obs.samples[i]
        if not isinstance(model, SensorMeasurement) or rows is None or rows.size == 0:
            continue
        register = model.registered_block in problem.register
        if register or est_mk or est_rx:
            state = _register(state, obs, rows, model, register, est_mk, est_rx)
    for i, model in enumerate(problem.measurements):
        state = _start_blocks(problem, model, state, obs, obs.samples[i])
    return state


def _estimated_markers(problem: ProblemLike) -> tuple[bool, bool]:
    """Whether the markers the sensors measure, and the tracked frame's rotation, are estimated."""
    layout = problem.layout
    est = problem.estimate
    K = problem.n_markers
    est_mk = K > 0 and bool(
        np.any(est & layout.mask(blocks=[marker_block(k + 1) for k in range(K)]))
    )
    est_rx = bool(np.any(est & layout.mask(blocks=[MARKER_ROTATION_BLOCK])))
    return est_mk, est_rx


def _start_blocks(
    problem: ProblemLike,
    model: MeasurementModel,
    state: CalibrationState,
    obs: Observations,
    rows: NDArray[np.int64] | None,
) -> CalibrationState:
    """``state`` with the blocks ``model`` brings started by it (not the given ones)."""
    if rows is None or rows.size == 0:
        return state
    new = {b.name for b in model.new_blocks()} - set(problem.given)
    if not new:
        return state
    values = {k: v for k, v in model.start(state, obs, rows).items() if k in new}
    return state.replace(**values) if values else state


def _register(
    state: CalibrationState,
    obs: Observations,
    rows: NDArray[np.int64],
    sensor: SensorMeasurement,
    register: bool,
    est_mk: bool,
    est_rx: bool,
) -> CalibrationState:
    """A sensor's frame or mount (and the markers, the tracked rotation) in closed form."""
    if rows.size > REGISTRATION_SAMPLES:  # a starting point: a strided subset will do
        stride = -(-rows.size // REGISTRATION_SAMPLES)
        rows = rows[::stride]
    p_tool, R_tool = sensor.reference_tool(state, obs, rows)  # (M, 3), (M, 3, 3)
    cols = list(sensor.columns)
    markers = np.array([state.values[marker_block(c + 1)] for c in cols]).reshape(-1, 3)
    frame = sensor.registration_frame(state)
    rotations = None if obs.rotations is None else obs.rotations[rows]
    if not cols:
        if rotations is not None and register:
            frame = _rotation_frame(rotations, R_tool, state.marker_rotation)
        return state.replace(**sensor.registration_values(frame))
    points = obs.points[rows][:, cols]
    frame, markers = _alternate(points, p_tool, R_tool, frame, markers, register, est_mk)
    values: dict[str, object] = dict(sensor.registration_values(frame))
    for k, c in enumerate(cols):
        values[marker_block(c + 1)] = markers[k]
    if est_rx and 0 in cols:
        values.update(_tracked_rotation(frame, R_tool, rotations))
    return state.replace(**values)


def _tracked_rotation(
    frame: FloatArray, R_tool: FloatArray, rotations: FloatArray | None
) -> dict[str, object]:
    """The tracked frame's rotation ``R_X`` in closed form, given the frame.

    ``{}`` without measured ``rotations`` (M, 3, 3); ``R_tool`` (M, 3, 3) are the tool
    rotations the frame maps.
    """
    if rotations is None:
        return {}
    pred = frame[:3, :3] @ R_tool  # (M, 3, 3)
    return {MARKER_ROTATION_BLOCK: project_rotation(np.einsum("mji,mjk->ik", pred, rotations))}


def _rotation_frame(rotations: FloatArray, R_tool: FloatArray, R_X: FloatArray) -> FloatArray:
    """The frame (4, 4) of a sensor that measures orientations only (no translation).

    Its rotation in closed form from the measured ``rotations`` (M, 3, 3); ``R_tool`` (M, 3, 3) are the tool rotations the frame maps, ``R_X`` (3, 3) the tracked
    frame's rotation.
    """
    Rm = np.einsum("mij,mkj->ik", rotations, R_tool @ R_X)
    return transform(project_rotation(Rm), np.zeros(3))


def _alternate(
    points: FloatArray,
    p_tool: FloatArray,
    R_tool: FloatArray,
    frame: FloatArray,
    markers: FloatArray,
    register: bool,
    est_mk: bool,
) -> tuple[FloatArray, FloatArray]:
    """The frame (4, 4) and markers (K, 3) [m] from measured ``points`` (M, K, 3).

    Alternates rigid registration (Kabsch) given the markers and the markers in closed
    form (the mean of the tool-frame points) given the frame, as far as each is estimated;
    ``p_tool`` (M, 3), ``R_tool`` (M, 3, 3) are the tool poses the frame maps.
    """
    meas = points.reshape(-1, 3)
    for _ in range(200 if (est_mk and register) else 1):
        if register:
            pts = p_tool[:, None, :] + np.einsum("mij,kj->mki", R_tool, markers)
            frame = kabsch(pts.reshape(-1, 3), meas)
        if est_mk:
            Rf, tf = frame[:3, :3], frame[:3, 3]
            local = np.einsum("ji,mkj->mki", Rf, points - tf) - p_tool[:, None, :]
            new = np.einsum("mji,mkj->mki", R_tool, local).mean(axis=0)
            change = float(np.abs(new - markers).max())
            markers = new
            if change < 1e-13:
                break
    return frame, markers


__all__ = ["REGISTRATION_SAMPLES", "initial_state"]

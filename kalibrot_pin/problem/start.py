"""Where the iterations start: the measurement frame and the markers, by registration.

No guess is needed for the pose of the robot in the sensor frame: the nominal model's
points are registered onto the measured ones (Kabsch), alternating with the marker
positions in closed form. Measured orientations give the tracked frame's rotation in
closed form too.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.geometry import kabsch, project_rotation, se3
from kalibrot_pin.model import chain_pass
from kalibrot_pin.problem.state import CalibrationState, Observations

if TYPE_CHECKING:
    from kalibrot_pin.problem.problem import CalibrationProblem

FloatArray = NDArray[np.float64]

REGISTRATION_SAMPLES = 8192
"""Most configurations the initial registration uses (a strided subset beyond)."""


def initial_state(problem: CalibrationProblem, obs: Observations) -> CalibrationState:
    """Starting point: nominal model, registered (or given) frame and markers.

    With the frame to register, rigid registration (Kabsch) of the nominal model's points
    onto the measurements, alternated with the markers in closed form; with marker
    positions or the tracked-frame rotation estimated, their closed-form start. Uses at most
    :data:`REGISTRATION_SAMPLES` configurations (a strided subset).

    Args:
        problem: The problem (nominal model, initial frame and markers, what is estimated).
        obs: Its observations.

    Returns:
        The initial :class:`CalibrationState`.
    """
    state = CalibrationState(
        problem.model, problem.measurement_frame, problem.markers.copy(), problem.marker_rotation
    )
    kinds = problem.parameter_kinds
    est_mk = any(e and k == "marker" for e, k in zip(problem.estimate, kinds, strict=True))
    est_rx = any(e and k == "marker_rot" for e, k in zip(problem.estimate, kinds, strict=True))
    if not (problem.register_frame or est_mk or est_rx):
        return state
    if obs.n_samples > REGISTRATION_SAMPLES:  # a starting point: a strided subset will do
        stride = -(-obs.n_samples // REGISTRATION_SAMPLES)
        obs = obs.subset(slice(None, None, stride))
    cp = chain_pass(problem.model, obs.q, jacobian=False)
    p_tool = cp.position.T  # (M, 3) world
    R_tool = np.moveaxis(cp.rotation, -1, 0)  # (M, 3, 3)
    K = problem.n_markers
    markers = state.markers.copy()
    frame = state.frame
    if K == 0:
        if obs.rotations is not None:
            Rm = np.einsum("mij,mkj->ik", obs.rotations, R_tool @ state.marker_rotation)
            frame = se3.transform(project_rotation(Rm), np.zeros(3))
        return CalibrationState(state.model, frame, markers, state.marker_rotation)
    meas = obs.points.reshape(-1, 3)
    # alternate: rigid registration (Kabsch) given the markers, then the markers in
    # closed form (mean of the tool-frame points) given the frame
    for _ in range(200 if (est_mk and problem.register_frame) else 1):
        if problem.register_frame:
            pts = p_tool[:, None, :] + np.einsum("mij,kj->mki", R_tool, markers)
            frame = kabsch(pts.reshape(-1, 3), meas)
        if est_mk:
            Rf, tf = frame[:3, :3], frame[:3, 3]
            local = np.einsum("ji,mkj->mki", Rf, obs.points - tf) - p_tool[:, None, :]
            new = np.einsum("mji,mkj->mki", R_tool, local).mean(axis=0)
            change = float(np.abs(new - markers).max())
            markers = new
            if change < 1e-13:
                break
    R_X = state.marker_rotation
    if est_rx and obs.rotations is not None:
        pred = frame[:3, :3] @ R_tool  # (M, 3, 3)
        R_X = project_rotation(np.einsum("mji,mjk->ik", pred, obs.rotations))
    return CalibrationState(state.model, frame, markers, R_X)


__all__ = ["REGISTRATION_SAMPLES", "initial_state"]

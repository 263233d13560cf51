"""The calibration a campaign is planned for, and the information its candidates carry.

:func:`calibration_setup` builds the calibration the package would run on the data of a
measurement type (:meth:`kalibrot_pin.problem.CalibrationProblem.build`, every parameter it
estimates by default) at the nominal model; :func:`candidate_rows` gives each candidate's
residual rows of its Jacobian over the estimated parameters, weighted by ``1 / noise``;
:func:`holdout_information` the information of the marker's positions over a held-out pool
of the working volume (for fixed points and planes, measured in a world their data cannot
place, after the rigid motion, and the scale, of the predictions is projected out);
:func:`preference` which parameters the identifiable subset keeps first, as the solvers do.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.analysis._candidates import CandidatePool, marker_positions
from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.model import DHModel
from kalibrot_pin.problem import (
    CalibrationProblem,
    CalibrationState,
    DistanceMeasurement,
    FixedPointMeasurement,
    MeasurementModel,
    PlaneMeasurement,
    ProblemOptions,
    SensorMeasurement,
    marker_block,
    plane_block,
    point_block,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

JACOBIAN_CHUNK = 4096
"""Candidates per Jacobian evaluation."""


@dataclass(frozen=True, eq=False)
class Setup:
    """The calibration a campaign is planned for, linearised at the nominal model.

    Attributes:
        problem: The calibration problem of the measurement type.
        state: Its nominal state (the marker and the targets at their planned values).
        columns: The estimated parameters (p_est,).
        rows: Candidate label -> measurement model name.
        sigma: Noise per residual row (r,) [m, rad].
        prior: Information every design holds (p_est, p_est) (known distances).
        holdout_model: Model whose first 3 rows are the held-out position (``""``: none).
    """

    problem: CalibrationProblem
    state: CalibrationState
    columns: IntArray
    rows: dict[str, str]
    sigma: FloatArray
    prior: FloatArray
    holdout_model: str


# The parts of a set-up that depend on the measurement type: the problem, the noise per
# residual row, candidate label -> measurement model, the held-out position's model.
_Parts = tuple[CalibrationProblem, FloatArray, dict[str, str], str]


def calibration_setup(
    model: DHModel,
    measure: str,
    marker: FloatArray,
    noise: float,
    orientation_noise: float,
    targets: dict[str, FloatArray],
    known_distances: bool,
    distance_std: float,
) -> Setup:
    """The calibration of ``measure`` data on ``model``, at the nominal model.

    Args:
        model: The robot's nominal model.
        measure: ``"points"``, ``"pose"``, ``"fixed-points"`` or ``"plane"``.
        marker: The marker in the tip frame (3,) [m].
        noise: Position noise per coordinate [m] (seating / contact noise).
        orientation_noise: Orientation noise per component [rad] (``"pose"``).
        targets: Fixed points (label -> (3,) [m]) or planes (label -> (4,)), world frame.
        known_distances: Whether the distances between the fixed points are known.
        distance_std: Their accuracy [m].

    Returns:
        The :class:`Setup`.
    """
    if measure in ("points", "pose"):
        parts = _sensor_parts(model, measure == "pose", noise, orientation_noise)
    elif measure == "fixed-points":
        parts = _fixed_point_parts(model, targets, noise, known_distances, distance_std)
    else:
        parts = _plane_parts(model, targets, noise)
    problem, sigma, rows, holdout = parts
    state = _nominal_state(problem, measure, marker, targets)
    columns = np.flatnonzero(problem.estimate).astype(np.int64)
    prior = _constraint_information(problem, state, columns, list(targets))
    return Setup(problem, state, columns, rows, sigma, prior, holdout)


def _sensor_parts(model: DHModel, pose: bool, noise: float, orientation_noise: float) -> _Parts:
    """A marker in a sensor's frame, with the tracked frame's orientation for a pose."""
    orient = "log" if pose else "none"
    problem = CalibrationProblem.build(
        model, [SensorMeasurement(name="sensor", n_markers=1, orientation=orient)]
    )
    sigma = np.array([noise] * 3 + ([orientation_noise] * 3 if pose else []))
    return problem, sigma, {"": "sensor"}, "sensor"


def _fixed_point_parts(
    model: DHModel,
    targets: dict[str, FloatArray],
    noise: float,
    known_distances: bool,
    distance_std: float,
) -> _Parts:
    """A ball seated in each socket, and the known distances between the sockets."""
    labels = list(targets)
    models: list[MeasurementModel] = [
        FixedPointMeasurement(name=f"fixed_point:{lab}", label=lab) for lab in labels
    ]
    if known_distances and len(labels) > 1:
        models += _distance_models(targets, distance_std)
    problem = CalibrationProblem.build(model, models)
    rows = {lab: f"fixed_point:{lab}" for lab in labels}
    return problem, np.full(3, noise), rows, rows[labels[0]]


def _distance_models(targets: dict[str, FloatArray], distance_std: float) -> list[MeasurementModel]:
    """A known distance between every two sockets (their planned positions)."""
    labels = list(targets)
    return [
        DistanceMeasurement.between(
            a, b, float(np.linalg.norm(targets[a] - targets[b])), distance_std
        )
        for i, a in enumerate(labels)
        for b in labels[i + 1 :]
    ]


def _plane_parts(model: DHModel, targets: dict[str, FloatArray], noise: float) -> _Parts:
    """Probe contacts with each plane."""
    labels = list(targets)
    problem = CalibrationProblem.build(
        model, [PlaneMeasurement(name=f"plane:{lab}", label=lab) for lab in labels]
    )
    rows = {lab: f"plane:{lab}" for lab in labels}
    return problem, np.full(1, noise), rows, ""


def _nominal_state(
    problem: CalibrationProblem,
    measure: str,
    marker: FloatArray,
    targets: dict[str, FloatArray],
) -> CalibrationState:
    """The problem's initial state with the marker and the targets at their planned values."""
    values: dict[str, Any] = {marker_block(1): marker}
    for lab, t in targets.items():
        values[point_block(lab) if measure == "fixed-points" else plane_block(lab)] = t
    return problem.initial.replace(**values)


def _constraint_information(
    problem: CalibrationProblem,
    state: CalibrationState,
    columns: IntArray,
    labels: Sequence[str],
) -> FloatArray:
    """Information (p_est, p_est) of the models that use no data row (in every design)."""
    prior = np.zeros((columns.size, columns.size))
    for m in problem.measurements:
        if not m.uses_rows:  # a constraint (a known distance): in every design
            J = _constraint_jacobian(problem, state, m.name, columns, labels)
            prior += J.T @ J
    return prior


def _constraint_jacobian(
    problem: CalibrationProblem,
    state: CalibrationState,
    name: str,
    columns: IntArray,
    labels: Sequence[str],
) -> FloatArray:
    """Rows (n_constraints, p) of a model that uses no data row (rows already normalised)."""
    model = problem.model
    data = MeasurementSet(
        q=np.zeros((len(labels), model.n_joints)),
        joint_names=model.joint_names,
        points=np.zeros((len(labels), 0, 3)),
        labels={"point": tuple(labels)},
    )
    obs = problem.observations(data, check=False)  # candidates, not data
    J = problem.jacobian(state, obs, columns, model=name)  # (n_c, R, p)
    return J.reshape(-1, columns.size)


# --------------------------------------------------------------------------- candidate rows
def _observations_data(setup: Setup, q: FloatArray, label: str) -> MeasurementSet:
    problem, model = setup.problem, setup.problem.model
    M = q.shape[0]
    sensor = problem.sensor
    if sensor is not None:
        pts, R = sensor.predict(setup.state, q)
        return MeasurementSet(
            q=q,
            joint_names=model.joint_names,
            points=pts,
            rotations=R if sensor.orientation != "none" else None,
        )
    # every model needs a sample: one row at zero for each other fixed point or plane
    column = "point" if any(n.startswith("fixed_point:") for n in setup.rows.values()) else "plane"
    others = [lab for lab in setup.rows if lab != label]
    qq = np.vstack([q, np.zeros((len(others), model.n_joints))])
    return MeasurementSet(
        q=qq,
        joint_names=model.joint_names,
        points=np.zeros((M + len(others), 0, 3)),
        labels={column: (label,) * M + tuple(others)},
    )


def _rows(setup: Setup, q: FloatArray, label: str, model_name: str) -> FloatArray:
    """Prediction Jacobian rows (M, r, p_est) of ``model_name`` at ``q`` (M, n), in chunks."""
    out = np.empty((q.shape[0], 0, setup.columns.size))
    parts = []
    for start in range(0, q.shape[0], JACOBIAN_CHUNK):
        qc = q[start : start + JACOBIAN_CHUNK]
        obs = setup.problem.observations(_observations_data(setup, qc, label), check=False)
        parts.append(setup.problem.jacobian(setup.state, obs, setup.columns, model=model_name))
    return np.concatenate(parts, axis=0) if parts else out


def candidate_rows(setup: Setup, pool: CandidatePool) -> FloatArray:
    """Weighted Jacobian rows (M, r, p_est) of every candidate (rows / noise)."""
    labels = np.array(pool.labels)
    J = np.empty((pool.size, setup.sigma.size, setup.columns.size))
    for lab, name in setup.rows.items():
        idx = np.flatnonzero(labels == lab)
        if idx.size:
            J[idx] = _rows(setup, pool.q[idx], lab, name)
    return J / setup.sigma[None, :, None]


# --------------------------------------------------------------------------- held-out pool
def holdout_information(
    setup: Setup, q: FloatArray, marker: FloatArray
) -> tuple[FloatArray, FloatArray | None]:
    """Unweighted information of the held-out positions (p_est, p_est), and of orientations.

    Fixed points and planes: the positions of the marker in the world, the rigid motion
    (and the scale, without a known distance) of the predictions projected out.
    """
    problem = setup.problem
    if problem.sensor is not None:
        return _sensor_holdout(setup, q)
    J = _world_rows(setup, q, marker)
    with_scale = not any(m.kind == "distance" for m in problem.measurements)
    R = _alignment_basis(marker_positions(problem.model, q, marker), with_scale)
    Jf = J.reshape(-1, J.shape[2])
    JR = Jf.T @ R
    H = Jf.T @ Jf - JR @ np.linalg.solve(R.T @ R, JR.T)
    return 0.5 * (H + H.T), None


def _sensor_holdout(setup: Setup, q: FloatArray) -> tuple[FloatArray, FloatArray | None]:
    """Information of the sensor's position rows, and of its orientation rows (if any)."""
    J = _rows(setup, q, "", "sensor")
    Jp = J[:, :3, :].reshape(-1, J.shape[2])
    Hrot = None
    if J.shape[1] > 3:
        Jr = J[:, 3:6, :].reshape(-1, J.shape[2])
        Hrot = Jr.T @ Jr
    return Jp.T @ Jp, Hrot


def _world_rows(setup: Setup, q: FloatArray, marker: FloatArray) -> FloatArray:
    """Jacobian (H, 3, p_est) of the marker's world position over the estimated parameters.

    A points problem with the world as sensor frame; the estimated parameters it does not
    have (the targets' blocks) get zero columns.
    """
    problem = setup.problem
    ref = CalibrationProblem.build(
        problem.model,
        [SensorMeasurement(name="sensor", n_markers=1)],
        ProblemOptions(measurement_frame="identity"),
    )
    ref_state = ref.initial.replace(**{marker_block(1): marker})
    names = problem.parameter_names
    ref_index = {n: j for j, n in enumerate(ref.parameter_names)}
    cols = [ref_index.get(names[c], -1) for c in setup.columns]
    have = np.array([c >= 0 for c in cols])
    ref_cols = np.array([c for c in cols if c >= 0], dtype=np.int64)
    J = np.zeros((q.shape[0], 3, setup.columns.size))
    for start in range(0, q.shape[0], JACOBIAN_CHUNK):
        qc = q[start : start + JACOBIAN_CHUNK]
        pts, _ = ref.predict(ref_state, qc)
        data = MeasurementSet(q=qc, joint_names=problem.model.joint_names, points=pts)
        obs = ref.observations(data)
        J[start : start + qc.shape[0], :, have] = ref.jacobian(ref_state, obs, ref_cols)
    return J


def _alignment_basis(p: FloatArray, with_scale: bool) -> FloatArray:
    """Motions (3 H, 6 or 7) of the points ``p`` (H, 3): translations, rotations, a scale.

    The rotations are about the centroid, the scale from it.
    """
    c = p - p.mean(axis=0)
    basis = [np.broadcast_to(np.eye(3), (p.shape[0], 3, 3))]
    skew = np.zeros((p.shape[0], 3, 3))  # rotation about the centroid: w x c = -[c]x w
    skew[:, 0, 1], skew[:, 0, 2] = c[:, 2], -c[:, 1]
    skew[:, 1, 0], skew[:, 1, 2] = -c[:, 2], c[:, 0]
    skew[:, 2, 0], skew[:, 2, 1] = c[:, 1], -c[:, 0]
    basis.append(skew)
    if with_scale:
        basis.append(c[:, :, None])
    return np.concatenate(basis, axis=2).reshape(-1, sum(b.shape[2] for b in basis))


# --------------------------------------------------------------------------- preference
def preference(setup: Setup, H: FloatArray) -> FloatArray:
    """Which parameters to keep in the identifiable subset first, as the solvers do.

    The column norm times the width of the parameter's bounds; unbounded parameters (the
    sensor frame, the markers, angles free over a whole turn) first.
    """
    problem, cols = setup.problem, setup.columns
    d = np.sqrt(np.clip(np.diag(H), 0.0, None))
    width = (problem.upper - problem.lower)[cols]
    layout = problem.layout
    turn = (layout.additive & layout.angles)[cols] & (width >= 2 * math.pi - 1e-9)
    big = np.isinf(width) | turn
    finite = d * np.where(big, 0.0, width)
    top = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    return np.maximum(np.where(big, 10.0 * top, finite), 1e-12 * top)

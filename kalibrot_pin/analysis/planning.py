"""Plan a measurement campaign: which configurations to measure, and how good the model will be.

Before a single measurement, :func:`plan_campaign` chooses ``N`` configurations from a pool
of feasible candidates (joint limits less a margin, the marker in the sensor's working
volume, no self-collision; :mod:`._candidates`) so as to maximise an information criterion
of the identifiable parameters (D-optimal by default, E-optimal as an option;
:mod:`._design`), and predicts the accuracy of the calibrated model.

The information matrix is that of the calibration the package would run on the data
(:meth:`kalibrot_pin.problem.CalibrationProblem.build` for the measurement type, every
parameter it estimates by default), linearised at the nominal model, each residual row
weighted by ``1 / noise^2``. The identifiable subset is the pivoted-QR subset of the whole
pool (:func:`kalibrot_pin.analysis.base_parameters`); a parameter outside it cannot be
identified by any choice of candidates.

**Predicted accuracy.** With ``C`` the covariance of the identifiable parameters of the
design (the inverse of its information matrix), the calibrated model's error at a
configuration ``q`` of the working volume is ``J(q) dx`` with ``E[dx dx^T] = C``; over a
held-out pool of ``H`` configurations of the working volume (the free-space candidates, or a
pool of their own for fixed points and planes) its mean squared size per point is::

    e^2 = trace(C · sum_h J_h^T J_h) / H            (J_h: the 3 position rows)

``predicted_model_rms = e`` is the model's own error (against the true robot, noise-free).
A held-out set *measured* by a sensor of noise ``sigma`` per coordinate adds the test
noise: ``predicted_rms = sqrt(3 sigma^2 + e^2)`` is what the package reports as the test
position RMS (``result.test_errors.position_rms``). Fixed points and planes are measured
in the world, which their data cannot place: their ``e`` is taken after the best rigid
motion (and scale, without a known distance) of the predictions, and they have no
``predicted_rms``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.analysis._candidates import (
    CandidatePool,
    SelfCollision,
    WorkingVolume,
    free_pool,
    marker_positions,
    merge,
    planning_limits,
    target_pool,
)
from kalibrot_pin.analysis._design import (
    CRITERIA,
    greedy_design,
    path_length,
    visiting_order,
)
from kalibrot_pin.analysis.identifiability import (
    ObservabilityIndices,
    base_parameters,
    observability_indices,
)
from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import PlanningError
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
from kalibrot_pin.problem.measurements import DISTANCE_STD

if TYPE_CHECKING:  # pragma: no cover
    from kalibrot_pin.urdf import URDFChain

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

logger = logging.getLogger("kalibrot_pin.analysis")

MEASURES: tuple[str, ...] = ("points", "pose", "fixed-points", "plane")
"""Measurement types a campaign can be planned for."""
DEFAULT_MARKER = (0.05, 0.0, 0.1)
"""Default marker (tracker target, ball, probe tip) in the tip frame [m], off the flange axis."""
DEFAULT_NOISE = 5e-5
"""Default position noise per coordinate [m] (a laser tracker)."""
DEFAULT_ORIENTATION_NOISE = 1e-3
"""Default orientation noise per rotation-vector component [rad] (pose measurements)."""
DEFAULT_POOL = 5000
"""Default number of candidates."""
DEFAULT_HOLDOUT = 2000
"""Default size of the held-out pool of the working volume (fixed points and planes)."""
DEFAULT_MARGIN = 0.02
"""Default margin off the joint limits, a fraction of each joint's range."""
SOCKET_SPACING = 0.2
"""Distance [m] between the two default sockets."""
RANDOM_DRAWS = 5
"""Random designs from the pool whose predicted accuracy is reported beside the plan's."""
JACOBIAN_CHUNK = 4096
"""Candidates per Jacobian evaluation."""


@dataclass(frozen=True, eq=False)
class CampaignPlan:
    """A measurement campaign: configurations to visit and the accuracy they will give.

    Attributes:
        q: The configurations (N, n) [rad, m for prismatic joints], in visiting order.
        joint_names: The chain's joint names (n,).
        labels: Per configuration, the fixed point or plane it touches (``""``: none).
        measure: ``"points"``, ``"pose"``, ``"fixed-points"`` or ``"plane"``.
        criterion: ``"D"`` (log det of the information matrix) or ``"E"`` (its smallest
            eigenvalue), over the identifiable parameters.
        criterion_value: The criterion of the design (column-scaled information matrix).
        criterion_history: The criterion after each greedy addition and each exchange
            (never decreasing).
        observability: Observability indices O1-O4 of the design's weighted Jacobian over
            the identifiable parameters.
        noise: Position noise [m] per coordinate (seating noise of a fixed point, contact
            noise of a plane).
        orientation_noise: Orientation noise [rad] per component (pose), or None.
        predicted_model_rms: Expected RMS [m] of the calibrated model's position error over
            the working volume (against the true robot, without noise; after the rigid
            motion, and scale, that fixed points and planes cannot fix).
        predicted_rms: Expected held-out position RMS [m] against noisy measurements of the
            working volume: ``sqrt(3 noise^2 + predicted_model_rms^2)`` (None for fixed
            points and planes).
        predicted_orientation_rms: Expected held-out orientation RMS [rad] against noisy
            measurements (pose), or None.
        alignment: How the predictions of fixed points and planes are compared with the true
            robot: ``"rigid"`` (after the best rigid motion) or ``"similarity"`` (and scale,
            without a known distance); None for points and poses.
        random_model_rms: ``predicted_model_rms`` of random designs of the same size from the
            same pool (mean square over a few draws), for comparison.
        identifiable: The parameters the design maximises the criterion of (the pool's
            identifiable subset).
        unidentifiable: Estimated parameters this design cannot identify (outside its
            pivoted-QR subset); their errors are not in the prediction.
        gauge: Parameters the measurement type cannot determine by construction (held at
            nominal), with the reason.
        rank: Rank of the design's information matrix over the estimated parameters.
        candidates: ``drawn``, ``kept`` and the number rejected per reason.
        notes: What the plan checked or assumed (collision geometry, volume, sockets).
        start: The configuration (n,) the tour starts from.
        travel: Total joint travel [rad, m] of the tour from ``start``.
        travel_unordered: The same for the design in the order it was chosen.
        targets: Fixed points (label -> (3,) [m], world frame) or planes (label -> (4,)).
        timings: Seconds spent on the candidates (sampling, inverse kinematics,
            collisions), their Jacobians, the selection, the prediction, and in all.
    """

    q: FloatArray
    joint_names: tuple[str, ...]
    labels: tuple[str, ...]
    measure: str
    criterion: str
    criterion_value: float
    criterion_history: FloatArray
    observability: ObservabilityIndices
    noise: float
    orientation_noise: float | None
    predicted_model_rms: float
    predicted_rms: float | None
    predicted_orientation_rms: float | None
    alignment: str | None
    random_model_rms: float
    identifiable: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    gauge: dict[str, str]
    rank: int
    candidates: dict[str, int]
    notes: tuple[str, ...]
    start: FloatArray
    travel: float
    travel_unordered: float
    targets: dict[str, FloatArray] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def count(self) -> int:
        """Number of configurations N."""
        return int(self.q.shape[0])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (SI units; non-finite numbers become None)."""

        def f(v: float | None) -> float | None:
            return float(v) if v is not None and math.isfinite(v) else None

        return {
            "measure": self.measure,
            "count": self.count,
            "joint_names": list(self.joint_names),
            "configurations": self.q.tolist(),
            "labels": list(self.labels) if any(self.labels) else None,
            "criterion": self.criterion,
            "criterion_value": f(self.criterion_value),
            "observability": self.observability.to_dict(),
            "noise": self.noise,
            "orientation_noise": self.orientation_noise,
            "predicted_model_rms": f(self.predicted_model_rms),
            "predicted_rms": f(self.predicted_rms),
            "predicted_orientation_rms": f(self.predicted_orientation_rms),
            "alignment": self.alignment,
            "random_model_rms": f(self.random_model_rms),
            "identifiable": list(self.identifiable),
            "unidentifiable": list(self.unidentifiable),
            "gauge": dict(self.gauge),
            "rank": self.rank,
            "candidates": dict(self.candidates),
            "notes": list(self.notes),
            "start": self.start.tolist(),
            "travel": self.travel,
            "travel_unordered": self.travel_unordered,
            "targets": {k: np.asarray(v).tolist() for k, v in self.targets.items()},
            "timings": dict(self.timings),
        }


# --------------------------------------------------------------------------- the set-up
@dataclass(frozen=True, eq=False)
class _Setup:
    """The calibration a campaign is planned for, linearised at the nominal model."""

    problem: CalibrationProblem
    state: CalibrationState
    columns: IntArray  # estimated parameters
    rows: dict[str, str]  # candidate label -> measurement model name
    sigma: FloatArray  # noise per residual row (r,)
    prior: FloatArray  # information every design holds (p_est, p_est)
    holdout_model: str  # model whose first 3 rows are the held-out position


def _setup(
    model: DHModel,
    measure: str,
    marker: FloatArray,
    noise: float,
    orientation_noise: float,
    targets: dict[str, FloatArray],
    known_distances: bool,
    distance_std: float,
) -> _Setup:
    if measure in ("points", "pose"):
        orient = "log" if measure == "pose" else "none"
        problem = CalibrationProblem.build(
            model, [SensorMeasurement(name="sensor", n_markers=1, orientation=orient)]
        )
        sigma = np.array([noise] * 3 + ([orientation_noise] * 3 if measure == "pose" else []))
        rows = {"": "sensor"}
        holdout = "sensor"
    elif measure == "fixed-points":
        labels = list(targets)
        models: list[MeasurementModel] = [
            FixedPointMeasurement(name=f"fixed_point:{lab}", label=lab) for lab in labels
        ]
        if known_distances and len(labels) > 1:
            models += [
                DistanceMeasurement.between(
                    a, b, float(np.linalg.norm(targets[a] - targets[b])), distance_std
                )
                for i, a in enumerate(labels)
                for b in labels[i + 1 :]
            ]
        problem = CalibrationProblem.build(model, models)
        sigma = np.full(3, noise)
        rows = {lab: f"fixed_point:{lab}" for lab in labels}
        holdout = rows[labels[0]]
    else:
        labels = list(targets)
        problem = CalibrationProblem.build(
            model, [PlaneMeasurement(name=f"plane:{lab}", label=lab) for lab in labels]
        )
        sigma = np.full(1, noise)
        rows = {lab: f"plane:{lab}" for lab in labels}
        holdout = ""
    values: dict[str, Any] = {marker_block(1): marker}
    for lab, t in targets.items():
        values[point_block(lab) if measure == "fixed-points" else plane_block(lab)] = t
    state = problem.initial.replace(**values)
    columns = np.flatnonzero(problem.estimate).astype(np.int64)
    prior = np.zeros((columns.size, columns.size))
    for m in problem.measurements:
        if not m.uses_rows:  # a constraint (a known distance): in every design
            J = _constraint_jacobian(problem, state, m.name, columns, list(targets))
            prior += J.T @ J
    return _Setup(problem, state, columns, rows, sigma, prior, holdout)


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


def _observations_data(setup: _Setup, q: FloatArray, label: str) -> MeasurementSet:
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


def _rows(setup: _Setup, q: FloatArray, label: str, model_name: str) -> FloatArray:
    """Prediction Jacobian rows (M, r, p_est) of ``model_name`` at ``q`` (M, n), in chunks."""
    out = np.empty((q.shape[0], 0, setup.columns.size))
    parts = []
    for start in range(0, q.shape[0], JACOBIAN_CHUNK):
        qc = q[start : start + JACOBIAN_CHUNK]
        obs = setup.problem.observations(_observations_data(setup, qc, label), check=False)
        parts.append(setup.problem.jacobian(setup.state, obs, setup.columns, model=model_name))
    return np.concatenate(parts, axis=0) if parts else out


def candidate_rows(setup: _Setup, pool: CandidatePool) -> FloatArray:
    """Weighted Jacobian rows (M, r, p_est) of every candidate (rows / noise)."""
    labels = np.array(pool.labels)
    J = np.empty((pool.size, setup.sigma.size, setup.columns.size))
    for lab, name in setup.rows.items():
        idx = np.flatnonzero(labels == lab)
        if idx.size:
            J[idx] = _rows(setup, pool.q[idx], lab, name)
    return J / setup.sigma[None, :, None]


def _holdout_information(
    setup: _Setup, q: FloatArray, marker: FloatArray
) -> tuple[FloatArray, FloatArray | None]:
    """Unweighted information of the held-out positions (p_est, p_est), and of orientations.

    Fixed points and planes: the positions of the marker in the world, the rigid motion
    (and the scale, without a known distance) of the predictions projected out.
    """
    problem = setup.problem
    if problem.sensor is not None:
        J = _rows(setup, q, "", "sensor")
        Jp = J[:, :3, :].reshape(-1, J.shape[2])
        Hrot = None
        if J.shape[1] > 3:
            Jr = J[:, 3:6, :].reshape(-1, J.shape[2])
            Hrot = Jr.T @ Jr
        return Jp.T @ Jp, Hrot
    # the world position of the marker: a points problem with the world as sensor frame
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
    p = marker_positions(problem.model, q, marker)
    c = p - p.mean(axis=0)
    basis = [np.broadcast_to(np.eye(3), (q.shape[0], 3, 3))]
    skew = np.zeros((q.shape[0], 3, 3))  # rotation about the centroid: w x c = -[c]x w
    skew[:, 0, 1], skew[:, 0, 2] = c[:, 2], -c[:, 1]
    skew[:, 1, 0], skew[:, 1, 2] = -c[:, 2], c[:, 0]
    skew[:, 2, 0], skew[:, 2, 1] = c[:, 1], -c[:, 0]
    basis.append(skew)
    if not any(m.kind == "distance" for m in problem.measurements):
        basis.append(c[:, :, None])
    R = np.concatenate(basis, axis=2).reshape(-1, sum(b.shape[2] for b in basis))
    Jf = J.reshape(-1, J.shape[2])
    JR = Jf.T @ R
    H = Jf.T @ Jf - JR @ np.linalg.solve(R.T @ R, JR.T)
    return 0.5 * (H + H.T), None


# --------------------------------------------------------------------------- targets
def _default_sockets(model: DHModel, reach: FloatArray) -> FloatArray:
    """Two sockets 0.2 m apart in front of the robot (+x of the world), at mid height."""
    horizontal = np.linalg.norm(reach[:, :2] - model.base[:2, 3], axis=1)
    r = 0.5 * float(np.quantile(horizontal, 0.95))
    z = float(np.median(reach[:, 2]))
    o = model.base[:3, 3]
    c = np.array([o[0] + r, o[1], z])
    return np.array([c - [0, SOCKET_SPACING / 2, 0], c + [0, SOCKET_SPACING / 2, 0]])


def _default_plane(reach: FloatArray) -> FloatArray:
    """A horizontal plane (0, 0, 1, d) at the median height of the reachable marker positions."""
    return np.array([0.0, 0.0, 1.0, float(np.quantile(reach[:, 2], 0.35))])


def _socket_pool(
    model: DHModel,
    sockets: dict[str, FloatArray],
    size: int,
    limits: FloatArray,
    rng: np.random.Generator,
    marker: FloatArray,
    collision: SelfCollision,
) -> CandidatePool:
    per = max(1, size // len(sockets))
    pools = []
    for lab, P in sockets.items():
        starts = limits[:, 0] + rng.random((per, limits.shape[0])) * (limits[:, 1] - limits[:, 0])
        targets = np.broadcast_to(P, (per, 3)).copy()
        pool = target_pool(
            model, targets, [lab] * per, starts, limits, marker=marker, collision=collision
        )
        if pool.size == 0:
            raise PlanningError(
                f"fixed point {lab} at {np.round(P, 6).tolist()} m: no configuration seats the "
                f"marker there ({_rejections(pool)}); move the socket within reach"
            )
        pools.append(pool)
    return merge(pools)


def _rejections(pool: CandidatePool) -> str:
    return f"{pool.drawn} tried: " + ", ".join(f"{n} {why}" for why, n in pool.rejected.items())


def _plane_pool(
    model: DHModel,
    planes: dict[str, FloatArray],
    size: int,
    limits: FloatArray,
    rng: np.random.Generator,
    marker: FloatArray,
    collision: SelfCollision,
    volume_q: FloatArray,
    reach: FloatArray,
) -> CandidatePool:
    per = max(1, size // len(planes))
    pools = []
    radius = 0.6 * float(np.quantile(np.linalg.norm(reach - reach.mean(axis=0), axis=1), 0.9))
    for lab, v in planes.items():
        n, d = v[:3], float(v[3])
        centre = reach.mean(axis=0)
        centre = centre - (n @ centre - d) * n
        u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        rr = radius * np.sqrt(rng.random(per))
        a = rng.uniform(0.0, 2 * np.pi, per)
        targets = centre + (rr * np.cos(a))[:, None] * u + (rr * np.sin(a))[:, None] * w
        near = np.empty(per, dtype=np.int64)
        for s in range(0, per, 512):
            t = targets[s : s + 512]
            near[s : s + 512] = np.argmin(
                ((t[:, None, :] - reach[None, :, :]) ** 2).sum(axis=2), axis=1
            )
        pools.append(
            target_pool(
                model,
                targets,
                [lab] * per,
                volume_q[near],
                limits,
                marker=marker,
                collision=collision,
            )
        )
    return merge(pools)


def _targets(
    measure: str,
    model: DHModel,
    sockets: ArrayLike | None,
    planes: ArrayLike | None,
    reach: FloatArray,
) -> dict[str, FloatArray]:
    if measure == "fixed-points":
        P = _default_sockets(model, reach) if sockets is None else np.asarray(sockets, float)
        P = np.atleast_2d(P)
        if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 1 or not np.all(np.isfinite(P)):
            raise PlanningError(f"sockets: expected finite points (S, 3) [m], got shape {P.shape}")
        return {f"P{i + 1}": P[i] for i in range(P.shape[0])}
    if measure == "plane":
        V = _default_plane(reach) if planes is None else np.asarray(planes, float)
        V = np.atleast_2d(V)
        if V.ndim != 2 or V.shape[1] != 4 or not np.all(np.isfinite(V)):
            raise PlanningError(
                f"plane: expected (n_x, n_y, n_z, d) per plane, got shape {V.shape}"
            )
        out = {}
        for i, v in enumerate(V):
            norm = float(np.linalg.norm(v[:3]))
            if norm == 0:
                raise PlanningError(f"plane {i + 1}: the normal is zero")
            out[f"plane{i + 1}" if V.shape[0] > 1 else "plane"] = v / norm
        return out
    return {}


# --------------------------------------------------------------------------- the plan
def plan_campaign(
    robot: DHModel | URDFChain,
    count: int | None = None,
    *,
    measure: str = "points",
    noise: float = DEFAULT_NOISE,
    orientation_noise: float = DEFAULT_ORIENTATION_NOISE,
    target_rms: float | None = None,
    criterion: str = "D",
    marker: ArrayLike = DEFAULT_MARKER,
    sockets: ArrayLike | None = None,
    planes: ArrayLike | None = None,
    known_distances: bool = True,
    distance_std: float = DISTANCE_STD,
    volume: WorkingVolume | None = None,
    margin: float = DEFAULT_MARGIN,
    pool_size: int = DEFAULT_POOL,
    holdout_size: int = DEFAULT_HOLDOUT,
    collisions: bool = True,
    srdf: str | None = None,
    start: ArrayLike | None = None,
    exchange: bool = True,
    rng: np.random.Generator | int | None = None,
) -> CampaignPlan:
    """Choose the configurations of a calibration campaign and predict its accuracy.

    Args:
        robot: A :class:`~kalibrot_pin.urdf.URDFChain` (its collision geometry is checked)
            or a bare :class:`~kalibrot_pin.model.DHModel` (joint limits only).
        count: Number of configurations N (with ``target_rms``: the most to use).
        measure: ``"points"`` (one marker in a sensor's frame), ``"pose"`` (with the
            tracked frame's orientation), ``"fixed-points"`` (a ball seated in sockets)
            or ``"plane"`` (probe contacts with a plane).
        noise: Position noise per coordinate [m] (seating / contact noise for fixed points
            and planes).
        orientation_noise: Orientation noise per component [rad] (``"pose"``).
        target_rms: Instead of a count: the smallest N whose ``predicted_rms`` (points,
            pose) or ``predicted_model_rms`` (fixed points, planes) [m] is at most this.
        criterion: ``"D"`` (D-optimal, log O1, default) or ``"E"`` (E-optimal, O3).
        marker: The marker in the tip frame (3,) [m] (estimated by the calibration; its
            nominal value shapes the design).
        sockets: Fixed points (S, 3) [m] in the world frame (the URDF root). Default: two
            sockets 0.2 m apart in front of the robot.
        planes: Planes (P, 4) ``(n_x, n_y, n_z, d)``, ``n · p = d`` [m] in the world frame.
            Default: a horizontal plane within reach.
        known_distances: Whether the distances between the sockets are known (a machined
            fixture); they fix the scale.
        distance_std: Their accuracy [m] (the calibration's default
            :data:`kalibrot_pin.problem.measurements.DISTANCE_STD` if it is not told otherwise).
        volume: Where the marker may be (a :class:`WorkingVolume`), or None.
        margin: Distance from the joint limits, a fraction of each joint's range.
        pool_size: Number of candidates.
        holdout_size: Held-out pool of the working volume for fixed points and planes.
        collisions: Check self-collision on the URDF's collision geometry.
        srdf: An SRDF whose disabled collision pairs are left out (default: the robot's own
            ``../srdf/<name>.srdf`` if there is one).
        start: The configuration (n,) the tour starts from (default: zero, clipped into the
            limits).
        exchange: Improve the greedy design by exchanges.
        rng: Random generator or seed (the candidate pools; the selection is deterministic).

    Returns:
        The :class:`CampaignPlan`.

    Raises:
        PlanningError: Bad options, no feasible candidate, too few configurations for the
            identifiable parameters, or a target accuracy that cannot be reached.
    """
    from threadpoolctl import threadpool_limits

    # small, memory-bound products: one BLAS thread (threads only spin on a loaded machine)
    with threadpool_limits(limits=1, user_api="blas"):
        return _plan(
            robot, count, measure, noise, orientation_noise, target_rms, criterion, marker,
            sockets, planes, known_distances, distance_std, volume, margin, pool_size, holdout_size,
            collisions, srdf, start, exchange, rng,
        )  # fmt: skip


def _plan(
    robot: DHModel | URDFChain,
    count: int | None,
    measure: str,
    noise: float,
    orientation_noise: float,
    target_rms: float | None,
    criterion: str,
    marker: ArrayLike,
    sockets: ArrayLike | None,
    planes: ArrayLike | None,
    known_distances: bool,
    distance_std: float,
    volume: WorkingVolume | None,
    margin: float,
    pool_size: int,
    holdout_size: int,
    collisions: bool,
    srdf: str | None,
    start: ArrayLike | None,
    exchange: bool,
    rng: np.random.Generator | int | None,
) -> CampaignPlan:
    from kalibrot_pin.urdf import URDFChain

    chain = robot if isinstance(robot, URDFChain) else None
    model = robot.model if isinstance(robot, URDFChain) else robot
    if not isinstance(model, DHModel):
        raise PlanningError(f"`robot` must be a URDFChain or a DHModel, got {type(robot).__name__}")
    if measure not in MEASURES:
        raise PlanningError(f"unknown measurement type {measure!r}; expected one of {MEASURES}")
    if criterion not in CRITERIA:
        raise PlanningError(f"unknown criterion {criterion!r}; expected one of {CRITERIA}")
    for name, value in (
        ("noise", noise),
        ("orientation_noise", orientation_noise),
        ("distance_std", distance_std),
    ):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise PlanningError(f"{name}: expected a number > 0, got {value!r}")
    if count is None and target_rms is None:
        raise PlanningError("give the number of configurations (count) or a target accuracy")
    if count is not None and not (isinstance(count, int | np.integer) and count >= 1):
        raise PlanningError(f"count: expected an integer >= 1, got {count!r}")
    if target_rms is not None and not (math.isfinite(target_rms) and target_rms > 0):
        raise PlanningError(f"target accuracy: expected a number > 0 [m], got {target_rms!r}")
    for name, value in (("pool size", pool_size), ("held-out pool size", holdout_size)):
        if not (isinstance(value, int | np.integer) and value >= 10):
            raise PlanningError(f"{name}: expected an integer >= 10, got {value!r}")
    mk = np.asarray(marker, dtype=float).reshape(-1)
    if mk.shape != (3,) or not np.all(np.isfinite(mk)):
        raise PlanningError(f"marker: expected 3 finite numbers [m], got {marker!r}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    t0 = time.perf_counter()
    limits = planning_limits(model, margin)
    collision = SelfCollision(chain if collisions else None, srdf)
    notes = [collision.note if collisions else "self-collision not checked (asked not to)"]
    notes.append(
        f"joint limits less {100 * margin:.3g} % of each range"
        + (
            " (continuous joints: [-pi, pi])"
            if model.joint_limits is None or not np.all(np.isfinite(model.joint_limits))
            else ""
        )  # fmt: skip
    )
    if volume is not None:
        notes.append(f"marker within the working volume: {volume.describe()}")

    # the working volume (free-space candidates, held-out pool)
    free_n = pool_size if measure in ("points", "pose") else holdout_size
    volume_pool = free_pool(
        model, free_n, limits, gen, marker=mk, volume=volume, collision=collision
    )
    reach = marker_positions(model, volume_pool.q, mk)
    targets = _targets(measure, model, sockets, planes, reach)
    if measure == "fixed-points":
        pool = _socket_pool(model, targets, pool_size, limits, gen, mk, collision)
        where = ", ".join(f"{k} at {np.round(v, 4).tolist()} m" for k, v in targets.items())
        notes.append(f"fixed points (world frame): {where}")
        if len(targets) > 1:
            notes.append(
                "the distances between the sockets are "
                + (
                    f"known to {distance_std * 1e3:.3g} mm (they fix the scale)"
                    if known_distances
                    else "unknown"
                )
            )
    elif measure == "plane":
        pool = _plane_pool(
            model, targets, pool_size, limits, gen, mk, collision, volume_pool.q, reach
        )
        where = ", ".join(f"{k} {np.round(v, 4).tolist()}" for k, v in targets.items())
        notes.append(f"planes (n_x, n_y, n_z, d) in the world frame: {where}")
    else:
        pool = volume_pool
    if pool.size == 0:
        raise PlanningError(
            f"no configuration puts the marker on the plane ({_rejections(pool)}); move the "
            "plane within reach"
        )
    if measure not in ("points", "pose"):
        notes.append(f"held-out pool: {volume_pool.size} configurations of the working volume")

    t1 = time.perf_counter()
    setup = _setup(
        model,
        measure,
        mk,
        float(noise),
        float(orientation_noise),
        targets,
        known_distances,
        float(distance_std),
    )
    names = setup.problem.parameter_names
    est_names = [names[c] for c in setup.columns]
    J = candidate_rows(setup, pool)  # (M, r, p_est), weighted
    M, r, p_est = J.shape
    Jf = J.reshape(M * r, p_est)
    H_pool = Jf.T @ Jf + setup.prior
    pref = _preference(setup, H_pool)
    bp = base_parameters(
        H_pool, est_names, normal=True, rank_tol=setup.problem.rank_tol, preference=pref
    )
    S = np.flatnonzero(bp.independent)
    p = S.size
    if p == 0:
        raise PlanningError(f"the {measure} measurements identify no parameter of this robot")
    H_hold, H_rot = _holdout_information(setup, volume_pool.q, mk)
    t2 = time.perf_counter()
    has_distance = any(m.kind == "distance" for m in setup.problem.measurements)
    n_hold = volume_pool.size
    diag = np.diag(H_pool)[S] / M
    scale = 1.0 / np.sqrt(np.where(diag > 0, diag, 1.0))
    Js = J[:, :, S] * scale[None, None, :]
    prior_s = setup.prior[np.ix_(S, S)] * np.outer(scale, scale)
    hold_s = H_hold[np.ix_(S, S)] * np.outer(scale, scale)
    prior_rank = int(np.linalg.matrix_rank(prior_s)) if np.any(prior_s) else 0
    needed = math.ceil(max(p - prior_rank, 0) / r)
    sigma_pos = float(noise)
    noise_floor2 = 3.0 * sigma_pos**2 if measure in ("points", "pose") else 0.0

    def total(model_mse: float) -> float:
        return math.sqrt(noise_floor2 + max(model_mse, 0.0))

    if count is not None and count < needed:
        raise PlanningError(
            f"count {count}: {count} configurations give {count * r} equations for {p} "
            f"identifiable parameters; plan at least {needed} configurations"
        )
    if count is not None and count > M:
        raise PlanningError(
            f"count {count}: only {M} candidate configurations qualify; reduce the count or "
            "enlarge the pool"
        )
    if target_rms is not None:
        if noise_floor2 and target_rms <= math.sqrt(noise_floor2):
            raise PlanningError(
                f"target accuracy {target_rms:.6g} m is not above the noise floor sqrt(3) * "
                f"noise = {math.sqrt(noise_floor2):.6g} m of held-out measurements"
            )
        most = count if count is not None else min(M, max(20 * p // r, needed + 1))
        trial = greedy_design(
            Js,
            most,
            criterion=criterion,
            prior=prior_s,
            exchange=False,
            monitor=lambda A: float(np.sum(A * hold_s)) / n_hold,
        )
        reached = np.flatnonzero(
            (np.arange(1, most + 1) >= needed)
            & (np.array([total(v) for v in trial.monitor]) <= target_rms)
        )
        if reached.size == 0:
            best = total(float(trial.monitor[-1]))
            raise PlanningError(
                f"target accuracy {target_rms:.6g} m is not reached with {most} configurations "
                f"(predicted {best:.6g} m); raise the count or the target"
            )
        count = int(reached[0]) + 1
    assert count is not None
    design = greedy_design(Js, count, criterion=criterion, prior=prior_s, exchange=exchange)
    chosen = design.selected
    t3 = time.perf_counter()

    def model_mse(idx: IntArray) -> float:
        Jd = Js[idx].reshape(-1, p)
        info = Jd.T @ Jd + prior_s
        try:
            L = np.linalg.cholesky(info)
        except np.linalg.LinAlgError:
            return math.inf
        Linv = np.linalg.solve(L, np.eye(p))
        C = Linv.T @ Linv
        return float(np.sum(C * hold_s)) / n_hold

    mse = model_mse(chosen)
    rand = [model_mse(np.sort(gen.choice(M, count, replace=False))) for _ in range(RANDOM_DRAWS)]
    random_rms = math.sqrt(float(np.mean(rand))) if np.all(np.isfinite(rand)) else math.inf
    orient_rms = None
    if H_rot is not None:
        Jd = Js[chosen].reshape(-1, p)
        C = np.linalg.inv(Jd.T @ Jd + prior_s)
        rot_s = H_rot[np.ix_(S, S)] * np.outer(scale, scale)
        orient_rms = math.sqrt(
            3.0 * float(orientation_noise) ** 2 + float(np.sum(C * rot_s)) / n_hold
        )
    H_design = J[chosen].reshape(-1, p_est)
    H_design = H_design.T @ H_design + setup.prior
    bp_design = base_parameters(
        H_design,
        est_names,
        normal=True,
        rank_tol=setup.problem.rank_tol,
        preference=_preference(setup, H_design),
    )
    obs_idx = observability_indices(H_design[np.ix_(S, S)], normal=True)

    # the tour
    q_sel = pool.q[chosen]
    lab_sel = [pool.labels[i] for i in chosen]
    q0 = np.zeros(model.n_joints) if start is None else np.asarray(start, dtype=float).reshape(-1)
    if q0.shape != (model.n_joints,) or not np.all(np.isfinite(q0)):
        raise PlanningError(f"start: expected {model.n_joints} finite joint values, got {start!r}")
    if start is None:
        q0 = np.clip(q0, limits[:, 0], limits[:, 1])
    order = _tour(q_sel, lab_sel, q0)
    q_tour = q_sel[order]
    plan = CampaignPlan(
        q=q_tour,
        joint_names=tuple(model.joint_names),
        labels=tuple(lab_sel[i] for i in order),
        measure=measure,
        criterion=criterion,
        criterion_value=design.value,
        criterion_history=design.history,
        observability=obs_idx,
        noise=float(noise),
        orientation_noise=float(orientation_noise) if measure == "pose" else None,
        predicted_model_rms=math.sqrt(mse) if math.isfinite(mse) else math.inf,
        predicted_rms=total(mse) if noise_floor2 else None,
        predicted_orientation_rms=orient_rms,
        alignment=None if noise_floor2 else ("rigid" if has_distance else "similarity"),
        random_model_rms=random_rms,
        identifiable=tuple(est_names[j] for j in S),
        unidentifiable=bp_design.dependent_names,
        gauge=dict(setup.problem.gauge),
        rank=bp_design.rank,
        candidates=pool.counts(),
        notes=tuple(notes),
        start=q0,
        travel=path_length(q_tour, q0),
        travel_unordered=path_length(q_sel, q0),
        targets=targets,
        timings={
            "candidates": t1 - t0,
            "jacobians": t2 - t1,
            "selection": t3 - t2,
            "prediction": time.perf_counter() - t3,
            "total": time.perf_counter() - t0,
        },
    )
    logger.info(
        "planned %d of %d candidates (%s-optimal): predicted model RMS %.4g m",
        count,
        M,
        criterion,
        plan.predicted_model_rms,
    )
    return plan


def _preference(setup: _Setup, H: FloatArray) -> FloatArray:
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


def _tour(q: FloatArray, labels: Sequence[str], start: FloatArray) -> IntArray:
    """Visiting order: a tour per fixed point / plane (nearest group first), else one tour."""
    groups = list(dict.fromkeys(labels))
    if len(groups) <= 1:
        return visiting_order(q, start)
    lab = np.array(labels)
    out: list[int] = []
    here = start
    left = list(groups)
    while left:
        dist = [np.abs(q[lab == g] - here).sum(axis=1).min() for g in left]
        g = left.pop(int(np.argmin(dist)))
        idx = np.flatnonzero(lab == g)
        sub = idx[visiting_order(q[idx], here)]
        out += sub.tolist()
        here = q[sub[-1]]
    return np.array(out, dtype=np.int64)


__all__ = [
    "DEFAULT_HOLDOUT",
    "DEFAULT_MARGIN",
    "DEFAULT_MARKER",
    "DEFAULT_NOISE",
    "DEFAULT_ORIENTATION_NOISE",
    "DEFAULT_POOL",
    "MEASURES",
    "CampaignPlan",
    "plan_campaign",
]

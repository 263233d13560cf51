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
    planning_limits,
)
from kalibrot_pin.analysis._design import (
    CRITERIA,
    Design,
    greedy_design,
    path_length,
    visiting_order,
)
from kalibrot_pin.analysis._information import (
    Setup,
    calibration_setup,
    candidate_rows,
    holdout_information,
    preference,
)
from kalibrot_pin.analysis._targets import plan_targets, plane_pool, rejections, socket_pool
from kalibrot_pin.analysis.identifiability import (
    BaseParameters,
    ObservabilityIndices,
    base_parameters,
    observability_indices,
)
from kalibrot_pin.exceptions import PlanningError
from kalibrot_pin.model import DHModel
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
RANDOM_DRAWS = 5
"""Random designs from the pool whose predicted accuracy is reported beside the plan's."""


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
        marker: The marker (ball, probe tip) the plan assumed, (3,) [m] in the tip frame.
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
    marker: FloatArray = field(default_factory=lambda: np.array(DEFAULT_MARKER))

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
            "marker": np.asarray(self.marker, dtype=float).tolist(),
            "timings": dict(self.timings),
        }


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
        request = _request(
            robot, count, measure, noise, orientation_noise, target_rms, criterion, marker,
            sockets, planes, known_distances, distance_std, volume, margin, pool_size, holdout_size,
            collisions, srdf, start, exchange,
        )  # fmt: skip
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        return _plan(request, gen)


def _plan(request: _Request, gen: np.random.Generator) -> CampaignPlan:
    """The phases of a plan: candidates, their information, the design, its prediction, the tour."""
    t0 = time.perf_counter()
    candidates = _candidates(request, gen)
    t1 = time.perf_counter()
    info = _information(request, candidates)
    t2 = time.perf_counter()
    count = _design_size(request, info)
    design = greedy_design(
        info.Js, count, criterion=request.criterion, prior=info.prior_s, exchange=request.exchange
    )
    t3 = time.perf_counter()
    prediction = _prediction(request, info, design.selected, gen)
    tour = _visit(request, candidates, design.selected)
    timings = {
        "candidates": t1 - t0,
        "jacobians": t2 - t1,
        "selection": t3 - t2,
        "prediction": time.perf_counter() - t3,
        "total": time.perf_counter() - t0,
    }
    plan = _campaign_plan(request, candidates, info, design, prediction, tour, timings)
    logger.info(
        "planned %d of %d candidates (%s-optimal): predicted model RMS %.4g m",
        count,
        info.Js.shape[0],
        request.criterion,
        plan.predicted_model_rms,
    )
    return plan


# --------------------------------------------------------------------------- the options
@dataclass(frozen=True, eq=False)
class _Request:
    """The checked options of :func:`plan_campaign` (see there; noises as floats [m, rad])."""

    model: DHModel
    chain: URDFChain | None
    measure: str
    criterion: str
    count: int | None
    target_rms: float | None
    noise: float
    orientation_noise: float
    distance_std: float
    marker: FloatArray
    sockets: ArrayLike | None
    planes: ArrayLike | None
    known_distances: bool
    volume: WorkingVolume | None
    margin: float
    pool_size: int
    holdout_size: int
    collisions: bool
    srdf: str | None
    start: ArrayLike | None
    exchange: bool

    @property
    def free_space(self) -> bool:
        """Whether the candidates are configurations of the working volume (points, poses)."""
        return self.measure in ("points", "pose")


def _request(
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
) -> _Request:
    """Check the options of :func:`plan_campaign`, in the order its errors are raised."""
    model, chain = _robot(robot)
    if measure not in MEASURES:
        raise PlanningError(f"unknown measurement type {measure!r}; expected one of {MEASURES}")
    if criterion not in CRITERIA:
        raise PlanningError(f"unknown criterion {criterion!r}; expected one of {CRITERIA}")
    _check_positive(
        ("noise", noise), ("orientation_noise", orientation_noise), ("distance_std", distance_std)
    )
    _check_size(count, target_rms)
    _check_pools(("pool size", pool_size), ("held-out pool size", holdout_size))
    return _Request(
        model=model,
        chain=chain,
        measure=measure,
        criterion=criterion,
        count=count,
        target_rms=target_rms,
        noise=float(noise),
        orientation_noise=float(orientation_noise),
        distance_std=float(distance_std),
        marker=_marker(marker),
        sockets=sockets,
        planes=planes,
        known_distances=known_distances,
        volume=volume,
        margin=margin,
        pool_size=pool_size,
        holdout_size=holdout_size,
        collisions=collisions,
        srdf=srdf,
        start=start,
        exchange=exchange,
    )


def _robot(robot: DHModel | URDFChain) -> tuple[DHModel, URDFChain | None]:
    """The nominal model, and the URDF chain (its collision geometry) if there is one."""
    from kalibrot_pin.urdf import URDFChain

    chain = robot if isinstance(robot, URDFChain) else None
    model = robot.model if isinstance(robot, URDFChain) else robot
    if not isinstance(model, DHModel):
        raise PlanningError(f"`robot` must be a URDFChain or a DHModel, got {type(robot).__name__}")
    return model, chain


def _check_positive(*named: tuple[str, float]) -> None:
    for name, value in named:
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise PlanningError(f"{name}: expected a number > 0, got {value!r}")


def _check_size(count: int | None, target_rms: float | None) -> None:
    """A count of configurations (an integer >= 1), a target accuracy (> 0 [m]), or both."""
    if count is None and target_rms is None:
        raise PlanningError("give the number of configurations (count) or a target accuracy")
    if count is not None and not (isinstance(count, int | np.integer) and count >= 1):
        raise PlanningError(f"count: expected an integer >= 1, got {count!r}")
    if target_rms is not None and not (math.isfinite(target_rms) and target_rms > 0):
        raise PlanningError(f"target accuracy: expected a number > 0 [m], got {target_rms!r}")


def _check_pools(*named: tuple[str, int]) -> None:
    for name, value in named:
        if not (isinstance(value, int | np.integer) and value >= 10):
            raise PlanningError(f"{name}: expected an integer >= 10, got {value!r}")


def _marker(marker: ArrayLike) -> FloatArray:
    mk = np.asarray(marker, dtype=float).reshape(-1)
    if mk.shape != (3,) or not np.all(np.isfinite(mk)):
        raise PlanningError(f"marker: expected 3 finite numbers [m], got {marker!r}")
    return mk


# --------------------------------------------------------------------------- the candidates
@dataclass(frozen=True, eq=False)
class _Candidates:
    """The candidate pool, the held-out pool of the working volume, and what the plan notes.

    Attributes:
        limits: The joint limits less the margin (n, 2).
        volume: Configurations of the working volume: the candidates of points and poses,
            the held-out pool of every type.
        pool: The candidates.
        targets: Fixed points or planes (label -> value), world frame.
        notes: What the plan checked or assumed.
    """

    limits: FloatArray
    volume: CandidatePool
    pool: CandidatePool
    targets: dict[str, FloatArray]
    notes: list[str]


def _candidates(request: _Request, gen: np.random.Generator) -> _Candidates:
    """The working volume, the targets within its reach, and the candidates that touch them.

    Raises:
        PlanningError: No feasible candidate.
    """
    model, mk = request.model, request.marker
    limits = planning_limits(model, request.margin)
    collision = SelfCollision(request.chain if request.collisions else None, request.srdf)
    notes = _feasibility_notes(request, collision)
    free_n = request.pool_size if request.free_space else request.holdout_size
    volume_pool = free_pool(
        model, free_n, limits, gen, marker=mk, volume=request.volume, collision=collision
    )
    reach = marker_positions(model, volume_pool.q, mk)
    targets = plan_targets(request.measure, model, request.sockets, request.planes, reach)
    if request.measure == "fixed-points":
        pool = socket_pool(model, targets, request.pool_size, limits, gen, mk, collision)
        notes += _socket_notes(request, targets)
    elif request.measure == "plane":
        pool = plane_pool(
            model, targets, request.pool_size, limits, gen, mk, collision, volume_pool.q, reach
        )
        where = ", ".join(f"{k} {np.round(v, 4).tolist()}" for k, v in targets.items())
        notes.append(f"planes (n_x, n_y, n_z, d) in the world frame: {where}")
    else:
        pool = volume_pool
    if pool.size == 0:
        raise PlanningError(
            f"no configuration puts the marker on the plane ({rejections(pool)}); move the "
            "plane within reach"
        )
    if not request.free_space:
        notes.append(f"held-out pool: {volume_pool.size} configurations of the working volume")
    return _Candidates(limits, volume_pool, pool, targets, notes)


def _feasibility_notes(request: _Request, collision: SelfCollision) -> list[str]:
    """The notes on self-collision, the joint limits and the working volume."""
    model = request.model
    notes = [collision.note if request.collisions else "self-collision not checked (asked not to)"]
    notes.append(
        f"joint limits less {100 * request.margin:.3g} % of each range"
        + (
            " (continuous joints: [-pi, pi])"
            if model.joint_limits is None or not np.all(np.isfinite(model.joint_limits))
            else ""
        )  # fmt: skip
    )
    notes.append(_assumption_note(request))
    if request.volume is not None:
        notes.append(f"marker within the working volume: {request.volume.describe()}")
    return notes


def _assumption_note(request: _Request) -> str:
    """What the plan assumed of the marker, the sensor and the line of sight."""
    mk = ", ".join(f"{v:.4g}" for v in request.marker)
    what = {"points": "marker", "pose": "marker", "fixed-points": "ball centre"}.get(
        request.measure, "probe tip"
    )
    note = f"assumed: the {what} at {mk} m in the tip frame"
    if request.measure not in ("points", "pose"):
        return note
    note += "; the sensor's pose is estimated by the calibration (the plan does not need it)"
    if request.volume is not None and request.volume.kind == "cone":
        return note + (
            "; line of sight: the marker inside the sensor's cone (the robot's own links "
            "between them are not checked)"
        )
    return note + "; line of sight to the sensor not checked (--cone checks a field of view)"


def _socket_notes(request: _Request, targets: dict[str, FloatArray]) -> list[str]:
    """Where the fixed points are, and whether the distances between them are known."""
    where = ", ".join(f"{k} at {np.round(v, 4).tolist()} m" for k, v in targets.items())
    notes = [f"fixed points (world frame): {where}"]
    if len(targets) > 1:
        known = f"known to {request.distance_std * 1e3:.3g} mm (they fix the scale)"
        notes.append(
            "the distances between the sockets are "
            + (known if request.known_distances else "unknown")
        )
    return notes


# --------------------------------------------------------------------------- the information
@dataclass(frozen=True, eq=False)
class _Information:
    """The candidates' information over the identifiable parameters, column-scaled.

    Attributes:
        setup: The calibration planned for.
        names: The estimated parameters (p_est,).
        J: Weighted Jacobian rows (M, r, p_est) of every candidate.
        S: The identifiable subset (p,), indices into ``names``.
        scale: Column scaling (p,) of the identifiable parameters (per-candidate unit
            diagonal on average).
        Js: Scaled rows (M, r, p) of the identifiable parameters.
        prior_s: Scaled information every design holds (p, p).
        hold_s: Scaled information of the held-out positions (p, p).
        H_rot: Unscaled information of the held-out orientations (p_est, p_est), or None.
        n_hold: Size H of the held-out pool.
        needed: Fewest configurations whose equations can identify the subset.
        noise_floor2: Mean squared test noise ``3 sigma^2`` [m^2] of a held-out position
            measured by the sensor (0 for fixed points and planes: not measured so).
    """

    setup: Setup
    names: list[str]
    J: FloatArray
    S: IntArray
    scale: FloatArray
    Js: FloatArray
    prior_s: FloatArray
    hold_s: FloatArray
    H_rot: FloatArray | None
    n_hold: int
    needed: int
    noise_floor2: float

    def total(self, model_mse: float) -> float:
        """Predicted held-out RMS [m] of a model mean squared error [m^2], test noise added."""
        return math.sqrt(self.noise_floor2 + max(model_mse, 0.0))

    def model_mse(self, idx: IntArray) -> float:
        """The model's mean squared error [m^2] over the held-out pool of the design ``idx``."""
        p = self.S.size
        Jd = self.Js[idx].reshape(-1, p)
        info = Jd.T @ Jd + self.prior_s
        try:
            L = np.linalg.cholesky(info)
        except np.linalg.LinAlgError:
            return math.inf
        Linv = np.linalg.solve(L, np.eye(p))
        C = Linv.T @ Linv
        return float(np.sum(C * self.hold_s)) / self.n_hold


def _information(request: _Request, candidates: _Candidates) -> _Information:
    """The calibration's information per candidate, its identifiable subset, the held-out pool.

    Raises:
        PlanningError: The measurements identify no parameter.
    """
    setup = calibration_setup(
        request.model,
        request.measure,
        request.marker,
        request.noise,
        request.orientation_noise,
        candidates.targets,
        request.known_distances,
        request.distance_std,
    )
    names = setup.problem.parameter_names
    est_names = [names[c] for c in setup.columns]
    J = candidate_rows(setup, candidates.pool)  # (M, r, p_est), weighted
    M, r, p_est = J.shape
    Jf = J.reshape(M * r, p_est)
    H_pool = Jf.T @ Jf + setup.prior
    S = _identifiable_subset(setup, H_pool, est_names, request.measure)
    H_hold, H_rot = holdout_information(setup, candidates.volume.q, request.marker)
    diag = np.diag(H_pool)[S] / M
    scale = 1.0 / np.sqrt(np.where(diag > 0, diag, 1.0))
    outer = np.outer(scale, scale)
    prior_s = setup.prior[np.ix_(S, S)] * outer
    prior_rank = int(np.linalg.matrix_rank(prior_s)) if np.any(prior_s) else 0
    return _Information(
        setup=setup,
        names=est_names,
        J=J,
        S=S,
        scale=scale,
        Js=J[:, :, S] * scale[None, None, :],
        prior_s=prior_s,
        hold_s=H_hold[np.ix_(S, S)] * outer,
        H_rot=H_rot,
        n_hold=candidates.volume.size,
        needed=math.ceil(max(S.size - prior_rank, 0) / r),
        noise_floor2=3.0 * request.noise**2 if request.free_space else 0.0,
    )


def _identifiable_subset(setup: Setup, H: FloatArray, names: list[str], measure: str) -> IntArray:
    """The pivoted-QR identifiable subset of the whole pool's information ``H``.

    Raises:
        PlanningError: It is empty.
    """
    bp = base_parameters(
        H, names, normal=True, rank_tol=setup.problem.rank_tol, preference=preference(setup, H)
    )
    S = np.flatnonzero(bp.independent)
    if S.size == 0:
        raise PlanningError(f"the {measure} measurements identify no parameter of this robot")
    return S


# --------------------------------------------------------------------------- the design size
def _design_size(request: _Request, info: _Information) -> int:
    """The number of configurations: the count asked for, or the fewest reaching the target.

    Raises:
        PlanningError: Too few configurations for the identifiable subset, more than the
            candidates, or a target accuracy that cannot be reached.
    """
    count = request.count
    M, r, p = info.Js.shape
    if count is not None and count < info.needed:
        raise PlanningError(
            f"count {count}: {count} configurations give {count * r} equations for {p} "
            f"identifiable parameters; plan at least {info.needed} configurations"
        )
    if count is not None and count > M:
        raise PlanningError(
            f"count {count}: only {M} candidate configurations qualify; reduce the count or "
            "enlarge the pool"
        )
    if request.target_rms is not None:
        count = _count_for_target(request, info, request.target_rms)
    assert count is not None
    return count


def _count_for_target(request: _Request, info: _Information, target_rms: float) -> int:
    """The fewest configurations of the greedy (no exchange) predicted to reach ``target_rms``."""
    floor = math.sqrt(info.noise_floor2)
    if info.noise_floor2 and target_rms <= floor:
        raise PlanningError(
            f"target accuracy {target_rms:.6g} m is not above the noise floor sqrt(3) * "
            f"noise = {floor:.6g} m of held-out measurements"
        )
    M, r, p = info.Js.shape
    count = request.count
    most = count if count is not None else min(M, max(20 * p // r, info.needed + 1))
    trial = greedy_design(
        info.Js,
        most,
        criterion=request.criterion,
        prior=info.prior_s,
        exchange=False,
        monitor=lambda A: float(np.sum(A * info.hold_s)) / info.n_hold,
    )
    reached = np.flatnonzero(
        (np.arange(1, most + 1) >= info.needed)
        & (np.array([info.total(v) for v in trial.monitor]) <= target_rms)
    )
    if reached.size == 0:
        best = info.total(float(trial.monitor[-1]))
        raise PlanningError(
            f"target accuracy {target_rms:.6g} m is not reached with {most} configurations "
            f"(predicted {best:.6g} m); raise the count or the target"
        )
    return int(reached[0]) + 1


# --------------------------------------------------------------------------- the prediction
@dataclass(frozen=True, eq=False)
class _Prediction:
    """The design's predicted accuracy and what it identifies.

    Attributes:
        mse: The model's mean squared position error [m^2] over the held-out pool.
        random_rms: The model's RMS error [m] of random designs of the same size.
        orientation_rms: Held-out orientation RMS [rad] against noisy measurements, or None.
        base: The design's base parameters over the estimated parameters.
        observability: Observability indices over the identifiable subset.
    """

    mse: float
    random_rms: float
    orientation_rms: float | None
    base: BaseParameters
    observability: ObservabilityIndices


def _prediction(
    request: _Request, info: _Information, chosen: IntArray, gen: np.random.Generator
) -> _Prediction:
    """The design's predicted accuracy, that of random designs, its rank and observability."""
    M = info.Js.shape[0]
    count = chosen.size
    mse = info.model_mse(chosen)
    rand = [
        info.model_mse(np.sort(gen.choice(M, count, replace=False))) for _ in range(RANDOM_DRAWS)
    ]
    H_design = info.J[chosen].reshape(-1, info.J.shape[2])
    H_design = H_design.T @ H_design + info.setup.prior
    base = base_parameters(
        H_design,
        info.names,
        normal=True,
        rank_tol=info.setup.problem.rank_tol,
        preference=preference(info.setup, H_design),
    )
    return _Prediction(
        mse=mse,
        random_rms=math.sqrt(float(np.mean(rand))) if np.all(np.isfinite(rand)) else math.inf,
        orientation_rms=_orientation_rms(request, info, chosen),
        base=base,
        observability=observability_indices(H_design[np.ix_(info.S, info.S)], normal=True),
    )


def _orientation_rms(request: _Request, info: _Information, chosen: IntArray) -> float | None:
    """Predicted held-out orientation RMS [rad] against noisy measurements (poses), or None."""
    if info.H_rot is None:
        return None
    Jd = info.Js[chosen].reshape(-1, info.S.size)
    C = np.linalg.inv(Jd.T @ Jd + info.prior_s)
    rot_s = info.H_rot[np.ix_(info.S, info.S)] * np.outer(info.scale, info.scale)
    return math.sqrt(3.0 * request.orientation_noise**2 + float(np.sum(C * rot_s)) / info.n_hold)


# --------------------------------------------------------------------------- the tour
@dataclass(frozen=True, eq=False)
class _Tour:
    """The design in visiting order.

    Attributes:
        start: The configuration (n,) the tour starts from.
        q: The chosen configurations (N, n), in the order chosen.
        labels: Their fixed points or planes, in the order chosen.
        order: The visiting order (N,), indices into ``q``.
    """

    start: FloatArray
    q: FloatArray
    labels: list[str]
    order: IntArray


def _visit(request: _Request, candidates: _Candidates, chosen: IntArray) -> _Tour:
    """The visiting order of the chosen candidates from the start.

    Raises:
        PlanningError: A start that is not n finite joint values.
    """
    model, start, limits = request.model, request.start, candidates.limits
    q_sel = candidates.pool.q[chosen]
    lab_sel = [candidates.pool.labels[i] for i in chosen]
    q0 = np.zeros(model.n_joints) if start is None else np.asarray(start, dtype=float).reshape(-1)
    if q0.shape != (model.n_joints,) or not np.all(np.isfinite(q0)):
        raise PlanningError(f"start: expected {model.n_joints} finite joint values, got {start!r}")
    if start is None:
        q0 = np.clip(q0, limits[:, 0], limits[:, 1])
    return _Tour(q0, q_sel, lab_sel, _tour(q_sel, lab_sel, q0))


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


# --------------------------------------------------------------------------- the result
def _campaign_plan(
    request: _Request,
    candidates: _Candidates,
    info: _Information,
    design: Design,
    prediction: _Prediction,
    tour: _Tour,
    timings: dict[str, float],
) -> CampaignPlan:
    """The :class:`CampaignPlan` of the phases' results."""
    mse, floor2 = prediction.mse, info.noise_floor2
    has_distance = any(m.kind == "distance" for m in info.setup.problem.measurements)
    q_tour = tour.q[tour.order]
    return CampaignPlan(
        q=q_tour,
        joint_names=tuple(request.model.joint_names),
        labels=tuple(tour.labels[i] for i in tour.order),
        measure=request.measure,
        criterion=request.criterion,
        criterion_value=design.value,
        criterion_history=design.history,
        observability=prediction.observability,
        noise=request.noise,
        orientation_noise=request.orientation_noise if request.measure == "pose" else None,
        predicted_model_rms=math.sqrt(mse) if math.isfinite(mse) else math.inf,
        predicted_rms=info.total(mse) if floor2 else None,
        predicted_orientation_rms=prediction.orientation_rms,
        alignment=None if floor2 else ("rigid" if has_distance else "similarity"),
        random_model_rms=prediction.random_rms,
        identifiable=tuple(info.names[j] for j in info.S),
        unidentifiable=prediction.base.dependent_names,
        gauge=dict(info.setup.problem.gauge),
        rank=prediction.base.rank,
        candidates=candidates.pool.counts(),
        notes=tuple(candidates.notes),
        start=tour.start,
        travel=path_length(q_tour, tour.start),
        travel_unordered=path_length(tour.q, tour.start),
        targets=candidates.targets,
        timings=timings,
        marker=np.array(request.marker, dtype=float),
    )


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

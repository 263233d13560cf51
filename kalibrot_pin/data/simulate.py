"""Calibration data from a known model: joint trajectories, simulated sensors, paper cases.

* :func:`paper_configurations`: the joint trajectories of the Kalibrot paper (IROS 2021),
  51 samples of a sinusoid per non-empty subset of moving joints;
* :func:`random_configurations`: uniform samples within joint limits;
* :func:`simulate_measurements`: what a position / pose sensor would read for a model
  (measurement frame, markers on the tool, Gaussian noise), as a
  :class:`~kalibrot_pin.data.measurements.MeasurementSet`;
* :func:`simulate_fixed_points`: a ball-in-socket campaign (groups of configurations that put
  a marker at one point, by inverse kinematics of the model);
* :func:`simulate_plane_contacts`: contacts of a probe with a plane;
* :func:`perturb_model`: a "true" robot a little off a nominal model;
* :func:`paper_3r`, :func:`paper_stanford`, :func:`paper_kuka`: the paper's simulated test
  cases (true and initial DH tables, bounds, estimated parameters, components used).

Frames: ``T_sensor_world`` (``measurement_frame``) maps world (robot base) coordinates to
sensor coordinates; a marker is given in the tool frame. Units are metres and radians.

The paper's protocol and cases (:func:`paper_configurations`, :data:`COMPONENTS`,
:class:`PaperCase` and the three cases) are defined in :mod:`kalibrot_pin.data.paper` and
re-exported here.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.data.measurements import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, ModelError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel, as_configurations, forward_kinematics

__all__ = [
    "IK_TOLERANCE",
    "perturb_model",
    "random_configurations",
    "reach_points",
    "simulate_fixed_points",
    "simulate_measurements",
    "simulate_plane_contacts",
]

FloatArray = NDArray[np.float64]
DEFAULT_REVOLUTE_RANGE = (-math.pi, math.pi)
DEFAULT_PRISMATIC_RANGE = (0.0, 0.5)


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


# --------------------------------------------------------------------------- configurations
def _given_limits(value: ArrayLike) -> FloatArray:
    """Joint limits (n, 2) given as numbers: finite, at least one joint."""
    try:
        lim = np.array(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"joint limits must be numeric (n, 2), got {value!r}") from err
    if lim.ndim != 2 or lim.shape[1] != 2 or lim.shape[0] < 1:
        raise DatasetError(f"joint limits must have shape (n, 2), got {lim.shape}")
    if not np.all(np.isfinite(lim)):
        raise DatasetError("joint limits must be finite")
    return lim


def random_configurations(
    model_or_limits: DHModel | ArrayLike,
    m: int,
    rng: np.random.Generator | int | None = None,
) -> FloatArray:
    """Configurations drawn uniformly within joint limits.

    Args:
        model_or_limits: A :class:`DHModel` (its ``joint_limits``, or the defaults: revolute
            [-pi, pi] rad, prismatic [0, 0.5] m; infinite limits also get the defaults) or
            limits of shape (n, 2) [rad or m].
        m: Number of configurations.
        rng: Random generator or seed.

    Returns:
        Joint values, shape (m, n).

    Raises:
        DatasetError: Bad limits (shape, NaN, lower > upper) or ``m < 1``.
    """
    if not isinstance(m, int | np.integer) or m < 1:
        raise DatasetError(f"`m` must be a positive integer, got {m!r}")
    if isinstance(model_or_limits, DHModel):
        lim = _limits(model_or_limits)
    else:
        lim = _given_limits(model_or_limits)
    if np.any(lim[:, 0] > lim[:, 1]):
        i = int(np.flatnonzero(lim[:, 0] > lim[:, 1])[0])
        raise DatasetError(f"joint {i + 1}: lower limit {lim[i, 0]} above upper limit {lim[i, 1]}")
    u = _rng(rng).random((m, lim.shape[0]))
    return lim[:, 0] + u * (lim[:, 1] - lim[:, 0])


# --------------------------------------------------------------------------- measurements
def _is_rigid(T: FloatArray) -> bool:
    """Whether a (4, 4) matrix is a finite rigid transform (rotation to 1e-6, det > 0)."""
    R = T[:3, :3]
    return bool(
        np.all(np.isfinite(T))
        and np.allclose(T[3], [0, 0, 0, 1])
        and np.abs(R.T @ R - np.eye(3)).max() <= 1e-6
        and np.linalg.det(R) >= 0
    )


def _marker_pose(k: int, marker: ArrayLike) -> FloatArray:
    """Pose (4, 4) in the tool frame of marker ``k``, a point (3,) or a pose (4, 4)."""
    try:
        arr = np.array(marker, dtype=float)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"`markers[{k}]` must be numeric, got {marker!r}") from err
    if arr.shape == (3,):
        T = np.eye(4)
        T[:3, 3] = arr
    elif arr.shape == (4, 4):
        if not _is_rigid(arr):
            raise DatasetError(f"`markers[{k}]` is not a rigid transform")
        T = arr
    else:
        raise DatasetError(f"`markers[{k}]` must be a point (3,) or a pose (4, 4), got {arr.shape}")
    if not np.all(np.isfinite(T)):
        raise DatasetError(f"`markers[{k}]` must be finite")
    return T


def _marker_poses(markers: Sequence[ArrayLike] | None) -> FloatArray:
    if markers is None:
        return np.eye(4)[None]
    if len(markers) == 0:
        raise DatasetError("`markers` must hold at least one marker (or be None)")
    out = np.empty((len(markers), 4, 4))
    for k, mk in enumerate(markers):
        out[k] = _marker_pose(k, mk)
    return out


def _frame(T: ArrayLike | None, name: str) -> FloatArray:
    if T is None:
        return np.eye(4)
    try:
        arr = np.array(T, dtype=float)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"`{name}` must be a numeric (4, 4) transform") from err
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise DatasetError(f"`{name}` must be a finite (4, 4) transform, got shape {arr.shape}")
    if not _is_rigid(arr):
        raise DatasetError(f"`{name}` is not a rigid transform")
    return arr


def _nonneg(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"`{name}` must be a number, got {value!r}") from err
    if not math.isfinite(v) or v < 0:
        raise DatasetError(f"`{name}` must be finite and >= 0, got {value!r}")
    return v


def _orientation_noise(
    noise_orientation: float, quaternion_noise: float | None, orientation: bool
) -> tuple[float, float]:
    """The orientation noise levels (rotation vector, quaternion), at most one above 0."""
    so = _nonneg(noise_orientation, "noise_orientation")
    sq = None if quaternion_noise is None else _nonneg(quaternion_noise, "quaternion_noise")
    if not orientation and (so > 0 or (sq is not None and sq > 0)):
        raise DatasetError("orientation noise was given but `orientation` is False")
    if so > 0 and sq is not None and sq > 0:
        raise DatasetError("give either `noise_orientation` or `quaternion_noise`, not both")
    return so, 0.0 if sq is None else sq


def _noisy_rotations(
    rot: FloatArray, noise_orientation: float, quaternion_noise: float, gen: np.random.Generator
) -> FloatArray:
    """Measured rotations (M, 3, 3): ``exp([w]x) R``, or the renormalised noisy quaternion."""
    M = rot.shape[0]
    if noise_orientation > 0:
        rot = se3.exp3(gen.normal(0.0, noise_orientation, size=(M, 3))) @ rot
    if quaternion_noise > 0:
        quat = se3.quat_from_matrix(rot) + gen.normal(0.0, quaternion_noise, size=(M, 4))
        norm = np.linalg.norm(quat, axis=1)
        quat[norm < 1e-9] = [0.0, 0.0, 0.0, 1.0]
        rot = se3.matrix_from_quat(quat)
    return rot


def simulate_measurements(
    model: DHModel,
    q: ArrayLike,
    *,
    measurement_frame: ArrayLike | None = None,
    markers: Sequence[ArrayLike] | None = None,
    orientation: bool = False,
    noise_position: float = 0.0,
    noise_orientation: float = 0.0,
    quaternion_noise: float | None = None,
    rng: np.random.Generator | int | None = None,
) -> MeasurementSet:
    """What a sensor reads for ``model`` at configurations ``q`` (vectorised).

    Predicted point ``k``: ``measurement_frame · T_world_tool(q) · marker_k``; the measured
    orientation is that of the frame of marker 0 (the tool frame when marker 0 is a point).

    Args:
        model: The robot ("true") model.
        q: Joint values, shape (M, n) [rad or m].
        measurement_frame: ``T_sensor_world``, pose of the world (robot base) frame in the
            sensor frame, shape (4, 4); identity by default.
        markers: Points (3,) [m] or poses (4, 4) in the tool frame; default one marker at the
            tool origin.
        orientation: Whether to measure the orientation of marker 0's frame.
        noise_position: Std of i.i.d. Gaussian noise on every point coordinate [m].
        noise_orientation: Std of each component of a random rotation vector ``w`` [rad]
            applied as ``R_measured = exp([w]x) R`` (sensor frame).
        quaternion_noise: The paper's model: std of additive Gaussian noise on each component
            of the quaternion (x, y, z, w) (w >= 0 sign). A :class:`MeasurementSet` stores
            rotation matrices, so the noisy quaternion is renormalised: its norm error (which
            the paper's cost also sees) is lost, its direction error is kept.
        rng: Random generator or seed (needed only with noise).

    Returns:
        A :class:`MeasurementSet` with points (M, K, 3) in the sensor frame and rotations
        (M, 3, 3) when ``orientation`` is True; ``joint_names`` from the model.

    Raises:
        DatasetError: Bad shapes, non-rigid frames, negative noise, or orientation noise
            without ``orientation``.
    """
    qq = as_configurations(model, q)
    S = _frame(measurement_frame, "measurement_frame")
    mk = _marker_poses(markers)
    sp = _nonneg(noise_position, "noise_position")
    so, sq = _orientation_noise(noise_orientation, quaternion_noise, orientation)
    gen = _rng(rng)
    fk = forward_kinematics(model, qq)
    Rs, ts = S[:3, :3], S[:3, 3]
    R = np.einsum("ij,mjk->mik", Rs, fk.rotations)  # tool in sensor, (M, 3, 3)
    p = fk.positions @ Rs.T + ts  # (M, 3)
    pts = np.einsum("mij,kj->mki", R, mk[:, :3, 3]) + p[:, None, :]
    if sp > 0:
        pts = pts + gen.normal(0.0, sp, size=pts.shape)
    rot = _noisy_rotations(R @ mk[0, :3, :3], so, sq, gen) if orientation else None
    return MeasurementSet(q=qq, joint_names=model.joint_names, points=pts, rotations=rot)


IK_TOLERANCE = 1e-11
"""Position error [m] below which a simulated contact configuration is accepted."""


def _joint_columns(model: DHModel) -> NDArray[np.int64]:
    """Columns of the DH Jacobian that the joint values add to (theta or d per joint)."""
    return np.array(
        [4 * i + (0 if t == "prismatic" else 1) for i, t in enumerate(model.joint_types)],
        dtype=np.int64,
    )


def _reach(
    model: DHModel,
    q0: FloatArray,
    targets: FloatArray,
    marker: FloatArray,
    limits: FloatArray,
    iterations: int = 100,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Configurations (M, n) near ``q0`` that put ``marker`` at ``targets`` (M, 3).

    Batched damped least squares on the position of the marker (vectorised over the
    configurations); returns the configurations and a mask of those that reached their
    target within :data:`IK_TOLERANCE` and the joint limits.
    """
    from kalibrot_pin.model import chain_pass

    q = q0.copy()
    cols = _joint_columns(model)
    for _ in range(iterations):
        cp = chain_pass(model, q, jacobian=True, points=marker[None, :])
        err = targets.T - cp.points[0]  # (3, M)
        assert cp.jacobian_points is not None
        J = np.moveaxis(cp.jacobian_points[cols], (0, 1, 2), (2, 1, 0))  # (M, 3, n)
        JJ = J @ np.swapaxes(J, 1, 2) + 1e-9 * np.eye(3)
        step = np.swapaxes(J, 1, 2) @ np.linalg.solve(JJ, err.T[:, :, None])
        q = q + step[:, :, 0]
        if float(np.abs(err).max()) < IK_TOLERANCE:
            break
    cp = chain_pass(model, q, jacobian=False, points=marker[None, :])
    ok = np.linalg.norm(targets.T - cp.points[0], axis=0) < 1e3 * IK_TOLERANCE
    ok &= np.all((q >= limits[:, 0]) & (q <= limits[:, 1]), axis=1)
    return q, ok


def reach_points(
    model: DHModel,
    q0: ArrayLike,
    targets: ArrayLike,
    *,
    marker: ArrayLike = (0.0, 0.0, 0.0),
    iterations: int = 100,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Configurations that put a marker at given points, by inverse kinematics (vectorised).

    Batched damped least squares on the marker's position, one start per target.

    Args:
        model: The robot model.
        q0: Starting configurations (M, n) [rad or m].
        targets: Points (M, 3) [m] in the model's world frame, one per start.
        marker: The marker in the tool frame (3,) [m].
        iterations: Largest number of Gauss-Newton steps.

    Returns:
        The configurations (M, n) and a mask (M,) of those that put the marker within
        ``1e3 * IK_TOLERANCE`` of their target and stay within the joint limits (the
        model's, or the defaults of :func:`random_configurations`).

    Raises:
        DatasetError: Shapes that do not match.
    """
    q = as_configurations(model, q0).copy()
    t = np.asarray(targets, dtype=float)
    if t.shape != (q.shape[0], 3) or not np.all(np.isfinite(t)):
        raise DatasetError(f"`targets` must be finite, of shape ({q.shape[0]}, 3), got {t.shape}")
    m = np.asarray(marker, dtype=float).reshape(3)
    return _reach(model, q, t, m, _limits(model), iterations)


def _limits(model: DHModel) -> FloatArray:
    lim = np.array(
        [
            DEFAULT_PRISMATIC_RANGE if t == "prismatic" else DEFAULT_REVOLUTE_RANGE
            for t in model.joint_types
        ],
        dtype=float,
    )
    if model.joint_limits is not None:
        given = np.asarray(model.joint_limits, dtype=float)
        finite = np.isfinite(given)
        lim[finite] = given[finite]
    return lim


@dataclasses.dataclass(frozen=True)
class _Seating:
    """How :func:`simulate_fixed_points` draws a group's configurations."""

    model: DHModel
    marker: FloatArray
    """The ball's centre in the tool frame (3,) [m]."""
    limits: FloatArray
    per_point: int
    spread: float
    seating_noise: float


def _seated(
    s: _Seating, q_c: FloatArray, point: FloatArray, gen: np.random.Generator
) -> FloatArray:
    """Up to ``per_point`` configurations around ``q_c`` with the marker at ``point``."""
    n = s.model.n_joints
    found = np.zeros((0, n))
    for _round in range(20):
        need = s.per_point - found.shape[0]
        if need <= 0:
            break
        start = q_c + gen.uniform(-s.spread, s.spread, size=(2 * need, n))
        start = np.clip(start, s.limits[:, 0], s.limits[:, 1])
        target = point + gen.normal(0.0, s.seating_noise, size=(2 * need, 3))
        q, ok = _reach(s.model, start, target, s.marker, s.limits)
        found = np.vstack([found, q[ok][:need]])
    return found


def _group_attempt(
    s: _Seating, given: FloatArray | None, gen: np.random.Generator
) -> tuple[FloatArray, FloatArray] | None:
    """One try at a group: its configurations and point, or None when it falls short.

    The point is ``given``, or the marker's position at a random configuration.
    """
    q_c = random_configurations(s.limits * 0.8, 1, gen)[0]
    if given is not None:
        q_r, ok = _reach(s.model, q_c[None, :], given[None, :], s.marker, s.limits)
        if not ok[0]:
            return None
        q_c = q_r[0]
    P = forward_kinematics(s.model, q_c).transforms()[0] @ np.r_[s.marker, 1.0]
    found = _seated(s, q_c, P[:3], gen)
    return (found, P[:3]) if found.shape[0] == s.per_point else None


def _fixed_point_group(
    s: _Seating, name: str, given: FloatArray | None, gen: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """A group's configurations (per_point, n) and its point (3,) [m], in 50 tries."""
    for _attempt in range(50):
        group = _group_attempt(s, given, gen)
        if group is not None:
            return group
    raise DatasetError(f"could not reach point {name} from {s.per_point} configurations")


def simulate_fixed_points(
    model: DHModel,
    n_points: int = 2,
    per_point: int = 30,
    *,
    marker: ArrayLike = (0.0, 0.0, 0.0),
    spread: float = 0.6,
    seating_noise: float = 0.0,
    joint_noise: float = 0.0,
    labels: Sequence[str] | None = None,
    points: ArrayLike | None = None,
    rng: np.random.Generator | int | None = None,
) -> MeasurementSet:
    """A ball-in-socket campaign: groups of configurations that put a marker at one point.

    For each group a point ``P_g`` (given, or the marker's position at a random
    configuration), then ``per_point`` configurations drawn around that configuration
    (joint offsets up to ``spread`` rad) and moved by inverse kinematics of ``model`` until
    the marker sits at ``P_g`` plus the seating noise. The known distances between the
    points are recorded in :attr:`MeasurementSet.distances`.

    Args:
        model: The robot ("true") model.
        n_points: Number of fixed points (groups).
        per_point: Configurations per point.
        marker: The marker (the ball's centre) in the tool frame [m].
        spread: Largest joint offset [rad or m] of a group's starting configurations.
        seating_noise: Std [m] of the ball's position error at each seating.
        joint_noise: Std [rad or m] of the recorded joint values' errors.
        labels: Group labels (default ``P1 .. Pn``).
        points: The points (n_points, 3) [m] in the world frame (default: reached from
            random configurations).
        rng: Random generator or seed.

    Returns:
        A :class:`MeasurementSet` without measured points (K = 0), with the ``point``
        labels and the distances between all pairs of points.
    """
    gen = _rng(rng)
    m = np.asarray(marker, dtype=float).reshape(3)
    names = list(labels) if labels is not None else [f"P{g + 1}" for g in range(n_points)]
    if len(names) != n_points:
        raise DatasetError(f"`labels` has {len(names)} names for {n_points} points")
    seating = _Seating(model, m, _limits(model), per_point, spread, seating_noise)
    given = None if points is None else np.asarray(points, dtype=float).reshape(n_points, 3)
    qs, labs, centres = [], [], []
    for g in range(n_points):
        found, centre = _fixed_point_group(
            seating, names[g], None if given is None else given[g], gen
        )
        qs.append(found)
        labs += [names[g]] * per_point
        centres.append(centre)
    q = np.vstack(qs)
    if joint_noise > 0:
        q = q + gen.normal(0.0, joint_noise, size=q.shape)
    dists = tuple(
        (names[a], names[b], float(np.linalg.norm(centres[a] - centres[b])))
        for a in range(n_points)
        for b in range(a + 1, n_points)
    )
    return MeasurementSet(
        q=q,
        joint_names=model.joint_names,
        points=np.zeros((q.shape[0], 0, 3)),
        labels={"point": tuple(labs)},
        distances=dists,
    )


def simulate_plane_contacts(
    model: DHModel,
    plane: ArrayLike,
    n: int = 60,
    *,
    marker: ArrayLike = (0.0, 0.0, 0.0),
    radius: float = 0.3,
    contact_noise: float = 0.0,
    joint_noise: float = 0.0,
    label: str = "table",
    rng: np.random.Generator | int | None = None,
) -> MeasurementSet:
    """Contacts with a plane: configurations that put a marker on ``plane`` at random places.

    Args:
        model: The robot ("true") model.
        plane: ``(n_x, n_y, n_z, d)``: the plane ``n · p = d`` [m] in the world frame.
        n: Number of contacts.
        marker: The contact point (a probe tip) in the tool frame [m].
        radius: The contacts are drawn in a disk of this radius [m] on the plane, around
            the point of the plane nearest to the robot's reachable centre.
        contact_noise: Std [m] of the contact point's distance off the plane.
        joint_noise: Std [rad or m] of the recorded joint values' errors.
        label: The plane's label.
        rng: Random generator or seed.

    Returns:
        A :class:`MeasurementSet` without measured points, with the ``plane`` labels.
    """
    gen = _rng(rng)
    m = np.asarray(marker, dtype=float).reshape(3)
    v = np.asarray(plane, dtype=float).reshape(4)
    nrm = v[:3] / np.linalg.norm(v[:3])
    d = v[3] / np.linalg.norm(v[:3])
    lim = _limits(model)
    q_pool = random_configurations(lim * 0.8, 400, gen)
    fk = forward_kinematics(model, q_pool)
    tips = fk.positions + np.einsum("mij,j->mi", fk.rotations, m)
    centre = tips.mean(axis=0)
    centre = centre - (nrm @ centre - d) * nrm
    u = np.cross(nrm, [1.0, 0.0, 0.0] if abs(nrm[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(nrm, u)
    found = np.zeros((0, model.n_joints))
    for _round in range(40):
        need = n - found.shape[0]
        if need <= 0:
            break
        r = radius * np.sqrt(gen.uniform(size=2 * need))
        a = gen.uniform(0, 2 * np.pi, size=2 * need)
        target = centre + (r * np.cos(a))[:, None] * u + (r * np.sin(a))[:, None] * w
        target += gen.normal(0.0, contact_noise, size=(2 * need, 1)) * nrm
        near = np.argmin(np.linalg.norm(tips[None, :, :] - target[:, None, :], axis=2), axis=1)
        q, ok = _reach(model, q_pool[near], target, m, lim)
        found = np.vstack([found, q[ok][:need]])
    if found.shape[0] < n:
        raise DatasetError(f"could not reach {n} contacts on the plane")
    q = found
    if joint_noise > 0:
        q = q + gen.normal(0.0, joint_noise, size=q.shape)
    return MeasurementSet(
        q=q,
        joint_names=model.joint_names,
        points=np.zeros((n, 0, 3)),
        labels={"plane": (label,) * n},
    )


def perturb_model(
    model: DHModel,
    *,
    length_std: float = 1e-3,
    angle_std: float = math.radians(0.15),
    offset_std: float = math.radians(0.2),
    base_tool: bool = False,
    rng: np.random.Generator | int | None = None,
) -> DHModel:
    """A "true" robot: ``model`` with Gaussian errors on every DH parameter.

    ``d`` and ``a`` get ``length_std`` [m]; ``alpha``, Hayati's ``beta`` and ``theta`` of
    prismatic joints get ``angle_std`` [rad]; ``theta`` of revolute joints (the joint zero
    offset) gets ``offset_std`` [rad]. With ``base_tool`` the base and tool poses also move by
    a local increment with ``length_std`` on the translation and ``angle_std`` on the rotation.

    Args:
        model: The nominal model.
        length_std: Std of length errors [m].
        angle_std: Std of angle errors [rad].
        offset_std: Std of revolute joint zero offsets [rad].
        base_tool: Also perturb ``base`` and ``tool``.
        rng: Random generator or seed.

    Returns:
        The perturbed model (same structure, names and limits).
    """
    if not isinstance(model, DHModel):
        raise ModelError(f"`model` must be a DHModel, got {type(model).__name__}")
    ls = _nonneg(length_std, "length_std")
    an = _nonneg(angle_std, "angle_std")
    off = _nonneg(offset_std, "offset_std")
    n = model.n_joints
    hay = np.array(model.hayati)
    std = np.empty((n, 4))
    std[:, 0] = np.where(hay, an, ls)
    std[:, 1] = np.where(model.is_prismatic, an, off)
    std[:, 2] = ls
    std[:, 3] = an
    gen = _rng(rng)
    params = model.params + gen.normal(size=(n, 4)) * std
    changes: dict[str, object] = {"params": params}
    if base_tool:
        scale = np.array([ls, ls, ls, an, an, an])
        changes["base"] = model.base @ se3.exp6(gen.normal(size=6) * scale)
        changes["tool"] = model.tool @ se3.exp6(gen.normal(size=6) * scale)
    return dataclasses.replace(model, **changes)  # type: ignore[arg-type]

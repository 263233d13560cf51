"""Calibration data from a known model: joint trajectories, simulated sensors, paper cases.

* :func:`paper_configurations`: the joint trajectories of the Kalibrot paper (IROS 2021),
  51 samples of a sinusoid per non-empty subset of moving joints;
* :func:`random_configurations`: uniform samples within joint limits;
* :func:`simulate_measurements`: what a position / pose sensor would read for a model
  (measurement frame, markers on the tool, Gaussian noise), as a
  :class:`~kalibrot_pin.measurements.MeasurementSet`;
* :func:`perturb_model`: a "true" robot a little off a nominal model;
* :func:`paper_3r`, :func:`paper_stanford`, :func:`paper_kuka`: the paper's simulated test
  cases (true and initial DH tables, bounds, estimated parameters, components used).

Frames: ``T_sensor_world`` (``measurement_frame``) maps world (robot base) coordinates to
sensor coordinates; a marker is given in the tool frame. Units are metres and radians.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin import _se3
from kalibrot_pin.dh import DHModel
from kalibrot_pin.exceptions import DatasetError, ModelError
from kalibrot_pin.kinematics import as_configurations, forward_kinematics
from kalibrot_pin.measurements import MeasurementSet

__all__ = [
    "COMPONENTS",
    "PaperCase",
    "paper_3r",
    "paper_configurations",
    "paper_kuka",
    "paper_stanford",
    "perturb_model",
    "random_configurations",
    "simulate_measurements",
]

FloatArray = NDArray[np.float64]
COMPONENTS: tuple[str, ...] = ("x", "y", "z", "qx", "qy", "qz", "qw")
"""The pose components of the paper, in its order (position, then quaternion scalar last)."""
DEFAULT_REVOLUTE_RANGE = (-math.pi, math.pi)
DEFAULT_PRISMATIC_RANGE = (0.0, 0.5)


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _vector(value: ArrayLike, name: str, n: int | None = None) -> FloatArray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"`{name}` must be numeric, got {value!r}") from err
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        want = f"({n},)" if n is not None else "(n,)"
        raise DatasetError(f"`{name}` must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DatasetError(f"`{name}` must be finite, got {arr.tolist()}")
    return arr


# --------------------------------------------------------------------------- configurations
def paper_configurations(q_min: ArrayLike, q_max: ArrayLike, points: int = 51) -> FloatArray:
    """Joint trajectories of the Kalibrot paper's simulated experiments.

    For each of the ``2^n - 1`` non-zero joint masks ``c`` (in the order of Matlab's
    ``combvec([1,0], ..., [1,0])``: the first joint toggles fastest, the first block has all
    joints moving, the all-zero mask is dropped), ``points`` samples ``k = 0 .. points-1`` of
    ``q = c * ((q_max - q_min) / 2 * sin(2 pi k / (points - 1)) + (q_max + q_min) / 2)``.
    Masked-out joints sit at 0.

    Args:
        q_min: Lower ends of the sinusoids, shape (n,) [rad or m].
        q_max: Upper ends, shape (n,).
        points: Samples per mask (the paper uses 51).

    Returns:
        Joint values, shape (points * (2^n - 1), n).

    Raises:
        DatasetError: Shapes differ, values are not finite, ``points < 2`` or n > 16.
    """
    lo = _vector(q_min, "q_min")
    hi = _vector(q_max, "q_max", lo.shape[0])
    n = lo.shape[0]
    if n < 1 or n > 16:
        raise DatasetError(f"`q_min` must have 1..16 joints (2^n - 1 masks), got {n}")
    if not isinstance(points, int | np.integer) or points < 2:
        raise DatasetError(f"`points` must be an integer >= 2, got {points!r}")
    k = np.arange(points, dtype=float)
    s = np.sin(2 * np.pi * (k / (points - 1)))  # this order reproduces the data bit for bit
    wave = (hi - lo) / 2 * s[:, None] + (hi + lo) / 2  # (points, n)
    j = np.arange(2**n - 1)
    masks = 1.0 - ((j[:, None] >> np.arange(n)) & 1)  # (2^n - 1, n), first joint fastest
    return (masks[:, None, :] * wave[None, :, :]).reshape(-1, n)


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
        model = model_or_limits
        default = np.array(
            [DEFAULT_PRISMATIC_RANGE if p else DEFAULT_REVOLUTE_RANGE for p in model.is_prismatic]
        )
        lim = default if model.joint_limits is None else np.array(model.joint_limits, dtype=float)
        lim = np.where(np.isfinite(lim), lim, default)
    else:
        try:
            lim = np.array(model_or_limits, dtype=float)
        except (TypeError, ValueError) as err:
            raise DatasetError(
                f"joint limits must be numeric (n, 2), got {model_or_limits!r}"
            ) from err
        if lim.ndim != 2 or lim.shape[1] != 2 or lim.shape[0] < 1:
            raise DatasetError(f"joint limits must have shape (n, 2), got {lim.shape}")
        if not np.all(np.isfinite(lim)):
            raise DatasetError("joint limits must be finite")
    if np.any(lim[:, 0] > lim[:, 1]):
        i = int(np.flatnonzero(lim[:, 0] > lim[:, 1])[0])
        raise DatasetError(f"joint {i + 1}: lower limit {lim[i, 0]} above upper limit {lim[i, 1]}")
    u = _rng(rng).random((m, lim.shape[0]))
    return lim[:, 0] + u * (lim[:, 1] - lim[:, 0])


# --------------------------------------------------------------------------- measurements
def _marker_poses(markers: Sequence[ArrayLike] | None) -> FloatArray:
    if markers is None:
        return np.eye(4)[None]
    if len(markers) == 0:
        raise DatasetError("`markers` must hold at least one marker (or be None)")
    out = np.empty((len(markers), 4, 4))
    for k, mk in enumerate(markers):
        try:
            arr = np.array(mk, dtype=float)
        except (TypeError, ValueError) as err:
            raise DatasetError(f"`markers[{k}]` must be numeric, got {mk!r}") from err
        if arr.shape == (3,):
            T = np.eye(4)
            T[:3, 3] = arr
        elif arr.shape == (4, 4):
            T = arr
            R = T[:3, :3]
            if (
                not np.all(np.isfinite(T))
                or not np.allclose(T[3], [0, 0, 0, 1])
                or np.abs(R.T @ R - np.eye(3)).max() > 1e-6
                or np.linalg.det(R) < 0
            ):
                raise DatasetError(f"`markers[{k}]` is not a rigid transform")
        else:
            raise DatasetError(
                f"`markers[{k}]` must be a point (3,) or a pose (4, 4), got {arr.shape}"
            )
        if not np.all(np.isfinite(T)):
            raise DatasetError(f"`markers[{k}]` must be finite")
        out[k] = T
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
    R = arr[:3, :3]
    if (
        not np.allclose(arr[3], [0, 0, 0, 1])
        or np.abs(R.T @ R - np.eye(3)).max() > 1e-6
        or np.linalg.det(R) < 0
    ):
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
    so = _nonneg(noise_orientation, "noise_orientation")
    sq = None if quaternion_noise is None else _nonneg(quaternion_noise, "quaternion_noise")
    if not orientation and (so > 0 or (sq is not None and sq > 0)):
        raise DatasetError("orientation noise was given but `orientation` is False")
    if so > 0 and sq is not None and sq > 0:
        raise DatasetError("give either `noise_orientation` or `quaternion_noise`, not both")
    gen = _rng(rng)
    fk = forward_kinematics(model, qq)
    Rs, ts = S[:3, :3], S[:3, 3]
    R = np.einsum("ij,mjk->mik", Rs, fk.rotations)  # tool in sensor, (M, 3, 3)
    p = fk.positions @ Rs.T + ts  # (M, 3)
    pts = np.einsum("mij,kj->mki", R, mk[:, :3, 3]) + p[:, None, :]
    if sp > 0:
        pts = pts + gen.normal(0.0, sp, size=pts.shape)
    rot = None
    if orientation:
        rot = R @ mk[0, :3, :3]
        if so > 0:
            rot = _se3.exp3(gen.normal(0.0, so, size=(qq.shape[0], 3))) @ rot
        if sq is not None and sq > 0:
            quat = _se3.quat_from_matrix(rot) + gen.normal(0.0, sq, size=(qq.shape[0], 4))
            norm = np.linalg.norm(quat, axis=1)
            quat[norm < 1e-9] = [0.0, 0.0, 0.0, 1.0]
            rot = _se3.matrix_from_quat(quat)
    return MeasurementSet(q=qq, joint_names=model.joint_names, points=pts, rotations=rot)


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
        changes["base"] = model.base @ _se3.exp6(gen.normal(size=6) * scale)
        changes["tool"] = model.tool @ _se3.exp6(gen.normal(size=6) * scale)
    return dataclasses.replace(model, **changes)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- paper cases
def _frozen(arr: ArrayLike, dtype: type = float) -> NDArray[Any]:
    out: NDArray[Any] = np.array(arr, dtype=dtype)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class PaperCase:
    """One simulated test case of the Kalibrot paper (IROS 2021) and its test scripts.

    Attributes:
        name: ``"3r"``, ``"stanford"`` or ``"kuka"``.
        true: The model the data were generated with.
        initial: The initial guess of the calibration.
        lower: Lower bounds of the DH parameters, shape (4 n,) (order of ``DHModel.vector``).
        upper: Upper bounds, shape (4 n,).
        estimate: Which DH parameters are estimated, shape (4 n,) bool.
        components: Pose components used in the cost, names from :data:`COMPONENTS`.
        q_min: Lower ends of the joint sinusoids, shape (n,) [rad or m].
        q_max: Upper ends, shape (n,).
        damping: Damping of the original solvers (the same for both).
        max_iter: Iteration cap of the original scripts.
    """

    name: str
    true: DHModel
    initial: DHModel
    lower: FloatArray
    upper: FloatArray
    estimate: NDArray[np.bool_]
    components: tuple[str, ...]
    q_min: FloatArray
    q_max: FloatArray
    damping: float
    max_iter: int = 1000

    def configurations(self) -> FloatArray:
        """The paper's joint trajectories for this case, shape (51 (2^n - 1), n)."""
        return paper_configurations(self.q_min, self.q_max)

    def __repr__(self) -> str:
        return (
            f"PaperCase({self.name!r}, {self.true.n_joints} joints, components {self.components})"
        )


def _case(
    name: str,
    types: str,
    true: list[list[float]],
    initial: list[list[float]],
    lower: list[list[float]],
    upper: list[list[float]],
    estimate: list[list[int]],
    components: tuple[str, ...],
    q_min: list[float],
    q_max: list[float],
    damping: float,
) -> PaperCase:
    return PaperCase(
        name=name,
        true=DHModel(np.array(true), tuple(types), name=f"paper_{name}"),
        initial=DHModel(np.array(initial), tuple(types), name=f"paper_{name}"),
        lower=_frozen(np.reshape(lower, -1)),
        upper=_frozen(np.reshape(upper, -1)),
        estimate=_frozen(np.reshape(estimate, -1), bool),
        components=components,
        q_min=_frozen(q_min),
        q_max=_frozen(q_max),
        damping=damping,
    )


def paper_3r() -> PaperCase:
    """The planar 3R arm of the paper (Table Ia): theta and a estimated, x, y, qz, qw used."""
    deg5 = math.radians(5.0)
    half, quarter = math.pi / 2, math.pi / 4
    return _case(
        "3r",
        "rrr",
        true=[[0, 0, 1, 0], [0, 0, 0.5, 0], [0, 0, 2, 0]],
        initial=[[0, 0, 0.9, 0], [0, 0, 0.4, 0], [0, 0, 1.9, 0]],
        lower=[[0, -deg5, a, -deg5] for a in (0.9, 0.4, 1.9)],
        upper=[[0.1, deg5, a, deg5] for a in (1.1, 0.6, 2.1)],
        estimate=[[0, 1, 1, 0]] * 3,
        components=("x", "y", "qz", "qw"),
        q_min=[-half, -quarter, -quarter],
        q_max=[half, quarter, quarter],
        damping=1.0,
    )


def paper_stanford() -> PaperCase:
    """The Stanford arm of the paper (Table Ib; joint 3 prismatic): all 24 parameters, 7 components."""
    pi, h = math.pi, math.pi / 2
    return _case(
        "stanford",
        "rrprrr",
        true=[
            [1, -h, 0, -h],
            [1.5, pi, 0, -h],
            [0, 0, 0, 0],
            [0.5, -h, 0, h],
            [0, -h, 0, -h],
            [0.1, 0, 0, 0],
        ],
        initial=[
            [0.9, -h, 0.1, -h],
            [1.35, pi, 0.05, -h],
            [0, 0, 0, 0],
            [0.3, -h, 0.05, h],
            [0, -h, 0.7, -h],
            [0.05, 0, 0, 0],
        ],
        lower=[
            [0.7, -h, 0, -h],
            [1.3, -pi, 0, -h],
            [-0.1, -h, -0.1, -h],
            [0.3, -h, 0, -h],
            [-0.1, -h, -0.1, -h],
            [0.05, -h, 0, -h],
        ],
        upper=[
            [1.2, h, 0.1, h],
            [1.7, pi, 0.5, h],
            [0.1, h, 0.1, h],
            [0.7, h, 0.1, h],
            [0.1, h, 1, h],
            [0.3, h, 0.1, h],
        ],
        estimate=[[1, 1, 1, 1]] * 6,
        components=COMPONENTS,
        q_min=[-pi, -pi / 4, 0, -pi, -h, -pi],
        q_max=[pi, pi / 4, 0.7, pi, h, pi],
        damping=1e-3,
    )


def paper_kuka() -> PaperCase:
    """The KUKA iiwa-like 7R arm of the Kalibrot tests: all 28 parameters, positions only.

    The true table uses the truncated constants 3.1415926 and 1.5707963 (the data were
    generated with them), and ``q_min[6] = +pi/2`` reproduces the original script's bug
    (joint 7 only takes the values 0 and pi/2).
    """
    pi, h = math.pi, math.pi / 2
    pt, ht = 3.1415926, 1.5707963
    d2, d5 = math.radians(2.0), math.radians(5.0)
    return _case(
        "kuka",
        "rrrrrrr",
        true=[
            [0.34, pt, 0, ht],
            [0, pt, 0, ht],
            [0.4, 0, 0, ht],
            [0, pt, 0, ht],
            [0.4, 0, 0, ht],
            [0, pt, 0, ht],
            [0.1257, 0, 0, 0],
        ],
        initial=[
            [0.2, pi - d2, 0.05, h],
            [0.05, pi, 0, h],
            [0.1, 0, 0, h],
            [0, pi, 0.1, h],
            [0.1, 0, 0, h],
            [0, pi - d2, 0, h],
            [0.3, 0, 0, 0],
        ],
        lower=[
            [0.2, pi - d5, 0, -h],
            [0, -pi, 0, -h],
            [0, 0, 0, -h],
            [0, -pi, 0, -h],
            [0, 0, 0, -h],
            [0, pi - d5, 0, -h],
            [0, 0, 0, 0],
        ],
        upper=[
            [0.4, pi, 0.1, h],
            [0.1, pi, 0, h],
            [0.5, 0, 0, h],
            [0, pi, 0.1, h],
            [0.5, 0, 0, h],
            [0, pi, 0, h],
            [0.3, 0, 0, 0],
        ],
        estimate=[[1, 1, 1, 1]] * 7,
        components=("x", "y", "z"),
        q_min=[-pi] + [-h] * 5 + [h],
        q_max=[pi] + [h] * 6,
        damping=1e-2,
    )

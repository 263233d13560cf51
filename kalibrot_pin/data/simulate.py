"""Calibration data from a known model: joint trajectories, simulated sensors, paper cases.

* :func:`paper_configurations`: the joint trajectories of the Kalibrot paper (IROS 2021),
  51 samples of a sinusoid per non-empty subset of moving joints;
* :func:`random_configurations`: uniform samples within joint limits;
* :func:`simulate_measurements`: what a position / pose sensor would read for a model
  (measurement frame, markers on the tool, Gaussian noise), as a
  :class:`~kalibrot_pin.data.measurements.MeasurementSet`;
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

__all__ = ["perturb_model", "random_configurations", "simulate_measurements"]

FloatArray = NDArray[np.float64]
DEFAULT_REVOLUTE_RANGE = (-math.pi, math.pi)
DEFAULT_PRISMATIC_RANGE = (0.0, 0.5)


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


# --------------------------------------------------------------------------- configurations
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
            rot = se3.exp3(gen.normal(0.0, so, size=(qq.shape[0], 3))) @ rot
        if sq is not None and sq > 0:
            quat = se3.quat_from_matrix(rot) + gen.normal(0.0, sq, size=(qq.shape[0], 4))
            norm = np.linalg.norm(quat, axis=1)
            quat[norm < 1e-9] = [0.0, 0.0, 0.0, 1.0]
            rot = se3.matrix_from_quat(quat)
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
        changes["base"] = model.base @ se3.exp6(gen.normal(size=6) * scale)
        changes["tool"] = model.tool @ se3.exp6(gen.normal(size=6) * scale)
    return dataclasses.replace(model, **changes)  # type: ignore[arg-type]

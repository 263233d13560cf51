"""Joint axis lines -> DH / Hayati link parameters, and the frames of a DH model.

Given the chain's joint axis lines at the zero configuration (points and signed unit
directions in the base link frame), :func:`_build_standard` and :func:`_build_modified`
place DH frames along the common normals of consecutive axes (skew, intersecting, parallel
and coincident cases) and read off each link's parameters; a revolute link whose axes are
parallel within the tolerance uses Hayati's variant. :func:`dh_frames` and
:func:`joint_frames` give the world poses of a DH model's frames. The conventions are in
:mod:`kalibrot_pin.urdf`, whose :func:`~kalibrot_pin.urdf.dh_from_urdf` calls these.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel, link_transform, split_link

FloatArray = NDArray[np.float64]
# the "nearly parallel" warnings are part of the URDF -> DH conversion: same logger name
logger = logging.getLogger("kalibrot_pin.urdf")

DEFAULT_PARALLEL_TOLERANCE = 0.05  # rad
_EPS_PAR = 1e-12  # |z1 x z2| below this: numerically exactly parallel
_EPS_SMALL = 1e-9  # m: offsets below this keep a "nice" angle and a signed tiny length
_EPS_TINY = 1e-14  # m: rounding noise


def _unit(v: FloatArray) -> FloatArray:
    return v / np.linalg.norm(v)


def _perp_unit(v: FloatArray, z: FloatArray) -> FloatArray | None:
    """Component of ``v`` perpendicular to unit ``z``, normalised (None if too small)."""
    w = v - (v @ z) * z
    n = float(np.linalg.norm(w))
    return w / n if n > 1e-6 else None


def _frame(origin: FloatArray, x: FloatArray, z: FloatArray) -> FloatArray:
    """(4, 4) frame with unit z, x made exactly orthogonal to z."""
    z = _unit(z)
    x = _unit(x - (x @ z) * z)
    return se3.transform(np.column_stack([x, np.cross(z, x), z]), origin)


def _project_on_line(point: FloatArray, p: FloatArray, u: FloatArray) -> FloatArray:
    return p + ((point - p) @ u) * u


def _common_normal(
    p1: FloatArray, u1: FloatArray, p2: FloatArray, u2: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Feet ``(f1, f2)`` of the common normal of two non-parallel lines (unit directions).

    Solved in the frame where line 1 is the z axis, with ``|u1 x u2|^2`` as denominator.
    """
    c = np.cross(u1, u2)
    D = float(c @ c)
    w = p2 - p1
    # components of u2 and w perpendicular to u1
    u2p = u2 - (u2 @ u1) * u1
    wp = w - (w @ u1) * u1
    k = float(wp @ u2p) / D
    f2 = p2 - k * u2
    f1 = p1 + ((f2 - p1) @ u1) * u1
    return f1, f2


def _rot_z(theta: float) -> FloatArray:
    return se3.rot_z(theta)


def _standard_link(
    p: FloatArray, u: FloatArray, hayati: bool, parallel: bool
) -> tuple[float, float, float, float]:
    """Standard DH parameters of a link from the next axis line in the link's frame i-1.

    Args:
        p: A point of axis i+1 in frame i-1 coordinates [m].
        u: Unit direction of axis i+1 in frame i-1 coordinates.
        hayati: Use Hayati's variant (``Rz(theta) Tx(a) Rx(alpha) Ry(beta)``).
        parallel: The axes are exactly parallel (choose the common normal with ``d = 0``).

    Returns:
        ``(d or beta, theta, a, alpha)``.
    """
    if hayati or parallel:
        # point of axis i+1 in the plane z = 0 of frame i-1
        s = -p[2] / u[2]
        f = p + s * u
        if abs(f[1]) < _EPS_TINY:
            theta, a = 0.0, float(f[0])
        else:
            theta, a = math.atan2(f[1], f[0]), float(math.hypot(f[0], f[1]))
        up = _rot_z(-theta) @ u
        alpha = math.atan2(-up[1], up[2])
        if hayati:
            beta = math.atan2(up[0], math.hypot(up[1], up[2]))
            return beta, theta, a, alpha
        return 0.0, theta, a, alpha
    D = u[0] ** 2 + u[1] ** 2
    k = (p[0] * u[0] + p[1] * u[1]) / D
    d = float(p[2] - u[2] * k)
    nx, ny = p[0] - k * u[0], p[1] - k * u[1]
    a = math.hypot(nx, ny)
    cx, cy = -u[1], u[0]  # e_z x u: exact direction of the normal, precise unless parallel
    if a >= math.sqrt(D):
        theta = math.atan2(ny, nx)
    else:
        theta = math.atan2(cy, cx)
        if a > _EPS_SMALL:  # x from the normal's sign (a > 0)
            if nx * cx + ny * cy < 0:
                theta = theta - math.copysign(math.pi, theta)
        elif abs(theta) > math.pi / 2:  # intersecting: the x closest to the previous one
            theta = theta - math.copysign(math.pi, theta)
        a = nx * math.cos(theta) + ny * math.sin(theta)
    up = _rot_z(-theta) @ u
    alpha = math.atan2(-up[1], up[2])
    return d, theta, float(a), alpha


def _modified_params(T: FloatArray, hayati: bool) -> tuple[float, float, float, float]:
    """Modified DH parameters ``(d or beta, theta, a, alpha)`` of a link transform T (4, 4)."""
    R, p = T[:3, :3], T[:3, 3]
    if hayati:
        alpha = math.atan2(-R[1, 2], R[2, 2])
        beta = math.atan2(R[0, 2], math.hypot(R[1, 2], R[2, 2]))
        M = (se3.rot_x(alpha) @ se3.rot_y(beta)).T @ R
        theta = math.atan2(M[1, 0], M[0, 0])
        return beta, theta, float(p[0]), alpha
    alpha = math.atan2(-R[1, 2], R[2, 2])
    theta = math.atan2(-R[0, 1], R[0, 0])
    d = -math.sin(alpha) * p[1] + math.cos(alpha) * p[2]
    return float(d), theta, float(p[0]), alpha


@dataclass(frozen=True)
class _Axes:
    points: FloatArray  # (n, 3) in the base link frame
    dirs: FloatArray  # (n, 3) unit, signed as the URDF axis


def _first_frame(p1: FloatArray, u1: FloatArray) -> FloatArray:
    """DH frame 0: z along axis 1, origin at the base origin's projection, x from base x."""
    origin = _project_on_line(np.zeros(3), p1, u1)
    x = _perp_unit(np.array([1.0, 0.0, 0.0]), u1)
    if x is None:
        x = _perp_unit(np.array([0.0, 1.0, 0.0]), u1)
    assert x is not None
    return _frame(origin, x, u1)


def _last_x(T_tip: FloatArray, z: FloatArray, fallback: FloatArray) -> FloatArray:
    for v in (T_tip[:3, 0], T_tip[:3, 1], fallback):
        x = _perp_unit(v, z)
        if x is not None:
            return x
    raise AssertionError("unreachable")  # pragma: no cover


def _build_standard(
    axes: _Axes, revolute: Sequence[bool], T_tip: FloatArray, tol: float, use_hayati: bool
) -> tuple[FloatArray, FloatArray, tuple[bool, ...]]:
    n = axes.points.shape[0]
    params = np.zeros((n, 4))
    hay = [False] * n
    F = _first_frame(axes.points[0], axes.dirs[0])
    base = F.copy()
    for i in range(n):
        R, o = F[:3, :3], F[:3, 3]
        if i < n - 1:
            p = R.T @ (axes.points[i + 1] - o)
            u = R.T @ axes.dirs[i + 1]
            sin_angle = math.hypot(u[0], u[1])
            parallel = sin_angle < _EPS_PAR
            h = use_hayati and revolute[i] and sin_angle < math.sin(tol) and abs(u[2]) > 0
            if not h and not parallel and sin_angle < math.sin(tol):
                logger.warning(
                    "axes %d and %d are nearly parallel (%.2e rad) but link %d cannot use "
                    "Hayati's variant; the common normal may be far away",
                    i + 1, i + 2, sin_angle, i + 1,
                )  # fmt: skip
            params[i] = _standard_link(p, u, h, parallel and not h)
            hay[i] = h
        else:
            Tloc = se3.inverse(F) @ T_tip
            tp = Tloc[:3, 3]
            tx = _last_x(Tloc, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
            params[i] = (tp[2], math.atan2(tx[1], tx[0]), 0.0, 0.0)
        probe = DHModel(params[i : i + 1], ("revolute",), hayati=(hay[i],))
        F = F @ link_transform(probe, 0, 0.0)
    return params, base, tuple(hay)


def _build_modified(
    axes: _Axes, revolute: Sequence[bool], T_tip: FloatArray, tol: float, use_hayati: bool
) -> tuple[FloatArray, FloatArray, tuple[bool, ...]]:
    n = axes.points.shape[0]
    P, U = axes.points, axes.dirs
    hay, parallel = _modified_flags(U, revolute, tol, use_hayati)
    origins, feet_next = _modified_origins(P, U, T_tip, hay, parallel)
    F0 = _first_frame(P[0], U[0])
    frames = [F0]
    x_prev = F0[:3, 0]
    for i in range(n):
        z = U[i]
        if i == n - 1:
            x = _last_x(T_tip, z, x_prev)
        else:
            v = feet_next[i] - origins[i]
            x = _modified_x(z, U[i + 1], v, x_prev, parallel[i] or hay[i + 1])
        F = _frame(origins[i], x, z)
        frames.append(F)
        x_prev = F[:3, 0]
    params = np.zeros((n, 4))
    for i in range(n):
        T = se3.inverse(frames[i]) @ frames[i + 1]
        params[i] = _modified_params(T, hay[i])
    return params, F0, tuple(hay)


def _modified_flags(
    U: FloatArray, revolute: Sequence[bool], tol: float, use_hayati: bool
) -> tuple[list[bool], list[bool]]:
    """Per link whether it uses Hayati's variant, per pair (i, i+1) whether exactly parallel.

    In the modified convention link i + 1 takes Hayati's variant when axes i and i + 1 are
    parallel within ``tol`` [rad] (and its joint is revolute); a nearly parallel pair that
    cannot is logged as a warning.
    """
    n = U.shape[0]
    hay = [False] * n  # link index (0-based) using Hayati
    parallel = [False] * n  # pair (i, i+1) exactly parallel
    for i in range(n - 1):
        s = float(np.linalg.norm(np.cross(U[i], U[i + 1])))
        parallel[i] = s < _EPS_PAR
        hay[i + 1] = use_hayati and revolute[i + 1] and s < math.sin(tol)
        if not hay[i + 1] and not parallel[i] and s < math.sin(tol):
            logger.warning(
                "axes %d and %d are nearly parallel (%.2e rad) but link %d cannot use "
                "Hayati's variant; the common normal may be far away",
                i + 1, i + 2, s, i + 2,
            )  # fmt: skip
    return hay, parallel


def _modified_origins(
    P: FloatArray, U: FloatArray, T_tip: FloatArray, hay: list[bool], parallel: list[bool]
) -> tuple[FloatArray, list[FloatArray]]:
    """Origins (n, 3) of modified DH frames 1..n on their axes, and the normals' far feet.

    Walked from the tip back: the last origin is the tip's projection on the last axis;
    frame i's origin is the foot on axis i of the common normal to axis i + 1 (for parallel
    or Hayati pairs, the projection of the next origin). ``feet_next[i]`` is the foot on
    axis i + 1 of the normal leaving axis i.
    """
    n = P.shape[0]
    origins = np.zeros((n, 3))
    feet_next = [np.zeros(3)] * n
    origins[n - 1] = _project_on_line(T_tip[:3, 3], P[n - 1], U[n - 1])
    for i in range(n - 2, -1, -1):
        if hay[i + 1] or parallel[i]:
            origins[i] = _project_on_line(origins[i + 1], P[i], U[i])
            feet_next[i] = origins[i + 1]
        else:
            f1, f2 = _common_normal(P[i], U[i], P[i + 1], U[i + 1])
            origins[i] = f1
            feet_next[i] = f2
    return origins, feet_next


def _modified_x(
    z: FloatArray, z_next: FloatArray, v: FloatArray, x_prev: FloatArray, aligned: bool
) -> FloatArray:
    """The x axis of a modified DH frame on axis ``z``, towards the next axis ``z_next``.

    Along the common normal ``v`` (origin to the foot on the next axis) when it is longer
    than the axes' cross product; else, for axes not ``aligned`` (neither parallel nor a
    Hayati pair), along ``z x z_next`` signed as ``v`` (or as ``x_prev`` for intersecting
    axes); for aligned axes along ``v`` if not tiny, else ``x_prev`` made perpendicular.
    """
    c = np.cross(z, z_next)
    nv, nc = float(np.linalg.norm(v)), float(np.linalg.norm(c))
    if nv > _EPS_SMALL and nv >= nc:
        return v / nv
    if not aligned:
        x = c / nc
        ref = v if nv > _EPS_SMALL else x_prev
        return -x if x @ ref < 0 else x
    if nv > _EPS_SMALL:
        return v / nv
    xp = _perp_unit(x_prev, z)
    return xp if xp is not None else _last_x(np.eye(4), z, x_prev)


def dh_frames(model: DHModel, q: ArrayLike | None = None) -> FloatArray:
    """World poses of DH frames 0..n of ``model`` at one configuration ``q`` of shape (n,) (default zero) [rad or m].

    Returns:
        Shape (n + 1, 4, 4); frame 0 is ``model.base``.
    """
    qq = np.zeros(model.n_joints) if q is None else np.asarray(q, dtype=float).reshape(-1)
    if qq.shape != (model.n_joints,):
        raise DatasetError(f"`q` must have shape ({model.n_joints},), got {qq.shape}")
    out = np.empty((model.n_joints + 1, 4, 4))
    T = np.array(model.base)
    out[0] = T
    for i in range(model.n_joints):
        T = T @ link_transform(model, i, float(qq[i]))
        out[i + 1] = T
    return out


def joint_frames(model: DHModel) -> FloatArray:
    """World poses at q = 0 of the frame right after each joint's elementary motion.

    Frame i (0-based) has its z axis on joint i's axis line and its origin on that line;
    it moves rigidly with body i + 1. Shape (n, 4, 4).
    """
    F = dh_frames(model)
    out = np.empty((model.n_joints, 4, 4))
    for i in range(model.n_joints):
        pre, _kind, _axis, _post = split_link(model, i)
        out[i] = F[i] @ pre
    return out


__all__ = ["DEFAULT_PARALLEL_TOLERANCE", "dh_frames", "joint_frames"]

"""SO(3) and SE(3) helpers, vectorised over a leading batch axis.

Quaternions are ``(x, y, z, w)`` (Hamilton, scalar last) as in Pinocchio.
Homogeneous transforms are (4, 4) arrays; ``T_a_b`` is the pose of frame ``b``
in frame ``a`` (it maps ``b`` coordinates to ``a`` coordinates).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def rot_x(angle: float) -> FloatArray:
    """Rotation matrix about x by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> FloatArray:
    """Rotation matrix about y by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> FloatArray:
    """Rotation matrix about z by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def transform(
    rotation: FloatArray | None = None, translation: FloatArray | None = None
) -> FloatArray:
    """Homogeneous (4, 4) transform from a rotation (3, 3) and a translation (3,) [m]."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    if translation is not None:
        T[:3, 3] = translation
    return T


def inverse(T: FloatArray) -> FloatArray:
    """Inverse of homogeneous transforms, shape (..., 4, 4) [m]."""
    R = T[..., :3, :3]
    p = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, p)
    out[..., 3, 3] = 1.0
    return out


def skew(v: FloatArray) -> FloatArray:
    """Skew-symmetric matrices, shape (..., 3, 3), of vectors of shape (..., 3)."""
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def exp3(w: FloatArray) -> FloatArray:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) [rad] (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    theta2 = np.einsum("...i,...i->...", w, w)
    theta = np.sqrt(theta2)
    small = theta2 < 1e-16
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    K = skew(w)
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def log3(R: FloatArray) -> FloatArray:
    """Rotation vectors (..., 3) [rad] of rotation matrices (..., 3, 3), angle in [0, pi].

    Robust near 0 and near pi (uses the symmetric part there).
    """
    R = np.asarray(R, dtype=float)
    if R.ndim != 3:
        return _log3_batch(R.reshape(-1, 3, 3)).reshape(R.shape[:-1])
    return _log3_batch(R)


def _log3_batch(R: FloatArray) -> FloatArray:
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    vee = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    # atan2 keeps full precision near 0 and near pi (arccos loses half the digits there)
    theta = np.arctan2(0.5 * np.linalg.norm(vee, axis=-1), np.clip((tr - 1.0) / 2.0, -1.0, 1.0))
    sin_t = np.sin(theta)
    small = theta < 1e-6
    near_pi = theta > np.pi - 1e-3
    regular = ~(small | near_pi)
    out = np.zeros(vee.shape)
    fac = np.where(regular, theta / np.where(regular, 2.0 * sin_t, 1.0), 0.0)
    out = fac[..., None] * vee
    # small angles: theta/(2 sin theta) ~ 1/2 + theta^2/12
    fs = 0.5 + theta**2 / 12.0
    out = np.where(small[..., None], fs[..., None] * vee, out)
    if np.any(near_pi):
        idx = np.nonzero(near_pi)
        Rp = R[idx]
        th = theta[idx]
        # R + R^T = 2 cos t I + 2 (1 - cos t) n n^T
        c = np.cos(th)
        S = (Rp + np.swapaxes(Rp, -1, -2)) / 2.0
        nn = (S - c[:, None, None] * np.eye(3)) / (1.0 - c)[:, None, None]
        diag = np.clip(np.einsum("kii->ki", nn), 0.0, None)
        k = np.argmax(diag, axis=-1)
        rows = np.take_along_axis(nn, k[:, None, None], axis=1)[:, 0, :]
        n = rows / np.sqrt(np.take_along_axis(diag, k[:, None], axis=1))
        v = np.stack(
            [Rp[:, 2, 1] - Rp[:, 1, 2], Rp[:, 0, 2] - Rp[:, 2, 0], Rp[:, 1, 0] - Rp[:, 0, 1]],
            axis=-1,
        )
        sign = np.where(np.einsum("ki,ki->k", n, v) < 0.0, -1.0, 1.0)
        out[idx] = (sign * th)[:, None] * n
    return out


def jr_inv(r: FloatArray) -> FloatArray:
    """Inverse right Jacobian of SO(3), shape (..., 3, 3), at rotation vectors ``r`` (..., 3) [rad].

    ``log(R exp(dw)) = log(R) + jr_inv(log R) dw + O(dw^2)``.
    """
    r = np.asarray(r, dtype=float)
    t2 = np.einsum("...i,...i->...", r, r)
    t = np.sqrt(t2)
    small = t < 1e-4
    ts = np.where(small, 1.0, t)
    coef = np.where(
        small,
        1.0 / 12.0 + t2 / 720.0,
        1.0 / (ts * ts) - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)),
    )
    K = skew(r)
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + 0.5 * K + coef[..., None, None] * (K @ K)


def quat_from_matrix(R: FloatArray) -> FloatArray:
    """Unit quaternions (..., 4) as (x, y, z, w) with w >= 0, from rotations (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([tr, m00, m11, m22], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty((*R.shape[:-2], 4))
    # branch w
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    qw = np.stack(
        [
            (R[..., 2, 1] - R[..., 1, 2]) / s,
            (R[..., 0, 2] - R[..., 2, 0]) / s,
            (R[..., 1, 0] - R[..., 0, 1]) / s,
            0.25 * s,
        ],
        axis=-1,
    )
    sx = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-300)) * 2.0
    qx = np.stack(
        [
            0.25 * sx,
            (R[..., 0, 1] + R[..., 1, 0]) / sx,
            (R[..., 0, 2] + R[..., 2, 0]) / sx,
            (R[..., 2, 1] - R[..., 1, 2]) / sx,
        ],
        axis=-1,
    )
    sy = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 1e-300)) * 2.0
    qy = np.stack(
        [
            (R[..., 0, 1] + R[..., 1, 0]) / sy,
            0.25 * sy,
            (R[..., 1, 2] + R[..., 2, 1]) / sy,
            (R[..., 0, 2] - R[..., 2, 0]) / sy,
        ],
        axis=-1,
    )
    sz = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 1e-300)) * 2.0
    qz = np.stack(
        [
            (R[..., 0, 2] + R[..., 2, 0]) / sz,
            (R[..., 1, 2] + R[..., 2, 1]) / sz,
            0.25 * sz,
            (R[..., 1, 0] - R[..., 0, 1]) / sz,
        ],
        axis=-1,
    )
    q = np.where((k == 0)[..., None], qw, q)
    q = np.where((k == 1)[..., None], qx, q)
    q = np.where((k == 2)[..., None], qy, q)
    q = np.where((k == 3)[..., None], qz, q)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where((q[..., 3] < 0.0)[..., None], -q, q)


def matrix_from_quat(q: FloatArray) -> FloatArray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) in (x, y, z, w) order (normalised)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rpy_from_matrix(R: FloatArray) -> FloatArray:
    """Roll, pitch, yaw (..., 3) [rad] with ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (URDF / Pinocchio)."""
    R = np.asarray(R, dtype=float)
    pitch = np.arctan2(-R[..., 2, 0], np.hypot(R[..., 0, 0], R[..., 1, 0]))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    # roll from the second row of Rz(-yaw) R = Ry(pitch) Rx(roll), [0, cos, -sin]: exact
    # also near pitch = +-pi/2, where R[2, 1] and R[2, 2] lose their digits
    sy, cy = np.sin(yaw), np.cos(yaw)
    roll = np.arctan2(sy * R[..., 0, 2] - cy * R[..., 1, 2], cy * R[..., 1, 1] - sy * R[..., 0, 1])
    # gimbal lock: |cos(pitch)| ~ 0, put everything in yaw
    lock = np.hypot(R[..., 0, 0], R[..., 1, 0]) < 1e-10
    if np.any(lock):
        yaw_l = np.arctan2(-R[..., 0, 1], R[..., 1, 1])
        yaw = np.where(lock, yaw_l, yaw)
        roll = np.where(lock, 0.0, roll)
    return np.stack([roll, pitch, yaw], axis=-1)


def matrix_from_rpy(rpy: FloatArray) -> FloatArray:
    """Rotation matrices, shape (..., 3, 3), from roll, pitch, yaw (..., 3) [rad]: ``Rz(y) Ry(p) Rx(r)``."""
    rpy = np.asarray(rpy, dtype=float)
    r, p, y = rpy[..., 0], rpy[..., 1], rpy[..., 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty((*rpy.shape[:-1], 3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def adjoint(T: FloatArray) -> FloatArray:
    """(6, 6) adjoint of ``T`` acting on twists ``(v, w)``: ``T [xi] T^-1 = [Ad_T xi]``."""
    R = T[:3, :3]
    p = T[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[3:, 3:] = R
    A[:3, 3:] = skew(p) @ R
    return A


def exp6(xi: FloatArray) -> FloatArray:
    """Homogeneous transform of a local increment ``xi = (v, w)`` (6,): translation then rotation.

    Uses the decoupled retraction ``T = [exp3(w), v]`` whose derivative at 0 is the twist
    ``(v, w)``; this is what the base/tool columns of the Jacobian are taken with respect to.
    """
    xi = np.asarray(xi, dtype=float)
    return transform(exp3(xi[3:6]), xi[0:3])


def pose_from_xyz_quat(xyz: FloatArray, quat_xyzw: FloatArray) -> FloatArray:
    """(4, 4) transform from a translation [m] and a quaternion (x, y, z, w)."""
    return transform(
        matrix_from_quat(np.asarray(quat_xyzw, dtype=float)), np.asarray(xyz, dtype=float)
    )


def xyz_quat_from_pose(T: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Translation (3,) [m] and quaternion (x, y, z, w) with w >= 0 of a (4, 4) transform."""
    return np.array(T[:3, 3], dtype=float), quat_from_matrix(T[:3, :3])

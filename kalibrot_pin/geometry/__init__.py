"""Geometry: SO(3) / SE(3), rigid registration and small dense linear algebra (numpy only).

Rotations are (3, 3) matrices, poses (4, 4) homogeneous transforms ``T_a_b`` (the pose of
frame ``b`` in frame ``a``), quaternions ``(x, y, z, w)`` as in Pinocchio, roll-pitch-yaw
``R = Rz(yaw) Ry(pitch) Rx(roll)``. Functions take single values or stacks ``(..., 3, 3)``.
"""

from __future__ import annotations

from kalibrot_pin.geometry.linalg import pinvh, qr_pivots, solve_spd
from kalibrot_pin.geometry.registration import kabsch, project_rotation
from kalibrot_pin.geometry.se3 import (
    adjoint,
    exp3,
    exp6,
    inverse,
    jr_inv,
    log3,
    matrix_from_quat,
    matrix_from_rpy,
    pose_from_xyz_quat,
    quat_from_matrix,
    rot_x,
    rot_y,
    rot_z,
    rpy_from_matrix,
    skew,
    transform,
    xyz_quat_from_pose,
)

__all__ = [
    "adjoint",
    "exp3",
    "exp6",
    "inverse",
    "jr_inv",
    "kabsch",
    "log3",
    "matrix_from_quat",
    "matrix_from_rpy",
    "pinvh",
    "pose_from_xyz_quat",
    "project_rotation",
    "qr_pivots",
    "quat_from_matrix",
    "rot_x",
    "rot_y",
    "rot_z",
    "rpy_from_matrix",
    "skew",
    "solve_spd",
    "transform",
    "xyz_quat_from_pose",
]

"""A rigid pose as a block: the model's base and tool, a sensor's frame.

The value is a (4, 4) homogeneous transform ``T``; a step ``xi = (x, y, z, rx, ry, rz)`` is a
local increment ``T <- T · exp(xi)`` (translation along, then rotation about, the frame's own
axes). The coordinates are the translation [m] and the rotation vector [rad] of ``T``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from kalibrot_pin.geometry import exp3, exp6, jr_inv, log3, transform, xyz_quat_from_pose
from kalibrot_pin.problem.blocks.base import ANGLE, LENGTH, BoolArray, FloatArray, ParameterBlock

AXES: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True)
class PoseBlock(ParameterBlock):
    """An SE(3) pose with local increments (unbounded).

    Attributes:
        prefix: Parameter names are ``<prefix>_x ... <prefix>_rz``.
    """

    prefix: str = ""

    kind: ClassVar[str] = "pose"
    manifold: ClassVar[str] = "se3"
    additive: ClassVar[bool] = False

    @property
    def names(self) -> tuple[str, ...]:
        """``<prefix>_x, _y, _z, _rx, _ry, _rz``."""
        return tuple(f"{self.prefix}_{a}" for a in AXES)

    @property
    def units(self) -> tuple[str, ...]:
        """Three lengths [m], three angles [rad]."""
        return (LENGTH,) * 3 + (ANGLE,) * 3

    def coordinates(self, value: Any) -> FloatArray:
        """Translation (3,) [m] and rotation vector (3,) [rad] of the pose."""
        T = np.asarray(value, dtype=float)
        return np.concatenate([T[:3, 3], log3(T[:3, :3])])

    def retract(self, value: Any, delta: FloatArray) -> Any:
        """``T · exp(delta)``."""
        if not np.any(delta):
            return value
        return np.asarray(value) @ exp6(delta)

    def coordinate_jacobian(self, value: Any) -> FloatArray:
        """``[[R, 0], [0, Jr^-1(log R)]]``, the coordinates' derivative per local step.

        A local step moves the translation along the frame's own axes and the rotation
        vector through the inverse right Jacobian of SO(3).
        """
        T = np.asarray(value, dtype=float)
        out = np.zeros((6, 6))
        out[:3, :3] = T[:3, :3]
        out[3:, 3:] = jr_inv(log3(T[:3, :3]))
        return out

    def from_coordinates(self, value: Any, coords: FloatArray, which: BoolArray) -> Any:
        """The pose whose coordinates ``which`` are replaced by ``coords``."""
        if not np.any(which):
            return value
        c = self.coordinates(value)
        c[which] = coords[which]
        return transform(exp3(c[3:]), c[:3])

    def describe(self, value: Any) -> dict[str, Any]:
        """``{"xyz": [...], "quat_xyzw": [...]}``."""
        xyz, quat = xyz_quat_from_pose(np.asarray(value, dtype=float))
        return {"xyz": [float(v) for v in xyz], "quat_xyzw": [float(v) for v in quat]}


__all__ = ["AXES", "PoseBlock"]

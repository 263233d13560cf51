"""A rotation as a block: the orientation of the tracked frame in the tool frame.

The value is a (3, 3) rotation ``R``; a step ``w = (rx, ry, rz)`` [rad] is a local increment
``R <- R · exp(w)``; the coordinates are the rotation vector of ``R``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from kalibrot_pin.geometry import exp3, jr_inv, log3
from kalibrot_pin.problem.blocks.base import ANGLE, BoolArray, FloatArray, ParameterBlock


@dataclass(frozen=True)
class RotationBlock(ParameterBlock):
    """An SO(3) rotation with local increments (unbounded).

    Attributes:
        prefix: Parameter names are ``<prefix>_rx, _ry, _rz``.
    """

    prefix: str = ""

    kind: ClassVar[str] = "rotation"
    manifold: ClassVar[str] = "so3"
    additive: ClassVar[bool] = False

    @property
    def names(self) -> tuple[str, ...]:
        """``<prefix>_rx, _ry, _rz``."""
        return tuple(f"{self.prefix}_{a}" for a in ("rx", "ry", "rz"))

    @property
    def units(self) -> tuple[str, ...]:
        """Three angles [rad]."""
        return (ANGLE,) * 3

    def coordinates(self, value: Any) -> FloatArray:
        """The rotation vector (3,) [rad]."""
        return np.asarray(log3(np.asarray(value, dtype=float)), dtype=float)

    def retract(self, value: Any, delta: FloatArray) -> Any:
        """``R · exp(delta)``."""
        if not np.any(delta):
            return value
        return np.asarray(value) @ exp3(delta)

    def coordinate_jacobian(self, value: Any) -> FloatArray:
        """``Jr^-1(log R)``: the rotation vector's change per local step."""
        return np.asarray(jr_inv(self.coordinates(value)), dtype=float)

    def from_coordinates(self, value: Any, coords: FloatArray, which: BoolArray) -> Any:
        """The rotation whose rotation-vector entries ``which`` are replaced."""
        if not np.any(which):
            return value
        c = self.coordinates(value)
        c[which] = coords[which]
        return exp3(c)

    def describe(self, value: Any) -> dict[str, Any]:
        """``{"rotation_vector": [...]}`` [rad]."""
        return {"rotation_vector": [float(v) for v in self.coordinates(value)]}


__all__ = ["RotationBlock"]

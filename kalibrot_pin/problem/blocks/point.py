"""A point as a block: a marker in the tool frame, or a fixed point in the root frame.

The value is a (3,) position [m]; steps add to it. A marker sits on the robot (its
position in the tool frame, role ``"marker"``); a fixed point is a place in the world that
several configurations touch (a ball in a socket, a probe in a nest; its position in the
robot's root frame, role ``"nuisance"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from kalibrot_pin.problem.blocks.base import LENGTH, BoolArray, FloatArray, ParameterBlock


@dataclass(frozen=True)
class PointBlock(ParameterBlock):
    """A 3-D point (additive; unbounded by default, user bounds apply).

    Attributes:
        prefix: Parameter names are ``<prefix>_x, _y, _z``.
    """

    prefix: str = ""

    kind: ClassVar[str] = "point"
    manifold: ClassVar[str] = "euclidean"
    additive: ClassVar[bool] = True

    @property
    def names(self) -> tuple[str, ...]:
        """``<prefix>_x, _y, _z``."""
        return tuple(f"{self.prefix}_{a}" for a in ("x", "y", "z"))

    @property
    def units(self) -> tuple[str, ...]:
        """Three lengths [m]."""
        return (LENGTH,) * 3

    def coordinates(self, value: Any) -> FloatArray:
        """The position (3,) [m]."""
        return np.asarray(value, dtype=float).reshape(3).copy()

    def retract(self, value: Any, delta: FloatArray) -> Any:
        """``p + delta``."""
        if not np.any(delta):
            return value
        return np.asarray(value, dtype=float).reshape(3) + delta

    def from_coordinates(self, value: Any, coords: FloatArray, which: BoolArray) -> Any:
        """The position with some entries replaced."""
        p = self.coordinates(value)
        p[which] = coords[which]
        return p

    def describe(self, value: Any) -> dict[str, Any]:
        """``{"xyz": [...]}`` [m]."""
        return {"xyz": [float(v) for v in self.coordinates(value)]}


__all__ = ["PointBlock"]

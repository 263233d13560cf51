"""The DH table of the chain as a block: ``d, theta, a, alpha`` per link (``beta`` on Hayati links).

The value is the (n, 4) parameter array of a :class:`~kalibrot_pin.model.DHModel`
(columns ``d, theta, a, alpha``; ``beta`` replaces ``d`` on Hayati links); steps add to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from kalibrot_pin.model import DHModel
from kalibrot_pin.problem.blocks.base import (
    ANGLE,
    DEFAULT_ANGLE_BOUND,
    DEFAULT_LENGTH_BOUND,
    LENGTH,
    BoolArray,
    FloatArray,
    ParameterBlock,
)


@dataclass(frozen=True)
class DHBlock(ParameterBlock):
    """The DH parameters of a chain (additive, bounded by default).

    Attributes:
        model: The nominal model: its structure gives the names, units and owners.
        prefix: Prefix of the parameter names (``"sensor_"``: ``sensor_d1, ...``), for the
            extra chains of a problem; ``""`` for the main chain.
    """

    model: DHModel = field(default=None, compare=False)  # type: ignore[assignment]
    prefix: str = ""

    kind: ClassVar[str] = "dh"
    manifold: ClassVar[str] = "euclidean"
    additive: ClassVar[bool] = True

    @classmethod
    def of(cls, model: DHModel, name: str = "dh", prefix: str = "") -> DHBlock:
        """The DH block of ``model``."""
        return cls(name=name, role="robot", owner=model.name, model=model, prefix=prefix)

    @property
    def names(self) -> tuple[str, ...]:
        """``d1, theta1, a1, alpha1, ...`` (``beta<i>`` on Hayati links), with the prefix."""
        return tuple(self.prefix + n for n in self.model.parameter_names)

    @property
    def units(self) -> tuple[str, ...]:
        """Lengths ``d``, ``a`` [m]; angles ``theta``, ``alpha``, ``beta`` [rad]."""
        out = []
        for h in self.model.hayati:
            out += [ANGLE if h else LENGTH, ANGLE, LENGTH, ANGLE]
        return tuple(out)

    def owners(self) -> tuple[str, ...]:
        """The joint of each parameter."""
        return tuple(j for j in self.model.joint_names for _ in range(4))

    def joint_offsets(self) -> tuple[str, ...]:
        """Names of the joint zero offsets: ``theta<i>`` (revolute), ``d<i>`` (prismatic)."""
        return tuple(self.prefix + n for n in self.model.joint_offset_names)

    def coordinates(self, value: Any) -> FloatArray:
        """The flat parameter vector (4 n,)."""
        return np.asarray(value, dtype=float).reshape(-1).copy()

    def retract(self, value: Any, delta: FloatArray) -> Any:
        """``value + delta`` (reshaped to (n, 4))."""
        if not np.any(delta):
            return value
        return (np.asarray(value).reshape(-1) + delta).reshape(-1, 4)

    def from_coordinates(self, value: Any, coords: FloatArray, which: BoolArray) -> Any:
        """The parameters with some entries replaced."""
        flat = np.asarray(value, dtype=float).reshape(-1).copy()
        flat[which] = coords[which]
        return flat.reshape(-1, 4)

    def default_bounds(self, value: Any) -> tuple[FloatArray, FloatArray]:
        """Nominal +- :data:`DEFAULT_LENGTH_BOUND` m (lengths), +- :data:`DEFAULT_ANGLE_BOUND` rad."""
        x = np.asarray(value, dtype=float).reshape(-1)
        half = np.array(
            [DEFAULT_ANGLE_BOUND if u == ANGLE else DEFAULT_LENGTH_BOUND for u in self.units]
        )
        return x - half, x + half


__all__ = ["DHBlock"]

"""The extension family of parameter blocks: what every block of parameters knows.

A calibration estimates several named **blocks** of parameters: the DH table of the chain,
the model's base and tool, each sensor's frame, each marker, and nuisance parameters such
as fixed points and planes. A block knows its parameter names, their units, the manifold
it lives on, its default bounds, how to read its flat coordinates off a value and how to
retract a step onto a value. Everything that loops over parameters (the layout, the
solvers, the identifiability code, the report) asks the blocks; nothing else computes an
offset into the parameter vector or guesses a unit from a name.

A new block is one module with a subclass of :class:`ParameterBlock` and an entry in
:data:`kalibrot_pin.problem.blocks.BLOCK_TYPES`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

LENGTH = "m"
"""Unit of a length coordinate [m]."""
ANGLE = "rad"
"""Unit of an angle coordinate [rad]."""
UNITS: tuple[str, ...] = (LENGTH, ANGLE)

ROLES: tuple[str, ...] = ("robot", "sensor", "marker", "nuisance")
"""What a block describes: the robot itself (exported into the calibrated URDF), a
sensor's pose, a marker on the robot, or a nuisance of the measurement set-up (a fixed
point, a plane): estimated, reported, but not part of the robot."""

DEFAULT_LENGTH_BOUND = 0.1
"""Half-width [m] of the default bounds of a DH length (``d``, ``a``) around its nominal."""
DEFAULT_ANGLE_BOUND = 0.3
"""Half-width [rad] of the default bounds of a DH angle around its nominal."""


@dataclass(frozen=True)
class ParameterBlock(ABC):
    """A named block of parameters (immutable; values live in a calibration state).

    Attributes:
        name: Unique block name in a layout (``"dh"``, ``"base"``, ``"frame"``,
            ``"marker1"``, ``"point:A"``...).
        role: One of :data:`ROLES`.
        owner: What the block belongs to, for tables and reports (a joint name for DH
            parameters is given per parameter by :meth:`owners`).
    """

    name: str
    role: str
    owner: str

    kind: ClassVar[str] = ""
    """Registry key of the block type (``"dh"``, ``"pose"``, ``"rotation"``, ``"point"``,
    ``"plane"``)."""
    manifold: ClassVar[str] = "euclidean"
    """``"euclidean"`` (additive), ``"se3"``, ``"so3"`` or ``"s2xr"`` (a plane)."""
    additive: ClassVar[bool] = False
    """Whether the coordinates are the values themselves (a step adds to them), so that
    box bounds apply to them; other blocks take local increments and are unbounded."""

    @property
    @abstractmethod
    def names(self) -> tuple[str, ...]:
        """Parameter names, in the order of the block's coordinates."""

    @property
    @abstractmethod
    def units(self) -> tuple[str, ...]:
        """Unit of each coordinate: :data:`LENGTH` or :data:`ANGLE`."""

    @property
    def size(self) -> int:
        """Number of parameters."""
        return len(self.names)

    def owners(self) -> tuple[str, ...]:
        """Per parameter, the joint or object it belongs to (default: :attr:`owner`)."""
        return (self.owner,) * self.size

    @abstractmethod
    def coordinates(self, value: Any) -> FloatArray:
        """Flat coordinates (size,) of a value of this block."""

    @abstractmethod
    def retract(self, value: Any, delta: FloatArray) -> Any:
        """The value moved by the step ``delta`` (size,) in the block's tangent space.

        An all-zero step returns ``value`` itself (bit for bit).
        """

    @abstractmethod
    def from_coordinates(self, value: Any, coords: FloatArray, which: BoolArray) -> Any:
        """``value`` with the coordinates ``which`` (size,) set to ``coords`` (size,)."""

    def coordinate_jacobian(self, value: Any) -> FloatArray:
        """Derivative (size, size) of the coordinates with respect to a step at ``value``.

        Column ``j`` is ``d coordinates(retract(value, h e_j)) / dh`` at ``h = 0``: it maps
        a covariance of the steps (the solver's local coordinates) onto the coordinates
        that the result reports. Identity for additive blocks; central differences unless a
        block knows it exactly.
        """
        if self.additive:
            return np.eye(self.size)
        h = 1e-7
        out = np.empty((self.size, self.size))
        for j in range(self.size):
            d = np.zeros(self.size)
            d[j] = h
            plus = self.coordinates(self.retract(value, d))
            minus = self.coordinates(self.retract(value, -d))
            out[:, j] = (plus - minus) / (2.0 * h)
        return out

    def default_bounds(self, value: Any) -> tuple[FloatArray, FloatArray]:
        """Default box bounds (lower, upper), each (size,): unbounded unless overridden."""
        return np.full(self.size, -np.inf), np.full(self.size, np.inf)

    def scales(self) -> FloatArray:
        """Plausible range (size,) of each parameter [m or rad], where bounds are infinite.

        Twice the default half-widths: 0.2 m for lengths, 0.6 rad for angles.
        """
        return np.array(
            [
                2.0 * (DEFAULT_ANGLE_BOUND if u == ANGLE else DEFAULT_LENGTH_BOUND)
                for u in self.units
            ]
        )

    def describe(self, value: Any) -> dict[str, Any]:
        """JSON-ready description of a value (for ``RESULT.json``)."""
        return {"coordinates": [float(v) for v in self.coordinates(value)]}


__all__ = [
    "ANGLE",
    "DEFAULT_ANGLE_BOUND",
    "DEFAULT_LENGTH_BOUND",
    "LENGTH",
    "ROLES",
    "UNITS",
    "ParameterBlock",
]

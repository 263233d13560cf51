"""A plane as a block: a table or a wall that the marker touches.

The value is a (4,) array ``(n_x, n_y, n_z, d)``: the unit normal ``n`` and the offset ``d``
[m] of the plane ``{p : n · p = d}``, in the robot's root frame. The manifold is S^2 x R:
a step ``(rx, ry, d)`` tilts the normal by the rotation ``exp((rx, ry, 0))`` about the
axes of the plane's own frame ``R`` (the smallest rotation taking ``e_z`` to ``n``) and adds
to the offset. The coordinates are the first two components of the rotation vector of
``R`` [rad] (its third is zero) and ``d`` [m].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from kalibrot_pin.geometry import exp3
from kalibrot_pin.problem.blocks.base import ANGLE, LENGTH, BoolArray, FloatArray, ParameterBlock

E_Z = np.array([0.0, 0.0, 1.0])


def plane_frame(normal: FloatArray) -> FloatArray:
    """The smallest rotation (3, 3) taking ``e_z`` to the unit ``normal`` (3,)."""
    n = np.asarray(normal, dtype=float)
    return np.asarray(exp3(tilt_vector(n)))


def tilt_vector(normal: FloatArray) -> FloatArray:
    """Rotation vector (3,) [rad] of the smallest rotation from ``e_z`` to ``normal`` (z = 0)."""
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    axis = np.cross(E_Z, n)
    s = float(np.linalg.norm(axis))
    angle = float(np.arctan2(s, n[2]))
    if s < 1e-15:
        return np.zeros(3) if n[2] > 0 else np.array([np.pi, 0.0, 0.0])
    return axis / s * angle


def fit_plane(points: FloatArray) -> FloatArray:
    """Least-squares plane (4,) ``(n, d)`` through points (P, 3) [m], with ``n_z >= 0``."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    c = P.mean(axis=0)
    _, _, Vt = np.linalg.svd(P - c)
    n = Vt[-1]
    if n[2] < 0 or (n[2] == 0 and (n[1] < 0 or (n[1] == 0 and n[0] < 0))):
        n = -n
    return np.concatenate([n, [float(n @ c)]])


@dataclass(frozen=True)
class PlaneBlock(ParameterBlock):
    """A plane ``n · p = d`` (unbounded).

    Attributes:
        prefix: Parameter names are ``<prefix>_rx, _ry, _d``.
    """

    prefix: str = ""

    kind: ClassVar[str] = "plane"
    manifold: ClassVar[str] = "s2xr"
    additive: ClassVar[bool] = False

    @property
    def names(self) -> tuple[str, ...]:
        """``<prefix>_rx, _ry, _d``."""
        return (f"{self.prefix}_rx", f"{self.prefix}_ry", f"{self.prefix}_d")

    @property
    def units(self) -> tuple[str, ...]:
        """Two angles [rad], one length [m]."""
        return (ANGLE, ANGLE, LENGTH)

    def coordinates(self, value: Any) -> FloatArray:
        """Tilt of the normal (2,) [rad] and offset [m]."""
        v = np.asarray(value, dtype=float)
        w = tilt_vector(v[:3])
        return np.array([w[0], w[1], v[3]])

    def tangent(self, value: Any) -> FloatArray:
        """Derivative (3, 2) of the normal with respect to the two tilt steps."""
        R = plane_frame(np.asarray(value, dtype=float)[:3])
        return np.stack([-R[:, 1], R[:, 0]], axis=1)

    def retract(self, value: Any, delta: FloatArray) -> Any:
        """The normal tilted by ``exp((delta_0, delta_1, 0))`` in the plane's frame, ``d + delta_2``."""
        if not np.any(delta):
            return value
        v = np.asarray(value, dtype=float)
        R = plane_frame(v[:3])
        n = R @ exp3(np.array([delta[0], delta[1], 0.0])) @ E_Z
        return np.concatenate([n / np.linalg.norm(n), [v[3] + delta[2]]])

    def from_coordinates(self, value: Any, coords: FloatArray, which: BoolArray) -> Any:
        """The plane with some coordinates replaced."""
        if not np.any(which):
            return value
        c = self.coordinates(value)
        c[which] = coords[which]
        n = exp3(np.array([c[0], c[1], 0.0])) @ E_Z
        return np.concatenate([n, [c[2]]])

    def describe(self, value: Any) -> dict[str, Any]:
        """``{"normal": [...], "offset": d}`` (the plane ``normal · p = offset`` [m])."""
        v = np.asarray(value, dtype=float)
        return {"normal": [float(x) for x in v[:3]], "offset": float(v[3])}


__all__ = ["PlaneBlock", "fit_plane", "plane_frame", "tilt_vector"]

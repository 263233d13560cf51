"""Value types of a calibration: parameter-space points, observations, normal equations.

A :class:`CalibrationState` holds one value per parameter block of a
:class:`~kalibrot_pin.problem.layout.ParameterLayout` (the DH parameters, the base and tool
poses, the sensor frames, the markers, fixed points, planes). See
:mod:`kalibrot_pin.problem.problem` for the measurement models.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.geometry import transform
from kalibrot_pin.model import DHModel
from kalibrot_pin.problem.layout import ParameterLayout

FloatArray = NDArray[np.float64]

DH_BLOCK = "dh"
"""Name of the block of the chain's DH parameters."""
BASE_BLOCK = "base"
"""Name of the block of the model's own base pose ``T_world_DH0``."""
TOOL_BLOCK = "tool"
"""Name of the block of the model's own tool pose ``T_DHn_tool``."""
FRAME_BLOCK = "frame"
"""Name of the block of the (default) sensor's frame ``T_sensor_world``."""
MARKER_ROTATION_BLOCK = "marker_rot"
"""Name of the block of the tracked frame's rotation ``R_X`` in the tool frame."""


def dh_block(chain: str = "") -> str:
    """Name of the DH block of chain ``chain`` (``""``: the main chain, ``"dh"``)."""
    return DH_BLOCK if not chain else f"{DH_BLOCK}:{chain}"


def base_block(chain: str = "") -> str:
    """Name of the base-pose block of chain ``chain`` (``""``: the main chain, ``"base"``)."""
    return BASE_BLOCK if not chain else f"{BASE_BLOCK}:{chain}"


def tool_block(chain: str = "") -> str:
    """Name of the tool-pose block of chain ``chain`` (``""``: the main chain, ``"tool"``)."""
    return TOOL_BLOCK if not chain else f"{TOOL_BLOCK}:{chain}"


def marker_block(k: int) -> str:
    """Name of the block of marker ``k`` (1-based), its position in the tool frame."""
    return f"marker{k}"


def frame_block(sensor: str) -> str:
    """Name of the frame block of sensor ``sensor`` (``""``: the default sensor)."""
    return FRAME_BLOCK if not sensor else f"{FRAME_BLOCK}:{sensor}"


def point_block(label: str) -> str:
    """Name of the block of the fixed point ``label`` (in the model's world frame)."""
    return f"point:{label}"


def plane_block(label: str) -> str:
    """Name of the block of the plane ``label`` (in the model's world frame)."""
    return f"plane:{label}"


@dataclass(frozen=True, eq=False)
class CalibrationState:
    """A point of the parameter space: one value per parameter block (immutable).

    Attributes:
        layout: The parameter layout (the blocks).
        values: Block name -> value (DH parameters (n, 4); poses (4, 4); rotations (3, 3);
            points (3,) [m]; planes (4,) ``(n, d)``).
    """

    layout: ParameterLayout
    values: Mapping[str, Any]

    def with_values(self, values: Mapping[str, Any]) -> CalibrationState:
        """A state of the same layout with other values."""
        return CalibrationState(self.layout, dict(values))

    def replace(self, **values: Any) -> CalibrationState:
        """A copy with the values of some blocks replaced (``state.replace(frame=T)``)."""
        new = dict(self.values)
        new.update(values)
        return CalibrationState(self.layout, new)

    def coordinates(self) -> FloatArray:
        """Flat coordinates (N,) in the order of the layout's parameter names."""
        return self.layout.coordinates(self)

    def retract(self, delta: FloatArray) -> CalibrationState:
        """Apply a full-length step (N,) block by block (see the blocks' ``retract``)."""
        return self.layout.retract(self, delta)

    # ------------------------------------------------------------------ derived views
    def _cached(self, key: str, make: Any) -> Any:
        value = self.__dict__.get(key)
        if value is None:
            value = make()
            object.__setattr__(self, key, value)
        return value

    @property
    def model(self) -> DHModel:
        """The DH model of this state (the nominal structure with the DH, base, tool values)."""

        def make() -> DHModel:
            nominal = self.layout[DH_BLOCK].model  # type: ignore[attr-defined]
            return dataclasses.replace(
                nominal,
                params=self.values[DH_BLOCK],
                base=self.values[BASE_BLOCK],
                tool=self.values[TOOL_BLOCK],
            )

        return self._cached("_model", make)  # type: ignore[no-any-return]

    def chain_model(self, chain: str = "") -> DHModel:
        """The DH model of chain ``chain`` (``""``: :attr:`model`), from its three blocks.

        Extra chains (a sensor on the robot, a second arm) have the blocks
        :func:`dh_block`, :func:`base_block` and :func:`tool_block` of their name; their
        base pose is in the world frame of the chain they hang from.
        """
        if not chain:
            return self.model

        def make() -> DHModel:
            nominal = self.layout[dh_block(chain)].model  # type: ignore[attr-defined]
            return dataclasses.replace(
                nominal,
                params=self.values[dh_block(chain)],
                base=self.values[base_block(chain)],
                tool=self.values[tool_block(chain)],
            )

        return self._cached(f"_chain_model:{chain}", make)  # type: ignore[no-any-return]

    @property
    def chains(self) -> tuple[str, ...]:
        """Names of the extra chains of the layout (the main chain ``""`` not included)."""
        return tuple(
            b.name.split(":", 1)[1] for b in self.layout if b.kind == "dh" and ":" in b.name
        )

    @property
    def frame(self) -> FloatArray:
        """``T_sensor_world`` (4, 4) of the default sensor (identity when there is none)."""
        return np.asarray(self.values.get(FRAME_BLOCK, np.eye(4)), dtype=float)

    @property
    def n_markers(self) -> int:
        """Number of marker blocks K."""
        return sum(1 for b in self.layout if b.role == "marker" and b.kind == "point")

    @property
    def markers(self) -> FloatArray:
        """Marker positions in the tool frame, shape (K, 3) [m]."""
        pts = [self.values[b.name] for b in self.layout if b.role == "marker" and b.kind == "point"]
        return np.array(pts, dtype=float).reshape(-1, 3)

    @property
    def marker_rotation(self) -> FloatArray:
        """``R_X`` (3, 3), the tracked frame's orientation in the tool frame."""
        return np.asarray(self.values.get(MARKER_ROTATION_BLOCK, np.eye(3)), dtype=float)

    def marker_poses(self) -> list[FloatArray]:
        """Marker poses (4, 4) in the tool frame: marker 1 with ``R_X``, others identity."""
        markers = self.markers
        out = []
        for k in range(markers.shape[0]):
            R = self.marker_rotation if k == 0 else np.eye(3)
            out.append(transform(R, markers[k]))
        if not out:
            out.append(transform(self.marker_rotation, np.zeros(3)))
        return out

    def sensor_model(self, sensor: str = "") -> DHModel:
        """The model with ``base`` replaced by ``T_sensor_world · base`` (cached per sensor)."""
        name = frame_block(sensor)

        def make() -> DHModel:
            frame = np.asarray(self.values.get(name, np.eye(4)), dtype=float)
            return dataclasses.replace(self.model, base=frame @ self.model.base)

        return self._cached(f"_sensor_model:{name}", make)  # type: ignore[no-any-return]


_COMPARED_ARRAYS = ("q", "points", "rotations", "quaternions", "torques")
"""The arrays of :class:`Observations` that :meth:`Observations.same_measurements` compares."""


def _same_array(a: Any, b: Any) -> bool:
    """Equal arrays (NaN equal to NaN for floats), or both None."""
    if a is None or b is None:
        return a is b
    a, b = np.asarray(a), np.asarray(b)
    if a is b:
        return True
    floating = a.dtype.kind == "f" and b.dtype.kind == "f"
    return bool(np.array_equal(a, b, equal_nan=floating))


def _same_map(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Maps of the same keys and equal arrays."""
    return a.keys() == b.keys() and all(_same_array(a[k], b[k]) for k in a)


@dataclass(frozen=True, eq=False)
class Observations:
    """Validated measurement arrays in the model's joint order, and who uses which rows.

    Attributes:
        q: (M, n) joint values [rad or m].
        points: (M, K, 3) measured points [m] in their sensor's frame (NaN on rows that
            have none, e.g. fixed-point rows).
        rotations: (M, 3, 3) measured orientations, or None (NaN on rows that have none).
        quaternions: (M, 4) measured quaternions (x, y, z, w), or None.
        rows: (M,) row numbers in the source file.
        source: Name of the file, for messages.
        labels: Per-row labels (M,) by label column (``"point"``, ``"plane"``,
            ``"sensor"``); ``""`` where a row has none.
        samples: Per measurement model of the problem, the rows of the data it uses, or
            None for a model of constraints that uses no row (a known distance).
        chain_q: Per extra chain (a sensor on the robot, a second arm), its joint values
            (M, n_c) [rad or m] in that chain's joint order.
        torques: (M, n) torques [N·m, N] the main chain's joints carry at each
            configuration (for joint compliance), or None.
    """

    q: FloatArray
    points: FloatArray
    rotations: FloatArray | None
    quaternions: FloatArray | None
    rows: NDArray[np.int64]
    source: str | None
    labels: Mapping[str, NDArray[np.str_]] = dataclasses.field(default_factory=dict)
    samples: tuple[NDArray[np.int64] | None, ...] = ()
    chain_q: Mapping[str, FloatArray] = dataclasses.field(default_factory=dict)
    torques: FloatArray | None = None

    @property
    def n_samples(self) -> int:
        """Number of configurations M."""
        return int(self.q.shape[0])

    def same_measurements(self, other: Observations) -> bool:
        """Whether ``other`` holds the same measurements (equal arrays, labels, samples).

        The row numbers and the source name are not compared: they do not change a
        prediction or a residual.
        """
        if other is self:
            return True
        if len(self.samples) != len(other.samples):
            return False
        arrays = [*zip(self.samples, other.samples, strict=True)]
        arrays += [(getattr(self, f), getattr(other, f)) for f in _COMPARED_ARRAYS]
        maps = [(self.labels, other.labels), (self.chain_q, other.chain_q)]
        return all(_same_array(a, b) for a, b in arrays) and all(_same_map(a, b) for a, b in maps)

    def q_of(self, chain: str = "") -> FloatArray:
        """Joint values (M, n_c) of chain ``chain`` (``""``: the main chain, :attr:`q`)."""
        return self.q if not chain else self.chain_q[chain]

    def subset(self, idx: slice | NDArray[np.int64]) -> Observations:
        """Observations of a subset of the configurations (sample indices remapped).

        All configurations in order: these observations themselves (they are immutable).
        """
        keep = np.arange(self.n_samples)[idx]
        if keep.size == self.n_samples and np.array_equal(keep, np.arange(keep.size)):
            return self
        position = np.full(self.n_samples, -1, dtype=np.int64)
        position[keep] = np.arange(keep.size)
        samples: list[NDArray[np.int64] | None] = []
        for s in self.samples:
            if s is None:
                samples.append(None)
            else:
                p = position[s]
                samples.append(p[p >= 0])
        return Observations(
            self.q[keep],
            self.points[keep],
            None if self.rotations is None else self.rotations[keep],
            None if self.quaternions is None else self.quaternions[keep],
            self.rows[keep],
            self.source,
            {k: v[keep] for k, v in self.labels.items()},
            tuple(samples),
            {k: v[keep] for k, v in self.chain_q.items()},
            None if self.torques is None else self.torques[keep],
        )


@dataclass(frozen=True)
class NormalEquations:
    """Normal equations over a set of columns, accumulated over all samples.

    Attributes:
        H: ``J^T W J`` (N, N). g: ``J^T W r`` (N,), r = measured - predicted.
        cost: ``0.5 sum s_m`` (the linear cost). sq_norms: per-sample weighted squared norm
            s_m, all measurement models' samples concatenated in model order.
        n_residuals: Number of residual rows with non-zero weight.
        kinematics_time, accumulate_time: seconds spent in the models / in forming H, g.
    """

    H: FloatArray
    g: FloatArray
    cost: float
    sq_norms: FloatArray
    n_residuals: int
    kinematics_time: float
    accumulate_time: float


__all__ = [
    "BASE_BLOCK",
    "DH_BLOCK",
    "FRAME_BLOCK",
    "MARKER_ROTATION_BLOCK",
    "TOOL_BLOCK",
    "CalibrationState",
    "NormalEquations",
    "Observations",
    "base_block",
    "dh_block",
    "frame_block",
    "marker_block",
    "plane_block",
    "point_block",
    "tool_block",
]

"""Value types of a calibration: parameter-space points, observations, normal equations.

See :mod:`kalibrot_pin.problem` for the parameter layout and the measurement model.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class CalibrationState:
    """A point of the parameter space: model, measurement frame and markers (immutable).

    Attributes:
        model: The DH model (with its own ``base`` and ``tool``).
        frame: ``T_sensor_world`` (4, 4): pose of the model world frame in the sensor frame.
        markers: Marker positions in the tool frame, shape (K, 3) [m].
        marker_rotation: ``R_X`` (3, 3), orientation of the tracked frame in the tool frame.
    """

    model: DHModel
    frame: FloatArray
    markers: FloatArray
    marker_rotation: FloatArray

    def retract(self, delta: FloatArray) -> CalibrationState:
        """Apply a full-length increment (see the module docstring for the layout)."""
        n4 = self.model.n_params
        K = self.markers.shape[0]
        model = self.model
        changes: dict[str, object] = {}
        if np.any(delta[:n4]):
            changes["params"] = (model.vector + delta[:n4]).reshape(-1, 4)
        if np.any(delta[n4 : n4 + 6]):
            changes["base"] = model.base @ se3.exp6(delta[n4 : n4 + 6])
        if np.any(delta[n4 + 6 : n4 + 12]):
            changes["tool"] = model.tool @ se3.exp6(delta[n4 + 6 : n4 + 12])
        if changes:
            model = dataclasses.replace(model, **changes)  # type: ignore[arg-type]
        o = n4 + 12
        frame = self.frame @ se3.exp6(delta[o : o + 6]) if np.any(delta[o : o + 6]) else self.frame
        o += 6
        markers = self.markers + delta[o : o + 3 * K].reshape(K, 3)
        o += 3 * K
        R_X = self.marker_rotation
        if delta.size > o and np.any(delta[o : o + 3]):
            R_X = R_X @ se3.exp3(delta[o : o + 3])
        return CalibrationState(model, frame, markers, R_X)

    def coordinates(self, with_marker_rotation: bool = True) -> FloatArray:
        """Flat coordinates (N,) in the order of the parameter names.

        DH values, then (xyz, rotation vector) of base, tool, frame, the marker positions and
        the rotation vector of ``R_X``.
        """
        parts = [self.model.vector]
        for T in (self.model.base, self.model.tool, self.frame):
            parts += [T[:3, 3], se3.log3(T[:3, :3])]
        parts.append(self.markers.reshape(-1))
        if with_marker_rotation:
            parts.append(se3.log3(self.marker_rotation))
        return np.concatenate(parts)

    def marker_poses(self) -> list[FloatArray]:
        """Marker poses (4, 4) in the tool frame: marker 1 with ``R_X``, others identity."""
        out = []
        for k in range(self.markers.shape[0]):
            R = self.marker_rotation if k == 0 else np.eye(3)
            out.append(se3.transform(R, self.markers[k]))
        if not out:
            out.append(se3.transform(self.marker_rotation, np.zeros(3)))
        return out

    def sensor_model(self) -> DHModel:
        """The model with ``base`` replaced by ``T_sensor_world · base`` (cached)."""
        cached = self.__dict__.get("_sensor_model")
        if cached is None:
            cached = dataclasses.replace(self.model, base=self.frame @ self.model.base)
            object.__setattr__(self, "_sensor_model", cached)
        return cached


@dataclass(frozen=True, eq=False)
class Observations:
    """Validated measurement arrays, reordered to the model's joints (internal).

    Attributes:
        q: (M, n) joint values. points: (M, K, 3) [m]. rotations: (M, 3, 3) or None.
        quaternions: (M, 4) measured quaternions (x, y, z, w) or None. rows: (M,) source rows.
    """

    q: FloatArray
    points: FloatArray
    rotations: FloatArray | None
    quaternions: FloatArray | None
    rows: NDArray[np.int64]
    source: str | None

    @property
    def n_samples(self) -> int:
        """Number of configurations M."""
        return int(self.q.shape[0])

    def subset(self, idx: slice | NDArray[np.int64]) -> Observations:
        """Observations of a slice of configurations."""
        return Observations(
            self.q[idx],
            self.points[idx],
            None if self.rotations is None else self.rotations[idx],
            None if self.quaternions is None else self.quaternions[idx],
            self.rows[idx],
            self.source,
        )


@dataclass(frozen=True)
class NormalEquations:
    """Normal equations over a set of columns, accumulated over all configurations.

    Attributes:
        H: ``J^T W J`` (N, N). g: ``J^T W r`` (N,), r = measured - predicted.
        cost: ``0.5 sum rho(s_m)``. sq_norms: per-configuration weighted squared norm s_m (M,).
        n_residuals: Number of residual rows with non-zero weight.
        kinematics_time, accumulate_time: seconds spent in the chain pass / in forming H, g.
    """

    H: FloatArray
    g: FloatArray
    cost: float
    sq_norms: FloatArray
    n_residuals: int
    kinematics_time: float
    accumulate_time: float


__all__ = ["CalibrationState", "NormalEquations", "Observations"]

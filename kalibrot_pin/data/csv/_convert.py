"""Units, orientation modes and the table-to-:class:`MeasurementSet` conversion.

Applies ``length_unit`` / ``angle_unit`` (and ``prismatic_joints``), checks and
renormalises quaternions, converts roll-pitch-yaw angles to rotation matrices.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Collection, Sequence

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.data.csv._columns import _Layout, _layout
from kalibrot_pin.data.csv._table import _Table
from kalibrot_pin.data.measurements import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, DataWarning
from kalibrot_pin.geometry import se3

LENGTH_UNITS: dict[str, float] = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
ANGLE_UNITS: dict[str, float] = {"rad": 1.0, "deg": math.pi / 180.0}
QUATERNION_TOLERANCE = 1e-3
FloatArray = NDArray[np.float64]


def _unit(value: str, table: dict[str, float], what: str) -> float:
    if value not in table:
        raise DatasetError(f"`{what}` must be one of {tuple(table)}, got {value!r}")
    return table[value]


_ORIENTATION_MODES = ("auto", "require", "ignore")


def _orientation_mode(orientation: str | bool | None) -> str:
    if orientation is None:
        return "auto"
    if orientation is True:
        return "require"
    if orientation is False:
        return "ignore"
    if orientation not in _ORIENTATION_MODES:
        raise DatasetError(
            f"`orientation` must be None or one of {_ORIENTATION_MODES} (or a bool), "
            f"got {orientation!r}"
        )
    return str(orientation)


def _joint_values(
    table: _Table,
    lay: _Layout,
    prismatic_joints: Collection[str] | None,
    length: float,
    angle: float,
) -> FloatArray:
    """The joint values (M, n) in SI units (zero for an absent optional joint)."""
    V = table.values
    q = np.zeros((V.shape[0], len(lay.joints)))
    for j, col in enumerate(lay.joints):
        if col >= 0:
            q[:, j] = V[:, col]
    prismatic = set(prismatic_joints or ())
    unknown = sorted(prismatic - set(lay.joint_names))
    if unknown:
        raise DatasetError(
            f"`prismatic_joints` names {unknown}, which are not joint columns of "
            f"{table.source} ({list(lay.joint_names)})"
        )
    if length != 1.0 or angle != 1.0:
        scale = np.array([length if s in prismatic else angle for s in lay.joint_names])
        q = q * scale
    return q


def _point_values(table: _Table, lay: _Layout, length: float) -> FloatArray:
    """The measured points (M, K, 3) [m]; K = 0 without point columns."""
    M = table.values.shape[0]
    if not lay.points:
        return np.zeros((M, 0, 3))
    cols = [c for p in lay.points for c in p]
    pts = table.values[:, cols].reshape(M, len(lay.points), 3)
    return pts * length if length != 1.0 else pts


def _quaternion_rotations(
    table: _Table, columns: tuple[int, int, int, int], tolerance: float
) -> FloatArray:
    """Rotations (M, 3, 3) of the renormalised quaternions; a row of NaN stays NaN."""
    quat = table.values[:, list(columns)]
    norm = np.linalg.norm(quat, axis=1)
    bad = (np.abs(norm - 1.0) > tolerance) & np.isfinite(norm)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        names = ",".join(table.header[j] for j in columns)
        raise DatasetError(
            f"{table.source}, row {table.rows[r]}, columns {names}: quaternion norm "
            f"{norm[r]:.6g}; expected a unit quaternion (|norm - 1| <= "
            f"{tolerance:g})"
        )
    rot = se3.matrix_from_quat(quat / norm[:, None])
    rot[~np.isfinite(norm)] = np.nan
    return rot


def _rotations(table: _Table, lay: _Layout, angle: float, tolerance: float) -> FloatArray | None:
    """The measured orientations (M, 3, 3), or None without orientation columns."""
    if lay.quat is not None:
        return _quaternion_rotations(table, lay.quat, tolerance)
    if lay.rpy is None:
        return None
    rpy = table.values[:, list(lay.rpy)]
    if angle != 1.0:
        rpy = rpy * angle
    return se3.matrix_from_rpy(rpy)


def _build(
    table: _Table,
    *,
    joint_names: Sequence[str] | None,
    length_unit: str,
    angle_unit: str,
    orientation: str | bool | None,
    prismatic_joints: Collection[str] | None,
    quaternion_tolerance: float,
    stacklevel: int = 3,
    optional_joints: Collection[str] = (),
) -> MeasurementSet:
    length = _unit(length_unit, LENGTH_UNITS, "length_unit")
    angle = _unit(angle_unit, ANGLE_UNITS, "angle_unit")
    labels = table.labels or {}
    contacts = any(any(x for x in labels.get(c, ())) for c in ("point", "plane"))
    lay = _layout(
        table.header,
        table.source,
        joint_names,
        _orientation_mode(orientation),
        contacts,
        tuple(optional_joints),
    )
    if lay.ignored:
        warnings.warn(
            f"{table.source}: ignoring column(s) {list(lay.ignored)} (not joints of the "
            f"chain, not measurements)",
            DataWarning,
            stacklevel=stacklevel,
        )
    if lay.absent:
        warnings.warn(
            f"{table.source}: joint column(s) {list(lay.absent)} missing; held at zero",
            DataWarning,
            stacklevel=stacklevel,
        )
    return MeasurementSet(
        q=_joint_values(table, lay, prismatic_joints, length, angle),
        joint_names=lay.joint_names,
        points=_point_values(table, lay, length),
        rotations=_rotations(table, lay, angle, quaternion_tolerance),
        rows=table.rows,
        source=table.source,
        labels=labels or None,
    )

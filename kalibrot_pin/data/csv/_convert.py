"""Units, orientation modes and the table-to-:class:`MeasurementSet` conversion.

Applies ``length_unit`` / ``angle_unit`` (and ``prismatic_joints``), checks and
renormalises quaternions, converts roll-pitch-yaw angles to rotation matrices.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Collection, Sequence

import numpy as np

from kalibrot_pin.data.csv._columns import _layout
from kalibrot_pin.data.csv._table import _Table
from kalibrot_pin.data.measurements import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, DataWarning
from kalibrot_pin.geometry import se3

LENGTH_UNITS: dict[str, float] = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
ANGLE_UNITS: dict[str, float] = {"rad": 1.0, "deg": math.pi / 180.0}
QUATERNION_TOLERANCE = 1e-3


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
    M = V.shape[0]
    if lay.points:
        cols = [c for p in lay.points for c in p]
        pts = V[:, cols].reshape(M, len(lay.points), 3)
        if length != 1.0:
            pts = pts * length
    else:
        pts = np.zeros((M, 0, 3))
    rot = None
    if lay.quat is not None:
        quat = V[:, list(lay.quat)]
        norm = np.linalg.norm(quat, axis=1)
        bad = (np.abs(norm - 1.0) > quaternion_tolerance) & np.isfinite(norm)
        if bad.any():
            r = int(np.flatnonzero(bad)[0])
            names = ",".join(table.header[j] for j in lay.quat)
            raise DatasetError(
                f"{table.source}, row {table.rows[r]}, columns {names}: quaternion norm "
                f"{norm[r]:.6g}; expected a unit quaternion (|norm - 1| <= "
                f"{quaternion_tolerance:g})"
            )
        rot = se3.matrix_from_quat(quat / norm[:, None])
        rot[~np.isfinite(norm)] = np.nan
    elif lay.rpy is not None:
        rpy = V[:, list(lay.rpy)]
        if angle != 1.0:
            rpy = rpy * angle
        rot = se3.matrix_from_rpy(rpy)
    return MeasurementSet(
        q=q,
        joint_names=lay.joint_names,
        points=pts,
        rotations=rot,
        rows=table.rows,
        source=table.source,
        labels=labels or None,
    )

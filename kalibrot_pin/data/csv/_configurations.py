"""Tables of joint configurations or tool poses: the targets of a compensation.

The grammar is the measurement CSV's (comments, header, numeric body, units, line numbers in
every message): a **configurations** file holds one column per joint of the chain (other
columns, a time stamp or measured points, are ignored with a warning); a **poses** file
holds the tool pose ``x,y,z,qx,qy,qz,qw`` (position [length unit], unit quaternion
(x, y, z, w)) and optionally every joint column, a starting configuration per row.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.data.csv._columns import _Layout
from kalibrot_pin.data.csv._convert import (
    ANGLE_UNITS,
    LENGTH_UNITS,
    QUATERNION_TOLERANCE,
    _joint_values,
    _quaternion_rotations,
    _unit,
)
from kalibrot_pin.data.csv._read import _read_bytes
from kalibrot_pin.data.csv._table import _decode, _parse_table, _Table
from kalibrot_pin.exceptions import DatasetError, DataWarning

FloatArray = NDArray[np.float64]
PathLike = str | os.PathLike[str]

POSE_COLUMNS: tuple[str, ...] = ("x", "y", "z", "qx", "qy", "qz", "qw")
"""The columns of a tool pose: position [length unit], then the quaternion (x, y, z, w)."""


@dataclass(frozen=True, eq=False)
class Configurations:
    """Rows of a configurations or poses file, in SI units (immutable).

    Attributes:
        q: Joint values (M, n) [rad, m for prismatic joints] in the order of
            ``joint_names``, or None: a poses file without joint columns.
        joint_names: The chain's joints.
        positions: Tool positions (M, 3) [m] of a poses file, else None.
        rotations: Tool rotations (M, 3, 3) of a poses file (from the unit quaternions),
            else None.
        rows: Line numbers (M,) of the rows in the file (the header is line 1 when nothing
            precedes it).
        source: The file, for messages.
    """

    q: FloatArray | None
    joint_names: tuple[str, ...]
    positions: FloatArray | None
    rotations: FloatArray | None
    rows: NDArray[np.int64]
    source: str

    @property
    def n_rows(self) -> int:
        """Number of rows M."""
        return int(self.rows.shape[0])


def read_configurations(
    path: PathLike,
    *,
    joint_names: Sequence[str],
    poses: bool = False,
    length_unit: str = "m",
    angle_unit: str = "rad",
    prismatic_joints: Collection[str] | None = None,
    quaternion_tolerance: float = QUATERNION_TOLERANCE,
) -> Configurations:
    """Read a file of joint configurations, or of tool poses (``poses=True``).

    Args:
        path: The CSV file (the measurement CSV's grammar, ``docs/formats.md``).
        joint_names: The chain's joints: every one must have a column (``poses``: every one
            or none, the rows' starting configurations); other columns are ignored with
            one :class:`~kalibrot_pin.exceptions.DataWarning`.
        poses: Read the tool poses ``x,y,z,qx,qy,qz,qw`` (required) too.
        length_unit: Unit of ``x,y,z`` and of the ``prismatic_joints`` columns: ``"m"``,
            ``"cm"`` or ``"mm"``.
        angle_unit: Unit of the other joint columns: ``"rad"`` or ``"deg"``.
        prismatic_joints: Joints whose columns hold lengths.
        quaternion_tolerance: Largest accepted ``|norm - 1|`` of a quaternion (default
            1e-3); the accepted ones are renormalised.

    Returns:
        The rows (:class:`Configurations`), SI units.

    Raises:
        DatasetError: Unreadable file, missing columns, a value that is not a finite
            number, a quaternion that is not of unit norm (naming the file, line and column).
    """
    source = str(path)
    length = _unit(length_unit, LENGTH_UNITS, "length_unit")
    angle = _unit(angle_unit, ANGLE_UNITS, "angle_unit")
    table = _parse_table(_decode(_read_bytes(path), source), source)
    joints = tuple(str(j) for j in joint_names)
    present = _joint_header(table, joints, poses)
    if poses:
        _require_pose_columns(table)
    _warn_ignored(table, set(present) | (set(POSE_COLUMNS) if poses else set()), poses)
    q = _joints(table, joints, prismatic_joints, length, angle) if present else None
    if not poses:
        return Configurations(q, joints, None, None, table.rows, source)
    index = {c: j for j, c in enumerate(table.header)}
    _require_values(table, [index[c] for c in POSE_COLUMNS])
    positions = table.values[:, [index[c] for c in POSE_COLUMNS[:3]]] * length
    quat = (index["qx"], index["qy"], index["qz"], index["qw"])
    rotations = _quaternion_rotations(table, quat, quaternion_tolerance)
    return Configurations(q, joints, positions, rotations, table.rows, source)


def _joint_header(table: _Table, joints: tuple[str, ...], poses: bool) -> list[str]:
    """The joints the header has: all of them (a poses file: all or none)."""
    present = [j for j in joints if j in table.header]
    missing = [j for j in joints if j not in table.header]
    if missing and (not poses or present):
        seed = " (the starting configurations need every joint, or none)" if poses else ""
        raise DatasetError(
            f"{table.source}: joint column(s) {missing} missing{seed}; the header has "
            f"{list(table.header)}"
        )
    return present


def _warn_ignored(table: _Table, used: set[str], poses: bool) -> None:
    """One warning naming the columns that are neither the joints nor the pose."""
    ignored = [c for c in table.header if c not in used] + list(table.labels or ())
    if ignored:
        what = "not joints of the chain" + (", not the pose" if poses else "")
        warnings.warn(
            f"{table.source}: ignoring column(s) {ignored} ({what})", DataWarning, stacklevel=4
        )


def _require_pose_columns(table: _Table) -> None:
    """A poses file has every column of :data:`POSE_COLUMNS`."""
    missing = [c for c in POSE_COLUMNS if c not in table.header]
    if missing:
        raise DatasetError(
            f"{table.source}: pose column(s) {missing} missing; expected x,y,z,qx,qy,qz,qw "
            f"(the tool's position and unit quaternion); the header has {list(table.header)}"
        )


def _require_values(table: _Table, columns: Sequence[int]) -> None:
    """Refuse an empty cell (a labelled contact row) among ``columns`` of ``table``."""
    bad = ~np.isfinite(table.values[:, list(columns)])
    if bad.any():
        r, j = np.argwhere(bad)[0]
        raise DatasetError(
            f"{table.source}, row {table.rows[r]}, column {table.header[columns[j]]!r}: empty "
            "cell; expected a number"
        )


def _joints(
    table: _Table,
    joints: tuple[str, ...],
    prismatic_joints: Collection[str] | None,
    length: float,
    angle: float,
) -> FloatArray:
    """The joint columns (M, n) in SI units, in the order of ``joints``."""
    index = {c: j for j, c in enumerate(table.header)}
    lay = _Layout(
        joints=tuple(index[j] for j in joints),
        joint_names=joints,
        points=(),
        quat=None,
        rpy=None,
        ignored=(),
    )
    _require_values(table, lay.joints)  # an empty joint cell of a labelled (contact) row
    return _joint_values(table, lay, prismatic_joints, length, angle)


__all__ = ["POSE_COLUMNS", "Configurations", "read_configurations"]

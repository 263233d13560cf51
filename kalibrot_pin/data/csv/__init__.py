"""The measurement CSV format: read and write :class:`~kalibrot_pin.data.measurements.MeasurementSet`.

One CSV file holds one configuration per row (the format is specified in
``docs/formats.md``):

* a header row of column names (comment lines starting with ``#`` and blank lines are
  skipped anywhere; a UTF-8 BOM and CRLF line endings are accepted);
* joint columns named by joint name (``q1 .. qn`` for a bare DH model) [rad, or m for
  prismatic joints];
* measured points: ``x,y,z`` (one marker) or ``x1,y1,z1,x2,y2,z2,...`` (markers numbered
  from 1, consecutive) [m], in the measurement frame;
* optionally the orientation of ONE tracked frame (the frame of marker 1): a quaternion
  ``qx,qy,qz,qw`` (or ``qx1,qy1,qz1,qw1``; Hamilton, scalar last) or roll-pitch-yaw
  ``phix,phiy,phiz`` (or ``phix1,phiy1,phiz1``; ``R = Rz(phiz) Ry(phiy) Rx(phix)``) [rad].

Units are metres and radians unless ``length_unit`` / ``angle_unit`` say otherwise:
``length_unit`` scales the point columns (and the joint columns listed in
``prismatic_joints``), ``angle_unit`` scales the roll-pitch-yaw columns and every joint
column not listed in ``prismatic_joints``. Quaternion columns have no unit.

:func:`read_configurations` reads the same grammar without measurements: joint columns
alone (configurations to reach), or tool poses ``x,y,z,qx,qy,qz,qw`` with optional joint
columns (``kalibrot-pin compensate``).

Every value is checked before any work; every problem is a
:class:`~kalibrot_pin.exceptions.DatasetError` naming the file, the line number in the file
(the header is line 1 when nothing precedes it) and the column.
"""

from __future__ import annotations

from kalibrot_pin.data.csv._columns import TIME_COLUMNS as TIME_COLUMNS
from kalibrot_pin.data.csv._configurations import (
    POSE_COLUMNS,
    Configurations,
    read_configurations,
)
from kalibrot_pin.data.csv._convert import ANGLE_UNITS, LENGTH_UNITS
from kalibrot_pin.data.csv._convert import QUATERNION_TOLERANCE as QUATERNION_TOLERANCE
from kalibrot_pin.data.csv._read import parse_measurements, read_kalibrot_pair, read_measurements
from kalibrot_pin.data.csv._table import HUGE_VALUE
from kalibrot_pin.data.csv._write import write_measurements

__all__ = [
    "POSE_COLUMNS",
    "Configurations",
    "HUGE_VALUE",
    "LENGTH_UNITS",
    "ANGLE_UNITS",
    "parse_measurements",
    "read_configurations",
    "read_kalibrot_pair",
    "read_measurements",
    "write_measurements",
]

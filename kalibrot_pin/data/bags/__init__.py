"""ROS bags in, measurement sets out: still windows averaged into calibration rows.

A campaign recorded in ROS is a bag: ``sensor_msgs/JointState`` at 100-1000 Hz and one or
more measurement streams (a tracker's or motion capture's point or pose, a camera's target
pose, on ``/tf`` or its own topic), each on its own clock, the robot moving between still
poses. :func:`import_bag` finds the still windows (every joint slower than a threshold for a
minimum time), averages the joints and each measurement over each window (points: mean;
orientations: the quaternion average), keeps their spread as a quality figure, leaves out
the windows without a measurement (occlusion) or with a spread beyond a limit, estimates the
clock offset of each measurement stream from the motion, and labels windows as the fixed
points of a ball-in-socket campaign (time ranges or a ``std_msgs/String`` topic).

The bag is read with ``rosbags`` (pure Python; ROS 1 ``.bag``, ROS 2 sqlite3 and mcap),
the optional extra ``pip install -e '.[ros]'``, imported only when a bag is read. Times are
seconds since the bag's first message; lengths metres, angles radians; quaternions
(x, y, z, w). The format of the written files is in ``docs/ros.md``.
"""

from __future__ import annotations

from kalibrot_pin.data.bags._clock import OffsetEstimate
from kalibrot_pin.data.bags._import import (
    CLOCKS,
    MARGIN,
    MAX_ANGLE_SPREAD,
    MAX_OFFSET,
    MAX_SPREAD,
    MIN_STILL,
    MIN_WINDOW_SAMPLES,
    SPEED_SOURCES,
    SPEED_SPAN,
    STILL_SPEED,
    WINDOW_STATUSES,
    BagImport,
    BagWindows,
    StillOptions,
    import_bag,
    windows_path,
)
from kalibrot_pin.data.bags._labels import PointRange
from kalibrot_pin.data.bags._read import MEASURE_TYPES, ROSBAGS_HINT, MeasureTopic, bag_files

__all__ = [
    "BagImport",
    "BagWindows",
    "CLOCKS",
    "MARGIN",
    "MAX_ANGLE_SPREAD",
    "MAX_OFFSET",
    "MAX_SPREAD",
    "MEASURE_TYPES",
    "MIN_WINDOW_SAMPLES",
    "MIN_STILL",
    "MeasureTopic",
    "OffsetEstimate",
    "PointRange",
    "ROSBAGS_HINT",
    "SPEED_SOURCES",
    "SPEED_SPAN",
    "STILL_SPEED",
    "StillOptions",
    "WINDOW_STATUSES",
    "bag_files",
    "import_bag",
    "windows_path",
]

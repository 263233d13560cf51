"""Reading measurements: CSV text, CSV files and Kalibrot ``Q_*.csv`` / ``P_m_*.csv`` pairs."""

from __future__ import annotations

import math
import os
from collections.abc import Collection, Sequence
from pathlib import Path

import numpy as np

from kalibrot_pin.data.csv._columns import _measurement_kind
from kalibrot_pin.data.csv._convert import QUATERNION_TOLERANCE, _build
from kalibrot_pin.data.csv._table import _decode, _parse_table, _Table
from kalibrot_pin.data.measurements import MeasurementSet
from kalibrot_pin.exceptions import DatasetError

PathLike = str | os.PathLike[str]


def parse_measurements(
    text: str | bytes,
    *,
    source: str = "<string>",
    joint_names: Sequence[str] | None = None,
    length_unit: str = "m",
    angle_unit: str = "rad",
    orientation: str | bool | None = None,
    prismatic_joints: Collection[str] | None = None,
    quaternion_tolerance: float = QUATERNION_TOLERANCE,
) -> MeasurementSet:
    """Parse measurement CSV text (the content of a file); see :func:`read_measurements`.

    Args:
        text: The CSV content, as text or as the raw bytes of a file (UTF-8).
        source: Name used in error messages and stored in the result.
        joint_names: Expected joint columns, returned in this order (see
            :func:`read_measurements`).
        length_unit: Unit of the point columns: ``"m"``, ``"cm"`` or ``"mm"``.
        angle_unit: Unit of the roll-pitch-yaw and revolute joint columns: ``"rad"``, ``"deg"``.
        orientation: ``None``/``"auto"`` (read orientation columns if present), ``"require"``
            (or True: error without them) or ``"ignore"`` (or False: drop them).
        prismatic_joints: Names of joint columns holding lengths (scaled by ``length_unit``,
            not by ``angle_unit``).
        quaternion_tolerance: Largest accepted ``|norm - 1|`` of a quaternion; smaller
            deviations are renormalised.

    Returns:
        The measurements, in SI units.

    Raises:
        DatasetError: On any malformed content, naming the row and column.
    """
    return _parse(
        text,
        source=source,
        joint_names=joint_names,
        length_unit=length_unit,
        angle_unit=angle_unit,
        orientation=orientation,
        prismatic_joints=prismatic_joints,
        quaternion_tolerance=quaternion_tolerance,
        stacklevel=4,
    )


def _parse(text: str | bytes, *, source: str, stacklevel: int, **options: object) -> MeasurementSet:
    if isinstance(text, bytes | bytearray | memoryview):
        text = _decode(bytes(text), source)
    elif not isinstance(text, str):
        raise DatasetError(f"{source}: expected text or bytes, got {type(text).__name__}")
    table = _parse_table(text, source)
    return _build(table, stacklevel=stacklevel, **options)  # type: ignore[arg-type]


def _read_bytes(path: PathLike) -> bytes:
    p = Path(path)
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"{p}: file not found") from None
    except IsADirectoryError:
        raise DatasetError(f"{p}: is a directory, expected a CSV file") from None
    except OSError as err:
        raise DatasetError(f"{p}: cannot be read ({err.strerror or err})") from None


def read_measurements(
    path: PathLike,
    *,
    joint_names: Sequence[str] | None = None,
    length_unit: str = "m",
    angle_unit: str = "rad",
    orientation: str | bool | None = None,
    prismatic_joints: Collection[str] | None = None,
    quaternion_tolerance: float = QUATERNION_TOLERANCE,
    optional_joints: Collection[str] = (),
) -> MeasurementSet:
    """Read a measurement CSV file (format in ``docs/formats.md``).

    Args:
        path: The CSV file.
        joint_names: The chain's joint names. When given, these columns must all be present
            and ``q`` follows THIS order (whatever the order in the file); other columns that
            are not measurements (a timestamp, joints off the chain) are ignored with one
            :class:`~kalibrot_pin.exceptions.DataWarning`. When None, every column that is not
            a measurement column is a joint, in file order, except a time column (``t``,
            ``time``, ``timestamp``, ``stamp``), which is ignored with a warning.
        length_unit: Unit of the point columns in the file: ``"m"``, ``"cm"`` or ``"mm"``
            (also applied to the ``prismatic_joints`` columns).
        angle_unit: ``"rad"`` or ``"deg"``: unit of the roll-pitch-yaw columns and of the
            joint columns not listed in ``prismatic_joints``.
        orientation: ``None``/``"auto"``, ``"require"`` or ``"ignore"`` (see
            :func:`parse_measurements`).
        prismatic_joints: Names of joint columns that hold lengths.
        quaternion_tolerance: Largest accepted ``|norm - 1|`` of a quaternion (default 1e-3);
            the accepted ones are renormalised.
        optional_joints: Joints of ``joint_names`` that the file may lack (a torso that
            did not move and was not logged): held at zero, named in one
            :class:`~kalibrot_pin.exceptions.DataWarning`.

    Returns:
        A :class:`MeasurementSet` with ``rows`` = line numbers in the file and ``source`` = path.

    Raises:
        DatasetError: Unreadable file or malformed content (the message names the file,
            row and column and what was expected).
    """
    source = str(path)
    return _parse(
        _read_bytes(path),
        stacklevel=4,
        source=source,
        joint_names=joint_names,
        length_unit=length_unit,
        angle_unit=angle_unit,
        orientation=orientation,
        prismatic_joints=prismatic_joints,
        quaternion_tolerance=quaternion_tolerance,
        optional_joints=optional_joints,
    )


def read_kalibrot_pair(
    q_csv: PathLike,
    p_csv: PathLike,
    *,
    quaternion_tolerance: float = QUATERNION_TOLERANCE,
) -> MeasurementSet:
    """Join a Kalibrot joint file ``Q_*.csv`` and its pose file ``P_m_*.csv``.

    Args:
        q_csv: Joint values, header ``q1..qn``, one configuration per row [rad or m].
        p_csv: Flange poses in the base frame, header ``x,y,z,qx,qy,qz,qw`` (same row count).
        quaternion_tolerance: Largest accepted ``|norm - 1|``; the noisy Kalibrot files
            (``*_3.csv``, additive noise of 0.05 per component, not renormalised) need
            about 0.3. Accepted quaternions are renormalised.

    Returns:
        One marker (the flange origin) with its orientation; ``rows`` are line numbers in
        both files (they share them), ``source`` names both files.

    Raises:
        DatasetError: Malformed files or different row counts.
    """
    qs, ps = str(q_csv), str(p_csv)
    qt = _parse_table(_decode(_read_bytes(q_csv), qs), qs)
    bad = [c for c in qt.header if _measurement_kind(c) is not None]
    if bad:
        raise DatasetError(f"{qs}: joint file has measurement column(s) {bad}; expected q1..qn")
    pt = _parse_table(_decode(_read_bytes(p_csv), ps), ps)
    if pt.values.shape[0] != qt.values.shape[0]:
        raise DatasetError(
            f"{qs} has {qt.values.shape[0]} data rows but {ps} has {pt.values.shape[0]}; "
            "expected one pose per joint configuration"
        )
    if not np.array_equal(qt.rows, pt.rows):
        k = int(np.flatnonzero(qt.rows != pt.rows)[0])
        raise DatasetError(
            f"{qs} and {ps}: data row {k + 1} is on line {qt.rows[k]} in one file and "
            f"{pt.rows[k]} in the other; expected the same layout"
        )
    clash = sorted(set(qt.header) & set(pt.header))
    if clash:
        raise DatasetError(f"{qs} and {ps} share column name(s) {clash}")
    for col in ("x", "y", "z", "qx", "qy", "qz", "qw"):
        if col not in pt.header:
            raise DatasetError(f"{ps}: column {col!r} missing; expected x,y,z,qx,qy,qz,qw")
    _check_quaternion_norms(pt, ps, quaternion_tolerance)
    table = _Table(
        header=qt.header + pt.header,
        values=np.hstack([qt.values, pt.values]),
        rows=qt.rows,
        source=f"{qs} + {ps}",
    )
    return _build(
        table,
        joint_names=qt.header,
        length_unit="m",
        angle_unit="rad",
        orientation="require",
        prismatic_joints=None,
        quaternion_tolerance=quaternion_tolerance,
    )


def _check_quaternion_norms(pt: _Table, ps: str, tolerance: float) -> None:
    """Refuse quaternions off unit length by more than ``tolerance``, naming the option."""
    cols = [pt.header.index(c) for c in ("qx", "qy", "qz", "qw")]
    dev = np.abs(np.linalg.norm(pt.values[:, cols], axis=1) - 1.0)
    if not np.all(np.isfinite(dev)) or not np.any(dev > tolerance):
        return  # non-finite cells are named by _build
    r = int(np.flatnonzero(dev > tolerance)[0])
    k = int(np.argmax(dev))
    head = (
        f"{ps}, row {pt.rows[r]}, columns qx,qy,qz,qw: quaternion norm "
        f"{np.linalg.norm(pt.values[r, cols]):.6g}; expected a unit quaternion (|norm - 1| <= "
        f"{tolerance:g})"
    )
    if dev[k] >= 0.5:  # not noise: no tolerance makes these rotations
        raise DatasetError(f"{head}; row {pt.rows[k]} is {dev[k]:.3g} off: not a quaternion?")
    step = 10.0 ** math.floor(math.log10(dev[k]))
    suggest = math.ceil(dev[k] / step) * step
    raise DatasetError(
        f"{head}; the largest |norm - 1| in the file is {dev[k]:.3g}: quaternion_tolerance="
        f"{suggest:.2g} accepts and renormalises them (read_kalibrot_pair's argument, or "
        "measurements.quaternion_tolerance in a dataset.json)"
    )

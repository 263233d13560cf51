"""The measurement CSV format: read and write :class:`~kalibrot_pin.measurements.MeasurementSet`.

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

Every value is checked before any work; every problem is a
:class:`~kalibrot_pin.exceptions.DatasetError` naming the file, the line number in the file
(the header is line 1 when nothing precedes it) and the column.
"""

from __future__ import annotations

import logging
import math
import os
import re
import warnings
from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin import _se3
from kalibrot_pin._io import write_text_atomic
from kalibrot_pin.exceptions import DatasetError, DataWarning, OutputError
from kalibrot_pin.measurements import MeasurementSet

__all__ = [
    "HUGE_VALUE",
    "LENGTH_UNITS",
    "ANGLE_UNITS",
    "parse_measurements",
    "read_kalibrot_pair",
    "read_measurements",
    "write_measurements",
]

logger = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
PathLike = str | os.PathLike[str]

LENGTH_UNITS: dict[str, float] = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
ANGLE_UNITS: dict[str, float] = {"rad": 1.0, "deg": math.pi / 180.0}
HUGE_VALUE = 1e6
"""Largest accepted magnitude of any value in a measurement file (1e6 m or rad)."""
QUATERNION_TOLERANCE = 1e-3
TIME_COLUMNS: frozenset[str] = frozenset({"t", "time", "timestamp", "stamp", "time_s"})
"""Column names ignored (with a :class:`DataWarning`) when the joint names are not given."""

_POINT_RE = re.compile(r"^([xyz])(\d*)$")
_QUAT_RE = re.compile(r"^q([xyzw])(\d*)$")
_RPY_RE = re.compile(r"^phi([xyz])(\d*)$")
_NUMBER_RE = re.compile(
    r"^\s*[-+]?(\d+\.?\d*([eE][-+]?\d+)?|\.\d+([eE][-+]?\d+)?|nan|inf)\s*$", re.I
)


# --------------------------------------------------------------------------- text and table
def _decode(data: bytes, source: str) -> str:
    """UTF-8 text of a file's bytes (BOM dropped); errors name the line and byte."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        col = err.start - (data.rfind(b"\n", 0, err.start) + 1) + 1
        raise DatasetError(
            f"{source}, row {line}: byte 0x{data[err.start]:02x} at character {col} is not "
            "valid UTF-8; expected a UTF-8 (or ASCII) text file"
        ) from None
    return text[1:] if text.startswith("\ufeff") else text


@dataclass(frozen=True)
class _Table:
    """A validated numeric table: header names, values (M, C) and file line numbers (M,)."""

    header: tuple[str, ...]
    values: FloatArray
    rows: NDArray[np.int64]
    source: str


def _is_skipped(line: str) -> bool:
    s = line.strip()
    return not s or s.startswith("#")


def _looks_like_number(cell: str) -> bool:
    if _NUMBER_RE.match(cell):
        return True
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _parse_header(line: str, line_no: int, source: str) -> tuple[str, ...]:
    cells = [c.strip() for c in line.split(",")]
    cells = [c[1:-1].strip() if len(c) >= 2 and c[0] == c[-1] == '"' else c for c in cells]
    if len(cells) == 1 and (";" in cells[0] or "\t" in cells[0]):
        sep = "';'" if ";" in cells[0] else "a tab"
        raise DatasetError(
            f"{source}, row {line_no}: the header is one column separated by {sep}; "
            "expected comma-separated values"
        )
    for j, c in enumerate(cells):
        if not c:
            raise DatasetError(
                f"{source}, row {line_no}, column {j + 1}: empty column name in the header; "
                "expected a name for every column"
            )
        if _looks_like_number(c):
            raise DatasetError(
                f"{source}, row {line_no}, column {j + 1}: header cell {c!r} is a number; "
                "expected a header row of column names (e.g. q1,q2,x,y,z) before the data"
            )
        if any(ch in c for ch in "\"'\x00") or not c.isprintable():
            raise DatasetError(
                f"{source}, row {line_no}, column {j + 1}: column name {c!r} has quotes or "
                "control characters; expected a plain name"
            )
    seen: dict[str, int] = {}
    for j, c in enumerate(cells):
        if c in seen:
            raise DatasetError(
                f"{source}, row {line_no}: column name {c!r} appears twice (columns "
                f"{seen[c] + 1} and {j + 1}); expected unique names"
            )
        seen[c] = j
    return tuple(cells)


def _scan_rows(
    lines: Sequence[str], line_nos: Sequence[int], header: tuple[str, ...], source: str
) -> FloatArray:
    """Slow row-by-row parse that names the first bad row and column (fallback path)."""
    ncol = len(header)
    out = np.empty((len(lines), ncol))
    for r, (line, ln) in enumerate(zip(lines, line_nos, strict=True)):
        cells = line.split(",")
        if len(cells) != ncol:
            hint = ""
            if len(cells) == 1 and (";" in line or "\t" in line):
                hint = "; expected comma-separated values"
            raise DatasetError(
                f"{source}, row {ln}: {len(cells)} field(s) but the header has {ncol} columns{hint}"
            )
        for j, cell in enumerate(cells):
            if not cell.strip():
                raise DatasetError(
                    f"{source}, row {ln}, column {header[j]!r}: empty cell; expected a number"
                )
            try:
                out[r, j] = float(cell)
            except ValueError:
                raise DatasetError(
                    f"{source}, row {ln}, column {header[j]!r}: expected a number, got "
                    f"{cell.strip()[:40]!r}"
                ) from None
    return out


def _parse_table(text: str, source: str) -> _Table:
    """Header + numeric body of a comma-separated text, fully validated."""
    if text.startswith("\ufeff"):
        text = text[1:]
    if not text or text.isspace():
        raise DatasetError(f"{source}: the file is empty; expected a header row and data rows")
    if "\r" in text:
        text = text.replace("\r\n", "\n")
        if "\r" in text:
            line = text.count("\n", 0, text.index("\r")) + 1
            raise DatasetError(
                f"{source}, row {line}: carriage return without line feed (old Mac line "
                "endings?); expected LF or CRLF line endings"
            )
    lines = text.split("\n")
    while lines and not lines[-1].strip():
        lines.pop()
    quick = "\n#" not in text and "\n\n" not in text and not re.match(r"\s*#", text)
    values: FloatArray | None = None
    hint: int | None = None
    n_body = -1
    for attempt in ("quick", "filtered") if quick else ("filtered",):
        if attempt == "quick":
            h = next(i for i, ln in enumerate(lines) if not _is_skipped(ln))
            body = lines[h + 1 :]
            rows = np.arange(h + 2, h + 2 + len(body), dtype=np.int64)
        else:
            keep = [i for i, ln in enumerate(lines) if not _is_skipped(ln)]
            if not keep:
                raise DatasetError(f"{source}: no header row (only comments or blank lines)")
            h = keep[0]
            body = [lines[i] for i in keep[1:]]
            rows = np.asarray(keep[1:], dtype=np.int64) + 1
            if len(body) == n_body:  # nothing was filtered: parsing again would fail again
                break
        header = _parse_header(lines[h], h + 1, source)
        if not body:
            raise DatasetError(f"{source}: the header has no data rows below it")
        n_body = len(body)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                parsed = np.loadtxt(body, delimiter=",", comments=None, ndmin=2, dtype=float)
            if parsed.shape == (len(body), len(header)):
                values = parsed
                break
        except (ValueError, TypeError, UserWarning, OverflowError) as err:
            m = re.search(r"at row (\d+)", str(err))
            hint = int(m.group(1)) if m else None
    if values is None:
        if hint is not None:  # look near the row numpy complained about first
            lo, hi = max(0, hint - 2), min(len(body), hint + 2)
            _scan_rows(body[lo:hi], rows[lo:hi].tolist(), header, source)
        values = _scan_rows(body, rows.tolist(), header, source)
    finite = np.isfinite(values)
    if not finite.all():
        r, j = np.argwhere(~finite)[0]
        raise DatasetError(
            f"{source}, row {rows[r]}, column {header[j]!r}: value {values[r, j]} is not "
            "finite; expected a finite number"
        )
    huge = np.abs(values) > HUGE_VALUE
    if huge.any():
        r, j = np.argwhere(huge)[0]
        raise DatasetError(
            f"{source}, row {rows[r]}, column {header[j]!r}: value {values[r, j]:.6g} is too "
            f"large (|value| > {HUGE_VALUE:g}); expected metres and radians (check the unit)"
        )
    return _Table(header, values, rows, source)


# --------------------------------------------------------------------------- column layout
@dataclass(frozen=True)
class _Layout:
    joints: tuple[int, ...]
    joint_names: tuple[str, ...]
    points: tuple[tuple[int, int, int], ...]
    quat: tuple[int, int, int, int] | None
    rpy: tuple[int, int, int] | None
    ignored: tuple[str, ...]


def _measurement_kind(name: str) -> tuple[str, str, int | None] | None:
    """(kind, axis, marker number or None) of a measurement column name, else None."""
    for kind, rx in (("point", _POINT_RE), ("quat", _QUAT_RE), ("rpy", _RPY_RE)):
        m = rx.match(name)
        if m:
            num = m.group(2)
            return kind, m.group(1), (int(num) if num else None)
    return None


def _layout(
    header: tuple[str, ...],
    source: str,
    joint_names: Sequence[str] | None,
    orientation: str,
) -> _Layout:
    index = {c: j for j, c in enumerate(header)}
    given = None if joint_names is None else tuple(str(s) for s in joint_names)
    if given is not None and len(set(given)) != len(given):
        dup = sorted({s for s in given if given.count(s) > 1})
        raise DatasetError(f"`joint_names` must be unique; repeated: {dup}")
    reserved = set(given or ())
    groups: dict[tuple[str, int | None], dict[str, int]] = {}
    others: list[str] = []
    for j, c in enumerate(header):
        if c in reserved:
            continue
        mk = _measurement_kind(c)
        if mk is None:
            others.append(c)
            continue
        kind, axis, num = mk
        groups.setdefault((kind, num), {})[axis] = j
    # points ---------------------------------------------------------------
    point_keys = sorted((k for k in groups if k[0] == "point"), key=lambda k: k[1] or 0)
    nums = [k[1] for k in point_keys]
    if None in nums and 1 in nums:
        raise DatasetError(
            f"{source}: header has both unnumbered x,y,z and numbered x1,y1,z1 columns; "
            "expected one marker naming scheme"
        )
    if None in nums and len(nums) > 1:
        raise DatasetError(
            f"{source}: header mixes unnumbered x,y,z with numbered markers {nums[1:]}; "
            "expected x1,y1,z1,x2,... when there are several markers"
        )
    points: list[tuple[int, int, int]] = []
    for key in point_keys:
        cols = groups[key]
        suffix = "" if key[1] is None else str(key[1])
        missing = [f"{a}{suffix}" for a in "xyz" if a not in cols]
        if missing:
            have = [f"{a}{suffix}" for a in "xyz" if a in cols]
            raise DatasetError(
                f"{source}: point columns {have} without {missing}; expected all of "
                f"x{suffix},y{suffix},z{suffix}"
            )
        points.append((cols["x"], cols["y"], cols["z"]))
    numbered = [n for n in nums if n is not None]
    if numbered and numbered != list(range(1, len(numbered) + 1)):
        raise DatasetError(
            f"{source}: markers are numbered {numbered}; expected consecutive numbers from 1 "
            f"(x1,y1,z1, x2,y2,z2, ...)"
        )
    # orientation ----------------------------------------------------------
    quat = rpy = None
    ori_keys = [k for k in groups if k[0] != "point"]
    for kind, num in ori_keys:
        if num not in (None, 1):
            names = "qx,qy,qz,qw" if kind == "quat" else "phix,phiy,phiz"
            raise DatasetError(
                f"{source}: orientation columns for marker {num} ({kind}); only the orientation "
                f"of the frame of marker 1 is supported ({names} or numbered 1)"
            )
    if len(ori_keys) > 1:
        kinds = {k for k, _ in ori_keys}
        what = "both quaternion and roll-pitch-yaw" if len(kinds) > 1 else "two sets of"
        raise DatasetError(
            f"{source}: header has {what} orientation columns; expected one orientation"
        )
    if ori_keys:
        kind, num = ori_keys[0]
        cols = groups[(kind, num)]
        suffix = "" if num is None else "1"
        axes = "xyzw" if kind == "quat" else "xyz"
        prefix = "q" if kind == "quat" else "phi"
        missing = [f"{prefix}{a}{suffix}" for a in axes if a not in cols]
        if missing:
            have = [f"{prefix}{a}{suffix}" for a in axes if a in cols]
            raise DatasetError(
                f"{source}: orientation columns {have} without {missing}; expected all of "
                + ",".join(f"{prefix}{a}{suffix}" for a in axes)
            )
        if orientation != "ignore":
            if kind == "quat":
                quat = (cols["x"], cols["y"], cols["z"], cols["w"])
            else:
                rpy = (cols["x"], cols["y"], cols["z"])
    if orientation == "require" and quat is None and rpy is None:
        raise DatasetError(
            f"{source}: orientation was required but the header has no qx,qy,qz,qw or "
            "phix,phiy,phiz columns"
        )
    if not points and quat is None and rpy is None:
        raise DatasetError(
            f"{source}: no measurement columns; expected x,y,z (or x1,y1,z1,...) and/or "
            f"qx,qy,qz,qw / phix,phiy,phiz; header is {list(header)}"
        )
    # joints ---------------------------------------------------------------
    ignored: list[str] = []
    if given is not None:
        missing = [s for s in given if s not in index]
        if missing:
            raise DatasetError(
                f"{source}: joint column(s) {missing} missing; the header has {list(header)}"
            )
        jnames = given
        ignored = others
    else:
        ignored = [c for c in others if c.lower() in TIME_COLUMNS]
        jnames = tuple(c for c in others if c.lower() not in TIME_COLUMNS)
        if not jnames:
            raise DatasetError(
                f"{source}: no joint columns; expected one column per joint (e.g. q1,q2,...) "
                f"besides the measurement columns; header is {list(header)}"
            )
    if orientation == "ignore":
        ignored += [header[j] for k in ori_keys for j in groups[k].values()]
    return _Layout(
        joints=tuple(index[s] for s in jnames),
        joint_names=jnames,
        points=tuple(points),
        quat=quat,
        rpy=rpy,
        ignored=tuple(ignored),
    )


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
) -> MeasurementSet:
    length = _unit(length_unit, LENGTH_UNITS, "length_unit")
    angle = _unit(angle_unit, ANGLE_UNITS, "angle_unit")
    lay = _layout(table.header, table.source, joint_names, _orientation_mode(orientation))
    if lay.ignored:
        warnings.warn(
            f"{table.source}: ignoring column(s) {list(lay.ignored)} (not joints of the "
            f"chain, not measurements)",
            DataWarning,
            stacklevel=stacklevel,
        )
    V = table.values
    q = V[:, list(lay.joints)]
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
        bad = np.abs(norm - 1.0) > quaternion_tolerance
        if bad.any():
            r = int(np.flatnonzero(bad)[0])
            names = ",".join(table.header[j] for j in lay.quat)
            raise DatasetError(
                f"{table.source}, row {table.rows[r]}, columns {names}: quaternion norm "
                f"{norm[r]:.6g}; expected a unit quaternion (|norm - 1| <= "
                f"{quaternion_tolerance:g})"
            )
        rot = _se3.matrix_from_quat(quat / norm[:, None])
    elif lay.rpy is not None:
        rpy = V[:, list(lay.rpy)]
        if angle != 1.0:
            rpy = rpy * angle
        rot = _se3.matrix_from_rpy(rpy)
    return MeasurementSet(
        q=q,
        joint_names=lay.joint_names,
        points=pts,
        rotations=rot,
        rows=table.rows,
        source=table.source,
    )


# --------------------------------------------------------------------------- public reading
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


# --------------------------------------------------------------------------- writing
def _check_column_name(name: str) -> None:
    if (
        not name
        or name != name.strip()
        or any(ch in name for ch in ",\"'#")
        or not name.isprintable()
        or _measurement_kind(name) is not None
        or _looks_like_number(name)
    ):
        raise DatasetError(
            f"joint name {name!r} cannot be a CSV column (empty, numeric, has a comma, quote, "
            "'#' or control character, or collides with a measurement column name)"
        )


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return a.samefile(b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def write_measurements(
    path: PathLike,
    data: MeasurementSet,
    *,
    length_unit: str = "m",
    angle_unit: str = "rad",
    orientation_format: Literal["quat", "rpy"] = "quat",
    prismatic_joints: Collection[str] | None = None,
    inputs: Iterable[PathLike] = (),
    force: bool = False,
) -> Path:
    """Write measurements in the CSV format read by :func:`read_measurements`.

    The header is the joint names, then ``x,y,z`` (one marker) or ``x1,y1,z1,x2,...``
    (several), then ``qx,qy,qz,qw`` or ``phix,phiy,phiz`` (numbered ``...1`` when the markers
    are numbered) if the set has orientations. Values are written with full precision
    (shortest repr that reads back to the same float), so ``q`` and ``points`` round-trip
    exactly in SI units; rotations round-trip to ~1e-16 through the quaternion / rpy code.
    The file is written atomically (temporary file in the same directory, then rename).

    Args:
        path: Output file.
        data: The measurements.
        length_unit: Unit for the point columns (and ``prismatic_joints``): ``m``, ``cm``, ``mm``.
        angle_unit: Unit for the rpy columns and the other joint columns: ``rad`` or ``deg``.
        orientation_format: ``"quat"`` (``qx,qy,qz,qw``, ``qw >= 0``) or ``"rpy"``.
        prismatic_joints: Joint names holding lengths (see :func:`read_measurements`).
        inputs: Input files of the run; writing over one of them is refused (``data.source``
            is always considered an input).
        force: Overwrite an existing file (never an input).

    Returns:
        The path written.

    Raises:
        OutputError: The path exists (without ``force``), is an input, or cannot be written.
        DatasetError: Invalid options or joint names that cannot be CSV columns.
    """
    if not isinstance(data, MeasurementSet):
        raise DatasetError(f"`data` must be a MeasurementSet, got {type(data).__name__}")
    if orientation_format not in ("quat", "rpy"):
        raise DatasetError(
            f"`orientation_format` must be 'quat' or 'rpy', got {orientation_format!r}"
        )
    length = _unit(length_unit, LENGTH_UNITS, "length_unit")
    angle = _unit(angle_unit, ANGLE_UNITS, "angle_unit")
    out = Path(path)
    in_paths = [Path(p) for p in inputs]
    if data.source:
        in_paths += [Path(s.strip()) for s in data.source.split(" + ")]
    for p in in_paths:
        if _same_file(out, p):
            raise OutputError(f"{out}: refusing to overwrite the input file {p}")
    if out.exists() and not force:
        raise OutputError(f"{out}: file exists; pass force=True to overwrite it")
    if out.is_dir():
        raise OutputError(f"{out}: is a directory")
    for s in data.joint_names:
        _check_column_name(s)
    prismatic = set(prismatic_joints or ())
    unknown = sorted(prismatic - set(data.joint_names))
    if unknown:
        raise DatasetError(f"`prismatic_joints` names {unknown}, not joints of the data")
    M, K = data.n_samples, data.n_markers
    header = list(data.joint_names)
    blocks = [data.q]
    if length != 1.0 or angle != 1.0:
        scale = np.array([length if s in prismatic else angle for s in data.joint_names])
        blocks = [data.q / scale]
    if K == 1:
        header += ["x", "y", "z"]
    else:
        header += [f"{a}{k + 1}" for k in range(K) for a in "xyz"]
    if K:
        blocks.append(data.points.reshape(M, 3 * K) / length)
    if data.rotations is not None:
        suffix = "1" if K > 1 else ""
        if orientation_format == "quat":
            header += [f"q{a}{suffix}" for a in "xyzw"]
            blocks.append(_se3.quat_from_matrix(data.rotations))
        else:
            header += [f"phi{a}{suffix}" for a in "xyz"]
            blocks.append(_se3.rpy_from_matrix(data.rotations) / angle)
    values = np.hstack(blocks)
    if not np.all(np.isfinite(values)):
        raise DatasetError("measurements hold non-finite values after unit conversion")
    body = "\n".join(",".join(map(repr, row)) for row in values.tolist())
    text = ",".join(header) + "\n" + body + "\n"
    write_text_atomic(out, text, force=True)
    logger.info("wrote %d measurements to %s", M, out)
    return out

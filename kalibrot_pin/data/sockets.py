"""Ball-in-socket recordings: folders of joint-value files, one file per socket.

The layout of MUKCa-style campaigns (a ball on the flange seated by hand in the sockets of
a fixture, no external sensor): one folder per **placement** of the fixture, holding one
header-less CSV per **socket** (``hole_0.csv``, ``hole_1.csv``...), one row of joint values
per seating (the chain's joints in order, radians; metres for prismatic joints).

The folders are read as their authors publish them: beside a socket file ``<socket>.csv``,
a ``<socket>_pose.csv`` holds the end-effector pose the robot's own controller reported at
each seating (a position and a quaternion: 7 columns, as many as a Panda's joints, but not
joint values). It is not read as a socket: only its rows are counted against the socket's
seatings (a :class:`~kalibrot_pin.exceptions.DataWarning` when they differ). Files that are
not CSV (``comments.txt``) and hidden files (``.*``) are ignored.

:func:`read_sockets` turns such folders into one :class:`MeasurementSet` whose rows carry a
``point`` label ``<placement>/<socket>`` (every row of one socket of one placement puts the
ball at one unknown point) and, for the known distances given as ``"hole_0:hole_1=0.050"``
or ``("hole_0", "hole_1", 0.05)``, one distance per placement that has both sockets.
"""

from __future__ import annotations

import dataclasses
import numbers
import os
import re
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from kalibrot_pin.data.csv import HUGE_VALUE
from kalibrot_pin.data.measurements import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, DataWarning

SOCKET_PATTERN = "*.csv"
"""Socket files of a placement folder: every CSV file (``*.csv``, the suffix in any case,
sorted by name) but hidden files (``.*``) and the pose files ``<socket>_pose.csv``."""
_POSE_SUFFIX = "_pose"
# a value: plain ASCII decimal notation, the grammar of the measurement CSV reader
# (kalibrot_pin.data.csv) without its nan / inf, which it refuses afterwards as not finite;
# Python's float() also takes "1_0.5" and full-width or other Unicode digits
_NUMBER = re.compile(r"[-+]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][-+]?[0-9]+)?")
_NOT_FINITE = re.compile(r"[-+]?(nan|inf(inity)?)", re.IGNORECASE)
_NAME = re.compile(r"[A-Za-z0-9_.\-]+")
_NAME_RULE = "ASCII letters, digits and _ - . (the characters of a point label, without /)"
_LINE_END = re.compile(r"\r\n|\r|\n")
_EXAMPLE = "plain ASCII decimal notation, e.g. -0.25 or 1.5e-3"


def parse_distance(text: str) -> tuple[str, str, float]:
    """``"A:B=0.050"`` -> ``("A", "B", 0.05)`` (metres; labels or socket names).

    Raises:
        DatasetError: Not of the form ``A:B=number`` with a positive plain decimal number
            of at most :data:`~kalibrot_pin.data.csv.HUGE_VALUE`.
    """
    text = str(text)
    m = re.fullmatch(r"\s*([^:=\s][^:=]*?)\s*:\s*([^:=\s][^:=]*?)\s*=\s*(\S+)\s*", text)
    if m is None or not _NUMBER.fullmatch(m.group(3)):
        raise DatasetError(
            f"distance {text!r}: expected A:B=DISTANCE, e.g. hole_0:hole_1=0.050 (A and B are "
            "socket labels, the distance a plain decimal number)"
        )
    return m.group(1), m.group(2), _distance_value(float(m.group(3)), m.group(1), m.group(2))


def read_sockets(
    folders: Sequence[str | os.PathLike[str]],
    joint_names: Sequence[str],
    *,
    distances: Sequence[str | tuple[str, str, float]] = (),
    length_scale: float = 1.0,
    angle_scale: float = 1.0,
    prismatic: Sequence[bool] | None = None,
) -> MeasurementSet:
    """Read ball-in-socket recordings: one folder per placement, one CSV per socket.

    What a placement folder holds, and what is read of it:

    * ``<socket>.csv``: a socket file, read. Every ``*.csv`` (the suffix in any case) but
      the pose files; no header, one row per seating of one plain decimal number per joint
      (in the order of ``joint_names``; ASCII, ``-0.25`` or ``1.5e-3``, ``|value| <=``
      :data:`~kalibrot_pin.data.csv.HUGE_VALUE`); blank lines and ``#`` lines skipped.
    * ``<socket>_pose.csv`` beside ``<socket>.csv``: the robot's own end-effector pose at
      each seating (a position and a quaternion, 7 columns), not read;
      a :class:`~kalibrot_pin.exceptions.DataWarning` when its number of rows is not the
      socket's number of seatings (a seating may be missing from one of the two files).
      A ``*_pose.csv`` without its socket file is an error.
    * Other files (``comments.txt``) and hidden files (``.*``): ignored.

    The socket name (the file name without ``.csv``) and the placement name (the folder's
    name) must be made of ASCII letters, digits and ``_ - .``.

    Args:
        folders: Placement folders (a sequence, not one path), each one placement, all
            different folders with different names.
        joint_names: The chain's joints, the columns of every socket file.
        distances: Known distances between sockets: ``"hole_0:hole_1=0.050"`` or
            ``("hole_0", "hole_1", 0.05)`` [m]; a socket name applies in every placement
            that has it (``"front/hole_0"`` names one placement's socket).
        length_scale: Factor from the files' length unit to metres (prismatic joints).
        angle_scale: Factor from the files' angle unit to radians (revolute joints).
        prismatic: Per joint, whether it is prismatic (default: none).

    Returns:
        A :class:`MeasurementSet` without measured points, with ``point`` labels
        ``<placement>/<socket>``, the rows of each folder's socket files in file-name order
        (``rows``: the line in its file), and the distances per placement.

    Raises:
        DatasetError: No folder; a path that is not a folder, a folder given twice or two
            folders of one name; a folder without socket files, a pose file without its
            socket file, a name outside the characters above; a socket file that cannot
            be read or whose rows do not hold one plain decimal number per joint; a
            distance naming no pair of sockets; ``prismatic`` not one flag per joint. One
            line naming the folder or the file (and the row and the column), and what was
            expected.
        TypeError: ``folders`` is one path, not a sequence of folders.
    """
    if isinstance(folders, (str, bytes, os.PathLike)):
        raise TypeError(
            f"folders: expected a sequence of placement folders, got one path {str(folders)!r}"
        )
    names = tuple(str(x) for x in joint_names)
    pris = (
        np.zeros(len(names), dtype=bool) if prismatic is None else np.asarray(prismatic, dtype=bool)
    )
    if pris.shape != (len(names),):
        raise DatasetError(f"prismatic: {pris.size} flag(s) for {len(names)} joints")
    scale = np.where(pris, length_scale, angle_scale)
    qs: list[np.ndarray] = []
    labels: list[str] = []
    rows: list[int] = []
    for path, placement in _placements(folders):
        for socket, file, pose in _socket_files(path):
            q, lines = _read_joint_rows(file, names)
            if pose is not None:
                _check_pose_rows(pose, file, len(lines))
            qs.append(q * scale)
            labels += [f"{placement}/{socket}"] * len(q)
            rows += lines
    q = np.vstack(qs)
    data = MeasurementSet(
        q=q,
        joint_names=names,
        points=np.zeros((q.shape[0], 0, 3)),
        rows=np.array(rows, dtype=np.int64),
        source=", ".join(str(f) for f in folders),
        labels={"point": tuple(labels)},
    )
    return with_distances(data, distances)


def with_distances(
    data: MeasurementSet, distances: Sequence[str | tuple[str, str, float]]
) -> MeasurementSet:
    """``data`` with known distances between its fixed points added.

    A distance names two ``point`` labels of ``data`` (``"A:B=0.05"`` or ``("A", "B",
    0.05)`` [m]); for labels with a placement prefix (``front/hole_0``), a name without the
    prefix (``hole_0``) applies in every placement that has both sockets.

    Raises:
        DatasetError: A malformed distance (not positive, above
            :data:`~kalibrot_pin.data.csv.HUGE_VALUE`, between a point and itself), one that
            names no pair of fixed points, or a pair that has a distance already.
    """
    labels = data.label("point")
    known = sorted({str(x) for x in labels if x}) if labels is not None else []
    out = list(data.distances)
    for item in distances:
        a, b, d = parse_distance(item) if isinstance(item, str) else _distance_tuple(item)
        for x, y in _pairs(a, b, known):
            _check_new_pair(out, x, y, d)
            out.append((x, y, d))
    return dataclasses.replace(data, distances=tuple(out))


def _pairs(a: str, b: str, known: list[str]) -> list[tuple[str, str]]:
    """The pairs of fixed points ``known`` that ``a`` and ``b`` name (in every placement)."""
    if a in known and b in known:
        return [(a, b)]
    placements = sorted({x.split("/", 1)[0] for x in known if "/" in x})
    pairs = [
        (f"{p}/{a}", f"{p}/{b}") for p in placements if f"{p}/{a}" in known and f"{p}/{b}" in known
    ]
    if not pairs:
        raise DatasetError(
            f"distance {a}:{b}: no placement has both sockets (fixed points: {known})"
        )
    return pairs


def _distance_value(d: float, a: str, b: str) -> float:
    """``d`` [m] if a positive, finite distance of at most HUGE_VALUE between two points."""
    if not d > 0:
        raise DatasetError(f"distance {a}:{b}: the distance must be positive, got {d}")
    if not d <= HUGE_VALUE:
        raise DatasetError(
            f"distance {a}:{b}: the distance {d:g} is too large (> {HUGE_VALUE:g}); expected "
            "metres (check the unit)"
        )
    if a == b:
        raise DatasetError(f"distance {a}:{b}: names one point twice; expected two points")
    return d


def _distance_tuple(item: object) -> tuple[str, str, float]:
    """``(A, B, distance)`` checked: two names and a real number (or a plain decimal text)."""
    parts: tuple[object, ...] = tuple(item) if isinstance(item, (tuple, list)) else ()
    if len(parts) != 3:
        raise DatasetError(
            f"distance {_plain(item)}: expected 'A:B=DISTANCE' or (A, B, distance in metres)"
        )
    a, b, d = str(parts[0]), str(parts[1]), parts[2]
    if isinstance(d, str) and _NUMBER.fullmatch(d.strip()):
        d = float(d)
    if not isinstance(d, numbers.Real) or isinstance(d, bool):
        raise DatasetError(
            f"distance {a}:{b}: {_plain(d)} is not a number; expected a distance in metres"
        )
    return a, b, _distance_value(float(d), a, b)


def _plain(item: object) -> str:
    """``item`` for a message: plain text, no numpy reprs (``np.str_('a')``)."""
    if isinstance(item, (tuple, list)):
        return "(" + ", ".join(_plain(x) for x in item) + ")"
    if isinstance(item, (str, np.str_)):
        return repr(str(item))
    if isinstance(item, (numbers.Number, np.generic)):
        return str(item.item() if isinstance(item, np.generic) else item)
    return f"a {type(item).__name__}"


def _check_new_pair(out: list[tuple[str, str, float]], a: str, b: str, d: float) -> None:
    """Refuse a second distance between the points ``a`` and ``b`` (in either order)."""
    for x, y, e in out:
        if {x, y} == {a, b}:
            raise DatasetError(
                f"distance {a}:{b}={d:g}: the pair has a distance already ({x}:{y}={e:g}); "
                "expected one distance per pair of points"
            )


def _placements(folders: Sequence[str | os.PathLike[str]]) -> list[tuple[Path, str]]:
    """The placement folders and their names, checked: folders, valid and unique names."""
    out: list[tuple[Path, str]] = []
    by_name: dict[str, Path] = {}
    by_real: dict[str, Path] = {}
    for folder in folders:
        path = Path(folder)
        _check_folder(path)
        name = Path(os.path.abspath(path)).name  # "." and ".." by the folder's own name
        if not _NAME.fullmatch(name):
            raise DatasetError(
                f"{path}: the placement name {name!r} (the folder's name) has characters "
                f"other than {_NAME_RULE}; expected a name of those (e.g. front_left)"
            )
        real = os.path.realpath(path)
        if real in by_real:
            also = "" if str(by_real[real]) == str(path) else f" (also as {by_real[real]})"
            raise DatasetError(
                f"{path}: the placement folder is given twice{also}; expected each placement once"
            )
        if name in by_name:
            raise DatasetError(
                f"{path}: two placement folders are named {name!r} ({by_name[name]} and "
                f"{path}); the placement is the folder's name: expected one folder per name"
            )
        by_name[name], by_real[real] = path, path
        out.append((path, name))
    if not out:
        raise DatasetError("no placement folder given; expected one or more socket folders")
    return out


def _check_folder(path: Path) -> None:
    """Refuse a path that is not a folder, saying what it is."""
    if path.is_dir():
        return
    if path.is_symlink():
        why = "a symbolic link to nothing, or a loop of links"
    elif path.exists():
        why = "a file"
    else:
        why = "no such file or folder"
    raise DatasetError(
        f"{path}: not a folder of socket recordings ({why}); expected a placement folder "
        "holding one CSV of joint values per socket (hole_0.csv, ...)"
    )


def _socket_files(folder: Path) -> list[tuple[str, Path, Path | None]]:
    """The folder's sockets in file-name order: (name, socket file, its pose file or None)."""
    files = _csv_files(folder)
    sockets = {s: p for s, p in files.items() if not s.endswith(_POSE_SUFFIX)}
    for stem, path in files.items():
        socket = stem[: -len(_POSE_SUFFIX)]
        if stem.endswith(_POSE_SUFFIX) and socket not in sockets:
            raise DatasetError(
                f"{path}: a pose file without its socket file {socket}.csv; expected "
                f"{socket}.csv beside it (the joint values of each seating; a <socket>"
                f"{_POSE_SUFFIX}.csv holds the robot's end-effector poses and is not read)"
            )
    if not sockets:
        raise DatasetError(
            f"{folder}: no socket file ({SOCKET_PATTERN}) in the folder; expected one CSV of "
            "joint values per socket (hole_0.csv, ...)"
        )
    for stem, path in sockets.items():
        if not _NAME.fullmatch(stem):
            raise DatasetError(
                f"{path}: the socket name {stem!r} (the file name without .csv) has "
                f"characters other than {_NAME_RULE}; expected a name of those (e.g. hole_0)"
            )
    return [(s, p, files.get(s + _POSE_SUFFIX)) for s, p in sockets.items()]


def _csv_files(folder: Path) -> dict[str, Path]:
    """The folder's CSV files by name without ``.csv``, in file-name order, all regular."""
    try:
        entries = sorted(folder.iterdir(), key=lambda p: p.name)
    except OSError as err:
        raise DatasetError(
            f"{folder}: cannot list the folder ({err.strerror}); expected a readable folder"
        ) from None
    out: dict[str, Path] = {}
    for path in entries:
        if path.name.startswith(".") or path.suffix.lower() != ".csv":
            continue
        if not path.is_file():
            raise DatasetError(
                f"{path}: not a regular file (a folder, a symbolic link to nothing or a loop "
                "of links); expected a socket file of joint values (every *.csv of a "
                "placement folder is one)"
            )
        stem = path.name[: -len(".csv")]
        if stem in out:
            raise DatasetError(
                f"{path}: a second file for {stem!r} ({out[stem].name} and {path.name}); "
                "expected one file per socket"
            )
        out[stem] = path
    return out


def _read_text(path: Path) -> str:
    """The text of a socket file: UTF-8 (BOM dropped); errors name the file and the line."""
    try:
        data = path.read_bytes()
    except OSError as err:
        raise DatasetError(
            f"{path}: cannot read the file ({err.strerror}); expected a readable socket file"
        ) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise DatasetError(
            f"{path}, row {line}: not a UTF-8 text file (byte 0x{data[err.start]:02x}); "
            "expected a text file of joint values"
        ) from None
    return text.removeprefix("\ufeff")


def _read_joint_rows(path: Path, names: tuple[str, ...]) -> tuple[np.ndarray, list[int]]:
    """The rows (M, n) of a header-less CSV of one value per joint, and their lines."""
    n = len(names)
    cells: list[list[str]] = []
    lines: list[int] = []
    for line_no, line in enumerate(_LINE_END.split(_read_text(path)), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        cells.append(_row_cells(s, line_no, path, names, first=not lines))
        lines.append(line_no)
    if not lines:
        raise DatasetError(
            f"{path}: no row of joint values (empty, or only blank and # lines); expected "
            f"one row of {n} joint values per seating"
        )
    q = np.array(cells, dtype=float).reshape(len(lines), n)
    huge = ~(np.abs(q) <= HUGE_VALUE)  # 1e400 reads as inf
    if huge.any():
        r, j = (int(k) for k in np.argwhere(huge)[0])
        raise DatasetError(
            f"{path}, row {lines[r]}, column {j + 1} ({names[j]}): {cells[r][j]} is too "
            f"large (|value| > {HUGE_VALUE:g}); expected a joint value in the file's unit "
            "(radians, metres for prismatic joints; check the unit)"
        )
    return q, lines


def _row_cells(s: str, line_no: int, path: Path, names: tuple[str, ...], first: bool) -> list[str]:
    """The cells of one row (a line, stripped), checked: one plain number per joint."""
    n = len(names)
    cells = [c.strip() for c in s.split(",")]
    while cells and cells[-1] == "":
        cells.pop()
    bad = [j for j, c in enumerate(cells) if not _NUMBER.fullmatch(c)]
    if first and _is_header(cells, bad):
        raise DatasetError(
            f"{path}, row {line_no}: a header row ({s[:60]!r}: no number in it); socket files "
            f"have no header: expected one row of {n} joint values per seating"
        )
    if len(cells) != n:
        raise DatasetError(f"{path}, row {line_no}: {_count_error(s, len(cells), n)}")
    if bad:
        j = bad[0]
        where = f"{path}, row {line_no}, column {j + 1} ({names[j]})"
        raise DatasetError(_bad_cell(where, cells[j]))
    return cells


def _is_header(cells: list[str], bad: list[int]) -> bool:
    """Whether a first row looks like a header: no number in it, a cell starting a name."""
    return bool(cells) and len(bad) == len(cells) and any(c[:1].isalpha() for c in cells)


def _count_error(line: str, k: int, n: int) -> str:
    """The message for a row of ``k`` values where ``n`` joints are expected."""
    hint = ""
    if k == 1 and (";" in line or "\t" in line):
        hint = "; expected comma-separated values"
    return f"{k} value(s), expected one per joint ({n}){hint}"


def _bad_cell(where: str, cell: str) -> str:
    """The message for a cell that is not a plain decimal number."""
    if not cell:
        return f"{where}: empty cell; expected a joint value ({_EXAMPLE})"
    if _NOT_FINITE.fullmatch(cell):
        return f"{where}: {cell!r} is not finite; expected a finite joint value ({_EXAMPLE})"
    return (
        f"{where}: {cell[:40]!r} is not a plain decimal number; expected a joint value ({_EXAMPLE})"
    )


def _check_pose_rows(pose: Path, socket: Path, seatings: int) -> None:
    """Warn when a pose file's rows are not its socket file's seatings (it is not read)."""
    try:
        data = pose.read_bytes()
    except OSError as err:
        warnings.warn(
            f"{pose}: cannot read the pose file ({err.strerror}) to count its rows against "
            f"the {seatings} seating(s) of {socket.name}; it is not read (expected a "
            "readable file)",
            DataWarning,
            stacklevel=4,
        )
        return
    rows = sum(1 for ln in data.splitlines() if ln.strip() and not ln.lstrip().startswith(b"#"))
    if rows != seatings:
        warnings.warn(
            f"{pose}: {rows} row(s) of robot poses for {seatings} seating(s) in "
            f"{socket.name}, expected one of each per seating; the pose file is not read, "
            f"but {socket.name} may lack seatings (or the pose file hold extra rows): check "
            "the recording",
            DataWarning,
            stacklevel=4,
        )


__all__ = ["SOCKET_PATTERN", "parse_distance", "read_sockets", "with_distances"]

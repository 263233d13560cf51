"""Ball-in-socket recordings: folders of joint-value files, one file per socket.

The layout of MUKCa-style campaigns (a ball on the flange seated by hand in the sockets of
a fixture, no external sensor): one folder per **placement** of the fixture, holding one
header-less CSV per **socket** (``hole_0.csv``, ``hole_1.csv``...), one row of joint values
per seating (the chain's joints in order, radians; metres for prismatic joints).

:func:`read_sockets` turns such folders into one :class:`MeasurementSet` whose rows carry a
``point`` label ``<placement>/<socket>`` (every row of one socket of one placement puts the
ball at one unknown point) and, for the known distances given as ``"hole_0:hole_1=0.050"``
or ``("hole_0", "hole_1", 0.05)``, one distance per placement that has both sockets.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from kalibrot_pin.data.measurements import MeasurementSet
from kalibrot_pin.exceptions import DatasetError

SOCKET_PATTERN = "*.csv"
"""Socket files of a placement folder (every CSV file, sorted by name)."""
_NUMBER = re.compile(r"[-+]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][-+]?[0-9]+)?")  # ASCII digits only


def parse_distance(text: str) -> tuple[str, str, float]:
    """``"A:B=0.050"`` -> ``("A", "B", 0.05)`` (metres; labels or socket names).

    Raises:
        DatasetError: Not of the form ``A:B=number`` with a positive plain decimal number.
    """
    m = re.fullmatch(r"\s*([^:=\s][^:=]*?)\s*:\s*([^:=\s][^:=]*?)\s*=\s*(\S+)\s*", text)
    if m is None or not _NUMBER.fullmatch(m.group(3)):
        raise DatasetError(
            f"distance {text!r}: expected A:B=DISTANCE, e.g. hole_0:hole_1=0.050 (A and B are "
            "socket labels, the distance a plain decimal number)"
        )
    d = float(m.group(3))
    if not d > 0:
        raise DatasetError(f"distance {text!r}: the distance must be positive, got {d}")
    return m.group(1), m.group(2), d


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

    Args:
        folders: Placement folders, each holding one header-less CSV per socket (every
            ``*.csv``, sorted): one row of joint values per seating, in the order of
            ``joint_names``.
        joint_names: The chain's joints, the columns of every file.
        distances: Known distances between sockets: ``"hole_0:hole_1=0.050"`` or
            ``("hole_0", "hole_1", 0.05)`` [m]; a socket name applies in every placement
            that has it (``"front/hole_0"`` names one placement's socket).
        length_scale: Factor from the files' length unit to metres (prismatic joints).
        angle_scale: Factor from the files' angle unit to radians (revolute joints).
        prismatic: Per joint, whether it is prismatic (default: none).

    Returns:
        A :class:`MeasurementSet` without measured points, with ``point`` labels
        ``<placement>/<socket>`` and the distances per placement.

    Raises:
        DatasetError: A folder without socket files, a file whose rows do not have one
            plain decimal number per joint, a distance naming no socket (one line naming
            the file, the row and the column).
    """
    names = tuple(joint_names)
    n = len(names)
    pris = np.zeros(n, dtype=bool) if prismatic is None else np.asarray(prismatic, dtype=bool)
    scale = np.where(pris, length_scale, angle_scale)
    qs: list[np.ndarray] = []
    labels: list[str] = []
    rows: list[int] = []
    seen: set[str] = set()
    for folder in folders:
        path = Path(folder)
        if not path.is_dir():
            raise DatasetError(f"{path}: not a folder of socket recordings")
        files = sorted(p for p in path.glob(SOCKET_PATTERN) if p.is_file())
        if not files:
            raise DatasetError(f"{path}: no socket file ({SOCKET_PATTERN}) in the folder")
        placement = path.name
        if placement in seen:
            raise DatasetError(f"{path}: two placement folders are named {placement!r}")
        seen.add(placement)
        for f in files:
            q, lines = _read_joint_rows(f, n)
            qs.append(q * scale)
            labels += [f"{placement}/{f.stem}"] * len(q)
            rows += lines
    q = np.vstack(qs) if qs else np.zeros((0, n))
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
        DatasetError: A malformed distance, or one that names no pair of fixed points.
    """
    labels = data.label("point")
    known = sorted({x for x in labels if x}) if labels is not None else []
    placements = sorted({x.split("/", 1)[0] for x in known if "/" in x})
    out = list(data.distances)
    for item in distances:
        a, b, d = (
            parse_distance(item)
            if isinstance(item, str)
            else (str(item[0]), str(item[1]), float(item[2]))
        )
        pairs = [(a, b)] if a in known and b in known else []
        if not pairs:
            pairs = [
                (f"{p}/{a}", f"{p}/{b}")
                for p in placements
                if f"{p}/{a}" in known and f"{p}/{b}" in known
            ]
        if not pairs:
            raise DatasetError(
                f"distance {a}:{b}: no placement has both sockets (fixed points: {known})"
            )
        out += [(x, y, d) for x, y in pairs]
    return dataclasses.replace(data, distances=tuple(out))


def _read_joint_rows(path: Path, n: int) -> tuple[np.ndarray, list[int]]:
    """The rows (M, n) of a header-less CSV of ``n`` plain decimal numbers, and their lines."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not a UTF-8 text file") from None
    out = []
    lines = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        cells = [c.strip() for c in s.split(",")]
        while cells and cells[-1] == "":
            cells.pop()
        if len(cells) != n:
            raise DatasetError(
                f"{path}, row {line_no}: {len(cells)} value(s), expected one per joint ({n})"
            )
        for col, c in enumerate(cells, start=1):
            if not _NUMBER.fullmatch(c):
                raise DatasetError(
                    f"{path}, row {line_no}, column {col}: {c!r} is not a plain decimal number"
                )
        out.append([float(c) for c in cells])
        lines.append(line_no)
    if not out:
        raise DatasetError(f"{path}: no row of joint values")
    return np.array(out), lines


__all__ = ["SOCKET_PATTERN", "parse_distance", "read_sockets", "with_distances"]

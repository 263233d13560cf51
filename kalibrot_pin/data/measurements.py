"""Measurement sets: joint values with what was measured at each configuration.

A :class:`MeasurementSet` holds M configurations of an n-joint chain and, for each, the
positions of K measured points (markers) in the **measurement frame** (the sensor's
frame: laser tracker, motion capture, camera world), and optionally the measured
orientation of one tracked frame (the frame of marker 0). Rows may instead carry a
**label**: a ``point`` label says the configuration put the marker at a fixed, unknown
point shared by all rows of that label (a ball in a socket); a ``plane`` label, on a
plane; a ``sensor`` label says which sensor measured the row's points. Such rows hold no
points (NaN). Known distances between fixed points (or markers) complete the set. Units
are SI: metres and radians (metres for prismatic joints).

Reading and writing the CSV format lives in :mod:`kalibrot_pin.data.csv`.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import joint_columns, split_table

FloatArray = NDArray[np.float64]


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


@dataclass(frozen=True, eq=False)
class MeasurementSet:
    """Joint values and measurements of M configurations (immutable).

    ``q``, ``points`` and ``rotations`` may be given as tables (pandas ``DataFrame`` s or
    alike: :func:`kalibrot_pin.model.split_table`), read by their column names: ``q``'s
    columns are matched to ``joint_names`` (any order); ``points``' columns are ``x, y, z``
    (one marker) or ``x1, y1, z1, x2, ...``; ``rotations``' columns are a quaternion
    ``qx, qy, qz, qw`` or roll-pitch-yaw angles ``phix, phiy, phiz`` [rad] (Pinocchio's
    ``R = Rz Ry Rx``). Other columns are left out; a table whose names are not these is
    refused (:class:`~kalibrot_pin.exceptions.DatasetError`), and a table with the default
    labels ``0 .. C-1`` is read by position.

    Attributes:
        q: Joint values, shape (M, n) [rad, or m for prismatic joints].
        joint_names: Names of the n joint columns, in the order of ``q``'s columns.
        points: Measured marker positions in the measurement frame, shape (M, K, 3) [m];
            K >= 1 markers. May be empty (K = 0) only when ``rotations`` is given.
        rotations: Optional measured orientation of the tracked frame (marker 0) in the
            measurement frame, shape (M, 3, 3), or None.
        rows: Row numbers in the source file (1-based, header = row 1) for messages and
            outlier reports, shape (M,); defaults to 2..M+1.
        source: Name of the file the data came from, for messages (or None).
        labels: Per-row labels by label column (:data:`LABEL_COLUMNS`: ``"point"``,
            ``"plane"``, ``"sensor"``), each a tuple of M strings (``""``: no label), or
            None. Rows with a ``point`` or ``plane`` label may hold no points (all NaN).
        distances: Known distances ``(a, b, d)`` [m] between fixed points (labels of the
            ``point`` column) or markers (``marker1``, ...).
        parts: The files of a set pooled from several (:meth:`concatenate`): ``(name,
            offset)`` pairs, offsets increasing; ``rows`` then number the lines of the files
            one after the other (as in their concatenation, headers included): a row ``r``
            with ``offset_i < r <= offset_{i+1}`` is line ``r - offset_i`` of file ``i``
            (:meth:`row_name`). Empty for one file.
    """

    q: FloatArray
    joint_names: tuple[str, ...]
    points: FloatArray
    rotations: FloatArray | None = None
    rows: NDArray[np.int64] | None = None
    source: str | None = None
    labels: Mapping[str, tuple[str, ...]] | None = None
    distances: tuple[tuple[str, str, float], ...] = ()
    parts: tuple[tuple[str, int], ...] = ()

    def __post_init__(self) -> None:
        where = f" in {self.source}" if self.source else ""
        names = tuple(str(s) for s in self.joint_names)
        q = _joint_values(self.q, names, where)
        M = q.shape[0]
        pts = _point_values(self.points, M, where)
        rot = None if self.rotations is None else _rotation_values(self.rotations, M, where)
        rows = _row_numbers(self.rows, M, where)
        labels = _check_labels(self.labels, M, where)
        contact = _contact_rows(labels, M)
        if pts.shape[1] == 0 and rot is None and not np.any(contact):
            raise DatasetError(f"measurements{where} hold neither points nor orientations")
        _check_finite(q, pts, rot, rows, contact, where)
        dists = _check_distances(self.distances, labels, where)
        parts = _check_parts(self.parts, where)
        for frozen in (q, pts, rot, rows):
            if frozen is not None:
                frozen.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "rotations", rot)
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "distances", dists)
        object.__setattr__(self, "parts", parts)

    @property
    def n_samples(self) -> int:
        """Number of configurations M."""
        return int(self.q.shape[0])

    @property
    def n_markers(self) -> int:
        """Number of measured points per configuration K."""
        return int(self.points.shape[1])

    @property
    def has_orientation(self) -> bool:
        """Whether the orientation of the tracked frame was measured."""
        return self.rotations is not None

    @property
    def sensor_rows(self) -> NDArray[np.bool_]:
        """Mask (M,) of the rows measured by a sensor (finite points or orientation)."""
        M = self.n_samples
        has = np.zeros(M, dtype=bool)
        if self.n_markers:
            has |= np.all(np.isfinite(self.points.reshape(M, 3 * self.n_markers)), axis=1)
        if self.rotations is not None:
            has |= np.all(np.isfinite(self.rotations.reshape(M, 9)), axis=1)
        return has

    def label(self, column: str) -> NDArray[np.str_] | None:
        """The labels (M,) of a label column, or None when the set has no such column."""
        if not self.labels or column not in self.labels:
            return None
        return np.asarray(self.labels[column], dtype=str)

    def __len__(self) -> int:
        return self.n_samples

    def __repr__(self) -> str:
        ori = ", orientation" if self.has_orientation else ""
        src = f", from {self.source!r}" if self.source else ""
        for key in ("point", "plane"):
            lab = self.label(key)
            if lab is not None:
                groups = sorted({x for x in lab if x})
                ori += f", {len(groups)} {key} group{'s' if len(groups) != 1 else ''}"
        return (
            f"MeasurementSet({self.n_samples} samples, {len(self.joint_names)} joints, "
            f"{self.n_markers} markers{ori}{src})"
        )

    def row_name(self, row: int) -> str:
        """How messages name source row ``row``: ``"17"``, or ``"B.csv:17"`` in a pooled set."""
        r = int(row)
        for name, offset in reversed(self.parts):
            if r > offset:
                return f"{name}:{r - offset}"
        return str(r)

    def row_names(self, rows: ArrayLike) -> list[str]:
        """:meth:`row_name` of each of ``rows``."""
        return [self.row_name(int(r)) for r in np.asarray(rows).ravel()]

    @staticmethod
    def concatenate(
        sets: Sequence[MeasurementSet], *, sensors: Sequence[str] | None = None
    ) -> MeasurementSet:
        """One set pooled from several (files of one campaign), rows named by file and line.

        Args:
            sets: The sets, each typically read from one file: the same joints (in any
                order: ``q`` follows the first set's), the same number of markers, and
                orientations in all of them or none.
            sensors: One sensor label per set (the ``sensor`` label column: each set then
                has its own sensor frame, e.g. a tracker moved between sessions), or None
                (one sensor: the sets' own ``sensor`` labels, if any, are kept).

        Returns:
            The pooled set: ``rows`` are kept unique by numbering the files' lines one after
            the other (see :attr:`parts`; :meth:`row_name` gives ``"B.csv:17"``), ``source``
            names every file, labels and known distances are joined.

        Raises:
            DatasetError: No set, or sets whose columns disagree (the message names the set
                and the columns).
        """
        if not sets:
            raise DatasetError("nothing to concatenate: expected at least one measurement set")
        if sensors is not None and len(sensors) != len(sets):
            raise DatasetError(f"{len(sensors)} sensor labels for {len(sets)} measurement sets")
        sources = [s.source or f"set {i + 1}" for i, s in enumerate(sets)]
        names = _part_names(sources)
        first = sets[0]
        joints = first.joint_names
        for data, name in zip(sets, names, strict=True):
            _check_poolable(data, name, first, names[0], sensors is not None)
        pieces = [s if s.joint_names == joints else s.reorder_joints(joints) for s in sets]
        return _pooled_set(pieces, names, " + ".join(sources), sensors)

    def subset(self, index: ArrayLike) -> MeasurementSet:
        """The measurements at ``index`` (integer indices or a boolean mask over samples)."""
        idx = np.asarray(index)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        labels = None if self.labels is None else _subset_labels(self.labels, idx)
        return dataclasses.replace(
            self,
            q=self.q[idx],
            points=self.points[idx],
            rotations=None if self.rotations is None else self.rotations[idx],
            rows=self.rows[idx] if self.rows is not None else None,
            labels=labels,
            distances=_kept_distances(self.distances, labels),
        )

    def reorder_joints(self, joint_names: Sequence[str]) -> MeasurementSet:
        """Columns of ``q`` reordered to ``joint_names`` (every name must be present)."""
        missing = [s for s in joint_names if s not in self.joint_names]
        if missing:
            where = f" {self.source}" if self.source else ""
            raise DatasetError(
                f"measurements{where} lack joint column(s) {missing}; they have {list(self.joint_names)}"
            )
        cols = [self.joint_names.index(s) for s in joint_names]
        return dataclasses.replace(self, q=self.q[:, cols], joint_names=tuple(joint_names))

    def split(
        self, test_fraction: float = 0.2, rng: np.random.Generator | int | None = 0
    ) -> tuple[MeasurementSet, MeasurementSet]:
        """Random (seeded) split into a training and a test set."""
        if not 0.0 < test_fraction < 1.0:
            raise DatasetError(f"`test_fraction` must be in (0, 1), got {test_fraction}")
        perm = _rng(rng).permutation(self.n_samples)
        n_test = max(1, int(round(test_fraction * self.n_samples)))
        return self.subset(np.sort(perm[n_test:])), self.subset(np.sort(perm[:n_test]))

    def kfold(
        self,
        k: int = 5,
        rng: np.random.Generator | int | None = 0,
        groups: Sequence[str] | None = None,
    ) -> list[tuple[MeasurementSet, MeasurementSet]]:
        """Split into k (train, test) folds of a seeded permutation.

        With ``groups`` (one label per row, e.g. :meth:`placements`), whole groups go to
        one fold: a fold holds out a placement of a fixture, never part of one.
        """
        if groups is None:
            if not 2 <= k <= self.n_samples:
                raise DatasetError(f"`k` must be in [2, {self.n_samples}], got {k}")
            perm = _rng(rng).permutation(self.n_samples)
            folds = np.array_split(perm, k)
        else:
            labels = np.asarray(groups, dtype=str)
            if labels.shape != (self.n_samples,):
                raise DatasetError(f"`groups` must have one label per row ({self.n_samples})")
            names = np.array(sorted(set(labels.tolist())))
            if not 2 <= k <= names.size:
                raise DatasetError(
                    f"`k` must be in [2, {names.size}] (the number of groups), got {k}"
                )
            order = names[_rng(rng).permutation(names.size)]
            folds = [np.flatnonzero(np.isin(labels, part)) for part in np.array_split(order, k)]
        out = []
        for i in range(k):
            test = np.sort(folds[i])
            train = np.sort(np.concatenate([folds[j] for j in range(k) if j != i]))
            out.append((self.subset(train), self.subset(test)))
        return out

    def placements(self) -> NDArray[np.str_] | None:
        """Per row, the placement of its fixed point, or None without placements.

        The placement is the part of the ``point`` label before ``/`` (``front`` for
        ``front/hole_0``, as :func:`kalibrot_pin.data.read_sockets` writes them).
        """
        labels = self.label("point")
        if labels is None or not any("/" in x for x in labels):
            return None
        return np.array([x.split("/", 1)[0] if "/" in x else "" for x in labels], dtype=str)


LABEL_COLUMNS: tuple[str, ...] = ("point", "plane", "sensor")
"""The label columns a measurement set may carry."""

_POINT_NAME = re.compile(r"^([xyz])([0-9]*)$")
_QUAT_NAME = re.compile(r"^q([xyzw])(1?)$")
_RPY_NAME = re.compile(r"^phi([xyz])(1?)$")
_QUATERNION_TOLERANCE = 1e-3


def _joint_values(q: object, names: tuple[str, ...], where: str) -> FloatArray:
    """The joint values (M, n) as a new float array, one column per name."""
    values = np.array(joint_columns(q, names, "q", where), dtype=float)
    if values.ndim != 2:
        raise DatasetError(f"`q`{where} must have shape (M, n), got {values.shape}")
    n = values.shape[1]
    if len(names) != n:
        raise DatasetError(f"`joint_names`{where} has {len(names)} names for {n} joint columns")
    return values


def _point_values(points: object, M: int, where: str) -> FloatArray:
    """The points (M, K, 3) as a new float array; (M, 3) is one marker."""
    pts = np.array(_point_table(points, where), dtype=float)
    if pts.ndim == 2 and pts.shape[1] == 3:
        pts = pts[:, None, :]
    if pts.ndim != 3 or pts.shape[0] != M or pts.shape[2] != 3:
        raise DatasetError(f"`points`{where} must have shape ({M}, K, 3), got {pts.shape}")
    return pts


def _rotation_values(rotations: object, M: int, where: str) -> FloatArray:
    """The rotations (M, 3, 3) as a new float array."""
    rot = np.array(_rotation_table(rotations, where), dtype=float)
    if rot.shape != (M, 3, 3):
        raise DatasetError(f"`rotations`{where} must have shape ({M}, 3, 3), got {rot.shape}")
    return rot


def _row_numbers(rows: object, M: int, where: str) -> NDArray[np.int64]:
    """The source row numbers (M,), 2..M+1 by default."""
    out = np.arange(2, M + 2) if rows is None else np.array(rows, dtype=np.int64)
    if out.shape != (M,):
        raise DatasetError(f"`rows`{where} must have shape ({M},), got {out.shape}")
    return out


def _contact_rows(labels: Mapping[str, tuple[str, ...]] | None, M: int) -> NDArray[np.bool_]:
    """Mask (M,) of the rows with a ``point`` or ``plane`` label."""
    contact = np.zeros(M, dtype=bool)
    for key in ("point", "plane"):
        if labels is not None and key in labels:
            contact |= np.array([bool(x) for x in labels[key]])
    return contact


def _refuse_non_finite(
    bad: NDArray[np.bool_], rows: NDArray[np.int64], what: str, where: str
) -> None:
    """Refuse the first row with a ``bad`` value (mask (M, C)), naming the attribute."""
    if np.any(bad):
        r = int(np.argwhere(bad)[0][0])
        raise DatasetError(f"`{what}`{where}, row {rows[r]}: value is not finite")


def _check_finite(
    q: FloatArray,
    pts: FloatArray,
    rot: FloatArray | None,
    rows: NDArray[np.int64],
    contact: NDArray[np.bool_],
    where: str,
) -> None:
    """Refuse non-finite values; only a contact row may lack its points (all NaN)."""
    M = q.shape[0]
    _refuse_non_finite(~np.isfinite(q), rows, "q", where)
    flat = pts.reshape(M, pts.shape[1] * 3)
    absent = np.all(np.isnan(flat), axis=1) & (pts.shape[1] > 0)
    _refuse_non_finite(~np.isfinite(flat) & ~(absent & contact)[:, None], rows, "points", where)
    if rot is None:
        return
    rflat = rot.reshape(M, 9)
    r_absent = np.all(np.isnan(rflat), axis=1)
    _refuse_non_finite(
        ~np.isfinite(rflat) & ~(r_absent & contact)[:, None], rows, "rotations", where
    )


def _check_poolable(
    data: MeasurementSet, name: str, first: MeasurementSet, first_name: str, sensors: bool
) -> None:
    """Refuse a set whose columns differ from the first set's (or sensor labels twice)."""
    joints = first.joint_names
    if set(data.joint_names) != set(joints) or len(data.joint_names) != len(joints):
        raise DatasetError(
            f"{name}: joint columns {list(data.joint_names)} differ from those of "
            f"{first_name} {list(joints)}; expected the same joint columns in every file"
        )
    if data.n_markers != first.n_markers:
        raise DatasetError(
            f"{name}: {_marker_columns(data.n_markers)} differ from those of "
            f"{first_name} ({_marker_columns(first.n_markers)}); expected the same "
            "marker columns in every file"
        )
    if data.has_orientation != first.has_orientation:
        has, lacks = (name, first_name) if data.has_orientation else (first_name, name)
        raise DatasetError(
            f"{lacks}: no orientation columns (qx,qy,qz,qw or phix,phiy,phiz), but "
            f"{has} has them; expected the same columns in every file"
        )
    if sensors and data.label("sensor") is not None:
        raise DatasetError(
            f"{name}: the rows already have sensor labels; give one sensor per file or "
            "sensor labels in the files, not both"
        )


def _pooled_set(
    pieces: Sequence[MeasurementSet],
    names: Sequence[str],
    source: str,
    sensors: Sequence[str] | None,
) -> MeasurementSet:
    """One set of the checked ``pieces`` (the same joints in the same order).

    The rows are numbered one file after the other (see :meth:`MeasurementSet.concatenate`).
    """
    labels = _pooled_labels(pieces, sensors)
    rows, parts = _pooled_rows(pieces, names)
    return MeasurementSet(
        q=np.concatenate([p.q for p in pieces]),
        joint_names=pieces[0].joint_names,
        points=np.concatenate([p.points for p in pieces]),
        rotations=_pooled_rotations(pieces),
        rows=rows,
        source=source,
        labels={k: tuple(v) for k, v in labels.items()} or None,
        distances=tuple(dict.fromkeys(d for p in pieces for d in p.distances)),
        parts=tuple(parts),
    )


def _pooled_labels(
    pieces: Sequence[MeasurementSet], sensors: Sequence[str] | None
) -> dict[str, list[str]]:
    """The labels of the pooled rows (``""`` where a set lacks a column).

    ``sensors``: one sensor label per set, replacing the sets' own, or None.
    """
    labels: dict[str, list[str]] = {}
    M = 0
    for i, data in enumerate(pieces):
        for key in (set(labels) | set(data.labels or {})) - {"sensor" if sensors else ""}:
            lab = data.label(key)
            labels.setdefault(key, [""] * M)
            labels[key] += [""] * data.n_samples if lab is None else [str(x) for x in lab]
        if sensors is not None:
            labels.setdefault("sensor", [""] * M)
            labels["sensor"] += [str(sensors[i])] * data.n_samples
        M += data.n_samples
    return labels


def _pooled_rotations(pieces: Sequence[MeasurementSet]) -> FloatArray | None:
    """The pooled sets' rotations (all have them, or none: checked before)."""
    if not pieces[0].has_orientation:
        return None
    return np.concatenate([p.rotations for p in pieces if p.rotations is not None])


def _pooled_rows(
    pieces: Sequence[MeasurementSet], names: Sequence[str]
) -> tuple[NDArray[np.int64], list[tuple[str, int]]]:
    """The pooled sets' rows, numbered one file after the other, and their parts."""
    parts: list[tuple[str, int]] = []
    set_offsets: list[int] = []
    offset = 0
    for data, name in zip(pieces, names, strict=True):
        assert data.rows is not None  # always set after validation
        set_offsets.append(offset)
        inner = data.parts or ((name, 0),)
        parts += [(n, offset + o) for n, o in inner]
        offset += int(data.rows.max(initial=0)) if data.n_samples else 0
    offsets = np.repeat(set_offsets, [p.n_samples for p in pieces])
    rows = np.concatenate([p.rows for p in pieces if p.rows is not None]) + offsets
    return rows, parts


def _subset_labels(
    labels: Mapping[str, tuple[str, ...]], idx: NDArray[np.int64]
) -> dict[str, tuple[str, ...]]:
    """The labels of the rows ``idx``."""
    return {k: tuple(np.asarray(v, dtype=object)[idx]) for k, v in labels.items()}


def _kept_distances(
    distances: tuple[tuple[str, str, float], ...],
    labels: Mapping[str, tuple[str, ...]] | None,
) -> tuple[tuple[str, str, float], ...]:
    """The known distances between the fixed points left in ``labels`` (or markers)."""
    points = set(labels.get("point", ())) if labels else set()
    return tuple(
        d for d in distances
        if all(x in points or x.startswith("marker") for x in d[:2])
    )  # fmt: skip


def _point_groups(names: Sequence[str]) -> dict[int | None, dict[str, int]]:
    """Point columns by marker number (None for ``x, y, z``): axis -> column index."""
    groups: dict[int | None, dict[str, int]] = {}
    for j, c in enumerate(names):
        m = _POINT_NAME.match(c)
        if m:
            groups.setdefault(int(m.group(2)) if m.group(2) else None, {})[m.group(1)] = j
    return groups


_POINTS_EXPECTED = "expected x, y, z (one marker) or x1, y1, z1, x2, y2, z2, ... (in any order)"


def _marker_keys(
    groups: dict[int | None, dict[str, int]], names: Sequence[str], where: str
) -> list[int | None]:
    """The markers of a table's point columns, in order: ``[None]`` or ``[1, 2, ...]``."""
    if not groups:
        raise DatasetError(
            f"`points`{where}: the table's columns {names} name no point; {_POINTS_EXPECTED}"
        )
    numbers = sorted(k for k in groups if k is not None)
    if None in groups and numbers:
        raise DatasetError(
            f"`points`{where}: the table's columns {names} mix x, y, z with numbered markers; "
            + _POINTS_EXPECTED
        )
    if numbers and numbers != list(range(1, len(numbers) + 1)):
        raise DatasetError(
            f"`points`{where}: the table's markers are numbered {numbers}; expected consecutive "
            "numbers from 1 (x1, y1, z1, x2, ...)"
        )
    return [None] if None in groups else list(numbers)


def _point_table(points: object, where: str) -> object:
    """Points (M, K, 3) of a table by its column names ``x, y, z`` or ``x1, y1, z1, x2, ...``."""
    table = split_table(points)
    if table is None:
        return points
    values, names = table
    if names is None:
        return values
    groups = _point_groups(names)
    cols: list[int] = []
    for key in _marker_keys(groups, names, where):
        suffix = "" if key is None else str(key)
        missing = [f"{a}{suffix}" for a in "xyz" if a not in groups[key]]
        if missing:
            raise DatasetError(
                f"`points`{where}: the table has no column {', '.join(missing)}; "
                + _POINTS_EXPECTED
            )
        cols += [groups[key][a] for a in "xyz"]
    return values[:, cols].reshape(len(values), len(cols) // 3, 3)


def _named_axes(names: Sequence[str] | None, pattern: re.Pattern[str]) -> dict[str, int]:
    """Axis -> column index of the columns whose name matches ``pattern``."""
    return {m.group(1): j for j, m in enumerate(pattern.match(c) for c in names or ()) if m}


def _quaternion_matrices(Q: FloatArray, where: str) -> FloatArray:
    """Rotations (M, 3, 3) of quaternions (M, 4) (x, y, z, w), renormalised."""
    norm = np.linalg.norm(Q, axis=1)
    bad = ~(np.abs(norm - 1.0) <= _QUATERNION_TOLERANCE)
    if np.any(bad):
        r = int(np.flatnonzero(bad)[0])
        raise DatasetError(
            f"`rotations`{where}, table row {r}: quaternion norm {norm[r]:.6g}; expected a "
            f"unit quaternion (|norm - 1| <= {_QUATERNION_TOLERANCE:g})"
        )
    return se3.matrix_from_quat(Q / norm[:, None])


def _rotation_table(rotations: object, where: str) -> object:
    """Rotations (M, 3, 3) of a table: quaternion ``qx, qy, qz, qw`` or ``phix, phiy, phiz``."""
    table = split_table(rotations)
    if table is None:
        return rotations
    values, names = table
    quat = _named_axes(names, _QUAT_NAME)
    rpy = _named_axes(names, _RPY_NAME)
    expected = (
        "expected quaternion columns qx, qy, qz, qw or roll-pitch-yaw columns phix, phiy, "
        "phiz [rad] (in any order), or an array (M, 3, 3)"
    )
    if names is None or (len(quat) == 4) == (len(rpy) == 3):
        shown = "have no names" if names is None else f"{names}"
        raise DatasetError(f"`rotations`{where}: the table's columns {shown}; {expected}")
    V = np.asarray(values, dtype=float)
    if len(quat) == 4:
        return _quaternion_matrices(V[:, [quat[a] for a in "xyzw"]], where)
    return se3.matrix_from_rpy(V[:, [rpy[a] for a in "xyz"]])


def _check_labels(
    labels: Mapping[str, Sequence[str]] | None, M: int, where: str
) -> dict[str, tuple[str, ...]] | None:
    if labels is None:
        return None
    if not isinstance(labels, Mapping):
        raise DatasetError(f"`labels`{where} must be a mapping column -> labels")
    out = {}
    for key, values in labels.items():
        if key not in LABEL_COLUMNS:
            raise DatasetError(
                f"`labels`{where}: unknown label column {key!r}; expected one of {LABEL_COLUMNS}"
            )
        vals = tuple("" if v is None else str(v) for v in values)
        if len(vals) != M:
            raise DatasetError(f"`labels`{where}[{key!r}] has {len(vals)} entries for {M} rows")
        out[key] = vals
    return out


def _check_parts(parts: Sequence[tuple[str, int]], where: str) -> tuple[tuple[str, int], ...]:
    out: list[tuple[str, int]] = []
    for item in parts or ():
        try:
            name, offset = item
            offset = int(offset)
        except (TypeError, ValueError):
            raise DatasetError(
                f"`parts`{where}: expected (name, row offset), got {item!r}"
            ) from None
        if out and offset <= out[-1][1]:
            raise DatasetError(f"`parts`{where}: row offsets must increase, got {list(parts)}")
        out.append((str(name), offset))
    return tuple(out)


def _part_names(sources: list[str]) -> list[str]:
    """Short names of the pooled files for messages: the file names when they differ."""
    short = [Path(s).name for s in sources]
    return short if len(set(short)) == len(short) else sources


def _marker_columns(k: int) -> str:
    if k == 0:
        return "no marker columns"
    return "1 marker (x,y,z)" if k == 1 else f"{k} markers (x1,y1,z1 ... x{k},y{k},z{k})"


def _distance(item: tuple[str, str, float], where: str) -> tuple[str, str, float]:
    """One known distance ``(a, b, d)`` with ``d > 0`` [m] (the names as given)."""
    try:
        a, b, d = item
        d = float(d)
    except (TypeError, ValueError):
        raise DatasetError(f"`distances`{where}: expected (a, b, distance), got {item!r}") from None
    if not (np.isfinite(d) and d > 0):
        raise DatasetError(f"`distances`{where}: {a}:{b} must be a positive distance, got {d}")
    return a, b, d


def _check_distances(
    distances: Sequence[tuple[str, str, float]],
    labels: Mapping[str, tuple[str, ...]] | None,
    where: str,
) -> tuple[tuple[str, str, float], ...]:
    out = []
    points = set(labels.get("point", ())) if labels else set()
    for item in distances or ():
        a, b, d = _distance(item, where)
        for x in (a, b):
            if not (x in points or str(x).startswith("marker")):
                raise DatasetError(
                    f"`distances`{where}: {x!r} is not a fixed point of the data "
                    f"({sorted(p for p in points if p)}) nor a marker"
                )
        out.append((str(a), str(b), d))
    return tuple(out)


__all__ = ["LABEL_COLUMNS", "MeasurementSet"]

"""Measurement sets: joint values with the measured points (and orientation) per configuration.

A :class:`MeasurementSet` holds M configurations of an n-joint chain and, for each, the
positions of K measured points (markers) in the **measurement frame** (the sensor's
frame: laser tracker, motion capture, camera world), and optionally the measured
orientation of one tracked frame (the frame of marker 0). Units are SI: metres and
radians (metres for prismatic joints).

Reading and writing the CSV format lives in :mod:`kalibrot_pin.data.csv`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import DatasetError

FloatArray = NDArray[np.float64]


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


@dataclass(frozen=True, eq=False)
class MeasurementSet:
    """Joint values and measurements of M configurations (immutable).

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
    """

    q: FloatArray
    joint_names: tuple[str, ...]
    points: FloatArray
    rotations: FloatArray | None = None
    rows: NDArray[np.int64] | None = None
    source: str | None = None

    def __post_init__(self) -> None:
        where = f" in {self.source}" if self.source else ""
        q = np.array(self.q, dtype=float)
        if q.ndim != 2:
            raise DatasetError(f"`q`{where} must have shape (M, n), got {q.shape}")
        M, n = q.shape
        names = tuple(str(s) for s in self.joint_names)
        if len(names) != n:
            raise DatasetError(f"`joint_names`{where} has {len(names)} names for {n} joint columns")
        pts = np.array(self.points, dtype=float)
        if pts.ndim == 2 and pts.shape[1] == 3:
            pts = pts[:, None, :]
        if pts.ndim != 3 or pts.shape[0] != M or pts.shape[2] != 3:
            raise DatasetError(f"`points`{where} must have shape ({M}, K, 3), got {pts.shape}")
        rot = None
        if self.rotations is not None:
            rot = np.array(self.rotations, dtype=float)
            if rot.shape != (M, 3, 3):
                raise DatasetError(
                    f"`rotations`{where} must have shape ({M}, 3, 3), got {rot.shape}"
                )
        if pts.shape[1] == 0 and rot is None:
            raise DatasetError(f"measurements{where} hold neither points nor orientations")
        rows = np.arange(2, M + 2) if self.rows is None else np.array(self.rows, dtype=np.int64)
        if rows.shape != (M,):
            raise DatasetError(f"`rows`{where} must have shape ({M},), got {rows.shape}")
        for name, arr in (("q", q), ("points", pts)):
            bad = ~np.isfinite(arr)
            if np.any(bad):
                r = int(np.argwhere(bad)[0][0])
                raise DatasetError(f"`{name}`{where}, row {rows[r]}: value is not finite")
        for frozen in (q, pts, rot, rows):
            if frozen is not None:
                frozen.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "rotations", rot)
        object.__setattr__(self, "rows", rows)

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

    def __len__(self) -> int:
        return self.n_samples

    def __repr__(self) -> str:
        ori = ", orientation" if self.has_orientation else ""
        src = f", from {self.source!r}" if self.source else ""
        return (
            f"MeasurementSet({self.n_samples} samples, {len(self.joint_names)} joints, "
            f"{self.n_markers} markers{ori}{src})"
        )

    def subset(self, index: ArrayLike) -> MeasurementSet:
        """The measurements at ``index`` (integer indices or a boolean mask over samples)."""
        idx = np.asarray(index)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        return dataclasses.replace(
            self,
            q=self.q[idx],
            points=self.points[idx],
            rotations=None if self.rotations is None else self.rotations[idx],
            rows=self.rows[idx] if self.rows is not None else None,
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
        self, k: int = 5, rng: np.random.Generator | int | None = 0
    ) -> list[tuple[MeasurementSet, MeasurementSet]]:
        """Split into k (train, test) folds of a seeded permutation."""
        if not 2 <= k <= self.n_samples:
            raise DatasetError(f"`k` must be in [2, {self.n_samples}], got {k}")
        perm = _rng(rng).permutation(self.n_samples)
        folds = np.array_split(perm, k)
        out = []
        for i in range(k):
            test = np.sort(folds[i])
            train = np.sort(np.concatenate([folds[j] for j in range(k) if j != i]))
            out.append((self.subset(train), self.subset(test)))
        return out

"""Markers of one rigid tool keep their distances: rows that break them, and swapped labels.

The K >= 2 markers measured per configuration all ride on the tool, so every distance
between two of them is the same in every row, up to the sensor's noise. Each pair's
distance is estimated robustly (median over the rows) with its spread (the MAD); a row whose
distances deviate by more than :data:`RIGID_SIGMAS` robust sigmas (and at least
:data:`RIGID_TOLERANCE`) holds a wrong marker. When exchanging the points of two markers
makes such a row consistent again, the two markers' labels were swapped in that row (a
motion-capture system that lost track of which marker is which): an ``"error"`` naming the
markers and the rows, since the fit would pair the wrong points with the wrong offsets.
Other inconsistent rows are a ``"warning"`` (an occluded or reflected marker?). Vectorised
over the rows; the labels are what the majority of rows say (the median).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.analysis._findings import Finding
from kalibrot_pin.data import MeasurementSet

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

RIGID_SIGMAS = 6.0
"""A marker distance deviating from its median by more than this many robust sigmas
(1.4826 MAD over the rows) breaks the rigid tool."""
RIGID_TOLERANCE = 1e-3
"""Smallest deviation [m] of a marker distance that is flagged (noise-free data have MAD 0)."""
MIN_RIGID_ROWS = 3
"""Rows with every marker measured needed for the check (a median of two rows decides
nothing)."""
_SHOWN = 12


def rigid_marker_findings(
    data: MeasurementSet, markers: Sequence[int] | None = None
) -> list[Finding]:
    """Rows whose marker distances differ from the other rows', and swapped marker labels.

    Args:
        data: The measurements (K markers per row; rows without every marker are skipped).
        markers: 1-based numbers of the markers the fit uses (default all): a finding is
            kept only when it concerns one of them (the check itself sees every marker, so
            that a swap of markers 1 and 2 is found when only marker 1 is used).

    Returns:
        Findings ``"marker_labels"`` (an error per swapped pair) and ``"rigid_markers"`` (a
        warning for the other inconsistent rows), naming the rows as :meth:`row_name` does.
    """
    K = data.n_markers
    if K < 2:
        return []
    M = data.n_samples
    flat = data.points.reshape(M, 3 * K)
    full = np.flatnonzero(np.all(np.isfinite(flat), axis=1))
    if full.size < MIN_RIGID_ROWS:
        return []
    check = _distance_check(data.points[full], full)
    bad = np.flatnonzero(np.any(check.dev > 1.0, axis=1))
    if bad.size == 0:
        return []
    fixes = _swap_fixes(check, data.points[full][bad])
    use = set(range(K)) if markers is None else {int(k) - 1 for k in markers}
    findings = _label_findings(data, check, bad, fixes, use)
    rest = bad[~fixes.any(axis=1)]
    keep = [r for r in rest if _culprits(check.dev[r] > 1.0, check.pairs, K) & use]
    if keep:
        findings.append(_rigid_warning(data, check, np.array(keep)))
    return findings


@dataclass(frozen=True, eq=False)
class _DistanceCheck:
    """The distances between the markers in the rows with every marker, and their spread.

    Attributes:
        full: Sample indices (m,) of the rows with every marker.
        pairs: The pairs of markers (0-based), in order.
        D: Distance (m, pairs) [m] of each pair in each row.
        ref: Each pair's median distance (pairs,) [m].
        tol: Each pair's tolerance (pairs,) [m].
        dev: ``|D - ref| / tol`` (m, pairs): above 1 breaks the rigid tool.
    """

    full: IntArray
    pairs: list[tuple[int, int]]
    D: FloatArray
    ref: FloatArray
    tol: FloatArray
    dev: FloatArray

    def worst(self, rows: IntArray) -> tuple[int, int]:
        """The row of ``rows`` (indices into ``full``) that deviates most, and its pair."""
        worst = rows[np.argmax(self.dev[rows].max(axis=1))]
        return int(worst), int(np.argmax(self.dev[worst]))


def _distance_check(P: FloatArray, full: IntArray) -> _DistanceCheck:
    """Robust distances of every pair of markers over the rows ``P`` (m, K, 3)."""
    pairs = list(itertools.combinations(range(P.shape[1]), 2))
    D = _pair_distances(P, pairs)  # (m, pairs)
    ref = np.median(D, axis=0)
    sigma = 1.4826 * np.median(np.abs(D - ref), axis=0)
    tol = np.maximum(RIGID_SIGMAS * sigma, RIGID_TOLERANCE)
    dev = np.abs(D - ref) / tol
    return _DistanceCheck(full, pairs, D, ref, tol, dev)


def _pair_distances(P: FloatArray, pairs: list[tuple[int, int]]) -> FloatArray:
    """Distances (m, pairs) [m] between the markers of each pair in the rows ``P`` (m, K, 3)."""
    ia = np.array([a for a, _ in pairs])
    ib = np.array([b for _, b in pairs])
    return np.linalg.norm(P[:, ia] - P[:, ib], axis=2)


def _swap_fixes(check: _DistanceCheck, P_bad: FloatArray) -> NDArray[np.bool_]:
    """Which exchanges of two markers (bad rows, pairs) make a row consistent again.

    Several for a symmetric body.
    """
    K = P_bad.shape[1]
    fixes = np.zeros((P_bad.shape[0], len(check.pairs)), dtype=bool)
    for t, (a, b) in enumerate(check.pairs):
        perm = np.arange(K)
        perm[[a, b]] = perm[[b, a]]
        Dq = _pair_distances(P_bad[:, perm], check.pairs)
        fixes[:, t] = np.all(np.abs(Dq - check.ref) <= check.tol, axis=1)
    return fixes


def _label_findings(
    data: MeasurementSet,
    check: _DistanceCheck,
    bad: IntArray,
    fixes: NDArray[np.bool_],
    use: set[int],
) -> list[Finding]:
    """An error per set of exchanges that fixes rows, when it concerns a marker in use."""
    findings: list[Finding] = []
    keys = [tuple(np.flatnonzero(f).tolist()) for f in fixes]
    for key in sorted({k for k in keys if k}):
        swaps = [check.pairs[t] for t in key]
        if any(a in use or b in use for a, b in swaps):
            rows = bad[[k == key for k in keys]]
            findings.append(_label_error(data, check, rows, swaps))
    return findings


def _label_error(
    data: MeasurementSet, check: _DistanceCheck, rows: IntArray, swaps: list[tuple[int, int]]
) -> Finding:
    """The error for the rows (indices into ``full``) that the exchanges ``swaps`` fix."""
    full, tol = check.full, check.tol
    worst, j = check.worst(rows)
    seen, usual = check.D[worst, j] * 1e3, check.ref[j] * 1e3
    a2, b2 = check.pairs[j]
    which = " or ".join(f"markers {a + 1} and {b + 1}" for a, b in swaps)
    return Finding(
        check="marker_labels",
        severity="error",
        message=(
            f"{which} look swapped in {rows.size} of {full.size} "
            f"rows ({_rows(data, full[rows])}): the distances between the markers of "
            f"the rigid tool differ there from the other rows' (|{a2 + 1}-{b2 + 1}| "
            f"{seen:.4g} mm vs {usual:.4g} mm, tolerance {tol[j] * 1e3:.3g} mm) and "
            f"exchanging {which} makes them agree; fix the marker "
            "labels of these rows, or leave the rows out "
            f"({_leave_out(data, full[rows])})"
        ),
        value=float(check.dev[worst, j] * tol[j]),
        threshold=float(tol[j]),
    )


def _rigid_warning(data: MeasurementSet, check: _DistanceCheck, rows: IntArray) -> Finding:
    """The warning for the inconsistent rows no exchange explains."""
    full, D, ref, tol = check.full, check.D, check.ref, check.tol
    worst, j = check.worst(rows)
    a2, b2 = check.pairs[j]
    return Finding(
        check="rigid_markers",
        severity="warning",
        message=(
            f"the distances between the markers of the rigid tool change in "
            f"{rows.size} of {full.size} rows ({_rows(data, full[rows])}; worst "
            f"|{a2 + 1}-{b2 + 1}| {D[worst, j] * 1e3:.4g} mm vs {ref[j] * 1e3:.4g} "
            f"mm in most rows, tolerance {tol[j] * 1e3:.3g} mm): a marker is wrong "
            "there (occluded, reflected or mislabelled?); check these rows or "
            f"leave them out ({_leave_out(data, full[rows])})"
        ),
        value=float(check.dev[worst, j] * tol[j]),
        threshold=float(tol[j]),
    )


def _culprits(broken: NDArray[np.bool_], pairs: list[tuple[int, int]], K: int) -> set[int]:
    """The markers that may be wrong in a row: those in every broken pair (all when none is)."""
    common = set(range(K))
    for (a, b), x in zip(pairs, broken, strict=True):
        if x:
            common &= {a, b}
    return common or set(range(K))


def _rows(data: MeasurementSet, index: NDArray[np.int64]) -> str:
    """The CSV lines of sample indices, as messages and --exclude-rows name them (at most :data:`_SHOWN`)."""
    assert data.rows is not None
    names = data.row_names(data.rows[index])
    head = ", ".join(names[:_SHOWN])
    return f"lines {head}" + (f" ... ({len(names)} in all)" if len(names) > _SHOWN else "")


def _leave_out(data: MeasurementSet, index: NDArray[np.int64]) -> str:
    """How to leave the rows out: ``exclude_rows / --exclude-rows 3,6,8``."""
    assert data.rows is not None
    names = data.row_names(data.rows[index])
    listed = f" {','.join(names)}" if len(names) <= _SHOWN else ""
    return f"exclude_rows / --exclude-rows{listed}"

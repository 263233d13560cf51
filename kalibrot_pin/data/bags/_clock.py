"""The clock offset between a measurement stream and the joints, estimated from the motion.

Convention: a measurement stamped ``t`` happened at ``t - offset`` on the joints' clock; a
positive offset is a late (lagged) measurement stream. The estimate cross-correlates the
two speed profiles, the joints' (the norm of the joint velocities) and the measurement's
(the norm of the measured point's velocity): both vanish while the robot is still and rise
when it moves, so their correlation peaks when the lag that separates them is undone.

The profiles are compared near the edges of the still windows (where the robot stops and
starts), edge by edge: there the measured speed is the joint speed times a constant (the
lever of the pose the robot leaves or reaches), while over a whole move that factor varies
with the configuration and would shift a global correlation's peak (by tens of
milliseconds for moves of a few seconds), and so would mixing edges of different levers in
one normalisation. The score of a lag is the mean over the edges (weighted by the motion
each shows) of the correlation coefficient of the squared speeds, over the samples both
streams cover (occlusions leave holes). The sensors' noise adds a constant to a squared
speed, which the coefficient ignores, where it would distort the speed itself near the
onsets. The peak is refined by a parabola through its three best lags, to a fraction of
the grid step. Every edge is correlated at once (batched FFTs, in chunks of edges).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class OffsetEstimate:
    """The clock offset of a measurement stream estimated from the data.

    Attributes:
        offset: The offset [s]: a measurement stamped ``t`` happened at ``t - offset`` on
            the joints' clock (positive: the measurements are late). NaN when the data show
            no motion seen by both streams.
        correlation: The normalised correlation of the two speed profiles at that offset
            (1: identical shapes; below about 0.5 the estimate is not to be trusted).
        step: The grid step of the estimate [s] (the refinement goes below it).
    """

    offset: float
    correlation: float
    step: float

    @property
    def reliable(self) -> bool:
        """Whether the estimate can be used (finite, correlation at least 0.5)."""
        return bool(np.isfinite(self.offset) and self.correlation >= 0.5)

    def to_dict(self) -> dict[str, float | bool | None]:
        """The estimate as JSON values (None for NaN)."""
        finite = bool(np.isfinite(self.offset))
        return {
            "offset": float(self.offset) if finite else None,
            "correlation": float(self.correlation) if finite else None,
            "step": float(self.step),
            "reliable": self.reliable,
        }


def _grid(t_joints: FloatArray) -> tuple[FloatArray, float]:
    step = float(np.clip(np.median(np.diff(t_joints)), 5e-3, 0.02))
    n = int((t_joints[-1] - t_joints[0]) / step) + 1
    return t_joints[0] + step * np.arange(n), step


def _resampled(
    grid: FloatArray, t: FloatArray, speed: FloatArray, max_gap: float
) -> tuple[FloatArray, FloatArray]:
    """A speed profile on the grid, and its mask (1 where a valid sample is near)."""
    ok = np.isfinite(speed)
    t, speed = t[ok], speed[ok]
    if t.size < 2:
        return np.zeros(grid.shape), np.zeros(grid.shape)
    values = np.interp(grid, t, speed)
    k = np.clip(np.searchsorted(t, grid), 1, t.size - 1)
    near = np.minimum(np.abs(grid - t[k - 1]), np.abs(t[k] - grid))
    mask = ((near <= max_gap) & (grid >= t[0]) & (grid <= t[-1])).astype(float)
    return values * mask, mask


EDGE_HALF_WIDTH = 0.3
"""Half width [s] of the stretch of the speed profiles compared around each still edge."""
_CHUNK = 256  # edges correlated at once


def _segments(x: FloatArray, first: NDArray[np.int64], length: int) -> FloatArray:
    """Rows ``x[first[e] : first[e] + length]`` (zeros outside ``x``), shape (E, length)."""
    idx = first[:, None] + np.arange(length)[None, :]
    inside = (idx >= 0) & (idx < x.size)
    return np.where(inside, x[np.clip(idx, 0, x.size - 1)], 0.0)


def _edge_scores(
    profiles: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    centres: NDArray[np.int64],
    H: int,
    L: int,
    moving: float,
) -> tuple[FloatArray, float]:
    """Weighted sum over edges of the correlation coefficient at each lag -L..L, and weights.

    ``moving``: a joint speed above which the robot moves (an edge without it is the
    recording's first or last instant, not a start or a stop).
    """
    a, wa, b, wb = profiles
    size = 1 << int(np.ceil(np.log2(4 * H + 2 * L)))
    total = np.zeros(2 * L + 1)
    weights = 0.0
    for c in range(0, centres.size, _CHUNK):
        first = centres[c : c + _CHUNK] - H
        seg_a = (_segments(a, first, 2 * H), _segments(wa, first, 2 * H))
        seg_b = (_segments(b, first - L, 2 * H + 2 * L), _segments(wb, first - L, 2 * H + 2 * L))
        part, weight = _chunk_scores(seg_a, seg_b, size, L, moving)
        total += part
        weights += weight
    return total, weights


def _chunk_scores(
    seg_a: tuple[FloatArray, FloatArray],
    seg_b: tuple[FloatArray, FloatArray],
    size: int,
    L: int,
    moving: float,
) -> tuple[FloatArray, float]:
    """Per edge and lag, Pearson's coefficient over the samples both streams cover.

    The means are removed, so the noise floors of the two squared speeds do not pull the
    peak. An edge counts when the joints move in it (not the recording's first or last
    instant) and the measurement covers most of it at every lag (a lag where it does not
    vary scores 0); it is weighted by the most motion its measurement shows (one weight per
    edge, whatever the lag): the slow starts of long moves, mostly noise, count little.
    """
    sa, swa = seg_a
    sb, swb = seg_b
    fa = {k: np.conj(np.fft.rfft(x, size)) for k, x in (("a", sa), ("aa", sa * sa), ("w", swa))}
    fb = {k: np.fft.rfft(y, size) for k, y in (("b", sb), ("bb", sb * sb), ("w", swb))}

    def corr(x: str, y: str) -> FloatArray:
        # sum_j x[j] y[j + m] for m = 0 .. 2L (lag m - L), every edge at once
        return np.fft.irfft(fb[y] * fa[x], size)[:, : 2 * L + 1]

    n = np.maximum(corr("w", "w"), 1.0)
    sum_a, sum_b = corr("a", "w"), corr("w", "b")
    cov = corr("a", "b") - sum_a * sum_b / n
    var_a = corr("aa", "w") - sum_a**2 / n
    var_b = corr("w", "bb") - sum_b**2 / n
    covered = np.all(corr("w", "w") >= 0.8 * swa.sum(axis=1, keepdims=True), axis=1)
    use = covered & (sa.max(axis=1, initial=0.0) > moving**2)
    den = var_a[use] * var_b[use]
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(den > 1e-60, cov[use] / np.sqrt(np.where(den > 1e-60, den, 1.0)), 0.0)
    weight = np.sqrt(np.max(np.maximum(var_b[use], 0.0), axis=1, initial=0.0))
    return weight @ r, float(weight.sum())


def _peak(r: FloatArray, lags: NDArray[np.int64]) -> tuple[float, float]:
    """The lag of the correlation's peak, refined by a parabola, and the peak value."""
    k = int(np.nanargmax(r))
    best = float(r[k])
    if 0 < k < r.size - 1 and np.all(np.isfinite(r[k - 1 : k + 2])):
        lo, mid, hi = r[k - 1], r[k], r[k + 1]
        denom = lo - 2.0 * mid + hi
        shift = 0.5 * (lo - hi) / denom if denom < 0 else 0.0
        return float(lags[k]) + float(np.clip(shift, -0.5, 0.5)), best
    return float(lags[k]), best


def estimate_offset(
    t_joints: FloatArray,
    joint_speed: FloatArray,
    t_measure: FloatArray,
    measure_speed: FloatArray,
    *,
    max_offset: float,
    edges: FloatArray,
    moving: float,
) -> OffsetEstimate:
    """The clock offset of a measurement stream from the two speed profiles.

    Args:
        t_joints: Joint sample times, shape (N,), sorted [s].
        joint_speed: The norm of the joint velocities, shape (N,) (NaN: unknown).
        t_measure: Measurement sample times on the measurement's own clock, shape (S,),
            sorted [s].
        measure_speed: The norm of the measured point's velocity, shape (S,) [m/s].
        max_offset: The largest offset searched, either sign [s].
        edges: The starts and ends of the still windows on the joints' clock, shape (E,)
            [s].
        moving: The joint speed above which the robot moves (the still threshold) [rad/s].

    Returns:
        The :class:`OffsetEstimate` (offset NaN when no edge shows motion in both streams).
    """
    if t_joints.size < 3 or t_measure.size < 3 or edges.size == 0:
        return OffsetEstimate(float("nan"), 0.0, 0.0)
    grid, step = _grid(t_joints)
    gap = 3.0 * float(np.median(np.diff(t_measure))) + step
    # squared speeds: the sensors' noise adds a constant to them (|v + n|^2 averages to
    # |v|^2 + var n), which the correlation coefficient ignores; the norm's floor would not be
    a, wa = _resampled(grid, t_joints, joint_speed**2, 3.0 * step)
    b, wb = _resampled(grid, t_measure, measure_speed**2, gap)
    H = max(int(EDGE_HALF_WIDTH / step), 2)
    L = max(int(max_offset / step), 1)
    centres = np.round((np.sort(edges) - grid[0]) / step).astype(np.int64)
    total, weight = _edge_scores((a, wa, b, wb), centres, H, L, moving)
    if not weight > 0:
        return OffsetEstimate(float("nan"), 0.0, step)
    score = total / weight
    lag, best = _peak(score, np.arange(-L, L + 1))
    return OffsetEstimate(lag * step, best, step)

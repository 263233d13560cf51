"""Still windows of a joint stream, and the averages of any stream over them (numpy only).

A still window is a run of joint samples whose joint speed stays below a threshold for at
least a minimum time; a stream (joint values, measured points, orientations) is averaged
over the *averaging interval* of each window, the window shrunk by a margin at both ends.
Times are seconds (float64) on one clock; the windows are sorted and never overlap. Every
function works on whole arrays: no Python loop per sample.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def finite_difference_velocity(
    t: FloatArray, values: FloatArray, span: float
) -> tuple[FloatArray, FloatArray]:
    """Velocities (N, d) of samples (N, d) by central differences over about ``span`` seconds.

    Sample ``i``'s velocity is ``(v[i + h] - v[i - h]) / (t[i + h] - t[i - h])`` with ``h``
    samples on each side (``h`` from the median sampling period: ``span / 2`` of them, at
    least 1): symmetric in samples, so that it is the velocity at the midpoint of the two
    times, returned with it, whatever the rounding of the stamps. It averages the sensor
    noise over the span. Where the two samples are more than 1.5 spans apart (a gap in the
    stream) and at the ``h`` first and last samples, the velocity is NaN.

    Args:
        t: Sample times, shape (N,), sorted [s].
        values: Samples, shape (N, d) (joint values [rad or m], points [m]).
        span: The differences' time span [s].

    Returns:
        ``(centre, velocity)``: the time each velocity is at, shape (N,) [s], and the
        velocities, shape (N, d) [unit of ``values`` per second], NaN where unknown.
    """
    N = t.size
    vel = np.full(values.shape, np.nan)
    if N < 3:
        return t.astype(float), vel
    h = max(1, int(round(0.5 * span / float(np.median(np.diff(t))))))
    h = min(h, (N - 1) // 2)
    dt = t[2 * h :] - t[: N - 2 * h]
    with np.errstate(invalid="ignore", divide="ignore"):
        inner = (values[2 * h :] - values[: N - 2 * h]) / dt[:, None]
    inner[~((dt > 0) & (dt <= 1.5 * max(span, 2 * h * float(np.median(np.diff(t))))))] = np.nan
    vel[h : N - h] = inner
    centre = t.astype(float).copy()
    centre[h : N - h] = 0.5 * (t[2 * h :] + t[: N - 2 * h])
    return centre, vel


def still_windows(
    t: FloatArray, speed: FloatArray, threshold: float, min_duration: float, max_gap: float
) -> tuple[FloatArray, FloatArray]:
    """The still windows of a joint stream: runs below ``threshold`` lasting ``min_duration``.

    A run is a sequence of consecutive samples whose ``speed`` is below ``threshold``
    (NaN counts as moving), broken where two samples are more than ``max_gap`` apart (the
    robot may have moved while the stream was silent).

    Args:
        t: Joint sample times, shape (N,), sorted [s].
        speed: Joint speed of each sample, shape (N,) [rad/s, or m/s for prismatic joints].
        threshold: Speed below which the robot is still.
        min_duration: Shortest window [s] (first to last sample of the run).
        max_gap: Largest time between two samples of one window [s].

    Returns:
        ``(start, end)``: the windows' first and last sample times, each shape (W,) [s].
    """
    still = speed < threshold
    if t.size == 0:
        return np.empty(0), np.empty(0)
    breaks = np.diff(t) > max_gap
    # a run starts where a still sample follows a moving one or a gap; ends symmetrically
    prev_still = np.r_[False, still[:-1] & ~breaks]
    next_still = np.r_[still[1:] & ~breaks, False]
    first = np.flatnonzero(still & ~prev_still)
    last = np.flatnonzero(still & ~next_still)
    keep = t[last] - t[first] >= min_duration
    return t[first[keep]], t[last[keep]]


def window_ids(t: FloatArray, lo: FloatArray, hi: FloatArray) -> IntArray:
    """The window of each sample (its index, or -1 outside every ``[lo, hi]`` interval).

    Args:
        t: Sample times, shape (S,) [s] (any order).
        lo: The intervals' starts, shape (W,), sorted, the intervals disjoint [s].
        hi: The intervals' ends, shape (W,) [s].

    Returns:
        Window indices, shape (S,), -1 for samples in no interval.
    """
    if lo.size == 0:
        return np.full(t.shape, -1, dtype=np.int64)
    idx = np.searchsorted(lo, t, side="right") - 1
    inside = (idx >= 0) & (t <= hi[np.maximum(idx, 0)])
    return np.where(inside, idx, -1).astype(np.int64)


def window_means(
    ids: IntArray, values: FloatArray, n_windows: int
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Mean, count and spread of samples (S, d) per window.

    Args:
        ids: Window of each sample, shape (S,) (-1: none; :func:`window_ids`).
        values: The samples, shape (S, d).
        n_windows: Number of windows W.

    Returns:
        ``(mean, count, spread)``: the mean, shape (W, d) (NaN without samples); the number
        of samples, shape (W,); the RMS distance of the samples from their mean,
        ``sqrt(mean |v - mean|^2)``, shape (W,) (NaN without samples), in the unit of
        ``values``.
    """
    use = ids >= 0
    i, v = ids[use], values[use]
    count = np.bincount(i, minlength=n_windows).astype(np.int64)
    sums = np.stack([np.bincount(i, v[:, c], minlength=n_windows) for c in range(v.shape[1])], 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = sums / count[:, None]
        dev2 = np.sum((v - mean[i]) ** 2, axis=1)
        spread = np.sqrt(np.bincount(i, dev2, minlength=n_windows) / count)
    return mean, count, spread


def quaternion_means(
    ids: IntArray, quats: FloatArray, n_windows: int
) -> tuple[FloatArray, FloatArray]:
    """The average orientation of unit quaternions per window, and their angular spread.

    The average is the eigenvector of the largest eigenvalue of ``sum q q^T`` (Markley et
    al., "Averaging quaternions", J. Guidance 2007): it minimises the sum of squared chordal
    distances and ignores the sign of each ``q``.

    Args:
        ids: Window of each sample, shape (S,) (-1: none).
        quats: Unit quaternions (x, y, z, w), shape (S, 4).
        n_windows: Number of windows W.

    Returns:
        ``(mean, spread)``: mean quaternions (x, y, z, w), w >= 0, shape (W, 4) (NaN without
        samples), and the RMS rotation angle of the samples from the mean [rad], shape (W,).
    """
    use = ids >= 0
    i, q = ids[use], quats[use]
    outer = (q[:, :, None] * q[:, None, :]).reshape(-1, 16)
    M = np.stack([np.bincount(i, outer[:, c], minlength=n_windows) for c in range(16)], 1)
    _, vecs = np.linalg.eigh(M.reshape(n_windows, 4, 4))
    mean = vecs[:, :, -1]
    mean = np.where(mean[:, 3:4] < 0, -mean, mean)
    count = np.bincount(i, minlength=n_windows)
    mean[count == 0] = np.nan
    cos_half = np.clip(np.abs(np.sum(q * mean[i], axis=1)), 0.0, 1.0)
    angle2 = (2.0 * np.arccos(cos_half)) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        spread = np.sqrt(np.bincount(i, angle2, minlength=n_windows) / count)
    return mean, spread

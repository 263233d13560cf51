"""Files pooled into one sensor frame that were measured in different frames.

A set pooled from several files (:meth:`MeasurementSet.concatenate`) puts every file's
points in ONE sensor frame. When a tracker was moved between sessions, each file fits the
nominal model well after its own rigid registration, and the pooled set does not: the
registration residual of the whole set exceeds :data:`SUSPICIOUS_RESIDUAL` and is at least
:data:`IMPROVEMENT_RATIO` times the worst file's. That is an ``"error"`` (a fit would
average two frames into a meaningless one) naming the files and the remedy: one sensor
frame per file.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.analysis._findings import (
    IMPROVEMENT_RATIO,
    MIN_SAMPLES,
    SUSPICIOUS_RESIDUAL,
    Finding,
)
from kalibrot_pin.analysis._residuals import position_residual
from kalibrot_pin.data import MeasurementSet

FloatArray = NDArray[np.float64]


def pooled_frame_findings(
    data: MeasurementSet,
    rows: NDArray[np.int64],
    p_tool: FloatArray,
    R_tool: FloatArray,
    points: FloatArray,
    markers: FloatArray | None,
    residual: float | None,
) -> list[Finding]:
    """Files of a pooled set that fit the nominal model apart but not together.

    Args:
        data: The measurements (their :attr:`~MeasurementSet.parts` name the files).
        rows: Source rows (M,) of the configurations checked (one sensor's rows).
        p_tool: Nominal tool positions (M, 3) [m] in the model's world frame.
        R_tool: Nominal tool rotations (M, 3, 3).
        points: Their measured points (M, K, 3) [m].
        markers: Fixed marker positions (K, 3) [m] in the tool frame, or None (fitted).
        residual: The registration residual [m] of all M configurations together.

    Returns:
        One ``"sensor_frames"`` error, or nothing.
    """
    if len(data.parts) < 2 or residual is None or residual <= SUSPICIOUS_RESIDUAL:
        return []
    alone = _file_residuals(data, rows, p_tool, R_tool, points, markers)
    if len(alone) < 2:
        return []
    worst = max(r for _, r in alone)
    if not residual >= IMPROVEMENT_RATIO * worst:
        return []
    apart = ", ".join(f"{name} {_mm(r)}" for name, r in alone)
    return [
        Finding(
            check="sensor_frames",
            severity="error",
            message=(
                f"the files fit the nominal model each in its own frame (registration residual "
                f"{apart}) but not together ({_mm(residual)}): their points are in different "
                "sensor frames (the tracker moved between the files?); give each file its own "
                "sensor frame (MeasurementSet.concatenate(..., sensors=...) / "
                "--sensor-per-file)"
            ),
            value=float(residual),
            threshold=float(IMPROVEMENT_RATIO * worst),
        )
    ]


def _file_residuals(
    data: MeasurementSet,
    rows: NDArray[np.int64],
    p_tool: FloatArray,
    R_tool: FloatArray,
    points: FloatArray,
    markers: FloatArray | None,
) -> list[tuple[str, float]]:
    """(file, registration residual [m]) of each file with enough configurations."""
    offsets = np.array([o for _, o in data.parts])
    part = np.searchsorted(offsets, np.asarray(rows), side="left") - 1
    alone: list[tuple[str, float]] = []
    for i, (name, _) in enumerate(data.parts):
        sel = np.flatnonzero(part == i)
        if sel.size >= MIN_SAMPLES:
            alone.append((name, position_residual(p_tool[sel], R_tool[sel], points[sel], markers)))
    return alone


def _mm(v: float) -> str:
    return f"{v * 1e3:.3g} mm" if v < 1.0 else f"{v:.3g} m"

"""The data checks' vocabulary: thresholds, :class:`Finding` and :class:`DataDiagnosis`."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

MAX_SAMPLES = 400
"""Configurations used by the residual checks (evenly spaced subsample of bigger sets)."""
MIN_SAMPLES = 8
"""Below this many configurations the registration checks are skipped (they would fit)."""
IMPROVEMENT_RATIO = 10.0
"""A candidate slip is reported when undoing it divides the registration residual by this."""
SUSPICIOUS_RESIDUAL = 0.01
"""Registration residual [m] (or a fraction :data:`SUSPICIOUS_FRACTION` of the reach, the
larger) above which the joint-swap search runs."""
SUSPICIOUS_FRACTION = 0.02
SUSPICIOUS_ANGLE = 0.05
"""Orientation registration residual [rad] above which quaternion orders are tried."""
EXTENT_RATIO = 50.0
"""Points spread over more than this times the reach (or less than 1/this) look mis-scaled."""
FULL_TURN = 2.0 * math.pi
STATIC_RANGE = 1e-9
"""A joint whose range is at most this [rad or m] never moves."""
COLLINEAR_RATIO = 1e-6
"""Second over first singular value of the centred points below which they are collinear."""

SPAN_RATIO_WARNING = 2.0
"""Measured points spanning more than this times (or less than 1/this) what the nominal model
predicts over the same configurations (:func:`position_scale`) get a warning."""
SLIP_TOLERANCE = 1.5
"""A scale within this factor of 10, 100 or 1000 (or of their inverses) is named as a length-unit
slip (:func:`length_slip`)."""

LENGTH_SLIPS: dict[int, tuple[str, str]] = {
    3: ("millimetres read as metres", "mm"),
    2: ("centimetres read as metres", "cm"),
    1: ("millimetres read as centimetres", "mm"),
    -1: ("centimetres read as millimetres", "cm"),
    -2: ("metres read as centimetres", "m"),
    -3: ("metres read as millimetres", "m"),
}
"""Length-unit slips between ``m``, ``cm`` and ``mm`` by the power of ten ``k`` they scale the
positions by (positions ``10**k`` times too large): (what happened, the unit to pass)."""

_LENGTH_SCALES: tuple[tuple[float, str], ...] = tuple(
    (10.0**-k, f"positions look like {what}") for k, (what, _) in LENGTH_SLIPS.items()
)
_LENGTH_HINT = {10.0**-k: unit for k, (_, unit) in LENGTH_SLIPS.items()}


def length_slip(ratio: float) -> tuple[int, str, str] | None:
    """The length-unit slip that scales lengths by ``ratio``, if it is one.

    Args:
        ratio: Measured over expected size (positions, or calibrated over nominal lengths).

    Returns:
        ``(k, what, unit)``: positions ``10**k`` times too large, e.g. ``(1, "millimetres read
        as centimetres", "mm")``, when ``ratio`` is within :data:`SLIP_TOLERANCE` of ``10**k``
        (k = +-1, +-2, +-3); else None.
    """
    if not (math.isfinite(ratio) and ratio > 0):
        return None
    k = round(math.log10(ratio))
    if k not in LENGTH_SLIPS or abs(math.log10(ratio) - k) > math.log10(SLIP_TOLERANCE):
        return None
    what, unit = LENGTH_SLIPS[k]
    return k, what, unit


@dataclass(frozen=True)
class Finding:
    """One result of a data check.

    Attributes:
        check: Name of the check (``"length_unit"``, ``"angle_unit"``, ``"joint_limits"``,
            ``"quaternion_order"``, ``"joint_order"``, ``"static_joint"``,
            ``"identical_configurations"``, ``"few_configurations"``,
            ``"collinear_points"``, ``"marker_orientation"``, ``"span"``, ``"marker_labels"``,
            ``"rigid_markers"``, ``"sensor_frames"``).
        severity: ``"error"`` (the fit would be meaningless), ``"warning"`` (suspicious) or
            ``"rank"`` (some parameters cannot be identified).
        message: What was seen, the figure that triggered it and what to do.
        value: The triggering figure (units in ``message``).
        threshold: The threshold it crossed.
        parameters: Names of the parameters concerned (``"rank"`` findings).
    """

    check: str
    severity: str
    message: str
    value: float
    threshold: float
    parameters: tuple[str, ...] = ()


@dataclass(frozen=True)
class DataDiagnosis:
    """Findings of :func:`diagnose` and the figures they were computed from.

    Attributes:
        findings: The findings, errors first.
        position_residual: RMS point distance [m] after rigid registration of the nominal
            model onto the (subsampled) data, or None (no points / too few samples).
        orientation_residual: RMS angle [rad] after rotation registration, or None.
        reach: Upper bound of the nominal chain's reach [m] (sum of link lengths and offsets).
        n_checked: Configurations used by the residual checks.
    """

    findings: tuple[Finding, ...]
    position_residual: float | None
    orientation_residual: float | None
    reach: float
    n_checked: int

    @property
    def errors(self) -> tuple[Finding, ...]:
        """Findings of severity ``"error"``."""
        return tuple(f for f in self.findings if f.severity == "error")

    @property
    def warnings(self) -> tuple[Finding, ...]:
        """Findings of severity ``"warning"`` or ``"rank"``."""
        return tuple(f for f in self.findings if f.severity != "error")

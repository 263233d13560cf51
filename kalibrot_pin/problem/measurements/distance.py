"""A known distance between two points: two sockets of a fixture, two markers of a body.

Fixed points alone leave the robot's overall scale free (scaling every length, marker and
point together keeps every residual); one known distance fixes it. The constraint is
between two point blocks, fixed points (``point:A``) or markers (``marker1``), and uses no
row of the data::

    r = (d_known - || P_a - P_b ||) / sigma_d          (one row)

normalised by the distance's accuracy ``sigma_d`` (:data:`DISTANCE_STD` by default): its
noise is 1 by construction (:attr:`DistanceMeasurement.known_noise`), and noise-level
weights weight it against the fixed points by their estimated noise.

On held-out data, :meth:`DistanceMeasurement.metrics` compares the distance between the
means of the two groups' predicted points with the known one (the distance error).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from kalibrot_pin.problem.measurements.base import ConstraintMeasurement, Evaluation, IntArray
from kalibrot_pin.problem.measurements.contact import predicted_points
from kalibrot_pin.problem.measurements.fixed_point import FixedPointMeasurement
from kalibrot_pin.problem.state import CalibrationState, Observations

DISTANCE_STD = 5e-5
"""Default accuracy [m] of a known distance (a machined or printed fixture: 0.05 mm)."""


@dataclass(frozen=True)
class DistanceMeasurement(ConstraintMeasurement):
    """The distance between two point blocks is known.

    Attributes:
        a, b: The two point blocks (``point:<label>`` or ``marker<k>``).
        distance: The known distance [m] (> 0).
        std: Its accuracy [m] (> 0).
    """

    a: str = ""
    b: str = ""
    distance: float = 0.0
    std: float = DISTANCE_STD

    kind: ClassVar[str] = "distance"

    @property
    def blocks(self) -> tuple[str, ...]:
        """The two points."""
        return (self.a, self.b)

    @property
    def row_components(self) -> tuple[str, ...]:
        """``distance``."""
        return ("distance",)

    @property
    def row_groups(self) -> tuple[str, ...]:
        """The ``distance`` group."""
        return ("distance",)

    @property
    def row_units(self) -> tuple[str, ...]:
        """Normalised by the accuracy (no unit)."""
        return ("1",)

    def evaluate(
        self, state: CalibrationState, obs: Observations, idx: IntArray | None, jacobian: bool
    ) -> Evaluation:
        """Residual ``(d - |P_a - P_b|) / std`` (1, 1) and the Jacobians of the prediction."""
        d = np.asarray(state.values[self.a], dtype=float) - np.asarray(
            state.values[self.b], dtype=float
        )
        length = float(np.linalg.norm(d))
        res = np.array([[(self.distance - length) / self.std]])
        if not jacobian:
            return Evaluation(res)
        u = d / length / self.std if length > 0 else np.zeros(3)
        return Evaluation(res, {self.a: u.reshape(3, 1, 1), self.b: -u.reshape(3, 1, 1)})

    def metrics(
        self, state: CalibrationState, obs: Observations, rows: IntArray | None
    ) -> dict[str, float]:
        """``distance_error`` [m]: the signed error of the predicted distance.

        Between the means of the two groups' predicted points (fixed points), or between
        the two markers.
        """
        ends = []
        for block in (self.a, self.b):
            if block.startswith("point:"):
                labels = obs.labels.get(FixedPointMeasurement.label_column)
                r = (
                    np.zeros(0, dtype=np.int64)
                    if labels is None
                    else np.flatnonzero(labels == block[6:])
                )
                if r.size == 0:
                    return {}
                ends.append(predicted_points(state, obs.q[r]).mean(axis=0))
            else:
                ends.append(np.asarray(state.values[block], dtype=float))
        return {"distance_error": float(np.linalg.norm(ends[0] - ends[1]) - self.distance)}


__all__ = ["DISTANCE_STD", "DistanceMeasurement"]

"""Contacts: groups of configurations whose marker touches one unknown target.

The common part of :class:`~kalibrot_pin.problem.measurements.FixedPointMeasurement` (the
target is a point: a socket, a nest) and
:class:`~kalibrot_pin.problem.measurements.PlaneMeasurement` (a plane: a table): the rows
of the group ``label`` in the data's label column, the marker that touches, and the blocks
(the robot's DH, base and tool, the marker and the target's own block).
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from kalibrot_pin.model import chain_pass
from kalibrot_pin.problem.measurements.base import IntArray, MeasurementModel
from kalibrot_pin.problem.state import (
    BASE_BLOCK,
    DH_BLOCK,
    TOOL_BLOCK,
    CalibrationState,
    Observations,
    marker_block,
)


def predicted_points(state: CalibrationState, q: np.ndarray, marker: int = 1) -> np.ndarray:
    """World positions (M, 3) [m] of marker ``marker`` at the configurations ``q`` (M, n)."""
    cp = chain_pass(state.model, q, jacobian=False, points=state.markers[marker - 1 : marker])
    return np.ascontiguousarray(cp.points[0].T)


@dataclass(frozen=True)
class ContactMeasurement(MeasurementModel):
    """The configurations of one labelled group put a marker on one unknown target.

    Attributes:
        label: The group's label (the value of :attr:`label_column` in its rows).
        marker: The marker (1-based) that touches the target.
    """

    label: str = ""
    marker: int = 1

    label_column: ClassVar[str] = ""
    """The label column of the data that selects this model's rows."""

    @property
    @abstractmethod
    def target(self) -> str:
        """Name of the target's block (the point, the plane)."""

    @property
    def blocks(self) -> tuple[str, ...]:
        """DH, base, tool, the marker and the target."""
        return (DH_BLOCK, BASE_BLOCK, TOOL_BLOCK, marker_block(self.marker), self.target)

    def sample_rows(self, obs: Observations) -> IntArray:
        """Rows labelled ``label`` in the :attr:`label_column` column."""
        labels = obs.labels.get(self.label_column)
        if labels is None:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(labels == self.label).astype(np.int64)


__all__ = ["ContactMeasurement", "predicted_points"]

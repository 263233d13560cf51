"""Fixed points: configurations that put a marker at one unknown point of the world.

A ball on the flange seated in a socket, a probe in a nest: every configuration ``q`` of
the group ``label`` puts marker ``m`` (in the tool frame) at the same unknown point ``P``
(in the model's world frame, the URDF root)::

    r = P - base · L_1(q_1) ··· L_n(q_n) · tool · m        (3 rows per configuration)

``P`` is a block of its own (:func:`~kalibrot_pin.problem.state.point_block`), started at the
mean of the nominal predictions. Fixed points alone never fix the robot's base pose (the
points move with it) nor, without a known distance, its overall scale.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from kalibrot_pin.model import chain_pass
from kalibrot_pin.problem.blocks import PointBlock
from kalibrot_pin.problem.measurements.base import Evaluation, IntArray
from kalibrot_pin.problem.measurements.contact import ContactMeasurement, predicted_points
from kalibrot_pin.problem.state import (
    BASE_BLOCK,
    DH_BLOCK,
    TOOL_BLOCK,
    CalibrationState,
    Observations,
    marker_block,
    point_block,
)

if TYPE_CHECKING:
    from kalibrot_pin.problem.blocks import ParameterBlock


def consistency(points: np.ndarray) -> float:
    """Mean distance [m] of points (M, 3) from their mean (the socket's consistency)."""
    return float(np.mean(np.linalg.norm(points - points.mean(axis=0), axis=1)))


@dataclass(frozen=True)
class FixedPointMeasurement(ContactMeasurement):
    """The configurations of one group put a marker at one unknown point.

    Attributes:
        label: The group's label (the ``point`` column of the data).
        marker: The marker (1-based) that touches the point.
    """

    kind: ClassVar[str] = "fixed_point"
    label_column: ClassVar[str] = "point"
    noun: ClassVar[str] = "fixed point"
    min_distinct: ClassVar[int] = 2
    priority: ClassVar[int] = 60
    metric_pooling: ClassVar[Mapping[str, str]] = {"consistency": "mean"}
    metric_labels: ClassVar[Mapping[str, str]] = {"consistency": "consistency"}

    @property
    def point(self) -> str:
        """Name of the point's block."""
        return point_block(self.label)

    @property
    def target(self) -> str:
        """The point's block."""
        return self.point

    @property
    def row_components(self) -> tuple[str, ...]:
        """One weight for the three rows: ``fixed_point``."""
        return ("fixed_point",) * 3

    @property
    def row_groups(self) -> tuple[str, ...]:
        """The ``fixed_point`` noise group."""
        return ("fixed_point",) * 3

    @property
    def row_units(self) -> tuple[str, ...]:
        """Metres."""
        return ("m",) * 3

    def new_blocks(self) -> tuple[ParameterBlock, ...]:
        """The point ``point:<label>`` (in the world frame)."""
        return (
            PointBlock(
                name=self.point, role="nuisance", owner=self.label, prefix=f"point_{self.label}"
            ),
        )

    def initial_values(self) -> dict[str, Any]:
        """The point at the origin (started from the data, :meth:`start`)."""
        return {self.point: np.zeros(3)}

    def too_few(self) -> str:
        """One seating only places the point."""
        return "one seating only places the point and tells nothing of the robot"

    def limitations(self) -> tuple[str, ...]:
        """The point moves with the robot; alone, so does the scale."""
        return (
            "fixed points do not tell the robot's base pose (each unknown point moves with "
            "it), nor without a known distance its overall scale",
        )

    def start(self, state: CalibrationState, obs: Observations, rows: IntArray) -> dict[str, Any]:
        """The point at the mean of the nominal predictions."""
        return {self.point: predicted_points(state, obs.q[rows], self.marker).mean(axis=0)}

    def evaluate(
        self, state: CalibrationState, obs: Observations, idx: IntArray | None, jacobian: bool
    ) -> Evaluation:
        """Residuals ``P - p(q)`` (3, Mc) and the Jacobians of the predictions."""
        assert idx is not None
        k = self.marker - 1
        q = obs.q[idx]
        n4 = state.model.n_params
        Mc = q.shape[0]
        # with the Jacobian, every block is rows of one array: the marker, the point, then
        # the chain's DH, base and tool rows (written there by the chain pass), so that the
        # blocks estimated together are one run of rows (see assembly._merged)
        buf = np.empty((6 + n4 + 12, 3, Mc)) if jacobian else None
        cp = chain_pass(
            state.model,
            q,
            jacobian=jacobian,
            points=state.markers[k : k + 1],
            angular=False,
            out=None if buf is None else buf[6:],
        )
        P = np.asarray(state.values[self.point], dtype=float)
        res = P[:, None] - cp.points[0]
        if not jacobian:
            return Evaluation(res)
        assert buf is not None
        chain = buf[6:]
        marker = buf[:3]  # the marker moves the point along the tool axes
        for a in range(3):
            marker[a] = cp.rotation[:, a]
        point = buf[3:6]  # the point is "measured": the prediction's derivative is -I
        point[...] = 0.0
        for a in range(3):
            point[a, a] = -1.0
        jac = {
            DH_BLOCK: chain[:n4],
            BASE_BLOCK: chain[n4 : n4 + 6],
            TOOL_BLOCK: chain[n4 + 6 : n4 + 12],
            marker_block(self.marker): marker,
            self.point: point,
        }
        return Evaluation(res, jac)

    def metrics(
        self, state: CalibrationState, obs: Observations, rows: IntArray | None
    ) -> dict[str, float]:
        """``consistency``: mean distance [m] of the predicted points from their mean."""
        if rows is None or rows.size == 0:
            return {}
        return {"consistency": consistency(predicted_points(state, obs.q[rows], self.marker))}


__all__ = [
    "FixedPointMeasurement",
    "consistency",
]

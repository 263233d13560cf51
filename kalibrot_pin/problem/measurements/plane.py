"""Plane contacts: configurations that put a marker on a plane (a table, a wall).

Every configuration ``q`` of the group ``label`` puts marker ``m`` on the plane
``{p : n · p = d}`` (unknown, or given), in the model's world frame::

    r = d - n · (base · L_1(q_1) ··· L_n(q_n) · tool · m)        (1 row per configuration)

The plane is a block of its own (:func:`~kalibrot_pin.problem.state.plane_block`), started
at the least-squares plane through the nominal predictions. One row per contact tells only
the distance to the plane: a plane alone leaves the motions within it free (see
``docs/identifiability.md`` for the rank it identifies).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from kalibrot_pin.model import chain_pass
from kalibrot_pin.problem.blocks import PlaneBlock, fit_plane
from kalibrot_pin.problem.measurements.base import Evaluation, IntArray
from kalibrot_pin.problem.measurements.contact import ContactMeasurement, predicted_points
from kalibrot_pin.problem.state import (
    BASE_BLOCK,
    DH_BLOCK,
    TOOL_BLOCK,
    CalibrationState,
    Observations,
    marker_block,
    plane_block,
)

if TYPE_CHECKING:
    from kalibrot_pin.problem.blocks import ParameterBlock


@dataclass(frozen=True)
class PlaneMeasurement(ContactMeasurement):
    """The configurations of one group put a marker on one plane.

    Attributes:
        label: The group's label (the ``plane`` column of the data).
        marker: The marker (1-based) that touches the plane.
    """

    kind: ClassVar[str] = "plane"
    label_column: ClassVar[str] = "plane"

    @property
    def plane(self) -> str:
        """Name of the plane's block."""
        return plane_block(self.label)

    @property
    def target(self) -> str:
        """The plane's block."""
        return self.plane

    @property
    def row_components(self) -> tuple[str, ...]:
        """``plane``."""
        return ("plane",)

    @property
    def row_groups(self) -> tuple[str, ...]:
        """The ``plane`` group."""
        return ("plane",)

    @property
    def row_units(self) -> tuple[str, ...]:
        """Metres."""
        return ("m",)

    def new_blocks(self) -> tuple[ParameterBlock, ...]:
        """The plane ``plane:<label>``."""
        return (
            PlaneBlock(
                name=self.plane, role="nuisance", owner=self.label, prefix=f"plane_{self.label}"
            ),
        )

    def start(self, state: CalibrationState, obs: Observations, rows: IntArray) -> dict[str, Any]:
        """The least-squares plane through the nominal predictions."""
        return {self.plane: fit_plane(predicted_points(state, obs.q[rows], self.marker))}

    def evaluate(
        self, state: CalibrationState, obs: Observations, idx: IntArray | None, jacobian: bool
    ) -> Evaluation:
        """Residuals ``d - n · p(q)`` (1, Mc) and the Jacobians of the predictions."""
        assert idx is not None
        k = self.marker - 1
        q = obs.q[idx]
        cp = chain_pass(state.model, q, jacobian=jacobian, points=state.markers[k : k + 1])
        value = np.asarray(state.values[self.plane], dtype=float)
        n, d = value[:3], value[3]
        p = cp.points[0]  # (3, Mc)
        res = (d - n @ p)[None, :]
        if not jacobian:
            return Evaluation(res)
        assert cp.jacobian_points is not None
        n4 = state.model.n_params
        Jn = np.einsum("i,cim->cm", n, cp.jacobian_points)[:, None, :]  # (4n + 12, 1, Mc)
        block = self.__plane_block(state)
        T = block.tangent(value)  # (3, 2)
        plane = np.empty((3, 1, q.shape[0]))
        plane[0, 0] = T[:, 0] @ p
        plane[1, 0] = T[:, 1] @ p
        plane[2, 0] = -1.0
        jac = {
            DH_BLOCK: Jn[:n4],
            BASE_BLOCK: Jn[n4 : n4 + 6],
            TOOL_BLOCK: Jn[n4 + 6 : n4 + 12],
            marker_block(self.marker): np.einsum("i,iam->am", n, cp.rotation)[:, None, :],
            self.plane: plane,
        }
        return Evaluation(res, jac)

    def __plane_block(self, state: CalibrationState) -> PlaneBlock:
        block = state.layout[self.plane]
        assert isinstance(block, PlaneBlock)
        return block

    def metrics(
        self, state: CalibrationState, obs: Observations, rows: IntArray | None
    ) -> dict[str, float]:
        """``flatness``: RMS distance [m] of the predicted contacts from their best plane."""
        if rows is None or rows.size < 3:
            return {}
        pts = predicted_points(state, obs.q[rows], self.marker)
        plane = fit_plane(pts)
        return {"flatness": float(np.sqrt(np.mean((pts @ plane[:3] - plane[3]) ** 2)))}


__all__ = ["PlaneMeasurement"]

"""Contacts: groups of configurations whose marker touches one unknown target.

The common part of :class:`~kalibrot_pin.problem.measurements.FixedPointMeasurement` (the
target is a point: a socket, a nest) and
:class:`~kalibrot_pin.problem.measurements.PlaneMeasurement` (a plane: a table): the rows
of the group ``label`` in the data's label column, the marker that touches, and the blocks
(the robot's DH, base and tool, the marker and the target's own block).
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from kalibrot_pin.exceptions import InsufficientData
from kalibrot_pin.model import chain_pass
from kalibrot_pin.problem.measurements._blocks import marker_point_block
from kalibrot_pin.problem.measurements.base import IntArray, MeasurementModel, ModelContext
from kalibrot_pin.problem.state import (
    BASE_BLOCK,
    DH_BLOCK,
    TOOL_BLOCK,
    CalibrationState,
    Observations,
    marker_block,
)

if TYPE_CHECKING:
    from kalibrot_pin.data import MeasurementSet
    from kalibrot_pin.problem.blocks import ParameterBlock

DISTINCT_JOINTS = 1e-6
"""Two configurations are distinct when some joint differs by more than this [rad or m]."""


def distinct_rows(q: np.ndarray) -> int:
    """Number of distinct configurations among ``q`` (M, n) (:data:`DISTINCT_JOINTS` apart)."""
    if q.shape[0] == 0:
        return 0
    return int(np.unique(np.round(np.asarray(q, dtype=float) / DISTINCT_JOINTS), axis=0).shape[0])


def where(obs: Observations) -> str:
    """``"<source>: "`` for messages (empty without a source)."""
    return f"{obs.source}: " if obs.source else ""


def listed_rows(obs: Observations, rows: IntArray) -> str:
    """The file's row numbers of ``rows``, at most 8 of them, for messages."""
    numbers = [str(int(obs.rows[i])) for i in rows[:8]]
    return ", ".join(numbers) + (", ..." if rows.size > 8 else "")


def predicted_points(state: CalibrationState, q: np.ndarray, marker: int = 1) -> np.ndarray:
    """World positions (M, 3) [m] of marker ``marker`` at the configurations ``q`` (M, n)."""
    cp = chain_pass(state.model, q, jacobian=False, points=state.markers[marker - 1 : marker])
    return np.ascontiguousarray(cp.points[0].T)


def reach(state: CalibrationState) -> float:
    """A bound [m] on how far the tool reaches from the base.

    The sum of ``|a|`` and ``|d|`` of the chain plus the tool offset (no marker: it is not
    known before the fit).
    """
    P = np.abs(state.model.params)
    return float(P[:, 0].sum() + P[:, 2].sum() + np.linalg.norm(state.model.tool[:3, 3]))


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
    noun: ClassVar[str] = ""
    """What the target is called in messages (``"fixed point"``, ``"plane"``)."""
    min_distinct: ClassVar[int] = 1
    """Fewest distinct configurations of a group (see :meth:`validate`)."""
    joint_driven: ClassVar[bool] = True

    @classmethod
    def from_data(cls, data: MeasurementSet, context: ModelContext) -> tuple[MeasurementModel, ...]:
        """One model per label of :attr:`label_column` not claimed by another model."""
        labels = data.label(cls.label_column)
        if labels is None:
            return ()
        found = dict.fromkeys(str(x) for x in labels if x)
        return tuple(
            cls(name=f"{cls.kind}:{x}", label=x)
            for x in found
            if (cls.label_column, x) not in context.claimed
        )

    def claims(self) -> frozenset[tuple[str, str]]:
        """Its label."""
        return frozenset({(self.label_column, self.label)})

    def declared_blocks(self) -> tuple[ParameterBlock, ...]:
        """The marker that touches."""
        return (marker_point_block(self.marker),)

    def fixes(self, estimated: Callable[[str], bool]) -> frozenset[str]:
        """Nothing: the target moves with the robot (unknown), and so does the scale."""
        return frozenset()

    def gauge_reason(self) -> str:
        """The unknown target moves with the robot."""
        return f"{self.noun}s do not fix the robot's base pose: each unknown one moves with it"

    def minimum(self) -> int:
        """Fewest distinct configurations this group needs (:attr:`min_distinct`)."""
        return self.min_distinct

    def validate(self, state: CalibrationState, obs: Observations, rows: IntArray | None) -> None:
        """At least :meth:`minimum` distinct configurations in the group.

        Raises:
            InsufficientData: Fewer, naming the label, its rows and what is needed.
        """
        if rows is None:
            return
        n = distinct_rows(obs.q[rows])
        need = self.minimum()
        if n < need:
            raise InsufficientData(
                f"{where(obs)}{self.noun} {self.label!r} has {n} distinct configuration(s) "
                f"({rows.size} row(s): {listed_rows(obs, rows)}); it needs at least {need} "
                f"different configurations touching it: {self.too_few()}"
            )

    def too_few(self) -> str:
        """Why fewer than :meth:`minimum` configurations tell nothing (for the message)."""
        return "fewer only place the target and tell nothing of the robot"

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


__all__ = ["ContactMeasurement", "predicted_points", "reach"]

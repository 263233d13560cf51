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

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from kalibrot_pin.exceptions import InsufficientData, ProblemError
from kalibrot_pin.model import chain_pass
from kalibrot_pin.problem.blocks import PlaneBlock, fit_plane
from kalibrot_pin.problem.measurements.base import (
    Evaluation,
    IntArray,
    MeasurementModel,
    ModelContext,
    ModelOption,
)
from kalibrot_pin.problem.measurements.contact import (
    ContactMeasurement,
    listed_rows,
    predicted_points,
    where,
)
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
    from kalibrot_pin.data import MeasurementSet
    from kalibrot_pin.problem.blocks import ParameterBlock

COLLINEAR = 1e-6
"""Contacts are collinear when the second singular value of their spread is at most this
fraction of the first."""


def _normalised(value: Sequence[float], label: str) -> tuple[float, ...]:
    """A plane ``(n, d)`` with a unit normal, or a :class:`ProblemError` naming ``label``."""
    try:
        v = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.shape != (4,) or not np.all(np.isfinite(v)):
        raise ProblemError(f"plane {label!r}: expected (n_x, n_y, n_z, d), got {value!r}")
    norm = float(np.linalg.norm(v[:3]))
    if not norm > 0:
        raise ProblemError(f"plane {label!r}: the normal is zero")
    if abs(norm - 1.0) > 1e-6:
        raise ProblemError(
            f"plane {label!r}: the normal ({v[0]:g}, {v[1]:g}, {v[2]:g}) has length {norm:.6g}; "
            "expected a unit normal (n . p = d with |n| = 1, d in metres)"
        )
    return tuple(float(x) for x in np.concatenate([v[:3] / norm, [v[3] / norm]]))


def _parse_plane(text: str, length: float) -> tuple[str, tuple[float, ...]]:
    """``"table=0,0,1,0.02"`` -> ``("table", (0, 0, 1, 0.02 * length))``."""
    from kalibrot_pin.problem.measurements.base import parse_numbers

    label, _, rest = text.partition("=")
    values = parse_numbers(rest, 4)
    if not label.strip() or values is None:
        raise ProblemError(
            f"--plane-at: expected LABEL=NX,NY,NZ,D (a unit normal and the offset), got {text!r}"
        )
    n = values[:3]
    return label.strip(), (*n, values[3] * length)


@dataclass(frozen=True)
class PlaneMeasurement(ContactMeasurement):
    """The configurations of one group put a marker on one plane.

    Attributes:
        label: The group's label (the ``plane`` column of the data).
        marker: The marker (1-based) that touches the plane.
    """

    kind: ClassVar[str] = "plane"
    label_column: ClassVar[str] = "plane"
    noun: ClassVar[str] = "plane"
    min_distinct: ClassVar[int] = 3
    priority: ClassVar[int] = 70
    metric_pooling: ClassVar[Mapping[str, str]] = {"flatness": "rms"}
    metric_labels: ClassVar[Mapping[str, str]] = {"flatness": "plane flatness"}
    options: ClassVar[tuple[ModelOption, ...]] = (
        ModelOption(
            name="plane_at",
            flag="--plane-at",
            metavar="LABEL=NX,NY,NZ,D",
            help="a plane of known position in the robot's root frame (n . p = D, D in the "
            "length unit), for the rows labelled LABEL in the plane column; repeatable",
            parse=lambda text, units: _parse_plane(text, units.length),
            repeat=True,
        ),
    )

    plane_value: tuple[float, ...] = ()
    """The known plane ``(n_x, n_y, n_z, d)`` (unit normal, offset [m]), or ``()``: unknown."""

    def __post_init__(self) -> None:
        if self.plane_value:
            object.__setattr__(self, "plane_value", _normalised(self.plane_value, self.label))

    @classmethod
    def from_data(cls, data: MeasurementSet, context: ModelContext) -> tuple[MeasurementModel, ...]:
        """One model per ``plane`` label, known where ``plane_at`` (or ``planes``) gives it.

        Raises:
            ProblemError: A known plane for a label no row has.
        """
        known = dict(context.option("plane_at", ()))
        labels = data.label(cls.label_column)
        present = set() if labels is None else {str(x) for x in labels if x}
        missing = sorted(set(known) - present)
        if missing:
            raise ProblemError(
                f"--plane-at / plane_at: no row has the plane label {missing[0]!r} (plane "
                f"labels of the data: {sorted(present)})"
            )
        out: list[MeasurementModel] = []
        for m in super().from_data(data, context):
            assert isinstance(m, PlaneMeasurement)
            out.append(
                dataclasses.replace(m, plane_value=tuple(known[m.label])) if m.label in known else m
            )
        return tuple(out)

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

    def initial_values(self) -> dict[str, Any]:
        """The known plane, or the plane z = 0 (started from the data, :meth:`start`)."""
        value = self.plane_value or (0.0, 0.0, 1.0, 0.0)
        return {self.plane: np.array(value, dtype=float)}

    def given_blocks(self) -> tuple[str, ...]:
        """The plane, when it is known."""
        return (self.plane,) if self.plane_value else ()

    def minimum(self) -> int:
        """3 contacts for an unknown plane (it has 3 parameters), 1 for a known one."""
        return 1 if self.plane_value else self.min_distinct

    def validate(self, state: CalibrationState, obs: Observations, rows: IntArray | None) -> None:
        """At least :meth:`minimum` distinct contacts; those of an unknown plane not collinear.

        Raises:
            InsufficientData: Too few contacts, or contacts on one line (the nominal model's
                predictions), which leave the plane's tilt about that line free.
        """
        super().validate(state, obs, rows)
        if rows is None or self.plane_value:
            return
        pts = predicted_points(state, obs.q[rows], self.marker)
        spread = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        if spread[1] <= COLLINEAR * max(float(spread[0]), 1e-300):
            raise InsufficientData(
                f"{where(obs)}plane {self.label!r}: its {rows.size} contacts (rows "
                f"{listed_rows(obs, rows)}) lie on one line (nominal model); a plane needs "
                "at least 3 contacts that are not collinear, or its tilt about that line is "
                "free"
            )

    def too_few(self) -> str:
        """An unknown plane needs 3 contacts to be placed."""
        return "an unknown plane needs 3 contacts just to be placed (it has 3 parameters)"

    def fixes(self, estimated: Callable[[str], bool]) -> frozenset[str]:
        """A known plane fixes part of the world pose; an unknown one nothing."""
        return frozenset()

    def limitations(self) -> tuple[str, ...]:
        """Contacts tell only the distance to the plane."""
        return (
            "a plane's contacts tell only the distance to it: the robot's moves within the "
            "plane (and, for an unknown plane, its base pose) are not determined",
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

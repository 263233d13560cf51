"""Known points: configurations that put a marker at a point of known position.

The reference pins or nests of a robot cell, measured once by a coordinate-measuring
machine: every configuration ``q`` of the group ``label`` (the ``point`` label column, as
for free sockets) puts marker ``m`` (in the tool frame) at the point ``P`` whose position
in the robot's root frame is known::

    r = P - base · L_1(q_1) ··· L_n(q_n) · tool · m        (3 rows per configuration)

Unlike a free socket (:class:`~kalibrot_pin.problem.measurements.FixedPointMeasurement`),
the point does not move with the robot: known points fix the robot's base pose in the
cell and its scale. The point's block is given (not estimated); the command line reads it
from ``--point-at A=X,Y,Z`` in the length unit of the data.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.problem.measurements.base import (
    SCALE,
    WORLD,
    IntArray,
    MeasurementModel,
    ModelContext,
    ModelOption,
    Units,
    parse_numbers,
)
from kalibrot_pin.problem.measurements.contact import predicted_points, reach, where
from kalibrot_pin.problem.measurements.fixed_point import FixedPointMeasurement

NOMINAL_GAP = 0.25
"""[m] A known point further than this, and than the robot's reach, from the nominal
model's mean prediction of its seatings (the marker still at the tool origin) is refused:
the point is in another unit or frame."""

if TYPE_CHECKING:
    from kalibrot_pin.data import MeasurementSet
    from kalibrot_pin.problem.state import CalibrationState, Observations


def _parse_point(text: str, units: Units) -> tuple[str, tuple[float, float, float]]:
    """``"A=0.5,0.1,0.02"`` -> ``("A", (0.5, 0.1, 0.02))`` scaled to metres."""
    label, _, rest = text.partition("=")
    values = parse_numbers(rest, 3)
    if not label.strip() or values is None:
        raise ProblemError(
            f"--point-at: expected LABEL=X,Y,Z (the point's position in the robot's root "
            f"frame, in the length unit), got {text!r}"
        )
    x, y, z = (v * units.length for v in values)
    return label.strip(), (x, y, z)


@dataclass(frozen=True)
class KnownPointMeasurement(FixedPointMeasurement):
    """The configurations of one group put a marker at a point of known position.

    Attributes:
        label: The group's label (the ``point`` column of the data).
        marker: The marker (1-based) that touches the point.
        position: The point in the robot's root frame (3,) [m].
    """

    position: tuple[float, ...] = (0.0, 0.0, 0.0)

    kind: ClassVar[str] = "known_point"
    noun: ClassVar[str] = "known point"
    min_distinct: ClassVar[int] = 1
    priority: ClassVar[int] = 50
    options: ClassVar[tuple[ModelOption, ...]] = (
        ModelOption(
            name="point_at",
            flag="--point-at",
            metavar="A=X,Y,Z",
            help="a point of known position in the robot's root frame (a reference pin of "
            "the cell), in the length unit, for the rows labelled A in the point column; "
            "repeatable",
            parse=_parse_point,
            repeat=True,
        ),
    )
    metric_pooling: ClassVar[Mapping[str, str]] = {"consistency": "mean", "point_error": "rms"}
    metric_labels: ClassVar[Mapping[str, str]] = {
        "consistency": "consistency",
        "point_error": "known-point error",
    }

    def __post_init__(self) -> None:
        p = np.asarray(self.position, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ProblemError(
                f"known point {self.label!r}: expected a finite position (x, y, z) [m], got "
                f"{self.position!r}"
            )
        object.__setattr__(self, "position", tuple(float(v) for v in p))

    @classmethod
    def from_data(cls, data: MeasurementSet, context: ModelContext) -> tuple[MeasurementModel, ...]:
        """One model per ``point_at`` entry (label -> position [m]).

        Raises:
            ProblemError: A label given twice, or one that no row of the data has.
        """
        raw = context.option("point_at", ())
        given = list(raw.items()) if isinstance(raw, Mapping) else list(raw)
        labels = data.label(cls.label_column)
        present = set() if labels is None else {str(x) for x in labels if x}
        out: dict[str, KnownPointMeasurement] = {}
        for label, xyz in given:
            if label in out:
                raise ProblemError(f"--point-at / point_at: the point {label!r} is given twice")
            if label not in present:
                raise ProblemError(
                    f"--point-at / point_at: no row has the point label {label!r} (point "
                    f"labels of the data: {sorted(present)})"
                )
            out[label] = cls(name=f"{cls.kind}:{label}", label=label, position=tuple(xyz))
        return tuple(out.values())

    def initial_values(self) -> dict[str, Any]:
        """The known position."""
        return {self.point: np.array(self.position)}

    def given_blocks(self) -> tuple[str, ...]:
        """The point: known, never estimated."""
        return (self.point,)

    def start(self, state: CalibrationState, obs: Observations, rows: IntArray) -> dict[str, Any]:
        """Nothing to start: the point is known."""
        return {}

    def validate(self, state: CalibrationState, obs: Observations, rows: IntArray | None) -> None:
        """At least one seating, and the nominal robot within reach of the point.

        Raises:
            InsufficientData: No seating.
            ProblemError: The nominal model puts the marker further from the known point
                than a calibration corrects (the point in another unit or frame).
        """
        super().validate(state, obs, rows)
        if rows is None or rows.size == 0:
            return
        pts = predicted_points(state, obs.q[rows], self.marker)
        gap = float(np.linalg.norm(pts.mean(axis=0) - np.array(self.position)))
        if gap <= max(NOMINAL_GAP, reach(state)):  # the marker (a probe, a ball) is not known yet
            return
        scale = float(np.linalg.norm(self.position)) / max(
            float(np.linalg.norm(pts.mean(axis=0))), 1e-300
        )
        hint = ""
        for factor, unit in ((1e3, "mm"), (1e2, "cm")):
            if abs(scale / factor - 1.0) < 0.2:
                hint = (
                    f" (about {factor:g} times the robot's reach there: the point in {unit} read "
                    f"as metres? give --length-unit {unit} for the point and the data)"
                )
        raise ProblemError(
            f"{where(obs)}known point {self.label!r} at ({', '.join(f'{v:.4g}' for v in self.position)}) m "
            f"is {gap:.4g} m from where the nominal model puts the marker in its seatings{hint}; "
            "further than the robot reaches: check the point's value, unit and frame (the "
            "robot's root frame)"
        )

    def fixes(self, estimated: Callable[[str], bool]) -> frozenset[str]:
        """The robot's base pose in the cell and its scale."""
        return frozenset({WORLD, SCALE})

    def too_few(self) -> str:
        """No seating: nothing measured."""
        return "no seating measures nothing"

    def metrics(
        self, state: CalibrationState, obs: Observations, rows: IntArray | None
    ) -> dict[str, float]:
        """``point_error``: RMS distance [m] of the predicted points from the known one.

        Also the group's ``consistency`` (see the fixed point).
        """
        if rows is None or rows.size == 0:
            return {}
        pts = predicted_points(state, obs.q[rows], self.marker)
        err = float(np.sqrt(np.mean(np.sum((pts - np.array(self.position)) ** 2, axis=1))))
        return {**super().metrics(state, obs, rows), "point_error": err}


__all__ = ["KnownPointMeasurement"]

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

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from kalibrot_pin.exceptions import InsufficientData, ProblemError
from kalibrot_pin.problem.measurements._blocks import marker_point_block
from kalibrot_pin.problem.measurements.base import (
    SCALE,
    ConstraintMeasurement,
    Evaluation,
    IntArray,
    MeasurementModel,
    ModelContext,
    ModelOption,
    Units,
    parse_number,
)
from kalibrot_pin.problem.measurements.contact import predicted_points, reach, where
from kalibrot_pin.problem.measurements.fixed_point import FixedPointMeasurement
from kalibrot_pin.problem.state import CalibrationState, Observations, point_block

if TYPE_CHECKING:
    from kalibrot_pin.data import MeasurementSet
    from kalibrot_pin.problem.blocks import ParameterBlock

DISTANCE_STD = 5e-5
"""Default accuracy [m] of a known distance (a machined or printed fixture: 0.05 mm)."""
NOMINAL_TOLERANCE = 0.5
"""A known distance between two fixed points is refused when the nominal model puts the
points further than this fraction of it (and :data:`NOMINAL_SLACK`) from it: a calibration
corrects millimetres, not a unit or a wrong pair of sockets."""
NOMINAL_SLACK = 0.05
"""[m]: see :data:`NOMINAL_TOLERANCE`."""
_PAIR = re.compile(r"\s*([^:=\s][^:=]*?)\s*:\s*([^:=\s][^:=]*?)\s*=\s*(\S+)\s*")


def _unit_hint(ratio: float) -> str:
    """`` (1000 times: the distance in mm given as metres? ...)`` when ``ratio`` is a unit's."""
    for factor, unit in ((1e3, "mm"), (1e2, "cm")):
        if abs(ratio / factor - 1.0) < 0.2:
            return (
                f" ({factor:g} times: the distance in {unit} given as metres? give it in the "
                f"length unit of the data, --length-unit {unit} for {unit})"
            )
    return ""


def parse_distance_option(text: str, units: Units) -> tuple[str, str, float]:
    """``"A:B=0.050"`` -> ``("A", "B", 0.05 * units.length)`` [m].

    Raises:
        ProblemError: Not ``A:B=D`` with a positive plain decimal number.
    """
    m = _PAIR.fullmatch(text)
    d = None if m is None else parse_number(m.group(3))
    if m is None or d is None:
        raise ProblemError(
            f"--distance: expected A:B=DISTANCE, e.g. hole_0:hole_1=0.050 (A and B are point "
            f"labels or socket names, the distance a plain decimal number), got {text!r}"
        )
    if not d > 0:
        raise ProblemError(f"--distance {text}: the distance must be positive, got {d:g}")
    return m.group(1), m.group(2), d * units.length


def _parse_std(text: str, units: Units) -> float:
    value = parse_number(text)
    if value is None or not value > 0:
        raise ProblemError(f"--distance-std: expected a positive number [m], got {text!r}")
    return value


def _end_block(end: str) -> str:
    """The block of a distance's end: a marker (``marker<k>``) or a fixed point."""
    return end if re.fullmatch(r"marker[1-9][0-9]*", end) else point_block(end)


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
    priority: ClassVar[int] = 80
    options: ClassVar[tuple[ModelOption, ...]] = (
        ModelOption(
            name="distance",
            flag="--distance",
            metavar="A:B=D",
            help="a known distance between two fixed points (point labels or socket names; "
            "for sockets in several placements, each placement that has both) or markers "
            "(marker1, ...), in the length unit, e.g. hole_0:hole_1=0.050; repeatable",
            parse=parse_distance_option,
            repeat=True,
        ),
        ModelOption(
            name="distance_std",
            flag="--distance-std",
            metavar="M",
            help="accuracy of the known distances [m] (default 5e-5)",
            parse=_parse_std,
            evaluation=False,
        ),
    )
    metric_pooling: ClassVar[Mapping[str, str]] = {"distance_error": "mean_abs"}
    metric_labels: ClassVar[Mapping[str, str]] = {"distance_error": "distance error"}

    def __post_init__(self) -> None:
        if not (np.isfinite(self.distance) and self.distance > 0):
            raise ProblemError(
                f"distance {self._pair()}: must be a positive distance [m], got {self.distance}"
            )
        if not (np.isfinite(self.std) and self.std > 0):
            raise ProblemError(
                f"distance {self._pair()}: needs a positive accuracy [m], got {self.std}"
            )
        if self.a == self.b:
            raise ProblemError(f"distance {self._pair()}: names the same point twice")

    def _pair(self) -> str:
        return f"{_label(self.a)}:{_label(self.b)}"

    @classmethod
    def between(
        cls, a: str, b: str, distance: float, std: float = DISTANCE_STD
    ) -> DistanceMeasurement:
        """The distance [m] between two fixed points or markers, with accuracy ``std`` [m].

        ``a`` and ``b`` are labels: point labels (``"hole_0"``) or markers (``"marker1"``).
        """
        return cls(
            name=f"distance:{a}:{b}", a=_end_block(a), b=_end_block(b), distance=float(distance),
            std=float(std),
        )  # fmt: skip

    @classmethod
    def from_data(cls, data: MeasurementSet, context: ModelContext) -> tuple[MeasurementModel, ...]:
        """The data's known distances and those of the ``distance`` option.

        An option's ends are point labels of the data, or socket names that apply in every
        placement (``<placement>/<name>`` labels) that has both, or markers; the accuracy
        is the ``distance_std`` option (default :data:`DISTANCE_STD`).

        Raises:
            ProblemError: A distance that names no pair of the data's fixed points.
        """
        std = float(context.option("distance_std", DISTANCE_STD))
        items = [(str(a), str(b), float(d)) for a, b, d in data.distances]
        labels = data.label("point")
        known = sorted({str(x) for x in labels if x}) if labels is not None else []
        for a, b, d in context.option("distance", ()):
            items += [(x, y, d) for x, y in _pairs(a, b, known)]
        return tuple(cls.between(a, b, d, std) for a, b, d in items)

    @classmethod
    def check_models(cls, models: Sequence[MeasurementModel]) -> None:
        """Each pair of points at most once (in either order).

        Raises:
            ProblemError: A pair given twice, naming both values.
        """
        seen: dict[frozenset[str], DistanceMeasurement] = {}
        for m in models:
            if not isinstance(m, DistanceMeasurement):
                continue
            key = frozenset({m.a, m.b})
            if key in seen:
                first = seen[key]
                same = "the same value" if first.distance == m.distance else "different values"
                raise ProblemError(
                    f"known distances (--distance / distances): {first._pair()} is given twice "
                    f"({first.distance:g} m and {m.distance:g} m as {m._pair()}, {same}); give "
                    "each pair of points once"
                )
            seen[key] = m

    def declared_blocks(self) -> tuple[ParameterBlock, ...]:
        """The markers among its ends (fixed points are the fixed-point models' blocks)."""
        return tuple(
            marker_point_block(int(e[6:])) for e in (self.a, self.b) if e.startswith("marker")
        )

    def fixes(self, estimated: Callable[[str], bool]) -> frozenset[str]:
        """The overall scale."""
        return frozenset({SCALE})

    def validate(self, state: CalibrationState, obs: Observations, rows: IntArray | None) -> None:
        """A distance between two fixed points must be near what the nominal model predicts.

        Raises:
            InsufficientData: No two points the robot reaches are that far apart: no
                calibration can meet the distance, nothing can be identified from it.
            ProblemError: The nominal model puts the two points further from the known
                distance than a calibration corrects (a unit slip, the wrong sockets).
        """
        ends = [_centre(state, obs, e) for e in (self.a, self.b)]
        if ends[0] is None or ends[1] is None:
            return
        nominal = float(np.linalg.norm(ends[0] - ends[1]))
        if abs(nominal - self.distance) <= max(NOMINAL_TOLERANCE * self.distance, NOMINAL_SLACK):
            return
        hint = _unit_hint(self.distance / max(nominal, 1e-300))
        span = 2.0 * (reach(state) + float(np.linalg.norm(state.markers, axis=1).max(initial=0.0)))
        said = f"{where(obs)}known distance (--distance / distances) {self._pair()} = {self.distance:g} m"
        if self.distance > span:
            raise InsufficientData(
                f"{said}, but no two points this robot reaches are more than {span:.3g} m apart"
                f"{hint}: no calibration can meet it; check the distance's value and unit"
            )
        raise ProblemError(
            f"{said}, but the nominal model puts the two points {nominal:.4g} m apart{hint}; a "
            "calibration corrects millimetres: check the distance's value and unit, which "
            "points it names, and the joint values (their unit: --angle-unit)"
        )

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


def _label(block: str) -> str:
    return block.split(":", 1)[1] if block.startswith("point:") else block


def _named(x: str, known: Sequence[str]) -> bool:
    """Whether ``x`` is a label of the data or a marker (``marker<k>``)."""
    return (x in known) or re.fullmatch(r"marker[1-9][0-9]*", x) is not None


def _pairs(a: str, b: str, known: Sequence[str]) -> list[tuple[str, str]]:
    """The label pairs that a distance between ``a`` and ``b`` names in the data.

    Both labels, or ``<placement>/a`` and ``<placement>/b`` in every placement that has
    both, or markers.

    Raises:
        ProblemError: No pair.
    """
    if all(_named(x, known) for x in (a, b)):
        return [(a, b)]
    placements = sorted({x.split("/", 1)[0] for x in known if "/" in x})
    pairs = [
        (f"{p}/{a}", f"{p}/{b}") for p in placements if f"{p}/{a}" in known and f"{p}/{b}" in known
    ]
    if not pairs:
        raise ProblemError(
            f"--distance {a}:{b}: no placement has both fixed points (point labels of the "
            f"data: {list(known)})"
        )
    return pairs


def _centre(state: CalibrationState, obs: Observations, block: str) -> Any:
    """The nominal predicted centre (3,) of a fixed point's rows, or None (a marker)."""
    if not block.startswith("point:"):
        return None
    labels = obs.labels.get(FixedPointMeasurement.label_column)
    rows = np.zeros(0, dtype=np.int64) if labels is None else np.flatnonzero(labels == block[6:])
    if rows.size == 0:
        return None
    return predicted_points(state, obs.q[rows]).mean(axis=0)


__all__ = ["DISTANCE_STD", "DistanceMeasurement", "parse_distance_option"]

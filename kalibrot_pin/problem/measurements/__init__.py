"""Measurement models: each kind of measurement gives residual rows and their Jacobian.

:class:`MeasurementModel` is the extension family (the contract: its data and options, its
blocks, residuals and exact Jacobians, what it can and cannot determine, its figures, its
record in RESULT.json; :mod:`.base`); the registry (:func:`measurement_types`) maps each
kind to its class and is what the problem, the data readers and the command line use. A new
kind of measurement is one new module with a subclass plus an entry in
:data:`MEASUREMENT_TYPES` (or, outside the package, a call to
:func:`register_measurement_type`).

* ``sensor``: points (and one orientation) in a sensor's frame (tracker, motion capture);
* ``tree_sensor``: points (and one orientation) through several chains of a tree: a sensor
  on the robot itself (a head camera), markers on several branches (two hands on a torso);
* ``known_point``: a group of configurations puts a marker at a point of known position;
* ``fixed_point``: a group of configurations puts a marker at one unknown point;
* ``plane``: a group of configurations puts a marker on one plane (unknown or known);
* ``distance``: a known distance between two points (fixed points or markers);
* ``prior``: the nominal parameters are known to a tolerance (a regulariser).
"""

from __future__ import annotations

from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.problem.measurements.base import (
    POOLINGS,
    SCALE,
    WORLD,
    ConstraintMeasurement,
    Evaluation,
    MeasurementModel,
    ModelContext,
    ModelOption,
    Units,
    parse_number,
    parse_numbers,
)
from kalibrot_pin.problem.measurements.contact import (
    DISTINCT_JOINTS,
    ContactMeasurement,
    distinct_rows,
    predicted_points,
)
from kalibrot_pin.problem.measurements.distance import (
    DISTANCE_STD,
    DistanceMeasurement,
    parse_distance_option,
)
from kalibrot_pin.problem.measurements.fixed_point import FixedPointMeasurement, consistency
from kalibrot_pin.problem.measurements.known_point import KnownPointMeasurement
from kalibrot_pin.problem.measurements.plane import PlaneMeasurement
from kalibrot_pin.problem.measurements.prior import PriorMeasurement, prior_tolerances
from kalibrot_pin.problem.measurements.sensor import (
    ORIENTATION_COMPONENTS,
    ORIENTATION_FORMS,
    POSITION_COMPONENTS,
    SensorMeasurement,
)
from kalibrot_pin.problem.measurements.tree_sensor import TreeSensorMeasurement

MEASUREMENT_TYPES: dict[str, type[MeasurementModel]] = {
    cls.kind: cls
    for cls in (
        SensorMeasurement,
        TreeSensorMeasurement,
        KnownPointMeasurement,
        FixedPointMeasurement,
        PlaneMeasurement,
        DistanceMeasurement,
        PriorMeasurement,
    )
}
"""Measurement kind -> class: the package's types and those registered since."""


def register_measurement_type(cls: type[MeasurementModel]) -> type[MeasurementModel]:
    """Register a measurement type (usable as a class decorator); returns ``cls``.

    Its :meth:`~MeasurementModel.from_data` then runs for every problem built from data,
    its :attr:`~MeasurementModel.options` join the command line's, and RESULT.json files
    holding its :meth:`~MeasurementModel.to_json` read back.

    Raises:
        ProblemError: Not a :class:`MeasurementModel` subclass, no ``kind``, a kind already
            registered by another class, or an option name or flag another type uses.
    """
    if not (isinstance(cls, type) and issubclass(cls, MeasurementModel)):
        raise ProblemError(f"a measurement type must subclass MeasurementModel, got {cls!r}")
    kind = cls.kind
    if not isinstance(kind, str) or not kind:
        raise ProblemError(f"{cls.__name__}: a measurement type needs a non-empty `kind`")
    if MEASUREMENT_TYPES.get(kind, cls) is not cls:
        raise ProblemError(
            f"{cls.__name__}: the measurement kind {kind!r} is already registered by "
            f"{MEASUREMENT_TYPES[kind].__name__}"
        )
    _check_options(cls)
    MEASUREMENT_TYPES[kind] = cls
    return cls


def _check_options(cls: type[MeasurementModel]) -> None:
    """No option name or flag of ``cls`` may be another registered type's.

    Raises:
        ProblemError: Naming the option and the type that has it.
    """
    taken = {
        key: other.__name__
        for other in MEASUREMENT_TYPES.values()
        if other is not cls
        for option in other.options
        for key in (option.name, option.flag)
    }
    for option in cls.options:
        for key in (option.name, option.flag):
            if key in taken:
                raise ProblemError(
                    f"{cls.__name__}: the measurement option {key!r} is already {taken[key]}'s"
                )


def unregister_measurement_type(kind: str) -> None:
    """Remove a type registered with :func:`register_measurement_type` (not a package one).

    Raises:
        ProblemError: An unknown kind, or one of the package's own types.
    """
    if kind in _BUILTIN:
        raise ProblemError(f"the measurement kind {kind!r} is one of the package's own types")
    if kind not in MEASUREMENT_TYPES:
        raise ProblemError(f"no measurement kind {kind!r} is registered")
    del MEASUREMENT_TYPES[kind]


def measurement_types() -> tuple[type[MeasurementModel], ...]:
    """The registered types, in the order their :meth:`~MeasurementModel.from_data` runs."""
    return tuple(sorted(MEASUREMENT_TYPES.values(), key=lambda c: c.priority))


def measurement_options() -> tuple[ModelOption, ...]:
    """Every registered type's options (:class:`ModelOption`), in the types' order."""
    return tuple(option for cls in measurement_types() for option in cls.options)


_BUILTIN = frozenset(MEASUREMENT_TYPES)

__all__ = [
    "DISTANCE_STD",
    "DISTINCT_JOINTS",
    "MEASUREMENT_TYPES",
    "ORIENTATION_COMPONENTS",
    "ORIENTATION_FORMS",
    "POOLINGS",
    "POSITION_COMPONENTS",
    "SCALE",
    "WORLD",
    "ConstraintMeasurement",
    "ContactMeasurement",
    "DistanceMeasurement",
    "Evaluation",
    "FixedPointMeasurement",
    "KnownPointMeasurement",
    "MeasurementModel",
    "ModelContext",
    "ModelOption",
    "PlaneMeasurement",
    "PriorMeasurement",
    "SensorMeasurement",
    "TreeSensorMeasurement",
    "Units",
    "consistency",
    "distinct_rows",
    "measurement_options",
    "measurement_types",
    "parse_distance_option",
    "parse_number",
    "parse_numbers",
    "predicted_points",
    "prior_tolerances",
    "register_measurement_type",
    "unregister_measurement_type",
]

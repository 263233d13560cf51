"""Measurement models: each kind of measurement gives residual rows and their Jacobian.

:class:`MeasurementModel` is the extension family (residuals measured minus predicted, the
Jacobian of the predictions per parameter block, vectorised over a chunk of samples; row
weights, noise groups and units); the registry :data:`MEASUREMENT_TYPES` maps each kind to
its class. A new kind of measurement is one new module with a subclass plus an entry here.

* ``sensor``: points (and one orientation) in a sensor's frame (tracker, motion capture);
* ``fixed_point``: a group of configurations puts a marker at one unknown point;
* ``distance``: a known distance between two points (fixed points or markers);
* ``plane``: a group of configurations puts a marker on one plane;
* ``prior``: the nominal parameters are known to a tolerance (a regulariser);
* ``tree_sensor``: points (and one orientation) through several chains of a tree: a sensor
  on the robot itself (a head camera), markers on several branches (two hands on a torso).
"""

from __future__ import annotations

from kalibrot_pin.problem.measurements.base import (
    ConstraintMeasurement,
    Evaluation,
    MeasurementModel,
)
from kalibrot_pin.problem.measurements.contact import ContactMeasurement, predicted_points
from kalibrot_pin.problem.measurements.distance import DISTANCE_STD, DistanceMeasurement
from kalibrot_pin.problem.measurements.fixed_point import FixedPointMeasurement, consistency
from kalibrot_pin.problem.measurements.plane import PlaneMeasurement
from kalibrot_pin.problem.measurements.prior import PriorMeasurement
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
        FixedPointMeasurement,
        DistanceMeasurement,
        PlaneMeasurement,
        PriorMeasurement,
        TreeSensorMeasurement,
    )
}
"""Measurement kind -> class."""

__all__ = [
    "DISTANCE_STD",
    "MEASUREMENT_TYPES",
    "ORIENTATION_COMPONENTS",
    "ORIENTATION_FORMS",
    "POSITION_COMPONENTS",
    "ConstraintMeasurement",
    "ContactMeasurement",
    "DistanceMeasurement",
    "Evaluation",
    "FixedPointMeasurement",
    "MeasurementModel",
    "PlaneMeasurement",
    "PriorMeasurement",
    "SensorMeasurement",
    "TreeSensorMeasurement",
    "consistency",
    "predicted_points",
]

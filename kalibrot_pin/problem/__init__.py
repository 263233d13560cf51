"""The calibration problem: parameter blocks, measurement models, normal equations.

* :mod:`.blocks`: the parameter blocks (DH table, poses, rotations, points, planes), each
  knowing its names, units, manifold, default bounds and retraction;
* :mod:`.measurements`: the measurement models (points and orientations in a sensor's
  frame, fixed points, known distances, plane contacts, a sensor on the robot or several
  tips on a tree), each giving residual rows and their exact Jacobian per block;
* :class:`ParameterLayout`: the blocks' flat parameter vector; :class:`CalibrationState`:
  a value per block;
* :class:`CalibrationProblem`: layout + models + what is estimated, weighted, bounded; it
  turns measurements into :class:`Observations` and gives the residuals and the normal
  equations, chunk by chunk over samples.
"""

from __future__ import annotations

from kalibrot_pin.problem.blocks import (
    BLOCK_TYPES,
    COMPLIANCE_BOUND,
    DEFAULT_ANGLE_BOUND,
    DEFAULT_LENGTH_BOUND,
    ComplianceBlock,
    DHBlock,
    ParameterBlock,
    PlaneBlock,
    PointBlock,
    PoseBlock,
    RotationBlock,
)
from kalibrot_pin.problem.build import models_for_data
from kalibrot_pin.problem.compliance import COMPLIANCE_BLOCK
from kalibrot_pin.problem.layout import ParameterLayout
from kalibrot_pin.problem.measurements import (
    MEASUREMENT_TYPES,
    ORIENTATION_COMPONENTS,
    ORIENTATION_FORMS,
    POSITION_COMPONENTS,
    SCALE,
    WORLD,
    DistanceMeasurement,
    Evaluation,
    FixedPointMeasurement,
    MeasurementModel,
    ModelContext,
    ModelOption,
    PlaneMeasurement,
    PriorMeasurement,
    SensorMeasurement,
    TreeSensorMeasurement,
    Units,
    consistency,
    measurement_options,
    measurement_types,
    predicted_points,
    register_measurement_type,
    unregister_measurement_type,
)
from kalibrot_pin.problem.options import (
    DEFAULT_CHUNK,
    FD_STEP,
    JACOBIAN_METHODS,
    LOSSES,
    ProblemOptions,
)
from kalibrot_pin.problem.problem import CalibrationProblem, robust_rho
from kalibrot_pin.problem.rigid import RIGID_SAMPLES, rigid_parameters
from kalibrot_pin.problem.start import REGISTRATION_SAMPLES, initial_state
from kalibrot_pin.problem.state import (
    BASE_BLOCK,
    DH_BLOCK,
    FRAME_BLOCK,
    MARKER_ROTATION_BLOCK,
    TOOL_BLOCK,
    CalibrationState,
    NormalEquations,
    Observations,
    base_block,
    dh_block,
    frame_block,
    marker_block,
    plane_block,
    point_block,
    tool_block,
)

__all__ = [
    "COMPLIANCE_BLOCK",
    "COMPLIANCE_BOUND",
    "ComplianceBlock",
    "BASE_BLOCK",
    "BLOCK_TYPES",
    "DEFAULT_ANGLE_BOUND",
    "DEFAULT_CHUNK",
    "DEFAULT_LENGTH_BOUND",
    "DH_BLOCK",
    "FD_STEP",
    "FRAME_BLOCK",
    "JACOBIAN_METHODS",
    "LOSSES",
    "MARKER_ROTATION_BLOCK",
    "MEASUREMENT_TYPES",
    "ORIENTATION_COMPONENTS",
    "ORIENTATION_FORMS",
    "POSITION_COMPONENTS",
    "REGISTRATION_SAMPLES",
    "RIGID_SAMPLES",
    "SCALE",
    "WORLD",
    "TOOL_BLOCK",
    "CalibrationProblem",
    "CalibrationState",
    "DHBlock",
    "DistanceMeasurement",
    "Evaluation",
    "FixedPointMeasurement",
    "MeasurementModel",
    "ModelContext",
    "ModelOption",
    "NormalEquations",
    "Observations",
    "ParameterBlock",
    "ParameterLayout",
    "PlaneBlock",
    "PlaneMeasurement",
    "PriorMeasurement",
    "ProblemOptions",
    "PointBlock",
    "PoseBlock",
    "RotationBlock",
    "SensorMeasurement",
    "TreeSensorMeasurement",
    "Units",
    "base_block",
    "consistency",
    "dh_block",
    "frame_block",
    "initial_state",
    "marker_block",
    "measurement_options",
    "measurement_types",
    "models_for_data",
    "plane_block",
    "point_block",
    "predicted_points",
    "register_measurement_type",
    "rigid_parameters",
    "robust_rho",
    "tool_block",
    "unregister_measurement_type",
]

"""The calibration problem: what is estimated, from which measurements, how it is weighted.

:class:`CalibrationProblem` holds the nominal model, the parameter layout, the estimate
mask, bounds and weights; it turns measurements into :class:`Observations` and gives the
residuals, their Jacobian and the normal equations, chunk by chunk over configurations.
:class:`CalibrationState` is a point of the parameter space.
"""

from __future__ import annotations

from kalibrot_pin.problem.options import (
    DEFAULT_ANGLE_BOUND,
    DEFAULT_LENGTH_BOUND,
    FD_STEP,
    ORIENTATION_COMPONENTS,
    POSITION_COMPONENTS,
    default_bounds,
)
from kalibrot_pin.problem.problem import (
    DEFAULT_CHUNK,
    FRAME_NAMES,
    JACOBIAN_METHODS,
    LOSSES,
    MARKER_ROTATION_NAMES,
    ORIENTATION_FORMS,
    CalibrationProblem,
    robust_rho,
)
from kalibrot_pin.problem.start import REGISTRATION_SAMPLES, initial_state
from kalibrot_pin.problem.state import CalibrationState, NormalEquations, Observations

__all__ = [
    "DEFAULT_ANGLE_BOUND",
    "DEFAULT_CHUNK",
    "DEFAULT_LENGTH_BOUND",
    "FD_STEP",
    "FRAME_NAMES",
    "JACOBIAN_METHODS",
    "LOSSES",
    "MARKER_ROTATION_NAMES",
    "ORIENTATION_COMPONENTS",
    "ORIENTATION_FORMS",
    "POSITION_COMPONENTS",
    "REGISTRATION_SAMPLES",
    "CalibrationProblem",
    "CalibrationState",
    "NormalEquations",
    "Observations",
    "default_bounds",
    "initial_state",
    "robust_rho",
]

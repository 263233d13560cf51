"""kalibrot-pin: robot kinematic calibration on DH models and URDFs, checked with Pinocchio.

The public API is re-exported here; heavy dependencies (Pinocchio, matplotlib,
meshcat, proxsuite) are imported only by the functions that need them.
"""

from __future__ import annotations

from kalibrot_pin._version import __version__
from kalibrot_pin.dh import BASE_TOOL_NAMES, CONVENTIONS, DHModel
from kalibrot_pin.exceptions import (
    ConventionError,
    DatasetError,
    DataWarning,
    FrameNotFound,
    KalibrotError,
    KalibrotWarning,
    ModelError,
    OutputError,
    ProblemError,
    RankDeficientWarning,
    SolverNotFound,
    URDFError,
)
from kalibrot_pin.kinematics import FKResult, forward_kinematics, pose_jacobian
from kalibrot_pin.pin_model import to_pinocchio_model, to_pinocchio_parameter_model

__all__ = [
    "BASE_TOOL_NAMES",
    "CONVENTIONS",
    "ConventionError",
    "DHModel",
    "DataWarning",
    "DatasetError",
    "FKResult",
    "FrameNotFound",
    "KalibrotError",
    "KalibrotWarning",
    "ModelError",
    "OutputError",
    "ProblemError",
    "RankDeficientWarning",
    "SolverNotFound",
    "URDFError",
    "__version__",
    "forward_kinematics",
    "pose_jacobian",
    "to_pinocchio_model",
    "to_pinocchio_parameter_model",
]

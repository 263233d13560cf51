"""kalibrot-pin: robot kinematic calibration on DH models and URDFs, checked with Pinocchio.

The short public API is re-exported here; each subpackage exports its own nouns and verbs
and stands on a floor: it imports only from its own floor and the floors below
(``docs/internals.md``, checked by ``tests/test_architecture.py``):

=====  ==========================================  ======================================
floor  entries                                     what they hold
=====  ==========================================  ======================================
1      ``geometry``, ``model``,                    SO(3) / SE(3) and registration; DH models,
       ``exceptions.py``, ``files.py``             batched kinematics and Jacobians; the
                                                   error types; output transactions
2      ``urdf``, ``data``                          URDF in and out, inertias; measurement
                                                   sets, CSV, datasets, simulation, ROS bags
3      ``problem``                                 parameter blocks, measurement models
                                                   (one module each), residuals, equations
4      ``analysis``                                identifiability, noise levels, data
                                                   checks, campaign planning
5      ``solvers``, ``results``                    ``pinv`` / ``qp``, :func:`calibrate`,
                                                   k-fold, model selection; the result,
                                                   RESULT.json, evaluation, compensation
6      ``plots``, ``viewer``, ``report``,          figures, meshcat scenes, the HTML report;
       ``fleet``                                   many robots on Dask, drift
7      ``cli``, ``__main__.py``                    the ``kalibrot-pin`` command
=====  ==========================================  ======================================

The numerical core is imported eagerly; everything else on first use, so that
``import kalibrot_pin`` stays fast and Pinocchio, matplotlib, meshcat and proxsuite are
imported only by the functions that need them.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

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
from kalibrot_pin.model import DHModel, KinematicTree, forward_kinematics, pose_jacobian

__version__ = "0.1.0"

# name -> subpackage, imported on first attribute access (PEP 562)
_LAZY = {
    "MeasurementSet": "kalibrot_pin.data",
    "perturb_model": "kalibrot_pin.data",
    "random_configurations": "kalibrot_pin.data",
    "simulate_measurements": "kalibrot_pin.data",
    "read_measurements": "kalibrot_pin.data.csv",
    "write_measurements": "kalibrot_pin.data.csv",
    "read_dh_model": "kalibrot_pin.data.model_file",
    "write_dh_model": "kalibrot_pin.data.model_file",
    "load_dataset": "kalibrot_pin.data.datasets",
    "URDFChain": "kalibrot_pin.urdf",
    "dh_from_urdf": "kalibrot_pin.urdf",
    "load_robot_chain": "kalibrot_pin.urdf",
    "write_calibrated_urdf": "kalibrot_pin.urdf",
    "CalibrationProblem": "kalibrot_pin.problem",
    "ProblemOptions": "kalibrot_pin.problem",
    "CheckOptions": "kalibrot_pin.solvers",
    "SolverOptions": "kalibrot_pin.solvers",
    "base_parameters": "kalibrot_pin.analysis",
    "identification_matrix": "kalibrot_pin.analysis",
    "observability_indices": "kalibrot_pin.analysis",
    "calibrate": "kalibrot_pin.solvers",
    "CalibrationResult": "kalibrot_pin.results",
    "write_report": "kalibrot_pin.report",
    "show_calibration": "kalibrot_pin.viewer",
}

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from kalibrot_pin.analysis import base_parameters, identification_matrix, observability_indices
    from kalibrot_pin.data import (
        MeasurementSet,
        perturb_model,
        random_configurations,
        simulate_measurements,
    )
    from kalibrot_pin.data.csv import read_measurements, write_measurements
    from kalibrot_pin.data.datasets import load_dataset
    from kalibrot_pin.data.model_file import read_dh_model, write_dh_model
    from kalibrot_pin.problem import CalibrationProblem, ProblemOptions
    from kalibrot_pin.report import write_report
    from kalibrot_pin.results import CalibrationResult
    from kalibrot_pin.solvers import CheckOptions, SolverOptions, calibrate
    from kalibrot_pin.urdf import URDFChain, dh_from_urdf, load_robot_chain, write_calibrated_urdf
    from kalibrot_pin.viewer import show_calibration


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'kalibrot_pin' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "CalibrationProblem",
    "CalibrationResult",
    "CheckOptions",
    "ConventionError",
    "DHModel",
    "DataWarning",
    "DatasetError",
    "FrameNotFound",
    "KalibrotError",
    "KalibrotWarning",
    "KinematicTree",
    "MeasurementSet",
    "ModelError",
    "OutputError",
    "ProblemError",
    "ProblemOptions",
    "RankDeficientWarning",
    "SolverNotFound",
    "SolverOptions",
    "URDFChain",
    "URDFError",
    "__version__",
    "base_parameters",
    "calibrate",
    "dh_from_urdf",
    "forward_kinematics",
    "identification_matrix",
    "load_dataset",
    "load_robot_chain",
    "observability_indices",
    "perturb_model",
    "pose_jacobian",
    "random_configurations",
    "read_dh_model",
    "read_measurements",
    "show_calibration",
    "simulate_measurements",
    "write_calibrated_urdf",
    "write_dh_model",
    "write_measurements",
    "write_report",
]

"""kalibrot-pin: robot kinematic calibration on DH models and URDFs, checked with Pinocchio.

The public API is re-exported here. The numerical core (``DHModel``, forward kinematics,
the analytic Jacobian) is imported eagerly; everything else is loaded on first use, so
``import kalibrot_pin`` stays fast and Pinocchio, matplotlib, meshcat and proxsuite are
imported only by the functions that need them.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from kalibrot_pin._version import __version__

# imported eagerly: the module of the same name would otherwise shadow the function once
# any code imports ``kalibrot_pin.calibrate`` (cheap: numpy only)
from kalibrot_pin.calibrate import calibrate  # noqa: E402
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
from kalibrot_pin.measurements import MeasurementSet

# name -> module, imported on first attribute access (PEP 562)
_LAZY = {
    "CalibrationProblem": "kalibrot_pin.problem",
    "CalibrationResult": "kalibrot_pin.result",
    "ErrorReport": "kalibrot_pin.result",
    "available_solvers": "kalibrot_pin.solvers",
    "BaseParameters": "kalibrot_pin.identifiability",
    "ObservabilityIndices": "kalibrot_pin.identifiability",
    "base_parameters": "kalibrot_pin.identifiability",
    "identification_matrix": "kalibrot_pin.identifiability",
    "observability_indices": "kalibrot_pin.identifiability",
    "read_measurements": "kalibrot_pin.dataset",
    "write_measurements": "kalibrot_pin.dataset",
    "read_kalibrot_pair": "kalibrot_pin.dataset",
    "DHModelSpec": "kalibrot_pin.model_io",
    "read_dh_model": "kalibrot_pin.model_io",
    "write_dh_model": "kalibrot_pin.model_io",
    "paper_configurations": "kalibrot_pin.simulate",
    "random_configurations": "kalibrot_pin.simulate",
    "simulate_measurements": "kalibrot_pin.simulate",
    "perturb_model": "kalibrot_pin.simulate",
    "paper_3r": "kalibrot_pin.simulate",
    "paper_stanford": "kalibrot_pin.simulate",
    "paper_kuka": "kalibrot_pin.simulate",
    "URDFChain": "kalibrot_pin.urdf",
    "dh_from_urdf": "kalibrot_pin.urdf",
    "calibrated_urdf_text": "kalibrot_pin.urdf_export",
    "write_calibrated_urdf": "kalibrot_pin.urdf_export",
    "urdf_from_dh": "kalibrot_pin.urdf_export",
    "available_robots": "kalibrot_pin.robots",
    "load_robot_chain": "kalibrot_pin.robots",
    "load_robot_description": "kalibrot_pin.robots",
    "to_pinocchio_model": "kalibrot_pin.pin_model",
    "to_pinocchio_parameter_model": "kalibrot_pin.pin_model",
    "show_calibration": "kalibrot_pin.viewer",
    "start_viewer": "kalibrot_pin.viewer",
    "write_static_html": "kalibrot_pin.viewer",
    "write_report": "kalibrot_pin.report",
    "DataDiagnosis": "kalibrot_pin.diagnostics",
    "check_data": "kalibrot_pin.diagnostics",
    "diagnose": "kalibrot_pin.diagnostics",
    "DatasetInfo": "kalibrot_pin.datasets",
    "read_dataset": "kalibrot_pin.datasets",
    "load_dataset": "kalibrot_pin.datasets",
    "find_datasets": "kalibrot_pin.datasets",
    "generate_paper_datasets": "kalibrot_pin.datasets",
    "plot_parameters": "kalibrot_pin.plots",
    "plot_parameter_errors": "kalibrot_pin.plots",
    "plot_identification_matrix": "kalibrot_pin.plots",
    "plot_convergence": "kalibrot_pin.plots",
    "plot_observability": "kalibrot_pin.plots",
    "plot_residuals": "kalibrot_pin.plots",
    "plot_robot": "kalibrot_pin.plots",
    "save_figure": "kalibrot_pin.plots",
    "parse_measurements": "kalibrot_pin.dataset",
    "PaperCase": "kalibrot_pin.simulate",
    "urdf_scene_robots": "kalibrot_pin.viewer",
    "VarianceComponents": "kalibrot_pin.weighting",
    "variance_components": "kalibrot_pin.weighting",
}

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from kalibrot_pin.dataset import (
        parse_measurements,
        read_kalibrot_pair,
        read_measurements,
        write_measurements,
    )
    from kalibrot_pin.datasets import (
        DatasetInfo,
        find_datasets,
        generate_paper_datasets,
        load_dataset,
        read_dataset,
    )
    from kalibrot_pin.diagnostics import DataDiagnosis, check_data, diagnose
    from kalibrot_pin.identifiability import (
        BaseParameters,
        ObservabilityIndices,
        base_parameters,
        identification_matrix,
        observability_indices,
    )
    from kalibrot_pin.model_io import DHModelSpec, read_dh_model, write_dh_model
    from kalibrot_pin.pin_model import to_pinocchio_model, to_pinocchio_parameter_model
    from kalibrot_pin.plots import (
        plot_convergence,
        plot_identification_matrix,
        plot_observability,
        plot_parameter_errors,
        plot_parameters,
        plot_residuals,
        plot_robot,
        save_figure,
    )
    from kalibrot_pin.problem import CalibrationProblem
    from kalibrot_pin.report import write_report
    from kalibrot_pin.result import CalibrationResult, ErrorReport
    from kalibrot_pin.robots import available_robots, load_robot_chain, load_robot_description
    from kalibrot_pin.simulate import (
        PaperCase,
        paper_3r,
        paper_configurations,
        paper_kuka,
        paper_stanford,
        perturb_model,
        random_configurations,
        simulate_measurements,
    )
    from kalibrot_pin.solvers import available_solvers
    from kalibrot_pin.urdf import URDFChain, dh_from_urdf
    from kalibrot_pin.urdf_export import calibrated_urdf_text, urdf_from_dh, write_calibrated_urdf
    from kalibrot_pin.viewer import (
        show_calibration,
        start_viewer,
        urdf_scene_robots,
        write_static_html,
    )
    from kalibrot_pin.weighting import VarianceComponents, variance_components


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
    "BASE_TOOL_NAMES",
    "BaseParameters",
    "CONVENTIONS",
    "CalibrationProblem",
    "CalibrationResult",
    "ConventionError",
    "DHModel",
    "DHModelSpec",
    "DataDiagnosis",
    "DataWarning",
    "DatasetError",
    "DatasetInfo",
    "ErrorReport",
    "FKResult",
    "FrameNotFound",
    "KalibrotError",
    "KalibrotWarning",
    "MeasurementSet",
    "ModelError",
    "ObservabilityIndices",
    "OutputError",
    "PaperCase",
    "ProblemError",
    "RankDeficientWarning",
    "SolverNotFound",
    "URDFChain",
    "URDFError",
    "VarianceComponents",
    "__version__",
    "available_robots",
    "available_solvers",
    "base_parameters",
    "calibrate",
    "calibrated_urdf_text",
    "check_data",
    "dh_from_urdf",
    "diagnose",
    "find_datasets",
    "forward_kinematics",
    "generate_paper_datasets",
    "identification_matrix",
    "load_dataset",
    "load_robot_chain",
    "load_robot_description",
    "observability_indices",
    "paper_3r",
    "paper_configurations",
    "paper_kuka",
    "paper_stanford",
    "parse_measurements",
    "perturb_model",
    "plot_convergence",
    "plot_identification_matrix",
    "plot_observability",
    "plot_parameter_errors",
    "plot_parameters",
    "plot_residuals",
    "plot_robot",
    "pose_jacobian",
    "random_configurations",
    "read_dataset",
    "read_dh_model",
    "read_kalibrot_pair",
    "read_measurements",
    "save_figure",
    "show_calibration",
    "simulate_measurements",
    "start_viewer",
    "to_pinocchio_model",
    "to_pinocchio_parameter_model",
    "urdf_from_dh",
    "urdf_scene_robots",
    "variance_components",
    "write_calibrated_urdf",
    "write_dh_model",
    "write_measurements",
    "write_report",
    "write_static_html",
]

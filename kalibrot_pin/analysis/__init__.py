"""What the data can and cannot tell: identifiability, noise levels and data checks.

* identifiability (:mod:`.identifiability`): rank, base parameters, the identification
  matrix K, observability indices O1-O4 and standard deviations, all from the small normal
  matrix;
* noise levels (:mod:`.weighting`): variance components of the residual groups;
* data checks before a fit (:mod:`.diagnostics`): unit and convention slips, data that
  cannot identify some parameters, markers of the rigid tool whose distances change
  (swapped labels);
* campaign planning (:mod:`.planning`): which configurations to measure (feasible
  candidates, D- or E-optimal selection, a short tour) and the accuracy they will give.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from kalibrot_pin.analysis._findings import (
    COLLINEAR_RATIO,
    EXTENT_RATIO,
    IMPROVEMENT_RATIO,
    LENGTH_SLIPS,
    MAX_SAMPLES,
    MIN_SAMPLES,
    SLIP_TOLERANCE,
    SPAN_RATIO_WARNING,
    STATIC_RANGE,
    SUSPICIOUS_ANGLE,
    SUSPICIOUS_FRACTION,
    SUSPICIOUS_RESIDUAL,
    DataDiagnosis,
    Finding,
    length_slip,
)
from kalibrot_pin.analysis._residuals import (
    orientation_residual,
    position_residual,
    position_scale,
    reach_bound,
)
from kalibrot_pin.analysis._rigid import RIGID_SIGMAS, RIGID_TOLERANCE, rigid_marker_findings
from kalibrot_pin.analysis.diagnostics import check_data, diagnose
from kalibrot_pin.analysis.identifiability import (
    DEFAULT_RANK_TOL,
    BaseParameters,
    ObservabilityIndices,
    base_parameters,
    identification_matrix,
    observability_indices,
    parameter_std,
    singular_values,
)
from kalibrot_pin.analysis.weighting import (
    KNOWN_NOISE_FLOOR,
    MAX_ROUNDS,
    MIN_REDUNDANCY,
    WEIGHT_RTOL,
    VarianceComponents,
    variance_components,
)

# campaign planning: imported on first attribute access (PEP 562), not by a calibration
_LAZY = {
    "CandidatePool": "kalibrot_pin.analysis._candidates",
    "SelfCollision": "kalibrot_pin.analysis._candidates",
    "WorkingVolume": "kalibrot_pin.analysis._candidates",
    "planning_limits": "kalibrot_pin.analysis._candidates",
    "CRITERIA": "kalibrot_pin.analysis._design",
    "Design": "kalibrot_pin.analysis._design",
    "greedy_design": "kalibrot_pin.analysis._design",
    "path_length": "kalibrot_pin.analysis._design",
    "visiting_order": "kalibrot_pin.analysis._design",
    "DEFAULT_MARKER": "kalibrot_pin.analysis.planning",
    "MEASURES": "kalibrot_pin.analysis.planning",
    "CampaignPlan": "kalibrot_pin.analysis.planning",
    "plan_campaign": "kalibrot_pin.analysis.planning",
}

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from kalibrot_pin.analysis._candidates import (
        CandidatePool,
        SelfCollision,
        WorkingVolume,
        planning_limits,
    )
    from kalibrot_pin.analysis._design import (
        CRITERIA,
        Design,
        greedy_design,
        path_length,
        visiting_order,
    )
    from kalibrot_pin.analysis.planning import DEFAULT_MARKER, MEASURES, CampaignPlan, plan_campaign


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'kalibrot_pin.analysis' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "COLLINEAR_RATIO",
    "CRITERIA",
    "DEFAULT_MARKER",
    "MEASURES",
    "CampaignPlan",
    "CandidatePool",
    "Design",
    "SelfCollision",
    "WorkingVolume",
    "greedy_design",
    "path_length",
    "plan_campaign",
    "planning_limits",
    "visiting_order",
    "DEFAULT_RANK_TOL",
    "EXTENT_RATIO",
    "IMPROVEMENT_RATIO",
    "KNOWN_NOISE_FLOOR",
    "LENGTH_SLIPS",
    "MAX_ROUNDS",
    "MAX_SAMPLES",
    "MIN_REDUNDANCY",
    "MIN_SAMPLES",
    "RIGID_SIGMAS",
    "RIGID_TOLERANCE",
    "SLIP_TOLERANCE",
    "SPAN_RATIO_WARNING",
    "STATIC_RANGE",
    "SUSPICIOUS_ANGLE",
    "SUSPICIOUS_FRACTION",
    "SUSPICIOUS_RESIDUAL",
    "WEIGHT_RTOL",
    "BaseParameters",
    "DataDiagnosis",
    "Finding",
    "ObservabilityIndices",
    "VarianceComponents",
    "base_parameters",
    "check_data",
    "diagnose",
    "identification_matrix",
    "length_slip",
    "observability_indices",
    "orientation_residual",
    "parameter_std",
    "position_residual",
    "position_scale",
    "reach_bound",
    "rigid_marker_findings",
    "singular_values",
    "variance_components",
]

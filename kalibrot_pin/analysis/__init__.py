"""What the data can and cannot tell: identifiability, noise levels and data checks.

* identifiability (:mod:`.identifiability`): rank, base parameters, the identification
  matrix K, observability indices O1-O4 and standard deviations, all from the small normal
  matrix;
* noise levels (:mod:`.weighting`): variance components of the residual groups;
* data checks before a fit (:mod:`.diagnostics`): unit and convention slips, data that
  cannot identify some parameters, markers of the rigid tool whose distances change
  (swapped labels).
"""

from __future__ import annotations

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

__all__ = [
    "COLLINEAR_RATIO",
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

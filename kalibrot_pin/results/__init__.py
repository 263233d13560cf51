"""The outcome of a calibration: the immutable :class:`CalibrationResult` and its parts.

Field names follow SciPy's ``OptimizeResult`` where they apply; the result adds the
calibrated model, the parameter table, the history, errors on the training and test sets,
outliers, identifiability and timings, and :meth:`CalibrationResult.to_dict` gives the
``kalibrot-pin/result@1`` JSON; :func:`result_record`, :func:`write_result` and
:func:`read_result` are the one writer and reader of RESULT.json files. :func:`fit_nominal`
is the "before" of a calibration (the nominal robot with its set-up fitted on the same
training data, RESULT.json ``nominal``), and :func:`compare_models` judges the nominal and
the calibrated model on new data; :func:`compensate` turns desired configurations or tool
poses into the commands that reach them on the calibrated arm.
"""

from __future__ import annotations

from kalibrot_pin.results.comparison import (
    ModelComparison,
    ModelErrors,
    compare_models,
    noise_levels,
)
from kalibrot_pin.results.compensation import (
    MAX_CORRECTION,
    STATUSES,
    Compensation,
    compensate,
)
from kalibrot_pin.results.errors import (
    ErrorReport,
    Outlier,
    compute_errors,
    evaluation_setup,
    find_outliers,
    model_metrics,
)
from kalibrot_pin.results.nominal import NominalFit, fit_nominal
from kalibrot_pin.results.records import IntermediateResult, IterationRecord, ParameterRow, Timings
from kalibrot_pin.results.result import RESULT_FORMAT, TERMINATION_MESSAGES, CalibrationResult
from kalibrot_pin.results.result_file import (
    SavedResult,
    read_result,
    result_record,
    write_result,
)

__all__ = [
    "MAX_CORRECTION",
    "RESULT_FORMAT",
    "STATUSES",
    "TERMINATION_MESSAGES",
    "CalibrationResult",
    "Compensation",
    "ErrorReport",
    "IntermediateResult",
    "IterationRecord",
    "ModelComparison",
    "ModelErrors",
    "NominalFit",
    "Outlier",
    "ParameterRow",
    "SavedResult",
    "Timings",
    "compare_models",
    "compensate",
    "compute_errors",
    "evaluation_setup",
    "find_outliers",
    "fit_nominal",
    "model_metrics",
    "noise_levels",
    "read_result",
    "result_record",
    "write_result",
]

"""The outcome of a calibration: the immutable :class:`CalibrationResult` and its parts.

Field names follow SciPy's ``OptimizeResult`` where they apply; the result adds the
calibrated model, the parameter table, the history, errors on the training and test sets,
outliers, identifiability and timings, and :meth:`CalibrationResult.to_dict` gives the
``kalibrot-pin/result@1`` JSON; :func:`result_record`, :func:`write_result` and
:func:`read_result` are the one writer and reader of RESULT.json files; :func:`compensate` turns
desired configurations or tool poses into the commands that reach them on the calibrated arm.
"""

from __future__ import annotations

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
    "Outlier",
    "ParameterRow",
    "SavedResult",
    "Timings",
    "compensate",
    "compute_errors",
    "evaluation_setup",
    "find_outliers",
    "model_metrics",
    "read_result",
    "result_record",
    "write_result",
]

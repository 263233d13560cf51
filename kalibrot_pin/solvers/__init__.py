"""Solvers: Kalibrot's ``pinv`` (damped least squares, eq. 16) and ``qp`` (box-constrained, eq. 17).

Both run the Levenberg-Marquardt engine of :mod:`._lm` on the small normal equations and
differ only in the step of one iteration. :func:`calibrate` is the one call from a model and
measurements to a result; :func:`solve` runs a registered solver on a ready problem. A new
solver is one module with a ``solve(problem, data, *, test, options)`` function plus an entry
in :data:`SOLVERS`; :class:`SolverOptions` is what every solver takes, :class:`CheckOptions`
what :func:`calibrate` checks around it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from kalibrot_pin.solvers._lm import PROGRESS_LOGGER
from kalibrot_pin.solvers.calibration import (
    DIVERGENCE_FLOOR,
    LENGTH_CHANGE_FRACTION,
    MAX_RESIDUAL,
    MAX_RESIDUAL_FRACTION,
    MAX_ROTATION_RESIDUAL,
    SCALE_CHANGE_LIMIT,
    calibrate,
    divergence_guard,
    plausibility_guard,
)
from kalibrot_pin.solvers.options import CheckOptions, SolverOptions
from kalibrot_pin.solvers.registry import SOLVERS, available_solvers, get_solver, solve

# k-fold cross-validation: imported on first attribute access (PEP 562), not by a calibration
_LAZY = {
    "CrossValidation": "kalibrot_pin.solvers.kfold",
    "cross_validate": "kalibrot_pin.solvers.kfold",
    "overfit_warning": "kalibrot_pin.solvers.kfold",
    "Candidate": "kalibrot_pin.solvers.selection",
    "CandidateScore": "kalibrot_pin.solvers.selection",
    "ModelSelection": "kalibrot_pin.solvers.selection",
    "SELECT_FOLDS": "kalibrot_pin.solvers.selection",
    "SELECT_MAX_SAMPLES": "kalibrot_pin.solvers.selection",
    "SELECT_MIN_SAMPLES": "kalibrot_pin.solvers.selection",
    "model_candidates": "kalibrot_pin.solvers.selection",
    "select_model": "kalibrot_pin.solvers.selection",
}

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from kalibrot_pin.solvers.kfold import CrossValidation, cross_validate, overfit_warning
    from kalibrot_pin.solvers.selection import (
        SELECT_FOLDS,
        SELECT_MAX_SAMPLES,
        SELECT_MIN_SAMPLES,
        Candidate,
        CandidateScore,
        ModelSelection,
        model_candidates,
        select_model,
    )


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'kalibrot_pin.solvers' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "DIVERGENCE_FLOOR",
    "LENGTH_CHANGE_FRACTION",
    "MAX_RESIDUAL",
    "MAX_RESIDUAL_FRACTION",
    "MAX_ROTATION_RESIDUAL",
    "PROGRESS_LOGGER",
    "SCALE_CHANGE_LIMIT",
    "SELECT_FOLDS",
    "SELECT_MAX_SAMPLES",
    "SELECT_MIN_SAMPLES",
    "SOLVERS",
    "Candidate",
    "CandidateScore",
    "CheckOptions",
    "CrossValidation",
    "ModelSelection",
    "SolverOptions",
    "available_solvers",
    "calibrate",
    "cross_validate",
    "divergence_guard",
    "get_solver",
    "model_candidates",
    "overfit_warning",
    "plausibility_guard",
    "select_model",
    "solve",
]

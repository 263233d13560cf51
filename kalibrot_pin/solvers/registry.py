"""The solver registry: a calibration solver by name.

``"pinv"``: damped least squares with Levenberg-Marquardt adaptation (the paper's eq. 16);
``"qp"``: the same step as a box-constrained QP through proxsuite (eq. 17). A new solver is
one module with a ``solve(problem, data, *, test=None, options=None) -> CalibrationResult``
function (``options``: :class:`~kalibrot_pin.solvers.SolverOptions`) plus an entry in
:data:`SOLVERS`.
"""

from __future__ import annotations

import importlib
from typing import Any

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import SolverNotFound
from kalibrot_pin.problem import CalibrationProblem
from kalibrot_pin.results import CalibrationResult
from kalibrot_pin.solvers.options import SolverOptions

SOLVERS: dict[str, str] = {
    "pinv": "kalibrot_pin.solvers.pinv",
    "qp": "kalibrot_pin.solvers.qp",
}


def available_solvers() -> tuple[str, ...]:
    """Names of the registered solvers."""
    return tuple(SOLVERS)


def get_solver(name: str) -> Any:
    """The ``solve`` function of solver ``name``; raises :class:`SolverNotFound` otherwise."""
    if not isinstance(name, str) or name not in SOLVERS:
        raise SolverNotFound(
            f"unknown solver {name!r}; available solvers: {', '.join(available_solvers())}"
        )
    return importlib.import_module(SOLVERS[name]).solve


def solve(
    problem: CalibrationProblem,
    data: MeasurementSet,
    solver: str = "pinv",
    *,
    test: MeasurementSet | None = None,
    options: SolverOptions | None = None,
) -> CalibrationResult:
    """Run solver ``solver`` on ``problem`` with the measurements ``data``.

    Args:
        problem: The calibration problem.
        data: Training measurements.
        solver: ``"pinv"`` or ``"qp"``.
        test: Optional held-out measurements.
        options: The run's :class:`~kalibrot_pin.solvers.SolverOptions`.

    Returns:
        A :class:`CalibrationResult`.
    """
    return get_solver(solver)(problem, data, test=test, options=options)  # type: ignore[no-any-return]


__all__ = ["SOLVERS", "available_solvers", "get_solver", "solve"]

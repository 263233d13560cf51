"""The ``pinv`` solver: damped least squares with Levenberg-Marquardt adaptation (eq. 16).

The Levenberg-Marquardt engine shared with the ``qp`` solver is
:func:`kalibrot_pin.solvers._lm.run_levenberg_marquardt`; a solver only supplies the step
of one iteration (here :func:`pinv_step`).

Each iteration works on the small normal equations of the estimated parameters,
``H = J^T W J`` and ``g = J^T W r`` (accumulated in chunks of configurations), scaled by
their diagonal (Jacobi / Marquardt scaling: ``Hs = D H D``, ``D = diag(H)^-1/2``). The step
solves ``(Hs + lambda I) ds = gs``, ``dx = D ds``. A trial point costs one forward pass
(no Jacobian); only an accepted step triggers a new Jacobian. ``lambda`` follows Nielsen's
rule: accepted steps decrease it by ``max(1/3, 1 - (2 rho - 1)^3)`` (``rho`` = actual over
predicted decrease), rejected ones multiply it by ``nu`` (2, 4, 8, ...).
"""

from __future__ import annotations

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.problem import CalibrationProblem
from kalibrot_pin.results import CalibrationResult
from kalibrot_pin.solvers._lm import run_levenberg_marquardt
from kalibrot_pin.solvers._step import pinv_step
from kalibrot_pin.solvers.options import SolverOptions


def solve(
    problem: CalibrationProblem,
    data: MeasurementSet,
    *,
    test: MeasurementSet | None = None,
    options: SolverOptions | None = None,
) -> CalibrationResult:
    """Calibrate with the ``pinv`` solver (damped least squares, LM, bounds not enforced).

    Args:
        problem: The calibration problem.
        data: Training measurements.
        test: Optional held-out measurements (their errors are in the result).
        options: The run's :class:`~kalibrot_pin.solvers.SolverOptions`.

    Returns:
        A :class:`CalibrationResult`.
    """
    return run_levenberg_marquardt(
        problem, data, step=pinv_step, solver_name="pinv", bounded=False, test=test,
        options=options,
    )  # fmt: skip


__all__ = ["solve"]

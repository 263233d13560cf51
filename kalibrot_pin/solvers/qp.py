"""The ``qp`` solver: the damped step as a box-constrained QP (the paper's equation 17).

Each iteration solves::

    min_ds  0.5 ds^T (Hs + lambda I) ds - gs^T ds   s.t.  lb <= ds <= ub,

on the Jacobi-scaled normal equations, with the bounds re-centred at the current point
(``lb = (x_min - x) / D``, ``ub = (x_max - x) / D``), so the parameters never leave
``[x_min, x_max]``. The QP is solved by proxsuite's dense ProxQP (imported here only); its
solution is clipped to the box since ProxQP may exceed it by ``eps_abs``. The
Levenberg-Marquardt loop is the one of :mod:`kalibrot_pin.solvers._lm`.

Parameters whose lower and upper bounds are equal are frozen. Angle parameters whose bounds
span a whole turn (e.g. ``[-pi, pi]``) are treated as unbounded and wrapped back into
their interval at the end, so that a value near ``+-pi`` is not blocked by the wrap point.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import SolverNotFound
from kalibrot_pin.problem import CalibrationProblem
from kalibrot_pin.results import CalibrationResult
from kalibrot_pin.solvers._lm import run_levenberg_marquardt
from kalibrot_pin.solvers._step import pinv_step
from kalibrot_pin.solvers.options import SolverOptions

FloatArray = NDArray[np.float64]
logger = logging.getLogger(__name__)


def qp_step(
    Hs: FloatArray, gs: FloatArray, damping: float, lb: FloatArray, ub: FloatArray
) -> FloatArray:
    """Box-constrained damped step solved by ``proxsuite.proxqp.dense`` (clipped to the box)."""
    try:
        from proxsuite import proxqp
    except ImportError as err:  # pragma: no cover - proxsuite is a core dependency
        raise SolverNotFound(
            "the 'qp' solver needs proxsuite: pip install kalibrot-pin (or pip install proxsuite)"
        ) from err
    n = Hs.shape[0]
    free_step = pinv_step(Hs, gs, damping, lb, ub)
    if np.all(np.isfinite(free_step)) and np.all(free_step >= lb) and np.all(free_step <= ub):
        return free_step  # no bound active: the QP's solution is the unconstrained step
    P = np.ascontiguousarray(Hs + damping * np.eye(n))
    x = _proxqp_solution(proxqp, P, gs, lb, ub)
    if x is None:
        x = pinv_step(Hs, gs, damping, lb, ub)
        if not np.all(np.isfinite(x)):
            x = np.zeros(n)
    return _polished(np.clip(x, lb, ub), P, gs, lb, ub)


def _proxqp_solution(
    proxqp: Any, P: FloatArray, gs: FloatArray, lb: FloatArray, ub: FloatArray
) -> FloatArray | None:
    """ProxQP's solution of ``min 0.5 x^T P x - gs^T x, lb <= x <= ub`` (None if it failed)."""
    qp = proxqp.dense.QP(P.shape[0], 0, 0, True)
    qp.settings.eps_abs = 1e-12
    qp.settings.eps_rel = 0.0
    qp.settings.max_iter = 10_000
    qp.init(P, -gs, None, None, None, None, None, lb, ub)
    qp.solve()
    x = np.array(qp.results.x, dtype=float)
    if qp.results.info.status != proxqp.QPSolverOutput.PROXQP_SOLVED or not np.all(np.isfinite(x)):
        logger.debug(
            "ProxQP status %s; using the clipped unconstrained step", qp.results.info.status
        )
        return None
    return x


def _polished(
    x: FloatArray, P: FloatArray, gs: FloatArray, lb: FloatArray, ub: FloatArray
) -> FloatArray:
    """``x`` polished on its active set.

    ProxQP is accurate to ``eps_abs`` only: the variables at their bounds are fixed and the
    equality-constrained rest is solved exactly (kept if it stays within the box).
    """
    tol = 1e-9 * (1.0 + np.abs(x))
    fixed = (x - lb <= tol) | (ub - x <= tol)
    if not np.any(~fixed):
        return x
    f = ~fixed
    rhs = gs[f] - P[np.ix_(f, fixed)] @ x[fixed]
    try:
        xf = np.linalg.solve(P[np.ix_(f, f)], rhs)
    except np.linalg.LinAlgError:  # pragma: no cover - P is positive definite
        return x
    if np.all(xf >= lb[f]) and np.all(xf <= ub[f]):
        x = x.copy()
        x[f] = xf
    return x


def solve(
    problem: CalibrationProblem,
    data: MeasurementSet,
    *,
    test: MeasurementSet | None = None,
    options: SolverOptions | None = None,
) -> CalibrationResult:
    """Calibrate with the ``qp`` solver (LM steps as box-constrained QPs, eq. 17).

    Args:
        problem: The calibration problem (its ``lower`` / ``upper`` bounds are enforced).
        data: Training measurements.
        test: Optional held-out measurements (their errors are in the result).
        options: The run's :class:`~kalibrot_pin.solvers.SolverOptions`.

    Returns:
        A :class:`CalibrationResult` whose DH parameters and marker positions lie within
        the bounds.
    """
    return run_levenberg_marquardt(
        problem, data, step=qp_step, solver_name="qp", bounded=True, test=test, options=options
    )


__all__ = ["qp_step", "solve"]

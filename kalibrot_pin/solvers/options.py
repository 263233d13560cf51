"""The options of a solver run and of the checks around it (immutable, validated).

:class:`SolverOptions` is the one declaration of what every solver takes (the stopping
tests, the damping, the verbosity, the callback, the outlier threshold); :class:`CheckOptions`
says what :func:`kalibrot_pin.solvers.calibrate` checks before and after the solver.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from kalibrot_pin.exceptions import ProblemError


@dataclass(frozen=True)
class SolverOptions:
    """The options of one Levenberg-Marquardt run (``pinv`` and ``qp``).

    Attributes:
        max_iter: Maximum number of iterations (accepted or rejected steps).
        damping: Initial Levenberg-Marquardt lambda (relative to the unit diagonal of the
            scaled normal matrix).
        ftol: Stop when an accepted step decreases the cost by less than ``ftol · cost``,
            or when the undamped (Gauss-Newton) model predicts less than that.
        xtol: Stop when ``||dx|| <= xtol (xtol + ||x||)`` over the estimated parameters.
        gtol: Stop when ``max_j |J_j^T W r| / (||J_j|| ||r||) <= gtol``.
        cost_tol: Stop when the cost is at most ``cost_tol``.
        verbose: 0 silent, 1 final report, 2 per-iteration table (logged at INFO on
            :data:`~kalibrot_pin.solvers.PROGRESS_LOGGER`; the library never prints).
        callback: Called with an :class:`~kalibrot_pin.results.IntermediateResult` after
            every iteration; raising ``StopIteration`` stops cleanly.
        outlier_threshold: Distance [m] above which a configuration is reported as an
            outlier (default: 3 robust sigmas).
    """

    max_iter: int = 100
    damping: float = 1e-3
    ftol: float = 1e-8
    xtol: float = 1e-10
    gtol: float = 1e-10
    cost_tol: float = 0.0
    verbose: int = 0
    callback: Callable[[Any], Any] | None = None
    outlier_threshold: float | None = None

    def __post_init__(self) -> None:
        for problem_of in _OPTION_CHECKS:
            error = problem_of(self)
            if error is not None:
                raise ProblemError(error)


@dataclass(frozen=True)
class CheckOptions:
    """What :func:`~kalibrot_pin.solvers.calibrate` checks around the solver.

    Attributes:
        check_data: Check the data against the nominal model before the solver
            (:func:`kalibrot_pin.analysis.check_data`: unit slips, quaternion order,
            swapped joints raise; suspicious values warn).
        max_residual: Training (and held-out) position RMS [m] above which the fit is not
            a calibration (status -7); None: the default (20 mm, or 10 % of the reach if
            smaller); ``math.inf``: no limit.
        max_rotation_residual: The same for the orientation RMS [rad] (default 5 deg).
    """

    check_data: bool = True
    max_residual: float | None = None
    max_rotation_residual: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.check_data, bool):
            raise ProblemError(f"`check_data` must be true or false, got {self.check_data!r}")
        for name in ("max_residual", "max_rotation_residual"):
            v = getattr(self, name)
            if v is not None and not (_real(v) and v > 0):
                raise ProblemError(f"`{name}` must be a number > 0 (math.inf: no limit), got {v!r}")


def _max_iter_error(opts: SolverOptions) -> str | None:
    it = opts.max_iter
    if isinstance(it, bool) or not (isinstance(it, (int, np.integer)) and it >= 0):
        return f"`max_iter` must be a non-negative integer, got {it!r}"
    return None


def _finite_positive(value: Any) -> bool:
    return math.isfinite(value) and value > 0


def _finite_non_negative(value: Any) -> bool:
    return math.isfinite(value) and value >= 0


_NUMBER_RULES: tuple[tuple[str, str, Callable[[Any], bool]], ...] = (
    ("damping", "a positive number", _finite_positive),
    ("ftol", "a non-negative number", _finite_non_negative),
    ("xtol", "a non-negative number", _finite_non_negative),
    ("gtol", "a non-negative number", _finite_non_negative),
    ("cost_tol", "a non-negative number", _finite_non_negative),
)
"""The real-valued options of :class:`SolverOptions`: (name, what it must be, the test
after :func:`_real`), checked in this order."""


def _number_error(opts: SolverOptions) -> str | None:
    for name, what, valid in _NUMBER_RULES:
        v = getattr(opts, name)
        if not (_real(v) and valid(v)):
            return f"`{name}` must be {what}, got {v!r}"
    return None


def _verbose_error(opts: SolverOptions) -> str | None:
    if opts.verbose not in (0, 1, 2) or isinstance(opts.verbose, bool):
        return f"`verbose` must be 0, 1 or 2, got {opts.verbose!r}"
    return None


def _callback_error(opts: SolverOptions) -> str | None:
    if opts.callback is not None and not callable(opts.callback):
        return f"`callback` must be callable, got {opts.callback!r}"
    return None


def _threshold_error(opts: SolverOptions) -> str | None:
    t = opts.outlier_threshold
    if t is not None and not (_real(t) and t > 0):
        return f"`outlier_threshold` must be a number > 0 [m], got {t!r}"
    return None


_OPTION_CHECKS: tuple[Callable[[SolverOptions], str | None], ...] = (
    _max_iter_error,
    _number_error,
    _verbose_error,
    _callback_error,
    _threshold_error,
)
"""The checks of :class:`SolverOptions`, in the order they are made: each returns the
error message of the first bad option it sees, or None."""


def _real(value: Any) -> bool:
    """A real number (not a bool), finite or not but not NaN."""
    return (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, bool)
        and not math.isnan(float(value))
    )


__all__ = ["CheckOptions", "SolverOptions"]

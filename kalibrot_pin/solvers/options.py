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
        it = self.max_iter
        if isinstance(it, bool) or not (isinstance(it, (int, np.integer)) and it >= 0):
            raise ProblemError(f"`max_iter` must be a non-negative integer, got {it!r}")
        if not (_real(self.damping) and math.isfinite(self.damping) and self.damping > 0):
            raise ProblemError(f"`damping` must be a positive number, got {self.damping!r}")
        for name in ("ftol", "xtol", "gtol", "cost_tol"):
            v = getattr(self, name)
            if not (_real(v) and math.isfinite(v) and v >= 0):
                raise ProblemError(f"`{name}` must be a non-negative number, got {v!r}")
        if self.verbose not in (0, 1, 2) or isinstance(self.verbose, bool):
            raise ProblemError(f"`verbose` must be 0, 1 or 2, got {self.verbose!r}")
        if self.callback is not None and not callable(self.callback):
            raise ProblemError(f"`callback` must be callable, got {self.callback!r}")
        t = self.outlier_threshold
        if t is not None and not (_real(t) and t > 0):
            raise ProblemError(f"`outlier_threshold` must be a number > 0 [m], got {t!r}")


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


def _real(value: Any) -> bool:
    """A real number (not a bool), finite or not but not NaN."""
    return (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, bool)
        and not math.isnan(float(value))
    )


__all__ = ["CheckOptions", "SolverOptions"]

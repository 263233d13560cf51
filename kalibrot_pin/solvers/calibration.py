"""One call from a model (or a problem) and measurements to a :class:`CalibrationResult`."""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.model import DHModel
from kalibrot_pin.problem import DEFAULT_CHUNK, CalibrationProblem, DHBlock
from kalibrot_pin.results import TERMINATION_MESSAGES, CalibrationResult, IntermediateResult
from kalibrot_pin.solvers.registry import get_solver

logger = logging.getLogger(__name__)


def calibrate(
    model: DHModel | CalibrationProblem,
    data: MeasurementSet,
    *,
    solver: str = "pinv",
    estimate: Sequence[str] | ArrayLike | None = None,
    bounds: tuple[ArrayLike, ArrayLike] | Mapping[str, tuple[float, float]] | None = None,
    weights: Mapping[str, float] | ArrayLike | None = None,
    auto_weights: bool = False,
    orientation: str = "log",
    measurement_frame: str | ArrayLike = "estimate",
    markers: str | ArrayLike | None = "estimate",
    distances: Mapping[tuple[str, str], float] | Sequence[tuple[str, str, float]] | None = None,
    planes: Sequence[str] | Mapping[str, ArrayLike | None] | None = None,
    loss: str = "linear",
    loss_scale: float | None = None,
    test: MeasurementSet | float | None = None,
    max_iter: int = 100,
    damping: float = 1e-3,
    ftol: float = 1e-8,
    xtol: float = 1e-10,
    gtol: float = 1e-10,
    cost_tol: float = 0.0,
    verbose: int = 0,
    callback: Callable[[IntermediateResult], Any] | None = None,
    identifiable_only: bool = True,
    rank_tol: float = 1e-7,
    outlier_threshold: float | None = None,
    chunk_size: int = DEFAULT_CHUNK,
    rng: np.random.Generator | int | None = None,
    check_data: bool = True,
) -> CalibrationResult:
    r"""Calibrate a robot model on measured points (and orientations).

    Minimises, over the estimated parameters ``x`` (DH parameters, measurement frame,
    markers; the paper's equation 5 with weights and a robust loss)::

        cost(x) = 0.5 sum_m rho( sum_rows w_row (y_m,row - f_row(q_m, x))^2 )

    by Levenberg-Marquardt on the normal equations (``"pinv"``, eq. 16) or by box-constrained
    QP steps (``"qp"``, eq. 17). By default only an identifiable subset of the requested
    parameters is estimated (pivoted QR on the column-scaled Jacobian at the start); the
    others are held at their initial values and named in a :class:`RankDeficientWarning`.
    That subset is kept during the iterations: it only shrinks if it becomes rank deficient
    and only grows if the larger subset is identified robustly (every standard deviation
    below 1 % of the parameter's range), so that the solver never drifts along a direction
    that a small move off an exact geometry made barely identifiable.

    Args:
        model: Nominal :class:`DHModel` (initial guess), or a ready
            :class:`CalibrationProblem` (then the problem options below are ignored).
        data: Training measurements.
        solver: ``"pinv"`` or ``"qp"``.
        estimate: Parameter names (or a mask over the problem's parameter names) to
            estimate. Default: every DH parameter, plus the measurement frame and markers
            when they are ``"estimate"``.
        bounds: ``(lower, upper)`` over the DH parameters (4 n) or over all parameters, or a
            mapping name -> (lo, hi). DH parameters not given (all of them by default, those
            left out of a mapping) get the default bounds nominal +- 0.1 m / +- 0.3 rad.
            Enforced by ``"qp"`` only; when the QP ends with an estimated parameter on a
            default bound, the result lists it in ``at_default_bounds`` and says so in its
            message (give that parameter's bounds explicitly if the limit is unintended).
        weights: Per-component weights, e.g. ``{"x": 1, "y": 1, "rz": 1}`` for a planar
            robot (components x, y, z, then rx, ry, rz or qx, qy, qz, qw). A component
            with weight 0 is not used.
        auto_weights: Weight the orientation rows against the positions by their noise
            levels, estimated from the residuals (variance components,
            :mod:`kalibrot_pin.analysis.weighting`): calibrate, estimate, re-weight, until the
            weights settle (usually 2-3 calibrations). ``weights`` give the start and
            which components are used. The result's ``variance_components`` holds the
            noise levels. Needs ``loss="linear"``; no effect with position-only data.
            ``verbose`` and ``callback`` see the iterations of every round.
        orientation: ``"log"`` (rotation-vector error, default), ``"quaternion"`` (Kalibrot's
            4 quaternion rows, sign aligned to the measurement) or ``"none"``. With
            position-only data ``"log"`` falls back to ``"none"``.
        measurement_frame: ``"estimate"`` (registered, then estimated), ``"identity"`` or a
            fixed (4, 4) ``T_sensor_world``.
        markers: ``"estimate"``, None (at the tool origin, fixed) or fixed positions (K, 3)
            / poses (K, 4, 4) in the tool frame.
        distances: Known distances [m] between fixed points (labels of the data's
            ``point`` column) or markers, ``{("A", "B"): 0.05}``; default: those of the
            data (:attr:`MeasurementSet.distances`).
        planes: Plane-contact groups: labels, or a mapping label -> a known plane
            ``(n_x, n_y, n_z, d)`` in the world frame (``n · p = d`` [m]) or None; default:
            the labels of the data's ``plane`` column, all unknown.
        loss: ``"linear"``, ``"huber"`` or ``"soft_l1"`` (IRLS).
        loss_scale: Robust scale [m] (default automatic).
        test: Test measurements, or a fraction in (0, 1) for a seeded split of ``data``.
        max_iter: Maximum iterations.
        damping: Initial LM lambda (relative to the unit diagonal of the scaled system).
        ftol: Relative cost decrease tolerance.
        xtol: Step tolerance.
        gtol: Gradient tolerance.
        cost_tol: Absolute cost threshold.
        verbose: 0, 1 (final report) or 2 (per-iteration table).
        callback: Called with an :class:`IntermediateResult` after every iteration;
            ``StopIteration`` stops cleanly.
        identifiable_only: Restrict estimation to an identifiable subset.
        rank_tol: Relative singular-value threshold for the rank.
        outlier_threshold: Outlier distance [m] (default 3 robust sigmas).
        chunk_size: Configurations per chunk of the normal equations.
        rng: Seed or generator for the test split.
        check_data: Check the data against the nominal model before the solver
            (:func:`kalibrot_pin.analysis.diagnostics.check_data`): unit slips (millimetres read as
            metres, degrees as radians), quaternions in (w, x, y, z) order, swapped joint
            columns raise :class:`DatasetError`; suspicious values issue a
            :class:`DataWarning`; data that cannot identify some parameters (a joint that
            never moves, identical configurations, collinear points) a
            :class:`RankDeficientWarning`. Costs a few forward passes on at most 400
            configurations.

    Raises:
        DatasetError: Malformed data, or (with ``check_data``) a detected unit or
            convention slip; the message names the likely cause and the option to pass.
        ProblemError: Inconsistent options.

    Returns:
        A :class:`CalibrationResult`; non-convergence is reported by ``success`` /
        ``status`` / ``message``, not raised.

    Example:
        >>> import numpy as np
        >>> from kalibrot_pin import DHModel, forward_kinematics
        >>> from kalibrot_pin.data.measurements import MeasurementSet
        >>> true = DHModel([[0, 0.01, 1.0, 0], [0, -0.02, 0.52, 0]], "rr")
        >>> q = np.random.default_rng(0).uniform(-2, 2, (50, 2))
        >>> data = MeasurementSet(q, true.joint_names, forward_kinematics(true, q).positions)
        >>> nominal = DHModel([[0, 0, 1.0, 0], [0, 0, 0.5, 0]], "rr")
        >>> res = calibrate(nominal, data, estimate=["theta1", "a1", "theta2", "a2"],
        ...                 measurement_frame="identity", markers=None, weights=[1, 1, 0])
        >>> res.success, round(float(res.model.params[1, 2]), 6)
        (True, 0.52)
    """
    if not isinstance(data, MeasurementSet):
        raise DatasetError(f"`data` must be a MeasurementSet, got {type(data).__name__}")
    if data.n_samples == 0:
        where = f"{data.source}: " if data.source else ""
        raise DatasetError(f"{where}the measurements hold no configuration; expected at least 1")
    test_set: MeasurementSet | None
    if test is None or isinstance(test, MeasurementSet):
        test_set = test
    elif isinstance(test, (float, int)) and not isinstance(test, bool):
        data, test_set = data.split(float(test), rng=rng)
    else:
        raise ProblemError(
            f"`test` must be a MeasurementSet or a fraction in (0, 1), got {type(test).__name__}"
        )
    run = get_solver(solver)  # validates the name before any work
    if auto_weights and loss != "linear":
        raise ProblemError(f"`auto_weights=True` needs loss='linear', got loss={loss!r}")
    if isinstance(model, CalibrationProblem):
        problem = model
    elif isinstance(model, DHModel):
        extra: dict[str, Any] = {}
        if distances is not None:
            extra["distances"] = distances
        if planes is not None:
            extra["planes"] = planes
        problem = CalibrationProblem.for_data(
            model,
            data,
            orientation=orientation,
            estimate=estimate,
            weights=weights,
            bounds=bounds,
            measurement_frame=measurement_frame,
            markers=markers,
            loss=loss,
            loss_scale=loss_scale,
            identifiable_only=identifiable_only,
            rank_tol=rank_tol,
            chunk_size=chunk_size,
            **extra,
        )
    else:
        raise ProblemError(
            f"`model` must be a DHModel or a CalibrationProblem, got {type(model).__name__}"
        )
    if check_data:
        from kalibrot_pin.analysis import check_data as _check

        _check(problem, data, stacklevel=2)

    def solve(p: CalibrationProblem) -> CalibrationResult:
        return divergence_guard(
            run(
                p,
                data,
                test=test_set,
                max_iter=max_iter,
                damping=damping,
                ftol=ftol,
                xtol=xtol,
                gtol=gtol,
                cost_tol=cost_tol,
                verbose=verbose,
                callback=callback,
                outlier_threshold=outlier_threshold,
            )
        )

    result = solve(problem)
    if auto_weights:
        if problem.loss != "linear":
            raise ProblemError(
                f"`auto_weights=True` needs loss='linear', got loss={problem.loss!r}"
            )
        result = _reweighted(result, data, solve, verbose)
    return result


def _reweighted(
    result: CalibrationResult,
    data: MeasurementSet,
    solve: Callable[[CalibrationProblem], CalibrationResult],
    verbose: int,
) -> CalibrationResult:
    """Calibrate and re-weight by the estimated variance components until they settle."""
    from kalibrot_pin.analysis import MAX_ROUNDS, WEIGHT_RTOL, variance_components

    rounds, converged = 1, False
    while True:
        vc = variance_components(result, data)
        used = np.asarray(result.problem.weights, dtype=float)
        if len(vc.groups) < 2 or not result.success:
            converged = len(vc.groups) < 2
            break
        new = np.asarray(vc.weights, dtype=float)
        on = used > 0
        change = float(np.max(np.abs(np.log(new[on] / used[on]))))
        noise = ", ".join(f"{g} {s:.4g}" for g, s in zip(vc.groups, vc.sigma, strict=True))
        logger.info("auto_weights round %d: noise %s; weight change %.3g", rounds, noise, change)
        if verbose == 2:  # a line of the per-iteration output (the solver's verbose table)
            print(f"weights round {rounds}: noise {noise}; weight change {change:.3g}")
        if change <= math.log1p(WEIGHT_RTOL):
            converged = True
            break
        if rounds >= MAX_ROUNDS:
            break
        result = solve(dataclasses.replace(result.problem, weights=new))
        rounds += 1
    vc = dataclasses.replace(
        vc, weights=tuple(float(w) for w in result.problem.weights), rounds=rounds,
        converged=converged,
    )  # fmt: skip
    if not converged:
        logger.warning("auto_weights: the weights did not settle in %d rounds", rounds)
    return dataclasses.replace(result, variance_components=vc)


DIVERGENCE_FLOOR = 1.0
"""Smallest divergence limit [m] (see :func:`divergence_guard`)."""


def divergence_guard(result: CalibrationResult) -> CalibrationResult:
    """Mark a result whose DH lengths moved by more than the robot's reach as diverged.

    A calibration corrects a nominal model by millimetres to centimetres; a DH length (``d``
    or ``a``) that moved by more than ``max(DIVERGENCE_FLOOR, reach)`` (reach: the sum of the
    nominal ``|d|``, ``|a|`` and tool offset) comes from a far-off start or nearly parallel
    axes (the common normal runs away), not from the data. Such a result is returned with
    ``success=False``, ``status=-4`` and a message naming the parameter and the figures;
    a non-finite estimate gets ``status=-1``.

    Args:
        result: A solver's result.

    Returns:
        ``result`` unchanged, or a copy flagged as diverged.
    """
    if result.problem is None or result.status < 0:
        return result
    if not np.all(np.isfinite(result.x)):
        return dataclasses.replace(
            result, success=False, status=-1, message=TERMINATION_MESSAGES[-1]
        )
    nominal = result.problem.model
    P = np.abs(nominal.params)
    reach = float(P[:, 0].sum() + P[:, 2].sum() + np.linalg.norm(nominal.tool[:3, 3]))
    limit = max(DIVERGENCE_FLOOR, reach)
    names = nominal.parameter_names
    moved = np.abs(result.model.vector - nominal.vector)
    lengths = np.array([u == "m" for u in DHBlock.of(nominal).units])
    bad = np.flatnonzero(lengths & (moved > limit))
    if bad.size == 0:
        return result
    j = int(bad[np.argmax(moved[bad])])
    detail = (
        f" {names[j]} moved by {moved[j]:.3g} m to {result.model.vector[j]:.4g} m (limit "
        f"{limit:.3g} m, the nominal reach): use the modified convention with Hayati links "
        "for nearly parallel axes, fix their parameters, start closer to the truth, or use "
        "solver='qp' with bounds."
    )
    logger.warning("calibration diverged:%s", detail)
    return dataclasses.replace(
        result, success=False, status=-4, message=TERMINATION_MESSAGES[-4] + detail
    )


__all__ = ["DIVERGENCE_FLOOR", "calibrate", "divergence_guard"]

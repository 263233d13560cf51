"""One call from a model (or a problem) and measurements to a :class:`CalibrationResult`."""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, KalibrotError, ProblemError
from kalibrot_pin.model import DHModel, KinematicTree
from kalibrot_pin.problem import (
    DEFAULT_LENGTH_BOUND,
    CalibrationProblem,
    DHBlock,
    MeasurementModel,
    ProblemOptions,
    SensorMeasurement,
)
from kalibrot_pin.results import TERMINATION_MESSAGES, CalibrationResult
from kalibrot_pin.solvers._lm import PROGRESS_LOGGER
from kalibrot_pin.solvers._threads import single_threaded_blas
from kalibrot_pin.solvers.options import CheckOptions, SolverOptions
from kalibrot_pin.solvers.registry import get_solver

FloatArray = NDArray[np.float64]
logger = logging.getLogger(__name__)
progress = logging.getLogger(PROGRESS_LOGGER)


def calibrate(
    model: DHModel | KinematicTree | CalibrationProblem,
    data: MeasurementSet,
    *,
    solver: str = "pinv",
    problem: ProblemOptions | None = None,
    measurements: Sequence[MeasurementModel] = (),
    options: SolverOptions | None = None,
    checks: CheckOptions | None = None,
    test: MeasurementSet | float | None = None,
    auto_weights: bool | None = None,
    rng: np.random.Generator | int | None = None,
) -> CalibrationResult:
    r"""Calibrate a robot model on measurements.

    Minimises, over the estimated parameters ``x`` (DH parameters, sensor frames, markers,
    the measurement types' own parameters; the paper's equation 5 with weights and a robust
    loss)::

        cost(x) = 0.5 sum_m rho( sum_rows w_row (y_m,row - f_row(q_m, x))^2 )

    by Levenberg-Marquardt on the normal equations (``"pinv"``, eq. 16) or by box-constrained
    QP steps (``"qp"``, eq. 17). By default only an identifiable subset of the requested
    parameters is estimated (pivoted QR on the column-scaled Jacobian at the start); the
    others are held at their initial values and named in a :class:`RankDeficientWarning`.
    That subset is kept during the iterations: it only shrinks if it becomes rank deficient
    and only grows if the larger subset is identified robustly (every standard deviation
    below 1 % of the parameter's range), so that the solver never drifts along a direction
    that a small move off an exact geometry made barely identifiable. A parameter that
    leaves the subset goes back to its initial value (held means unmoved); at a rank
    increase, members the data no longer determine at all are held.

    Args:
        model: The nominal robot (a :class:`DHModel`, or a :class:`KinematicTree` of several
            chains), or a ready :class:`CalibrationProblem` (then ``problem`` and
            ``measurements`` must not be given).
        data: Training measurements.
        solver: ``"pinv"`` or ``"qp"``.
        problem: What is estimated, weighted and bounded, the orientation residual, the
            robust loss, and the measurement options of the registered measurement types
            (:class:`~kalibrot_pin.problem.ProblemOptions`; e.g. known distances, a prior,
            known points).
        measurements: Measurement models to use besides those the registered types find
            in ``data`` (see :meth:`CalibrationProblem.for_data`).
        options: The solver's options (:class:`SolverOptions`: ``max_iter``, ``damping``,
            tolerances, ``verbose``, ``callback``, ``outlier_threshold``).
        checks: What is checked before and after the solver (:class:`CheckOptions`: the
            data checks, the residual limits of a calibration).
        test: Test measurements, or a fraction in (0, 1) for a seeded split of ``data``.
            They never enter the fit or its weights (every weighting round fits ``data``
            alone): the result's ``test_errors`` are those of the final model, and the
            held-out checks of :func:`plausibility_guard` judge that model once, so a test
            set changes the outcome only when the final model's own held-out error is beyond
            the limits.
        auto_weights: Weight every group of residual rows (positions, orientations, fixed
            points, plane contacts) by its noise level, estimated from the residuals
            (variance components, :mod:`kalibrot_pin.analysis.weighting`): calibrate,
            estimate, re-weight, until the weights settle (usually 2-3 calibrations); rows
            normalised by a given accuracy (known distances, a prior) are weighted by the
            reference group's noise. Default (None): on, unless weights are given or the
            loss is robust. The given weights give the start and which components are used.
            The result's ``variance_components`` holds the noise levels.
        rng: Seed or generator for the test split.

    Raises:
        DatasetError: Malformed data, or (with ``checks.check_data``) a detected unit or
            convention slip; the message names the likely cause and the option to pass.
        ProblemError: Inconsistent options (among them problem options given with a ready
            problem).

    Returns:
        A :class:`CalibrationResult`; non-convergence is reported by ``success`` /
        ``status`` / ``message``, not raised. So is a fit that is not a calibration
        (:func:`plausibility_guard`): nothing identified (status -5), DH lengths changed
        implausibly (-6), a residual far beyond any sensor noise (-7).

    Example:
        >>> import numpy as np
        >>> from kalibrot_pin import DHModel, forward_kinematics
        >>> from kalibrot_pin.data.measurements import MeasurementSet
        >>> from kalibrot_pin.problem import ProblemOptions
        >>> true = DHModel([[0, 0.01, 1.0, 0], [0, -0.02, 0.52, 0]], "rr")
        >>> q = np.random.default_rng(0).uniform(-2, 2, (50, 2))
        >>> data = MeasurementSet(q, true.joint_names, forward_kinematics(true, q).positions)
        >>> nominal = DHModel([[0, 0, 1.0, 0], [0, 0, 0.5, 0]], "rr")
        >>> res = calibrate(nominal, data, problem=ProblemOptions(
        ...     estimate=["theta1", "a1", "theta2", "a2"], measurement_frame="identity",
        ...     markers=None, weights=[1, 1, 0]))
        >>> res.success, round(float(res.model.params[1, 2]), 6)
        (True, 0.52)
    """
    _check_arguments(data, problem, options, checks)
    run = get_solver(solver)  # validates the name before any work
    checks = CheckOptions() if checks is None else checks
    data, test_set = _test_set(data, test, rng)
    ready = _problem(model, data, problem, measurements)
    auto_weights = _auto_weights(ready, auto_weights)
    verbose = 0 if options is None else options.verbose
    limit, rotation_limit = checks.max_residual, checks.max_rotation_residual

    def solve(p: CalibrationProblem) -> CalibrationResult:
        # a fit of the training data: the held-out set is only evaluated (its errors in the
        # result), never judged here, so that it cannot stop the weighting rounds
        result = run(p, data, test=test_set, options=options)
        return plausibility_guard(
            divergence_guard(result), data, max_residual=limit, max_rotation_residual=rotation_limit
        )

    # the checks of the data, the whole fit, the noise-level rounds and the checks after
    # the solver are small products: one BLAS thread (see kalibrot_pin.solvers._threads;
    # a multi-threaded product before the fit leaves OpenBLAS threads spinning into it)
    with single_threaded_blas():
        if checks.check_data:
            from kalibrot_pin.analysis import check_data as _check

            _check(ready, data, stacklevel=2)
        result = solve(ready)
        if auto_weights:
            result = _reweighted(result, data, solve, verbose)
        # the held-out data judge the final model, once
        result = _held_out_guard(
            result, data, test_set, max_residual=limit, max_rotation_residual=rotation_limit
        )
    return result


def _check_arguments(data: Any, problem: Any, options: Any, checks: Any) -> None:
    """Raise on data that are not measurements (or hold none) and on options of a wrong type."""
    if not isinstance(data, MeasurementSet):
        raise DatasetError(f"`data` must be a MeasurementSet, got {type(data).__name__}")
    if data.n_samples == 0:
        where = f"{data.source}: " if data.source else ""
        raise DatasetError(f"{where}the measurements hold no configuration; expected at least 1")
    for name, value, kind in (
        ("problem", problem, ProblemOptions),
        ("options", options, SolverOptions),
        ("checks", checks, CheckOptions),
    ):
        if value is not None and not isinstance(value, kind):
            raise ProblemError(f"`{name}` must be {kind.__name__}, got {type(value).__name__}")


def _auto_weights(ready: CalibrationProblem, auto_weights: bool | None) -> bool:
    """Whether to re-weight by variance components (default: no weights given, linear loss)."""
    if auto_weights is None:
        auto_weights = ready.options.weights is None and ready.loss == "linear"
    if auto_weights and ready.loss != "linear":
        raise ProblemError(f"`auto_weights=True` needs loss='linear', got loss={ready.loss!r}")
    return auto_weights


def _test_set(
    data: MeasurementSet, test: MeasurementSet | float | None, rng: Any
) -> tuple[MeasurementSet, MeasurementSet | None]:
    """(training data, held-out data): ``test`` itself, or a seeded split of ``data``."""
    if test is None or isinstance(test, MeasurementSet):
        return data, test
    if isinstance(test, (float, int)) and not isinstance(test, bool):
        return data.split(float(test), rng=rng)
    raise ProblemError(
        f"`test` must be a MeasurementSet or a fraction in (0, 1), got {type(test).__name__}"
    )


def _problem(
    model: Any,
    data: MeasurementSet,
    options: ProblemOptions | None,
    measurements: Sequence[MeasurementModel],
) -> CalibrationProblem:
    """The problem of ``model`` (ready, or built for ``data``)."""
    if isinstance(model, CalibrationProblem):
        given = [n for n, v in (("problem", options), ("measurements", measurements)) if v]
        if given:
            raise ProblemError(
                f"`{'` and `'.join(given)}` given with a ready CalibrationProblem, which already "
                "holds its options and measurement models; build the problem with them "
                "(CalibrationProblem.for_data(robot, data, options, measurements)) or pass the "
                "robot model"
            )
        return model
    if isinstance(model, (DHModel, KinematicTree)):
        return CalibrationProblem.for_data(model, data, options, measurements)
    raise ProblemError(
        "`model` must be a DHModel, a KinematicTree or a CalibrationProblem, got "
        f"{type(model).__name__}"
    )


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
        if len(vc.groups) < 2 or not result.success:
            converged = len(vc.groups) < 2
            break
        new, change = _weight_change(result, vc, rounds, verbose)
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
    if not converged and rounds > 1:
        logger.warning("auto_weights: the weights did not settle in %d rounds", rounds)
    return dataclasses.replace(result, variance_components=vc)


def _weight_change(
    result: CalibrationResult, vc: Any, rounds: int, verbose: int
) -> tuple[Any, float]:
    """The new weights of the variance components ``vc`` and their largest log change.

    Logged (and a line of the verbose table with ``verbose`` 2).
    """
    used = np.asarray(result.problem.weights, dtype=float)
    new = np.asarray(vc.weights, dtype=float)
    on = used > 0
    change = float(np.max(np.abs(np.log(new[on] / used[on]))))
    noise = ", ".join(f"{g} {s:.4g}" for g, s in zip(vc.groups, vc.sigma, strict=True))
    logger.info("auto_weights round %d: noise %s; weight change %.3g", rounds, noise, change)
    if verbose == 2:  # a line of the per-iteration output (the solver's verbose table)
        progress.info("weights round %d: noise %s; weight change %.3g", rounds, noise, change)
    return new, change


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


MAX_RESIDUAL = 0.02
"""Training position RMS [m] above which a fit is not a calibration (:func:`plausibility_guard`).

The noisiest sensors used for calibration measure to a few millimetres (a laser tracker
0.01-0.1 mm, motion capture about 1 mm, a camera on markers a few mm); after fitting every
parameter the residual of a right model is at that level. 20 mm RMS is several times the
worst of them: the model does not describe the data."""
MAX_RESIDUAL_FRACTION = 0.1
"""...or this fraction of the robot's reach, when smaller (a 20 mm residual on a 10 cm robot
explains nothing either)."""
MAX_ROTATION_RESIDUAL = math.radians(5.0)
"""Training orientation RMS [rad] above which a fit is not a calibration (5 deg; trackers and
IMUs measure to about 0.1 deg, marker poses from a camera to about 1 deg)."""
LENGTH_CHANGE_FRACTION = 0.1
"""A DH length that moves by more than this fraction of the nominal reach, or by the default
bound (:data:`~kalibrot_pin.problem.DEFAULT_LENGTH_BOUND`, 0.1 m) if smaller, is implausible."""
SCALE_CHANGE_LIMIT = 0.05
"""Estimated DH lengths that change together by a common factor off 1 by more than this are
implausible (sensor scale errors are below 1 %, manufacturing tolerances too)."""


LOOSE_FRACTION = 0.1
"""An implausible length change within ``1 / LOOSE_FRACTION`` standard deviations is blamed on
the data leaving the parameter loose (advice: a prior), not on a unit slip."""


def plausibility_guard(
    result: CalibrationResult,
    data: MeasurementSet,
    *,
    max_residual: float | None = None,
    max_rotation_residual: float | None = None,
    test: MeasurementSet | None = None,
) -> CalibrationResult:
    """Mark a result that is not a calibration as such (``success=False``, negative status).

    A solver converges on any data; these checks say whether what it converged to is a
    calibration. In order, the first that applies:

    * status -5, **nothing identified**: no parameter was estimated (none requested, or none
      identifiable); robot (DH, base, tool) parameters were requested but the data identify
      none of them (only the measurement frame and markers were fitted, the "calibrated"
      model is the nominal one); or the training data give no more residual equations than
      estimated parameters (the fit interpolates the data whatever their noise).
    * status -6, **implausible lengths**: an estimated DH length (``d<i>``, ``a<i>``) with
      default bounds moved by ``min(DEFAULT_LENGTH_BOUND, LENGTH_CHANGE_FRACTION * reach)``
      or more (0.1 m on a 1 m robot: a calibration corrects millimetres), or the estimated
      lengths changed together by a common factor off 1 by more than
      :data:`SCALE_CHANGE_LIMIT` (the change is mostly that factor: a length-unit slip, named
      when the factor is near 10, 100 or 1000 or an inverse, or another robot). Lengths with
      bounds given by the caller are the caller's judgement and are not checked.
    * status -7, **residual beyond sensor noise**: the training position RMS (over the used
      components, the reported outliers left out) exceeds ``max_residual`` (default
      ``min(MAX_RESIDUAL, MAX_RESIDUAL_FRACTION * reach)``), or the orientation RMS exceeds
      ``max_rotation_residual`` (default :data:`MAX_ROTATION_RESIDUAL`); the same limits
      apply to the held-out errors of a test set when the training data pass (a 300 mm
      held-out error is not a success however well the training data fit). The message of
      a held-out refusal quotes the training figures of the same kind and how the model was
      weighted, and names a cause that fits them: the held-out data (another sensor frame,
      robot, unit...) when the held-out error is more than twice the training one, else the
      model or the limit (the model fits neither set to the limit).

    Results already failed (negative status) are returned unchanged; a non-converged one
    (status 0) can still become -6 or -7. The message is the status's
    :data:`~kalibrot_pin.results.TERMINATION_MESSAGES` entry, the figures and the likely
    causes, then ``"The solver: "`` and the solver's own message (its notes kept).

    Args:
        result: A solver's result (after :func:`divergence_guard`).
        data: The training measurements of that result.
        max_residual: Position RMS limit [m] (``math.inf``: no limit), or None (default).
        max_rotation_residual: Orientation RMS limit [rad], or None (default).
        test: The held-out measurements of that result, judged with the same limits when the
            training data pass (over the used components). :func:`calibrate` judges them
            once, on its final model (after the noise-level weighting rounds).

    Returns:
        ``result`` unchanged, or a copy with ``success=False``, ``status`` -5, -6 or -7.
    """
    if result.problem is None or result.status < 0:
        return result
    for status, detail in (
        (-5, _nothing_identified(result, data)),
        (-6, _implausible_lengths(result, data)),
        (-7, _beyond_noise(result, data, max_residual, max_rotation_residual)),
    ):
        if detail is not None:
            return _not_a_calibration(result, status, detail)
    return _held_out_guard(
        result, data, test, max_residual=max_residual, max_rotation_residual=max_rotation_residual
    )


def _not_a_calibration(result: CalibrationResult, status: int, detail: str) -> CalibrationResult:
    """``result`` failed with ``status``: its message, the figures and causes, the solver's."""
    logger.info("not a calibration (status %d):%s", status, detail)
    message = f"{TERMINATION_MESSAGES[status]}{detail} The solver: {result.message}"
    return dataclasses.replace(result, success=False, status=status, message=message)


def _held_out_guard(
    result: CalibrationResult,
    data: MeasurementSet,
    test: MeasurementSet | None,
    *,
    max_residual: float | None,
    max_rotation_residual: float | None,
) -> CalibrationResult:
    """``result`` failed with status -7 if its held-out errors exceed the limits.

    The held-out half of :func:`plausibility_guard`: results already failed, and results
    without held-out data, are returned unchanged.
    """
    if result.problem is None or result.status < 0 or test is None or test.n_samples == 0:
        return result
    obs = result.problem.observations(data)
    limit, how = _residual_limit(result.problem, obs, max_residual)
    rlim = MAX_ROTATION_RESIDUAL if max_rotation_residual is None else max_rotation_residual
    detail = _held_out_beyond(result, obs, test, _Limits(limit, how, rlim))
    return result if detail is None else _not_a_calibration(result, -7, detail)


def _nothing_identified(result: CalibrationResult, data: MeasurementSet) -> str | None:
    problem = result.problem
    requested = problem.estimated_names
    # what the data determine: a prior's rows are not data
    estimated = tuple(n for n in result.estimated_names if n not in result.prior_determined)
    equations = _data_equations(problem, problem.observations(data))
    more = _more_configurations(equations, data.n_samples, len(requested))
    if not estimated and not requested:
        return " No parameter was requested (the estimate list is empty)."
    verdict = _unidentified(problem, requested, estimated, result.rank)
    if verdict is not None:
        return verdict + more
    if equations <= len(estimated):
        return _no_redundancy(problem, data.n_samples, equations, len(estimated)) + more
    return None


def _unidentified(
    problem: CalibrationProblem,
    requested: Sequence[str],
    estimated: Sequence[str],
    rank: int,
) -> str | None:
    """The verdict when none of the requested (robot) parameters is identified, or None."""
    if not estimated:
        return (
            f" None of the {len(requested)} requested parameters is identifiable from these "
            f"data (rank {rank})."
        )
    is_robot = dict(zip(problem.parameter_names, problem.layout.mask(roles=["robot"]), strict=True))
    robot = [n for n in requested if is_robot[n]]
    if robot and not any(is_robot[n] for n in estimated):
        return (
            f" None of the {len(robot)} requested robot parameters is identifiable from these "
            f"data (rank {rank}); only {', '.join(estimated)} were fitted, so the "
            "model is the nominal one."
        )
    return None


def _more_configurations(equations: int, n_samples: int, n_requested: int) -> str:
    """The advice to measure more: 5 equations per requested parameter."""
    per_row = equations / max(n_samples, 1)
    need = math.ceil(5 * max(n_requested, 1) / max(per_row, 1e-9))
    return (
        f" Measure more configurations, moving every joint (about {need} for the "
        f"{n_requested} requested parameters, 5 equations per parameter)."
    )


def _no_redundancy(
    problem: CalibrationProblem, n_samples: int, equations: int, n_estimated: int
) -> str:
    """The verdict on data that give no more equations than estimated parameters."""
    rows = problem.n_rows if len(problem.measurements) == 1 else None
    what = (
        f"{n_samples} configurations x {rows} residual rows = {equations} equations"
        if rows is not None
        else f"{n_samples} configurations give {equations} equations"
    )
    return (
        f" {what} for {n_estimated} estimated parameters: the fit interpolates the data "
        "(no redundancy; the residual is zero whatever the noise), so nothing is verified."
    )


def _data_equations(problem: CalibrationProblem, obs: Any) -> int:
    """Residual equations of the data (rows of non-zero weight; a regulariser's left out)."""
    dofs = problem.sample_dofs(obs)
    out, start = 0, 0
    for m, rows in zip(problem.measurements, obs.samples, strict=True):
        n = m.n_constraints if rows is None else rows.size
        if not m.regularizer:
            out += int(dofs[start : start + n].sum())
        start += n
    return out


def _implausible_lengths(result: CalibrationResult, data: MeasurementSet) -> str | None:
    from kalibrot_pin.analysis import reach_bound

    problem = result.problem
    x0 = np.asarray(problem.model.vector, dtype=float)
    x1 = np.asarray(result.model.vector, dtype=float)
    checked = _checked_lengths(result)
    if not checked.any():
        return None
    reach = reach_bound(problem, problem.observations(data).q)
    limit = min(DEFAULT_LENGTH_BOUND, LENGTH_CHANGE_FRACTION * reach)
    moved = np.abs(x1 - x0)
    bad = np.flatnonzero(checked & (moved >= limit * (1.0 - 1e-9)))
    scale = _common_scale(checked, x0, x1, reach)
    if bad.size == 0 and scale is None:
        return None
    parts = []
    loose = False
    if bad.size:
        part, loose = _moved_too_far(result, bad, x0, x1, limit, reach)
        parts.append(part)
    if scale is not None:
        parts.append(_scale_change(scale))
    return " " + "; ".join(parts) + ". " + _length_advice(loose and scale is None)


def _checked_lengths(result: CalibrationResult) -> NDArray[np.bool_]:
    """The estimated DH lengths (``d<i>``, ``a<i>``) with default bounds (n_params,)."""
    problem = result.problem
    nominal = problem.model
    n4 = nominal.n_params
    estimated = set(result.estimated_names)
    db = problem.default_bounded
    defaulted = np.zeros(n4, dtype=bool) if db is None else np.asarray(db[:n4], dtype=bool)
    lengths = np.array([u == "m" for u in DHBlock.of(nominal).units])
    return lengths & defaulted & np.array([n in estimated for n in nominal.parameter_names])


def _common_scale(
    checked: NDArray[np.bool_], x0: FloatArray, x1: FloatArray, reach: float
) -> float | None:
    """The common factor of the checked lengths' change, when it is off 1 and explains it.

    Over the lengths at least 1 % of the reach (two or more): the least-squares factor ``s``
    of ``x1 ~ s x0``, returned when ``|s - 1|`` exceeds :data:`SCALE_CHANGE_LIMIT` and the
    change less that factor is at most half the change.
    """
    big = checked & (np.abs(x0) >= 0.01 * reach)
    if np.count_nonzero(big) < 2:
        return None
    L0, L1 = x0[big], x1[big]
    s = float(L0 @ L1 / (L0 @ L0))
    change = float(np.linalg.norm(L1 - L0))
    if abs(s - 1.0) > SCALE_CHANGE_LIMIT and np.linalg.norm(L1 - s * L0) <= 0.5 * change:
        return s
    return None


def _moved_too_far(
    result: CalibrationResult,
    bad: NDArray[np.int64],
    x0: FloatArray,
    x1: FloatArray,
    limit: float,
    reach: float,
) -> tuple[str, bool]:
    """The verdict on the length that moved most, and whether the data leave it loose."""
    names = result.problem.model.parameter_names
    moved = np.abs(x1 - x0)
    j = int(bad[np.argmax(moved[bad])])
    others = f", and {bad.size - 1} more DH length(s)" if bad.size > 1 else ""
    text = (
        f"{names[j]} moved by {moved[j]:.3g} m ({_clean(x0[j]):.4g} -> {_clean(x1[j]):.4g} m; "
        "limit "
        f"{limit:.3g} m, the default bound {DEFAULT_LENGTH_BOUND:g} m or "
        f"{LENGTH_CHANGE_FRACTION:.0%} of the reach {reach:.3g} m, the smaller){others}"
    )
    std = dict(zip(result.parameter_names, result.std, strict=True)).get(names[j])
    if std is not None and np.isfinite(std) and std >= LOOSE_FRACTION * moved[j]:
        # the move is within a few sigma: the data hardly fix it
        return text + f", with a standard deviation of {std:.3g} m", True
    return text, False


def _scale_change(scale: float) -> str:
    """The verdict on lengths changed by a common factor (a unit slip named if it is one)."""
    from kalibrot_pin.analysis import length_slip

    what = f"the estimated DH lengths changed together by a factor {scale:.3g}"
    slip = length_slip(scale)
    if slip is None:
        return what + " (another robot, or a sensor with a scale error?)"
    k, how, unit = slip
    size = f"{10.0**k:g} times too large" if k > 0 else f"{10.0**-k:g} times too small"
    return what + (
        f": the positions are {size} for this robot, {how}? pass "
        f"length_unit='{unit}' / --length-unit {unit}"
    )


def _length_advice(loose: bool) -> str:
    """What to do about implausible lengths (a prior first when the data leave one loose)."""
    advice = (
        "Check the length unit and the robot; for a rough nominal model, give the bounds "
        "you find plausible (bounds=, or a DH model file with bounds): they replace this check."
    )
    if not loose:
        return advice
    # not a slip: a direction the data leave loose
    return (
        "The data hardly determine it (a direction along which the cost is nearly flat, "
        "common with fixed points and planes): give a prior on the nominal model "
        "(prior=(0.002, 0.002) / --prior 0.002,0.002: lengths known to 2 mm, angles to "
        "2 mrad), or measure configurations that move it. " + advice
    )


def _train_rms(result: CalibrationResult) -> str:
    err = result.train_errors
    if err is None or err.position_rms is None:
        return "within the limits"
    return f"position RMS {err.position_rms * 1e3:.4g} mm"


def _clean(value: float) -> float:
    """``value`` with rounding noise (below 1e-12 m) shown as 0."""
    return 0.0 if abs(value) < 1e-12 else float(value)


def _beyond_noise(
    result: CalibrationResult,
    data: MeasurementSet,
    max_residual: float | None,
    max_rotation_residual: float | None,
) -> str | None:
    problem = result.problem
    obs = problem.observations(data)
    keep, left_out = _kept_rows(result, obs.n_samples)
    limit, how = _residual_limit(problem, obs, max_residual)
    rlim = MAX_ROTATION_RESIDUAL if max_rotation_residual is None else max_rotation_residual
    parts = [
        f"training {rms.what} RMS {rms.text}{left_out} > {bound}"
        for rms, bound in _Limits(limit, how, rlim).beyond(_rms_figures(result, obs, keep))
    ]
    return _noise_message(result, parts) if parts else None


def _kept_rows(result: CalibrationResult, M: int) -> tuple[NDArray[np.bool_], str]:
    """The configurations judged (M,) and the note on those left out ("" if none).

    The reported outliers are left out, unless they are all the configurations.
    """
    keep = np.ones(M, dtype=bool)
    keep[[o.index for o in result.outliers if 0 <= o.index < M]] = False
    if not keep.any():
        keep[:] = True
    left_out = f", {M - int(keep.sum())} outlier configurations left out" if not keep.all() else ""
    return keep, left_out


def _residual_limit(
    problem: CalibrationProblem, obs: Any, max_residual: float | None
) -> tuple[float, str]:
    """The position RMS limit [m] and how it was set (the default, or ``max_residual``)."""
    from kalibrot_pin.analysis import reach_bound

    if max_residual is not None:
        return float(max_residual), "max_residual"
    reach = reach_bound(problem, obs.q)
    limit = min(MAX_RESIDUAL, MAX_RESIDUAL_FRACTION * reach)
    how = (
        f"the default: {MAX_RESIDUAL * 1e3:g} mm, or {MAX_RESIDUAL_FRACTION:.0%} of "
        f"the reach {reach:.3g} m if smaller"
    )
    return limit, how


_HELD_OUT_RATIO = 2.0
"""A held-out RMS beyond its limit is blamed on the held-out data (another sensor frame,
robot, unit...) only when it exceeds this factor times the training RMS of the same kind;
within it, the model fits neither set to the limit (:func:`plausibility_guard`)."""


@dataclasses.dataclass(frozen=True)
class _Rms:
    """The RMS of one kind of a measurement model's residuals (m, or rad for "rotation")."""

    model: str
    what: str  # "position", "rotation", or the model's kind ("fixed point", ...)
    value: float

    @property
    def text(self) -> str:
        """The value as the summary prints it (mm or deg, 4 digits)."""
        if self.what == "rotation":
            return f"{math.degrees(self.value):.4g} deg"
        return f"{self.value * 1e3:.4g} mm"


@dataclasses.dataclass(frozen=True)
class _Limits:
    """The position limit [m] and how it was set, the rotation limit [rad]."""

    position: float
    how: str
    rotation: float

    def beyond(self, figures: list[_Rms]) -> list[tuple[_Rms, str]]:
        """The figures beyond their limit, each with the limit's text."""
        out = []
        for rms in figures:
            if rms.what == "rotation":
                if not rms.value <= self.rotation:
                    bound = (
                        f"{math.degrees(self.rotation):.4g} deg (max_rotation_residual= / "
                        "--max-rotation-residual DEG to change it)"
                    )
                    out.append((rms, bound))
            elif not rms.value <= self.position:
                bound = (
                    f"{self.position * 1e3:.4g} mm ({self.how}; max_residual= / "
                    "--max-residual M to change it)"
                )
                out.append((rms, bound))
        return out


def _held_out_beyond(
    result: CalibrationResult, obs: Any, test: MeasurementSet, limits: _Limits
) -> str | None:
    """The verdict on held-out data beyond the limits (or None); ``obs``: the training rows."""
    try:
        test_obs = result.problem.observations(test)
    except KalibrotError:  # other fixed points or planes than the training ones: not rows
        # of this problem (their held-out figures are consistencies, not residuals)
        return None
    every = np.ones(test_obs.n_samples, dtype=bool)
    beyond = limits.beyond(_rms_figures(result, test_obs, every))
    if not beyond:
        return None
    parts = "; ".join(f"held-out {rms.what} RMS {rms.text} > {bound}" for rms, bound in beyond)
    # the training figures of the same kinds, over every training row (as the summary)
    train = {(t.model, t.what): t for t in _rms_figures(result, obs, np.ones(obs.n_samples, bool))}
    pairs = [(rms, train.get((rms.model, rms.what))) for rms, _ in beyond]
    return f" {parts}" + _held_out_cause(result, pairs)


def _held_out_cause(result: CalibrationResult, pairs: list[tuple[_Rms, _Rms | None]]) -> str:
    """The final model's training figures and the cause that fits them.

    ``pairs``: each held-out figure beyond its limit with the training figure of the same
    kind (None if the training data have none). The held-out data are blamed when one is
    more than :data:`_HELD_OUT_RATIO` times its training figure, else the model or the limit.
    """
    fit = ", ".join(f"{t.what} RMS {t.text}" for _, t in pairs if t is not None)
    fit = fit or _train_rms(result)
    weighting = _weighting(result)
    if any(t is None or not rms.value <= _HELD_OUT_RATIO * t.value for rms, t in pairs):
        # the training data fit, the held-out data do not
        return (
            f" (training fits: {fit}; the final model, {weighting}). The held-out data do not "
            "belong to the calibrated robot and sensor: measured in another sensor frame (the "
            "tracker moved between the files), on another robot, with other markers or tip, "
            "or a test file in another unit or joint order."
        )
    return (
        f" (the final model, {weighting}: training {fit}; the held-out error is at most "
        f"{_HELD_OUT_RATIO:g} times that). The held-out data are not the cause: the model fits "
        "neither set to the limit (the training error is itself near it). The robot moves in "
        "ways the model cannot express (elastic joints, gear or encoder errors, a mount that "
        "flexes), or the sensor is noisier than the limit allows (then raise the limit)."
    )


def _weighting(result: CalibrationResult) -> str:
    """How the final model was weighted: the noise-level weighting rounds, or one fit."""
    vc = result.variance_components
    if vc is None:
        return "one fit, no noise-level weighting"
    settled = "" if vc.converged else ", the weights not settled"
    return f"after {vc.rounds} noise-level weighting round{'' if vc.rounds == 1 else 's'}{settled}"


def _rms_figures(result: CalibrationResult, obs: Any, keep: Any) -> list[_Rms]:
    """The RMS of each residual kind of each measurement model of ``obs``.

    Over the used components only, the rows ``keep`` (the outliers left out).
    """
    problem = result.problem
    out = []
    by_model = problem.residuals_by_model(result.state, obs)
    for model, rows in zip(problem.measurements, obs.samples, strict=True):
        if rows is None or rows.size == 0:
            continue
        res = by_model[model.name]
        w = problem.row_weights_of(model)
        kept = keep[rows]
        if not kept.any():
            kept[:] = True
        what, d2 = _squared_distances(model, res, w, kept)
        if d2 is not None:
            out.append(_Rms(model.name, what, float(np.sqrt(np.mean(d2)))))
        rot = _rotation_rms(result, model, res, w, kept, obs, rows)
        if rot is not None:
            out.append(_Rms(model.name, "rotation", rot))
    return out


def _squared_distances(
    model: MeasurementModel, res: FloatArray, w: FloatArray, kept: NDArray[np.bool_]
) -> tuple[str, FloatArray | None]:
    """What a model's metre rows measure and their squared distances on the kept rows.

    A sensor's: per marker, over the used position components ("position"); another
    model's: over its used rows in metres (its kind). None when it has no such row.
    """
    if isinstance(model, SensorMeasurement):
        K = model.n_markers
        dp = res[:, : 3 * K].reshape(-1, K, 3)[:, :, w[:3] > 0] if K else np.zeros((0, 0, 0))
        d2 = np.sum(dp**2, axis=2)[kept] if K and (w[:3] > 0).any() else None
        return "position", d2
    metres = np.array([u == "m" for u in model.row_units]) & (w > 0)
    d2 = np.sum(res[:, metres] ** 2, axis=1)[kept, None] if metres.any() else None
    return model.kind.replace("_", " "), d2


def _rotation_rms(
    result: CalibrationResult,
    model: MeasurementModel,
    res: FloatArray,
    w: FloatArray,
    kept: NDArray[np.bool_],
    obs: Any,
    rows: NDArray[np.int64],
) -> float | None:
    """The orientation RMS [rad] of a sensor's kept rows (None without used orientations)."""
    from kalibrot_pin.geometry import se3

    if not isinstance(model, SensorMeasurement) or model.orientation == "none":
        return None
    wo = w[3 * model.n_markers :]
    if not (wo > 0).any() or obs.rotations is None:
        return None
    if model.orientation == "log":
        o = res[:, 3 * model.n_markers :][:, wo > 0]
        ang2 = np.sum(o * o, axis=1)
    else:
        _, R_pred = model.predict_rows(
            result.state, result.problem.deflected(result.state, obs), rows
        )
        rel = np.einsum("mji,mjk->mik", obs.rotations[rows], R_pred)
        ang2 = np.sum(se3.log3(rel) ** 2, axis=1)
    return float(np.sqrt(np.mean(ang2[kept])))


def _noise_message(result: CalibrationResult, parts: list[str]) -> str:
    worst = ""
    if result.outliers:
        listed = ", ".join(str(o.row) for o in result.outliers[:5])
        more = ", ..." if len(result.outliers) > 5 else ""
        worst = f"; outliers at CSV lines {listed}{more}"
    return (
        " "
        + "; ".join(parts)
        + worst
        + ". Check the tip frame (--tip), the markers (rigidly fixed, labels not swapped), "
        "the joint columns (order, unit) and the robot."
    )


__all__ = [
    "DIVERGENCE_FLOOR",
    "LENGTH_CHANGE_FRACTION",
    "MAX_RESIDUAL",
    "MAX_RESIDUAL_FRACTION",
    "MAX_ROTATION_RESIDUAL",
    "SCALE_CHANGE_LIMIT",
    "calibrate",
    "divergence_guard",
    "plausibility_guard",
]

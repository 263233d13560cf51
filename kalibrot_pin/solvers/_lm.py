"""The Levenberg-Marquardt engine shared by the ``pinv`` and ``qp`` solvers.

Each iteration works on the small normal equations of the estimated parameters,
``H = J^T W J`` and ``g = J^T W r`` (accumulated in chunks of configurations), scaled by
their diagonal (Jacobi / Marquardt scaling, :mod:`kalibrot_pin.solvers._step`). A solver
only supplies the step of one iteration. A trial point costs one forward pass (no
Jacobian); only an accepted step triggers a new Jacobian. ``lambda`` follows Nielsen's
rule: accepted steps decrease it by ``max(1/3, 1 - (2 rho - 1)^3)`` (``rho`` = actual over
predicted decrease), rejected ones multiply it by ``nu`` (2, 4, 8, ...).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import sys
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin import _se3
from kalibrot_pin._threads import blas_single_threaded
from kalibrot_pin.exceptions import ProblemError, RankDeficientWarning
from kalibrot_pin.identifiability import (
    BaseParameters,
    ObservabilityIndices,
    base_parameters,
    observability_indices,
    parameter_std,
)
from kalibrot_pin.measurements import MeasurementSet
from kalibrot_pin.problem import (
    DEFAULT_ANGLE_BOUND,
    DEFAULT_LENGTH_BOUND,
    CalibrationProblem,
    CalibrationState,
    robust_rho,
)
from kalibrot_pin.result import (
    TERMINATION_MESSAGES,
    CalibrationResult,
    IntermediateResult,
    IterationRecord,
    ParameterRow,
    Timings,
    compute_errors,
    find_outliers,
)
from kalibrot_pin.solvers._step import pinv_step, scaled_system
from kalibrot_pin.solvers._subset import (
    NOISE_LEVEL,
    UNIDENTIFIED_FRACTION,
    _favour,
    model_minimum,
    noise_dominated,
    parameter_scales,
    update_subset,
)

FloatArray = NDArray[np.float64]
StepFunction = Callable[[FloatArray, FloatArray, float, FloatArray, FloatArray], FloatArray]
logger = logging.getLogger(__name__)


MAX_DAMPING = 1e16
WARM_START_MIN = 16_384
"""Configurations from which the iterations start on a subset (coarse to fine)."""
WARM_START_SAMPLES = 4_096
"""Size of that subset (every k-th configuration)."""
TWO_PI = 2.0 * math.pi
_ANGLE_PREFIXES = ("theta", "alpha", "beta")


_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep


def external_stacklevel() -> int:
    """``warnings.warn`` stack level of the first caller outside the package.

    Counted from the function that calls this one (level 1), so that a warning issued deep
    in the solver points at the user's line, whether it came through :func:`calibrate`,
    :func:`kalibrot_pin.solvers.solve` or a solver module's ``solve``.
    """
    frame = sys._getframe(1)
    level = 1
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE_DIR):
        frame = frame.f_back  # type: ignore[assignment]
        level += 1
    return level


def _check_options(
    max_iter: int, damping: float, ftol: float, xtol: float, gtol: float, cost_tol: float,
    verbose: int,
) -> None:  # fmt: skip
    if not (isinstance(max_iter, (int, np.integer)) and max_iter >= 0):
        raise ProblemError(f"`max_iter` must be a non-negative integer, got {max_iter!r}")
    if not (np.isfinite(damping) and damping > 0):
        raise ProblemError(f"`damping` must be a positive number, got {damping!r}")
    for name, v in (("ftol", ftol), ("xtol", xtol), ("gtol", gtol), ("cost_tol", cost_tol)):
        if not (np.isfinite(v) and v >= 0):
            raise ProblemError(f"`{name}` must be a non-negative number, got {v!r}")
    if verbose not in (0, 1, 2):
        raise ProblemError(f"`verbose` must be 0, 1 or 2, got {verbose!r}")


def _full_circle(problem: CalibrationProblem) -> NDArray[np.bool_]:
    """Angle parameters whose bounds span a whole turn (treated as unbounded, then wrapped)."""
    names = problem.parameter_names
    kinds = problem.parameter_kinds
    return np.array(
        [
            k == "dh" and n.startswith(_ANGLE_PREFIXES) and (u - lo) >= TWO_PI - 1e-9
            for n, k, lo, u in zip(names, kinds, problem.lower, problem.upper, strict=True)
        ]
    )


def _wrap_into(
    x: FloatArray, lo: FloatArray, hi: FloatArray, mask: NDArray[np.bool_]
) -> FloatArray:
    """Shift angles by multiples of 2 pi into [lo, hi] where possible (``mask`` entries)."""
    out = x.copy()
    for j in np.flatnonzero(mask):
        if lo[j] <= out[j] <= hi[j] or not (np.isfinite(lo[j]) and np.isfinite(hi[j])):
            continue
        k = math.ceil((lo[j] - out[j]) / TWO_PI)
        cand = out[j] + k * TWO_PI
        if cand <= hi[j] + 1e-12:
            out[j] = min(cand, hi[j])
    return out


def _set_additive(
    state: CalibrationState, values: FloatArray, problem: CalibrationProblem
) -> CalibrationState:
    """Replace the DH and marker-position coordinates of ``state`` by ``values`` (N,)."""
    n4 = problem.model.n_params
    K = problem.n_markers
    model = state.model.with_vector(values[:n4])
    markers = values[n4 + 18 : n4 + 18 + 3 * K].reshape(K, 3)
    return CalibrationState(model, state.frame, markers, state.marker_rotation)


def _reset_coordinates(
    state: CalibrationState, x0: FloatArray, columns: NDArray[np.int64], problem: CalibrationProblem
) -> CalibrationState:
    """``state`` with the coordinates ``columns`` set back to their values in ``x0``."""
    c = state.coordinates(True)
    c[columns] = x0[columns]
    n4 = problem.model.n_params
    K = problem.n_markers
    touched = set(int(j) for j in columns)

    def pose(T: FloatArray, o: int) -> FloatArray:
        if not touched & set(range(o, o + 6)):
            return T
        return _se3.transform(_se3.exp3(c[o + 3 : o + 6]), c[o : o + 3])

    model = state.model.with_vector(c[:n4])
    model = dataclasses.replace(
        model, base=pose(state.model.base, n4), tool=pose(state.model.tool, n4 + 6)
    )
    frame = pose(state.frame, n4 + 12)
    markers = c[n4 + 18 : n4 + 18 + 3 * K].reshape(K, 3)
    o = n4 + 18 + 3 * K
    R_X = state.marker_rotation
    if touched & {o, o + 1, o + 2}:
        R_X = _se3.exp3(c[o : o + 3])
    return CalibrationState(model, frame, markers, R_X)


@blas_single_threaded
def run_levenberg_marquardt(
    problem: CalibrationProblem,
    data: MeasurementSet,
    *,
    step: StepFunction,
    solver_name: str,
    bounded: bool,
    test: MeasurementSet | None = None,
    max_iter: int = 100,
    damping: float = 1e-3,
    ftol: float = 1e-8,
    xtol: float = 1e-10,
    gtol: float = 1e-10,
    cost_tol: float = 0.0,
    verbose: int = 0,
    callback: Callable[[IntermediateResult], Any] | None = None,
    outlier_threshold: float | None = None,
    _start: CalibrationState | None = None,
) -> CalibrationResult:
    """Levenberg-Marquardt on the normal equations; ``step`` computes one scaled step.

    With many configurations (at least :data:`WARM_START_MIN`) and the linear loss, the
    iterations first run on an evenly strided subset of about :data:`WARM_START_SAMPLES`
    configurations (coarse to fine); the full data then start from that point, so the
    expensive full passes are only the last few iterations. The result (history, ``nit``,
    stopping test, errors) is that of the full-data run; the initial values reported are
    still the nominal ones.

    Args:
        problem: The calibration problem.
        data: Training measurements.
        step: ``step(Hs, gs, lambda, lb, ub) -> ds`` on the Jacobi-scaled system; ``lb``,
            ``ub`` are the scaled step bounds (eq. 17; +-inf where unbounded).
        solver_name: Name recorded in the result.
        bounded: Whether the solver enforces the bounds (QP): parameters with
            ``lower == upper`` are then frozen and the iterates stay in the box.
        test: Optional test measurements for the test errors.
        max_iter: Maximum number of iterations (accepted or rejected steps).
        damping: Initial lambda (relative to the unit diagonal of the scaled H).
        ftol: Stop when an accepted step decreases the cost by less than ``ftol · cost``, or
            when the undamped (Gauss-Newton) model predicts less than that.
        xtol: Stop when ``||dx|| <= xtol (xtol + ||x||)`` over the estimated parameters.
        gtol: Stop when ``max_j |J_j^T W r| / (||J_j|| ||r||) <= gtol``.
        cost_tol: Stop when the cost is at most ``cost_tol``.
        verbose: 0 silent, 1 final report, 2 per-iteration table (printed).
        callback: ``callback(IntermediateResult)`` after every iteration; raising
            ``StopIteration`` stops cleanly.
        outlier_threshold: Distance [m] above which a configuration is reported as an
            outlier (default 3 robust sigmas).

    Returns:
        A :class:`CalibrationResult` (never raises on non-convergence).
    """
    _check_options(max_iter, damping, ftol, xtol, gtol, cost_tol, verbose)
    t_start = time.perf_counter()
    timers = {"kin": 0.0, "ne": 0.0, "step": 0.0}
    obs = problem.observations(data)
    test_obs = problem.observations(test) if test is not None else None
    names = problem.parameter_names
    N = len(names)
    with_rot = True
    kinds = problem.parameter_kinds
    lower, upper = problem.lower.copy(), problem.upper.copy()
    circle = _full_circle(problem)
    if bounded:
        lower[circle], upper[circle] = -np.inf, np.inf

    t0 = time.perf_counter()
    state = problem.initial_state(obs) if _start is None else _start
    timers["kin"] += time.perf_counter() - t0
    x0 = state.coordinates(with_rot)
    if bounded:
        additive = np.array([k in ("dh", "marker") for k in kinds])
        xp = _wrap_into(x0, problem.lower, problem.upper, circle | additive)
        xp = np.where(additive, np.clip(xp, lower, upper), xp)
        if np.any(xp != x0):
            moved = [names[j] for j in np.flatnonzero(xp != x0)]
            logger.info("initial values moved into the bounds: %s", ", ".join(moved))
            state = _set_additive(state, xp, problem)
            x0 = state.coordinates(with_rot)

    start_state = state  # a demotion may restart from here (see below)
    requested = problem.estimate.copy()
    free = requested.copy()
    if bounded:
        free &= ~(problem.lower == problem.upper)
    fcols = np.flatnonzero(free)

    # ---- robust loss state
    loss = problem.loss
    t0 = time.perf_counter()
    s_cur = problem.sq_norms(state, obs)
    timers["kin"] += time.perf_counter() - t0
    nfev = 1
    s_start = s_cur

    def scale_of(s: FloatArray) -> float:
        if problem.loss_scale is not None:
            return float(problem.loss_scale)
        med = float(np.median(np.sqrt(s))) if s.size else 0.0
        return max(3.0 * med, 1e-12)

    def cost_of(s: FloatArray, c: float) -> float:
        rho, _ = robust_rho(s, loss, c)
        return 0.5 * float(np.sum(rho))

    c_scale = scale_of(s_cur) if loss != "linear" else 1.0
    cost = cost_of(s_cur, c_scale)
    initial_cost = cost

    history: list[IterationRecord] = []
    status: int | None = None
    nit = njev = 0
    lam = float(damping)
    nu = 2.0
    optimality = float("nan")

    def evaluate(st: CalibrationState, s: FloatArray) -> Any:
        nonlocal njev
        ne = problem.normal_equations(st, obs, fcols, point_weights(s, c_scale))
        timers["kin"] += ne.kinematics_time
        timers["ne"] += ne.accumulate_time
        njev += 1
        return ne

    def preference(H: FloatArray) -> FloatArray:
        d = np.sqrt(np.clip(np.diag(H), 0.0, None))
        rng = (problem.upper - problem.lower)[fcols]
        big = np.isinf(rng) | circle[fcols]
        finite_inf = d * np.where(big, 0.0, rng)
        top = float(finite_inf.max()) if finite_inf.size and finite_inf.max() > 0 else 1.0
        pref = np.where(big, 10.0 * top, finite_inf)
        return np.maximum(pref, 1e-12 * top)

    def point_weights(s: FloatArray, c: float) -> FloatArray | None:
        if loss == "linear":
            return None
        _, drho = robust_rho(s, loss, c)
        return drho

    warm_note = ""
    ne_warm = None
    M = obs.n_samples
    if _start is None and loss == "linear" and M >= WARM_START_MIN and max_iter > 0:
        stride = math.ceil(M / WARM_START_SAMPLES)
        sub = data.subset(np.arange(0, M, stride))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the full-data run below reports what it finds
            pre = run_levenberg_marquardt(
                problem, sub, step=step, solver_name=solver_name, bounded=bounded,
                max_iter=max_iter, damping=damping, ftol=max(ftol, 1e-8), xtol=xtol,
                gtol=gtol, verbose=0, _start=state,
            )  # fmt: skip
        nfev += pre.nfev
        timers["kin"] += pre.timings.kinematics
        timers["ne"] += pre.timings.normal_equations
        timers["step"] += pre.timings.step
        if pre.status >= 0 and np.isfinite(pre.cost) and fcols.size:
            # the normal equations at the warm point also give its cost: keep them
            ne_try = evaluate(pre.state, s_cur)
            s_warm = ne_try.sq_norms
            nfev += 1
            if np.all(np.isfinite(s_warm)) and cost_of(s_warm, c_scale) < cost:
                state, s_cur, ne_warm = pre.state, s_warm, ne_try
                cost = cost_of(s_cur, c_scale)
                if pre.history:  # continue with the damping the subset reached (near Gauss-Newton)
                    lam = min(lam, max(pre.history[-1].damping, 1e-12))
                warm_note = f" (warm start: {pre.nit} iterations on {sub.n_samples} configurations)"
                logger.info(
                    "warm start on %d configurations: %d iterations", sub.n_samples, pre.nit
                )
        if verbose == 2 and warm_note:
            print(f"warm start on {sub.n_samples} of {M} configurations: {pre.nit} iterations")

    if not np.isfinite(cost):
        status = -3
    ne = None
    bp: BaseParameters | None = None
    if status is None and fcols.size:
        ne = ne_warm if ne_warm is not None else evaluate(state, s_cur)
        if not (np.all(np.isfinite(ne.H)) and np.all(np.isfinite(ne.g))):
            status = -3
    if ne is not None and status is None:
        bp = base_parameters(
            ne.H, [names[j] for j in fcols], normal=True, rank_tol=problem.rank_tol,
            preference=preference(ne.H),
        )  # fmt: skip
        if problem.identifiable_only:
            scols = fcols[bp.independent]
        else:
            scols = fcols
    else:
        scols = np.zeros(0, dtype=np.int64)
    spos = np.searchsorted(fcols, scols)  # positions of S inside F

    if status is None and scols.size == 0:
        status = 6

    if verbose == 2:
        print(
            f"{'iter':>5} {'cost':>14} {'trial cost':>14} {'lambda':>10} {'|step|':>10} {'ok':>3}"
        )
        print(f"{0:>5} {cost:>14.8g} {'':>14} {lam:>10.3g} {'':>10} {'':>3}")

    scales = parameter_scales(problem, circle)

    def obs_of(H: FloatArray) -> ObservabilityIndices:
        return observability_indices(H[np.ix_(spos, spos)], normal=True)

    last_obs = (
        obs_of(ne.H)
        if (ne is not None and bp is not None)
        else observability_indices(np.zeros((0, 0)), normal=True)
    )
    last_K = bp.K if bp is not None else None
    last_rank = bp.rank if bp is not None else 0
    last_exprs = bp.expressions if bp is not None else ()
    bp_final = bp

    held_by_noise: list[str] = []
    accepted = True  # the first trial is evaluated optimistically (see below)
    while status is None:
        assert ne is not None
        # columns that cannot move the residuals take no step (see scaled_system)
        Hs, gs, d = scaled_system(ne.H[np.ix_(spos, spos)], ne.g[spos], scales[scols])
        rnorm = math.sqrt(max(2.0 * cost, 0.0))
        optimality = float(np.max(np.abs(gs)) / rnorm) if rnorm > 0 else 0.0
        if cost <= cost_tol:
            status = 4
            break
        if optimality <= gtol:
            status = 1
            break
        t0 = time.perf_counter()
        gn = pinv_step(Hs, gs, 1e-12, gs, gs)
        timers["step"] += time.perf_counter() - t0
        if 0.5 * float(gs @ gn) <= ftol * cost * 0.5:
            status = 2
            break
        if nit >= max_iter:
            status = 0
            break
        x_cur = state.coordinates(with_rot)
        lb = np.full(scols.size, -np.inf)
        ub = np.full(scols.size, np.inf)
        if bounded:
            add = np.array([kinds[j] in ("dh", "marker") for j in scols])
            lb = np.where(add, lower[scols] - x_cur[scols], -np.inf) * d
            ub = np.where(add, upper[scols] - x_cur[scols], np.inf) * d
        t0 = time.perf_counter()
        ds = step(Hs, gs, lam, lb, ub)
        timers["step"] += time.perf_counter() - t0
        nit += 1
        dx = ds / d
        step_norm = float(np.linalg.norm(dx))
        pred = float(gs @ ds - 0.5 * ds @ (Hs @ ds))
        optimistic = accepted
        accepted = False
        trial_cost = float("nan")
        if np.all(np.isfinite(dx)):
            delta = np.zeros(N)
            delta[scols] = dx
            trial = state.retract(delta)
            if bounded:
                xt = trial.coordinates(with_rot)
                add_all = np.array([k in ("dh", "marker") for k in kinds])
                clipped = np.where(add_all, np.clip(xt, lower, upper), xt)
                if np.any(clipped != xt):
                    trial = _set_additive(trial, clipped, problem)
            ne_trial = None
            with np.errstate(all="ignore"):
                if loss == "linear" and optimistic:
                    # the last step was accepted, so this one most likely is too: form the
                    # normal equations at the trial point at once (their residual pass gives
                    # the trial cost), saving a separate forward pass per accepted step
                    ne_trial = evaluate(trial, s_cur)
                    s_trial = ne_trial.sq_norms
                else:
                    t0 = time.perf_counter()
                    s_trial = problem.sq_norms(trial, obs)
                    timers["kin"] += time.perf_counter() - t0
            nfev += 1
            trial_cost = cost_of(s_trial, c_scale) if np.all(np.isfinite(s_trial)) else np.nan
            if np.isfinite(trial_cost) and trial_cost < cost:
                accepted = True
        if accepted:
            actual = cost - trial_cost
            rho = actual / pred if pred > 0 else 0.0
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            x_norm = float(np.linalg.norm(x_cur[scols]))
            state = trial
            s_cur = s_trial
            old_cost = cost
            if loss != "linear":
                c_scale = scale_of(s_cur)
            cost = cost_of(s_cur, c_scale)
            ne = ne_trial if ne_trial is not None else evaluate(state, s_cur)
            if not (np.all(np.isfinite(ne.H)) and np.all(np.isfinite(ne.g))):
                status = -1
            else:
                fnames = [names[j] for j in fcols]
                pref = preference(ne.H)
                bp_it = base_parameters(
                    ne.H, fnames, normal=True, rank_tol=problem.rank_tol, preference=pref
                )
                demoted = np.zeros(0, dtype=np.int64)
                if problem.identifiable_only:
                    dof = max(ne.n_residuals - scols.size, 1)
                    sigma2 = 2.0 * ne.cost / dof
                    scols = update_subset(
                        ne.H, fcols, scols, bp_it, pref, sigma2, scales, problem.rank_tol
                    )
                    spos = np.searchsorted(fcols, scols)
                    # the cost the normal equations model (IRLS-weighted for robust losses)
                    pw = point_weights(s_cur, c_scale)
                    model_cost = 0.5 * float(np.sum(s_cur if pw is None else pw * s_cur))
                    left = model_minimum(
                        ne.H[np.ix_(spos, spos)], ne.g[spos], model_cost, scales[scols]
                    )
                    if left >= NOISE_LEVEL:
                        # the fit is at the noise level: hold the directions the noise decides,
                        # with the noise variance of the local model's minimum
                        n_weak = noise_dominated(
                            ne.H[np.ix_(spos, spos)], left * sigma2, scales[scols]
                        )
                        if 0 < n_weak < scols.size:
                            bp_w = base_parameters(
                                ne.H[np.ix_(spos, spos)], normal=True, preference=pref[spos],
                                rank=int(scols.size - n_weak),
                            )  # fmt: skip
                            demoted = scols[~bp_w.independent]
                            scols = scols[bp_w.independent]
                            spos = np.searchsorted(fcols, scols)
                            logger.info(
                                "%s: the noise decides %d direction(s); held at their initial "
                                "values: %s", solver_name, n_weak,
                                ", ".join(names[j] for j in demoted),
                            )  # fmt: skip
                            held_by_noise.extend(names[j] for j in demoted)
                            # the other parameters moved along the same directions to make up
                            # for the demoted ones: putting only those back can land far above
                            # the initial cost; restart from the initial point then
                            state = _reset_coordinates(state, x0, demoted, problem)
                            t0 = time.perf_counter()
                            s_cur = problem.sq_norms(state, obs)
                            timers["kin"] += time.perf_counter() - t0
                            nfev += 1
                            if not cost_of(s_cur, c_scale) <= cost_of(s_start, c_scale):
                                logger.info("%s: restarting from the initial point", solver_name)
                                state, s_cur = start_state, s_start
                            if loss != "linear":
                                c_scale = scale_of(s_cur)
                            cost = cost_of(s_cur, c_scale)
                            ne = evaluate(state, s_cur)
                            lam, nu = float(damping), 2.0
                            pref = preference(ne.H)
                            bp_it = base_parameters(
                                ne.H, fnames, normal=True, rank_tol=problem.rank_tol,
                                preference=pref,
                            )  # fmt: skip
                    if bp_it.rank != scols.size:
                        # describe the subset actually kept (the same held parameters)
                        bp_it = base_parameters(
                            ne.H, fnames, normal=True, preference=_favour(pref, spos),
                            rank=int(scols.size),
                        )  # fmt: skip
                bp_final = bp_it
                last_rank, last_K, last_exprs = bp_it.rank, bp_it.K, bp_it.expressions
                last_obs = obs_of(ne.H)
                if demoted.size:
                    pass  # the reset point is a new start: no convergence test yet
                elif actual <= ftol * old_cost:
                    status = 2
                elif step_norm <= xtol * (xtol + x_norm):
                    status = 3
        else:
            lam *= nu
            nu *= 2.0
            if lam > MAX_DAMPING:
                status = 5 if np.isfinite(trial_cost) or np.all(np.isfinite(dx)) else -1
        history.append(
            IterationRecord(
                iteration=nit,
                cost=cost,
                trial_cost=trial_cost,
                damping=lam,
                step_norm=step_norm,
                accepted=accepted,
                rank=last_rank,
                observability=last_obs,
                identification_matrix=last_K,
                base_parameters=last_exprs,
                elapsed=time.perf_counter() - t_start,
            )
        )
        if verbose == 2:
            print(
                f"{nit:>5} {cost:>14.8g} {trial_cost:>14.8g} {lam:>10.3g} {step_norm:>10.3g} "
                f"{'y' if accepted else 'n':>3}"
            )
        if callback is not None:
            try:
                callback(
                    IntermediateResult(
                        nit, state.coordinates(with_rot), cost, lam, step_norm, accepted
                    )
                )
            except StopIteration:
                status = -2 if status is None else status

    # ---- assemble the result
    assert status is not None
    _warn_held(problem, fcols, scols, bp_final, held_by_noise)
    x = state.coordinates(with_rot)
    if bounded and np.any(circle):
        xw = _wrap_into(x, problem.lower, problem.upper, circle)
        if np.any(xw != x):
            state = _set_additive(state, xw, problem)
            x = state.coordinates(with_rot)
    success = status in (1, 2, 3, 4, 5, 6)
    message = TERMINATION_MESSAGES[status] + warm_note
    estimated = np.zeros(N, dtype=bool)
    estimated[scols] = True
    std = np.full(N, np.nan)
    cov = np.zeros((scols.size, scols.size))
    if ne is not None and scols.size and status != -1:
        lin_cost = 0.5 * float(np.sum(s_cur))
        dof = max(ne.n_residuals - scols.size, 1)
        sd, cov = parameter_std(ne.H[np.ix_(spos, spos)], 2.0 * lin_cost / dof)
        std[scols] = sd
    identifiable = np.zeros(N, dtype=bool)
    if bp_final is not None:
        identifiable[fcols] = bp_final.identifiable
    active, notes = _bound_notes(problem, x, estimated, bounded, circle, solver_name)
    message += notes
    rows = _parameter_rows(problem, x0, x, std, estimated, identifiable)
    res_train = problem.residuals(state, obs)
    train_err = compute_errors(problem, state, obs, res_train)
    test_err = compute_errors(problem, state, test_obs) if test_obs is not None else None
    outliers, thr = find_outliers(problem, state, obs, outlier_threshold, res_train)
    total = time.perf_counter() - t_start
    base_final = bp_final if bp_final is not None else base_parameters(np.zeros((0, 0)), [])
    if bp_final is not None and len(base_final.names) != len(fcols):  # pragma: no cover
        base_final = base_parameters(np.zeros((0, 0)), [])
    result = CalibrationResult(
        x=x,
        x0=x0,
        success=success,
        status=status,
        message=message,
        nit=nit,
        nfev=nfev,
        njev=njev,
        cost=cost,
        initial_cost=initial_cost,
        optimality=optimality,
        active_mask=active,
        model=state.model,
        parameter_names=names,
        parameters=rows,
        std=std,
        covariance=cov,
        covariance_names=tuple(names[j] for j in scols),
        measurement_frame=state.frame,
        markers=tuple(state.marker_poses()),
        history=tuple(history),
        train_errors=train_err,
        test_errors=test_err,
        outliers=outliers,
        outlier_threshold=thr,
        rank=last_rank,
        base=base_final,
        observability=last_obs,
        solver=solver_name,
        timings=Timings(
            kinematics=timers["kin"],
            normal_equations=timers["ne"],
            step=timers["step"],
            bookkeeping=max(total - timers["kin"] - timers["ne"] - timers["step"], 0.0),
            total=total,
        ),
        problem=problem,
        state=state,
    )
    if verbose >= 1:
        print(result.summary() if verbose == 1 else f"{message} ({nit} iterations)")
    logger.debug("%s: %s after %d iterations, cost %.6g", solver_name, message, nit, cost)
    return result


def _warn_held(
    problem: CalibrationProblem,
    fcols: NDArray[np.int64],
    scols: NDArray[np.int64],
    bp_final: BaseParameters | None,
    held_by_noise: list[str],
) -> None:
    """The :class:`RankDeficientWarning` naming the parameters held (or estimated anyway)."""
    if bp_final is None:
        return
    names = problem.parameter_names
    held = [names[j] for j in fcols if j not in set(scols.tolist())]
    dependent = [names[j] for j in fcols[~bp_final.independent]]
    if problem.identifiable_only and held:
        noisy = (
            f" ({', '.join(held_by_noise)}: along directions the measurement noise decides, "
            f"standard deviation above {UNIDENTIFIED_FRACTION:g} of their range)"
            if held_by_noise
            else ""
        )
        warnings.warn(
            f"the data cannot identify {len(held)} of the {fcols.size} requested parameters "
            f"separately (rank {bp_final.rank}); held at their initial values: "
            f"{', '.join(held)}{noisy}",
            RankDeficientWarning,
            stacklevel=external_stacklevel(),
        )
    elif not problem.identifiable_only and dependent:
        warnings.warn(
            f"the data cannot identify {len(dependent)} of the {fcols.size} requested "
            f"parameters separately (rank {bp_final.rank}); estimated anyway "
            f"(identifiable_only=False), their values are arbitrary: {', '.join(dependent)}",
            RankDeficientWarning,
            stacklevel=external_stacklevel(),
        )


def _bound_notes(
    problem: CalibrationProblem,
    x: FloatArray,
    estimated: NDArray[np.bool_],
    bounded: bool,
    circle: NDArray[np.bool_],
    solver_name: str,
) -> tuple[NDArray[np.int64], str]:
    """Active-bound mask (N,) (-1 / 0 / +1) and the message notes on bounds."""
    names = problem.parameter_names
    N = len(names)
    message = ""
    active = np.zeros(N, dtype=np.int64)
    if bounded:
        tol = 1e-10 * np.maximum(1.0, np.abs(x))
        active[(x - problem.lower <= tol) & estimated] = -1
        active[(problem.upper - x <= tol) & estimated] = 1
    if bounded and problem.default_bounded is not None:
        on_default = [names[j] for j in np.flatnonzero((active != 0) & problem.default_bounded)]
        if on_default:
            logger.info("%s ended on default bounds: %s", solver_name, ", ".join(on_default))
            message += (
                f" Note: {', '.join(on_default)} ended on a default bound (nominal +- "
                f"{DEFAULT_LENGTH_BOUND} m / +- {DEFAULT_ANGLE_BOUND} rad); give explicit "
                "bounds if that limit is not intended."
            )
    if not bounded:
        outside = [
            names[j]
            for j in np.flatnonzero(estimated)
            if not problem.lower[j] - 1e-12 <= x[j] <= problem.upper[j] + 1e-12 and not circle[j]
        ]
        if outside:
            message += f" Note: {solver_name} ignores bounds; outside them: {', '.join(outside)}."
    return active, message


def _parameter_rows(
    problem: CalibrationProblem,
    x0: FloatArray,
    x: FloatArray,
    std: FloatArray,
    estimated: NDArray[np.bool_],
    identifiable: NDArray[np.bool_],
) -> tuple[ParameterRow, ...]:
    """The per-parameter table of the result."""
    names = problem.parameter_names
    N = len(names)
    joints = problem.parameter_joints
    return tuple(
        ParameterRow(
            name=names[j],
            joint=joints[j],
            initial=float(x0[j]),
            final=float(x[j]),
            std=float(std[j]),
            estimated=bool(estimated[j]),
            identifiable=bool(identifiable[j]),
            lower=float(problem.lower[j]),
            upper=float(problem.upper[j]),
        )
        for j in range(N)
    )


__all__ = ["StepFunction", "external_stacklevel", "run_levenberg_marquardt"]

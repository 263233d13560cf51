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
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.analysis import (
    BaseParameters,
    ObservabilityIndices,
    base_parameters,
    observability_indices,
    parameter_std,
)
from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.problem import CalibrationProblem, CalibrationState, robust_rho
from kalibrot_pin.results import (
    TERMINATION_MESSAGES,
    CalibrationResult,
    IntermediateResult,
    IterationRecord,
    Timings,
    compute_errors,
    evaluation_setup,
    find_outliers,
)
from kalibrot_pin.solvers._step import pinv_step, scaled_system
from kalibrot_pin.solvers._subset import (
    NOISE_LEVEL,
    favour,
    model_minimum,
    noise_dominated,
    parameter_scales,
    update_subset,
)
from kalibrot_pin.solvers._support import (
    bound_notes,
    full_circle,
    parameter_rows,
    reset_coordinates,
    set_additive,
    warn_held,
    wrap_into,
)
from kalibrot_pin.solvers._threads import blas_single_threaded
from kalibrot_pin.solvers.options import SolverOptions

FloatArray = NDArray[np.float64]
StepFunction = Callable[[FloatArray, FloatArray, float, FloatArray, FloatArray], FloatArray]
logger = logging.getLogger(__name__)
PROGRESS_LOGGER = "kalibrot_pin.solvers.progress"
"""Name of the logger of the ``verbose`` output (the final report, the per-iteration table).

The library never prints: with ``verbose`` 1 or 2 these lines are logged at INFO on this
logger (``logging.basicConfig(level=logging.INFO)`` shows them); ``kalibrot-pin calibrate
--verbose N`` prints them on stdout."""
progress = logging.getLogger(PROGRESS_LOGGER)


MAX_DAMPING = 1e16
WARM_START_MIN = 16_384
"""Configurations from which the iterations start on a subset (coarse to fine)."""
WARM_START_SAMPLES = 4_096
"""Size of that subset (every k-th configuration)."""


@dataclasses.dataclass(frozen=True)
class _Options(SolverOptions):
    """The options of one run: the solver's options and its step.

    See :func:`run_levenberg_marquardt`.
    """

    step: StepFunction = pinv_step
    solver_name: str = "pinv"
    bounded: bool = False


class _Run:
    """One Levenberg-Marquardt run: the fixed context and the state the iterations change.

    The phases are methods: :meth:`warm_start` (coarse to fine), :meth:`start` (normal
    equations and identifiable subset at the starting point), :meth:`iterate` (the loop;
    :meth:`_trial` evaluates a step, :meth:`_accept` updates the subset after an accepted
    one) and :meth:`result`.
    """

    def __init__(
        self,
        problem: CalibrationProblem,
        data: MeasurementSet,
        test: MeasurementSet | None,
        opts: _Options,
        start: CalibrationState | None,
    ) -> None:
        self.t_start = time.perf_counter()
        self.timers = {"kin": 0.0, "ne": 0.0, "step": 0.0}
        self.problem, self.data, self.opts = problem, data, opts
        self.obs = problem.observations(data)
        # the held-out set is checked now (before any work) and evaluated at the end
        self.test = test
        if test is not None:
            evaluation_setup(problem, problem.initial, test)
        self.names = problem.parameter_names
        self.additive = problem.layout.additive
        self.lower, self.upper = problem.lower.copy(), problem.upper.copy()
        self.circle = full_circle(problem)
        if opts.bounded:
            self.lower[self.circle], self.upper[self.circle] = -np.inf, np.inf
        self.given_start = start is not None

        t0 = time.perf_counter()
        state = problem.initial_state(self.obs) if start is None else start
        self.timers["kin"] += time.perf_counter() - t0
        x0 = state.coordinates()
        if opts.bounded:
            additive = self.additive
            xp = wrap_into(x0, problem.lower, problem.upper, self.circle | additive)
            xp = np.where(additive, np.clip(xp, self.lower, self.upper), xp)
            if np.any(xp != x0):
                moved = [self.names[j] for j in np.flatnonzero(xp != x0)]
                logger.info("initial values moved into the bounds: %s", ", ".join(moved))
                state = set_additive(state, xp, problem)
                x0 = state.coordinates()
        self.state, self.x0 = state, x0
        self.start_state = state  # a demotion may restart from here (see _accept)
        free = problem.estimate.copy()
        if opts.bounded:
            free &= ~(problem.lower == problem.upper)
        self.fcols = np.flatnonzero(free)

        t0 = time.perf_counter()
        self.s_cur = problem.sq_norms(state, self.obs)
        self.timers["kin"] += time.perf_counter() - t0
        self.nfev = 1
        self.s_start = self.s_cur
        if problem.loss != "linear":
            from scipy.stats import chi2

            dofs = problem.sample_dofs(self.obs)
            self.chi2_median = chi2.median(np.maximum(dofs, 1))
            self.chi2_95 = chi2.ppf(0.95, np.maximum(dofs, 1))
        self.c_scale = self.scale_of(self.s_cur) if problem.loss != "linear" else 1.0
        self.cost = self.cost_of(self.s_cur)
        self.initial_cost = self.cost

        self.history: list[IterationRecord] = []
        self.status: int | None = None
        self.nit = self.njev = 0
        self.lam = float(opts.damping)
        self.nu = 2.0
        self.optimality = float("nan")
        self.warm_note = ""
        self.ne: Any = None
        self.scols = np.zeros(0, dtype=np.int64)
        self.spos = np.zeros(0, dtype=np.int64)
        self.scales = parameter_scales(problem, self.circle)
        self.bp_final: BaseParameters | None = None
        self.last_rank = 0
        self.last_K: FloatArray | None = None
        self.last_exprs: tuple[str, ...] = ()
        self.last_obs = observability_indices(np.zeros((0, 0)), normal=True)
        self.held_by_noise: list[str] = []

    # ------------------------------------------------------------------ helpers
    def scale_of(self, s: FloatArray) -> Any:
        """Robust loss scale: the given one, or per sample from a robust noise level.

        Automatic: the noise variance per row ``sigma^2`` is the median over samples of
        ``s_m / median(chi^2_k)`` (``k`` the sample's rows; a median, so that outliers
        below half the samples do not move it), and sample ``m``'s scale is
        ``sqrt(chi^2_k(0.95) sigma^2)``: a clean sample exceeds it with probability 5 %.
        """
        if self.problem.loss_scale is not None:
            return float(self.problem.loss_scale)
        if not s.size:
            return 1e-12
        sigma2 = float(np.median(s / self.chi2_median))
        return np.maximum(np.sqrt(self.chi2_95 * sigma2), 1e-12)

    def cost_of(self, s: FloatArray) -> float:
        """``0.5 sum rho(s_m)`` at the current loss scale."""
        rho, _ = robust_rho(s, self.problem.loss, self.c_scale)
        return 0.5 * float(np.sum(rho))

    def point_weights(self, s: FloatArray) -> FloatArray | None:
        """IRLS weights ``rho'(s_m)`` (None for the linear loss)."""
        if self.problem.loss == "linear":
            return None
        _, drho = robust_rho(s, self.problem.loss, self.c_scale)
        return drho

    def evaluate(self, st: CalibrationState, s: FloatArray) -> Any:
        """Normal equations over the free columns at ``st`` (``s``: its squared norms)."""
        ne = self.problem.normal_equations(st, self.obs, self.fcols, self.point_weights(s))
        self.timers["kin"] += ne.kinematics_time
        self.timers["ne"] += ne.accumulate_time
        self.njev += 1
        return ne

    def sq_norms(self, st: CalibrationState) -> FloatArray:
        """Squared residual norms at ``st`` (one forward pass)."""
        t0 = time.perf_counter()
        s = self.problem.sq_norms(st, self.obs)
        self.timers["kin"] += time.perf_counter() - t0
        self.nfev += 1
        return s

    def preference(self, H: FloatArray) -> FloatArray:
        """Pivoting preference: column norm times bound width (unbounded ones first)."""
        d = np.sqrt(np.clip(np.diag(H), 0.0, None))
        rng = (self.problem.upper - self.problem.lower)[self.fcols]
        big = np.isinf(rng) | self.circle[self.fcols]
        finite_inf = d * np.where(big, 0.0, rng)
        top = float(finite_inf.max()) if finite_inf.size and finite_inf.max() > 0 else 1.0
        pref = np.where(big, 10.0 * top, finite_inf)
        return np.maximum(pref, 1e-12 * top)

    def base(self, H: FloatArray, **kw: Any) -> BaseParameters:
        """Base parameters of ``H`` over the free columns."""
        return base_parameters(H, [self.names[j] for j in self.fcols], normal=True, **kw)

    # ------------------------------------------------------------------ phases
    def warm_start(self) -> None:
        """Iterate first on a strided subset when the data are large (coarse to fine)."""
        M = self.obs.n_samples
        if not self._warm_start_applies(M):
            return
        stride = math.ceil(M / WARM_START_SAMPLES)
        sub = self.data.subset(np.arange(0, M, stride))
        pre = self._warm_run(sub)
        if pre.status >= 0 and np.isfinite(pre.cost) and self.fcols.size:
            self._adopt_warm(pre, sub)
        if self.opts.verbose == 2 and self.warm_note:
            progress.info(
                "warm start on %d of %d configurations: %d iterations", sub.n_samples, M, pre.nit
            )

    def _warm_start_applies(self, M: int) -> bool:
        """Whether the run starts on a subset: no given start, linear loss, large data."""
        if self.given_start or self.problem.loss != "linear" or M < WARM_START_MIN:
            return False
        return self.opts.max_iter > 0

    def _warm_run(self, sub: MeasurementSet) -> CalibrationResult:
        """The run on the subset ``sub`` (its warnings silenced); its costs are counted."""
        opts = self.opts
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the full-data run below reports what it finds
            pre = run_levenberg_marquardt(
                self.problem, sub, step=opts.step, solver_name=opts.solver_name,
                bounded=opts.bounded, _start=self.state,
                options=SolverOptions(
                    max_iter=opts.max_iter, damping=opts.damping, ftol=max(opts.ftol, 1e-8),
                    xtol=opts.xtol, gtol=opts.gtol,
                ),
            )  # fmt: skip
        self.nfev += pre.nfev
        self.timers["kin"] += pre.timings.kinematics
        self.timers["ne"] += pre.timings.normal_equations
        self.timers["step"] += pre.timings.step
        return pre

    def _adopt_warm(self, pre: CalibrationResult, sub: MeasurementSet) -> None:
        """Start from the subset's point if it has a lower cost on the full data."""
        # the normal equations at the warm point also give its cost: keep them
        ne_try = self.evaluate(pre.state, self.s_cur)
        s_warm = ne_try.sq_norms
        self.nfev += 1
        if not (np.all(np.isfinite(s_warm)) and self.cost_of(s_warm) < self.cost):
            return
        self.state, self.s_cur, self.ne = pre.state, s_warm, ne_try
        self.cost = self.cost_of(self.s_cur)
        if pre.history:  # continue with the damping the subset reached (near Gauss-Newton)
            self.lam = min(self.lam, max(pre.history[-1].damping, 1e-12))
        self.warm_note = f" (warm start: {pre.nit} iterations on {sub.n_samples} configurations)"
        logger.info("warm start on %d configurations: %d iterations", sub.n_samples, pre.nit)

    def start(self) -> None:
        """Normal equations and the identifiable subset at the starting point."""
        if not np.isfinite(self.cost):
            self.status = -3
        bp = self._start_subset()
        self.spos = np.searchsorted(self.fcols, self.scols)  # positions of S inside F
        if self.status is None and self.scols.size == 0:
            self.status = 6
        if self.opts.verbose == 2:
            progress.info(
                "%s",
                f"{'iter':>5} {'cost':>14} {'trial cost':>14} {'lambda':>10} {'|step|':>10} "
                f"{'ok':>3}",
            )
            progress.info(
                "%s", f"{0:>5} {self.cost:>14.8g} {'':>14} {self.lam:>10.3g} {'':>10} {'':>3}"
            )
        if self.ne is not None and bp is not None:
            self.last_obs = self.obs_of(self.ne.H)
            self.last_K, self.last_rank, self.last_exprs = bp.K, bp.rank, bp.expressions
        self.bp_final = bp

    def _start_subset(self) -> BaseParameters | None:
        """The normal equations at the start and their base parameters (sets :attr:`scols`).

        None (and no subset) when nothing is free or the start is not finite (status -3).
        """
        if self.status is not None or not self.fcols.size:
            self.ne = None
            return None
        if self.ne is None:
            self.ne = self.evaluate(self.state, self.s_cur)
        if not (np.all(np.isfinite(self.ne.H)) and np.all(np.isfinite(self.ne.g))):
            self.status = -3
            return None
        problem = self.problem
        bp = self.base(self.ne.H, rank_tol=problem.rank_tol, preference=self.preference(self.ne.H))
        self.scols = self.fcols[bp.independent] if problem.identifiable_only else self.fcols
        if self.warm_note and self._hold_dropped(self.fcols).size:
            # the subset of the warm point holds some the warm start had estimated: they are
            # back at their initial values; describe the subset kept at the new point
            spos = np.searchsorted(self.fcols, self.scols)
            pref = favour(self.preference(self.ne.H), spos)
            bp = self.base(self.ne.H, preference=pref, rank=int(self.scols.size))
        return bp

    def _data_rank(
        self, H: FloatArray, state: CalibrationState, scols: NDArray[np.int64], spos: Any
    ) -> tuple[int, tuple[str, ...]]:
        """The data's rank of the estimated parameters, and those only a prior determines.

        The rows of a regulariser (a prior) are left out of the normal matrix ``H``.
        """
        reg = _constraint_normal(self.problem, state, self.obs, scols, "regularizer")
        pref = self.preference(self.ne.H)[spos]
        bp = base_parameters(
            H - reg.weighted, normal=True, rank_tol=self.problem.rank_tol, preference=pref
        )
        return bp.rank, tuple(self.names[j] for j in scols[~bp.independent])

    def obs_of(self, H: FloatArray) -> ObservabilityIndices:
        """Observability indices of ``H`` on the estimated subset."""
        return observability_indices(H[np.ix_(self.spos, self.spos)], normal=True)

    def iterate(self) -> None:
        """The Levenberg-Marquardt loop, until a stopping test sets :attr:`status`."""
        opts = self.opts
        accepted = True  # the first trial is evaluated optimistically (see _trial)
        while self.status is None:
            ne = self.ne
            assert ne is not None
            # columns that cannot move the residuals take no step (see scaled_system)
            Hs, gs, d = scaled_system(
                ne.H[np.ix_(self.spos, self.spos)], ne.g[self.spos], self.scales[self.scols]
            )
            if self._stopped(Hs, gs):
                break
            x_cur = self.state.coordinates()
            lb, ub = self._step_bounds(d, x_cur)
            t0 = time.perf_counter()
            ds = opts.step(Hs, gs, self.lam, lb, ub)
            self.timers["step"] += time.perf_counter() - t0
            self.nit += 1
            dx = ds / d
            step_norm = float(np.linalg.norm(dx))
            pred = float(gs @ ds - 0.5 * ds @ (Hs @ ds))
            trial, s_trial, ne_trial, trial_cost = self._trial(dx, optimistic=accepted)
            accepted = bool(np.isfinite(trial_cost) and trial_cost < self.cost)
            if accepted:
                assert trial is not None and s_trial is not None
                actual = self.cost - trial_cost
                rho = actual / pred if pred > 0 else 0.0
                self.lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                self.nu = 2.0
                x_norm = float(np.linalg.norm(x_cur[self.scols]))
                self._accept(trial, s_trial, ne_trial, actual, step_norm, x_norm)
            else:
                self._reject(trial_cost, dx)
            self._record(trial_cost, step_norm, accepted)

    def _stopped(self, Hs: FloatArray, gs: FloatArray) -> bool:
        """The stopping tests before a step (sets :attr:`optimality` and :attr:`status`).

        In order: the cost (``cost_tol``), the gradient (``gtol``), the decrease the
        Gauss-Newton model predicts (``ftol``), the iteration count (``max_iter``).
        """
        opts = self.opts
        rnorm = math.sqrt(max(2.0 * self.cost, 0.0))
        self.optimality = float(np.max(np.abs(gs)) / rnorm) if rnorm > 0 else 0.0
        if self.cost <= opts.cost_tol:
            self.status = 4
        elif self.optimality <= opts.gtol:
            self.status = 1
        elif self._model_decrease(Hs, gs) <= opts.ftol * self.cost * 0.5:
            self.status = 2
        elif self.nit >= opts.max_iter:
            self.status = 0
        return self.status is not None

    def _model_decrease(self, Hs: FloatArray, gs: FloatArray) -> float:
        """The decrease ``0.5 gs^T ds`` of the (nearly) undamped Gauss-Newton step."""
        t0 = time.perf_counter()
        gn = pinv_step(Hs, gs, 1e-12, gs, gs)
        self.timers["step"] += time.perf_counter() - t0
        return 0.5 * float(gs @ gn)

    def _step_bounds(self, d: FloatArray, x_cur: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The scaled step bounds (S,) of the estimated parameters (+-inf where unbounded)."""
        scols = self.scols
        if not self.opts.bounded:
            return np.full(scols.size, -np.inf), np.full(scols.size, np.inf)
        add = self.additive[scols]
        lb = np.where(add, self.lower[scols] - x_cur[scols], -np.inf) * d
        ub = np.where(add, self.upper[scols] - x_cur[scols], np.inf) * d
        return lb, ub

    def _reject(self, trial_cost: float, dx: FloatArray) -> None:
        """A rejected step: more damping; stop (status 5, or -1 if not finite) past the limit."""
        self.lam *= self.nu
        self.nu *= 2.0
        if self.lam > MAX_DAMPING:
            finite = np.isfinite(trial_cost) or np.all(np.isfinite(dx))
            self.status = 5 if finite else -1

    def _trial(
        self, dx: FloatArray, optimistic: bool
    ) -> tuple[CalibrationState | None, FloatArray | None, Any, float]:
        """The trial point of step ``dx``, its squared norms, normal equations, cost.

        After an accepted step the next one most likely is accepted too (``optimistic``):
        the normal equations are then formed at the trial point at once (their residual
        pass gives the trial cost), saving a separate forward pass per accepted step.
        """
        if not np.all(np.isfinite(dx)):
            return None, None, None, float("nan")
        problem = self.problem
        delta = np.zeros(len(self.names))
        delta[self.scols] = dx
        trial = self.state.retract(delta)
        if self.opts.bounded:
            xt = trial.coordinates()
            clipped = np.where(self.additive, np.clip(xt, self.lower, self.upper), xt)
            if np.any(clipped != xt):
                trial = set_additive(trial, clipped, problem)
        ne_trial = None
        with np.errstate(all="ignore"):
            if problem.loss == "linear" and optimistic:
                ne_trial = self.evaluate(trial, self.s_cur)
                s_trial = ne_trial.sq_norms
                self.nfev += 1
            else:
                s_trial = self.sq_norms(trial)
        trial_cost = self.cost_of(s_trial) if np.all(np.isfinite(s_trial)) else float("nan")
        return trial, s_trial, ne_trial, trial_cost

    def _accept(
        self,
        trial: CalibrationState,
        s_trial: FloatArray,
        ne_trial: Any,
        actual: float,
        step_norm: float,
        x_norm: float,
    ) -> None:
        """Move to the accepted trial point; update the subset; test convergence."""
        problem, opts = self.problem, self.opts
        self.state, self.s_cur = trial, s_trial
        old_cost = self.cost
        if problem.loss != "linear":
            self.c_scale = self.scale_of(self.s_cur)
        self.cost = self.cost_of(self.s_cur)
        ne = ne_trial if ne_trial is not None else self.evaluate(self.state, self.s_cur)
        self.ne = ne
        if not (np.all(np.isfinite(ne.H)) and np.all(np.isfinite(ne.g))):
            self.status = -1
            return
        demoted = self._reselect(ne)
        if demoted.size:
            pass  # the reset point is a new start: no convergence test yet
        elif actual <= opts.ftol * old_cost:
            self.status = 2
        elif step_norm <= opts.xtol * (opts.xtol + x_norm):
            self.status = 3

    def _reselect(self, ne: Any) -> NDArray[np.int64]:
        """The base parameters and the estimated subset at the new point ``ne``.

        Returns the columns demoted to their initial values (empty when none).
        """
        problem = self.problem
        pref = self.preference(ne.H)
        bp_it = self.base(ne.H, rank_tol=problem.rank_tol, preference=pref)
        demoted = np.zeros(0, dtype=np.int64)
        if problem.identifiable_only:
            bp_it, demoted = self._update_subset(ne, pref, bp_it)
        self.bp_final = bp_it
        self.last_rank, self.last_K, self.last_exprs = bp_it.rank, bp_it.K, bp_it.expressions
        self.last_obs = self.obs_of(self.ne.H)
        return demoted

    def _update_subset(
        self, ne: Any, pref: FloatArray, bp_it: BaseParameters
    ) -> tuple[BaseParameters, NDArray[np.int64]]:
        """The estimated subset with hysteresis, then the noise-decided directions held.

        Returns the base parameters describing the subset kept, and the demoted columns.
        """
        problem = self.problem
        dof = max(ne.n_residuals - self.scols.size, 1)
        sigma2 = 2.0 * ne.cost / dof
        before = self.scols
        self.scols = update_subset(
            ne.H, self.fcols, self.scols, bp_it, pref, sigma2, self.scales, problem.rank_tol
        )
        self.spos = np.searchsorted(self.fcols, self.scols)
        demoted = self._hold_dropped(before)
        if not demoted.size:
            demoted = self._hold_noise_directions(pref, sigma2)
        if demoted.size:
            ne = self.ne
            pref = self.preference(ne.H)
            bp_it = self.base(ne.H, rank_tol=problem.rank_tol, preference=pref)
        if bp_it.rank != self.scols.size:
            # describe the subset actually kept (the same held parameters)
            bp_it = self.base(ne.H, preference=favour(pref, self.spos), rank=int(self.scols.size))
        return bp_it, demoted

    def _hold_noise_directions(self, pref: FloatArray, sigma2: float) -> NDArray[np.int64]:
        """Hold the directions the noise decides, once the fit is at the noise level.

        The fit is at the noise level when the Gauss-Newton model's minimum is at least
        :data:`NOISE_LEVEL` of the cost; the noise variance is then that of the model's
        minimum. The demoted parameters go back to their initial values; if that lands above
        the initial cost (the others had moved with them), the run restarts from the
        initial point. Returns the demoted columns (empty when nothing changed).
        """
        ne = self.ne
        spos, scols = self.spos, self.scols
        # the cost the normal equations model (IRLS-weighted for robust losses)
        pw = self.point_weights(self.s_cur)
        model_cost = 0.5 * float(np.sum(self.s_cur if pw is None else pw * self.s_cur))
        H_s = ne.H[np.ix_(spos, spos)]
        left = model_minimum(H_s, ne.g[spos], model_cost, self.scales[scols])
        if left < NOISE_LEVEL:
            return np.zeros(0, dtype=np.int64)
        n_weak = noise_dominated(H_s, left * sigma2, self.scales[scols])
        if not 0 < n_weak < scols.size:
            return np.zeros(0, dtype=np.int64)
        bp_w = base_parameters(
            H_s, normal=True, preference=pref[spos], rank=int(scols.size - n_weak)
        )
        demoted = scols[~bp_w.independent]
        self.scols = scols[bp_w.independent]
        self.spos = np.searchsorted(self.fcols, self.scols)
        names = self.names
        logger.info(
            "%s: the noise decides %d direction(s); held at their initial values: %s",
            self.opts.solver_name, n_weak, ", ".join(names[j] for j in demoted),
        )  # fmt: skip
        self.held_by_noise.extend(names[j] for j in demoted)
        self._back_to_initial(demoted)
        return demoted

    def _hold_dropped(self, before: NDArray[np.int64]) -> NDArray[np.int64]:
        """Put the columns ``before`` had and the subset lost back to their initial values.

        A member leaves the subset when it stops being identifiable or is found not
        determined at a rank increase (see :func:`update_subset`), typically because an
        estimate reached an exact geometry (a plane estimate levelled out, a marker reached
        an axis) after the member had moved along the near-dependence; after a warm start,
        the subset at the warm point may hold a parameter the warm start estimated. A
        parameter not estimated is reported held at its initial value, so it goes back
        there (the others re-fit without it; see :meth:`_back_to_initial`). Returns the
        columns put back (empty when none of the lost ones had moved: nothing changes).
        """
        lost = np.setdiff1d(before, self.scols)
        if not lost.size:
            return lost
        x = self.state.coordinates()
        if np.all(x[lost] == self.x0[lost]):
            return np.zeros(0, dtype=np.int64)
        logger.info(
            "%s: not estimated any more, back to their initial values: %s",
            self.opts.solver_name, ", ".join(self.names[j] for j in lost),
        )  # fmt: skip
        self._back_to_initial(lost)
        return lost

    def _back_to_initial(self, columns: NDArray[np.int64]) -> None:
        """Reset ``columns`` to their initial values; a new start for the iterations.

        If that lands above the initial cost (the others had moved with them), the run
        restarts from the initial point. The normal equations are formed at the new point
        and the damping starts afresh.
        """
        problem = self.problem
        state = reset_coordinates(self.state, self.x0, columns, problem)
        s = self.sq_norms(state)
        if not self.cost_of(s) <= self.cost_of(self.s_start):
            logger.info("%s: restarting from the initial point", self.opts.solver_name)
            state, s = self.start_state, self.s_start
        self.state, self.s_cur = state, s
        if problem.loss != "linear":
            self.c_scale = self.scale_of(self.s_cur)
        self.cost = self.cost_of(self.s_cur)
        self.ne = self.evaluate(self.state, self.s_cur)
        self.lam, self.nu = float(self.opts.damping), 2.0

    def _record(self, trial_cost: float, step_norm: float, accepted: bool) -> None:
        """History, the verbose table row and the callback of one iteration."""
        self.history.append(
            IterationRecord(
                iteration=self.nit,
                cost=self.cost,
                trial_cost=trial_cost,
                damping=self.lam,
                step_norm=step_norm,
                accepted=accepted,
                rank=self.last_rank,
                observability=self.last_obs,
                identification_matrix=self.last_K,
                base_parameters=self.last_exprs,
                elapsed=time.perf_counter() - self.t_start,
            )
        )
        if self.opts.verbose == 2:
            progress.info(
                "%s",
                f"{self.nit:>5} {self.cost:>14.8g} {trial_cost:>14.8g} {self.lam:>10.3g} "
                f"{step_norm:>10.3g} {'y' if accepted else 'n':>3}",
            )
        if self.opts.callback is not None:
            try:
                self.opts.callback(
                    IntermediateResult(
                        self.nit, self.state.coordinates(), self.cost, self.lam, step_norm,
                        accepted,
                    )
                )  # fmt: skip
            except StopIteration:
                self.status = -2 if self.status is None else self.status

    def result(self) -> CalibrationResult:
        """The :class:`CalibrationResult` of the finished run (and the warnings)."""
        problem, opts = self.problem, self.opts
        status = self.status
        assert status is not None
        names, N = self.names, len(self.names)
        scols = self.scols
        warn_held(problem, self.fcols, scols, self.bp_final, self.held_by_noise)
        state, x = self._final_state()
        estimated = np.zeros(N, dtype=bool)
        estimated[scols] = True
        std, cov, rank, prior_only = self._uncertainty(state, status)
        active, notes = bound_notes(
            problem, x, estimated, opts.bounded, self.circle, opts.solver_name
        )
        message = TERMINATION_MESSAGES[status] + self.warm_note + notes
        train_err, test_err, outliers, thr = self._errors(state)
        result = CalibrationResult(
            x=x,
            x0=self.x0,
            success=status in (1, 2, 3, 4, 5, 6),
            status=status,
            message=message,
            nit=self.nit,
            nfev=self.nfev,
            njev=self.njev,
            cost=self.cost,
            initial_cost=self.initial_cost,
            optimality=self.optimality,
            active_mask=active,
            model=state.model,
            parameter_names=names,
            parameters=parameter_rows(problem, self.x0, x, std, estimated, self._identifiable()),
            std=std,
            covariance=cov,
            covariance_names=tuple(names[j] for j in scols),
            measurement_frame=problem.frame_of(state),
            markers=tuple(state.marker_poses()),
            history=tuple(self.history),
            train_errors=train_err,
            test_errors=test_err,
            outliers=outliers,
            outlier_threshold=thr,
            rank=rank,
            prior_determined=prior_only,
            base=self._base_final(),
            observability=self.last_obs,
            solver=opts.solver_name,
            timings=self._timings(),
            problem=problem,
            state=state,
            loss_scale=self._loss_scale(),
        )
        self._report(result, message)
        return result

    def _final_state(self) -> tuple[CalibrationState, FloatArray]:
        """The final state and its coordinates (full-turn angles wrapped into their bounds)."""
        problem, state = self.problem, self.state
        x = state.coordinates()
        if self.opts.bounded and np.any(self.circle):
            xw = wrap_into(x, problem.lower, problem.upper, self.circle)
            if np.any(xw != x):
                state = set_additive(state, xw, problem)
                x = state.coordinates()
        return state, x

    def _uncertainty(
        self, state: CalibrationState, status: int
    ) -> tuple[FloatArray, FloatArray, int, tuple[str, ...]]:
        """Standard deviations (N,), covariance (S, S), the data's rank, prior-only names.

        The covariance of the estimated steps mapped onto the reported coordinates
        (rotation vectors); NaN standard deviations for the parameters not estimated.
        """
        problem, scols, spos, ne = self.problem, self.scols, self.spos, self.ne
        std = np.full(len(self.names), np.nan)
        cov = np.zeros((scols.size, scols.size))
        rank, prior_only = self.last_rank, tuple[str, ...]()
        if ne is None or not scols.size or status == -1:
            return std, cov, rank, prior_only
        H = ne.H[np.ix_(spos, spos)]
        known = _constraint_normal(problem, state, self.obs, scols, "known_noise")
        cov_local = _covariance(H, known, float(np.sum(self.s_cur)), ne.n_residuals)
        # the steps' covariance mapped onto the reported coordinates (rotation vectors)
        A = problem.layout.coordinate_jacobian(state)[np.ix_(scols, scols)]
        cov = A @ cov_local @ A.T
        std[scols] = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        if any(m.regularizer for m in problem.measurements):
            rank, prior_only = self._data_rank(H, state, scols, spos)
        return std, cov, rank, prior_only

    def _identifiable(self) -> NDArray[np.bool_]:
        """Which parameters (N,) the final base parameters identify."""
        identifiable = np.zeros(len(self.names), dtype=bool)
        if self.bp_final is not None:
            identifiable[self.fcols] = self.bp_final.identifiable
        return identifiable

    def _errors(self, state: CalibrationState) -> tuple[Any, Any, Any, Any]:
        """Training errors, held-out errors (or None), outliers and their threshold."""
        problem, obs = self.problem, self.obs
        res_train = problem.residuals(state, obs) if problem.sensor is not None else None
        train_err = compute_errors(problem, state, obs, res_train)
        test_err = (
            compute_errors(*evaluation_setup(problem, state, self.test))
            if self.test is not None
            else None
        )
        outliers, thr = find_outliers(problem, state, obs, self.opts.outlier_threshold, res_train)
        return train_err, test_err, outliers, thr

    def _timings(self) -> Timings:
        """The run's time so far, by phase [s]."""
        timers = self.timers
        total = time.perf_counter() - self.t_start
        return Timings(
            kinematics=timers["kin"],
            normal_equations=timers["ne"],
            step=timers["step"],
            bookkeeping=max(total - timers["kin"] - timers["ne"] - timers["step"], 0.0),
            total=total,
        )

    def _base_final(self) -> BaseParameters:
        """The final base parameters over the free columns (empty when there are none)."""
        base_final = self.bp_final
        if base_final is None or len(base_final.names) != len(self.fcols):
            base_final = base_parameters(np.zeros((0, 0)), [])
        return base_final

    def _loss_scale(self) -> float | None:
        """The robust loss scale (median over samples; None for the linear loss)."""
        if self.problem.loss == "linear":
            return None
        return float(np.median(np.broadcast_to(self.c_scale, self.s_cur.shape)))

    def _report(self, result: CalibrationResult, message: str) -> None:
        """The verbose report (final summary or one line) and the debug log line."""
        opts = self.opts
        if opts.verbose >= 1:
            progress.info(
                "%s",
                result.summary() if opts.verbose == 1 else f"{message} ({self.nit} iterations)",
            )
        logger.debug(
            "%s: %s after %d iterations, cost %.6g", opts.solver_name, message, self.nit,
            self.cost,
        )  # fmt: skip


@dataclasses.dataclass(frozen=True)
class _Constraints:
    """Normal matrices of some constraint models over some columns: weighted and unit."""

    weighted: FloatArray  # J^T W J
    unit: FloatArray  # J^T J: the rows are normalised by their given accuracy
    cost: float  # 0.5 sum w r^2
    rows: int  # rows with a non-zero weight


def _constraint_normal(
    problem: CalibrationProblem,
    state: CalibrationState,
    obs: Any,
    cols: NDArray[np.int64],
    flag: str,
) -> _Constraints:
    """The constraint models (no data row) whose class attribute ``flag`` is set."""
    n = cols.size
    Hw, Hu = np.zeros((n, n)), np.zeros((n, n))
    cost, rows = 0.0, 0
    residuals = None
    for m in problem.measurements:
        if m.uses_rows or not getattr(m, flag):
            continue
        J = problem.jacobian(state, obs, cols, model=m.name)  # (M, R, n)
        w = problem.row_weights_of(m)
        Hw += np.einsum("mrj,r,mrk->jk", J, w, J)
        Hu += np.einsum("mrj,mrk->jk", J, J)
        if residuals is None:
            residuals = problem.residuals_by_model(state, obs)
        r = residuals[m.name]
        cost += 0.5 * float(np.sum(w * r * r))
        rows += int(np.count_nonzero(w)) * r.shape[0]
    return _Constraints(Hw, Hu, cost, rows)


VARIANCE_FLOOR = 1e-24
"""Smallest variance factor of the data rows [weighted units^2, m^2 for unit weights]: a
noise-free fit is not believed below (1 pm)^2."""


def _covariance(H: FloatArray, known: _Constraints, s_sum: float, n_residuals: int) -> FloatArray:
    """Covariance of the estimated steps: ``(H_d / s^2 + H_k)^-1``.

    ``H_d`` is the normal matrix of the data rows, whose variance factor ``s^2`` is
    estimated from their residuals (redundancy: their rows less the parameters they
    determine); ``H_k`` that of the rows normalised by a given accuracy (known distances, a
    prior), of unit variance. A parameter only a prior determines gets the prior's
    tolerance; without such rows this is ``s^2 H^-1``.
    """
    Hd = H - known.weighted
    if not known.rows:
        dof = max(n_residuals - H.shape[0], 1)
        return parameter_std(H, s_sum / dof)[1]
    d = np.sqrt(np.clip(np.diag(Hd), 0.0, None))
    scaled = Hd / np.outer(np.where(d > 0, d, 1.0), np.where(d > 0, d, 1.0))
    data_rank = int(np.linalg.matrix_rank(scaled, tol=1e-9)) if H.size else 0
    dof = max(n_residuals - known.rows - data_rank, 1)
    s2 = max((s_sum - 2.0 * known.cost) / dof, VARIANCE_FLOOR)
    return parameter_std(Hd / s2 + known.unit, 1.0)[1]


@blas_single_threaded
def run_levenberg_marquardt(
    problem: CalibrationProblem,
    data: MeasurementSet,
    *,
    step: StepFunction,
    solver_name: str,
    bounded: bool,
    test: MeasurementSet | None = None,
    options: SolverOptions | None = None,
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
        options: The run's :class:`~kalibrot_pin.solvers.SolverOptions` (default: the
            defaults).

    Returns:
        A :class:`CalibrationResult` (never raises on non-convergence).
    """
    given = SolverOptions() if options is None else options
    if not isinstance(given, SolverOptions):
        raise ProblemError(f"`options` must be SolverOptions, got {type(given).__name__}")
    opts = _Options(
        **{f.name: getattr(given, f.name) for f in dataclasses.fields(SolverOptions)},
        step=step, solver_name=solver_name, bounded=bounded,
    )  # fmt: skip
    run = _Run(problem, data, test, opts, _start)
    run.warm_start()
    run.start()
    run.iterate()
    return run.result()


__all__ = ["StepFunction", "run_levenberg_marquardt"]

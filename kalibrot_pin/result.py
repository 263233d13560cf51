"""The outcome of a calibration: an immutable :class:`CalibrationResult` and its parts.

Field names follow SciPy's ``OptimizeResult`` where they apply (``x``, ``success``,
``status``, ``message``, ``nit``, ``nfev``, ``njev``, ``cost``, ``optimality``,
``active_mask``); the domain fields add the calibrated model, the measurement frame and
markers, a per-parameter table, the per-iteration history, errors on the training and
test sets, an outlier report, identifiability and timings. :meth:`CalibrationResult.to_dict`
is JSON-ready (format ``"kalibrot-pin/result@1"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin import _se3
from kalibrot_pin.dh import DHModel
from kalibrot_pin.identifiability import BaseParameters, ObservabilityIndices
from kalibrot_pin.kinematics import as_configurations
from kalibrot_pin.measurements import MeasurementSet
from kalibrot_pin.problem import CalibrationProblem, CalibrationState, Observations
from kalibrot_pin.weighting import VarianceComponents

FloatArray = NDArray[np.float64]
RESULT_FORMAT = "kalibrot-pin/result@1"

TERMINATION_MESSAGES: dict[int, str] = {
    -4: "Diverged: a DH length moved by more than the robot's reach (nearly parallel axes in "
    "standard DH, or a far-off start); the estimate is not trustworthy.",
    -3: "The cost is not finite at the initial point (NaN or overflow in the model).",
    -2: "Stopped by the callback.",
    -1: "Numerical failure: non-finite cost or step.",
    0: "The maximum number of iterations was reached before convergence.",
    1: "`gtol` termination: the gradient is orthogonal to the residuals.",
    2: "`ftol` termination: the relative decrease of the cost is below `ftol`.",
    3: "`xtol` termination: the step is below `xtol`.",
    4: "The cost is below `cost_tol`.",
    5: "No step decreases the cost any more (damping at its maximum): converged to the "
    "precision of the cost.",
    6: "Nothing to estimate: no free identifiable parameter.",
}


def _f(v: float) -> float | None:
    return float(v) if v is not None and np.isfinite(v) else None


@dataclass(frozen=True)
class IntermediateResult:
    """What the ``callback`` receives after every iteration.

    Attributes:
        nit: Iteration number (1-based). x: current coordinates (N,). cost: current cost.
        damping: LM damping after the iteration. step_norm: norm of the tried step.
        accepted: whether the step was accepted.
    """

    nit: int
    x: FloatArray
    cost: float
    damping: float
    step_norm: float
    accepted: bool


@dataclass(frozen=True)
class IterationRecord:
    """One iteration of the solver.

    Attributes:
        iteration: 1-based iteration number.
        cost: Cost after the iteration (the accepted one).
        trial_cost: Cost at the tried point.
        damping: LM damping lambda used for the step.
        step_norm: Euclidean norm of the step (parameter units).
        accepted: Whether the step was accepted.
        rank: Rank of the column-scaled Jacobian of the requested parameters.
        observability: Observability indices on the estimated subset.
        identification_matrix: K (N_req, N_req) over the requested parameters, or None.
        base_parameters: Base parameter expressions at this iteration.
        elapsed: Seconds since the start.
    """

    iteration: int
    cost: float
    trial_cost: float
    damping: float
    step_norm: float
    accepted: bool
    rank: int
    observability: ObservabilityIndices | None
    identification_matrix: FloatArray | None
    base_parameters: tuple[str, ...]
    elapsed: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (without K)."""
        return {
            "iteration": self.iteration,
            "cost": _f(self.cost),
            "trial_cost": _f(self.trial_cost),
            "damping": _f(self.damping),
            "step_norm": _f(self.step_norm),
            "accepted": self.accepted,
            "rank": self.rank,
            "observability": None if self.observability is None else self.observability.to_dict(),
            "elapsed": self.elapsed,
        }


@dataclass(frozen=True)
class ParameterRow:
    """One parameter of the table: values in metres / radians (coordinates).

    ``estimated``: moved by the solver; ``identifiable``: identifiable on its own from the
    data (not only in a combination).
    """

    name: str
    joint: str
    initial: float
    final: float
    std: float
    estimated: bool
    identifiable: bool
    lower: float
    upper: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {
            "name": self.name,
            "joint": self.joint,
            "initial": self.initial,
            "final": self.final,
            "std": _f(self.std),
            "estimated": self.estimated,
            "identifiable": self.identifiable,
            "lower": _f(self.lower),
            "upper": _f(self.upper),
        }


@dataclass(frozen=True)
class ErrorReport:
    """Prediction errors on a set of measurements.

    Attributes:
        n_samples: Number of configurations.
        components: Component names (x, y, z, then the orientation components).
        mse: Mean squared error per component (over markers for x, y, z) [m^2 or rad^2].
        r2: Coefficient of determination per component (None when undefined).
        position_rms: ``sqrt(mean ||p_meas - p_pred||^2)`` over points [m].
        orientation_rms: RMS of the rotation angle of ``R_meas^T R_pred`` [rad] (or None).
        max_position_error: Largest point distance [m].
    """

    n_samples: int
    components: tuple[str, ...]
    mse: dict[str, float]
    r2: dict[str, float | None]
    position_rms: float | None
    orientation_rms: float | None
    max_position_error: float | None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {
            "n_samples": self.n_samples,
            "mse": {k: _f(v) for k, v in self.mse.items()},
            "r2": {k: _f(v) if v is not None else None for k, v in self.r2.items()},
            "position_rms": _f(self.position_rms) if self.position_rms is not None else None,
            "orientation_rms": _f(self.orientation_rms)
            if self.orientation_rms is not None
            else None,
            "max_position_error": _f(self.max_position_error)
            if self.max_position_error is not None
            else None,
        }


@dataclass(frozen=True)
class Outlier:
    """A suspicious configuration: source-file row, index, and how far off it is."""

    row: int
    index: int
    position_error: float
    orientation_error: float | None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {
            "row": self.row,
            "index": self.index,
            "position_error": self.position_error,
            "orientation_error": self.orientation_error,
        }


@dataclass(frozen=True)
class Timings:
    """Wall-clock seconds: chain passes (FK + Jacobian), normal equations, steps, the rest."""

    kinematics: float
    normal_equations: float
    step: float
    bookkeeping: float
    total: float

    def to_dict(self) -> dict[str, float]:
        """JSON-ready dictionary."""
        return {
            "kinematics": self.kinematics,
            "normal_equations": self.normal_equations,
            "step": self.step,
            "bookkeeping": self.bookkeeping,
            "total": self.total,
        }


def compute_errors(
    problem: CalibrationProblem,
    state: CalibrationState,
    obs: Observations,
    residuals: FloatArray | None = None,
) -> ErrorReport:
    """Errors of the model at ``state`` on the observations (all components, unweighted).

    ``residuals`` (M, rows), if given, are ``problem.residuals(state, obs)`` already computed.
    """
    res = problem.residuals(state, obs) if residuals is None else residuals  # (M, rows)
    K = problem.n_markers
    comps = problem.component_names
    mse: dict[str, float] = {}
    r2: dict[str, float | None] = {}
    pos_rms = max_pos = None
    if K:
        dp = res[:, : 3 * K].reshape(-1, K, 3)
        for c in range(3):
            e = dp[:, :, c]
            mse[comps[c]] = float(np.mean(e * e))
            y = obs.points[:, :, c]
            sst = float(np.sum((y - y.mean()) ** 2))
            r2[comps[c]] = 1.0 - float(np.sum(e * e)) / sst if sst > 1e-300 else None
        dist2 = np.sum(dp * dp, axis=2)
        pos_rms = float(np.sqrt(dist2.mean()))
        max_pos = float(np.sqrt(dist2.max()))
    ori_rms = None
    if problem.orientation != "none" and obs.rotations is not None:
        o = res[:, 3 * K :]
        if problem.orientation == "log":
            signal = _se3.log3(obs.rotations)
        else:
            assert obs.quaternions is not None
            signal = obs.quaternions
        for c, name in enumerate(comps[3:]):
            mse[name] = float(np.mean(o[:, c] ** 2))
            y = signal[:, c]
            sst = float(np.sum((y - y.mean()) ** 2))
            r2[name] = 1.0 - float(np.sum(o[:, c] ** 2)) / sst if sst > 1e-300 else None
        _, R_pred = problem.predict(state, obs.q)
        ang = np.linalg.norm(_se3.log3(np.einsum("mji,mjk->mik", obs.rotations, R_pred)), axis=1)
        ori_rms = float(np.sqrt(np.mean(ang**2)))
    return ErrorReport(obs.n_samples, comps, mse, r2, pos_rms, ori_rms, max_pos)


def find_outliers(
    problem: CalibrationProblem,
    state: CalibrationState,
    obs: Observations,
    threshold: float | None = None,
    residuals: FloatArray | None = None,
) -> tuple[tuple[Outlier, ...], float]:
    """Configurations whose point error exceeds ``threshold`` [m] (default 3 robust sigmas).

    The robust sigma is ``1.4826 · median(|r|)`` over the weighted position components; the
    default threshold on the per-configuration distance is ``3 sigma sqrt(k)`` with k the
    number of used position rows per configuration.

    ``residuals`` (M, rows), if given, are ``problem.residuals(state, obs)`` already computed.

    Returns:
        ``(outliers, threshold)``, worst first.
    """
    K = problem.n_markers
    res = problem.residuals(state, obs) if residuals is None else residuals
    ang = None
    if problem.orientation != "none" and obs.rotations is not None:
        _, R_pred = problem.predict(state, obs.q)
        ang = np.linalg.norm(_se3.log3(np.einsum("mji,mjk->mik", obs.rotations, R_pred)), axis=1)
    if K:
        used = np.tile(problem.weights[:3] > 0, K)
        dp = res[:, : 3 * K][:, used]
        e = np.sqrt(np.sum(dp * dp, axis=1))
        if threshold is None:
            sigma = 1.4826 * float(np.median(np.abs(dp))) if dp.size else 0.0
            threshold = 3.0 * sigma * np.sqrt(max(int(used.sum()), 1))
    elif ang is not None:
        e = ang
        if threshold is None:
            threshold = 3.0 * 1.4826 * float(np.median(ang))
    else:  # pragma: no cover - a problem always has points or orientation
        return (), float("nan")
    thr = float(threshold)
    idx = np.flatnonzero(e > thr) if thr > 0 else np.zeros(0, dtype=int)
    idx = idx[np.argsort(-e[idx])]
    out = tuple(
        Outlier(
            row=int(obs.rows[i]),
            index=int(i),
            position_error=float(e[i]),
            orientation_error=None if ang is None else float(ang[i]),
        )
        for i in idx
    )
    return out, thr


def _pose_dict(T: FloatArray) -> dict[str, list[float]]:
    xyz, quat = _se3.xyz_quat_from_pose(T)
    return {"xyz": [float(v) for v in xyz], "quat_xyzw": [float(v) for v in quat]}


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """The outcome of :func:`kalibrot_pin.calibrate` (immutable).

    Attributes:
        x: Final coordinates of every parameter (N,) (see
            :meth:`kalibrot_pin.problem.CalibrationState.coordinates`).
        x0: Initial coordinates (N,) (after the registration of the measurement frame).
        success: Whether the solver converged. status: termination code
            (:data:`TERMINATION_MESSAGES`). message: why it stopped.
        nit: Iterations (accepted and rejected steps). nfev: cost evaluations.
        njev: Jacobian (normal equation) evaluations.
        cost: Final cost ``0.5 sum rho(s_m)``. optimality: max scaled gradient cosine.
        active_mask: Per parameter -1 / 0 / +1 (at lower bound, free, at upper bound).
        model: The calibrated DH model (with its base and tool).
        parameter_names: Names of the N parameters.
        parameters: Per-parameter table (:class:`ParameterRow`).
        std: Standard deviations (N,) (NaN for parameters not estimated).
        covariance: Covariance ``sigma^2 H^-1`` over the estimated parameters.
        covariance_names: Names of the rows/columns of ``covariance``.
        measurement_frame: ``T_sensor_world`` (4, 4).
        markers: Marker poses (4, 4) in the tool frame, in the CSV order.
        history: Per-iteration records.
        train_errors / test_errors: :class:`ErrorReport` (test None without a test set).
        outliers: Suspicious configurations. outlier_threshold: the threshold used [m].
        rank: Rank of the column-scaled Jacobian of the requested parameters (final).
        base: :class:`BaseParameters` at the final point (over the requested parameters).
        observability: :class:`ObservabilityIndices` on the estimated subset (final).
        solver: Solver name. timings: :class:`Timings`.
        problem, state: The problem and the final state (for predictions).
        initial_cost: Cost at the start.
        variance_components: With ``auto_weights=True``: the noise levels estimated from the
            residuals and the weights used (:class:`kalibrot_pin.weighting.VarianceComponents`);
            None otherwise.
    """

    x: FloatArray
    x0: FloatArray
    success: bool
    status: int
    message: str
    nit: int
    nfev: int
    njev: int
    cost: float
    initial_cost: float
    optimality: float
    active_mask: NDArray[np.int64]
    model: DHModel
    parameter_names: tuple[str, ...]
    parameters: tuple[ParameterRow, ...]
    std: FloatArray
    covariance: FloatArray
    covariance_names: tuple[str, ...]
    measurement_frame: FloatArray
    markers: tuple[FloatArray, ...]
    history: tuple[IterationRecord, ...]
    train_errors: ErrorReport
    test_errors: ErrorReport | None
    outliers: tuple[Outlier, ...]
    outlier_threshold: float
    rank: int
    base: BaseParameters
    observability: ObservabilityIndices
    solver: str
    timings: Timings
    problem: CalibrationProblem
    state: CalibrationState
    variance_components: VarianceComponents | None = None

    # ---------------------------------------------------------------- views
    @property
    def cost_history(self) -> FloatArray:
        """Cost after each iteration (starting with the initial cost), shape (nit + 1,)."""
        return np.array([self.initial_cost] + [h.cost for h in self.history])

    @property
    def estimated_names(self) -> tuple[str, ...]:
        """Names of the parameters the solver moved."""
        return tuple(p.name for p in self.parameters if p.estimated)

    @property
    def at_default_bounds(self) -> tuple[str, ...]:
        """Estimated parameters that ended on a *default* bound (not one given by the caller).

        Only a bounded solver (``"qp"``) stops at bounds; the default bounds are nominal
        +- 0.1 m / +- 0.3 rad (:func:`kalibrot_pin.problem.default_bounds`).
        """
        db = self.problem.default_bounded
        if db is None:
            return ()
        on = (np.asarray(self.active_mask) != 0) & db
        return tuple(n for n, a in zip(self.parameter_names, on, strict=True) if a)

    @property
    def unidentifiable_names(self) -> tuple[str, ...]:
        """Requested parameters held at their initial value (not identifiable separately)."""
        req = set(self.problem.estimated_names)
        return tuple(p.name for p in self.parameters if p.name in req and not p.estimated)

    def parameter(self, name: str) -> ParameterRow:
        """The table row of parameter ``name``."""
        for p in self.parameters:
            if p.name == name:
                return p
        from kalibrot_pin.exceptions import FrameNotFound

        raise FrameNotFound(name, self.parameter_names, kind="parameter")

    # ---------------------------------------------------------------- predictions
    def _q(self, data: MeasurementSet | ArrayLike) -> FloatArray:
        if isinstance(data, MeasurementSet):
            return self.problem.observations(data).q
        return as_configurations(self.model, data)

    def predict(self, data: MeasurementSet | ArrayLike) -> FloatArray:
        """Predicted marker positions in the sensor frame, shape (M, K, 3) [m].

        Args:
            data: A :class:`MeasurementSet` or joint values (M, n).
        """
        pts, _ = self.problem.predict(self.state, self._q(data))
        return pts

    def predict_rotations(self, data: MeasurementSet | ArrayLike) -> FloatArray:
        """Predicted tracked-frame orientations in the sensor frame, shape (M, 3, 3)."""
        _, R = self.problem.predict(self.state, self._q(data))
        return R

    def residuals(self, data: MeasurementSet) -> FloatArray:
        """Unweighted residuals (M, rows), measured minus predicted.

        3 rows per marker, then the orientation rows of the problem's form.
        """
        return self.problem.residuals(self.state, self.problem.observations(data))

    def evaluate(self, data: MeasurementSet) -> ErrorReport:
        """Errors of the calibrated model on ``data``."""
        return compute_errors(self.problem, self.state, self.problem.observations(data))

    # ---------------------------------------------------------------- reports
    def summary(self) -> str:
        """A human-readable report: status, errors, parameter table."""
        lines = [
            f"kalibrot-pin calibration ({self.solver}): {'success' if self.success else 'FAILED'}",
            f"  {self.message}",
            f"  iterations {self.nit}, cost {self.initial_cost:.6g} -> {self.cost:.6g}, "
            f"rank {self.rank}, {len(self.estimated_names)} parameters estimated",
        ]
        for label, err in (("train", self.train_errors), ("test", self.test_errors)):
            if err is None:
                continue
            pos = f"{err.position_rms * 1e3:.4g} mm" if err.position_rms is not None else "-"
            ori = (
                f"{np.degrees(err.orientation_rms):.4g} deg"
                if err.orientation_rms is not None
                else "-"
            )
            lines.append(
                f"  {label}: {err.n_samples} samples, position RMS {pos}, rotation RMS {ori}"
            )
        vc = self.variance_components
        if vc is not None:
            units = {
                "position": " m",
                "orientation": " rad" if self.problem.orientation == "log" else " (quaternion)",
            }
            noise = ", ".join(
                f"{g} {s:.3g}{units[g]}" for g, s in zip(vc.groups, vc.sigma, strict=True)
            )
            state = "" if vc.converged else ", not settled"
            lines.append(
                f"  noise estimated from the residuals: {noise} ({vc.rounds} rounds{state})"
            )
        if self.unidentifiable_names:
            lines.append(f"  held (not identifiable): {', '.join(self.unidentifiable_names)}")
        if self.outliers:
            rows = ", ".join(str(o.row) for o in self.outliers[:10])
            more = "" if len(self.outliers) <= 10 else f" ... ({len(self.outliers)} in all)"
            lines.append(f"  outliers (> {self.outlier_threshold:.3g} m) at rows {rows}{more}")
        lines.append(f"  {'parameter':<12} {'joint':<18} {'initial':>12} {'final':>12} {'std':>10}")
        for p in self.parameters:
            if not (p.estimated or p.name in self.problem.estimated_names):
                continue
            std = f"{p.std:.3g}" if np.isfinite(p.std) else "-"
            flag = "" if p.estimated else "  (held)"
            lines.append(
                f"  {p.name:<12} {p.joint:<18} {p.initial:>12.6f} {p.final:>12.6f} {std:>10}{flag}"
            )
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (format ``"kalibrot-pin/result@1"``)."""
        return {
            "format": RESULT_FORMAT,
            "solver": self.solver,
            "success": self.success,
            "status": self.status,
            "message": self.message,
            "iterations": self.nit,
            "nfev": self.nfev,
            "njev": self.njev,
            "cost": _f(self.cost),
            "initial_cost": _f(self.initial_cost),
            "optimality": _f(self.optimality),
            "model": {
                "name": self.model.name,
                "convention": self.model.convention,
                "joint_types": list(self.model.joint_types),
                "joint_names": list(self.model.joint_names),
                "hayati": list(self.model.hayati),
                "params": self.model.params.tolist(),
                "base": self.model.base.tolist(),
                "tool": self.model.tool.tolist(),
            },
            "measurement_frame": _pose_dict(self.measurement_frame),
            "markers": [_pose_dict(T) for T in self.markers],
            "parameters": [p.to_dict() for p in self.parameters],
            "train": self.train_errors.to_dict(),
            "test": None if self.test_errors is None else self.test_errors.to_dict(),
            "outliers": [o.to_dict() for o in self.outliers],
            "outlier_threshold": _f(self.outlier_threshold),
            "rank": self.rank,
            "base_parameters": list(self.base.expressions),
            "unidentifiable": list(self.unidentifiable_names),
            "at_default_bounds": list(self.at_default_bounds),
            "observability": self.observability.to_dict(),
            "history": [h.to_dict() for h in self.history],
            "timings": self.timings.to_dict(),
            "weights": [float(w) for w in self.problem.weights],
            "variance_components": None
            if self.variance_components is None
            else self.variance_components.to_dict(),
        }

    def __repr__(self) -> str:
        return (
            f"CalibrationResult(solver={self.solver!r}, success={self.success}, "
            f"status={self.status}, nit={self.nit}, cost={self.cost:.6g})"
        )


__all__ = [
    "RESULT_FORMAT",
    "TERMINATION_MESSAGES",
    "CalibrationResult",
    "ErrorReport",
    "IntermediateResult",
    "IterationRecord",
    "Outlier",
    "ParameterRow",
    "Timings",
    "compute_errors",
    "find_outliers",
]

"""The outcome of a calibration: an immutable :class:`CalibrationResult` and its parts.

Field names follow SciPy's ``OptimizeResult`` where they apply (``x``, ``success``,
``status``, ``message``, ``nit``, ``nfev``, ``njev``, ``cost``, ``optimality``,
``active_mask``); the domain fields add the calibrated model, the measurement frame and
markers, a per-parameter table, the per-iteration history, errors on the training and
test sets, an outlier report, identifiability and timings. :meth:`CalibrationResult.to_dict`
is JSON-ready (format ``"kalibrot-pin/result@1"``).

The small records (:class:`IntermediateResult`, :class:`IterationRecord`,
:class:`ParameterRow`, :class:`Timings`) are defined in :mod:`kalibrot_pin.results.records`, the
errors and outliers (:class:`ErrorReport`, :func:`compute_errors`, :class:`Outlier`,
:func:`find_outliers`) in :mod:`kalibrot_pin.results.errors`; both are re-exported here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.analysis import BaseParameters, ObservabilityIndices, VarianceComponents
from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel, as_configurations
from kalibrot_pin.problem import CalibrationProblem, CalibrationState
from kalibrot_pin.results.errors import ErrorReport, Outlier, compute_errors, evaluation_setup
from kalibrot_pin.results.records import (
    IterationRecord,
    ParameterRow,
    Timings,
    _f,
)

FloatArray = NDArray[np.float64]
RESULT_FORMAT = "kalibrot-pin/result@1"

TERMINATION_MESSAGES: dict[int, str] = {
    -7: "Not a calibration: the training (or held-out) residual is far beyond any plausible "
    "sensor noise, so the model does not explain the data (wrong tip frame, wrong or swapped "
    "markers, joint columns in the wrong order or unit, or another robot).",
    -6: "Implausible: DH lengths changed by more than a calibration corrects (a length-unit "
    "slip, another robot or a wrong nominal model); the estimate is not trustworthy.",
    -5: "Nothing identified: the data determine none of the requested robot parameters, or "
    "give no more equations than estimated parameters (the fit interpolates them); the result "
    "is not a calibration.",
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


def _pose_dict(T: FloatArray) -> dict[str, list[float]]:
    xyz, quat = se3.xyz_quat_from_pose(T)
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
        std: Standard deviations (N,) of the coordinates ``x`` (NaN for parameters not
            estimated), from :attr:`covariance`.
        covariance: Covariance of the estimated parameters' coordinates (those of ``x``:
            rotation vectors for rotations), ``A sigma^2 H^-1 A^T`` with ``H`` over the
            solver's local steps and ``A`` their derivative to the coordinates.
        covariance_names: Names of the rows/columns of ``covariance``.
        measurement_frame: ``T_sensor_world`` (4, 4).
        markers: Marker poses (4, 4) in the tool frame, in the CSV order.
        history: Per-iteration records.
        train_errors / test_errors: :class:`ErrorReport` (test None without a test set).
        outliers: Suspicious configurations. outlier_threshold: the threshold used [m].
        rank: Rank of the column-scaled Jacobian of the requested parameters (final), from
            the data: the rows of a regulariser (a prior) left aside.
        base: :class:`BaseParameters` at the final point (over the requested parameters).
        observability: :class:`ObservabilityIndices` on the estimated subset (final).
        solver: Solver name. timings: :class:`Timings`.
        problem, state: The problem and the final state (for predictions).
        initial_cost: Cost at the start.
        loss_scale: With a robust loss, the scale at the end (the median over samples of the
            automatic per-sample scales, or the given one) [weighted residual units, m for
            positions]; None for the linear loss.
        variance_components: With ``auto_weights=True``: the noise levels estimated from the
            residuals and the weights used (:class:`kalibrot_pin.analysis.weighting.VarianceComponents`);
            None otherwise.
        prior_determined: Estimated parameters that the data alone do not determine (one
            per combination the data leave free, the others of the combination kept as
            the identifiable subset would): only a regulariser (a prior) fixes them; their
            standard deviations are (about) the prior's tolerances.
        selection: The model selection that chose what this calibration estimates (a
            :class:`kalibrot_pin.solvers.ModelSelection`: its candidates' k-fold held-out
            errors), or None.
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
    loss_scale: float | None = None
    prior_determined: tuple[str, ...] = ()
    selection: Any = None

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
        """Requested parameters held at their initial value (not identifiable separately).

        Parameters a bounded solver kept because ``lower == upper`` are not among them (see
        :attr:`frozen_names`).
        """
        req, frozen = set(self.problem.estimated_names), set(self.frozen_names)
        return tuple(
            p.name
            for p in self.parameters
            if p.name in req and not p.estimated and p.name not in frozen
        )

    @property
    def frozen_names(self) -> tuple[str, ...]:
        """Requested parameters frozen by their bounds (``lower == upper``, bounded solver).

        A bounded solver (``"qp"``) does not move them; the others (``"pinv"``) ignore bounds
        and estimate them, and then they are not frozen. The base parameters
        (:attr:`base`) are over the parameters the solver was free to move, so a frozen
        parameter is not among their names.
        """
        req, free = set(self.problem.estimated_names), set(self.base.names)
        lower, upper = self.problem.lower, self.problem.upper
        return tuple(
            p.name
            for j, p in enumerate(self.parameters)
            if p.name in req and not p.estimated and lower[j] == upper[j] and p.name not in free
        )

    def parameter(self, name: str) -> ParameterRow:
        """The table row of parameter ``name``."""
        for p in self.parameters:
            if p.name == name:
                return p
        from kalibrot_pin.exceptions import FrameNotFound

        raise FrameNotFound(name, self.parameter_names, kind="parameter")

    # ---------------------------------------------------------------- predictions
    def _predict(self, data: MeasurementSet | ArrayLike) -> tuple[FloatArray, FloatArray]:
        if isinstance(data, MeasurementSet):
            problem, state, obs = evaluation_setup(self.problem, self.state, data)
            return problem.predict_rows(state, obs)
        if self.problem.chain_models:
            raise ProblemError(
                "the measurements run through several chains: predict from a MeasurementSet "
                "holding the joints of every chain"
            )
        return self.problem.predict(self.state, as_configurations(self.model, data))

    def predict(self, data: MeasurementSet | ArrayLike) -> FloatArray:
        """Predicted marker positions in the sensor frame, shape (M, K, 3) [m].

        Args:
            data: A :class:`MeasurementSet` or joint values (M, n) (one chain only).
        """
        return self._predict(data)[0]

    def predict_rotations(self, data: MeasurementSet | ArrayLike) -> FloatArray:
        """Predicted tracked-frame orientations in the sensor frame, shape (M, 3, 3)."""
        return self._predict(data)[1]

    def residuals(self, data: MeasurementSet) -> FloatArray:
        """Unweighted residuals (M, rows) of the sensor's rows, measured minus predicted.

        3 rows per marker, then the orientation rows of the problem's form.
        """
        problem, state, obs = evaluation_setup(self.problem, self.state, data)
        return problem.residuals(state, obs)

    def evaluate(self, data: MeasurementSet) -> ErrorReport:
        """Errors of the calibrated model on (held-out) ``data``.

        Held-out fixed points (another placement of a fixture) are judged by the
        consistency and distance errors of the predictions (:class:`ErrorReport`).
        """
        return compute_errors(*evaluation_setup(self.problem, self.state, data))

    # ---------------------------------------------------------------- reports
    def summary(self, row_name: Callable[[int], str] = str) -> str:
        """A human-readable report: status, errors, parameter table.

        Args:
            row_name: How the outliers' source rows (CSV lines) are named, e.g.
                :meth:`MeasurementSet.row_name` (``B.csv:17`` in a set pooled from files).
        """
        lines = [
            f"kalibrot-pin calibration ({self.solver}): {'success' if self.success else 'FAILED'}",
            f"  {self.message}",
            f"  iterations {self.nit}, cost {self.initial_cost:.6g} -> {self.cost:.6g}, "
            f"rank {self.rank}, {len(self.estimated_names)} parameters estimated",
        ]
        for label, err in (("train", self.train_errors), ("test", self.test_errors)):
            if err is not None:
                lines.append(_error_line(label, err))
        lines += self._noise_lines()
        lines += self._loss_lines()
        lines += [] if self.selection is None else list(self.selection.table())
        lines += self._held_lines()
        lines += self._outlier_lines(row_name)
        lines += self._parameter_lines()
        return "\n".join(lines)

    def _noise_lines(self) -> list[str]:
        """The noise levels estimated from the residuals (with noise-level weights)."""
        vc = self.variance_components
        if vc is None:
            return []
        units = _group_units(self.problem)
        noise = ", ".join(
            f"{g.replace('_', ' ')} {_noise_text(s, units.get(g, 'm'))}"
            for g, s in zip(vc.groups, vc.sigma, strict=True)
            if np.isfinite(s)
        )
        if not noise:  # no group's level could be estimated (e.g. as many equations as unknowns)
            return []
        state = "" if vc.converged else ", not settled"
        rounds = f"{vc.rounds} round{'' if vc.rounds == 1 else 's'}"
        return [f"  noise estimated from the residuals: {noise} ({rounds}{state})"]

    def _loss_lines(self) -> list[str]:
        """The robust loss and its scale (none for the linear loss)."""
        if self.problem.loss == "linear":
            return []
        scale = "-" if self.loss_scale is None else f"{self.loss_scale * 1e3:.3g} mm"
        how = "automatic" if self.problem.loss_scale is None else "given"
        return [f"  robust loss {self.problem.loss}, scale {scale} ({how})"]

    def _held_lines(self) -> list[str]:
        """The requested parameters not estimated freely, and why."""
        lines = []
        if self.unidentifiable_names:
            lines.append(f"  held (not identifiable): {', '.join(self.unidentifiable_names)}")
        if self.prior_determined:
            n = len(self.prior_determined)
            lines.append(
                f"  determined by the prior only: {', '.join(self.prior_determined)} (the data "
                f"leave {n} combination{'s' if n > 1 else ''} of the parameters free; their "
                "standard deviations are the prior's)"
            )
        if self.frozen_names:
            lines.append(
                f"  frozen by their bounds (lower = upper): {', '.join(self.frozen_names)}"
            )
        by_reason: dict[str, list[str]] = {}
        for name, reason in self.problem.gauge.items():  # one line per reason
            by_reason.setdefault(reason, []).append(name)
        for reason, names in by_reason.items():
            lines.append(f"  held by the set-up: {', '.join(names)} ({reason})")
        if self.problem.weak:
            weak = ", ".join(self.problem.weak)
            why = next(iter(self.problem.weak.values()))
            lines.append(f"  held (the data cannot tell): {weak} ({why})")
        return lines + self._compliance_lines()

    def _compliance_lines(self) -> list[str]:
        """Where the gravity torques of the joint compliances come from, when they are fitted."""
        from kalibrot_pin.problem import COMPLIANCE_BLOCK

        gravity = self.problem.options.gravity
        if gravity is None or COMPLIANCE_BLOCK not in self.problem.layout:
            return []
        mass = float(getattr(gravity, "payload_mass", 0.0))
        load = f", payload {mass:.4g} kg" if mass > 0 else ""
        source = str(gravity.source)  # a robot:<name>, or a file named, not its whole path
        source = (
            source if source.startswith("robot:") else source.replace("\\", "/").rsplit("/")[-1]
        )
        return [
            f"  compliance: gravity torques of {source} ({gravity.mass:.4g} kg{load}) at "
            f"the nominal geometry; its joint origins within {gravity.origin_gap * 1e3:.3g} mm of "
            "the calibration's (the calibrated URDF stays geometric: the deflection q + c tau is "
            "applied by kalibrot-pin's predictions, evaluate, view and compensate)"
        ]

    def _outlier_lines(self, row_name: Callable[[int], str]) -> list[str]:
        """The CSV lines of the outliers (the first 10), as ``--exclude-rows`` takes them."""
        if not self.outliers:
            return []
        rows = ", ".join(row_name(o.row) for o in self.outliers[:10])
        more = "" if len(self.outliers) <= 10 else f" ... ({len(self.outliers)} in all)"
        limit = f"{self.outlier_threshold * 1e3:.3g} mm"
        return [f"  outliers (> {limit}) at lines {rows}{more}"]

    def _parameter_lines(self) -> list[str]:
        """The table of the estimated and requested parameters."""
        lines = [f"  {'parameter':<12} {'joint':<18} {'initial':>12} {'final':>12} {'std':>10}"]
        frozen = set(self.frozen_names)
        for p in self.parameters:
            if not (p.estimated or p.name in self.problem.estimated_names):
                continue
            std = f"{p.std:.3g}" if np.isfinite(p.std) else "-"
            flag = "" if p.estimated else "  (frozen)" if p.name in frozen else "  (held)"
            lines.append(
                f"  {p.name:<12} {p.joint:<18} {p.initial:>12.6f} {p.final:>12.6f} {std:>10}{flag}"
            )
        return lines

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
            "model": _model_dict(self.model),
            "chains": {
                c: _model_dict(self.state.chain_model(c)) for c in self.problem.chain_models
            },
            "measurement_frame": _pose_dict(self.measurement_frame),
            "markers": [_pose_dict(T) for T in self.markers],
            "points": self._described(kinds=["point"], roles=["nuisance"]),
            "planes": self._described(kinds=["plane"]),
            "measurements": [m.to_json() for m in self.problem.measurements],
            "parameters": [p.to_dict() for p in self.parameters],
            "covariance": self._covariance_dict(),
            "train": self.train_errors.to_dict(),
            "test": _dict_or_none(self.test_errors),
            "outliers": [o.to_dict() for o in self.outliers],
            "outlier_threshold": _f(self.outlier_threshold),
            "rank": self.rank,
            "base_parameters": list(self.base.expressions),
            "unidentifiable": list(self.unidentifiable_names),
            "prior_determined": list(self.prior_determined),
            "selection": _dict_or_none(self.selection),
            "frozen": list(self.frozen_names),
            "gauge": dict(self.problem.gauge),
            "weak": dict(self.problem.weak),
            "at_default_bounds": list(self.at_default_bounds),
            "observability": self.observability.to_dict(),
            "history": [h.to_dict() for h in self.history],
            "timings": self.timings.to_dict(),
            "loss": self._loss_dict(),
            "weights": [float(w) for w in self.problem.weights],
            "weight_components": list(self.problem.component_names),
            "variance_components": _dict_or_none(self.variance_components),
        }

    def _covariance_dict(self) -> dict[str, Any]:
        """RESULT.json ``covariance``: the estimated parameters' names and their covariance.

        The matrix (rows in the order of ``names``) is :attr:`covariance`, in the units of
        the parameters' values (m, rad; rotation vectors for rotations); a non-finite entry
        is written as null.
        """
        C = np.asarray(self.covariance, dtype=float)
        return {
            "names": list(self.covariance_names),
            "matrix": [[_f(float(v)) for v in row] for row in C],
        }

    def _described(self, **selection: list[str]) -> dict[str, Any]:
        """The blocks of some kinds (and roles) by owner, as their RESULT.json records."""
        return {
            b.owner: b.describe(self.state.values[b.name])
            for b in self.problem.layout.select(**selection)
        }

    def _loss_dict(self) -> dict[str, Any]:
        """RESULT.json ``loss``: its name, its scale (given or automatic) and the final one."""
        return {
            "name": self.problem.loss,
            "scale": "automatic" if self.problem.loss_scale is None else self.problem.loss_scale,
            "final_scale": None if self.loss_scale is None else _f(self.loss_scale),
        }

    def __repr__(self) -> str:
        return (
            f"CalibrationResult(solver={self.solver!r}, success={self.success}, "
            f"status={self.status}, nit={self.nit}, cost={self.cost:.6g})"
        )


__all__ = ["CalibrationResult", "RESULT_FORMAT", "TERMINATION_MESSAGES"]


def _dict_or_none(part: Any) -> Any:
    """``part.to_dict()``, or None without the part."""
    return None if part is None else part.to_dict()


def _error_line(label: str, err: ErrorReport) -> str:
    """One line of the summary: a data set's samples, RMS errors and the types' own figures."""
    pos = f"{err.position_rms * 1e3:.4g} mm" if err.position_rms is not None else "-"
    ori = f"{np.degrees(err.orientation_rms):.4g} deg" if err.orientation_rms is not None else "-"
    line = f"  {label}: {err.n_samples} samples"
    if err.position_rms is not None or err.orientation_rms is not None:
        line += f", position RMS {pos}, rotation RMS {ori}"
    for key, value in err.metrics.items():  # the measurement types' own figures
        if ":" not in key and not key.endswith("_max"):
            line += f", {_metric_label(key)} {value * 1e3:.4g} mm"
    return line


def _group_units(problem: CalibrationProblem) -> dict[str, str]:
    """The unit of each noise group's rows: ``m``, ``rad``, ``quaternion`` or ``std``."""
    units: dict[str, str] = {}
    for m in problem.measurements:  # the unit of each group's rows
        for g, u in zip(m.row_groups, m.row_units, strict=True):
            if m.known_noise:  # rows divided by their given std: a factor
                units[g] = "std"
            else:
                units[g] = u if u in ("m", "rad") else "quaternion"
    return units


def _noise_text(sigma: float, unit: str) -> str:
    """A noise level as the summary writes it: ``0.0499 mm``, ``0.0573 deg``, ``1.02 x ...``."""
    scale, name = {
        "m": (1e3, " mm"),
        "rad": (180.0 / np.pi, " deg"),
        "std": (1.0, " x the given std"),
    }.get(unit, (1.0, " (quaternion)"))
    return f"{sigma * scale:.3g}{name}"


def _metric_label(key: str) -> str:
    """A metric's name in words, as its measurement type says (else its key)."""
    from kalibrot_pin.problem import measurement_types

    labels = {k: v for cls in measurement_types() for k, v in cls.metric_labels.items()}
    return labels.get(key, key.replace("_", " "))


def _model_dict(model: DHModel) -> dict[str, Any]:
    """A DH model as JSON (RESULT.json ``model`` and ``chains``)."""
    return {
        "name": model.name,
        "convention": model.convention,
        "joint_types": list(model.joint_types),
        "joint_names": list(model.joint_names),
        "hayati": list(model.hayati),
        "params": model.params.tolist(),
        "base": model.base.tolist(),
        "tool": model.tool.tolist(),
    }

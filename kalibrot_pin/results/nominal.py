"""The "before" of a calibration: the nominal robot with its set-up fitted on the same data.

A calibration estimates the robot's geometry together with its set-up: the sensor frames
(or the mount of a sensor on the robot), the markers, the fixed points and planes. Whether
the calibration helped is the calibrated model against the *nominal* robot with its own
set-up fitted on the same training data: :func:`fit_nominal` holds every robot parameter
at its nominal value (joint compliance zero) and fits the set-up blocks the calibration
estimated, by the calibration's weighted least squares (its weights, its loss) from the
registration the calibration started from. :meth:`NominalFit.record` is RESULT.json's
``nominal`` entry (:func:`~kalibrot_pin.results.result_record` writes it when given the
training data); ``evaluate`` predicts new data with it
(:func:`~kalibrot_pin.results.compare_models`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.problem import (
    COMPLIANCE_BLOCK,
    CalibrationProblem,
    CalibrationState,
    Observations,
    frame_block,
    robust_rho,
)
from kalibrot_pin.results.errors import ErrorReport, compute_errors
from kalibrot_pin.results.result import CalibrationResult, _model_dict, _pose_dict

FloatArray = NDArray[np.float64]

SETUP_ROLES = ("sensor", "marker", "nuisance")
"""The parameter roles of the set-up: sensor frames and mounts, markers, fixed points, planes."""
MAX_ITER = 100
"""Most Levenberg-Marquardt iterations of the set-up fit."""
FTOL = 1e-12
"""The fit stops when an iteration lowers the cost by less than this fraction of it."""
NOMINAL_MEANING = (
    "the nominal robot (robot.source, every robot parameter at its nominal value, joint "
    "compliance zero) with its set-up (sensor frames or mount, markers, fixed points, planes: "
    "the blocks the calibration estimated) fitted on the calibration's training data by the "
    "calibration's weighted least squares: the model the calibration is to be compared with"
)


@dataclass(frozen=True, eq=False)
class NominalFit:
    """The nominal robot with its set-up fitted on a calibration's training data.

    Attributes:
        problem: The calibration's problem.
        state: Its state: every robot parameter nominal, the set-up fitted.
        estimated: The names of the fitted (set-up) parameters.
        fitted: What was fitted, in words (``"sensor frame and marker 1"``).
        iterations: Levenberg-Marquardt iterations.
        converged: Whether the cost stopped decreasing (else :data:`MAX_ITER` was reached).
        train: The nominal model's errors on the training data (the "before").
    """

    problem: CalibrationProblem
    state: CalibrationState
    estimated: tuple[str, ...]
    fitted: str
    iterations: int
    converged: bool
    train: ErrorReport

    def record(self) -> dict[str, Any]:
        """RESULT.json ``nominal``: the nominal model and its fitted set-up, as the calibrated.

        The keys of the calibrated model (``model``, ``chains``, ``measurement_frame`` and,
        with several sensors, ``measurement_frames``, ``markers``, ``points``, ``planes``),
        with ``estimated``, ``fitted``, ``iterations``, ``converged`` and ``train`` (the
        nominal model's errors on the training data).
        """
        problem, state = self.problem, self.state
        out: dict[str, Any] = {
            "meaning": NOMINAL_MEANING,
            "model": _model_dict(state.model),
            "chains": {c: _model_dict(state.chain_model(c)) for c in problem.chain_models},
            "measurement_frame": _pose_dict(problem.frame_of(state)),
            "markers": [_pose_dict(T) for T in state.marker_poses()],
            "points": _described(problem, state, kinds=["point"], roles=["nuisance"]),
            "planes": _described(problem, state, kinds=["plane"]),
        }
        frames = sensor_frames(problem, state)
        if frames:
            out["measurement_frames"] = {s: _pose_dict(T) for s, T in frames.items()}
        out.update(
            estimated=list(self.estimated),
            fitted=self.fitted,
            iterations=self.iterations,
            converged=self.converged,
            train=self.train.to_dict(),
        )
        return out


def fit_nominal(
    result: CalibrationResult, data: MeasurementSet, *, max_iter: int = MAX_ITER
) -> NominalFit:
    """Fit the set-up of ``result`` on its training ``data`` with the robot held nominal.

    The set-up is what the calibration estimated of the roles :data:`SETUP_ROLES` (sensor
    frames or the mount of a sensor on the robot, markers, fixed points, planes); every
    robot parameter (DH, base, tool, the chains of a tree) stays at its nominal value and
    joint compliance at zero. The cost is the calibration's: its weights and loss (a robust
    loss with the final scale of the calibration). Levenberg-Marquardt from the
    registration the calibration started from.

    Args:
        result: The calibration.
        data: Its training data (the rows it was fitted on, not a held-out part).
        max_iter: Most Levenberg-Marquardt iterations.

    Returns:
        The :class:`NominalFit`.

    Raises:
        DatasetError: ``data`` do not have the training data's number of samples.
    """
    problem = result.problem
    n_train = result.train_errors.n_samples
    if data.n_samples != n_train:
        where = f"{data.source}: " if data.source else ""
        raise DatasetError(
            f"{where}{data.n_samples} samples, but the calibration was trained on {n_train}: "
            "the nominal model is fitted on the calibration's training data"
        )
    obs = problem.observations(data, check=False)
    state = _nominal_start(problem, obs)
    cols = np.flatnonzero(problem.estimate & problem.layout.mask(roles=SETUP_ROLES))
    scale = result.loss_scale if result.loss_scale is not None else 1.0
    state, nit, converged = _least_squares(problem, obs, state, cols, scale, max_iter)
    names = tuple(problem.parameter_names[j] for j in cols)
    return NominalFit(
        problem=problem,
        state=state,
        estimated=names,
        fitted=_fitted_words(problem, cols),
        iterations=nit,
        converged=converged,
        train=compute_errors(problem, state, obs),
    )


def _nominal_start(problem: CalibrationProblem, obs: Observations) -> CalibrationState:
    """The calibration's starting point (nominal robot, registered set-up), compliance zero."""
    state = problem.initial_state(obs)
    if COMPLIANCE_BLOCK in problem.layout:
        zero = np.zeros_like(np.asarray(state.values[COMPLIANCE_BLOCK], dtype=float))
        state = state.replace(**{COMPLIANCE_BLOCK: zero})
    return state


def _cost(problem: CalibrationProblem, s: FloatArray, scale: float) -> float:
    """``0.5 sum rho(s_m)`` of the per-sample weighted squared norms ``s``."""
    rho, _ = robust_rho(s, problem.loss, scale)
    return 0.5 * float(np.sum(rho))


def _irls(problem: CalibrationProblem, s: FloatArray, scale: float) -> FloatArray | None:
    """Per-sample IRLS weights ``rho'(s_m)`` (None for the linear loss)."""
    if problem.loss == "linear":
        return None
    return robust_rho(s, problem.loss, scale)[1]


def _least_squares(
    problem: CalibrationProblem,
    obs: Observations,
    state: CalibrationState,
    cols: NDArray[np.int64],
    scale: float,
    max_iter: int,
) -> tuple[CalibrationState, int, bool]:
    """Levenberg-Marquardt over the columns ``cols`` (Marquardt-scaled, damping adapted).

    Returns the state, the iterations and whether the cost stopped decreasing.
    """
    if cols.size == 0:
        return state, 0, True
    s = problem.sq_norms(state, obs)
    cost = _cost(problem, s, scale)
    damping = 1e-3
    for it in range(1, max_iter + 1):
        ne = problem.normal_equations(state, obs, cols, _irls(problem, s, scale))
        trial = _damped_step(problem, obs, state, cols, ne.H, ne.g, scale, cost, damping)
        if trial is None:  # no step lowers the cost: the minimum, to the cost's precision
            return state, it, True
        state, s, new_cost, damping = trial
        decrease, cost = cost - new_cost, new_cost
        if decrease <= FTOL * cost:
            return state, it, True
    return state, max_iter, False


def _damped_step(
    problem: CalibrationProblem,
    obs: Observations,
    state: CalibrationState,
    cols: NDArray[np.int64],
    H: FloatArray,
    g: FloatArray,
    scale: float,
    cost: float,
    damping: float,
) -> tuple[CalibrationState, FloatArray, float, float] | None:
    """The first damped step that does not raise the cost: (state, s, cost, next damping).

    None when even the largest damping finds none.
    """
    d = np.sqrt(np.clip(np.diag(H), 0.0, None))
    d[d == 0.0] = 1.0
    A = H / np.outer(d, d)
    b = g / d
    eye = np.eye(cols.size)
    full = np.zeros(len(problem.parameter_names))
    while damping <= 1e12:
        full[cols] = np.linalg.lstsq(A + damping * eye, b, rcond=None)[0] / d
        trial = state.retract(full)
        s = problem.sq_norms(trial, obs)
        new_cost = _cost(problem, s, scale)
        if np.isfinite(new_cost) and new_cost <= cost:
            return trial, s, new_cost, max(damping / 10.0, 1e-15)
        damping *= 10.0
    return None


def _fitted_words(problem: CalibrationProblem, cols: NDArray[np.int64]) -> str:
    """What the columns ``cols`` fit, in words: "sensor frame and marker 1"."""
    layout = problem.layout
    words: list[str] = []
    for block in layout.blocks:
        sl = layout.slices[block.name]
        if not np.any(np.isin(np.arange(sl.start, sl.stop), cols)):
            continue
        word = _block_words(block)
        if word not in words:
            words.append(word)
    if not words:
        return "nothing (the set-up was given)"
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} and {words[-1]}"


def _block_words(block: Any) -> str:
    """A set-up block in words."""
    if block.role == "sensor":
        return "sensor mount" if block.owner == "sensor_mount" else "sensor frame"
    if block.role == "marker":
        owner = str(block.owner)
        return f"marker {owner[6:]}" if owner.startswith("marker") and owner[6:] else "markers"
    return "planes" if block.kind == "plane" else "fixed points"


def _described(problem: CalibrationProblem, state: CalibrationState, **selection: list[str]) -> Any:
    """The blocks of some kinds (and roles) by owner, as their RESULT.json records."""
    return {b.owner: b.describe(state.values[b.name]) for b in problem.layout.select(**selection)}


def sensor_frames(problem: CalibrationProblem, state: CalibrationState) -> dict[str, Any]:
    """``T_sensor_world`` of each sensor by label, when the rows name their sensors; else {}."""
    labels = [m.sensor for m in problem.sensors]
    if not any(labels):
        return {}
    return {s: state.values[frame_block(s)] for s in labels}


__all__ = ["FTOL", "MAX_ITER", "NOMINAL_MEANING", "SETUP_ROLES", "NominalFit", "fit_nominal"]

"""How far a model is off the data: prediction errors and outlying configurations.

(Errors of the fit, not exceptions: those are in :mod:`kalibrot_pin.exceptions`.)

* :class:`ErrorReport` and :func:`compute_errors`: per-component MSE and R^2, position and
  rotation RMS on a set of measurements;
* :class:`Outlier` and :func:`find_outliers`: configurations whose point error exceeds a
  (by default robust) threshold.

Re-exported by :mod:`kalibrot_pin.results.result`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, InsufficientData
from kalibrot_pin.geometry import se3
from kalibrot_pin.problem import (
    ORIENTATION_COMPONENTS,
    POSITION_COMPONENTS,
    CalibrationProblem,
    CalibrationState,
    Observations,
    models_for_data,
)
from kalibrot_pin.results.records import _f

__all__ = [
    "ErrorReport",
    "Outlier",
    "compute_errors",
    "evaluation_setup",
    "find_outliers",
    "model_metrics",
]

FloatArray = NDArray[np.float64]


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
        max_orientation_error: Largest rotation angle of ``R_meas^T R_pred`` [rad] (or None).
        metrics: Figures of the other measurement types [m], from the predictions:
            ``consistency`` (mean over the fixed-point groups of the mean distance of the
            predicted points from their group's mean) and ``consistency:<label>`` per
            group; ``distance_error`` (the mean absolute error of the known distances),
            ``distance_error_max`` and ``distance_error:<a>:<b>`` (signed); ``flatness`` / ``flatness:<label>`` (RMS
            distance of the predicted contacts from their best plane).
    """

    n_samples: int
    components: tuple[str, ...]
    mse: dict[str, float]
    r2: dict[str, float | None]
    position_rms: float | None
    orientation_rms: float | None
    max_position_error: float | None
    metrics: dict[str, float] = field(default_factory=dict)
    max_orientation_error: float | None = None

    @property
    def consistency(self) -> float | None:
        """Mean fixed-point consistency [m] (None without fixed points)."""
        return self.metrics.get("consistency")

    @property
    def distance_error(self) -> float | None:
        """Mean absolute error of the known distances [m] (None without distances)."""
        return self.metrics.get("distance_error")

    @property
    def rms(self) -> dict[str, float]:
        """RMS error per component, ``sqrt(mse)`` [m for x, y, z; rad or unitless after]."""
        return {k: float(np.sqrt(v)) for k, v in self.mse.items()}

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
            "max_orientation_error": None
            if self.max_orientation_error is None
            else _f(self.max_orientation_error),
            "rms": {k: _f(v) for k, v in self.rms.items()},
            "metrics": {k: _f(v) for k, v in self.metrics.items()},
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
class _SensorResiduals:
    """Every sensor model's residuals on the data rows they use, side by side.

    Several sensor models either share rows (markers on several branches, each model its
    own point columns) or split them (one frame per file): both fit one (M, K, 3) table of
    point errors by data row and point column, NaN where no model measures.
    """

    rows: NDArray[np.int64]  # data rows measured by some sensor model
    points: FloatArray  # (Mu, K, 3) measured minus predicted [m], NaN where not measured
    used: NDArray[np.bool_]  # (3,) the position components with a weight
    orientation: FloatArray | None  # (Mu, o) orientation rows, NaN where not measured
    angle: FloatArray | None  # (Mu,) rotation error [rad], NaN where not measured
    form: str  # orientation form of the models that measure one


def _sensor_residuals(
    problem: CalibrationProblem,
    state: CalibrationState,
    obs: Observations,
    residuals: FloatArray | None = None,
) -> _SensorResiduals:
    M = obs.n_samples
    pts = np.full((M, problem.n_markers, 3), np.nan)
    form, ori, ang = _orientation_tables(problem, M)
    measured = np.zeros(M, dtype=bool)
    used = np.zeros(3, dtype=bool)
    by_model = _residuals_of_sensors(problem, state, obs, residuals)
    for m in problem.sensors:
        rows = obs.samples[problem.measurements.index(m)]
        assert rows is not None
        res = by_model[m.name]
        k = m.n_markers
        if k:
            pts[rows[:, None], list(m.columns)] = res[:, : 3 * k].reshape(-1, k, 3)
            used |= problem.row_weights_of(m)[:3] > 0
        if m.orientation != "none" and obs.rotations is not None and ori is not None:
            assert ang is not None
            ori[rows] = res[:, 3 * k :]
            _, R_pred = m.predict_rows(state, problem.deflected(state, obs), rows)
            ang[rows] = np.linalg.norm(
                se3.log3(np.einsum("mji,mjk->mik", obs.rotations[rows], R_pred)), axis=1
            )
        measured[rows] = True
    idx = np.flatnonzero(measured).astype(np.int64)
    return _SensorResiduals(idx, pts[idx], used, _taken(ori, idx), _taken(ang, idx), form)


def _orientation_tables(
    problem: CalibrationProblem, M: int
) -> tuple[str, FloatArray | None, FloatArray | None]:
    """The sensors' orientation form, and NaN tables of its rows (M, o) and angles (M,).

    The tables are None when no sensor measures an orientation.
    """
    form = next((m.orientation for m in problem.sensors if m.orientation != "none"), "none")
    n_o = len(ORIENTATION_COMPONENTS[form])
    if not n_o:
        return form, None, None
    return form, np.full((M, n_o), np.nan), np.full(M, np.nan)


def _residuals_of_sensors(
    problem: CalibrationProblem,
    state: CalibrationState,
    obs: Observations,
    residuals: FloatArray | None,
) -> Mapping[str, FloatArray]:
    """The sensor models' residuals by name: ``residuals`` when they are the one sensor's."""
    sensors = problem.sensors
    if residuals is not None and len(sensors) == 1 and sensors[0] is problem.sensor:
        return {sensors[0].name: residuals}
    return problem.residuals_by_model(state, obs)


def _taken(table: FloatArray | None, idx: NDArray[np.int64]) -> FloatArray | None:
    """The rows ``idx`` of a table, or None without one."""
    return None if table is None else table[idx]


def _mse_r2(e: FloatArray, y: FloatArray) -> tuple[float, float | None]:
    """Mean squared error of errors ``e`` and the R^2 of the measured values ``y``.

    R^2 is None when ``y`` does not vary.
    """
    sst = float(np.sum((y - y.mean()) ** 2))
    return float(np.mean(e**2)), 1.0 - float(np.sum(e**2)) / sst if sst > 1e-300 else None


def _position_errors(
    sr: _SensorResiduals, points: FloatArray, comps: tuple[str, ...]
) -> tuple[dict[str, float], dict[str, float | None], float, float]:
    """Per position component its MSE and R^2, the position RMS and the largest error [m].

    ``points`` (Mu, K, 3) are the measured points of the rows ``sr.rows``.
    """
    mse: dict[str, float] = {}
    r2: dict[str, float | None] = {}
    dp = sr.points
    for c in range(3):
        e = dp[:, :, c]
        ok = np.isfinite(e)
        mse[comps[c]], r2[comps[c]] = _mse_r2(e[ok], points[:, :, c][ok])
    dist2 = np.sum(dp * dp, axis=2)
    dist2 = dist2[np.isfinite(dist2)]
    return mse, r2, float(np.sqrt(dist2.mean())), float(np.sqrt(dist2.max()))


def _orientation_errors(
    sr: _SensorResiduals, obs: Observations, comps: tuple[str, ...]
) -> tuple[dict[str, float], dict[str, float | None], float, float]:
    """Per orientation component its MSE and R^2, the RMS and largest rotation error [rad]."""
    assert sr.orientation is not None and sr.angle is not None and obs.rotations is not None
    mse: dict[str, float] = {}
    r2: dict[str, float | None] = {}
    ok = np.isfinite(sr.angle)
    o = sr.orientation[ok]
    if sr.form == "log":
        signal = se3.log3(obs.rotations[sr.rows[ok]])
    else:
        assert obs.quaternions is not None
        signal = obs.quaternions[sr.rows[ok]]
    for c, name in enumerate(comps):
        mse[name], r2[name] = _mse_r2(o[:, c], signal[:, c])
    angle = sr.angle[ok]
    return mse, r2, float(np.sqrt(np.mean(angle**2))), float(np.max(angle, initial=0.0))


def compute_errors(
    problem: CalibrationProblem,
    state: CalibrationState,
    obs: Observations,
    residuals: FloatArray | None = None,
) -> ErrorReport:
    """Errors of the model at ``state`` on the observations (all components, unweighted).

    All sensor models pooled (markers on several branches, one frame per file): the point
    errors of every measured point, the orientation errors of every measured orientation.
    ``residuals`` (M, rows), if given, are the default sensor's ``problem.residuals(state,
    obs)`` already computed. The other measurement models give :attr:`ErrorReport.metrics`.
    """
    comps: tuple[str, ...] = ()
    mse: dict[str, float] = {}
    r2: dict[str, float | None] = {}
    pos_rms = max_pos = ori_rms = max_ori = None
    if problem.sensor is not None:
        sr = _sensor_residuals(problem, state, obs, residuals)
        K = problem.n_markers
        comps = POSITION_COMPONENTS + ORIENTATION_COMPONENTS[sr.form]
        if K:
            points = obs.points[sr.rows][:, :K]
            mse, r2, pos_rms, max_pos = _position_errors(sr, points, comps)
        if sr.orientation is not None and sr.angle is not None and obs.rotations is not None:
            mse_o, r2_o, ori_rms, max_ori = _orientation_errors(sr, obs, comps[3:])
            mse.update(mse_o)
            r2.update(r2_o)
    metrics = model_metrics(problem, state, obs)
    return ErrorReport(
        obs.n_samples,
        comps,
        mse,
        r2,
        pos_rms,
        ori_rms,
        max_pos,
        metrics,
        max_orientation_error=max_ori,
    )


def model_metrics(
    problem: CalibrationProblem, state: CalibrationState, obs: Observations
) -> dict[str, float]:
    """The measurement models' own figures (see :class:`ErrorReport`).

    Each model's figures under ``<key>:<label>``, and per key the figures of all models
    pooled as their type says (:attr:`~kalibrot_pin.problem.MeasurementModel.metric_pooling`:
    the mean, the RMS, or the mean absolute value with its maximum as ``<key>_max``).
    """
    out: dict[str, float] = {}
    groups: dict[str, list[float]] = {}
    pooling: dict[str, str] = {}
    obs = problem.deflected(state, obs)  # the joint values the geometry sees
    for model, rows in zip(problem.measurements, obs.samples, strict=True):
        for key, value in model.metrics(state, obs, rows).items():
            label = model.name.split(":", 1)[1] if ":" in model.name else model.name
            out[f"{key}:{label}"] = value
            groups.setdefault(key, []).append(value)
            pooling.setdefault(key, model.metric_pooling.get(key, "mean"))
    for key, values in groups.items():
        v = np.asarray(values, dtype=float)
        if pooling[key] == "mean_abs":
            out[key] = float(np.mean(np.abs(v)))
            out[f"{key}_max"] = float(np.max(np.abs(v)))
        elif pooling[key] == "rms":
            out[key] = float(np.sqrt(np.mean(v * v)))
        else:
            out[key] = float(np.mean(v))
    return out


def find_outliers(
    problem: CalibrationProblem,
    state: CalibrationState,
    obs: Observations,
    threshold: float | None = None,
    residuals: FloatArray | None = None,
) -> tuple[tuple[Outlier, ...], float]:
    """Configurations whose point error exceeds ``threshold`` [m] (default 3 robust sigmas).

    With a sensor, its point errors: the robust sigma is ``1.4826 · median(|r|)`` over the
    weighted position components, the default threshold on the per-configuration distance
    ``3 sigma sqrt(k)`` with k the number of used position rows per configuration (the
    orientation error alone when no point is measured). Without a sensor, the residual
    norms of the fixed-point and plane rows, each model against its own median.

    ``residuals`` (M, rows), if given, are the default sensor's residuals already computed.

    Returns:
        ``(outliers, threshold)``, worst first.
    """
    sensor = problem.sensor
    if sensor is None:
        return _contact_outliers(problem, state, obs, threshold)
    sr = _sensor_residuals(problem, state, obs, residuals)
    rows = sr.rows
    ang = sr.angle
    if problem.n_markers:
        e, threshold = _point_errors(sr, threshold)
    elif ang is not None:
        e = np.nan_to_num(ang)
        if threshold is None:
            threshold = 3.0 * 1.4826 * float(np.nanmedian(ang))
    else:  # pragma: no cover - a sensor always has points or orientation
        return (), float("nan")
    thr = float(threshold)
    idx = np.flatnonzero(e > thr) if thr > 0 else np.zeros(0, dtype=int)
    idx = idx[np.argsort(-e[idx])]
    out = tuple(
        Outlier(
            row=int(obs.rows[rows[i]]),
            index=int(rows[i]),
            position_error=float(e[i]),
            orientation_error=None if ang is None or not np.isfinite(ang[i]) else float(ang[i]),
        )
        for i in idx
    )
    return out, thr


def _point_errors(sr: _SensorResiduals, threshold: float | None) -> tuple[FloatArray, float]:
    """Per row the distance of its used position components [m], and the threshold.

    Default threshold: ``3 sigma sqrt(k)``, with the robust sigma ``1.4826 · median(|r|)``
    over the weighted position components and k the used position rows per configuration.
    """
    dp = sr.points[:, :, sr.used]  # (Mu, K, used)
    e = np.sqrt(np.nansum(dp * dp, axis=(1, 2)))
    if threshold is None:
        flat = np.abs(dp[np.isfinite(dp)])
        sigma = 1.4826 * float(np.median(flat)) if flat.size else 0.0
        per_row = np.isfinite(dp).sum(axis=(1, 2))
        threshold = 3.0 * sigma * np.sqrt(max(int(np.max(per_row, initial=1)), 1))
    return e, threshold


def _contact_outliers(
    problem: CalibrationProblem,
    state: CalibrationState,
    obs: Observations,
    threshold: float | None,
) -> tuple[tuple[Outlier, ...], float]:
    """Outliers among the fixed-point and plane rows (residual norms, robust threshold)."""
    by_model = problem.residuals_by_model(state, obs)
    found: list[tuple[int, float]] = []
    thr_used = float("nan") if threshold is None else float(threshold)
    for model, rows in zip(problem.measurements, obs.samples, strict=True):
        if rows is None or rows.size == 0:
            continue
        r = by_model[model.name]
        e = np.sqrt(np.sum(r * r, axis=1))
        if threshold is None:
            sigma = 1.4826 * float(np.median(np.abs(r)))
            thr = 3.0 * sigma * np.sqrt(r.shape[1])
            thr_used = thr if not np.isfinite(thr_used) else max(thr_used, thr)
        else:
            thr = float(threshold)
        if thr > 0:
            found += [(int(rows[i]), float(e[i])) for i in np.flatnonzero(e > thr)]
    found.sort(key=lambda t: -t[1])
    return (
        tuple(Outlier(int(obs.rows[i]), i, err, None) for i, err in found),
        thr_used,
    )


def evaluation_setup(
    problem: CalibrationProblem, state: CalibrationState, data: MeasurementSet
) -> tuple[CalibrationProblem, CalibrationState, Observations]:
    """The problem, state and observations to evaluate ``state`` on (held-out) ``data``.

    When the measurement models that the registered types find in ``data`` are all models
    of ``problem`` (and the data fit it), these are ``problem`` and ``state`` themselves.
    Otherwise (another placement's fixed points, a test file without orientations...) a
    problem of those models is built, holding the calibrated robot, sensor frames and
    markers fixed, and its own nuisance blocks (the new fixed points and planes) are started
    from the calibrated model's predictions; the figures of :class:`ErrorReport` do not
    depend on them.

    Raises:
        DatasetError: ``data`` does not fit the problem (joints, marker count), or holds too
            few data for a measurement
            (:class:`~kalibrot_pin.exceptions.InsufficientData`).
    """
    if problem.chain_models:  # a tree: the same measurement models on other data
        return problem, state, problem.observations(data)
    obs = _fitting_observations(problem, data)
    options = problem.options.replace(
        orientation=problem.orientation if problem.orientation != "none" else "log",
        measurement_frame=problem.frame_of(state),
        markers=None,
        estimate=None,
        weights=None,
        bounds=None,
    )
    models = models_for_data(problem.tree, data, options)
    known = {m.name for m in problem.measurements}
    if obs is not None and {m.name for m in models} <= known:
        return problem, state, obs
    test = CalibrationProblem.build(problem.tree, models, options)
    shared = {b.name: state.values[b.name] for b in test.layout if b.name in state.layout}
    test = test.replace(initial=test.initial.replace(**shared))
    obs = test.observations(data)
    return test, test.initial_state(obs), obs


def _fitting_observations(problem: CalibrationProblem, data: MeasurementSet) -> Observations | None:
    """``problem``'s observations of ``data``, or None when the data do not fit it.

    Raises:
        InsufficientData: The data fit, but hold too few data for a measurement.
    """
    try:
        return problem.observations(data)
    except InsufficientData:
        raise
    except DatasetError:
        return None

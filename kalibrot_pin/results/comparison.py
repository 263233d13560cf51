"""Did the calibration help? The nominal and the calibrated model of a RESULT.json on new data.

:func:`compare_models` predicts the same measurements with both models of a
:class:`~kalibrot_pin.results.SavedResult`: the calibrated one (its robot, sensor frame,
markers and compliance) and the nominal robot with its own set-up fitted on the same
training data (RESULT.json ``nominal``, :func:`~kalibrot_pin.results.fit_nominal`). Each
gets its :class:`~kalibrot_pin.results.ErrorReport` and its ratios to the noise level the
fit estimated; the two are judged row by row (:data:`VERDICT_RULE`). ``kalibrot-pin
evaluate`` prints the :class:`ModelComparison`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.problem import (
    ORIENTATION_COMPONENTS,
    POSITION_COMPONENTS,
    CalibrationProblem,
    CalibrationState,
    FixedPointMeasurement,
    Observations,
    predicted_points,
)
from kalibrot_pin.results.errors import ErrorReport, _sensor_residuals, compute_errors
from kalibrot_pin.results.result_file import SavedResult

FloatArray = NDArray[np.float64]

VERDICT_SE = 2.0
"""A difference counts when its mean is beyond this many paired standard errors."""
VERDICT_RULE = (
    "per data row, the nominal model's error minus the calibrated model's (the squared point "
    "distance, the squared rotation angle without points, the distance from the socket's "
    "mean for fixed points): better when its mean is more than 2 standard errors of that "
    "mean above zero, worse when more than 2 below, no better otherwise"
)
POINT_RMS = math.sqrt(3.0)
"""RMS length of a 3-D error with ``sigma`` per coordinate, in sigmas."""
POINT_MEAN = math.sqrt(8.0 / math.pi)
"""Mean length of a 3-D error with ``sigma`` per coordinate, in sigmas."""
NOT_RECORDED = (
    "not recorded in this RESULT.json (written by an older version, or without the training "
    "data): only the calibrated model is evaluated"
)
_ORIENTATION_NAMES = frozenset(c for comps in ORIENTATION_COMPONENTS.values() for c in comps)


@dataclass(frozen=True, eq=False)
class ModelErrors:
    """One model's errors on the data.

    Attributes:
        which: ``"nominal"`` or ``"calibrated"``.
        model: The model's name (a file or a robot, and which model of which RESULT.json).
        setup: How its sensor frame, markers (fixed points, planes) were obtained.
        errors: Its :class:`ErrorReport` (rotation figures left out when the calibration
            fitted positions only: its tracked frame's rotation is then unknown).
        noise_ratio: Figure / what noise of the estimated level gives, per group
            (``position``: RMS / (sqrt(3) sigma), ``orientation``: the same in rotation,
            ``fixed_point``: consistency / (sqrt(8 / pi) sigma)); empty without a noise level.
        row_errors: Per data row the error the verdict compares (see :data:`VERDICT_RULE`:
            [m^2], [rad^2] or [m]).
        rows: The data rows (source-file rows) of :attr:`row_errors`.
    """

    which: str
    model: str
    setup: str
    errors: ErrorReport
    noise_ratio: dict[str, float] = field(default_factory=dict)
    row_errors: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)
    rows: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64), repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``which``, ``model``, ``setup``, the error report's keys, ``noise_ratio``."""
        return {
            "which": self.which,
            "model": self.model,
            "setup": self.setup,
            **self.errors.to_dict(),
            "noise_ratio": dict(self.noise_ratio),
        }


@dataclass(frozen=True, eq=False)
class ModelComparison:
    """The nominal and the calibrated model of a RESULT.json on the same data.

    Attributes:
        data: The data's name (a file, folders).
        n_samples: Configurations.
        calibrated: The calibrated model's :class:`ModelErrors`.
        nominal: The nominal model's, or None when RESULT.json does not record it.
        nominal_model: The nominal model's name (also without :attr:`nominal`).
        notes: What was left out and why (no nominal recorded, rotations not fitted...).
        noise: The noise level the fit estimated per group [m or rad per coordinate].
        figure: The figure the verdict compares: ``"position"``, ``"rotation"`` or
            ``"consistency"`` (None without a nominal model).
        verdict: ``"better"``, ``"no better"`` or ``"worse"`` (:data:`VERDICT_RULE`), or None.
        difference: Mean over rows of the nominal's minus the calibrated's row error.
        standard_error: Its standard error (the rows' standard deviation / sqrt(rows)).
        n_rows: The rows compared.
    """

    data: str
    n_samples: int
    calibrated: ModelErrors
    nominal: ModelErrors | None
    nominal_model: str
    notes: tuple[str, ...] = ()
    noise: dict[str, float] = field(default_factory=dict)
    figure: str | None = None
    verdict: str | None = None
    difference: float | None = None
    standard_error: float | None = None
    n_rows: int = 0

    def verdict_line(self) -> str:
        """The verdict in one line (why there is none without a nominal model)."""
        if self.nominal is None or self.verdict is None:
            return "verdict: none (no nominal model to compare with)"
        assert self.figure is not None
        nom, cal = _figure(self.nominal, self.figure), _figure(self.calibrated, self.figure)
        unit, scale = ("deg", math.degrees(1.0)) if self.figure == "rotation" else ("mm", 1e3)
        label = {"position": "position RMS", "rotation": "rotation RMS"}.get(
            self.figure, "fixed-point consistency"
        )
        sq = "" if self.figure == "consistency" else "^2"
        k = scale**2 if sq else scale
        return (
            f"verdict: {self.verdict}: {label} {cal * scale:.4g} {unit} calibrated against "
            f"{nom * scale:.4g} {unit} nominal; per row the nominal's error exceeds the "
            f"calibrated's by {(self.difference or 0.0) * k:.4g} {unit}{sq} on average "
            f"(standard error {(self.standard_error or 0.0) * k:.3g} {unit}{sq}, "
            f"{self.n_rows} rows)"
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``nominal`` and ``calibrated`` entries, the noise level, the verdict."""
        nominal = (
            self.nominal.to_dict()
            if self.nominal is not None
            else {"which": "nominal", "model": self.nominal_model, "position_rms": None}
        )
        return {
            "data": self.data,
            "n_samples": self.n_samples,
            "nominal": nominal,
            "calibrated": self.calibrated.to_dict(),
            "noise_level": dict(self.noise),
            "notes": list(self.notes),
            "verdict": self.verdict,
            "verdict_figure": self.figure,
            "verdict_difference": self.difference,
            "verdict_standard_error": self.standard_error,
            "verdict_rows": self.n_rows,
            "verdict_rule": VERDICT_RULE,
        }


def compare_models(
    saved: SavedResult,
    data: MeasurementSet,
    measurements: Mapping[str, Any] | None = None,
    *,
    names: Mapping[str, str] | None = None,
) -> ModelComparison:
    """The nominal and the calibrated model of ``saved`` on ``data``, side by side.

    Both predict with :meth:`SavedResult.problem_for` (nothing estimated; fixed points and
    planes of other placements started at each model's own predictions, which the figures
    do not depend on). The nominal model is RESULT.json's ``nominal`` entry: the nominal
    robot with the set-up fitted on the calibration's training data (never on ``data``).

    Args:
        saved: A RESULT.json (:func:`~kalibrot_pin.results.read_result`).
        data: The measurements to predict.
        measurements: Measurement options (known distances...), SI values.
        names: The models' names by ``"nominal"`` / ``"calibrated"`` (default: named after
            RESULT.json).

    Returns:
        The :class:`ModelComparison`.
    """
    names = dict(names or {})
    # a calibration of the positions: the tracked frame's rotation unknown, unless the data
    # hold orientations only (then they are judged with RESULT.json's marker rotation)
    fitted = _orientation_fitted(saved) or data.n_markers == 0
    noise = noise_levels(saved.payload)
    log = "rx" in list(saved.payload.get("weight_components") or [])
    cal_name = names.get("calibrated", f"the calibrated model of {saved.path}")
    calibrated = _model_errors(
        "calibrated", cal_name, "the robot and its set-up as calibrated (RESULT.json)",
        saved, data, measurements, fitted, noise, log,
    )  # fmt: skip
    nom_name = names.get("nominal", _nominal_name(saved))
    notes: list[str] = []
    if not fitted and _has_rotations(data):
        notes.append(
            "rotations not compared: the calibration fitted positions only, so the tracked "
            "frame's rotation is unknown to both models"
        )
    if saved.nominal is None:
        notes.insert(0, f"nominal: {NOT_RECORDED}")
        return ModelComparison(
            _data_name(data), data.n_samples, calibrated, None, nom_name, tuple(notes), noise
        )
    nominal = _model_errors(
        "nominal", nom_name, _nominal_setup(saved.nominal), saved.nominal, data, measurements,
        fitted, noise, log,
    )  # fmt: skip
    return ModelComparison(
        _data_name(data), data.n_samples, calibrated, nominal, nom_name, tuple(notes), noise,
        **_verdict(nominal, calibrated),
    )  # fmt: skip


def noise_levels(payload: Mapping[str, Any]) -> dict[str, float]:
    """``{group: sigma}`` [m or rad per coordinate] of RESULT.json's variance components."""
    vc = payload.get("variance_components")
    if not isinstance(vc, Mapping):
        return {}
    out = {}
    for g, s in zip(vc.get("groups") or [], vc.get("sigma") or [], strict=False):
        if isinstance(s, (int, float)) and math.isfinite(float(s)) and float(s) > 0:
            out[str(g)] = float(s)
    return out


# ------------------------------------------------------------------------- one model
def _model_errors(
    which: str,
    name: str,
    setup: str,
    saved: SavedResult,
    data: MeasurementSet,
    measurements: Mapping[str, Any] | None,
    orientation_fitted: bool,
    noise: Mapping[str, float],
    log: bool,
) -> ModelErrors:
    """One model's errors, noise ratios and row errors on ``data``."""
    problem = saved.problem_for(data, measurements)
    obs = problem.observations(data)
    state = problem.initial_state(obs)
    errors = compute_errors(problem, state, obs)
    if not orientation_fitted:
        errors = _positions_only(errors)
    rows, values = _row_errors(problem, state, obs, errors)
    return ModelErrors(which, name, setup, errors, _noise_ratios(errors, noise, log), values, rows)


def _positions_only(errors: ErrorReport) -> ErrorReport:
    """The report without its rotation figures (a calibration of the positions alone)."""
    if errors.orientation_rms is None:
        return errors
    keep = [c for c in errors.components if c in POSITION_COMPONENTS]
    return dataclasses.replace(
        errors,
        components=tuple(keep),
        mse={c: errors.mse[c] for c in keep},
        r2={c: errors.r2[c] for c in keep},
        orientation_rms=None,
        max_orientation_error=None,
    )


def _noise_ratios(errors: ErrorReport, noise: Mapping[str, float], log: bool) -> dict[str, float]:
    """The figures against what noise of the estimated level gives (see :class:`ModelErrors`)."""
    out: dict[str, float] = {}
    if errors.position_rms is not None and "position" in noise:
        out["position"] = errors.position_rms / (POINT_RMS * noise["position"])
    if errors.orientation_rms is not None and "orientation" in noise and log:
        out["orientation"] = errors.orientation_rms / (POINT_RMS * noise["orientation"])
    if errors.consistency is not None and "fixed_point" in noise:
        out["fixed_point"] = errors.consistency / (POINT_MEAN * noise["fixed_point"])
    return out


def _row_errors(
    problem: CalibrationProblem, state: CalibrationState, obs: Observations, errors: ErrorReport
) -> tuple[NDArray[np.int64], FloatArray]:
    """(source rows, per-row error) of the verdict's figure (see :data:`VERDICT_RULE`)."""
    if problem.sensor is not None:
        sr = _sensor_residuals(problem, state, obs)
        rows = np.asarray(obs.rows, dtype=np.int64)[sr.rows]
        if problem.n_markers:
            d2 = np.sum(sr.points * sr.points, axis=2)  # (Mu, K), NaN where not measured
            return rows, np.nanmean(d2, axis=1)
        if sr.angle is not None and errors.orientation_rms is not None:
            return rows, sr.angle**2
        return np.zeros(0, dtype=np.int64), np.zeros(0)  # pragma: no cover - a sensor measures
    return _fixed_point_rows(problem, state, obs)


def _fixed_point_rows(
    problem: CalibrationProblem, state: CalibrationState, obs: Observations
) -> tuple[NDArray[np.int64], FloatArray]:
    """Per row of the fixed points, the distance [m] of its predicted point from their mean."""
    seen = problem.deflected(state, obs)  # the joint values the geometry sees
    rows: list[NDArray[np.int64]] = []
    dist: list[FloatArray] = []
    for model, idx in zip(problem.measurements, seen.samples, strict=True):
        if not isinstance(model, FixedPointMeasurement) or idx is None or idx.size == 0:
            continue
        p = predicted_points(state, seen.q[idx], model.marker)
        dist.append(np.linalg.norm(p - p.mean(axis=0), axis=1))
        rows.append(np.asarray(obs.rows, dtype=np.int64)[idx])
    if not rows:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    return np.concatenate(rows), np.concatenate(dist)


# ---------------------------------------------------------------------------- verdict
def _verdict(nominal: ModelErrors, calibrated: ModelErrors) -> dict[str, Any]:
    """The verdict fields of :class:`ModelComparison` (paired over the rows both measure)."""
    figure = _verdict_figure(calibrated.errors)
    if (
        figure is None
        or nominal.rows.shape != calibrated.rows.shape
        or not np.array_equal(nominal.rows, calibrated.rows)
        or nominal.rows.size < 2
    ):
        return {}
    d = nominal.row_errors - calibrated.row_errors
    d = d[np.isfinite(d)]
    if d.size < 2:  # pragma: no cover - rows without a finite error
        return {}
    mean = float(np.mean(d))
    se = float(np.std(d, ddof=1) / math.sqrt(d.size))
    verdict = "better" if mean > VERDICT_SE * se else "worse" if mean < -VERDICT_SE * se else ""
    return {
        "figure": figure,
        "verdict": verdict or "no better",
        "difference": mean,
        "standard_error": se,
        "n_rows": int(d.size),
    }


def _verdict_figure(errors: ErrorReport) -> str | None:
    """The figure the verdict compares: positions, else rotations, else fixed points."""
    if errors.position_rms is not None:
        return "position"
    if errors.orientation_rms is not None:
        return "rotation"
    if errors.consistency is not None:
        return "consistency"
    return None


def _figure(entry: ModelErrors, figure: str) -> float:
    """The headline value [m or rad] of ``figure`` in an entry."""
    e = entry.errors
    value = {
        "position": e.position_rms,
        "rotation": e.orientation_rms,
        "consistency": e.consistency,
    }[figure]
    return float("nan") if value is None else float(value)


# ------------------------------------------------------------------------------ words
def _orientation_fitted(saved: SavedResult) -> bool:
    """Whether the calibration weighted an orientation component (True when not recorded)."""
    comps = saved.payload.get("weight_components")
    weights = saved.payload.get("weights")
    if not isinstance(comps, list) or not isinstance(weights, list) or len(comps) != len(weights):
        return True
    return any(
        c in _ORIENTATION_NAMES and isinstance(w, (int, float)) and w > 0
        for c, w in zip(comps, weights, strict=True)
    )


def _has_rotations(data: MeasurementSet) -> bool:
    """Whether ``data`` measure orientations."""
    return getattr(data, "rotations", None) is not None


def _nominal_name(saved: SavedResult) -> str:
    """The nominal model's default name: RESULT.json's robot and which model it is."""
    robot = saved.source if saved.source is not None else "the robot"
    return f"{robot} (the nominal robot of {saved.path})"


def _nominal_setup(nominal: SavedResult) -> str:
    """How the nominal model's set-up was obtained, from its RESULT.json entry."""
    fitted = nominal.payload.get("fitted")
    train = nominal.payload.get("train")
    n = train.get("n_samples") if isinstance(train, Mapping) else None
    what = fitted if isinstance(fitted, str) and fitted else "its set-up"
    size = f" ({n} samples)" if isinstance(n, int) else ""
    return f"{what} fitted on the calibration's training data{size}, the robot nominal"


def _data_name(data: MeasurementSet) -> str:
    return str(data.source) if data.source else "the data"


__all__ = [
    "NOT_RECORDED",
    "POINT_MEAN",
    "POINT_RMS",
    "VERDICT_RULE",
    "VERDICT_SE",
    "ModelComparison",
    "ModelErrors",
    "compare_models",
    "noise_levels",
]

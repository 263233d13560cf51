"""How far a model is off the data: prediction errors and outlying configurations.

(Errors of the fit, not exceptions: those are in :mod:`kalibrot_pin.exceptions`.)

* :class:`ErrorReport` and :func:`compute_errors`: per-component MSE and R^2, position and
  rotation RMS on a set of measurements;
* :class:`Outlier` and :func:`find_outliers`: configurations whose point error exceeds a
  (by default robust) threshold.

Re-exported by :mod:`kalibrot_pin.results.result`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.geometry import se3
from kalibrot_pin.problem import CalibrationProblem, CalibrationState, Observations
from kalibrot_pin.results.records import _f

__all__ = ["ErrorReport", "Outlier", "compute_errors", "find_outliers"]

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
            signal = se3.log3(obs.rotations)
        else:
            assert obs.quaternions is not None
            signal = obs.quaternions
        for c, name in enumerate(comps[3:]):
            mse[name] = float(np.mean(o[:, c] ** 2))
            y = signal[:, c]
            sst = float(np.sum((y - y.mean()) ** 2))
            r2[name] = 1.0 - float(np.sum(o[:, c] ** 2)) / sst if sst > 1e-300 else None
        _, R_pred = problem.predict(state, obs.q)
        ang = np.linalg.norm(se3.log3(np.einsum("mji,mjk->mik", obs.rotations, R_pred)), axis=1)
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
        ang = np.linalg.norm(se3.log3(np.einsum("mji,mjk->mik", obs.rotations, R_pred)), axis=1)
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

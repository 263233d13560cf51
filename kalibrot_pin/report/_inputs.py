"""What the report reads from a result: its dictionary, residuals and error statistics.

The residuals before and after calibration, the names of their components, and the position
and orientation errors computed from them.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import OutputError

FloatArray = NDArray[np.float64]
logger = logging.getLogger("kalibrot_pin.report")  # one logger for the package, as before


def result_dict(result: Any) -> dict[str, Any]:
    """The plain dictionary of a result: ``result.to_dict()``, or ``result`` if a mapping."""
    if isinstance(result, Mapping):
        return dict(result)
    if hasattr(result, "to_dict"):
        return dict(result.to_dict())
    raise OutputError(
        f"`result` must be a CalibrationResult or its to_dict() mapping, got {type(result).__name__}"
    )


def _residual_pair(result: Any, data: Any) -> tuple[FloatArray, FloatArray] | None:
    """(before, after) residuals (M, c) of the nominal and calibrated models on ``data``."""
    problem = getattr(result, "problem", None)
    if data is None or problem is None or not hasattr(result, "residuals"):
        return None
    try:
        obs = problem.observations(data)
        before = problem.residuals(problem.initial_state(obs), obs)
        after = result.residuals(data)
    except Exception as err:  # a result of another layout: leave the figure out
        logger.warning("residuals not available for the report: %s", err)
        return None
    return np.asarray(before, dtype=float), np.asarray(after, dtype=float)


def _component_names(result: Any, c: int) -> list[str]:
    names = list(getattr(getattr(result, "problem", None), "component_names", ()) or ())
    if len(names) == c:
        return names
    n_markers = int(getattr(getattr(result, "problem", None), "n_markers", 0) or 0)
    if n_markers > 1 and len(names) >= 3 and c == 3 * n_markers + len(names) - 3:
        pos = [f"{a}{k + 1}" for k in range(n_markers) for a in "xyz"]
        return pos + names[3:]
    return [f"r{k + 1}" for k in range(c)]


def _error_stats(res: FloatArray, names: Sequence[str]) -> dict[str, float | None]:
    """Position RMS / max [m] and orientation RMS [rad] from residuals (M, c)."""
    pos_cols = [k for k, s in enumerate(names) if s[:1] in "xyz" and s[1:].isdigit() or s in "xyz"]
    out: dict[str, float | None] = {"position_rms": None, "max_position_error": None}
    if pos_cols and len(pos_cols) % 3 == 0:
        P = res[:, pos_cols].reshape(res.shape[0], -1, 3)
        d = np.linalg.norm(P, axis=2)
        out["position_rms"] = float(np.sqrt(np.mean(d**2)))
        out["max_position_error"] = float(d.max())
    rot = [k for k, s in enumerate(names) if s in ("rx", "ry", "rz")]
    out["orientation_rms"] = (
        float(np.sqrt(np.mean(np.sum(res[:, rot] ** 2, axis=1)))) if len(rot) == 3 else None
    )
    return out


def _nan(v: Any, default: float) -> float:
    return default if v is None else float(v)

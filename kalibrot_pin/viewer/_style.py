"""Colours and materials of the 3-D view, and meshcat's lazy import."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from kalibrot_pin.exceptions import ModelError

RGBA = tuple[float, float, float, float]

NOMINAL_COLOR: RGBA = (0.62, 0.64, 0.68, 0.45)
CALIBRATED_COLOR: RGBA = (1.0, 0.5, 0.05, 1.0)
MEASURED_COLOR: RGBA = (0.1, 0.7, 0.2, 1.0)
PREDICTED_COLOR: RGBA = (0.6, 0.2, 0.8, 1.0)
ERROR_COLOR: RGBA = (0.85, 0.1, 0.1, 1.0)
FIXED_POINT_COLOR: RGBA = (0.1, 0.35, 0.85, 1.0)
PLANE_COLOR: RGBA = (0.3, 0.55, 0.9, 0.35)
ROOT = ("meshcat",)
MAX_SPHERES = 5000
_INSTALL_HINT = "the 3-D view needs meshcat: pip install 'meshcat>=0.3.2'"


def _import_meshcat() -> Any:
    try:
        import meshcat
        import meshcat.geometry  # noqa: F401
    except ImportError as err:  # pragma: no cover - meshcat is a core dependency
        raise ImportError(_INSTALL_HINT) from err
    return meshcat


def _hex(rgba: Sequence[float]) -> int:
    r, g, b = (int(round(255 * min(max(float(c), 0.0), 1.0))) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


def _material(rgba: Sequence[float], kind: str = "phong") -> Any:
    mg = _import_meshcat().geometry
    opts: dict[str, Any] = {"color": _hex(rgba)}
    if len(rgba) > 3 and float(rgba[3]) < 1.0:
        opts.update(transparent=True, opacity=float(rgba[3]))
    if kind == "line":
        return mg.LineBasicMaterial(**opts, linewidth=2)
    return mg.MeshPhongMaterial(**opts)


def _check_rgba(value: Sequence[float], name: str) -> RGBA:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 3:
        arr = np.append(arr, 1.0)
    if arr.size != 4 or np.any(arr < 0.0) or np.any(arr > 1.0):
        raise ModelError(
            f"`{name}` must be an RGB or RGBA tuple of values in [0, 1], got {value!r}"
        )
    return (float(arr[0]), float(arr[1]), float(arr[2]), float(arr[3]))

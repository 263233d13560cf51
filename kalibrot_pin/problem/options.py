"""The options of :meth:`kalibrot_pin.problem.CalibrationProblem.create`, checked and parsed.

Each function turns one user-facing option (the measurement frame, the markers, the
estimate mask, the weights, the bounds) into arrays, or raises
:class:`~kalibrot_pin.exceptions.ProblemError` naming the option and what was expected.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import ProblemError

if TYPE_CHECKING:
    from kalibrot_pin.problem.problem import CalibrationProblem

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

DEFAULT_LENGTH_BOUND = 0.1
"""Half-width [m] of the default bounds of a DH length (``d``, ``a``) around its nominal."""
DEFAULT_ANGLE_BOUND = 0.3
"""Half-width [rad] of the default bounds of a DH angle around its nominal."""
POSITION_COMPONENTS: tuple[str, ...] = ("x", "y", "z")
ORIENTATION_COMPONENTS: dict[str, tuple[str, ...]] = {
    "log": ("rx", "ry", "rz"),
    "quaternion": ("qx", "qy", "qz", "qw"),
    "none": (),
}
FD_STEP = 1e-6
"""Step of the central differences of ``jacobian_method="fd"``."""


def check_pose(T: FloatArray, name: str) -> None:
    """Raise unless ``T`` is a finite (4, 4) homogeneous transform with a rotation part."""
    if not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise ProblemError(f"`{name}` must be a finite homogeneous transform")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise ProblemError(f"`{name}` rotation part is not a rotation matrix")


def measurement_frame_option(value: str | ArrayLike) -> tuple[FloatArray, bool, bool]:
    """``measurement_frame`` -> (initial frame (4, 4), register it?, estimate it?)."""
    if isinstance(value, str):
        if value == "estimate":
            return np.eye(4), True, True
        if value == "identity":
            return np.eye(4), False, False
        raise ProblemError(
            f"`measurement_frame` must be 'estimate', 'identity' or a (4, 4) array, got {value!r}"
        )
    frame = np.array(value, dtype=float)
    if frame.shape != (4, 4):
        raise ProblemError(f"`measurement_frame` must be (4, 4), got {frame.shape}")
    check_pose(frame, "measurement_frame")
    return frame, False, False


def markers_option(
    markers: str | ArrayLike | None, n_markers: int
) -> tuple[FloatArray, FloatArray, bool]:
    """``markers`` -> (positions (K, 3) [m], tracked-frame rotation R_X (3, 3), estimate?)."""
    R_X = np.eye(3)
    if markers is None or (isinstance(markers, str) and markers in ("none", "identity")):
        return np.zeros((n_markers, 3)), R_X, False
    if isinstance(markers, str):
        if markers != "estimate":
            raise ProblemError(f"`markers` must be 'estimate', 'none' or arrays, got {markers!r}")
        return np.zeros((n_markers, 3)), R_X, True
    arr = np.array(markers, dtype=float)
    if arr.ndim == 3 and arr.shape[1:] == (4, 4):
        for k in range(arr.shape[0]):
            check_pose(arr[k], f"markers[{k}]")
        mk = arr[:, :3, 3]
        if arr.shape[0]:
            R_X = arr[0, :3, :3]
    elif arr.ndim == 2 and arr.shape == (4, 4) and n_markers <= 1:
        check_pose(arr, "markers")
        mk = arr[None, :3, 3][:n_markers]
        R_X = arr[:3, :3]
    else:
        mk = arr.reshape(-1, 3) if arr.size else np.zeros((0, 3))
    if mk.shape[0] != n_markers:
        raise ProblemError(
            f"`markers` gives {mk.shape[0]} markers but the data have {n_markers} points"
        )
    return mk, R_X, False


def default_mask(
    kinds: tuple[str, ...], est_frame: bool, est_markers: bool, orientation: str
) -> BoolArray:
    """The default estimate mask: every DH parameter, plus the frame and markers if asked."""
    mask = np.array([k == "dh" for k in kinds])
    if est_frame:
        mask |= np.array([k == "frame" for k in kinds])
    if est_markers:
        mask |= np.array([k == "marker" for k in kinds])
        if orientation != "none":
            mask |= np.array([k == "marker_rot" for k in kinds])
    return mask


def mask_from(value: Sequence[str] | ArrayLike, names: tuple[str, ...], what: str) -> BoolArray:
    """A boolean mask over ``names`` from parameter names or a boolean array."""
    if isinstance(value, str):
        value = [value]
    arr = np.asarray(value)
    if arr.dtype == bool:
        if arr.shape == (len(names),):
            return arr.copy()
        raise ProblemError(f"`{what}` mask must have {len(names)} entries, got {arr.shape}")
    mask = np.zeros(len(names), dtype=bool)
    for s in list(value):  # type: ignore[arg-type]
        s = str(s)
        if s not in names:
            raise ProblemError(f"`{what}`: unknown parameter {s!r}; parameters are {list(names)}")
        mask[names.index(s)] = True
    return mask


def weights_option(
    weights: Mapping[str, float] | ArrayLike | None, comps: tuple[str, ...]
) -> FloatArray:
    """Per-component weights (3 + o,) from a mapping, numbers, or None (all ones)."""
    if weights is None:
        return np.ones(len(comps))
    if isinstance(weights, Mapping):
        unknown = [k for k in weights if k not in comps]
        if unknown:
            raise ProblemError(
                f"`weights`: unknown component(s) {unknown}; components are {list(comps)}"
            )
        return np.array([float(weights.get(c, 0.0)) for c in comps])
    hint = " (noise-level weights: auto_weights=True)" if isinstance(weights, str) else ""
    try:
        w = np.array(weights, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ProblemError(
            f"`weights` must be a mapping component -> weight or {len(comps)} numbers "
            f"({list(comps)}), got {weights!r}{hint}"
        ) from None
    if w.shape != (len(comps),):
        raise ProblemError(
            f"`weights` must have {len(comps)} entries ({list(comps)}), got {w.shape[0]}"
        )
    return w


def bounds_option(
    bounds: tuple[ArrayLike, ArrayLike] | Mapping[str, tuple[float, float]] | None,
    names: tuple[str, ...],
    n4: int,
    lower: FloatArray,
    upper: FloatArray,
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """(lower, upper, which are still the defaults) from the ``bounds`` option.

    ``lower``, ``upper`` are the default bounds (:func:`default_bounds`), updated in place.
    """
    defaulted = np.isfinite(lower) | np.isfinite(upper)
    if bounds is None:
        return lower, upper, defaulted
    N = len(names)
    if isinstance(bounds, Mapping):
        for key, (lo, hi) in bounds.items():
            if key not in names:
                raise ProblemError(
                    f"`bounds`: unknown parameter {key!r}; parameters are {list(names)}"
                )
            j = names.index(key)
            lower[j], upper[j] = float(lo), float(hi)
            defaulted[j] = False
        return lower, upper, defaulted
    try:
        lo_arr = np.array(bounds[0], dtype=float).reshape(-1)
        hi_arr = np.array(bounds[1], dtype=float).reshape(-1)
    except (TypeError, ValueError, IndexError) as err:
        raise ProblemError(f"`bounds` must be (lower, upper): {err}") from err
    if lo_arr.shape == (n4,) and hi_arr.shape == (n4,):
        lower[:n4], upper[:n4] = lo_arr, hi_arr
        defaulted[:] = False
    elif lo_arr.shape == (N,) and hi_arr.shape == (N,):
        lower, upper = lo_arr.copy(), hi_arr.copy()
        defaulted[:] = False
    else:
        raise ProblemError(
            f"`bounds` arrays must have {n4} (DH) or {N} entries, got "
            f"{lo_arr.shape} and {hi_arr.shape}"
        )
    return lower, upper, defaulted


def default_bounds(problem: CalibrationProblem) -> tuple[FloatArray, FloatArray]:
    """Default box bounds: DH lengths nominal +- 0.1 m, DH angles +- 0.3 rad, the rest free."""
    N = len(problem.parameter_names)
    lower = np.full(N, -np.inf)
    upper = np.full(N, np.inf)
    x = problem.model.vector
    for j, name in enumerate(problem.model.parameter_names):
        half = (
            DEFAULT_LENGTH_BOUND
            if name[0] in ("d", "a") and not name.startswith("alpha")
            else DEFAULT_ANGLE_BOUND
        )
        lower[j], upper[j] = x[j] - half, x[j] + half
    return lower, upper


__all__ = [
    "FD_STEP",
    "ORIENTATION_COMPONENTS",
    "POSITION_COMPONENTS",
    "DEFAULT_ANGLE_BOUND",
    "DEFAULT_LENGTH_BOUND",
    "bounds_option",
    "check_pose",
    "default_bounds",
    "default_mask",
    "markers_option",
    "mask_from",
    "measurement_frame_option",
    "weights_option",
]

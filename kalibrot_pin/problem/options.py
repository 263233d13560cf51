"""The options of :meth:`kalibrot_pin.problem.CalibrationProblem.create`, checked and parsed.

Each function turns one user-facing option (the measurement frame, the markers, the
estimate mask, the weights, the bounds, the known distances and planes) into arrays, or
raises :class:`~kalibrot_pin.exceptions.ProblemError` naming the option and what was
expected.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import ProblemError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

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


KNOWN_NOISE_WEIGHT = 1e-6
"""Starting weight of the rows normalised by a given standard deviation (a known distance,
a prior): the weight of unit-noise rows against rows of 1 mm (1 mrad) noise of weight 1.
Noise-level weights replace it by the estimated noise of the reference group."""


def weights_option(
    weights: Mapping[str, float] | ArrayLike | str | None,
    comps: tuple[str, ...],
    selectable: tuple[str, ...] = (),
    defaults: Mapping[str, float] | None = None,
) -> FloatArray:
    """Per-component weights over ``comps`` from a mapping, numbers, ``"unit"`` or None.

    None and ``"unit"`` give 1 to every component but those of ``defaults`` (the rows
    normalised by a known accuracy: :data:`KNOWN_NOISE_WEIGHT`). With a mapping, the
    ``selectable`` components (the pose components of a sensor) that it leaves out get 0
    (the mapping selects which ones are used); the others keep their default.
    """
    base = {c: 1.0 for c in comps}
    base.update({c: w for c, w in (defaults or {}).items() if c in base})
    if weights is None or (isinstance(weights, str) and weights == "unit"):
        return np.array([base[c] for c in comps])
    if isinstance(weights, Mapping):
        unknown = [k for k in weights if k not in comps]
        if unknown:
            raise ProblemError(
                f"`weights`: unknown component(s) {unknown}; components are {list(comps)}"
            )
        return np.array([float(weights.get(c, 0.0 if c in selectable else 1.0)) for c in comps])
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

    ``lower``, ``upper`` are the default bounds (the blocks' ``default_bounds``), updated in
    place; ``n4`` is the number of DH parameters (the first ``n4`` names).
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


def distances_option(
    distances: Mapping[tuple[str, str], float] | Sequence[tuple[str, str, float]] | None,
    std: float,
) -> tuple[tuple[str, str, float, float], ...]:
    """Known distances ``(a, b, d, std)`` [m] from ``{(a, b): d}`` or triples ``(a, b, d)``.

    A quadruple ``(a, b, d, std)`` (or a mapping value ``(d, std)``) gives the distance's
    own accuracy; otherwise ``std``.
    """
    if not distances:
        return ()
    items = (
        [(a, b, *(d if isinstance(d, (tuple, list)) else (d,))) for (a, b), d in distances.items()]
        if isinstance(distances, Mapping)
        else [tuple(x) for x in distances]
    )
    out = []
    for item in items:
        try:
            if len(item) not in (3, 4):
                raise ValueError
            a, b = item[0], item[1]
            d = float(item[2])  # type: ignore[arg-type]
            s = float(item[3]) if len(item) == 4 else float(std)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise ProblemError(
                f"`distances`: expected (a, b, distance[, std]) or {{(a, b): distance}}, got "
                f"{item!r}"
            ) from None
        if not (np.isfinite(d) and d > 0):
            raise ProblemError(f"`distances`: {a}:{b} must be a positive distance [m], got {d}")
        if not (np.isfinite(s) and s > 0):
            raise ProblemError(f"`distances`: {a}:{b} needs a positive accuracy [m], got {s}")
        if a == b:
            raise ProblemError(f"`distances`: {a}:{b} names the same point twice")
        out.append((str(a), str(b), d, s))
    return tuple(out)


def prior_option(
    prior: float | tuple[float, float] | Mapping[str, float] | None,
    names: tuple[str, ...],
    units: tuple[str, ...],
) -> FloatArray | None:
    """Tolerances (4 n,) [m, rad] of the DH parameters from the ``prior`` option.

    A number applies to lengths [m] and angles [rad] alike; a pair is (lengths, angles); a
    mapping name -> tolerance sets some parameters (the others get no prior: infinite).
    """
    if prior is None:
        return None
    if isinstance(prior, Mapping):
        sigma = np.full(len(names), np.inf)
        for key, value in prior.items():
            if key not in names:
                raise ProblemError(
                    f"`prior`: unknown DH parameter {key!r}; parameters are {list(names)}"
                )
            sigma[names.index(key)] = float(value)
    else:
        try:
            values = np.atleast_1d(np.asarray(prior, dtype=float))
            pair = tuple(float(v) for v in (values if values.size == 2 else np.repeat(values, 2)))
        except (TypeError, ValueError):
            raise ProblemError(
                f"`prior` must be a tolerance, (lengths, angles) or a mapping, got {prior!r}"
            ) from None
        if len(pair) != 2:
            raise ProblemError(f"`prior` must be (lengths [m], angles [rad]), got {prior!r}")
        sigma = np.array([pair[0] if u == "m" else pair[1] for u in units])
    if np.any(~(sigma > 0)):
        raise ProblemError(f"`prior` tolerances must be positive, got {prior!r}")
    return sigma


def planes_option(
    planes: Sequence[str] | Mapping[str, ArrayLike | None] | None,
) -> dict[str, FloatArray | None]:
    """Plane labels -> a given plane (4,) ``(n, d)`` (unit normal, offset [m]) or None."""
    if not planes:
        return {}
    if not isinstance(planes, Mapping):
        return {str(p): None for p in planes}
    out: dict[str, FloatArray | None] = {}
    for label, value in planes.items():
        if value is None:
            out[str(label)] = None
            continue
        v = np.array(value, dtype=float).reshape(-1)
        if v.shape != (4,) or not np.all(np.isfinite(v)):
            raise ProblemError(f"`planes`: {label!r} must be (n_x, n_y, n_z, d), got {value!r}")
        norm = float(np.linalg.norm(v[:3]))
        if not norm > 0:
            raise ProblemError(f"`planes`: {label!r} has a zero normal")
        out[str(label)] = np.concatenate([v[:3] / norm, [v[3] / norm]])
    return out


__all__ = [
    "FD_STEP",
    "KNOWN_NOISE_WEIGHT",
    "prior_option",
    "bounds_option",
    "check_pose",
    "distances_option",
    "markers_option",
    "mask_from",
    "measurement_frame_option",
    "planes_option",
    "weights_option",
]

"""The options of a calibration problem (:class:`ProblemOptions`), checked and parsed.

:class:`ProblemOptions` gathers what a problem estimates, weights and bounds, how its
orientation residuals and robust loss work, and the measurement options of the registered
measurement types (:attr:`ProblemOptions.measurements`). Each function below turns one of
them (the measurement frame, the markers, the estimate mask, the weights, the bounds) into
arrays, or raises :class:`~kalibrot_pin.exceptions.ProblemError` naming the option and
what was expected.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.problem.measurements import ORIENTATION_FORMS

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

FD_STEP = 1e-6
"""Step of the central differences of ``jacobian_method="fd"``."""
LOSSES: tuple[str, ...] = ("linear", "huber", "soft_l1")
"""Robust losses (SciPy's names)."""
DEFAULT_CHUNK = 4096
"""Samples per chunk when the residuals and normal equations are accumulated."""
JACOBIAN_METHODS: tuple[str, ...] = ("analytic", "fd")
"""How Jacobians are computed: exactly, or by central differences (for comparisons)."""


@dataclass(frozen=True)
class ProblemOptions:
    """What a calibration problem estimates, weights and bounds, and how (immutable).

    Attributes:
        estimate: Parameter names to estimate, or a boolean mask over the problem's
            parameter names. Default (None): every DH parameter of every chain (less those
            the set-up cannot determine, :attr:`CalibrationProblem.gauge`), the sensor
            frames if ``measurement_frame="estimate"``, the markers if
            ``markers="estimate"``; the unknown fixed points and planes always.
        weights: Per-component weights: a mapping ``{"x": 1, "y": 1, "rz": 1}`` (the
            sensor's pose components it leaves out get 0; ``fixed_point``, ``distance``,
            ``plane``, ``prior`` left out keep their default), a sequence over the
            problem's component names, or ``"unit"``. Default: ones (rows normalised by a
            given accuracy: :data:`KNOWN_NOISE_WEIGHT`).
        bounds: ``(lower, upper)`` over the DH parameters (4 n) or over all parameters, or
            a mapping name -> (lo, hi); DH parameters not given keep the default bounds
            (nominal +- 0.1 m / +- 0.3 rad). Only the ``"qp"`` solver enforces bounds.
        orientation: ``"log"`` (rotation-vector error), ``"quaternion"`` (Kalibrot's 4
            rows) or ``"none"``; ``"log"`` falls back to ``"none"`` without orientations.
        measurement_frame: ``"estimate"`` (registered, then estimated), ``"identity"``
            (fixed) or a fixed (4, 4) ``T_sensor_world``; with a sensor on the robot,
            ``"estimate"`` (the mount is estimated) or ``"identity"`` (the nominal mount).
        markers: ``"estimate"``, None / ``"none"`` (at the tool origin, fixed), or fixed
            positions (K, 3) / poses (K, 4, 4) in the tool frame.
        loss: ``"linear"``, ``"huber"`` or ``"soft_l1"`` (robust, by IRLS).
        loss_scale: Robust scale [m] (in weighted residual units), or None (automatic).
        identifiable_only: Estimate only an identifiable subset (pivoted QR).
        rank_tol: Relative singular-value threshold of the column-scaled Jacobian.
        chunk_size: Samples per chunk of the normal equations.
        jacobian_method: ``"analytic"`` or ``"fd"`` (central differences, for comparisons).
        compliance: Joint compliance (:class:`~kalibrot_pin.problem.blocks.ComplianceBlock`):
            False (none), True (every joint of the main chain) or the joint names whose
            compliance is estimated; the joints' torques come from ``gravity``.
        gravity: The torques the joints carry, an object with ``joint_names`` and
            ``torques(q) -> (M, n)`` [N·m, N] (a :class:`~kalibrot_pin.urdf.GravityModel`:
            the gravity torques of the robot's inertial model at its nominal geometry).
        measurements: The measurement options of the registered measurement types by name
            (:func:`kalibrot_pin.problem.measurements.measurement_options`), SI values:
            e.g. ``{"distance": [("hole_0", "hole_1", 0.05)], "prior": (0.002, 0.002),
            "point_at": {"A": (0.5, 0.1, 0.0)}}``.
    """

    estimate: Sequence[str] | ArrayLike | None = None
    weights: Mapping[str, float] | ArrayLike | str | None = None
    bounds: tuple[ArrayLike, ArrayLike] | Mapping[str, tuple[float, float]] | None = None
    orientation: str = "log"
    measurement_frame: str | ArrayLike = "estimate"
    markers: str | ArrayLike | None = "estimate"
    loss: str = "linear"
    loss_scale: float | None = None
    identifiable_only: bool = True
    rank_tol: float = 1e-7
    chunk_size: int = DEFAULT_CHUNK
    jacobian_method: str = "analytic"
    compliance: bool | Sequence[str] = False
    gravity: Any = None
    measurements: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name, value, choices in (
            ("orientation", self.orientation, ORIENTATION_FORMS),
            ("loss", self.loss, LOSSES),
            ("jacobian_method", self.jacobian_method, JACOBIAN_METHODS),
        ):
            if not isinstance(value, str) or value not in choices:
                raise ProblemError(f"unknown `{name}` {value!r}; expected one of {choices}")
        _check_loss_scale(self.loss_scale)
        _check_chunk_size(self.chunk_size)
        if not (isinstance(self.rank_tol, (int, float)) and 0 < self.rank_tol < 1):
            raise ProblemError(f"`rank_tol` must be in (0, 1), got {self.rank_tol!r}")
        if not isinstance(self.measurements, Mapping):
            raise ProblemError(
                "`measurements` must be a mapping option name -> value, got "
                f"{type(self.measurements).__name__}"
            )
        object.__setattr__(self, "measurements", dict(self.measurements))
        _check_compliance(self.compliance, self.gravity)
        if not isinstance(self.compliance, bool):
            object.__setattr__(self, "compliance", tuple(str(j) for j in self.compliance))

    def replace(self, **changes: Any) -> ProblemOptions:
        """A copy with some options changed."""
        import dataclasses

        return dataclasses.replace(self, **changes)


def _bool_or_names(value: Any) -> bool:
    """Whether ``value`` is a boolean or a sequence of joint names (not one string)."""
    if isinstance(value, bool):
        return True
    names = isinstance(value, Sequence) and not isinstance(value, str)
    return names and all(isinstance(j, str) for j in value)


def _check_compliance(compliance: Any, gravity: Any) -> None:
    """``compliance``: a boolean or joint names; with it, ``gravity`` gives the torques."""
    if not _bool_or_names(compliance):
        raise ProblemError(
            f"`compliance` must be True, False or a list of joint names, got {compliance!r}"
        )
    if compliance and gravity is None:
        raise ProblemError(
            "`compliance` needs the torques the joints carry: give `gravity` (an inertial "
            "model, kalibrot_pin.urdf.gravity_model(chain) or with inertias=...; CLI --inertias)"
        )
    if gravity is not None and not (
        callable(getattr(gravity, "torques", None)) and hasattr(gravity, "joint_names")
    ):
        raise ProblemError(
            "`gravity` must have `joint_names` and `torques(q)` (a kalibrot_pin.urdf.GravityModel), "
            f"got {type(gravity).__name__}"
        )


def _check_loss_scale(value: Any) -> None:
    """``loss_scale``: None (automatic) or a number > 0 [m]."""
    if value is not None and not (isinstance(value, (int, float)) and value > 0):
        raise ProblemError(f"`loss_scale` must be > 0 [m], got {value!r}")


def _check_chunk_size(value: Any) -> None:
    """``chunk_size``: an integer >= 1 (not a boolean)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProblemError(f"`chunk_size` must be an integer, got {value!r}")
    if value < 1:
        raise ProblemError(f"`chunk_size` must be >= 1, got {value}")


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
    if markers is None or isinstance(markers, str):
        return _named_markers(markers, n_markers)
    mk, R_X = _given_markers(np.array(markers, dtype=float), n_markers)
    if mk.shape[0] != n_markers:
        raise ProblemError(
            f"`markers` gives {mk.shape[0]} markers but the data have {n_markers} points"
        )
    return mk, R_X, False


def _named_markers(markers: str | None, n_markers: int) -> tuple[FloatArray, FloatArray, bool]:
    """``"estimate"``, None / ``"none"`` / ``"identity"``: markers at the tool origin."""
    if markers is not None and markers not in ("none", "identity"):
        if markers != "estimate":
            raise ProblemError(f"`markers` must be 'estimate', 'none' or arrays, got {markers!r}")
        return np.zeros((n_markers, 3)), np.eye(3), True
    return np.zeros((n_markers, 3)), np.eye(3), False


def _given_markers(arr: FloatArray, n_markers: int) -> tuple[FloatArray, FloatArray]:
    """Fixed markers: poses (K, 4, 4), one pose (4, 4) or positions -> (positions, R_X).

    The tracked frame's rotation is the first pose's (identity for positions).
    """
    R_X = np.eye(3)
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
    return mk, R_X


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
    if weights is None or (isinstance(weights, str) and weights == "unit"):
        base = {c: 1.0 for c in comps}
        base.update({c: w for c, w in (defaults or {}).items() if c in base})
        return np.array([base[c] for c in comps])
    if isinstance(weights, Mapping):
        return _mapped_weights(weights, comps, selectable)
    return _listed_weights(weights, comps)


def _mapped_weights(
    weights: Mapping[str, float], comps: tuple[str, ...], selectable: tuple[str, ...]
) -> FloatArray:
    """Weights from a mapping component -> weight (left-out ``selectable`` ones: 0, others 1)."""
    unknown = [k for k in weights if k not in comps]
    if unknown:
        raise ProblemError(
            f"`weights`: unknown component(s) {unknown}; components are {list(comps)}"
        )
    return np.array([float(weights.get(c, 0.0 if c in selectable else 1.0)) for c in comps])


def _listed_weights(weights: ArrayLike | str, comps: tuple[str, ...]) -> FloatArray:
    """Weights from one number per component, in the order of ``comps``."""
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


__all__ = [
    "DEFAULT_CHUNK",
    "FD_STEP",
    "JACOBIAN_METHODS",
    "LOSSES",
    "ProblemOptions",
    "KNOWN_NOISE_WEIGHT",
    "bounds_option",
    "check_pose",
    "markers_option",
    "mask_from",
    "measurement_frame_option",
    "weights_option",
]

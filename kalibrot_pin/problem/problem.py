"""The calibration problem: what is estimated, how residuals are weighted, and the model.

Measurement model (one configuration ``q``, K markers, frames named ``T_a_b`` as in
:mod:`kalibrot_pin.model.dh`)::

    p_k   = T_sensor_world · base · L_1(q_1) ··· L_n(q_n) · tool · m_k       (k = 1..K)
    R_obs = R_sensor_tool · R_X                                            (tracked frame)

``T_sensor_world`` is the **measurement frame** (pose of the model's world frame in the
sensor frame), ``m_k`` are the **marker positions** in the tool frame and ``R_X`` the
orientation of the tracked frame (marker 1) in the tool frame.

Parameter vector (:attr:`CalibrationProblem.parameter_names`), in this order:

* ``4 n`` DH parameters (``d1, theta1, a1, alpha1, ...``), **additive**;
* 6 ``base_*`` and 6 ``tool_*`` parameters of the model's own base and tool, local SE(3)
  increments ``T <- T · exp(xi)`` with ``xi = (x, y, z, rx, ry, rz)``;
* 6 ``frame_*`` parameters of the measurement frame, local increments;
* ``3 K`` marker positions ``marker<k>_x/y/z`` [m] in the tool frame, additive;
* 3 ``marker_rx/ry/rz``: local rotation increments of ``R_X`` (they only affect the
  orientation residuals; with ``orientation="none"`` they are not identifiable).

Residuals are *measured minus predicted*: ``r = p_meas - p`` for points; for orientation
``"log"`` the rotation-vector error ``r = -log(R_meas^T R_pred)``; for ``"quaternion"``
``r = q_meas - q_pred`` (Kalibrot's 4 rows ``qx, qy, qz, qw``) with the model quaternion's
sign aligned to the measured one. Per-component weights multiply squared residuals
(the paper's ``W^T W``). The cost is ``0.5 · sum_m rho(s_m)`` with ``s_m`` the weighted
squared norm of configuration ``m`` and ``rho`` the loss (identity for ``"linear"``).

Everything is vectorised over configurations and accumulated in chunks: the normal
equations ``H = J^T W J`` and ``g = J^T W r`` are formed chunk by chunk, never the tall
stacked Jacobian.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import BASE_TOOL_NAMES, DHModel, as_configurations, chain_pass
from kalibrot_pin.problem import assembly
from kalibrot_pin.problem.options import (
    FD_STEP,
    ORIENTATION_COMPONENTS,
    POSITION_COMPONENTS,
    bounds_option,
    default_bounds,
    default_mask,
    markers_option,
    mask_from,
    measurement_frame_option,
    weights_option,
)
from kalibrot_pin.problem.start import initial_state
from kalibrot_pin.problem.state import CalibrationState, NormalEquations, Observations

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

FRAME_NAMES: tuple[str, ...] = (
    "frame_x", "frame_y", "frame_z", "frame_rx", "frame_ry", "frame_rz",
)  # fmt: skip
MARKER_ROTATION_NAMES: tuple[str, ...] = ("marker_rx", "marker_ry", "marker_rz")
ORIENTATION_FORMS: tuple[str, ...] = ("log", "quaternion", "none")
LOSSES: tuple[str, ...] = ("linear", "huber", "soft_l1")
DEFAULT_CHUNK = 4096
"""Configurations per chunk when the residuals and normal equations are accumulated."""
JACOBIAN_METHODS: tuple[str, ...] = ("analytic", "fd")


def robust_rho(s: FloatArray, loss: str, scale: float) -> tuple[FloatArray, FloatArray]:
    """Loss ``rho(s)`` and its derivative ``rho'(s)`` of squared norms ``s`` (SciPy's forms).

    ``huber``: ``s`` if ``s <= c^2`` else ``2 c sqrt(s) - c^2``; ``soft_l1``:
    ``2 c^2 (sqrt(1 + s / c^2) - 1)``; ``linear``: ``s``. ``c = scale`` [m].
    """
    if loss == "linear":
        return s, np.ones_like(s)
    c2 = scale * scale
    if loss == "huber":
        small = s <= c2
        root = np.sqrt(np.maximum(s, c2))
        rho = np.where(small, s, 2.0 * scale * root - c2)
        return rho, np.where(small, 1.0, scale / root)
    if loss == "soft_l1":
        t = np.sqrt(1.0 + s / c2)
        return 2.0 * c2 * (t - 1.0), 1.0 / t
    raise ProblemError(f"unknown loss {loss!r}; expected one of {LOSSES}")


# --------------------------------------------------------------------------- problem
@dataclass(frozen=True, eq=False)
class CalibrationProblem:
    """What to estimate from which measurements (immutable). Build it with :meth:`create`.

    Attributes:
        model: Nominal DH model (initial guess), with its own base and tool.
        n_markers: Number of measured points per configuration K (>= 0).
        orientation: Orientation residual form: ``"log"``, ``"quaternion"`` or ``"none"``.
        estimate: Boolean mask over :attr:`parameter_names` (the paper's W_p).
        weights: Per-component weights, shape (3 + o,): x, y, z (for every marker) then the
            o orientation components (``rx, ry, rz`` or ``qx, qy, qz, qw``).
        lower, upper: Box bounds over :attr:`parameter_names` (coordinates of
            :meth:`CalibrationState.coordinates`); infinite on pose parameters.
        measurement_frame: Initial (or fixed) ``T_sensor_world`` (4, 4).
        register_frame: Initialise the measurement frame by rigid registration (Kabsch) of
            the nominal model's points onto the measurements, instead of ``measurement_frame``.
        markers: Initial (or fixed) marker positions in the tool frame (K, 3) [m].
        marker_rotation: Initial (or fixed) ``R_X`` (3, 3).
        loss: ``"linear"``, ``"huber"`` or ``"soft_l1"`` (robust, by IRLS).
        loss_scale: Robust scale [m] (in weighted residual units), or None for automatic
            (3 x the median per-configuration residual norm, refreshed at each iteration).
        identifiable_only: Estimate only an identifiable subset (pivoted QR) by default.
        rank_tol: Relative singular-value threshold of the column-scaled Jacobian.
        chunk_size: Configurations per chunk when accumulating the normal equations.
        jacobian_method: ``"analytic"`` or ``"fd"``.
        default_bounded: Mask over :attr:`parameter_names` of the bounds that are the
            defaults of :func:`default_bounds` (not given by the caller), or None (all
            given). A ``"qp"`` result names the estimated parameters that end on such a
            bound (:attr:`CalibrationResult.at_default_bounds`).
    """

    model: DHModel
    n_markers: int
    orientation: str
    estimate: BoolArray
    weights: FloatArray
    lower: FloatArray
    upper: FloatArray
    measurement_frame: FloatArray = field(default_factory=lambda: np.eye(4))
    register_frame: bool = False
    markers: FloatArray = field(default_factory=lambda: np.zeros((1, 3)))
    marker_rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    loss: str = "linear"
    loss_scale: float | None = None
    identifiable_only: bool = True
    rank_tol: float = 1e-7
    chunk_size: int = DEFAULT_CHUNK
    jacobian_method: str = "analytic"
    default_bounded: BoolArray | None = None

    def __post_init__(self) -> None:
        if self.orientation not in ORIENTATION_FORMS:
            raise ProblemError(
                f"unknown orientation form {self.orientation!r}; expected one of {ORIENTATION_FORMS}"
            )
        if self.loss not in LOSSES:
            raise ProblemError(f"unknown loss {self.loss!r}; expected one of {LOSSES}")
        if self.n_markers < 0:
            raise ProblemError(f"`n_markers` must be >= 0, got {self.n_markers}")
        if self.n_markers == 0 and self.orientation == "none":
            raise ProblemError("a problem needs measured points or an orientation form")
        N = len(self.parameter_names)
        if self.default_bounded is not None:
            db = np.array(self.default_bounded, dtype=bool)
            if db.shape != (N,):
                raise ProblemError(f"`default_bounded` must have shape ({N},), got {db.shape}")
            db.setflags(write=False)
            object.__setattr__(self, "default_bounded", db)
        for name in ("estimate", "lower", "upper"):
            arr = np.array(getattr(self, name), dtype=bool if name == "estimate" else float)
            if arr.shape != (N,):
                raise ProblemError(f"`{name}` must have shape ({N},), got {arr.shape}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if np.any(np.isnan(self.lower)) or np.any(np.isnan(self.upper)):
            raise ProblemError("bounds contain NaN")
        bad = np.flatnonzero(self.lower > self.upper)
        if bad.size:
            j = int(bad[0])
            raise ProblemError(
                f"parameter {self.parameter_names[j]}: lower bound {self.lower[j]} is above "
                f"upper bound {self.upper[j]}"
            )
        kinds = self.parameter_kinds
        boxed = np.array([k in ("dh", "marker") for k in kinds])
        finite = np.isfinite(self.lower) | np.isfinite(self.upper)
        bad = np.flatnonzero(finite & ~boxed)
        if bad.size:
            names = [self.parameter_names[j] for j in bad]
            raise ProblemError(
                "bounds apply to DH parameters and marker positions only; finite bounds given "
                f"for pose parameters {names}"
            )
        w = np.array(self.weights, dtype=float)
        n_w = 3 + len(ORIENTATION_COMPONENTS[self.orientation])
        if w.shape != (n_w,) or np.any(~np.isfinite(w)) or np.any(w < 0):
            raise ProblemError(
                f"`weights` must be {n_w} finite non-negative numbers "
                f"({self.component_names}), got {w.tolist()}"
            )
        w.setflags(write=False)
        object.__setattr__(self, "weights", w)
        frame = np.array(self.measurement_frame, dtype=float)
        if frame.shape != (4, 4):
            raise ProblemError(f"`measurement_frame` must be (4, 4), got {frame.shape}")
        object.__setattr__(self, "measurement_frame", frame)
        mk = np.array(self.markers, dtype=float).reshape(-1, 3)
        if mk.shape[0] != max(self.n_markers, 0):
            raise ProblemError(f"`markers` must be ({self.n_markers}, 3), got {mk.shape}")
        object.__setattr__(self, "markers", mk)
        R_X = np.array(self.marker_rotation, dtype=float)
        if R_X.shape != (3, 3):
            raise ProblemError(f"`marker_rotation` must be (3, 3), got {R_X.shape}")
        object.__setattr__(self, "marker_rotation", R_X)
        if self.loss_scale is not None and not self.loss_scale > 0:
            raise ProblemError(f"`loss_scale` must be > 0 [m], got {self.loss_scale}")
        if self.chunk_size < 1:
            raise ProblemError(f"`chunk_size` must be >= 1, got {self.chunk_size}")
        if self.jacobian_method not in JACOBIAN_METHODS:
            raise ProblemError(
                f"unknown `jacobian_method` {self.jacobian_method!r}; expected one of "
                f"{JACOBIAN_METHODS}"
            )

    # ------------------------------------------------------------------ construction
    @classmethod
    def create(
        cls,
        model: DHModel,
        *,
        n_markers: int = 1,
        orientation: str = "log",
        estimate: Sequence[str] | ArrayLike | None = None,
        weights: Mapping[str, float] | ArrayLike | None = None,
        bounds: tuple[ArrayLike, ArrayLike] | Mapping[str, tuple[float, float]] | None = None,
        measurement_frame: str | ArrayLike = "estimate",
        markers: str | ArrayLike | None = "estimate",
        loss: str = "linear",
        loss_scale: float | None = None,
        identifiable_only: bool = True,
        rank_tol: float = 1e-7,
        chunk_size: int = DEFAULT_CHUNK,
        jacobian_method: str = "analytic",
    ) -> CalibrationProblem:
        """Build a problem with sensible defaults.

        Args:
            model: Nominal DH model (initial guess).
            n_markers: Measured points per configuration K.
            orientation: ``"log"`` (default), ``"quaternion"`` or ``"none"``.
            estimate: Parameter names to estimate, or a boolean mask over
                :attr:`parameter_names`. Default: all DH parameters, plus the measurement
                frame if ``measurement_frame="estimate"`` and the markers if
                ``markers="estimate"``. The model's base/tool are fixed by default.
            weights: Per-component weights: a mapping ``{"x": 1, "y": 1, "rz": 1}`` (missing
                components get 0 when a mapping is given) or a sequence of 3 + o numbers.
                Default: all ones.
            bounds: ``(lower, upper)`` full vectors (over the 4 n DH parameters or over all
                parameters), or a mapping name -> (lo, hi). With a mapping (or None) every
                DH parameter left out keeps the **default** bounds: nominal +- 0.1 m for
                lengths, +- 0.3 rad for angles; marker positions and pose parameters are
                unbounded. Only the ``"qp"`` solver enforces bounds; its result names the
                estimated parameters that end on a default bound
                (:attr:`CalibrationResult.at_default_bounds`, also noted in its message).
            measurement_frame: ``"estimate"`` (initialised by registration), ``"identity"``
                (fixed) or a (4, 4) ``T_sensor_world`` (fixed unless listed in ``estimate``).
            markers: ``"estimate"`` (initialised at the tool origin, then refined by an
                alternating registration), None / ``"none"`` (markers at the tool origin,
                fixed), or (K, 3) positions / a list of (4, 4) poses (fixed unless listed).
            loss: ``"linear"``, ``"huber"`` or ``"soft_l1"``.
            loss_scale: Robust scale [m] or None (automatic).
            identifiable_only: Estimate only an identifiable subset.
            rank_tol: Relative singular value threshold for the rank.
            chunk_size: Configurations per chunk.
            jacobian_method: ``"analytic"`` (default) or ``"fd"``: central finite differences of
                the residuals (2 forward passes per parameter; for comparisons only).

        Returns:
            The problem.
        """
        if orientation not in ORIENTATION_FORMS:
            raise ProblemError(
                f"unknown orientation form {orientation!r}; expected one of {ORIENTATION_FORMS}"
            )
        n4 = model.n_params
        frame, register, est_frame = measurement_frame_option(measurement_frame)
        mk, R_X, est_markers = markers_option(markers, n_markers)
        probe = cls(
            model=model,
            n_markers=n_markers,
            orientation=orientation,
            estimate=np.zeros(n4 + 21 + 3 * n_markers, dtype=bool),
            weights=np.ones(3 + len(ORIENTATION_COMPONENTS[orientation])),
            lower=np.full(n4 + 21 + 3 * n_markers, -np.inf),
            upper=np.full(n4 + 21 + 3 * n_markers, np.inf),
            markers=mk,
        )
        names = probe.parameter_names
        if estimate is None:
            mask = default_mask(probe.parameter_kinds, est_frame, est_markers, orientation)
        else:
            mask = mask_from(estimate, names, "estimate")
        w = weights_option(weights, probe.component_names)
        lower, upper, defaulted = bounds_option(bounds, names, n4, *default_bounds(probe))
        return dataclasses.replace(
            probe,
            estimate=mask,
            weights=w,
            lower=lower,
            upper=upper,
            measurement_frame=frame,
            register_frame=register,
            marker_rotation=R_X,
            loss=loss,
            loss_scale=loss_scale,
            identifiable_only=identifiable_only,
            rank_tol=rank_tol,
            chunk_size=chunk_size,
            jacobian_method=jacobian_method,
            default_bounded=defaulted,
        )

    def replace(self, **changes: object) -> CalibrationProblem:
        """Return a copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ naming
    @property
    def parameter_names(self) -> tuple[str, ...]:
        """All parameter names (see the module docstring for the layout)."""
        names = list(self.model.parameter_names) + list(BASE_TOOL_NAMES) + list(FRAME_NAMES)
        for k in range(self.n_markers):
            names += [f"marker{k + 1}_x", f"marker{k + 1}_y", f"marker{k + 1}_z"]
        names += list(MARKER_ROTATION_NAMES)
        return tuple(names)

    @property
    def parameter_kinds(self) -> tuple[str, ...]:
        """Per parameter: ``dh``, ``base``, ``tool``, ``frame``, ``marker`` or ``marker_rot``."""
        kinds = ["dh"] * self.model.n_params + ["base"] * 6 + ["tool"] * 6 + ["frame"] * 6
        kinds += ["marker"] * (3 * self.n_markers)
        kinds += ["marker_rot"] * 3
        return tuple(kinds)

    @property
    def parameter_joints(self) -> tuple[str, ...]:
        """Per parameter, the joint (DH) or the object it belongs to."""
        out = []
        for name, kind in zip(self.parameter_names, self.parameter_kinds, strict=True):
            if kind == "dh":
                out.append(self.model.joint_names[int("".join(c for c in name if c.isdigit())) - 1])
            elif kind == "marker":
                out.append(name.split("_")[0])
            elif kind == "marker_rot":
                out.append("marker1")
            elif kind == "frame":
                out.append("measurement_frame")
            else:
                out.append(kind)
        return tuple(out)

    @property
    def component_names(self) -> tuple[str, ...]:
        """Residual component names: x, y, z then the orientation components."""
        return POSITION_COMPONENTS + ORIENTATION_COMPONENTS[self.orientation]

    @property
    def n_rows(self) -> int:
        """Residual rows per configuration: 3 K + orientation rows."""
        return 3 * self.n_markers + len(ORIENTATION_COMPONENTS[self.orientation])

    @property
    def row_weights(self) -> FloatArray:
        """Weights per residual row (n_rows,)."""
        o = len(ORIENTATION_COMPONENTS[self.orientation])
        return np.concatenate([np.tile(self.weights[:3], self.n_markers), self.weights[3 : 3 + o]])

    @property
    def estimated_names(self) -> tuple[str, ...]:
        """Names of the parameters asked to be estimated."""
        return tuple(n for n, e in zip(self.parameter_names, self.estimate, strict=True) if e)

    # ------------------------------------------------------------------ data
    def observations(self, data: MeasurementSet) -> Observations:
        """Validate ``data`` against the problem and return arrays in the model's joint order."""
        if not isinstance(data, MeasurementSet):
            raise DatasetError(f"`data` must be a MeasurementSet, got {type(data).__name__}")
        model = self.model
        if tuple(data.joint_names) != tuple(model.joint_names):
            if set(model.joint_names) <= set(data.joint_names):
                data = data.reorder_joints(model.joint_names)
            elif len(data.joint_names) == model.n_joints:
                pass  # positional match (e.g. q1..qn against named joints)
            else:
                raise DatasetError(
                    f"data joints {list(data.joint_names)} do not match the model's "
                    f"{list(model.joint_names)}"
                )
        q = as_configurations(model, data.q)
        if data.n_markers != self.n_markers:
            raise DatasetError(
                f"data{' ' + data.source if data.source else ''} have {data.n_markers} points "
                f"per configuration but the problem expects {self.n_markers}"
            )
        rot = data.rotations
        quat = None
        if self.orientation != "none":
            if rot is None:
                raise ProblemError(
                    f"orientation form {self.orientation!r} needs measured orientations, but the "
                    "data hold positions only; use orientation='none'"
                )
            quat = se3.quat_from_matrix(rot)
        else:
            rot = None
        rows = np.asarray(data.rows) if data.rows is not None else np.arange(2, len(q) + 2)
        return Observations(q, np.asarray(data.points), rot, quat, rows, data.source)

    def initial_state(self, obs: Observations) -> CalibrationState:
        """Starting point: nominal model, registered (or given) frame and markers.

        See :func:`kalibrot_pin.problem.start.initial_state`.
        """
        return initial_state(self, obs)

    # ------------------------------------------------------------------ model
    def predict(self, state: CalibrationState, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Predicted points (M, K, 3) [m] and tracked-frame rotations (M, 3, 3).

        Both in the sensor frame, for validated joint values ``q`` (M, n).
        """
        cp = chain_pass(state.sensor_model(), q, jacobian=False)
        pts = cp.position.T[:, None, :] + np.einsum("ijm,kj->mki", cp.rotation, state.markers)
        R = np.einsum("ijm,jk->mik", cp.rotation, state.marker_rotation)
        return pts, R

    def _chunk(
        self, state: CalibrationState, obs: Observations, jacobian: bool
    ) -> tuple[FloatArray, list[tuple[FloatArray | None, FloatArray | None]] | None]:
        return assembly.chunk(self, state, obs, jacobian)

    def residuals(self, state: CalibrationState, obs: Observations) -> FloatArray:
        """Unweighted residuals (M, n_rows): measured minus predicted, per configuration."""
        return assembly.residuals(self, state, obs)

    def jacobian(
        self, state: CalibrationState, obs: Observations, columns: ArrayLike | None = None
    ) -> FloatArray:
        """Jacobian of the *predictions* (M, n_rows, N) (for tests and small problems)."""
        return assembly.jacobian(self, state, obs, columns)

    def sq_norms(self, state: CalibrationState, obs: Observations) -> FloatArray:
        """Per-configuration weighted squared residual norms ``s_m`` (M,), FK only."""
        return assembly.sq_norms(self, state, obs)

    def normal_equations(
        self,
        state: CalibrationState,
        obs: Observations,
        columns: NDArray[np.int64],
        point_weights: FloatArray | None = None,
    ) -> NormalEquations:
        """Accumulate ``H = J^T W J`` and ``g = J^T W r`` over chunks of configurations.

        See :func:`kalibrot_pin.problem.assembly.normal_equations`.

        Args:
            state: Current parameters.
            obs: Observations.
            columns: Indices of the parameter columns (into :attr:`parameter_names`).
            point_weights: Optional per-configuration IRLS weights (M,).

        Returns:
            The :class:`NormalEquations` (``cost`` is the *linear* cost ``0.5 sum s_m``).
        """
        return assembly.normal_equations(self, state, obs, columns, point_weights)


__all__ = [
    "CalibrationProblem",
    "FD_STEP",
    "FRAME_NAMES",
    "JACOBIAN_METHODS",
    "LOSSES",
    "MARKER_ROTATION_NAMES",
    "ORIENTATION_FORMS",
    "robust_rho",
]

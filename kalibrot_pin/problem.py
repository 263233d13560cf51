"""The calibration problem: what is estimated, how residuals are weighted, and the model.

Measurement model (one configuration ``q``, K markers, frames named ``T_a_b`` as in
:mod:`kalibrot_pin.dh`)::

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

from kalibrot_pin import _se3
from kalibrot_pin.dh import BASE_TOOL_NAMES, DHModel
from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.kinematics import as_configurations, chain_pass, orientation_rows
from kalibrot_pin.measurements import MeasurementSet

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

FRAME_NAMES: tuple[str, ...] = (
    "frame_x", "frame_y", "frame_z", "frame_rx", "frame_ry", "frame_rz",
)  # fmt: skip
MARKER_ROTATION_NAMES: tuple[str, ...] = ("marker_rx", "marker_ry", "marker_rz")
ORIENTATION_FORMS: tuple[str, ...] = ("log", "quaternion", "none")
LOSSES: tuple[str, ...] = ("linear", "huber", "soft_l1")
POSITION_COMPONENTS: tuple[str, ...] = ("x", "y", "z")
ORIENTATION_COMPONENTS: dict[str, tuple[str, ...]] = {
    "log": ("rx", "ry", "rz"),
    "quaternion": ("qx", "qy", "qz", "qw"),
    "none": (),
}
DEFAULT_CHUNK = 4096
REGISTRATION_SAMPLES = 8192
"""At most this many (evenly strided) configurations register the initial frame and markers."""
JACOBIAN_METHODS: tuple[str, ...] = ("analytic", "fd")
FD_STEP = 1e-6
DEFAULT_LENGTH_BOUND = 0.1
DEFAULT_ANGLE_BOUND = 0.3


# --------------------------------------------------------------------------- helpers
def _cross_rows(u: FloatArray, v: FloatArray) -> FloatArray:
    """Cross product along axis 1 of (N, 3, M) arrays ``u`` with (3, M) ``v``."""
    return np.stack(
        [
            u[:, 1] * v[2] - u[:, 2] * v[1],
            u[:, 2] * v[0] - u[:, 0] * v[2],
            u[:, 0] * v[1] - u[:, 1] * v[0],
        ],
        axis=1,
    )


def adjoint(T: FloatArray) -> FloatArray:
    """(6, 6) adjoint of ``T`` acting on twists ``(v, w)``: ``T [xi] T^-1 = [Ad_T xi]``."""
    R = T[:3, :3]
    p = T[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[3:, 3:] = R
    A[:3, 3:] = _se3.skew(p) @ R
    return A


def kabsch(source: FloatArray, target: FloatArray) -> FloatArray:
    """Rigid transform (4, 4) ``T`` minimising ``sum ||T·source_i - target_i||^2`` (Kabsch).

    Args:
        source: Points (P, 3) [m] in the frame being registered (here: model world frame).
        target: The same points (P, 3) [m] measured in the target frame (the sensor frame).

    Returns:
        ``T_target_source`` (4, 4). Degenerate point sets (collinear, identical) give one of
        the minimisers.
    """
    cs = source.mean(axis=0)
    ct = target.mean(axis=0)
    C = (target - ct).T @ (source - cs)
    U, _, Vt = np.linalg.svd(C)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    return _se3.transform(R, ct - R @ cs)


def _project_rotation(M: FloatArray) -> FloatArray:
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


# --------------------------------------------------------------------------- state
@dataclass(frozen=True, eq=False)
class CalibrationState:
    """A point of the parameter space: model, measurement frame and markers (immutable).

    Attributes:
        model: The DH model (with its own ``base`` and ``tool``).
        frame: ``T_sensor_world`` (4, 4): pose of the model world frame in the sensor frame.
        markers: Marker positions in the tool frame, shape (K, 3) [m].
        marker_rotation: ``R_X`` (3, 3), orientation of the tracked frame in the tool frame.
    """

    model: DHModel
    frame: FloatArray
    markers: FloatArray
    marker_rotation: FloatArray

    def retract(self, delta: FloatArray) -> CalibrationState:
        """Apply a full-length increment (see the module docstring for the layout)."""
        n4 = self.model.n_params
        K = self.markers.shape[0]
        model = self.model
        changes: dict[str, object] = {}
        if np.any(delta[:n4]):
            changes["params"] = (model.vector + delta[:n4]).reshape(-1, 4)
        if np.any(delta[n4 : n4 + 6]):
            changes["base"] = model.base @ _se3.exp6(delta[n4 : n4 + 6])
        if np.any(delta[n4 + 6 : n4 + 12]):
            changes["tool"] = model.tool @ _se3.exp6(delta[n4 + 6 : n4 + 12])
        if changes:
            model = dataclasses.replace(model, **changes)  # type: ignore[arg-type]
        o = n4 + 12
        frame = self.frame @ _se3.exp6(delta[o : o + 6]) if np.any(delta[o : o + 6]) else self.frame
        o += 6
        markers = self.markers + delta[o : o + 3 * K].reshape(K, 3)
        o += 3 * K
        R_X = self.marker_rotation
        if delta.size > o and np.any(delta[o : o + 3]):
            R_X = R_X @ _se3.exp3(delta[o : o + 3])
        return CalibrationState(model, frame, markers, R_X)

    def coordinates(self, with_marker_rotation: bool = True) -> FloatArray:
        """Flat coordinates (N,) in the order of the parameter names.

        DH values, then (xyz, rotation vector) of base, tool, frame, the marker positions and
        the rotation vector of ``R_X``.
        """
        parts = [self.model.vector]
        for T in (self.model.base, self.model.tool, self.frame):
            parts += [T[:3, 3], _se3.log3(T[:3, :3])]
        parts.append(self.markers.reshape(-1))
        if with_marker_rotation:
            parts.append(_se3.log3(self.marker_rotation))
        return np.concatenate(parts)

    def marker_poses(self) -> list[FloatArray]:
        """Marker poses (4, 4) in the tool frame: marker 1 with ``R_X``, others identity."""
        out = []
        for k in range(self.markers.shape[0]):
            R = self.marker_rotation if k == 0 else np.eye(3)
            out.append(_se3.transform(R, self.markers[k]))
        if not out:
            out.append(_se3.transform(self.marker_rotation, np.zeros(3)))
        return out

    def sensor_model(self) -> DHModel:
        """The model with ``base`` replaced by ``T_sensor_world · base`` (cached)."""
        cached = self.__dict__.get("_sensor_model")
        if cached is None:
            cached = dataclasses.replace(self.model, base=self.frame @ self.model.base)
            object.__setattr__(self, "_sensor_model", cached)
        return cached


# --------------------------------------------------------------------------- observations
@dataclass(frozen=True, eq=False)
class Observations:
    """Validated measurement arrays, reordered to the model's joints (internal).

    Attributes:
        q: (M, n) joint values. points: (M, K, 3) [m]. rotations: (M, 3, 3) or None.
        quaternions: (M, 4) measured quaternions (x, y, z, w) or None. rows: (M,) source rows.
    """

    q: FloatArray
    points: FloatArray
    rotations: FloatArray | None
    quaternions: FloatArray | None
    rows: NDArray[np.int64]
    source: str | None

    @property
    def n_samples(self) -> int:
        """Number of configurations M."""
        return int(self.q.shape[0])

    def subset(self, idx: slice | NDArray[np.int64]) -> Observations:
        """Observations of a slice of configurations."""
        return Observations(
            self.q[idx],
            self.points[idx],
            None if self.rotations is None else self.rotations[idx],
            None if self.quaternions is None else self.quaternions[idx],
            self.rows[idx],
            self.source,
        )


@dataclass(frozen=True)
class NormalEquations:
    """Normal equations over a set of columns, accumulated over all configurations.

    Attributes:
        H: ``J^T W J`` (N, N). g: ``J^T W r`` (N,), r = measured - predicted.
        cost: ``0.5 sum rho(s_m)``. sq_norms: per-configuration weighted squared norm s_m (M,).
        n_residuals: Number of residual rows with non-zero weight.
        kinematics_time, accumulate_time: seconds spent in the chain pass / in forming H, g.
    """

    H: FloatArray
    g: FloatArray
    cost: float
    sq_norms: FloatArray
    n_residuals: int
    kinematics_time: float
    accumulate_time: float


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
        # measurement frame
        register = False
        est_frame = False
        if isinstance(measurement_frame, str):
            if measurement_frame == "estimate":
                frame, register, est_frame = np.eye(4), True, True
            elif measurement_frame == "identity":
                frame = np.eye(4)
            else:
                raise ProblemError(
                    f"`measurement_frame` must be 'estimate', 'identity' or a (4, 4) array, "
                    f"got {measurement_frame!r}"
                )
        else:
            frame = np.array(measurement_frame, dtype=float)
            if frame.shape != (4, 4):
                raise ProblemError(f"`measurement_frame` must be (4, 4), got {frame.shape}")
            _check_pose(frame, "measurement_frame")
        # markers
        est_markers = False
        R_X = np.eye(3)
        if markers is None or (isinstance(markers, str) and markers in ("none", "identity")):
            mk = np.zeros((n_markers, 3))
        elif isinstance(markers, str):
            if markers != "estimate":
                raise ProblemError(
                    f"`markers` must be 'estimate', 'none' or arrays, got {markers!r}"
                )
            mk = np.zeros((n_markers, 3))
            est_markers = True
        else:
            arr = np.array(markers, dtype=float)
            if arr.ndim == 3 and arr.shape[1:] == (4, 4):
                for k in range(arr.shape[0]):
                    _check_pose(arr[k], f"markers[{k}]")
                mk = arr[:, :3, 3]
                if arr.shape[0]:
                    R_X = arr[0, :3, :3]
            elif arr.ndim == 2 and arr.shape == (4, 4) and n_markers <= 1:
                _check_pose(arr, "markers")
                mk = arr[None, :3, 3][:n_markers]
                R_X = arr[:3, :3]
            else:
                mk = arr.reshape(-1, 3) if arr.size else np.zeros((0, 3))
            if mk.shape[0] != n_markers:
                raise ProblemError(
                    f"`markers` gives {mk.shape[0]} markers but the data have {n_markers} points"
                )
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
        N = len(names)
        kinds = probe.parameter_kinds
        # estimate mask
        if estimate is None:
            mask = np.array([k == "dh" for k in kinds])
            if est_frame:
                mask |= np.array([k == "frame" for k in kinds])
            if est_markers:
                mask |= np.array([k == "marker" for k in kinds])
                if orientation != "none":
                    mask |= np.array([k == "marker_rot" for k in kinds])
        else:
            mask = _mask_from(estimate, names, "estimate")
        # weights
        comps = probe.component_names
        if weights is None:
            w = np.ones(len(comps))
        elif isinstance(weights, Mapping):
            unknown = [k for k in weights if k not in comps]
            if unknown:
                raise ProblemError(
                    f"`weights`: unknown component(s) {unknown}; components are {list(comps)}"
                )
            w = np.array([float(weights.get(c, 0.0)) for c in comps])
        else:
            w = np.array(weights, dtype=float).reshape(-1)
            if w.shape != (len(comps),):
                raise ProblemError(
                    f"`weights` must have {len(comps)} entries ({list(comps)}), got {w.shape[0]}"
                )
        # bounds
        lower, upper = default_bounds(probe)
        defaulted = np.isfinite(lower) | np.isfinite(upper)
        if bounds is not None:
            if isinstance(bounds, Mapping):
                for key, (lo, hi) in bounds.items():
                    if key not in names:
                        raise ProblemError(
                            f"`bounds`: unknown parameter {key!r}; parameters are {list(names)}"
                        )
                    j = names.index(key)
                    lower[j], upper[j] = float(lo), float(hi)
                    defaulted[j] = False
            else:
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
            quat = _se3.quat_from_matrix(rot)
        else:
            rot = None
        rows = np.asarray(data.rows) if data.rows is not None else np.arange(2, len(q) + 2)
        return Observations(q, np.asarray(data.points), rot, quat, rows, data.source)

    def initial_state(self, obs: Observations) -> CalibrationState:
        """Starting point: nominal model, registered (or given) frame and markers."""
        state = CalibrationState(
            self.model, self.measurement_frame, self.markers.copy(), self.marker_rotation
        )
        kinds = self.parameter_kinds
        est_mk = any(e and k == "marker" for e, k in zip(self.estimate, kinds, strict=True))
        est_rx = any(e and k == "marker_rot" for e, k in zip(self.estimate, kinds, strict=True))
        if not (self.register_frame or est_mk or est_rx):
            return state
        if obs.n_samples > REGISTRATION_SAMPLES:  # a starting point: a strided subset will do
            stride = -(-obs.n_samples // REGISTRATION_SAMPLES)
            obs = obs.subset(slice(None, None, stride))
        cp = chain_pass(self.model, obs.q, jacobian=False)
        p_tool = cp.position.T  # (M, 3) world
        R_tool = np.moveaxis(cp.rotation, -1, 0)  # (M, 3, 3)
        K = self.n_markers
        markers = state.markers.copy()
        frame = state.frame
        if K == 0:
            if obs.rotations is not None:
                Rm = np.einsum("mij,mkj->ik", obs.rotations, R_tool @ state.marker_rotation)
                frame = _se3.transform(_project_rotation(Rm), np.zeros(3))
            return CalibrationState(state.model, frame, markers, state.marker_rotation)
        meas = obs.points.reshape(-1, 3)
        # alternate: rigid registration (Kabsch) given the markers, then the markers in
        # closed form (mean of the tool-frame points) given the frame
        for _ in range(200 if (est_mk and self.register_frame) else 1):
            if self.register_frame:
                pts = p_tool[:, None, :] + np.einsum("mij,kj->mki", R_tool, markers)
                frame = kabsch(pts.reshape(-1, 3), meas)
            if est_mk:
                Rf, tf = frame[:3, :3], frame[:3, 3]
                local = np.einsum("ji,mkj->mki", Rf, obs.points - tf) - p_tool[:, None, :]
                new = np.einsum("mji,mkj->mki", R_tool, local).mean(axis=0)
                change = float(np.abs(new - markers).max())
                markers = new
                if change < 1e-13:
                    break
        R_X = state.marker_rotation
        if est_rx and obs.rotations is not None:
            pred = frame[:3, :3] @ R_tool  # (M, 3, 3)
            R_X = _project_rotation(np.einsum("mji,mjk->ik", pred, obs.rotations))
        return CalibrationState(state.model, frame, markers, R_X)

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
        """Residuals (R, Mc) and, if asked, the Jacobian of the predictions on the *basis*.

        The basis columns (see :meth:`_basis_matrix`) are the chain's 4 n + 12 columns, then
        (K > 1) one column per marker coordinate, then (orientation measured) the 3 rotation
        increments of the tracked frame. The Jacobian comes as groups ``(position rows
        (Ng, 3 K, Mc) or None, orientation rows (Ng, o, Mc) or None)`` so that the normal
        equations are formed block by block, without stacking or copying the rows.
        """
        model = state.sensor_model()
        K = self.n_markers
        cp = chain_pass(model, obs.q, jacobian=jacobian, points=state.markers[:K])
        Mc = obs.q.shape[0]
        R_tool = cp.rotation  # (3, 3, Mc)
        o_rows = len(ORIENTATION_COMPONENTS[self.orientation])
        res = np.empty((3 * K + o_rows, Mc))
        for k in range(K):
            res[3 * k : 3 * k + 3] = obs.points[:, k, :].T - cp.points[k]
        R_pred = None
        if o_rows:
            R_pred = np.einsum("ijm,jk->ikm", R_tool, state.marker_rotation)
            if self.orientation == "log":
                assert obs.rotations is not None
                err = _se3.log3(np.einsum("mji,jkm->mik", obs.rotations, R_pred))
                res[3 * K :] = -err.T
            else:
                assert obs.quaternions is not None
                qm = _se3.quat_from_matrix(np.moveaxis(R_pred, -1, 0))
                flip = np.einsum("mi,mi->m", qm, obs.quaternions) < 0.0
                qm[flip] = -qm[flip]
                res[3 * K :] = (obs.quaternions - qm).T
        if not jacobian:
            return res, None
        assert cp.jacobian_points is not None and cp.jacobian_angular is not None
        groups: list[tuple[FloatArray | None, FloatArray | None]] = []
        J_o = None
        if o_rows:
            assert R_pred is not None
            J_o = self._orientation_rows(cp.jacobian_angular, R_pred, obs)
        groups.append((cp.jacobian_points if K else None, J_o))
        if K > 1:  # marker k moves point k only
            E = np.zeros((3 * K, 3 * K, Mc))
            for k in range(K):
                for a in range(3):
                    E[3 * k + a, 3 * k : 3 * k + 3] = R_tool[:, a]
            groups.append((E, None))
        if o_rows:  # tracked-frame rotation: world angular velocity R_tool R_X e_j
            assert R_pred is not None
            w = np.einsum("ijm,jk->kim", R_tool, state.marker_rotation)  # (3, 3, Mc)
            groups.append((None, self._orientation_rows(w, R_pred, obs)))
        return res, groups

    def _fd_chunk(
        self, state: CalibrationState, obs: Observations, columns: NDArray[np.int64]
    ) -> tuple[FloatArray, list[tuple[FloatArray | None, FloatArray | None]]]:
        """Residuals and the Jacobian of the predictions by central differences (baseline).

        Two forward passes per requested parameter, step :data:`FD_STEP` on the retraction
        (the same coordinates as the analytic Jacobian).
        """
        res, _ = self._chunk(state, obs, False)
        K3 = 3 * self.n_markers
        N = len(self.parameter_names)
        J = np.empty((columns.size, res.shape[0], res.shape[1]))
        for ci, c in enumerate(columns):
            d = np.zeros(N)
            d[c] = FD_STEP
            plus, _ = self._chunk(state.retract(d), obs, False)
            minus, _ = self._chunk(state.retract(-d), obs, False)
            J[ci] = (minus - plus) / (2.0 * FD_STEP)  # residual = measured - predicted
        return res, [(J[:, :K3] if K3 else None, J[:, K3:] if J.shape[1] > K3 else None)]

    def _basis_matrix(self, state: CalibrationState, columns: NDArray[np.int64]) -> FloatArray:
        """``S`` (Nb, Nc): each requested parameter column as a combination of basis columns.

        DH, base and tool columns are chain columns; a measurement-frame increment is the
        chain's base increment through ``Ad(base^-1)``; with one marker its coordinates are
        the tool translations; markers (K > 1) and the tracked-frame rotation have their own
        basis columns.
        """
        n4 = self.model.n_params
        N0 = n4 + 12
        K = self.n_markers
        o_rows = len(ORIENTATION_COMPONENTS[self.orientation])
        n_mk = 3 * K if K > 1 else 0
        S = np.zeros((N0 + n_mk + (3 if o_rows else 0), columns.size))
        kinds = self.parameter_kinds
        Ad = None
        for ci, c in enumerate(columns):
            kind = kinds[c]
            if kind in ("dh", "base", "tool"):
                S[c, ci] = 1.0
            elif kind == "frame":
                if Ad is None:
                    Ad = adjoint(_se3.inverse(state.model.base))
                S[n4 : n4 + 6, ci] = Ad[:, c - N0]
            elif kind == "marker":
                k, axis = divmod(int(c - (N0 + 6)), 3)
                if K == 1:
                    S[n4 + 6 + axis, ci] = 1.0
                else:
                    S[N0 + 3 * k + axis, ci] = 1.0
            elif o_rows:  # marker rotation (no effect on positions)
                S[N0 + n_mk + int(c - (N0 + 6 + 3 * K)), ci] = 1.0
        return S

    def _orientation_rows(self, w: FloatArray, R_pred: FloatArray, obs: Observations) -> FloatArray:
        if self.orientation == "log":
            return orientation_rows(w, R_pred, "log", obs.rotations)
        return orientation_rows(w, R_pred, "quaternion", obs.quaternions)

    def residuals(self, state: CalibrationState, obs: Observations) -> FloatArray:
        """Unweighted residuals (M, n_rows): measured minus predicted, per configuration."""
        out = np.empty((obs.n_samples, self.n_rows))
        for start in range(0, obs.n_samples, self.chunk_size):
            sl = slice(start, start + self.chunk_size)
            res, _ = self._chunk(state, obs.subset(sl), False)
            out[sl] = res.T
        return out

    def jacobian(
        self, state: CalibrationState, obs: Observations, columns: ArrayLike | None = None
    ) -> FloatArray:
        """Jacobian of the *predictions* (M, n_rows, N) (for tests and small problems)."""
        cols = np.arange(len(self.parameter_names)) if columns is None else np.asarray(columns)
        cols = cols.astype(np.int64)
        S = self._basis_matrix(state, cols)
        _, groups = self._chunk(state, obs, True)
        assert groups is not None
        K3 = 3 * self.n_markers
        R = self.n_rows
        M = obs.n_samples
        blocks = []
        for Jp, Jo in groups:
            ng = (Jp if Jp is not None else Jo).shape[0]  # type: ignore[union-attr]
            blk = np.zeros((ng, R, M))
            if Jp is not None:
                blk[:, :K3] = Jp
            if Jo is not None:
                blk[:, K3:] = Jo
            blocks.append(blk)
        J = np.einsum("bc,brm->crm", S, np.concatenate(blocks, axis=0))
        return np.ascontiguousarray(np.moveaxis(J, (0, 1, 2), (2, 1, 0)))

    def sq_norms(self, state: CalibrationState, obs: Observations) -> FloatArray:
        """Per-configuration weighted squared residual norms ``s_m`` (M,), FK only."""
        w = self.row_weights
        out = np.empty(obs.n_samples)
        for start in range(0, obs.n_samples, self.chunk_size):
            sl = slice(start, start + self.chunk_size)
            res, _ = self._chunk(state, obs.subset(sl), False)
            out[sl] = w @ (res * res)
        return out

    def normal_equations(
        self,
        state: CalibrationState,
        obs: Observations,
        columns: NDArray[np.int64],
        point_weights: FloatArray | None = None,
    ) -> NormalEquations:
        """Accumulate ``H = J^T W J`` and ``g = J^T W r`` over chunks of configurations.

        The Gram matrix of the basis columns is accumulated block by block (one BLAS
        product per block and chunk, on views of the chain pass's arrays: no row is copied
        when the weights are all one), then ``H = S^T H_b S`` and ``g = S^T g_b`` with the
        small combination matrix ``S`` of :meth:`_basis_matrix`.

        Args:
            state: Current parameters.
            obs: Observations.
            columns: Indices of the parameter columns (into :attr:`parameter_names`).
            point_weights: Optional per-configuration IRLS weights (M,).

        Returns:
            The :class:`NormalEquations` (``cost`` is the *linear* cost ``0.5 sum s_m``).
        """
        import time

        w = self.row_weights
        K3 = 3 * self.n_markers
        columns = np.asarray(columns, dtype=np.int64)
        if self.jacobian_method == "fd":
            S = np.eye(columns.size)
        else:
            S = self._basis_matrix(state, columns)
        Nb = S.shape[0]
        Hb = np.zeros((Nb, Nb))
        gb = np.zeros(Nb)
        s_all = np.empty(obs.n_samples)
        unit = bool(np.all(w == 1.0)) and point_weights is None
        t_kin = t_acc = 0.0
        for start in range(0, obs.n_samples, self.chunk_size):
            sl = slice(start, start + self.chunk_size)
            t0 = time.perf_counter()
            groups: list[tuple[FloatArray | None, FloatArray | None]] | None
            if self.jacobian_method == "fd":
                res, groups = self._fd_chunk(state, obs.subset(sl), columns)
            else:
                res, groups = self._chunk(state, obs.subset(sl), True)
            t1 = time.perf_counter()
            assert groups is not None
            s_all[sl] = w @ (res * res)
            wr = None
            if not unit:
                pw = np.ones(res.shape[1]) if point_weights is None else point_weights[sl]
                wr = w[:, None] * pw[None, :]
            parts = []  # per group: (offset, [(flat rows, flat weighted rows, residual part)])
            off = 0
            for Jp, Jo in groups:
                ng = (Jp if Jp is not None else Jo).shape[0]  # type: ignore[union-attr]
                items = []
                for blk, rows in ((Jp, slice(0, K3)), (Jo, slice(K3, None))):
                    if blk is None or blk.shape[1] == 0:
                        continue
                    A = blk.reshape(ng, -1)
                    r = res[rows]
                    if wr is None:
                        items.append((rows, A, A, r.reshape(-1)))
                    else:
                        ww = wr[rows].reshape(-1)
                        items.append((rows, A, A * ww, (r * wr[rows]).reshape(-1)))
                parts.append((off, ng, items))
                off += ng
            for i, (oi, ni, items_i) in enumerate(parts):
                for _rows, A, _Aw, rw in items_i:
                    gb[oi : oi + ni] += A @ rw
                for oj, nj, items_j in parts[i:]:
                    blk_h = np.zeros((ni, nj))
                    for rows_i, _A, Aw, _rw in items_i:
                        for rows_j, Aj, _Awj, _rwj in items_j:
                            if rows_i == rows_j:
                                blk_h += Aw @ Aj.T
                    Hb[oi : oi + ni, oj : oj + nj] += blk_h
                    if oj != oi:
                        Hb[oj : oj + nj, oi : oi + ni] += blk_h.T
            t_acc += time.perf_counter() - t1
            t_kin += t1 - t0
        H = S.T @ Hb @ S
        return NormalEquations(
            H=0.5 * (H + H.T),
            g=S.T @ gb,
            cost=0.5 * float(s_all.sum()),
            sq_norms=s_all,
            n_residuals=int(np.count_nonzero(w) * obs.n_samples),
            kinematics_time=t_kin,
            accumulate_time=t_acc,
        )


def _check_pose(T: FloatArray, name: str) -> None:
    if not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise ProblemError(f"`{name}` must be a finite homogeneous transform")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise ProblemError(f"`{name}` rotation part is not a rotation matrix")


def _mask_from(value: Sequence[str] | ArrayLike, names: tuple[str, ...], what: str) -> BoolArray:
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
    "FRAME_NAMES",
    "JACOBIAN_METHODS",
    "LOSSES",
    "MARKER_ROTATION_NAMES",
    "ORIENTATION_FORMS",
    "CalibrationProblem",
    "CalibrationState",
    "NormalEquations",
    "Observations",
    "adjoint",
    "default_bounds",
    "kabsch",
    "robust_rho",
]

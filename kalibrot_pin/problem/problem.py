"""The calibration problem: parameter blocks, measurement models, and what is estimated.

A :class:`CalibrationProblem` is a :class:`~kalibrot_pin.problem.layout.ParameterLayout` of
named parameter blocks (the DH table, the model's base and tool, each sensor's frame, each
marker, the tracked frame's rotation, fixed points, planes), a tuple of measurement models
(points and orientations in a sensor frame, fixed points, known distances, plane contacts;
:mod:`kalibrot_pin.problem.measurements`), and the options of the fit: the estimate mask
(the paper's W_p), per-component weights (the paper's ``W^T W``), box bounds, the robust
loss. The cost is ``0.5 · sum_m rho(s_m)`` with ``s_m`` the weighted squared norm of sample
``m`` of any model and ``rho`` the loss (identity for ``"linear"``).

Everything is vectorised over samples and accumulated in chunks: the normal equations
``H = J^T W J`` and ``g = J^T W r`` are formed chunk by chunk
(:mod:`kalibrot_pin.problem.assembly`), never the tall stacked Jacobian.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.geometry import quat_from_matrix
from kalibrot_pin.model import DHModel, as_configurations
from kalibrot_pin.problem import assembly, start
from kalibrot_pin.problem.blocks import (
    DHBlock,
    ParameterBlock,
    PointBlock,
    PoseBlock,
    RotationBlock,
)
from kalibrot_pin.problem.layout import ParameterLayout
from kalibrot_pin.problem.measurements import (
    DISTANCE_STD,
    ORIENTATION_COMPONENTS,
    ORIENTATION_FORMS,
    POSITION_COMPONENTS,
    DistanceMeasurement,
    FixedPointMeasurement,
    MeasurementModel,
    PlaneMeasurement,
    PriorMeasurement,
    SensorMeasurement,
)
from kalibrot_pin.problem.options import (
    KNOWN_NOISE_WEIGHT,
    bounds_option,
    distances_option,
    markers_option,
    mask_from,
    measurement_frame_option,
    planes_option,
    prior_option,
    weights_option,
)
from kalibrot_pin.problem.state import (
    BASE_BLOCK,
    DH_BLOCK,
    FRAME_BLOCK,
    MARKER_ROTATION_BLOCK,
    TOOL_BLOCK,
    CalibrationState,
    NormalEquations,
    Observations,
    frame_block,
    marker_block,
    plane_block,
    point_block,
)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

LOSSES: tuple[str, ...] = ("linear", "huber", "soft_l1")
DEFAULT_CHUNK = 4096
"""Samples per chunk when the residuals and normal equations are accumulated."""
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


RIGID_SAMPLES = 12
"""Random configurations on which :func:`rigid_parameters` compares the twists."""


def rigid_parameters(model: DHModel) -> tuple[str, ...]:
    """DH parameters whose change moves the whole robot rigidly (like its base).

    A parameter is *rigid* when the twist it induces on the tool (in the world frame, at the
    origin) is the same at every configuration: ``d1`` and ``theta1`` of a standard DH
    chain (they precede or commute with joint 1), all of link 1 in the modified convention.
    Nothing measured in the world alone (fixed points, planes) can tell such a change from
    a move of the world itself.
    """
    from kalibrot_pin.model import chain_pass

    rng = np.random.default_rng(0)
    q = rng.uniform(-2.0, 2.0, (RIGID_SAMPLES, model.n_joints))
    cp = chain_pass(model, q, jacobian=True)
    assert cp.jacobian_points is not None and cp.jacobian_angular is not None
    n4 = model.n_params
    w = cp.jacobian_angular[:n4]
    v = cp.jacobian_points[:n4, 0:3] - np.cross(w, cp.position[None], axis=1)
    twist = np.concatenate([v, w], axis=1)  # (4 n, 6, M)
    dev = np.abs(twist - twist[:, :, :1]).max(axis=(1, 2))
    size = np.abs(twist).max(axis=(1, 2))
    names = model.parameter_names
    return tuple(
        names[j] for j in range(n4) if size[j] > 0 and dev[j] <= 1e-9 * max(1.0, float(size[j]))
    )


def _legacy_kind(block: ParameterBlock) -> str:
    if block.kind in ("dh", "point", "plane") and block.role != "marker":
        return block.kind
    if block.kind == "pose":
        return block.name.split(":")[0]
    if block.kind == "rotation":
        return "marker_rot"
    return "marker"


# --------------------------------------------------------------------------- problem
@dataclass(frozen=True, eq=False)
class CalibrationProblem:
    """What to estimate from which measurements (immutable).

    Build it with :meth:`create` or :meth:`for_data`.

    Attributes:
        model: Nominal DH model (initial guess), with its own base and tool.
        layout: The parameter blocks (:attr:`parameter_names` is their flat vector).
        measurements: The measurement models.
        initial: Initial values of every block (nominal model, given or identity frames,
            markers; fixed points and planes are started from the data).
        estimate: Boolean mask over :attr:`parameter_names` (the paper's W_p).
        weights: Per-component weights over :attr:`component_names` (``x, y, z`` of every
            marker, the orientation components, then ``fixed_point``, ``distance``,
            ``plane`` as the models need them).
        lower, upper: Box bounds over :attr:`parameter_names` (coordinates of
            :meth:`CalibrationState.coordinates`); only additive blocks can be bounded.
        register: Frame blocks started by rigid registration (Kabsch) of the nominal
            model's points onto the measurements instead of their initial value.
        given: Blocks whose initial value was given and that are not started from the data
            (a known plane).
        loss: ``"linear"``, ``"huber"`` or ``"soft_l1"`` (robust, by IRLS).
        loss_scale: Robust scale [m] (in weighted residual units), or None for automatic.
        identifiable_only: Estimate only an identifiable subset (pivoted QR) by default.
        rank_tol: Relative singular-value threshold of the column-scaled Jacobian.
        chunk_size: Samples per chunk when accumulating the normal equations.
        jacobian_method: ``"analytic"`` or ``"fd"``.
        default_bounded: Mask over :attr:`parameter_names` of the bounds that are the
            blocks' defaults (not given by the caller), or None (all given). A ``"qp"``
            result names the estimated parameters that end on such a bound.
        gauge: Parameters the measurement set-up cannot determine by construction, with
            the reason (name -> reason), held at their nominal values by default: without a
            sensor frame, the DH parameters that move the robot rigidly (the world is
            where the fixed points and planes are); without a sensor or a known distance,
            one length that fixes the overall scale.
    """

    model: DHModel
    layout: ParameterLayout
    measurements: tuple[MeasurementModel, ...]
    initial: CalibrationState
    estimate: BoolArray
    weights: FloatArray
    lower: FloatArray
    upper: FloatArray
    register: tuple[str, ...] = ()
    given: tuple[str, ...] = ()
    loss: str = "linear"
    loss_scale: float | None = None
    identifiable_only: bool = True
    rank_tol: float = 1e-7
    chunk_size: int = DEFAULT_CHUNK
    jacobian_method: str = "analytic"
    default_bounded: BoolArray | None = None
    gauge: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise ProblemError(f"unknown loss {self.loss!r}; expected one of {LOSSES}")
        if not self.measurements:
            raise ProblemError("a problem needs at least one measurement model")
        names = {m.name for m in self.measurements}
        if len(names) != len(self.measurements):
            raise ProblemError("measurement models must have distinct names")
        for m in self.measurements:
            missing = [b for b in m.blocks if b not in self.layout]
            if missing:
                raise ProblemError(f"measurement {m.name!r} needs missing blocks {missing}")
        N = self.layout.size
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
        finite = np.isfinite(self.lower) | np.isfinite(self.upper)
        bad = np.flatnonzero(finite & ~self.layout.additive)
        if bad.size:
            names_ = [self.parameter_names[j] for j in bad]
            raise ProblemError(
                "bounds apply to DH parameters and point positions only; finite bounds given "
                f"for pose parameters {names_}"
            )
        w = np.array(self.weights, dtype=float)
        n_w = len(self.component_names)
        if w.shape != (n_w,) or np.any(~np.isfinite(w)) or np.any(w < 0):
            raise ProblemError(
                f"`weights` must be {n_w} finite non-negative numbers "
                f"({self.component_names}), got {w.tolist()}"
            )
        w.setflags(write=False)
        object.__setattr__(self, "weights", w)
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
        fixed_points: Sequence[str] = (),
        distances: Mapping[tuple[str, str], float] | Sequence[tuple[str, str, float]] | None = None,
        planes: Sequence[str] | Mapping[str, ArrayLike | None] | None = None,
        sensors: Sequence[str] | None = None,
        distance_std: float = DISTANCE_STD,
        prior: float | tuple[float, float] | Mapping[str, float] | None = None,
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
            n_markers: Points per configuration K measured by the sensor(s) (0: none).
            orientation: ``"log"`` (default), ``"quaternion"`` or ``"none"``: the form of the
                sensor's orientation residual (``"none"``: no orientation measured).
            estimate: Parameter names to estimate, or a boolean mask over
                :attr:`parameter_names`. Default: all DH parameters, the sensor frames if
                ``measurement_frame="estimate"``, the markers if ``markers="estimate"``,
                the fixed points and the planes that are not given. The model's base and
                tool are fixed by default.
            weights: Per-component weights: a mapping ``{"x": 1, "y": 1, "rz": 1}`` (the
                sensor's pose components it leaves out get 0; ``fixed_point``,
                ``distance``, ``plane`` left out keep 1) or a sequence over
                :attr:`component_names`. Default: all ones.
            bounds: ``(lower, upper)`` full vectors (over the 4 n DH parameters or over all
                parameters), or a mapping name -> (lo, hi). With a mapping (or None) every
                DH parameter left out keeps the **default** bounds: nominal +- 0.1 m for
                lengths, +- 0.3 rad for angles; points and pose parameters are unbounded.
                Only the ``"qp"`` solver enforces bounds.
            measurement_frame: ``"estimate"`` (initialised by registration), ``"identity"``
                (fixed) or a (4, 4) ``T_sensor_world`` (fixed unless listed in ``estimate``).
            markers: ``"estimate"`` (initialised at the tool origin, then refined by an
                alternating registration), None / ``"none"`` (markers at the tool origin,
                fixed), or (K, 3) positions / a list of (4, 4) poses (fixed unless listed).
            fixed_points: Labels of the fixed-point groups (the ``point`` column of the data):
                each group's configurations put marker 1 at one unknown point.
            distances: Known distances [m] between fixed points or markers:
                ``{("A", "B"): 0.05}`` names fixed points ``A``, ``B`` (or ``marker1``...).
            planes: Labels of the plane-contact groups (the ``plane`` column), or a mapping
                label -> a known plane ``(n_x, n_y, n_z, d)`` (``n · p = d`` in the world
                frame [m]) or None (unknown).
            sensors: Sensor labels (the ``sensor`` column): one frame block per sensor.
                Default: one sensor when there are measured points or orientations.
            distance_std: Accuracy [m] of the known distances that do not give their own
                (``{("A", "B"): (0.05, 1e-4)}``).
            prior: Tolerances of the nominal DH parameters (a regulariser, see
                :mod:`kalibrot_pin.problem.measurements.prior`): one number [m and rad], a
                pair (lengths [m], angles [rad]), or a mapping name -> tolerance. None: no
                prior.
            loss: ``"linear"``, ``"huber"`` or ``"soft_l1"``.
            loss_scale: Robust scale [m] or None (automatic).
            identifiable_only: Estimate only an identifiable subset.
            rank_tol: Relative singular value threshold for the rank.
            chunk_size: Samples per chunk.
            jacobian_method: ``"analytic"`` (default) or ``"fd"``: central finite
                differences of the residuals (2 forward passes per parameter; for
                comparisons only).

        Returns:
            The problem.
        """
        if orientation not in ORIENTATION_FORMS:
            raise ProblemError(
                f"unknown orientation form {orientation!r}; expected one of {ORIENTATION_FORMS}"
            )
        if n_markers < 0:
            raise ProblemError(f"`n_markers` must be >= 0, got {n_markers}")
        has_sensor = n_markers > 0 or orientation != "none"
        sensor_labels = tuple(sensors) if sensors is not None else (("",) if has_sensor else ())
        if sensor_labels and not has_sensor:
            raise ProblemError("sensors are given but nothing is measured in their frames")
        fixed = tuple(str(p) for p in fixed_points)
        plane_values = planes_option(planes)
        dists = distances_option(distances, distance_std)
        if not (sensor_labels or fixed or plane_values):
            raise ProblemError("a problem needs measured points or an orientation form")
        frame, register, est_frame = measurement_frame_option(measurement_frame)
        K = n_markers if sensor_labels else 0
        n_marker_blocks = max(K, 1 if (fixed or plane_values) else 0)
        mk, R_X, est_markers = markers_option(markers, n_marker_blocks)

        # the models, then the blocks they need
        models: list[MeasurementModel] = [
            SensorMeasurement(
                name="sensor" if not s else f"sensor:{s}",
                sensor=s,
                n_markers=K,
                orientation=orientation,
            )  # fmt: skip
            for s in sensor_labels
        ]
        models += [FixedPointMeasurement(name=f"fixed_point:{p}", label=p) for p in fixed]
        models += [PlaneMeasurement(name=f"plane:{p}", label=p) for p in plane_values]
        known_points = {point_block(p) for p in fixed} | {
            marker_block(k + 1) for k in range(n_marker_blocks)
        }
        for a, b, d, d_std in dists:
            ends = [x if x.startswith("marker") else point_block(x) for x in (a, b)]
            for x, blk in zip((a, b), ends, strict=True):
                if blk not in known_points:
                    raise ProblemError(
                        f"`distances`: {x!r} is neither a fixed point ({list(fixed)}) nor a "
                        f"marker (marker1..marker{n_marker_blocks})"
                    )
            models.append(
                DistanceMeasurement(
                    name=f"distance:{a}:{b}", a=ends[0], b=ends[1], distance=d, std=d_std
                )
            )
        sigma = prior_option(prior, model.parameter_names, DHBlock.of(model).units)
        if sigma is not None:
            finite = np.isfinite(sigma)
            models.append(
                PriorMeasurement(
                    name="prior",
                    nominal=np.where(finite, model.vector, 0.0),
                    sigma=np.where(finite, sigma, 1.0),
                )
            )

        blocks: list[ParameterBlock] = [
            DHBlock.of(model),
            PoseBlock(name=BASE_BLOCK, role="robot", owner="base", prefix="base"),
            PoseBlock(name=TOOL_BLOCK, role="robot", owner="tool", prefix="tool"),
        ]
        blocks += [
            PoseBlock(
                name=frame_block(s),
                role="sensor",
                owner="measurement_frame" if not s else s,
                prefix=FRAME_BLOCK if not s else f"{FRAME_BLOCK}_{s}",
            )  # fmt: skip
            for s in sensor_labels
        ]
        blocks += [
            PointBlock(
                name=marker_block(k + 1),
                role="marker",
                owner=marker_block(k + 1),
                prefix=marker_block(k + 1),
            )  # fmt: skip
            for k in range(n_marker_blocks)
        ]
        blocks.append(
            RotationBlock(
                name=MARKER_ROTATION_BLOCK, role="marker", owner="marker1", prefix="marker"
            )
        )
        for m in models:
            blocks += list(m.new_blocks())
        layout = ParameterLayout(tuple(blocks))

        values: dict[str, Any] = {
            DH_BLOCK: model.params,
            BASE_BLOCK: model.base,
            TOOL_BLOCK: model.tool,
            MARKER_ROTATION_BLOCK: R_X,
        }
        for s in sensor_labels:
            values[frame_block(s)] = frame
        for k in range(n_marker_blocks):
            values[marker_block(k + 1)] = mk[k]
        for p in fixed:
            values[point_block(p)] = np.zeros(3)
        given = []
        for label, plane in plane_values.items():
            values[plane_block(label)] = np.array([0.0, 0.0, 1.0, 0.0]) if plane is None else plane
            if plane is not None:
                given.append(plane_block(label))
        initial = CalibrationState(layout, values)

        names = layout.names
        gauge = _gauge(model, bool(sensor_labels), bool(dists))
        if estimate is None:
            mask = layout.mask(blocks=[DH_BLOCK])
            mask &= ~np.isin(np.array(names), list(gauge))
            if est_frame:
                mask |= layout.mask(roles=["sensor"])
            if est_markers:
                mask |= layout.mask(kinds=["point"], roles=["marker"])
                if orientation != "none" and sensor_labels:
                    mask |= layout.mask(blocks=[MARKER_ROTATION_BLOCK])
            mask |= layout.mask(roles=["nuisance"])
            if given:
                mask &= ~layout.mask(blocks=given)
        else:
            mask = mask_from(estimate, names, "estimate")
        comps = _component_names(models)
        known = {
            c: KNOWN_NOISE_WEIGHT for m in models if m.known_noise for c in m.weight_components
        }
        w = weights_option(
            weights, comps, POSITION_COMPONENTS + ORIENTATION_COMPONENTS[orientation], known
        )
        lower, upper = layout.default_bounds(initial)
        n4 = model.n_params
        lower, upper, defaulted = bounds_option(bounds, names, n4, lower, upper)
        return cls(
            model=model,
            layout=layout,
            measurements=tuple(models),
            initial=initial,
            estimate=mask,
            weights=w,
            lower=lower,
            upper=upper,
            register=tuple(frame_block(s) for s in sensor_labels) if register else (),
            given=tuple(given),
            loss=loss,
            loss_scale=loss_scale,
            identifiable_only=identifiable_only,
            rank_tol=rank_tol,
            chunk_size=chunk_size,
            jacobian_method=jacobian_method,
            default_bounded=defaulted,
            gauge=gauge,
        )

    @classmethod
    def for_data(
        cls, model: DHModel, data: MeasurementSet, *, orientation: str = "log", **options: Any
    ) -> CalibrationProblem:
        """A problem for the measurement types found in ``data`` (see :meth:`create`).

        The sensor's markers and orientation, the fixed-point and plane groups (the
        ``point`` and ``plane`` label columns), the sensors (the ``sensor`` column) and the
        known distances of ``data`` define the measurement models; ``orientation="log"``
        falls back to ``"none"`` when no orientation is measured.
        """
        labels = data.labels or {}
        sensor_rows = data.sensor_rows
        K = data.n_markers if np.any(sensor_rows) else 0
        orient = orientation if data.rotations is not None and np.any(sensor_rows) else "none"
        sensors = (
            sorted({str(s) for s, r in zip(labels["sensor"], sensor_rows, strict=True) if r})
            if "sensor" in labels
            else None
        )
        if sensors is None and not (K or orient != "none"):
            sensors = []
        opts = dict(options)
        opts.setdefault(
            "fixed_points", tuple(dict.fromkeys(x for x in labels.get("point", ()) if x))
        )
        if "planes" not in opts:
            opts["planes"] = tuple(dict.fromkeys(x for x in labels.get("plane", ()) if x))
        if data.distances and "distances" not in opts:
            opts["distances"] = data.distances
        return cls.create(model, n_markers=K, orientation=orient, sensors=sensors, **opts)

    def replace(self, **changes: object) -> CalibrationProblem:
        """Return a copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ naming
    @property
    def parameter_names(self) -> tuple[str, ...]:
        """All parameter names, block by block (see :attr:`layout`)."""
        return self.layout.names

    @property
    def parameter_kinds(self) -> tuple[str, ...]:
        """Per parameter, a short name of its block's kind.

        One of ``dh``, ``base``, ``tool``, ``frame``, ``marker``, ``marker_rot``, ``point``,
        ``plane``.
        """
        return tuple(_legacy_kind(b) for b in self.layout for _ in range(b.size))

    @property
    def parameter_joints(self) -> tuple[str, ...]:
        """Per parameter, the joint (DH) or the object it belongs to."""
        return self.layout.owners

    @property
    def component_names(self) -> tuple[str, ...]:
        """Weight components: ``x, y, z``, the orientation components, ``fixed_point``..."""
        return _component_names(self.measurements)

    @property
    def sensors(self) -> tuple[SensorMeasurement, ...]:
        """The sensor models (points and orientations in a sensor's frame)."""
        return tuple(m for m in self.measurements if isinstance(m, SensorMeasurement))

    @property
    def sensor(self) -> SensorMeasurement | None:
        """The default sensor model, or None."""
        return next(
            (m for m in self.sensors if not m.sensor), self.sensors[0] if self.sensors else None
        )

    @property
    def n_markers(self) -> int:
        """Points per configuration K measured by the sensors (0 without a sensor)."""
        return max((m.n_markers for m in self.sensors), default=0)

    @property
    def orientation(self) -> str:
        """The sensors' orientation residual form (``"none"`` without a sensor)."""
        s = self.sensor
        return s.orientation if s is not None else "none"

    @property
    def measurement_frame(self) -> FloatArray:
        """Initial (or fixed) ``T_sensor_world`` (4, 4) of the default sensor."""
        return self.initial.frame

    @property
    def markers(self) -> FloatArray:
        """Initial (or fixed) marker positions in the tool frame (K, 3) [m]."""
        return self.initial.markers

    @property
    def marker_rotation(self) -> FloatArray:
        """Initial (or fixed) ``R_X`` (3, 3)."""
        return self.initial.marker_rotation

    @property
    def register_frame(self) -> bool:
        """Whether a sensor frame is started by registration."""
        return bool(self.register)

    @property
    def n_rows(self) -> int:
        """Residual rows per configuration of the default sensor: 3 K + orientation rows."""
        s = self.sensor
        return s.rows_per_sample if s is not None else 0

    def row_weights_of(self, model: MeasurementModel) -> FloatArray:
        """Weights per residual row of ``model`` (R,)."""
        w = dict(zip(self.component_names, self.weights, strict=True))
        return np.array([w[c] for c in model.row_components])

    @property
    def row_weights(self) -> FloatArray:
        """Weights per residual row (n_rows,) of the default sensor."""
        s = self.sensor
        return self.row_weights_of(s) if s is not None else np.zeros(0)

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
        where = f" {data.source}" if data.source else ""
        if self.sensors and data.n_markers != self.n_markers:
            raise DatasetError(
                f"data{where} have {data.n_markers} points per configuration but the problem "
                f"expects {self.n_markers}"
            )
        rot = data.rotations
        quat = None
        if self.orientation != "none":
            if rot is None:
                raise ProblemError(
                    f"orientation form {self.orientation!r} needs measured orientations, but the "
                    "data hold positions only; use orientation='none'"
                )
            finite = np.all(np.isfinite(rot.reshape(len(rot), 9)), axis=1)
            quat = np.full((len(rot), 4), np.nan)
            if np.any(finite):
                quat[finite] = quat_from_matrix(rot[finite])
        else:
            rot = None
        rows = np.asarray(data.rows) if data.rows is not None else np.arange(2, len(q) + 2)
        labels = {k: np.asarray(v, dtype=str) for k, v in (data.labels or {}).items()}
        obs = Observations(q, np.asarray(data.points), rot, quat, rows, data.source, labels)
        samples = tuple(m.sample_rows(obs) if m.uses_rows else None for m in self.measurements)
        for m, s in zip(self.measurements, samples, strict=True):
            if s is not None and s.size == 0:
                raise DatasetError(f"data{where} hold no sample for the measurement {m.name!r}")
        return dataclasses.replace(obs, samples=samples)

    def initial_state(self, obs: Observations) -> CalibrationState:
        """Starting point: nominal model, registered (or given) frames, markers, points.

        See :func:`kalibrot_pin.problem.start.initial_state`.
        """
        return start.initial_state(self, obs)

    # ------------------------------------------------------------------ model
    def predict(self, state: CalibrationState, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Predicted points (M, K, 3) [m] and rotations (M, 3, 3) of the default sensor.

        In the sensor's frame, for validated joint values ``q`` (M, n).
        """
        s = self.sensor
        if s is None:
            raise ProblemError("the problem has no sensor: nothing is measured in a sensor frame")
        return s.predict(state, q)

    def residuals_by_model(
        self, state: CalibrationState, obs: Observations
    ) -> dict[str, FloatArray]:
        """Unweighted residuals per measurement model: name -> (M_i, R_i).

        Measured minus predicted, in the order of the model's samples.
        """
        return assembly.residuals_by_model(self, state, obs)

    def residuals(self, state: CalibrationState, obs: Observations) -> FloatArray:
        """Unweighted residuals (M, R) of the default sensor: measured minus predicted.

        3 rows per marker, then the orientation rows. A problem without a sensor (fixed
        points only) has none: use :meth:`residuals_by_model`.
        """
        s = self.sensor
        if s is None:
            raise ProblemError("the problem has no sensor; use residuals_by_model()")
        return self.residuals_by_model(state, obs)[s.name]

    def jacobian(
        self,
        state: CalibrationState,
        obs: Observations,
        columns: ArrayLike | None = None,
        model: str | None = None,
    ) -> FloatArray:
        """Jacobian of the *predictions* (M, R, N) of one model (for tests and small problems).

        ``model`` names the measurement model (default: the default sensor).
        """
        name = (
            model
            if model is not None
            else (self.sensor.name if self.sensor else self.measurements[0].name)
        )
        return assembly.jacobian(self, state, obs, columns, name)

    def sample_dofs(self, obs: Observations) -> NDArray[np.int64]:
        """Rows with a non-zero weight per sample (in the order of :meth:`sq_norms`)."""
        return assembly.sample_dofs(self, obs)

    def sq_norms(self, state: CalibrationState, obs: Observations) -> FloatArray:
        """Per-sample weighted squared residual norms ``s_m`` (forward passes only).

        All models' samples, concatenated in model order.
        """
        return assembly.sq_norms(self, state, obs)

    def normal_equations(
        self,
        state: CalibrationState,
        obs: Observations,
        columns: NDArray[np.int64],
        point_weights: FloatArray | None = None,
    ) -> NormalEquations:
        """Accumulate ``H = J^T W J`` and ``g = J^T W r`` over chunks of samples.

        See :func:`kalibrot_pin.problem.assembly.normal_equations`.

        Args:
            state: Current parameters.
            obs: Observations.
            columns: Indices of the parameter columns (into :attr:`parameter_names`).
            point_weights: Optional per-sample IRLS weights (in the order of
                :meth:`sq_norms`).

        Returns:
            The :class:`NormalEquations` (``cost`` is the *linear* cost ``0.5 sum s_m``).
        """
        return assembly.normal_equations(self, state, obs, columns, point_weights)


def _gauge(model: DHModel, sensor: bool, distance: bool) -> dict[str, str]:
    """The gauge of a set-up (see :attr:`CalibrationProblem.gauge`)."""
    if sensor:
        return {}
    out = {
        n: "nothing measured in a sensor frame: fixed points and planes do not fix the "
        "robot's base pose"
        for n in rigid_parameters(model)
    }
    if not distance:
        units = DHBlock.of(model).units
        lengths = [
            (abs(float(v)), n)
            for n, u, v in zip(model.parameter_names, units, model.vector, strict=True)
            if u == "m" and n not in out
        ]
        if lengths and max(lengths)[0] > 0:
            name = max(lengths)[1]
            out[name] = (
                "no known distance: the overall scale is not identifiable; it is fixed by "
                f"the nominal {name}"
            )
    return out


def _component_names(models: Sequence[MeasurementModel]) -> tuple[str, ...]:
    out: list[str] = []
    for m in models:
        for c in m.weight_components:
            if c not in out:
                out.append(c)
    return tuple(out)


__all__ = [
    "DEFAULT_CHUNK",
    "RIGID_SAMPLES",
    "JACOBIAN_METHODS",
    "LOSSES",
    "CalibrationProblem",
    "rigid_parameters",
    "robust_rho",
]

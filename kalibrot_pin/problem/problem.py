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
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, DataWarning, ProblemError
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
    TreeSensorMeasurement,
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
    base_block,
    dh_block,
    frame_block,
    marker_block,
    plane_block,
    point_block,
    tool_block,
)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

LOSSES: tuple[str, ...] = ("linear", "huber", "soft_l1")
DEFAULT_CHUNK = 4096
"""Samples per chunk when the residuals and normal equations are accumulated."""
JACOBIAN_METHODS: tuple[str, ...] = ("analytic", "fd")
SENSOR_CHAIN = "sensor"
"""Name of the chain from the main chain's world to a sensor on the robot (its tool is the
sensor mount; its parameters are ``sensor_d1, ...``, the mount ``mount_x ... mount_rz``)."""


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
        sensor_chain: DHModel | None = None,
        branches: Mapping[str, DHModel] | None = None,
    ) -> CalibrationProblem:
        """Build a problem with sensible defaults.

        Args:
            model: Nominal DH model (initial guess).
            n_markers: Points per configuration K measured by the sensor(s) (0: none).
            orientation: ``"log"`` (default), ``"quaternion"`` or ``"none"``: the form of the
                sensor's orientation residual (``"none"``: no orientation measured).
            estimate: Parameter names to estimate, or a boolean mask over
                :attr:`parameter_names`. Default: all DH parameters, the sensor frames if
                ``measurement_frame="estimate"``, the markers if ``markers="estimate"``.
                The fixed points and the planes that are not given are always estimated
                (they are unknown by definition); the model's base and tool are fixed by
                default.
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
            sensor_chain: A sensor on the robot itself (a head camera): the chain from the
                main model's world frame (the common ancestor of the sensor and the tip)
                to the sensor's frame (its ``tool``: the sensor mount). The measurements
                are then expressed in that frame, ``p = inv(S(q)) · T_tip(q) · m``; its DH
                parameters (``sensor_d1, ...``) and mount (``mount_x ... mount_rz``,
                estimated with the frame) are estimated, and the main model's base (the tip
                branch relative to the sensor branch) too. ``measurement_frame="identity"``
                keeps the nominal mount.
            branches: Several tips on one trunk (two hands on a torso): name -> the chain
                from the main model's tool (the trunk's end) to that tip. Marker column ``k``
                of the data is measured on branch ``k`` (in this order); the trunk's
                parameters are shared, each branch's base (its mount on the trunk) and DH
                parameters ``<name>_d1, ...`` are estimated.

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
        chains: dict[str, DHModel] = {}
        if sensor_chain is not None:
            if isinstance(measurement_frame, str) and measurement_frame == "identity":
                measurement_frame = "fixed"
            elif not (isinstance(measurement_frame, str) and measurement_frame == "estimate"):
                raise ProblemError(
                    "with a sensor on the robot the measurements are in the sensor's frame: "
                    "`measurement_frame` must be 'estimate' (the mount is estimated) or "
                    "'identity' (the nominal mount is kept)"
                )
            chains[SENSOR_CHAIN] = _chain_option(sensor_chain, "sensor_chain")
        for bname, bmodel in (branches or {}).items():
            if not bname or ":" in bname or bname == SENSOR_CHAIN or bname in chains:
                raise ProblemError(
                    f"`branches`: names must be non-empty, without ':', not {SENSOR_CHAIN!r} "
                    f"and distinct; got {bname!r}"
                )
            chains[str(bname)] = _chain_option(bmodel, f"branches[{bname!r}]")
        tree = bool(chains)
        if tree and len(sensor_labels) > 1:
            raise ProblemError(
                "several sensors with a sensor on the robot or several branches are not "
                f"supported; got sensors {list(sensor_labels)}"
            )
        fixed_mount = isinstance(measurement_frame, str) and measurement_frame == "fixed"
        if fixed_mount:
            measurement_frame = "identity"
        frame, register, est_frame = measurement_frame_option(measurement_frame)
        if fixed_mount:
            register = est_frame = False
        elif sensor_chain is not None:
            register, est_frame = True, True
        K = n_markers if sensor_labels else 0
        names_b = tuple(branches or ())
        if names_b and sensor_labels and K != len(names_b):
            raise ProblemError(
                f"{len(names_b)} branches {list(names_b)} but {K} points per configuration; "
                "expected one marker column per branch, in the order of `branches`"
            )
        n_marker_blocks = max(K, 1 if (fixed or plane_values) else 0)
        mk, R_X, est_markers = markers_option(markers, n_marker_blocks)

        # the models, then the blocks they need
        models: list[MeasurementModel]
        if not tree:
            models = [
                SensorMeasurement(
                    name="sensor" if not s else f"sensor:{s}",
                    sensor=s,
                    n_markers=K,
                    orientation=orientation,
                )  # fmt: skip
                for s in sensor_labels
            ]
        else:
            on = (SENSOR_CHAIN,) if sensor_chain is not None else ()
            paths = [(("", b), (k,)) for k, b in enumerate(names_b)] or [(("",), tuple(range(K)))]
            models = [
                TreeSensorMeasurement(
                    name=f"sensor:{tip[-1]}" if tip[-1] else "sensor",
                    sensor=s,
                    n_markers=len(cols),
                    orientation=orientation if 0 in cols else "none",
                    tip_chains=tip,
                    sensor_chains=on,
                    marker_columns=cols,
                )
                for s in sensor_labels
                for tip, cols in paths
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
        for c, cm in chains.items():
            mount = c == SENSOR_CHAIN
            blocks += [
                DHBlock.of(cm, name=dh_block(c), prefix=f"{c}_"),
                PoseBlock(name=base_block(c), role="robot", owner=f"{c}_base", prefix=f"{c}_base"),
                PoseBlock(
                    name=tool_block(c),
                    role="sensor" if mount else "robot",
                    owner="sensor_mount" if mount else f"{c}_tool",
                    prefix="mount" if mount else f"{c}_tool",
                ),
            ]
        blocks += [
            PoseBlock(
                name=frame_block(s),
                role="sensor",
                owner="measurement_frame" if not s else s,
                prefix=FRAME_BLOCK if not s else f"{FRAME_BLOCK}_{s}",
            )  # fmt: skip
            for s in (() if sensor_chain is not None else sensor_labels)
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
        for c, cm in chains.items():
            values[dh_block(c)] = cm.params
            values[base_block(c)] = cm.base
            values[tool_block(c)] = cm.tool
        if sensor_chain is None:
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
            mask = layout.mask(kinds=["dh"])
            mask &= ~np.isin(np.array(names), list(gauge))
            if est_frame:
                mask |= layout.mask(roles=["sensor"])
            if est_markers:
                mask |= layout.mask(kinds=["point"], roles=["marker"])
                if orientation != "none" and sensor_labels:
                    mask |= layout.mask(blocks=[MARKER_ROTATION_BLOCK])
            mask |= layout.mask(blocks=[base_block(b) for b in names_b])
            if sensor_chain is not None:
                mask |= layout.mask(blocks=[BASE_BLOCK])
                if fixed_mount:
                    mask &= ~layout.mask(blocks=[tool_block(SENSOR_CHAIN)])
            mask |= layout.mask(roles=["nuisance"])
            if given:
                mask &= ~layout.mask(blocks=given)
        else:  # the unknown fixed points and planes are always estimated
            mask = mask_from(estimate, names, "estimate")
            mask |= layout.mask(roles=["nuisance"]) & ~layout.mask(blocks=given)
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
            register=tuple(
                dict.fromkeys(
                    m.registered_block for m in models if isinstance(m, SensorMeasurement)
                )
            )
            if register
            else (),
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
        return max((max(m.columns, default=-1) + 1 for m in self.sensors), default=0)

    @property
    def chain_models(self) -> dict[str, DHModel]:
        """The nominal extra chains by name (a sensor on the robot, branches)."""
        return {
            b.name.split(":", 1)[1]: b.model  # type: ignore[attr-defined]
            for b in self.layout
            if b.kind == "dh" and ":" in b.name
        }

    @property
    def sensor_chain(self) -> DHModel | None:
        """The nominal chain to a sensor on the robot, or None (an external sensor)."""
        return self.chain_models.get(SENSOR_CHAIN)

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
        where = f" {data.source}" if data.source else ""
        chains = self.chain_models
        chain_q = {
            c: _joint_columns(data, m, f"chain {c!r}" if c != SENSOR_CHAIN else "sensor chain")
            for c, m in chains.items()
        }
        if chains:
            q = _joint_columns(data, model, "main chain")
        elif tuple(data.joint_names) != tuple(model.joint_names):
            if set(model.joint_names) <= set(data.joint_names):
                data = data.reorder_joints(model.joint_names)
            elif len(data.joint_names) == model.n_joints:
                pass  # positional match (e.g. q1..qn against named joints)
            else:
                raise DatasetError(
                    f"data joints {list(data.joint_names)} do not match the model's "
                    f"{list(model.joint_names)}"
                )
        if not chains:
            q = as_configurations(model, data.q)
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
        obs = Observations(
            q, np.asarray(data.points), rot, quat, rows, data.source, labels, (), chain_q
        )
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
        if self.chain_models:
            raise ProblemError(
                "the problem's measurements run through several chains: predict from "
                "observations, e.g. problem.predict_rows(state, obs)"
            )
        return s.predict(state, q)

    def predict_rows(
        self, state: CalibrationState, obs: Observations, rows: ArrayLike | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Predicted points (M, K, 3) [m] and rotations (M, 3, 3) on rows of ``obs``.

        Every sensor model predicts its own point columns on the rows; a model's columns
        that another model measures stay NaN otherwise. Default rows: all.
        """
        idx = (
            np.arange(obs.n_samples, dtype=np.int64)
            if rows is None
            else np.asarray(rows, dtype=np.int64)
        )
        K = self.n_markers
        pts = np.full((idx.size, K, 3), np.nan)
        R = np.full((idx.size, 3, 3), np.nan)
        if not self.sensors:
            raise ProblemError("the problem has no sensor: nothing is measured in a sensor frame")
        for m in self.sensors:
            p, Rm = m.predict_rows(state, obs, idx)
            pts[:, list(m.columns)] = p
            if 0 in m.columns:
                R = Rm
        return pts, R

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


def _chain_option(model: object, option: str) -> DHModel:
    if not isinstance(model, DHModel):
        raise ProblemError(f"`{option}` must be a DHModel, got {type(model).__name__}")
    return model


def _joint_columns(data: MeasurementSet, model: DHModel, what: str) -> FloatArray:
    """The columns (M, n) of ``model``'s joints in ``data``, by name; absent ones at zero.

    Absent joints (a torso that did not move and was not logged) are named in one
    :class:`~kalibrot_pin.exceptions.DataWarning`.
    """
    names = list(data.joint_names)
    q = np.zeros((data.n_samples, model.n_joints))
    missing = []
    for j, jn in enumerate(model.joint_names):
        if jn in names:
            q[:, j] = np.asarray(data.q)[:, names.index(jn)]
        else:
            missing.append(jn)
    if missing:
        where = f"{data.source}: " if data.source else ""
        warnings.warn(
            f"{where}joint(s) {missing} of the {what} are not in the data; held at zero",
            DataWarning,
            stacklevel=4,
        )
    return as_configurations(model, q)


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
    "SENSOR_CHAIN",
    "LOSSES",
    "CalibrationProblem",
    "rigid_parameters",
    "robust_rho",
]

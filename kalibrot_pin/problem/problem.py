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

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, DataWarning, ProblemError
from kalibrot_pin.geometry import quat_from_matrix
from kalibrot_pin.model import SENSOR_CHAIN, DHModel, KinematicTree, as_configurations
from kalibrot_pin.problem import assembly, build, compliance, start
from kalibrot_pin.problem.layout import ParameterLayout
from kalibrot_pin.problem.measurements import MeasurementModel, SensorMeasurement
from kalibrot_pin.problem.options import JACOBIAN_METHODS, LOSSES, ProblemOptions
from kalibrot_pin.problem.state import (
    CalibrationState,
    NormalEquations,
    Observations,
)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

TORQUE_ROUNDING = 1e-9
"""Torques below this fraction of the largest one (or of 1 N·m) are the inertial model's
rounding errors and are set to zero (see :meth:`CalibrationProblem.observations`)."""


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
    """What to estimate from which measurements (immutable).

    Build it with :meth:`build` (a robot and measurement models) or :meth:`for_data` (the
    models the registered measurement types find in the data).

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
        options: The :class:`ProblemOptions` it was built with.
        weak: Parameters these data cannot determine although the set-up could (a joint's
            compliance whose torque hardly varies over the data), with the reason: held at
            their initial values by default (:meth:`for_data`).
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
    chunk_size: int = 4096
    jacobian_method: str = "analytic"
    default_bounded: BoolArray | None = None
    gauge: Mapping[str, str] = field(default_factory=dict)
    options: ProblemOptions = field(default_factory=ProblemOptions)
    weak: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._check_models()
        self._freeze_masks()
        self._check_bounds()
        self._freeze_weights()
        self._check_settings()

    def _check_models(self) -> None:
        """A known loss; at least one model, distinct names, every block a model needs."""
        if self.loss not in LOSSES:
            raise ProblemError(f"unknown loss {self.loss!r}; expected one of {LOSSES}")
        if not self.measurements:
            raise ProblemError("a problem needs at least one measurement model")
        names = {m.name for m in self.measurements}
        if len(names) != len(self.measurements):
            raise ProblemError("the measurement models of a problem must have distinct names")
        for m in self.measurements:
            missing = [b for b in m.blocks if b not in self.layout]
            if missing:
                raise ProblemError(f"measurement {m.name!r} needs missing blocks {missing}")

    def _freeze_masks(self) -> None:
        """``default_bounded``, ``estimate``, ``lower``, ``upper`` as read-only arrays (N,)."""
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

    def _check_bounds(self) -> None:
        """No NaN, ``lower <= upper``, finite bounds on additive coordinates only."""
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

    def _freeze_weights(self) -> None:
        """``weights``: one finite non-negative number per component, read-only."""
        w = np.array(self.weights, dtype=float)
        n_w = len(self.component_names)
        if w.shape != (n_w,) or np.any(~np.isfinite(w)) or np.any(w < 0):
            raise ProblemError(
                f"`weights` must be {n_w} finite non-negative numbers "
                f"({self.component_names}), got {w.tolist()}"
            )
        w.setflags(write=False)
        object.__setattr__(self, "weights", w)

    def _check_settings(self) -> None:
        """A positive loss scale (or None), a chunk size >= 1, a known Jacobian method."""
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
    def build(
        cls,
        robot: DHModel | KinematicTree,
        measurements: Sequence[MeasurementModel],
        options: ProblemOptions | None = None,
    ) -> CalibrationProblem:
        """A problem from a robot and a list of measurement models.

        Args:
            robot: The nominal robot: one chain (:class:`~kalibrot_pin.model.DHModel`) or
                several (:class:`~kalibrot_pin.model.KinematicTree`: a sensor on the robot,
                branches).
            measurements: The measurement models
                (:mod:`kalibrot_pin.problem.measurements`); the blocks they declare and
                bring join the robot's (:mod:`kalibrot_pin.problem.build`).
            options: What is estimated, weighted and bounded (:class:`ProblemOptions`;
                its ``measurements`` options are for :meth:`for_data`).

        Returns:
            The problem.
        """
        return cls(**build.problem_fields(robot, measurements, options))

    @classmethod
    def for_data(
        cls,
        robot: DHModel | KinematicTree,
        data: MeasurementSet,
        options: ProblemOptions | None = None,
        measurements: Sequence[MeasurementModel] = (),
    ) -> CalibrationProblem:
        """A problem for the measurements found in ``data`` (and ``measurements``).

        Every registered measurement type makes its models from the data's columns and
        labels and from the measurement options of ``options``
        (:func:`~kalibrot_pin.problem.build.models_for_data`): the sensors' points and
        orientations, the fixed points and planes of the ``point`` and ``plane`` label
        columns, the known distances, a prior... ``measurements`` come first (they claim
        their labels).
        """
        models = build.models_for_data(robot, data, options, measurements)
        problem = cls.build(robot, models, options)
        return problem._without_weak_compliances(data)

    def _without_weak_compliances(self, data: MeasurementSet) -> CalibrationProblem:
        """The problem with the compliances ``data``'s torques cannot determine held.

        Only the default estimate changes (with ``options.estimate`` the caller chose); the
        held ones are :attr:`weak`, with the reason
        (:func:`~kalibrot_pin.problem.compliance.weak_compliances`).
        """
        if not compliance.has_compliance(self) or self.options.estimate is not None:
            return self
        obs = self.observations(data, check=False)
        assert obs.torques is not None
        weak = compliance.weak_compliances(self.model.joint_names, obs.torques)
        held = np.isin(np.array(self.parameter_names), list(weak))
        if not np.any(held & self.estimate):
            return self
        return self.replace(estimate=self.estimate & ~held, weak=weak)

    def replace(self, **changes: object) -> CalibrationProblem:
        """Return a copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ naming
    @property
    def parameter_names(self) -> tuple[str, ...]:
        """All parameter names, block by block (see :attr:`layout`)."""
        return self.layout.names

    @property
    def parameter_joints(self) -> tuple[str, ...]:
        """Per parameter, the joint (DH) or the object it belongs to."""
        return self.layout.owners

    @property
    def component_names(self) -> tuple[str, ...]:
        """Weight components: ``x, y, z``, the orientation components, ``fixed_point``..."""
        return tuple(dict.fromkeys(c for m in self.measurements for c in m.weight_components))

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
    def tree(self) -> KinematicTree:
        """The nominal robot's chains (the main chain, a sensor chain, branches)."""
        chains = self.chain_models
        return KinematicTree(
            self.model,
            chains.get(SENSOR_CHAIN),
            {c: m for c, m in chains.items() if c != SENSOR_CHAIN},
        )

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
        return self.frame_of(self.initial)

    def frame_of(self, state: CalibrationState) -> FloatArray:
        """``T_sensor_world`` (4, 4) of the default sensor at ``state``.

        The frame block of the default sensor (also when every row names its sensor);
        identity for a sensor on the robot (the measurements are in its link's frame) or
        without a sensor.
        """
        s = self.sensor
        if s is None or s.frame not in self.layout:
            return np.eye(4)
        return np.asarray(state.values[s.frame], dtype=float)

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
    def observations(self, data: MeasurementSet, *, check: bool = True) -> Observations:
        """Validate ``data`` against the problem and return arrays in the model's joint order.

        With ``check`` (default), every measurement model validates its samples
        (:meth:`~kalibrot_pin.problem.MeasurementModel.validate`: too few or degenerate data
        raise :class:`~kalibrot_pin.exceptions.InsufficientData`); without, the arrays are
        only shaped (hypothetical configurations, e.g. the candidates of campaign planning).
        """
        if not isinstance(data, MeasurementSet):
            raise DatasetError(f"`data` must be a MeasurementSet, got {type(data).__name__}")
        model = self.model
        chains = self.chain_models
        chain_q = {
            c: _joint_columns(data, m, f"chain {c!r}" if c != SENSOR_CHAIN else "sensor chain")
            for c, m in chains.items()
        }
        if chains:
            q = _joint_columns(data, model, "main chain")
        else:
            data = _in_joint_order(data, model)
            q = as_configurations(model, data.q)
        self._check_markers(data)
        rot, quat = self._orientations(data)
        rows = np.asarray(data.rows) if data.rows is not None else np.arange(2, len(q) + 2)
        labels = {k: np.asarray(v, dtype=str) for k, v in (data.labels or {}).items()}
        obs = Observations(
            q, np.asarray(data.points), rot, quat, rows, data.source, labels, (), chain_q,
            self._torques(q, data.source),
        )  # fmt: skip
        obs = self._with_samples(obs, data)
        if check:
            for m, s in zip(self.measurements, obs.samples, strict=True):
                m.validate(self.initial, obs, s)
        return obs

    def _torques(self, q: FloatArray, source: str | None = None) -> FloatArray | None:
        """The torques (M, n) the main chain's joints carry (with compliance), else None.

        From ``options.gravity`` at the measured joint values (the nominal geometry).

        Raises:
            DatasetError: A torque that is not finite (the inertial model, or the data).
        """
        if not compliance.has_compliance(self):
            return None
        gravity = self.options.gravity
        names = list(gravity.joint_names)
        order = [names.index(j) for j in self.model.joint_names]
        qg = np.zeros((q.shape[0], len(names)))
        qg[:, order] = q
        tau = np.asarray(gravity.torques(qg), dtype=float)[:, order]
        if tau.shape != q.shape or not np.all(np.isfinite(tau)):
            where = f"{source}: " if source else ""
            raise DatasetError(
                f"{where}the joint torques of the inertial model ({getattr(gravity, 'source', '?')}) "
                f"are not finite numbers of shape {q.shape}"
            )
        # a joint whose axis stays vertical carries rounding errors (1e-15 N m), not torques:
        # exact zeros, so that its compliance is a zero column (not identifiable), not noise
        tau[np.abs(tau) <= TORQUE_ROUNDING * max(float(np.abs(tau).max(initial=0.0)), 1.0)] = 0.0
        tau.setflags(write=False)
        return tau

    def _check_markers(self, data: MeasurementSet) -> None:
        """The data's points per configuration must be the sensors' (when there are any)."""
        if self.sensors and data.n_markers != self.n_markers:
            where = f" {data.source}" if data.source else ""
            raise DatasetError(
                f"data{where} have {data.n_markers} points per configuration but the problem "
                f"expects {self.n_markers}"
            )

    def _orientations(self, data: MeasurementSet) -> tuple[FloatArray | None, FloatArray | None]:
        """The measured rotations (M, 3, 3) and quaternions (M, 4) the sensors use, or None.

        None for both when the sensors measure no orientation; quaternions NaN where the
        rotation is not finite.
        """
        if self.orientation == "none":
            return None, None
        rot = data.rotations
        if rot is None:
            raise ProblemError(
                f"orientation form {self.orientation!r} needs measured orientations, but the "
                "data hold positions only; use orientation='none'"
            )
        finite = np.all(np.isfinite(rot.reshape(len(rot), 9)), axis=1)
        quat = np.full((len(rot), 4), np.nan)
        if np.any(finite):
            quat[finite] = quat_from_matrix(rot[finite])
        return rot, quat

    def _with_samples(self, obs: Observations, data: MeasurementSet) -> Observations:
        """``obs`` with every model's sample rows (None for a constraint model).

        Raises:
            DatasetError: A model that uses data rows has none in ``data``.
        """
        samples = tuple(m.sample_rows(obs) if m.uses_rows else None for m in self.measurements)
        for m, s in zip(self.measurements, samples, strict=True):
            if s is not None and s.size == 0:
                where = f" {data.source}" if data.source else ""
                raise DatasetError(f"data{where} hold no sample for the measurement {m.name!r}")
        return dataclasses.replace(obs, samples=samples)

    def deflected(self, state: CalibrationState, obs: Observations) -> Observations:
        """``obs`` at the joint values the geometry sees, ``q + c tau`` (joint compliance).

        ``obs`` itself without compliance (:mod:`kalibrot_pin.problem.compliance`). The
        problem's residuals and normal equations deflect by themselves; a measurement
        model's own methods (``predict_rows``, ``metrics``) take the deflected observations.
        """
        return compliance.deflected(self, state, obs)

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
        tau = self._torques(np.asarray(q, dtype=float))
        if tau is not None:  # the joint values the geometry sees
            q = np.asarray(q, dtype=float) + tau * state.values[compliance.COMPLIANCE_BLOCK]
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
        obs = compliance.deflected(self, state, obs)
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


def _in_joint_order(data: MeasurementSet, model: DHModel) -> MeasurementSet:
    """``data`` with its joint columns in ``model``'s order (by name, else by position).

    Raises:
        DatasetError: The names do not match and the counts differ.
    """
    if tuple(data.joint_names) == tuple(model.joint_names):
        return data
    if set(model.joint_names) <= set(data.joint_names):
        return data.reorder_joints(model.joint_names)
    if len(data.joint_names) == model.n_joints:
        return data  # positional match (e.g. q1..qn against named joints)
    raise DatasetError(
        f"data joints {list(data.joint_names)} do not match the model's {list(model.joint_names)}"
    )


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


__all__ = [
    "CalibrationProblem",
    "robust_rho",
]

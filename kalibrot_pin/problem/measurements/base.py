"""The extension family of measurement models: what every kind of measurement knows.

A measurement model, like a task in pink, turns a calibration state into residual rows and
their exact Jacobian with respect to the parameter blocks it touches, vectorised over a
chunk of its samples. Everything downstream (the normal equations, robust losses,
weights, identifiability, standard deviations, k-fold, the ``pinv`` and ``qp`` solvers)
works on those rows and never asks which kind of measurement made them.

A model type owns, in its module (the contract; ``docs/internals.md``):

* **its data**: :meth:`MeasurementModel.from_data` turns the data's columns and labels, and
  the measurement options it declares (:attr:`MeasurementModel.options`: a Python key and
  a command-line flag each), into model objects; :meth:`MeasurementModel.validate` refuses
  too little data for it (:class:`~kalibrot_pin.exceptions.InsufficientData`) and
  :meth:`MeasurementModel.check_models` duplicates and contradictions among the models;
* **its parameter blocks**: :meth:`MeasurementModel.declared_blocks` (shared by name with
  other models: a sensor's frame, the markers) and :meth:`MeasurementModel.new_blocks` (its
  own: a fixed point, a plane), their values before any data
  (:meth:`MeasurementModel.initial_values`, :meth:`MeasurementModel.given_blocks`) and
  from the data (:meth:`MeasurementModel.start`);
* **what it can and cannot determine**: :meth:`MeasurementModel.fixes` (the robot's pose in
  the world, the overall scale), :meth:`MeasurementModel.limitations` (sentences for the
  identifiability report) and :attr:`MeasurementModel.regularizer` (rows that are not data);
* **its figures**: :meth:`MeasurementModel.metrics` (held-out figures from the predictions),
  pooled over the models of its kind by :attr:`MeasurementModel.metric_pooling` and named
  in words by :attr:`MeasurementModel.metric_labels`;
* **its record**: :meth:`MeasurementModel.to_json` and :meth:`MeasurementModel.from_json`
  (the ``measurements`` list of RESULT.json).

Conventions of the rows:

* residuals are **measured minus predicted**, shape (R, Mc) for R rows per sample and Mc
  samples; the Jacobian returned is that of the *prediction* (``-d r / d x``), per block
  an array (n_b, R, Mc) of the block's n_b local coordinates (the blocks' ``retract``);
* every row has a weight component (:attr:`MeasurementModel.row_components`, the keys of
  the problem's weights), a noise group (:attr:`MeasurementModel.row_groups`, for the
  variance components) and a unit (:attr:`MeasurementModel.row_units`);
* a model uses some rows of the data (:meth:`MeasurementModel.sample_rows`) or, for a
  constraint between parameters (a known distance), none: then its samples are its
  :attr:`MeasurementModel.n_constraints` constraints.

A new kind of measurement is one module with a subclass, registered with
:func:`kalibrot_pin.problem.measurements.register_measurement_type` (the package's own
types are the entries of :data:`kalibrot_pin.problem.measurements.MEASUREMENT_TYPES`).
"""

from __future__ import annotations

import dataclasses
import math
import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import ProblemError

if TYPE_CHECKING:
    from kalibrot_pin.data import MeasurementSet
    from kalibrot_pin.model import KinematicTree
    from kalibrot_pin.problem.blocks import ParameterBlock
    from kalibrot_pin.problem.state import CalibrationState, Observations

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

WORLD = "world"
"""What a model may fix: the robot's pose in the frame its measurements live in (its rigid
parameters: ``d1``, ``theta1`` of a standard DH chain)."""
SCALE = "scale"
"""What a model may fix: the overall length scale of the robot."""
_DECIMAL = re.compile(r"[-+]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][-+]?[0-9]+)?")
"""A number in plain ASCII decimal notation (no ``1_0``, no full-width digits)."""
POOLINGS: tuple[str, ...] = ("mean", "rms", "mean_abs")
"""How a metric of several models of one kind is pooled (:attr:`MeasurementModel.metric_pooling`)."""


def parse_number(text: str) -> float | None:
    """A finite number in plain ASCII decimal notation, or None."""
    s = text.strip()
    if not _DECIMAL.fullmatch(s):
        return None
    value = float(s)
    return value if math.isfinite(value) else None


def parse_numbers(text: str, n: int) -> tuple[float, ...] | None:
    """``n`` comma-separated numbers (:func:`parse_number`), or None."""
    parts = text.split(",")
    if len(parts) != n:
        return None
    values = [parse_number(p) for p in parts]
    if any(v is None for v in values):
        return None
    return tuple(float(v) for v in values if v is not None)


@dataclass(frozen=True)
class Units:
    """Scales from the input units to SI: a value read in the input unit times the scale.

    Attributes:
        length: Metres per input length unit (1 for m, 1e-3 for mm).
        angle: Radians per input angle unit (1 for rad, pi / 180 for deg).
    """

    length: float = 1.0
    angle: float = 1.0


@dataclass(frozen=True)
class ModelOption:
    """An option a measurement type reads: a Python key and a command-line flag.

    The command line adds every registered type's options to ``calibrate`` (and to the
    commands that build problems), parses each value with :attr:`parse` and hands the
    results to :meth:`MeasurementModel.from_data` through
    :attr:`ModelContext.options` under :attr:`name`.

    Attributes:
        name: Key in the measurement options (``"distance"``, ``"point_at"``).
        flag: Command-line flag (``"--distance"``).
        metavar: The value's form in ``--help`` (``"A:B=D"``).
        help: One line of ``--help``.
        parse: One command-line value (text) and the input :class:`Units` -> the Python
            value (SI); raises :class:`~kalibrot_pin.exceptions.ProblemError` on bad text.
        repeat: Whether the flag may repeat (the Python value is then a tuple of values).
        evaluation: Whether the option also applies when a calibration is evaluated on
            other data (a known distance does, a prior does not).
    """

    name: str
    flag: str
    metavar: str
    help: str
    parse: Callable[[str, Units], Any]
    repeat: bool = False
    evaluation: bool = True


@dataclass(frozen=True)
class ModelContext:
    """What :meth:`MeasurementModel.from_data` may read besides the data.

    Attributes:
        tree: The robot's chains (:class:`~kalibrot_pin.model.KinematicTree`).
        orientation: The orientation residual form asked for (``"log"``, ``"quaternion"``
            or ``"none"``).
        options: The measurement options by name (:class:`ModelOption`), SI values.
        claimed: ``(label column, label)`` pairs already taken by models built before (a
            known point claims its ``point`` label, which fixed points then leave alone).
    """

    tree: KinematicTree
    orientation: str = "log"
    options: Mapping[str, Any] = field(default_factory=dict)
    claimed: frozenset[tuple[str, str]] = frozenset()

    def option(self, name: str, default: Any = None) -> Any:
        """The value of measurement option ``name`` (``default`` when not given)."""
        value = self.options.get(name)
        return default if value is None else value


@dataclass(frozen=True)
class Evaluation:
    """Residuals of a chunk of samples and, if asked, the Jacobian of the predictions.

    Attributes:
        residuals: Measured minus predicted, shape (R, Mc).
        jacobians: Block name -> derivative of the predictions, shape (n_b, R, Mc), or None.
    """

    residuals: FloatArray
    jacobians: Mapping[str, FloatArray] | None = None


@dataclass(frozen=True)
class MeasurementModel(ABC):
    """One kind of measurement on some samples (immutable).

    Attributes:
        name: Unique name in a problem (``"sensor"``, ``"fixed_point:A"``...).
    """

    name: str

    kind: ClassVar[str] = ""
    """Registry key (``"sensor"``, ``"fixed_point"``, ``"distance"``, ``"plane"``)."""
    options: ClassVar[tuple[ModelOption, ...]] = ()
    """The measurement options this type reads (:class:`ModelOption`)."""
    priority: ClassVar[int] = 100
    """Order in which :meth:`from_data` runs over the types (lower first): a type that
    claims labels by option (a known point) runs before the one that takes the rest."""
    metric_pooling: ClassVar[Mapping[str, str]] = {}
    """Per metric key, how the values of several models pool (:data:`POOLINGS`)."""
    metric_labels: ClassVar[Mapping[str, str]] = {}
    """Per metric key, its name in words (``"consistency"``, ``"plane flatness"``)."""

    # ------------------------------------------------------------------ rows
    @property
    @abstractmethod
    def blocks(self) -> tuple[str, ...]:
        """Names of the parameter blocks whose Jacobian :meth:`evaluate` returns."""

    @property
    @abstractmethod
    def row_components(self) -> tuple[str, ...]:
        """Per residual row, its weight component (a key of the problem's weights)."""

    @property
    @abstractmethod
    def row_groups(self) -> tuple[str, ...]:
        """Per residual row, its noise group (``"position"``, ``"orientation"``...)."""

    @property
    @abstractmethod
    def row_units(self) -> tuple[str, ...]:
        """Per residual row, its unit (``"m"``, ``"rad"`` or ``"1"``)."""

    @property
    def weight_components(self) -> tuple[str, ...]:
        """The weight components this model uses (default: those of its rows, in order)."""
        return tuple(dict.fromkeys(self.row_components))

    @property
    def selectable_components(self) -> tuple[str, ...]:
        """Components that a weights mapping leaving them out sets to 0.

        A sensor's pose components (a mapping selects which are used); the others keep
        their default weight.
        """
        return ()

    @property
    def rows_per_sample(self) -> int:
        """Residual rows R per sample."""
        return len(self.row_components)

    uses_rows: ClassVar[bool] = True
    """Whether the model's samples are rows of the data (else: its own constraints)."""
    known_noise: ClassVar[bool] = False
    """Whether the rows are normalised by given standard deviations (their noise is 1 by
    construction): noise-level weights then weight them by the reference group's noise
    instead of estimating theirs."""
    regularizer: ClassVar[bool] = False
    """Whether the rows are not measurements but a regulariser (a prior on the nominal
    parameters): identifiability is judged from the other rows (what the data determine),
    and a parameter only the regulariser determines is reported as such."""
    joint_driven: ClassVar[bool] = False
    """Whether the prediction runs through the main chain at the row's joint values ``q``,
    so that its Jacobian on the ``dh`` block's joint offsets (``theta_i``, ``d_i`` of a
    prismatic joint) is its derivative with respect to ``q_i``: joint compliance then moves
    it (``q_i + c_i tau_i``; :mod:`kalibrot_pin.problem.compliance`)."""

    @property
    def n_constraints(self) -> int:
        """Number of samples of a model that uses no data row (constraints)."""
        return 0

    @abstractmethod
    def sample_rows(self, obs: Observations) -> IntArray:
        """Indices of the data rows this model uses (empty for constraint models)."""

    @abstractmethod
    def evaluate(
        self, state: CalibrationState, obs: Observations, idx: IntArray | None, jacobian: bool
    ) -> Evaluation:
        """Residuals (and the Jacobian) on the samples ``idx``.

        ``idx`` are rows of ``obs``, or None for all constraints of a constraint model.
        """

    # ------------------------------------------------------------------ blocks
    def declared_blocks(self) -> tuple[ParameterBlock, ...]:
        """Blocks this model needs besides the robot's chains and its own (default: none).

        Shared by name with the other models (a sensor's frame, the markers): the first
        declaration of a name defines the block.
        """
        return ()

    def new_blocks(self) -> tuple[ParameterBlock, ...]:
        """Parameter blocks this model brings (a fixed point, a plane), not shared."""
        return ()

    def initial_values(self) -> dict[str, Any]:
        """Values of :meth:`new_blocks` before any data (default: none, the block's neutral value)."""
        return {}

    def given_blocks(self) -> tuple[str, ...]:
        """Those of :meth:`new_blocks` whose value is given: never estimated nor started."""
        return ()

    def start(self, state: CalibrationState, obs: Observations, rows: IntArray) -> dict[str, Any]:
        """Starting values of the blocks this model brings, given the others (default: none)."""
        return {}

    @property
    def registered_block(self) -> str | None:
        """A block started by rigid registration (a sensor's frame), or None (default).

        The nominal predictions are registered onto the measurements when the frames are
        estimated.
        """
        return None

    # ------------------------------------------------------------------ identifiability
    def fixes(self, estimated: Callable[[str], bool]) -> frozenset[str]:
        """What of the set-up this model determines: :data:`WORLD`, :data:`SCALE`.

        ``estimated(block)`` says whether a block is estimated (a sensor whose frame is
        estimated does not fix the robot's pose in the world). Default: nothing.
        """
        return frozenset()

    def gauge_reason(self) -> str:
        """Why this model leaves the robot's world pose free, in words (for the report)."""
        return f"{self.kind.replace('_', ' ')} measurements do not fix the robot's base pose"

    def limitations(self) -> tuple[str, ...]:
        """What this model can never determine, in sentences (the identifiability report)."""
        return ()

    # ------------------------------------------------------------------ data
    def validate(  # noqa: B027 - a hook: accepting everything is the default
        self, state: CalibrationState, obs: Observations, rows: IntArray | None
    ) -> None:
        """Refuse data this model cannot use (too few, degenerate); default: accept.

        ``state`` is the problem's initial state (the nominal robot), ``rows`` the model's
        samples (None for a constraint).

        Raises:
            InsufficientData: Too little data for the model (the message names the source,
                the label or rows and what the model needs).
        """

    @classmethod  # noqa: B027 - a hook: no check is the default
    def check_models(cls, models: Sequence[MeasurementModel]) -> None:
        """Refuse duplicates and contradictions among the models of this kind in a problem.

        ``models`` are all the problem's models; default: nothing to check (the problem
        checks that names are distinct).
        """

    @classmethod
    def from_data(cls, data: MeasurementSet, context: ModelContext) -> tuple[MeasurementModel, ...]:
        """The models of this kind for ``data`` (its columns and labels) and the options.

        Default: none (a type built by the caller only).
        """
        return ()

    def claims(self) -> frozenset[tuple[str, str]]:
        """``(label column, label)`` pairs this model takes (see :attr:`ModelContext.claimed`)."""
        return frozenset()

    # ------------------------------------------------------------------ figures
    def metrics(
        self, state: CalibrationState, obs: Observations, rows: IntArray | None
    ) -> dict[str, float]:
        """Named error figures [m or rad] of ``state`` on the model's samples ``rows``.

        Computed from the predictions only (not from the model's own nuisance blocks), so
        that they also apply to held-out data whose nuisance parameters (e.g. the fixed
        points of another placement) were never estimated. Default: none.
        """
        return {}

    # ------------------------------------------------------------------ record
    def to_json(self) -> dict[str, Any]:
        """The model as JSON (``{"kind": ..., "name": ..., ...its fields}``).

        Default: the dataclass fields that are strings, numbers, booleans or tuples of them;
        arrays as lists.
        """
        out: dict[str, Any] = {"kind": self.kind}
        for f in dataclasses.fields(self):
            out[f.name] = _jsonable(getattr(self, f.name))
        return out

    @classmethod
    def from_json(cls, payload: Mapping[str, Any], where: str) -> MeasurementModel:
        """The model of :meth:`to_json` (every field checked; ``where`` names the entry).

        Raises:
            ProblemError: A missing or malformed field, naming ``where`` and the key.
        """
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name not in payload:
                raise ProblemError(f"{where}.{f.name}: missing")
            values[f.name] = _from_jsonable(payload[f.name], f, where)
        try:
            return cls(**values)
        except (TypeError, ValueError) as err:
            raise ProblemError(f"{where}: {err}") from None


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def _from_jsonable(value: Any, f: dataclasses.Field[Any], where: str) -> Any:
    """A decoded JSON value for field ``f`` (tuples for tuple defaults, arrays for arrays)."""
    default = _field_default(f)
    key = f"{where}.{f.name}"
    if isinstance(default, np.ndarray):
        return _json_array(value, key)
    if isinstance(default, tuple) or (isinstance(value, list) and default is None):
        return _json_tuple(value, key)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ProblemError(f"{key}: expected true or false")
        return value
    if isinstance(default, (int, float)):
        return _json_number(value, type(default), key)
    if isinstance(default, str) and not isinstance(value, str):
        raise ProblemError(f"{key}: expected a string")
    return value


def _field_default(f: dataclasses.Field[Any]) -> Any:
    """A dataclass field's default (its factory's value), or None without one."""
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default if f.default is not dataclasses.MISSING else None


def _json_array(value: Any, key: str) -> np.ndarray:
    """An array field: finite numbers."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ProblemError(f"{key}: expected finite numbers")
    return arr


def _json_tuple(value: Any, key: str) -> tuple[Any, ...]:
    """A tuple field: a list (its lists as tuples)."""
    if not isinstance(value, list):
        raise ProblemError(f"{key}: expected a list, got {type(value).__name__}")
    return tuple(tuple(v) if isinstance(v, list) else v for v in value)


def _json_number(value: Any, kind: type, key: str) -> Any:
    """A number field (not a boolean), converted to the default's type ``kind``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProblemError(f"{key}: expected a number")
    return kind(value)


@dataclass(frozen=True)
class ConstraintMeasurement(MeasurementModel):
    """A model that uses no data row: one constraint between parameters.

    A known distance, a prior: its rows are normalised by given standard deviations.
    """

    uses_rows: ClassVar[bool] = False
    known_noise: ClassVar[bool] = True

    @property
    def n_constraints(self) -> int:
        """One constraint (one sample of this model's rows)."""
        return 1

    def sample_rows(self, obs: Observations) -> IntArray:
        """None: a constraint uses no data row."""
        return np.zeros(0, dtype=np.int64)


__all__ = [
    "POOLINGS",
    "parse_number",
    "parse_numbers",
    "SCALE",
    "WORLD",
    "ConstraintMeasurement",
    "Evaluation",
    "IntArray",
    "MeasurementModel",
    "ModelContext",
    "ModelOption",
    "Units",
]

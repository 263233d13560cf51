"""The extension family of measurement models: what every kind of measurement knows.

A measurement model, like a task in pink, turns a calibration state into residual rows and
their exact Jacobian with respect to the parameter blocks it touches, vectorised over a
chunk of its samples. Everything downstream (the normal equations, robust losses,
weights, identifiability, standard deviations, k-fold, the ``pinv`` and ``qp`` solvers)
works on those rows and never asks which kind of measurement made them.

Conventions:

* residuals are **measured minus predicted**, shape (R, Mc) for R rows per sample and Mc
  samples; the Jacobian returned is that of the *prediction* (``-d r / d x``), per block
  an array (n_b, R, Mc) of the block's n_b local coordinates (the blocks' ``retract``);
* every row has a weight component (:attr:`MeasurementModel.row_components`, the keys of
  the problem's weights), a noise group (:attr:`MeasurementModel.row_groups`, for the
  variance components) and a unit (:attr:`MeasurementModel.row_units`);
* a model uses some rows of the data (:meth:`MeasurementModel.sample_rows`) or, for a
  constraint between parameters (a known distance), none: then its samples are its
  :attr:`MeasurementModel.n_constraints` constraints.

A new kind of measurement is one module with a subclass plus an entry in
:data:`kalibrot_pin.problem.measurements.MEASUREMENT_TYPES`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from kalibrot_pin.problem.blocks import ParameterBlock
    from kalibrot_pin.problem.state import CalibrationState, Observations

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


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
    def rows_per_sample(self) -> int:
        """Residual rows R per sample."""
        return len(self.row_components)

    uses_rows: ClassVar[bool] = True
    """Whether the model's samples are rows of the data (else: its own constraints)."""
    known_noise: ClassVar[bool] = False
    """Whether the rows are normalised by given standard deviations (their noise is 1 by
    construction): noise-level weights then weight them by the reference group's noise
    instead of estimating theirs."""

    @property
    def n_constraints(self) -> int:
        """Number of samples of a model that uses no data row (constraints)."""
        return 0

    def new_blocks(self) -> tuple[ParameterBlock, ...]:
        """Parameter blocks this model brings (a fixed point, a plane), not shared."""
        return ()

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

    def start(self, state: CalibrationState, obs: Observations, rows: IntArray) -> dict[str, Any]:
        """Starting values of the blocks this model brings, given the others (default: none)."""
        return {}

    def metrics(
        self, state: CalibrationState, obs: Observations, rows: IntArray | None
    ) -> dict[str, float]:
        """Named error figures [m or rad] of ``state`` on the model's samples ``rows``.

        Computed from the predictions only (not from the model's own nuisance blocks), so
        that they also apply to held-out data whose nuisance parameters (e.g. the fixed
        points of another placement) were never estimated. Default: none.
        """
        return {}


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


__all__ = ["ConstraintMeasurement", "Evaluation", "IntArray", "MeasurementModel"]

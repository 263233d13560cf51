"""What the problem's helpers read of a problem (structural types, no import of it).

:mod:`~kalibrot_pin.problem.assembly` (the normal equations) and
:mod:`~kalibrot_pin.problem.start` (the starting point) work on a
:class:`~kalibrot_pin.problem.CalibrationProblem`, which imports them: typing them with this
protocol keeps the import graph free of circles, type-only imports included.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.model import DHModel
from kalibrot_pin.problem.layout import ParameterLayout
from kalibrot_pin.problem.measurements import MeasurementModel
from kalibrot_pin.problem.state import CalibrationState


class ProblemLike(Protocol):
    """The attributes of a calibration problem that its helpers use."""

    @property
    def model(self) -> DHModel:
        """The nominal main chain."""

    @property
    def layout(self) -> ParameterLayout:
        """The parameter blocks."""

    @property
    def measurements(self) -> tuple[MeasurementModel, ...]:
        """The measurement models."""

    @property
    def initial(self) -> CalibrationState:
        """The values of the blocks before the data."""

    @property
    def estimate(self) -> NDArray[np.bool_]:
        """The estimate mask over the parameter names."""

    @property
    def weights(self) -> NDArray[np.float64]:
        """The per-component weights."""

    @property
    def register(self) -> tuple[str, ...]:
        """The blocks started by rigid registration."""

    @property
    def given(self) -> tuple[str, ...]:
        """The blocks whose value is given."""

    @property
    def chunk_size(self) -> int:
        """Samples per chunk of the normal equations."""

    @property
    def jacobian_method(self) -> str:
        """``"analytic"`` or ``"fd"``."""

    @property
    def n_markers(self) -> int:
        """Points per configuration of the sensors."""

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The parameter names."""

    def row_weights_of(self, model: MeasurementModel) -> NDArray[np.float64]:
        """The weights of ``model``'s rows."""


__all__: Sequence[str] = ("ProblemLike",)

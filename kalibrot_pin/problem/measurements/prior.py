"""A prior on the robot's parameters: the nominal values are known to a tolerance.

A regulariser in the maximum-likelihood sense: each DH parameter ``x_j`` is a measurement of
its nominal value ``x0_j`` with the tolerance ``sigma_j`` (e.g. 1 mm on lengths, 1 mrad on
angles: what the manufacturer guarantees)::

    r_j = (x0_j - x_j) / sigma_j          (one row per DH parameter, no data row)

The rows are normalised by their given standard deviations, so their noise level is 1 by
construction (:attr:`PriorMeasurement.known_noise`): with noise-level weights the prior is
weighted against the data by the data's estimated noise, which makes the cost a
posterior. It steers only the directions the data cannot tell apart (near-collinear axes,
a marker near a joint axis) and leaves the well-identified ones to the data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from kalibrot_pin.problem.measurements.base import ConstraintMeasurement, Evaluation, IntArray
from kalibrot_pin.problem.state import DH_BLOCK, CalibrationState, Observations


@dataclass(frozen=True)
class PriorMeasurement(ConstraintMeasurement):
    """The nominal DH parameters, known to per-parameter tolerances.

    Attributes:
        nominal: The nominal DH parameters (4 n,) [m, rad].
        sigma: Their tolerances (4 n,) [m, rad] (> 0).
    """

    nominal: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sigma: np.ndarray = field(default_factory=lambda: np.zeros(0))

    kind: ClassVar[str] = "prior"

    @property
    def blocks(self) -> tuple[str, ...]:
        """The DH block."""
        return (DH_BLOCK,)

    @property
    def row_components(self) -> tuple[str, ...]:
        """``prior`` for every row."""
        return ("prior",) * int(self.sigma.size)

    @property
    def row_groups(self) -> tuple[str, ...]:
        """The ``prior`` group."""
        return ("prior",) * int(self.sigma.size)

    @property
    def row_units(self) -> tuple[str, ...]:
        """Normalised (no unit)."""
        return ("1",) * int(self.sigma.size)

    def evaluate(
        self, state: CalibrationState, obs: Observations, idx: IntArray | None, jacobian: bool
    ) -> Evaluation:
        """Residuals ``(x0 - x) / sigma`` (4 n, 1) and the Jacobian ``diag(1 / sigma)``."""
        x = np.asarray(state.values[DH_BLOCK], dtype=float).reshape(-1)
        res = ((self.nominal - x) / self.sigma)[:, None]
        if not jacobian:
            return Evaluation(res)
        J = np.diag(1.0 / self.sigma)[:, :, None]  # (4 n params, 4 n rows, 1)
        return Evaluation(res, {DH_BLOCK: J})


__all__ = ["PriorMeasurement"]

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

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.problem.blocks import DHBlock
from kalibrot_pin.problem.measurements.base import (
    ConstraintMeasurement,
    Evaluation,
    IntArray,
    MeasurementModel,
    ModelContext,
    ModelOption,
    Units,
    parse_numbers,
)
from kalibrot_pin.problem.state import DH_BLOCK, CalibrationState, Observations

if TYPE_CHECKING:
    from kalibrot_pin.data import MeasurementSet
    from kalibrot_pin.model import DHModel


def _parse_prior(text: str, units: Units) -> tuple[float, float]:
    """``--prior 0.002,0.002`` -> (lengths [m], angles [rad])."""
    values = parse_numbers(text, 2)
    if values is None or not all(v > 0 for v in values):
        raise ProblemError(
            "--prior: expected two positive numbers LENGTH,ANGLE [m, rad], e.g. 0.002,0.002, "
            f"got {text!r}"
        )
    return values[0], values[1]


def prior_tolerances(
    prior: float | tuple[float, float] | Mapping[str, float], model: DHModel
) -> np.ndarray:
    """Tolerances (4 n,) [m, rad] of ``model``'s DH parameters from a ``prior`` option.

    A number applies to lengths [m] and angles [rad] alike; a pair is (lengths, angles); a
    mapping name -> tolerance sets some parameters (the others get no prior: infinite).

    Raises:
        ProblemError: Not one of those forms, an unknown name or a tolerance <= 0.
    """
    if isinstance(prior, Mapping):
        sigma = _named_tolerances(prior, model.parameter_names)
    else:
        sigma = _unit_tolerances(prior, DHBlock.of(model).units)
    if np.any(~(sigma > 0)):
        raise ProblemError(f"`prior` tolerances must be positive, got {prior!r}")
    return sigma


def _named_tolerances(prior: Mapping[str, float], names: tuple[str, ...]) -> np.ndarray:
    """Tolerances (4 n,) from a mapping name -> tolerance (infinite for the others)."""
    sigma = np.full(len(names), np.inf)
    for key, value in prior.items():
        if key not in names:
            raise ProblemError(
                f"`prior`: unknown DH parameter {key!r}; parameters are {list(names)}"
            )
        sigma[names.index(key)] = float(value)
    return sigma


def _unit_tolerances(prior: float | tuple[float, float], units: tuple[str, ...]) -> np.ndarray:
    """Tolerances (4 n,) by unit from one number or a pair (lengths [m], angles [rad])."""
    try:
        values = np.atleast_1d(np.asarray(prior, dtype=float))
        pair = tuple(float(v) for v in (values if values.size == 2 else np.repeat(values, 2)))
    except (TypeError, ValueError):
        raise ProblemError(
            f"`prior` must be a tolerance, (lengths, angles) or a mapping, got {prior!r}"
        ) from None
    if len(pair) != 2:
        raise ProblemError(f"`prior` must be (lengths [m], angles [rad]), got {prior!r}")
    return np.array([pair[0] if u == "m" else pair[1] for u in units])


@dataclass(frozen=True)
class PriorMeasurement(ConstraintMeasurement):
    """The nominal DH parameters, known to per-parameter tolerances.

    Attributes:
        nominal: The nominal DH parameters (4 n,) [m, rad].
        sigma: Their tolerances (4 n,) [m, rad] (> 0).
    """

    nominal: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sigma: np.ndarray = field(default_factory=lambda: np.zeros(0))
    index: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Positions (p,) of the parameters with a prior in the DH block's coordinates (default:
    all, in order)."""

    kind: ClassVar[str] = "prior"
    priority: ClassVar[int] = 90
    regularizer: ClassVar[bool] = True
    options: ClassVar[tuple[ModelOption, ...]] = (
        ModelOption(
            name="prior",
            flag="--prior",
            metavar="LENGTH,ANGLE",
            help="tolerances of the nominal DH parameters, e.g. 0.002,0.002 [m, rad]: a prior "
            "that steers only what the data cannot tell apart",
            parse=_parse_prior,
            evaluation=False,
        ),
    )

    def __post_init__(self) -> None:
        nominal = np.asarray(self.nominal, dtype=float).reshape(-1)
        sigma = np.asarray(self.sigma, dtype=float).reshape(-1)
        index = np.asarray(self.index, dtype=float).reshape(-1)
        if index.size == 0:
            index = np.arange(nominal.size, dtype=float)
        ok = np.all(np.isfinite(sigma)) and np.all(sigma > 0) and np.all(np.isfinite(nominal))
        if nominal.shape != sigma.shape or index.shape != sigma.shape or not ok:
            raise ProblemError(
                "a prior needs one finite nominal value and one positive finite tolerance per "
                "parameter it constrains"
            )
        if np.any(index != np.round(index)) or np.any(index < 0):
            raise ProblemError("a prior's `index` must hold parameter positions (integers >= 0)")
        object.__setattr__(self, "nominal", nominal)
        object.__setattr__(self, "sigma", sigma)
        object.__setattr__(self, "index", index.astype(np.int64))

    @classmethod
    def of(
        cls, model: DHModel, prior: float | tuple[float, float] | Mapping[str, float]
    ) -> PriorMeasurement:
        """The prior on ``model``'s DH parameters (see :func:`prior_tolerances`)."""
        sigma = prior_tolerances(prior, model)
        index = np.flatnonzero(np.isfinite(sigma))
        return cls(
            name="prior", nominal=np.asarray(model.vector, dtype=float)[index],
            sigma=sigma[index], index=index,
        )  # fmt: skip

    @classmethod
    def from_data(cls, data: MeasurementSet, context: ModelContext) -> tuple[MeasurementModel, ...]:
        """The prior of the ``prior`` option on the main chain, if given."""
        prior = context.option("prior")
        return () if prior is None else (cls.of(context.tree.main, prior),)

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
        """Residuals ``(x0 - x) / sigma`` (p, 1) and the Jacobian (4 n, p, 1) of the prediction."""
        x = np.asarray(state.values[DH_BLOCK], dtype=float).reshape(-1)
        res = ((self.nominal - x[self.index]) / self.sigma)[:, None]
        if not jacobian:
            return Evaluation(res)
        J = np.zeros((x.size, self.sigma.size, 1))  # (4 n params, p rows, 1)
        J[self.index, np.arange(self.sigma.size), 0] = 1.0 / self.sigma
        return Evaluation(res, {DH_BLOCK: J})


__all__ = ["PriorMeasurement", "prior_tolerances"]

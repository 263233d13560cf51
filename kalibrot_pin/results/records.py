"""The small records of a calibration run, and the JSON number helper they share.

* :class:`IntermediateResult`: what the ``callback`` receives after every iteration;
* :class:`IterationRecord`: one iteration of the solver (the result's ``history``);
* :class:`ParameterRow`: one row of the per-parameter table;
* :class:`Timings`: where the wall-clock time went.

Re-exported by :mod:`kalibrot_pin.results.result`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.analysis import ObservabilityIndices

__all__ = ["IntermediateResult", "IterationRecord", "ParameterRow", "Timings"]

FloatArray = NDArray[np.float64]


def _f(v: float) -> float | None:
    return float(v) if v is not None and np.isfinite(v) else None


@dataclass(frozen=True)
class IntermediateResult:
    """What the ``callback`` receives after every iteration.

    Attributes:
        nit: Iteration number (1-based). x: current coordinates (N,). cost: current cost.
        damping: LM damping after the iteration. step_norm: norm of the tried step.
        accepted: whether the step was accepted.
    """

    nit: int
    x: FloatArray
    cost: float
    damping: float
    step_norm: float
    accepted: bool


@dataclass(frozen=True)
class IterationRecord:
    """One iteration of the solver.

    Attributes:
        iteration: 1-based iteration number.
        cost: Cost after the iteration (the accepted one).
        trial_cost: Cost at the tried point.
        damping: LM damping lambda used for the step.
        step_norm: Euclidean norm of the step (parameter units).
        accepted: Whether the step was accepted.
        rank: Rank of the column-scaled Jacobian of the requested parameters.
        observability: Observability indices on the estimated subset.
        identification_matrix: K (N_req, N_req) over the requested parameters, or None.
        base_parameters: Base parameter expressions at this iteration.
        elapsed: Seconds since the start.
    """

    iteration: int
    cost: float
    trial_cost: float
    damping: float
    step_norm: float
    accepted: bool
    rank: int
    observability: ObservabilityIndices | None
    identification_matrix: FloatArray | None
    base_parameters: tuple[str, ...]
    elapsed: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (without K)."""
        return {
            "iteration": self.iteration,
            "cost": _f(self.cost),
            "trial_cost": _f(self.trial_cost),
            "damping": _f(self.damping),
            "step_norm": _f(self.step_norm),
            "accepted": self.accepted,
            "rank": self.rank,
            "observability": None if self.observability is None else self.observability.to_dict(),
            "elapsed": self.elapsed,
        }


@dataclass(frozen=True)
class ParameterRow:
    """One parameter of the table: values in metres / radians (coordinates).

    ``estimated``: moved by the solver; ``identifiable``: identifiable on its own from the
    data (not only in a combination).
    """

    name: str
    joint: str
    initial: float
    final: float
    std: float
    estimated: bool
    identifiable: bool
    lower: float
    upper: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {
            "name": self.name,
            "joint": self.joint,
            "initial": self.initial,
            "final": self.final,
            "std": _f(self.std),
            "estimated": self.estimated,
            "identifiable": self.identifiable,
            "lower": _f(self.lower),
            "upper": _f(self.upper),
        }


@dataclass(frozen=True)
class Timings:
    """Wall-clock seconds: chain passes (FK + Jacobian), normal equations, steps, the rest."""

    kinematics: float
    normal_equations: float
    step: float
    bookkeeping: float
    total: float

    def to_dict(self) -> dict[str, float]:
        """JSON-ready dictionary."""
        return {
            "kinematics": self.kinematics,
            "normal_equations": self.normal_equations,
            "step": self.step,
            "bookkeeping": self.bookkeeping,
            "total": self.total,
        }

"""Weights from the data: variance components of the residual groups.

Every residual row belongs to a noise group: ``position`` (a sensor's point coordinates
[m]), ``orientation`` (a sensor's orientation rows [rad for ``"log"``, quaternion units for
``"quaternion"``]), ``fixed_point`` (fixed-point rows [m]), ``plane`` (contacts [m]),
``distance`` (known distances [m]). Least squares is the maximum-likelihood estimate only
when each group is weighted by ``1 / sigma_g^2``; with unit weights, metres and radians are
added as if they were equally precise, and the noisier group degrades the other's estimate
(``docs/campaign.md``).

:func:`variance_components` estimates the levels from the residuals of a calibration
(Förstner's estimator): with weights ``w_g``, the variance factor of group ``g`` is

.. code-block:: text

    s_g^2 = (w_g sum_rows_in_g r^2) / red_g,      red_g = n_g - tr(N^-1 N_g)

where ``N_g = J_g^T w_g J_g`` is the normal matrix of the group's rows alone, ``N`` their
sum and ``red_g`` the group's share of the redundancy (the red_g add up to
``n_rows - n_estimated``). :func:`kalibrot_pin.calibrate` with ``auto_weights=True`` repeats
calibrate -> estimate -> re-weight (``w_g <- w_g s_ref^2 / s_g^2``: the first group, the
reference, keeps its weights, so the cost stays in its units) until the weights change by
less than :data:`WEIGHT_RTOL`, which typically takes two or three rounds. Rows normalised by
a given accuracy (a known distance, a prior: their noise is 1 by construction) get the
reference's variance factor as weight, which makes the cost a posterior. Any other group
whose redundancy is below :data:`MIN_REDUNDANCY` carries no estimate of its own noise: its
weight stays as given.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.geometry import pinvh

if TYPE_CHECKING:
    from kalibrot_pin.problem import CalibrationProblem, CalibrationState

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class FittedResult(Protocol):
    """What :func:`variance_components` reads of a calibration result.

    A :class:`~kalibrot_pin.results.CalibrationResult`, typed by its attributes so that
    ``analysis`` does not import ``results`` (which imports it).
    """

    @property
    def problem(self) -> CalibrationProblem:
        """The problem that was solved."""

    @property
    def state(self) -> CalibrationState:
        """The final state."""

    @property
    def parameters(self) -> Sequence[Any]:
        """The parameter table (rows with an ``estimated`` flag)."""


WEIGHT_RTOL = 0.01
"""Relative change of the orientation/position weight ratio that ends the rounds."""
MAX_ROUNDS = 8
"""Most calibrate -> re-weight rounds of ``auto_weights=True``."""
MIN_REDUNDANCY = 1.0
"""Smallest redundancy share for which a group's noise level is estimated."""
KNOWN_NOISE_FLOOR = 1e-12
"""Smallest weight of the rows normalised by a given accuracy: the reference group's
variance factor is not believed below (1 um)^2, so that a noise-free fit does not drop a
known distance (the scale) or a prior."""


@dataclass(frozen=True)
class VarianceComponents:
    """Noise levels estimated from the residuals, and the weights they imply.

    Attributes:
        groups: The noise groups with rows of non-zero weight (``position``,
            ``orientation``, ``fixed_point``, ``plane``, ``distance``), in the order of
            the problem's weight components.
        sigma: Estimated noise standard deviation per group, per row [m, rad or
            quaternion units]; NaN where the redundancy is too small to tell.
        redundancy: Each group's share of the redundancy ``n_g - tr(N^-1 N_g)``.
        n_rows: Residual rows per group.
        weights: Per-component weights (over the problem's weight components) that
            weight each group by ``1 / sigma_g^2`` relative to the reference group (its
            weights 1).
        rounds: Calibrations run (1 when only computed, not iterated).
        converged: Whether the weight ratio settled within :data:`WEIGHT_RTOL`.
    """

    groups: tuple[str, ...]
    sigma: tuple[float, ...]
    redundancy: tuple[float, ...]
    n_rows: tuple[int, ...]
    weights: tuple[float, ...]
    rounds: int = 1
    converged: bool = True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {
            "groups": list(self.groups),
            "sigma": [float(s) if np.isfinite(s) else None for s in self.sigma],
            "redundancy": [float(r) for r in self.redundancy],
            "n_rows": list(self.n_rows),
            "weights": [float(w) for w in self.weights],
            "rounds": self.rounds,
            "converged": self.converged,
        }


def variance_components(result: FittedResult, data: MeasurementSet) -> VarianceComponents:
    """Estimate the noise level of every residual group from a calibration's residuals.

    Uses the training data and the result's problem and state: one pass for the residuals
    and one normal-equation pass per group at the final point, over the estimated
    parameters.

    Args:
        result: A calibration with the default (linear) loss.
        data: Its training measurements.

    Returns:
        The :class:`VarianceComponents`; ``weights`` are the next round's weights.
    """
    problem, state = result.problem, result.state
    obs = problem.observations(data)
    comps = problem.component_names
    w = np.asarray(problem.weights, dtype=float)
    group_of = _group_of(problem)
    order = _weighted_groups(comps, w, group_of)
    cols = np.array([j for j, p in enumerate(result.parameters) if p.estimated], dtype=np.int64)
    residuals = problem.residuals_by_model(state, obs)
    Ns, sums, counts = [], [], []
    for g in order:
        wg = np.where(_members(comps, group_of, g), w, 0.0)
        pg = dataclasses.replace(problem, weights=wg)
        Ns.append(pg.normal_equations(state, obs, cols).H)
        total, n = _weighted_square_sum(pg, residuals)
        sums.append(total)
        counts.append(n)
    reds = _redundancies(Ns, counts, cols.size)
    factors = [
        total / red if red >= MIN_REDUNDANCY else float("nan")
        for total, red in zip(sums, reds, strict=True)
    ]
    sigmas = [
        _sigma(s2, _mean_weight(comps, w, group_of, g))
        for g, s2 in zip(order, factors, strict=True)
    ]
    return VarianceComponents(
        groups=tuple(order),
        sigma=tuple(sigmas),
        redundancy=tuple(reds),
        n_rows=tuple(counts),
        weights=tuple(float(x) for x in _next_weights(problem, order, factors, group_of, w)),
    )


def _members(comps: Sequence[str], group_of: dict[str, str], group: str) -> BoolArray:
    """Which weight components (len(comps),) belong to ``group``."""
    return np.array([group_of[c] == group for c in comps])


def _mean_weight(
    comps: Sequence[str], w: FloatArray, group_of: dict[str, str], group: str
) -> float:
    """The mean of the non-zero weights of the group's components."""
    return float(
        np.mean([wc for c, wc in zip(comps, w, strict=True) if group_of[c] == group and wc > 0])
    )


def _sigma(s2: float, w_ref: float) -> float:
    """Noise per row of a variance factor ``s2`` under the weight ``w_ref`` (NaN for NaN)."""
    return float(np.sqrt(s2 / w_ref)) if s2 == s2 else float("nan")


def _group_of(problem: CalibrationProblem) -> dict[str, str]:
    """Weight component -> noise group (components without rows by their name)."""
    group_of = {
        c: g
        for m in problem.measurements
        for c, g in zip(m.row_components, m.row_groups, strict=True)
    }
    for m in problem.measurements:  # components without rows (x, y, z without markers)
        for c in m.weight_components:
            group_of.setdefault(c, "position" if c in ("x", "y", "z") else "orientation")
    return group_of


def _weighted_groups(comps: Sequence[str], w: FloatArray, group_of: dict[str, str]) -> list[str]:
    """The groups of the components of non-zero weight, in the components' order."""
    order: list[str] = []
    for c, wc in zip(comps, w, strict=True):
        g = group_of[c]
        if wc > 0 and g not in order:
            order.append(g)
    return order


def _weighted_square_sum(
    problem: CalibrationProblem, residuals: dict[str, FloatArray]
) -> tuple[float, int]:
    """``sum w r^2`` over the rows of non-zero weight of ``problem``, and their number."""
    total, n = 0.0, 0
    for m in problem.measurements:
        rw = problem.row_weights_of(m)
        r = residuals[m.name]
        total += float(np.sum(r * r * rw[None, :]))
        n += int(np.count_nonzero(rw)) * r.shape[0]
    return total, n


def _redundancies(Ns: list[FloatArray], counts: list[int], p: int) -> list[float]:
    """Each group's share ``n_g - tr(N^-1 N_g)`` of the redundancy (``p`` estimated)."""
    N = np.sum(Ns, axis=0) if Ns else np.zeros((p, p))
    d = np.sqrt(np.clip(np.diag(N), 0.0, None))
    d = np.where(d > 0, d, 1.0)
    dd = np.outer(d, d)
    inv = pinvh(N / dd) if p else np.zeros((0, 0))  # traces are scale-invariant
    return [
        float(n_g - np.trace(inv @ (Ng / dd))) if p else float(n_g)
        for Ng, n_g in zip(Ns, counts, strict=True)
    ]


def _next_weights(
    problem: CalibrationProblem,
    order: list[str],
    factors: list[float],
    group_of: dict[str, str],
    w: FloatArray,
) -> FloatArray:
    """The next round's weights: each group by ``s_ref^2 / s_g^2`` relative to the first.

    Rows normalised by a given accuracy get the reference's variance factor; a group without
    an estimate of its own keeps its weights, as do all when the reference has none.
    """
    new_w = w.copy()
    if not (factors and np.isfinite(factors[0]) and factors[0] > 0):
        return new_w
    comps, known = problem.component_names, _known_noise_groups(problem)
    for g, f in zip(order[1:], factors[1:], strict=True):
        sel = _members(comps, group_of, g)
        if g in known:  # unit noise by construction: weighted by the reference's
            new_w[sel] = max(factors[0], KNOWN_NOISE_FLOOR)
        elif np.isfinite(f) and f > 0:
            new_w[sel] = w[sel] * factors[0] / f
    return new_w


def _known_noise_groups(problem: CalibrationProblem) -> set[str]:
    """The groups of rows normalised by a given accuracy (known distances, a prior)."""
    return {g for m in problem.measurements if m.known_noise for g in m.row_groups}


__all__ = [
    "MAX_ROUNDS",
    "KNOWN_NOISE_FLOOR",
    "MIN_REDUNDANCY",
    "WEIGHT_RTOL",
    "VarianceComponents",
    "variance_components",
]

"""Weights from the data: variance components of the position and orientation residuals.

A tracker that measures points and orientations has two noise levels, ``sigma_p`` [m] on
every point coordinate and ``sigma_o`` on every orientation row [rad for ``"log"``,
quaternion units for ``"quaternion"``]. Least squares is the maximum-likelihood estimate
only when each group of rows is weighted by ``1 / sigma_g^2``; with unit weights, metres
and radians are added as if they were equally precise, and the noisier group degrades the
other's estimate (``docs/campaign.md``).

:func:`variance_components` estimates both levels from the residuals of a calibration
(Förstner's estimator): with weights ``w_g``, the variance factor of group ``g`` is

.. code-block:: text

    s_g^2 = (w_g sum_rows_in_g r^2) / red_g,      red_g = n_g - tr(N^-1 N_g)

where ``N_g = J_g^T w_g J_g`` is the normal matrix of the group's rows alone, ``N`` their
sum and ``red_g`` the group's share of the redundancy (the red_g add up to
``n_rows - n_estimated``). :func:`kalibrot_pin.calibrate` with ``auto_weights=True`` repeats
calibrate -> estimate -> re-weight (``w_g <- w_g / s_g^2``, the position weight kept at 1,
so the cost stays in square metres) until the weight ratio changes by less than
:data:`WEIGHT_RTOL`, which typically takes two or three rounds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.geometry import pinvh

if TYPE_CHECKING:
    from kalibrot_pin.results import CalibrationResult

FloatArray = NDArray[np.float64]

WEIGHT_RTOL = 0.01
"""Relative change of the orientation/position weight ratio that ends the rounds."""
MAX_ROUNDS = 8
"""Most calibrate -> re-weight rounds of ``auto_weights=True``."""


@dataclass(frozen=True)
class VarianceComponents:
    """Noise levels estimated from the residuals, and the weights they imply.

    Attributes:
        groups: ``("position", "orientation")``, or the one group the weights use.
        sigma: Estimated noise standard deviation per group: per point coordinate [m],
            per orientation row [rad for ``"log"``, quaternion units for
            ``"quaternion"``].
        redundancy: Each group's share of the redundancy ``n_g - tr(N^-1 N_g)``.
        n_rows: Residual rows per group.
        weights: Per-component weights (x, y, z, then the orientation components) that
            weight each group by ``1 / sigma_g^2`` relative to the positions (position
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
            "sigma": [float(s) for s in self.sigma],
            "redundancy": [float(r) for r in self.redundancy],
            "n_rows": list(self.n_rows),
            "weights": [float(w) for w in self.weights],
            "rounds": self.rounds,
            "converged": self.converged,
        }


def variance_components(result: CalibrationResult, data: MeasurementSet) -> VarianceComponents:
    """Estimate the position and orientation noise levels from a calibration's residuals.

    Uses the training data kept in the result's problem and state: one pass for the
    residuals and one normal-equation pass per group at the final point, over the
    estimated parameters.

    Args:
        result: A calibration with the default (linear) loss.
        data: Its training measurements.

    Returns:
        The :class:`VarianceComponents`; ``weights`` are the next round's weights.
    """
    problem, state = result.problem, result.state
    obs = problem.observations(data)
    w = np.asarray(problem.weights, dtype=float)
    K3 = 3 * problem.n_markers
    n_o = w.size - 3
    groups: list[tuple[str, FloatArray]] = []
    if np.any(w[:3] > 0):
        pos_w = w.copy()
        pos_w[3:] = 0.0
        groups.append(("position", pos_w))
    if n_o and np.any(w[3:] > 0):
        ori_w = w.copy()
        ori_w[:3] = 0.0
        groups.append(("orientation", ori_w))
    cols = np.array([j for j, p in enumerate(result.parameters) if p.estimated], dtype=np.int64)
    res = problem.residuals(state, obs)  # (M, rows)
    row_w = problem.row_weights
    sq = res * res * row_w[None, :]
    Ns = []
    for _, wg in groups:
        pg = dataclasses.replace(problem, weights=wg)
        ne = pg.normal_equations(state, obs, cols)
        Ns.append(ne.H)
    N = np.sum(Ns, axis=0)
    d = np.sqrt(np.clip(np.diag(N), 0.0, None))
    d = np.where(d > 0, d, 1.0)
    dd = np.outer(d, d)
    inv = pinvh(N / dd) if cols.size else np.zeros((0, 0))  # traces are scale-invariant
    names, sigmas, reds, rows = [], [], [], []
    factors = []
    M = obs.n_samples
    for (name, _), Ng in zip(groups, Ns, strict=True):
        if name == "position":
            sel = np.zeros(row_w.size, dtype=bool)
            sel[:K3] = np.tile(w[:3] > 0, problem.n_markers)
            w_ref = w[:3][w[:3] > 0]
        else:
            sel = np.zeros(row_w.size, dtype=bool)
            sel[K3:] = w[3:] > 0
            w_ref = w[3:][w[3:] > 0]
        n_g = int(np.count_nonzero(sel)) * M
        red = float(n_g - np.trace(inv @ (Ng / dd))) if cols.size else float(n_g)
        s2 = float(sq[:, sel].sum()) / red if red > 0 else float("nan")
        factors.append(s2)
        names.append(name)
        # noise per row of the group: the variance factor over the group's (common) weight
        sigmas.append(float(np.sqrt(s2 / float(np.mean(w_ref)))) if s2 == s2 else float("nan"))
        reds.append(red)
        rows.append(n_g)
    new_w = w.copy()
    if len(factors) == 2 and all(np.isfinite(f) and f > 0 for f in factors):
        ratio = factors[0] / factors[1]
        new_w[3:] = w[3:] * ratio
    return VarianceComponents(
        groups=tuple(names),
        sigma=tuple(sigmas),
        redundancy=tuple(reds),
        n_rows=tuple(rows),
        weights=tuple(float(x) for x in new_w),
    )


__all__ = ["MAX_ROUNDS", "WEIGHT_RTOL", "VarianceComponents", "variance_components"]

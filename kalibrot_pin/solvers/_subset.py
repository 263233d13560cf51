"""Which parameters the iterations estimate: the identifiable subset and the noise level.

The subset chosen by pivoted QR at the start is kept during the iterations, with
hysteresis (:func:`update_subset`); directions that the measurement noise, not the data,
decides are held once the Gauss-Newton model says the fit is at the noise level
(:func:`noise_dominated`, :func:`model_minimum`).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.analysis import BaseParameters, base_parameters, parameter_std
from kalibrot_pin.problem import CalibrationProblem
from kalibrot_pin.solvers._step import pinv_step, scaled_system

FloatArray = NDArray[np.float64]
logger = logging.getLogger(__name__)


ROBUST_STD_FRACTION = 0.01
"""A parameter joins the estimated subset during the iterations only if its standard
deviation is below this fraction of its plausible range (see :func:`update_subset`)."""


def parameter_scales(problem: CalibrationProblem, circle: NDArray[np.bool_]) -> FloatArray:
    """Plausible range (N,) of every parameter [m or rad].

    The width of its bounds where they are finite (and not a full turn), otherwise the
    block's plausible range (twice the default half-widths: 0.2 m for lengths, 0.6 rad for
    angles).
    """
    width = problem.upper - problem.lower
    finite = np.isfinite(width) & (width > 0) & ~circle
    return np.where(finite, width, problem.layout.scales())


def favour(pref: FloatArray, keep: NDArray[np.int64]) -> FloatArray:
    """``pref`` with the entries ``keep`` made overwhelmingly preferred (kept independent)."""
    out = np.array(pref, dtype=float)
    out[keep] *= 1e6
    return out


def update_subset(
    H: FloatArray,
    fcols: NDArray[np.int64],
    scols: NDArray[np.int64],
    bp_free: BaseParameters,
    pref: FloatArray,
    sigma2: float,
    scales: FloatArray,
    rank_tol: float,
) -> NDArray[np.int64]:
    """The estimated subset after an accepted step (hysteresis on the rank).

    The subset chosen at the initial point is kept, with two exceptions:

    * it became rank deficient: its dependent members are dropped (re-selected within
      the subset, the other parameters keep their roles);
    * the rank of all free parameters increased *robustly*: the larger subset (a superset
      of the current one) is taken only if every one of its parameters has a standard
      deviation ``sigma sqrt((H^-1)_jj)`` below ``ROBUST_STD_FRACTION`` of its plausible
      range, or at most twice its standard deviation in the current subset. A
      near-dependence that appears only because an estimate moved a little off an exact
      geometry (e.g. ``alpha3`` of the Stanford arm leaving 0 makes ``theta3`` and
      ``theta4`` differ by a hair) gives standard deviations of the order of a radian and
      is not taken: the solver would otherwise drift along it.

    When the larger subset is taken, a current member that the data do not determine at
    all (its standard deviation there above :data:`UNIDENTIFIED_FRACTION` of its plausible
    range) is not kept but held: it came in at the start only through an inexact geometry,
    and kept, the solver would drift along it. E.g. plane contacts of a UR5: the initial
    plane estimate, tilted by a degree, makes ``a1`` and ``d4`` (horizontal moves, which a
    horizontal plane never sees) look identifiable at the start, while ``theta5`` and
    ``alpha5`` do not with the marker estimate on the flange; after the first step those
    two are identified clearly and join, and ``a1`` and ``d4`` (standard deviations of 9 to
    19 times their range) are held, not estimated while the plane estimate levels out. The
    new members are judged with those members in, so a near-dependent pair is never
    exchanged (``theta4`` for ``theta3``: both have such standard deviations together).

    Args:
        H: Normal matrix over the free columns ``fcols`` (F, F).
        fcols: Free parameter indices (F,), sorted.
        scols: Currently estimated indices (S,), a sorted subset of ``fcols``.
        bp_free: Base parameters of ``H`` with the rank threshold.
        pref: Preference weights (F,) of :func:`base_parameters`.
        sigma2: Residual variance estimate (weighted units squared).
        scales: Plausible range per parameter (N,) (:func:`parameter_scales`).
        rank_tol: Relative singular-value threshold.

    Returns:
        The new sorted subset.
    """
    spos = np.searchsorted(fcols, scols)
    H_s = H[np.ix_(spos, spos)]
    bp_sub = base_parameters(H_s, normal=True, rank_tol=rank_tol, preference=pref[spos])
    if bp_sub.rank < scols.size:
        return scols[bp_sub.independent]
    if bp_free.rank <= scols.size:
        return scols
    bp_c = base_parameters(H, normal=True, rank_tol=rank_tol, preference=favour(pref, spos))
    cand = fcols[bp_c.independent]
    if cand.size <= scols.size or not np.all(np.isin(scols, cand)):
        return scols
    cpos = np.searchsorted(fcols, cand)
    std_c, _ = parameter_std(H[np.ix_(cpos, cpos)], sigma2)
    std_s, _ = parameter_std(H_s, sigma2)
    limit = ROBUST_STD_FRACTION * scales[cand]
    inside = np.searchsorted(cand, scols)
    limit[inside] = np.maximum(limit[inside], 2.0 * std_s)
    if not (np.all(np.isfinite(std_c)) and np.all(std_c <= limit)):
        return scols
    loose = _not_determined(H[np.ix_(cpos, cpos)], std_c, inside, sigma2, scales[cand])
    if loose.any():
        logger.info(
            "rank increased to %d: estimating %d more parameters, holding %d that the data "
            "do not determine (standard deviation above %g of the range)", cand.size,
            cand.size - scols.size, int(loose.sum()), UNIDENTIFIED_FRACTION,
        )  # fmt: skip
        return cand[~loose]
    logger.info("rank increased to %d: estimating %d more parameters", cand.size,
                cand.size - scols.size)  # fmt: skip
    return cand


def _not_determined(
    H_c: FloatArray, std_c: FloatArray, inside: NDArray[np.int64], sigma2: float, scales: FloatArray
) -> NDArray[np.bool_]:
    """The current members (positions ``inside`` of the candidate) the data do not determine.

    The least determined first: the member whose standard deviation is the largest multiple
    of its range above :data:`UNIDENTIFIED_FRACTION` is held, and the others are judged
    again without it (a parameter coupled only to a held one, such as a plane's offset to
    ``a1``, is then determined), until every member left is below.

    Args:
        H_c: Normal matrix of the candidate subset (C, C).
        std_c: Standard deviations in the candidate (C,).
        inside: Positions of the current members in the candidate.
        sigma2: Residual variance estimate.
        scales: Plausible ranges (C,) of the candidate's parameters.

    Returns:
        Mask (C,) of the members to hold.
    """
    current = np.zeros(std_c.size, dtype=bool)
    current[inside] = True
    loose = np.zeros(std_c.size, dtype=bool)
    std = std_c
    while True:
        ratio = np.where(current & ~loose, std / scales, 0.0)
        worst = int(np.argmax(ratio))
        if not ratio[worst] > UNIDENTIFIED_FRACTION:
            return loose
        loose[worst] = True
        keep = np.flatnonzero(~loose)
        std = np.zeros(std_c.size)
        std[keep] = parameter_std(H_c[np.ix_(keep, keep)], sigma2)[0]


NOISE_LEVEL = 0.5
"""The fit is at the noise level (the noise-dominated directions are checked) when the
minimum of the Gauss-Newton model of the estimated subset is at least this fraction of the
current cost: the undamped step could at most halve it (see :func:`model_minimum`)."""
UNIDENTIFIED_FRACTION = 0.5
"""A direction whose standard deviation exceeds this fraction of a parameter's plausible
range is decided by the noise, not by the data (see :func:`noise_dominated`)."""


def noise_dominated(H: FloatArray, sigma2: float, scales: FloatArray) -> int:
    """Number of directions of ``H`` along which the noise, not the data, sets the estimate.

    Eigen-directions ``v_k`` (singular values ``s_k``) of the column-scaled normal matrix;
    direction ``k`` moves parameter ``j`` by a standard deviation
    ``sigma |v_kj| / (s_k ||J_j||)``. It is noise-dominated when that exceeds
    :data:`UNIDENTIFIED_FRACTION` of the parameter's plausible range for some ``j``: e.g.
    a marker on the last joint's axis makes ``theta5``, ``d5`` and the last link's ``a6``,
    ``alpha6`` of a modified-DH UR5 equivalent along a curved manifold, which a marker
    estimate 0.1 mm off the axis makes look identifiable (singular value 4e-4) while its
    standard deviation is a radian.

    Args:
        H: Normal matrix (S, S) of the estimated parameters.
        sigma2: Residual variance estimate.
        scales: Plausible ranges (S,) [m or rad].

    Returns:
        The count (0 when every direction is determined by the data).
    """
    if H.shape[0] == 0 or not sigma2 > 0:
        return 0
    d = np.sqrt(np.clip(np.diag(H), 0.0, None))
    if not np.all(d > 0):
        return 0
    lam, V = np.linalg.eigh(H / np.outer(d, d))
    s = np.sqrt(np.clip(lam, 0.0, None))
    with np.errstate(divide="ignore"):
        contrib = math.sqrt(sigma2) * np.abs(V) / (s[None, :] * (d * scales)[:, None])
    return int(np.count_nonzero(contrib.max(axis=0) > UNIDENTIFIED_FRACTION))


def model_minimum(H: FloatArray, g: FloatArray, cost: float, scales: FloatArray) -> float:
    """Fraction of ``cost`` left at the minimum of the Gauss-Newton model (in [0, 1]).

    The model ``cost - g^T dx + 0.5 dx^T H dx`` of the normal equations ``H``, ``g`` at
    the current point (``cost`` is the value they were formed for: ``0.5 sum w_m s_m`` with
    the IRLS weights) predicts the decrease ``0.5 g^T H^-1 g`` of the undamped step. What is
    left, ``1 - decrease / cost``, is what the local model cannot explain: times the
    residual variance it estimates the noise variance without waiting for the iterations to
    get there. In a narrow curved valley the damped steps are short and the cost falls by a
    steady fraction per step for many iterations, while the model already sees how far it
    can fall (the decrease along the valley's flat directions is overestimated, if anything,
    which makes the estimate conservative).
    """
    if not cost > 0 or H.shape[0] == 0:
        return 1.0
    Hs, gs, _ = scaled_system(H, g, scales)
    gn = pinv_step(Hs, gs, 1e-12, gs, gs)
    decrease = 0.5 * float(gs @ gn)
    if not math.isfinite(decrease):
        return 0.0
    return min(max(1.0 - decrease / cost, 0.0), 1.0)


__all__ = [
    "NOISE_LEVEL",
    "ROBUST_STD_FRACTION",
    "UNIDENTIFIED_FRACTION",
    "favour",
    "model_minimum",
    "noise_dominated",
    "parameter_scales",
    "update_subset",
]

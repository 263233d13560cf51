"""One Levenberg-Marquardt step on the Jacobi-scaled normal equations.

``Hs = D H D`` with ``D = diag(H)^-1/2`` makes metres and radians comparable; the damped
step solves ``(Hs + lambda I) ds = gs`` and ``dx = D ds``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.geometry import solve_spd

FloatArray = NDArray[np.float64]

DEAD_COLUMN = 1e-10
"""A parameter whose Jacobian column, times its plausible range, is below this fraction of
the largest such product moves nothing: it takes no step."""


def pinv_step(
    Hs: FloatArray, gs: FloatArray, damping: float, lb: FloatArray, ub: FloatArray
) -> FloatArray:
    """Damped least-squares step ``(Hs + lambda I)^-1 gs`` (bounds ignored)."""
    del lb, ub
    A = Hs + damping * np.eye(Hs.shape[0])
    try:
        return solve_spd(A, gs)
    except (np.linalg.LinAlgError, ValueError):
        return np.asarray(np.linalg.lstsq(A, gs, rcond=None)[0], dtype=float)


def scaled_system(
    H: FloatArray, g: FloatArray, scales: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Jacobi-scaled normal equations ``(Hs, gs, d)`` with ``Hs = H / (d d^T)``, ``gs = g / d``.

    ``d = sqrt(diag H)``. A column that cannot move the residuals (``||J_j||`` times the
    parameter's plausible range ``scales`` is rounding noise next to the others, e.g.
    theta7 while a7 = 0 with positions only) takes no step: its row and column are zeroed
    and ``d_j = 1`` (Jacobi scaling would blow its step up by 1e13).
    """
    d = np.sqrt(np.clip(np.diag(H), 0.0, None))
    effect = d * scales
    dead = effect <= DEAD_COLUMN * (float(effect.max()) if effect.size else 0.0)
    d = np.where(dead, 1.0, d)
    H = np.where(dead[:, None] | dead[None, :], 0.0, H)
    g = np.where(dead, 0.0, g)
    return H / np.outer(d, d), g / d, d


__all__ = ["DEAD_COLUMN", "pinv_step", "scaled_system"]

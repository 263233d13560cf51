"""Private dense linear algebra on the small normal-equation matrices.

Cholesky solves and pseudo-inverses are plain numpy. The pivoted QR is
``scipy.linalg.qr``, imported inside :func:`qr_pivots` so that ``import kalibrot_pin`` does
not load scipy (importing ``scipy.linalg`` takes about 0.2 s, paid by the first call).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def qr_pivots(A: FloatArray) -> NDArray[np.int64]:
    """Column order of the Householder QR of ``A`` with column pivoting (Businger-Golub).

    LAPACK's ``dgeqp3`` through ``scipy.linalg.qr(pivoting=True)``: at each step the
    remaining column of largest norm is moved to the front (on exact ties the order is
    LAPACK's; callers that care break ties by scaling the columns).

    Args:
        A: Matrix (m, n), finite.

    Returns:
        The permutation (n,): ``A[:, piv] = Q R`` with ``|R_kk|`` non-increasing.
    """
    from scipy.linalg import qr

    _, piv = qr(np.asarray(A, dtype=float), mode="r", pivoting=True)
    return np.asarray(piv, dtype=np.int64)


def solve_spd(A: FloatArray, b: FloatArray) -> FloatArray:
    """Solve ``A x = b`` for a symmetric positive definite ``A`` of shape (n, n) (Cholesky).

    Raises:
        numpy.linalg.LinAlgError: ``A`` is not positive definite.
    """
    L = np.linalg.cholesky(A)
    y = np.linalg.solve(L, b)
    return np.asarray(np.linalg.solve(L.T, y), dtype=float)


def pinvh(A: FloatArray) -> FloatArray:
    """Pseudo-inverse of a symmetric matrix of shape (n, n) (eigenvalues below ``n eps max|lambda|`` dropped)."""
    lam, V = np.linalg.eigh(A)
    tol = max(A.shape) * np.finfo(float).eps * (np.abs(lam).max() if lam.size else 0.0)
    keep = np.abs(lam) > tol
    return np.asarray((V[:, keep] / lam[keep]) @ V[:, keep].T, dtype=float)

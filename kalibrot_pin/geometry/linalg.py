"""Private dense linear algebra on the small normal-equation matrices.

Plain numpy. The pivoted QR (:func:`qr_pivots`) is a short loop rather than
``scipy.linalg.qr(pivoting=True)``: every ``calibrate`` needs it for the base parameters, and
importing ``scipy.linalg`` costs 0.12-0.15 s on the reference machine, about a fifth of the
whole 63,500-point W2 run; the tests check it against ``scipy.linalg.qr`` as the oracle.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def qr_pivots(A: FloatArray) -> NDArray[np.int64]:
    """Column order of the Householder QR of ``A`` with column pivoting (Businger-Golub).

    At each step the remaining column of largest norm (the first one on ties) is moved to
    the front, as LAPACK's ``dgeqp3`` does; norms are recomputed exactly, not downdated. The
    loop runs ``min(m, n)`` times on matrices of a few dozen columns.

    Args:
        A: Matrix (m, n), finite.

    Returns:
        The permutation (n,): ``A[:, piv] = Q R`` with ``|R_kk|`` non-increasing.
    """
    R = np.array(A, dtype=float, copy=True)
    m, n = R.shape
    piv = np.arange(n, dtype=np.int64)
    for k in range(min(m, n)):
        norms = np.einsum("ij,ij->j", R[k:, k:], R[k:, k:])
        j = k + int(np.argmax(norms))
        if j != k:
            R[:, [k, j]] = R[:, [j, k]]
            piv[[k, j]] = piv[[j, k]]
        x = R[k:, k]
        alpha = float(np.linalg.norm(x))
        if alpha == 0.0:
            break
        v = x.copy()
        v[0] += np.copysign(alpha, x[0])
        v /= np.linalg.norm(v)
        R[k:, k:] -= 2.0 * np.outer(v, v @ R[k:, k:])
    return piv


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

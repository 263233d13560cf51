"""Private dense linear algebra on the small normal-equation matrices (numpy only).

The matrices here are at most a few hundred wide, so plain numpy is fast enough, and
avoiding ``scipy.linalg`` keeps the import of the calibration path about 0.3 s faster.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def qr_pivots(A: FloatArray) -> NDArray[np.int64]:
    """Column order of the Householder QR of ``A`` with column pivoting (Businger-Golub).

    At each step the remaining column of largest norm (the first one on ties) is moved to
    the front, as LAPACK's ``dgeqp3`` does; norms are recomputed exactly, not downdated.

    Args:
        A: Matrix (m, n).

    Returns:
        The permutation (n,): ``A[:, piv] = Q R`` with ``|R_kk|`` non-increasing.
    """
    R = np.array(A, dtype=float, copy=True)
    m, n = R.shape
    piv = np.arange(n)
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

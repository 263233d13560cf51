"""Identifiability: rank, base parameters, identification matrix and observability indices.

Everything is computed from the small normal matrix ``H = J^T W J`` (N x N), never from
the tall stacked Jacobian: the singular values of ``J`` are the square roots of the
eigenvalues of ``H``. The rank is taken on the **column-scaled** Jacobian
(``J D`` with ``D = diag(1 / ||J_j||)``), so that metres and radians compare.

Functions accept either a Jacobian, shape (rows, N) or (M, rows, N), or a normal matrix
``H`` (N, N) (pass ``normal=True`` when a square Jacobian could be mistaken for it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.geometry import pinvh, qr_pivots

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

DEFAULT_RANK_TOL = 1e-7
DEFAULT_DISPLAY_TOL = 0.05
"""Smallest column-scaled coefficient of a dependent parameter shown in a base parameter.

Below it a coefficient is a cross-term of the fitted geometry (at the nominal geometry it is
0: e.g. ``d1 + 0.00136 theta4`` on Kalibrot's Stanford file, from a 0.007 rad noise-level
tilt), not a combination to read; :attr:`BaseParameters.K` keeps it.
"""


@dataclass(frozen=True)
class ObservabilityIndices:
    """Observability indices of a Jacobian ``J`` (singular values ``s_1 >= ... >= s_L``).

    Attributes:
        log_o1: ``log(sqrt(det(J^T J))) = sum log s_i`` (the paper's o1, as a log since the
            determinant overflows or underflows); ``-inf`` when rank deficient.
        o2: Condition number ``s_max / s_min`` (inf when rank deficient).
        o3: Minimum singular value ``s_min``.
        o4: Noise amplification index ``s_min^2 / s_max``.
        n_params: Number of columns L.
    """

    log_o1: float
    o2: float
    o3: float
    o4: float
    n_params: int

    def to_dict(self) -> dict[str, float | int | None]:
        """JSON-ready dictionary (non-finite values become None)."""

        def f(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None

        return {
            "log_o1": f(self.log_o1),
            "o2": f(self.o2),
            "o3": f(self.o3),
            "o4": f(self.o4),
            "n_params": self.n_params,
        }


@dataclass(frozen=True, eq=False)
class BaseParameters:
    """Base parameters of a (possibly rank-deficient) identification problem.

    Attributes:
        names: Parameter names, length N.
        rank: Rank of the column-scaled Jacobian.
        independent: Mask (N,) of the parameters chosen as the identifiable subset (r of them).
        identifiable: Mask (N,) of the parameters identifiable *separately* (not involved in
            any unidentifiable combination).
        K: Identification matrix (N, N) (the paper's equation 18): ``dx_B = K dx``; rows of
            the dependent parameters are zero. Raw: every coefficient, however small.
        expressions: One string per base parameter, e.g. ``"d4 + 1 d3"``, with the terms
            of :attr:`K_display` (the small cross-terms are left out).
        null_space: Unidentifiable directions (N, N - r), in parameter units, unit columns.
        K_display: ``K`` with the coefficients of dependent parameters set to 0 where their
            column-scaled size ``|K_ij| ||J_i|| / ||J_j||`` is below the ``display_tol`` of
            :func:`base_parameters`: what the expressions say and the K map to draw
            (:func:`kalibrot_pin.plots.plot_identification_matrix`).
    """

    names: tuple[str, ...]
    rank: int
    independent: BoolArray
    identifiable: BoolArray
    K: FloatArray
    expressions: tuple[str, ...]
    null_space: FloatArray
    K_display: FloatArray

    @property
    def dependent_names(self) -> tuple[str, ...]:
        """Names of the parameters outside the identifiable subset."""
        return tuple(n for n, i in zip(self.names, self.independent, strict=True) if not i)

    @property
    def independent_names(self) -> tuple[str, ...]:
        """Names of the parameters in the identifiable subset."""
        return tuple(n for n, i in zip(self.names, self.independent, strict=True) if i)


def _as_normal(matrix: ArrayLike, normal: bool | None) -> FloatArray:
    A = np.asarray(matrix, dtype=float)
    if A.ndim == 3:
        A = A.reshape(-1, A.shape[-1])
    if A.ndim != 2:
        raise ProblemError(
            f"expected a Jacobian (rows, N) or (M, rows, N) or H (N, N), got {A.shape}"
        )
    if not np.all(np.isfinite(A)):
        raise ProblemError("the Jacobian / normal matrix has non-finite entries")
    if normal is None:
        normal = A.shape[0] == A.shape[1] and bool(np.allclose(A, A.T, rtol=1e-10, atol=0.0))
    return 0.5 * (A + A.T) if normal else A.T @ A


def singular_values(H: FloatArray) -> FloatArray:
    """Singular values of ``J`` (descending) from the eigenvalues of ``H = J^T J``, shape (N, N)."""
    if H.shape[0] == 0:
        return np.zeros(0)
    lam = np.linalg.eigvalsh(H)
    return np.sqrt(np.clip(lam, 0.0, None))[::-1]


def observability_indices(matrix: ArrayLike, *, normal: bool | None = None) -> ObservabilityIndices:
    """Observability indices O1 (log), O2, O3, O4 of a calibration Jacobian.

    With ``s_i`` the singular values of ``J`` (square roots of the eigenvalues of
    ``H = J^T J``; no tall SVD is computed):

    * ``log O1 = sum_i log s_i = log sqrt(det(J^T J))`` (D-optimality);
    * ``O2 = s_max / s_min`` (condition number);
    * ``O3 = s_min`` (minimum singular value);
    * ``O4 = s_min^2 / s_max`` (noise amplification index).

    Args:
        matrix: Jacobian (rows, N) or (M, rows, N), or normal matrix H (N, N).
        normal: Whether ``matrix`` is H (auto-detected for symmetric square input).

    Returns:
        An :class:`ObservabilityIndices`.

    References:
        * J.-H. Borm and C.-H. Menq, "Determination of optimal measurement configurations
          for robot calibration based on observability measure", IJRR 10(1), 1991 (O1).
        * M. R. Driels and U. S. Pathre, "Significance of observation strategy on the
          design of robot calibration experiments", J. Robotic Systems 7(2), 1990 (O2).
        * A. Nahvi, J. M. Hollerbach and V. Hayward, "Calibration of a parallel robot
          using multiple kinematic closed loops", ICRA 1994 (O3).
        * A. Nahvi and J. M. Hollerbach, "The noise amplification index for optimal pose
          selection in robot calibration", ICRA 1996 (O4).
        * Y. Sun and J. M. Hollerbach, "Observability index selection for robot
          calibration", ICRA 2008 (review of O1-O5).

    Example:
        >>> import numpy as np
        >>> obs = observability_indices(np.diag([2.0, 1.0]), normal=False)  # J itself
        >>> round(obs.o2, 6), round(obs.o3, 6), round(obs.o4, 6)
        (2.0, 1.0, 0.5)
    """
    H = _as_normal(matrix, normal)
    s = singular_values(H)
    if s.size == 0:
        return ObservabilityIndices(0.0, 1.0, 0.0, 0.0, 0)
    smax, smin = float(s[0]), float(s[-1])
    with np.errstate(divide="ignore"):
        log_o1 = float(np.sum(np.log(s))) if smin > 0 else -np.inf
    o2 = smax / smin if smin > 0 else np.inf
    o4 = smin * smin / smax if smax > 0 else 0.0
    return ObservabilityIndices(log_o1, o2, smin, o4, int(s.size))


def base_parameters(
    matrix: ArrayLike,
    names: Sequence[str] | None = None,
    *,
    normal: bool | None = None,
    rank_tol: float = DEFAULT_RANK_TOL,
    preference: ArrayLike | None = None,
    rank: int | None = None,
    display_tol: float = DEFAULT_DISPLAY_TOL,
) -> BaseParameters:
    """Rank, identifiable subset, base parameters and identification matrix K.

    The Jacobian is column-scaled, its singular values and right singular vectors are
    taken from ``H``'s eigen-decomposition and the rank ``r`` counts the singular values
    above ``rank_tol * s_max``. The ``N - r`` null vectors ``V_2`` define the
    unidentifiable directions. The dependent parameters are chosen by pivoted QR of
    ``V_2^T`` (Householder QR with column pivoting) so that the block ``V_22``
    is as well conditioned as possible; the others form the identifiable subset and the
    base parameters are (the paper's equation 18, after [Gautier 1990])::

        dx_B = dx_1 - V_21 V_22^{-1} dx_2 = K dx.

    Args:
        matrix: Jacobian (rows, N) or (M, rows, N), or normal matrix H (N, N).
        names: Parameter names (default ``p1..pN``).
        normal: Whether ``matrix`` is H (auto-detected for symmetric square input).
        rank_tol: Relative singular value threshold on the column-scaled Jacobian.
        preference: Optional positive weights (N,): parameters with a larger weight are
            kept in the identifiable subset in preference (e.g. the range a parameter may
            take times its column norm).
        rank: Impose the rank ``r`` instead of counting singular values above the
            threshold (the ``N - r`` smallest ones span the null space), e.g. to describe
            the subset a solver kept; clipped to the number of non-zero columns.
        display_tol: Smallest coefficient of a dependent parameter shown in the
            expressions and in ``K_display``, measured column-scaled, ``|K_ij| ||J_i|| /
            ||J_j||`` (the change of base parameter i, in units of its own effect, when
            parameter j changes by its own unit effect; the base parameter's own
            coefficient is 1). At a fitted estimate, a nominal geometry's exact
            combinations (``theta3 + 1 theta4``) come with cross-terms of the size of the
            geometry's deviations from the nominal one (``d1 + 0.00136 theta4``): 0.005-0.015
            on Kalibrot's noisy Stanford file, where the combinations are 1. ``K`` keeps every
            coefficient; 0 shows them all.

    Returns:
        A :class:`BaseParameters`.

    References:
        * M. Gautier and W. Khalil, "Direct calculation of minimum set of inertial
          parameters of serial robots", IEEE T-RA 6(3), 1990 (base parameters via QR).
        * W. Khalil and E. Dombre, "Modeling, Identification and Control of Robots", 2002.
        * D. Cursi, W. Bai, P. Kormushev, "Kalibrot: a simple-to-use Matlab package for
          robot kinematic calibration", IROS 2021 (equation 18).

    Example:
        >>> import numpy as np
        >>> J = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # columns 1 and 2 coincide
        >>> bp = base_parameters(J, ["a", "b", "c"])
        >>> bp.rank, bp.dependent_names, bp.expressions
        (2, ('b',), ('a + 1 b', 'c'))
    """
    H = _as_normal(matrix, normal)
    N = H.shape[0]
    names, pref = _checked_options(N, names, preference, rank, display_tol)
    if N == 0:
        empty = np.zeros((0, 0))
        return BaseParameters(
            (), 0, np.zeros(0, bool), np.zeros(0, bool), empty, (), empty, empty.copy()
        )
    d = np.sqrt(np.clip(np.diag(H), 0.0, None))
    dmax = float(d.max())
    active = d > 1e-12 * dmax if dmax > 0 else np.zeros(N, dtype=bool)
    V2, r = _null_space(H, d, active, rank_tol, rank)
    n_dep = N - r
    independent = np.ones(N, dtype=bool)
    K = np.eye(N)
    if n_dep:
        dep = _dependent_set(V2, d, active, pref, n_dep)
        independent[dep] = False
        K = _identification(V2, independent, dep)
    identifiable = (
        np.all(np.abs(V2 * np.where(d > 0, d, 1.0)[:, None]) < 1e-6, axis=1)
        if n_dep
        else (np.ones(N, dtype=bool))
    )
    identifiable &= active
    expressions, K_display = _expressions(K, d, names, independent, display_tol)
    return BaseParameters(
        names=names,
        rank=r,
        independent=independent,
        identifiable=identifiable,
        K=K,
        expressions=expressions,
        null_space=V2,
        K_display=K_display,
    )


def _checked_options(
    N: int,
    names: Sequence[str] | None,
    preference: ArrayLike | None,
    rank: int | None,
    display_tol: float,
) -> tuple[tuple[str, ...], FloatArray]:
    """The names (default ``p1..pN``) and the preference (default ones) of N parameters.

    Raises:
        ProblemError: Names, preference, rank or display tolerance out of their range.
    """
    if names is None:
        names = [f"p{j + 1}" for j in range(N)]
    names = tuple(str(s) for s in names)
    if len(names) != N:
        raise ProblemError(f"{len(names)} names given for {N} parameters")
    pref = np.ones(N) if preference is None else np.asarray(preference, dtype=float).reshape(-1)
    if pref.shape != (N,) or np.any(~(pref > 0)):
        raise ProblemError(f"`preference` must be {N} positive numbers")
    _check_rank(N, rank)
    if not (isinstance(display_tol, (int, float)) and 0.0 <= display_tol < 1.0):
        raise ProblemError(f"`display_tol` must be a number in [0, 1), got {display_tol!r}")
    return names, pref


def _check_rank(N: int, rank: int | None) -> None:
    if rank is not None and not (
        isinstance(rank, (int, np.integer)) and not isinstance(rank, bool) and 0 <= rank <= N
    ):
        raise ProblemError(f"`rank` must be an integer in [0, {N}], got {rank!r}")


def _null_space(
    H: FloatArray, d: FloatArray, active: BoolArray, rank_tol: float, rank: int | None
) -> tuple[FloatArray, int]:
    """Unidentifiable directions (N, N - r) in parameter units, unit columns, and the rank r.

    First the parameters without effect (``active`` False: column norm ``d`` zero), then the
    null vectors of the column-scaled ``H`` of the others.
    """
    N = H.shape[0]
    idx = np.flatnonzero(active)
    null_cols = []
    for j in np.flatnonzero(~active):
        e = np.zeros(N)
        e[j] = 1.0
        null_cols.append(e)
    r = 0
    if idx.size:
        Hs = H[np.ix_(idx, idx)] / np.outer(d[idx], d[idx])
        lam, V = np.linalg.eigh(Hs)
        s = np.sqrt(np.clip(lam, 0.0, None))
        if rank is None:
            small = s <= rank_tol * s.max()
        else:  # eigh sorts ascending: the idx.size - rank smallest ones are dropped
            small = np.arange(idx.size) < idx.size - min(int(rank), idx.size)
        r = int(np.count_nonzero(~small))
        for col in V[:, small].T:
            v = np.zeros(N)
            v[idx] = col / d[idx]  # back to parameter units
            null_cols.append(v / np.linalg.norm(v))
    V2 = np.array(null_cols).T if null_cols else np.zeros((N, 0))
    return V2, r


def _dependent_set(
    V2: FloatArray, d: FloatArray, active: BoolArray, pref: FloatArray, n_dep: int
) -> NDArray[np.intp]:
    """The ``n_dep`` dependent parameters (sorted): pivoted QR of ``V2^T`` in scaled units.

    Less preferred columns first; ties keep earlier parameters independent.
    """
    N = V2.shape[0]
    V2s = V2 * d[:, None]
    V2s[~active] = V2[~active]
    colnorm = np.linalg.norm(V2s, axis=0)
    V2s = V2s / np.where(colnorm > 0, colnorm, 1.0)
    # ties: keep earlier parameters independent (dependent ones are the later columns)
    tie = 1.0 + 1e-3 * (N - np.arange(N)) / N
    # a parameter of no preference (a zero column: its preference, range x column norm, is
    # 0) is the least preferred, not a division by zero
    positive = pref[pref > 0]
    floor = 1e-6 * float(positive.min()) if positive.size else 1.0
    piv = qr_pivots(V2s.T / (np.where(pref > 0, pref, floor) * tie)[None, :])
    return np.sort(piv[:n_dep])


def _identification(V2: FloatArray, independent: BoolArray, dep: NDArray[np.intp]) -> FloatArray:
    """K (N, N): ``dx_B = dx_1 - V_21 V_22^{-1} dx_2`` on the rows of the independent ones."""
    N, n_dep = V2.shape[0], dep.size
    ind = np.flatnonzero(independent)
    V21 = V2[ind]
    V22 = V2[dep]
    coef = -V21 @ np.linalg.solve(V22, np.eye(n_dep)) if ind.size else np.zeros((0, n_dep))
    K = np.zeros((N, N))
    K[ind, ind] = 1.0
    K[np.ix_(ind, dep)] = coef
    return K


def _expressions(
    K: FloatArray,
    d: FloatArray,
    names: tuple[str, ...],
    independent: BoolArray,
    display_tol: float,
) -> tuple[tuple[str, ...], FloatArray]:
    """One expression per base parameter, and K with the terms they leave out set to 0.

    A term is shown when it matters in the column-scaled (effect) units: a cross-term of the
    fitted geometry is not a combination the data define; K itself keeps every one.
    """
    K_display = K.copy()
    expressions = []
    for j in np.flatnonzero(independent):
        terms = [names[j]]
        for c in np.flatnonzero(~independent):
            a = K[j, c]
            effect = abs(a) * d[j] / d[c] if d[j] > 0 and d[c] > 0 else abs(a)
            if abs(a) > 1e-9 * max(1.0, np.abs(K[j]).max()) and effect >= display_tol:
                terms.append(f"{'-' if a < 0 else '+'} {abs(a):.6g} {names[c]}")
            else:
                K_display[j, c] = 0.0
        expressions.append(" ".join(terms))
    return tuple(expressions), K_display


def identification_matrix(
    matrix: ArrayLike,
    names: Sequence[str] | None = None,
    *,
    normal: bool | None = None,
    rank_tol: float = DEFAULT_RANK_TOL,
) -> FloatArray:
    """The identification matrix K (N, N) of the paper's equation 18 (``dx_B = K dx``).

    See :func:`base_parameters` for the method and references. Rows of parameters that are
    identifiable on their own are unit rows; rows of dependent parameters are zero; a row
    with several non-zeros is a base parameter made of a linear combination.

    Args:
        matrix: Jacobian (rows, N) or (M, rows, N), or normal matrix H (N, N).
        names: Parameter names (only checked for length).
        normal: Whether ``matrix`` is H.
        rank_tol: Relative singular value threshold on the column-scaled Jacobian.

    Returns:
        K, shape (N, N).
    """
    return base_parameters(matrix, names, normal=normal, rank_tol=rank_tol).K


def parameter_std(H: FloatArray, sigma2: float) -> tuple[FloatArray, FloatArray]:
    """Standard deviations (N,) and covariance (N, N) ``sigma^2 H^{-1}`` of a full-rank H."""
    d = np.sqrt(np.clip(np.diag(H), 0.0, None))
    d = np.where(d > 0, d, 1.0)
    Hs = H / np.outer(d, d)
    try:
        inv = pinvh(Hs) / np.outer(d, d)
    except (np.linalg.LinAlgError, ValueError):  # pragma: no cover - defensive
        n = H.shape[0]
        return np.full(n, np.nan), np.full((n, n), np.nan)
    cov = sigma2 * inv
    return np.sqrt(np.clip(np.diag(cov), 0.0, None)), cov


__all__ = [
    "BaseParameters",
    "ObservabilityIndices",
    "base_parameters",
    "identification_matrix",
    "observability_indices",
    "parameter_std",
    "singular_values",
]

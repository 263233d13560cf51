"""The selection of a campaign plan: greedy exchange on the information matrix, and the tour.

Each candidate ``i`` brings ``r`` rows ``J_i`` (r, p) of the (weighted, column-scaled)
Jacobian of the identifiable parameters; a design ``S`` has the information matrix
``M_S = M_0 + sum_{i in S} J_i^T J_i`` (``M_0``: a small ridge plus what every design
holds, e.g. known distances). Two criteria:

* **D-optimal** ``log det M_S`` (twice the log of the observability index O1). The greedy
  keeps the inverse ``A = M_S^{-1}`` and, for every candidate, ``G_i = J_i A J_i^T``
  (r, r): adding candidate ``k`` multiplies ``det M`` by ``det(I + G_k)`` and updates ``A``
  and every ``G_i`` by a rank-r correction (one (M r, p) x (p, r) product, never a
  p x p solve per candidate). The exchange replaces a chosen ``s`` by a candidate ``i``
  when ``det`` of the 2r x 2r matrix ``[[I + G_i, U_i], [-U_i^T, I - G_s]]``
  (``U_i = J_i A J_s^T``), the ratio of the determinants after and before, exceeds 1.
* **E-optimal** ``lambda_min(M_S)`` (O3 squared). Until the design has full rank the
  greedy is D-optimal; then each step scores every candidate by the Rayleigh-Ritz value of
  ``M + J_i^T J_i`` on the eigenvectors of the smallest eigenvalues of ``M`` and takes the
  best of the exact values of the few top-scored ones; the exchange likewise.

Both are deterministic (ties go to the lower candidate index) and never decrease their
criterion. :func:`visiting_order` orders the chosen configurations for the robot's path.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import PlanningError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

CRITERIA: tuple[str, ...] = ("D", "E")
RIDGE = 1e-6
"""Ridge added to the column-scaled information matrix (whose diagonal averages 1 per
candidate) so that the first greedy steps have an inverse."""
REFRESH_EVERY = 16
"""Greedy steps between recomputations of every ``G_i`` from the inverse (rounding)."""
REFRESH_JUMP = math.log(100.0)
"""A step that changes ``det M`` by more than this factor (in log) is followed by an exact
recomputation of ``A`` and every ``G_i`` (the low-rank update would lose about as many
digits): the first steps from the ridge, removals of an essential configuration."""
EXCHANGE_PASSES = 2
"""Largest number of passes of the exchange over the chosen configurations."""
EXCHANGE_GAIN = 1e-9
"""Smallest relative gain of the criterion for an exchange to be made."""
E_SUBSPACE = 6
"""E-optimal scoring: eigenvectors of the smallest eigenvalues used by Rayleigh-Ritz."""
E_EXACT = 12
"""E-optimal scoring: top-scored candidates whose exact smallest eigenvalue is computed."""


@dataclass(frozen=True, eq=False)
class Design:
    """A chosen design.

    Attributes:
        selected: Candidate indices (N,), in the order of the greedy (exchanged ones in
            place of those they replaced).
        value: The criterion of the design (``log det M`` or ``lambda_min(M)``, with ``M_0``).
        history: The criterion after each greedy addition, then after each exchange.
        monitor: ``monitor(A)`` after each greedy addition, if a monitor was given.
        exchanges: Number of exchanges made.
    """

    selected: IntArray
    value: float
    history: FloatArray
    monitor: FloatArray
    exchanges: int


def log_det(M: FloatArray) -> float:
    """``log det M`` of a symmetric positive definite matrix (-inf when not)."""
    sign, val = np.linalg.slogdet(M)
    return float(val) if sign > 0 else -np.inf


def lambda_min(M: FloatArray) -> float:
    """Smallest eigenvalue of a symmetric matrix."""
    return float(np.linalg.eigvalsh(0.5 * (M + M.T))[0])


def batch_log_det(X: FloatArray) -> FloatArray:
    """``log det`` (M,) of symmetric matrices X (M, r, r); -inf where not positive definite.

    Closed forms for r <= 3 (the products of one candidate), LAPACK otherwise.
    """
    r = X.shape[1]
    if r == 1:
        d = X[:, 0, 0]
        ok = d > 0
    elif r == 2:
        a, b, c = X[:, 0, 0], X[:, 0, 1], X[:, 1, 1]
        d = a * c - b * b
        ok = (a > 0) & (d > 0)
    elif r == 3:
        a, b, c = X[:, 0, 0], X[:, 0, 1], X[:, 0, 2]
        e, f, i = X[:, 1, 1], X[:, 1, 2], X[:, 2, 2]
        minor = a * e - b * b
        d = a * (e * i - f * f) - b * (b * i - f * c) + c * (b * f - e * c)
        ok = (a > 0) & (minor > 0) & (d > 0)
    else:
        lam = np.linalg.eigvalsh(X)
        ok = lam[:, 0] > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(ok, np.log(np.where(ok[:, None], lam, 1.0)).sum(axis=1), -np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ok, np.log(np.where(ok, d, 1.0)), -np.inf)


def _outer(U: FloatArray, S: FloatArray) -> FloatArray:
    """``U_i S U_i^T`` (M, r, r) for U (M, r, r) and S (r, r)."""
    M, r, _ = U.shape
    V = (U.reshape(M * r, r) @ S).reshape(M, r, r)
    return V @ np.swapaxes(U, 1, 2)


class _Greedy:
    """The state of a D-optimal greedy: ``M``, ``A = M^-1``, ``G_i = J_i A J_i^T``."""

    def __init__(self, J: FloatArray, M0: FloatArray) -> None:
        self.J = J
        self.M, self.r, self.p = J.shape
        self.Jf = J.reshape(self.M * self.r, self.p)
        self.JfT = np.ascontiguousarray(self.Jf.T)  # (p, M r): one pass per product
        self.info = M0.copy()
        self.A: FloatArray = np.asarray(np.linalg.inv(M0), dtype=np.float64)
        self.logdet = log_det(M0)
        self.eye = np.eye(self.r)
        self.refresh()

    def refresh(self) -> None:
        self.A = np.asarray(0.5 * (self.A + self.A.T), dtype=np.float64)
        JA = (self.Jf @ self.A).reshape(self.M, self.r, self.p)
        self.G = np.einsum("mrp,msp->mrs", JA, self.J)

    def gains(self) -> FloatArray:
        return batch_log_det(self.eye[None] + self.G)

    def _cross(self, k: int) -> tuple[FloatArray, FloatArray]:
        AJk = self.A @ self.J[k].T  # (p, r)
        X = (AJk.T @ self.JfT).reshape(self.r, self.M, self.r)  # [c, i, a] = (J_i A J_k^T)[a, c]
        return AJk, np.ascontiguousarray(X.transpose(1, 2, 0))

    def update(self, k: int, sign: float) -> float:
        """Add (``sign = 1``) or remove (``-1``) candidate ``k``; returns the change of log det."""
        AJk, U = self._cross(k)
        S = self.eye + sign * self.G[k]
        S = 0.5 * (S + S.T)
        Sinv = np.linalg.inv(S)
        self.G -= sign * _outer(U, Sinv)
        self.A -= sign * AJk @ Sinv @ AJk.T
        self.info += sign * self.J[k].T @ self.J[k]
        delta = log_det(S)
        self.logdet += delta
        if abs(delta) > REFRESH_JUMP:  # a large change cancels digits: recompute exactly
            self.A = np.linalg.inv(self.info)
            self.refresh()
            self.logdet = log_det(self.info)
        return delta

    def swap_gains(self, s: int) -> FloatArray:
        """``log det`` change (M,) of replacing the chosen ``s`` by each candidate.

        ``det [[I + G_i, U_i], [-U_i^T, I - G_s]] = det(I - G_s) det(I + G_i + U_i (I -
        G_s)^-1 U_i^T)`` (Schur complement), ``U_i = J_i A J_s^T``.
        """
        _, U = self._cross(s)
        R = self.eye - self.G[s]
        R = 0.5 * (R + R.T)
        base = log_det(R)
        if not np.isfinite(base):
            return np.full(self.M, -np.inf)
        X = self.eye[None] + self.G + _outer(U, np.linalg.inv(R))
        return base + batch_log_det(X)


def greedy_design(
    J: FloatArray,
    count: int,
    *,
    criterion: str = "D",
    prior: FloatArray | None = None,
    ridge: float = RIDGE,
    exchange: bool = True,
    monitor: Callable[[FloatArray], float] | None = None,
) -> Design:
    """Choose ``count`` of the candidates' rows ``J`` (M, r, p) by greedy exchange.

    Args:
        J: Per candidate, its weighted, column-scaled Jacobian rows (M, r, p).
        count: Number of configurations N (<= M).
        criterion: ``"D"`` (log det) or ``"E"`` (smallest eigenvalue).
        prior: Information every design holds (p, p) (known distances), or None.
        ridge: Added to the diagonal of the information matrix.
        exchange: Improve the greedy design by exchanges.
        monitor: Called with the inverse information matrix (p, p) after each greedy
            addition (e.g. the predicted accuracy of the design so far).

    Returns:
        The :class:`Design`.
    """
    if criterion not in CRITERIA:
        raise PlanningError(f"unknown criterion {criterion!r}; expected one of {CRITERIA}")
    M, _, p = J.shape
    if not 1 <= count <= M:
        raise PlanningError(f"cannot choose {count} of {M} candidates")
    M0 = ridge * np.eye(p) + (np.zeros((p, p)) if prior is None else np.asarray(prior, float))
    g = _Greedy(J, M0)
    selected, chosen, history, watched = _additions(g, count, criterion, ridge, monitor)
    n_ex = 0
    if exchange and count < M:
        n_ex = (_exchange_d if criterion == "D" else _exchange_e)(g, selected, chosen, history)
    value = log_det(g.info) if criterion == "D" else lambda_min(g.info)
    return Design(
        np.array(selected, dtype=np.int64),
        value,
        np.array(history),
        np.array(watched),
        n_ex,
    )


def _additions(
    g: _Greedy,
    count: int,
    criterion: str,
    ridge: float,
    monitor: Callable[[FloatArray], float] | None,
) -> tuple[list[int], NDArray[np.bool_], list[float], list[float]]:
    """The greedy: ``count`` additions, each the best for the criterion.

    Returns:
        The candidates in the order added, the mask of the chosen ones, the criterion and
        the monitor after each addition.
    """
    p = g.p
    chosen = np.zeros(g.M, dtype=bool)
    selected: list[int] = []
    history: list[float] = []
    watched: list[float] = []
    full_rank = False
    for step in range(count):
        if criterion == "E" and not full_rank:
            full_rank = _full_rank(g.info - ridge * np.eye(p))
        k = _best_e(g, g.info, chosen) if criterion == "E" and full_rank else _best_d(g, chosen)
        g.update(k, 1.0)
        chosen[k] = True
        selected.append(k)
        history.append(g.logdet if criterion == "D" else lambda_min(g.info))
        if monitor is not None:
            watched.append(float(monitor(g.A)))
        if (step + 1) % REFRESH_EVERY == 0:
            g.A = np.linalg.inv(g.info)
            g.refresh()
    return selected, chosen, history, watched


def _full_rank(info: FloatArray) -> bool:
    """Whether the information matrix (without the ridge) has full rank (E-optimal start)."""
    lam = np.linalg.eigvalsh(info)
    return bool(lam[0] > 1e-9 * max(lam[-1], 1e-300))


def _best_d(g: _Greedy, chosen: NDArray[np.bool_]) -> int:
    """The candidate not chosen yet whose addition increases ``log det`` the most."""
    gain = g.gains()
    gain[chosen] = -np.inf
    return int(np.argmax(gain))


def _exchange_d(
    g: _Greedy, selected: list[int], chosen: NDArray[np.bool_], history: list[float]
) -> int:
    n_ex = 0
    for _ in range(EXCHANGE_PASSES):
        changed = False
        for pos in range(len(selected)):
            s = selected[pos]
            gain = g.swap_gains(s)
            gain[chosen] = -np.inf
            i = int(np.argmax(gain))
            if not gain[i] > EXCHANGE_GAIN * max(1.0, abs(g.logdet)):
                continue
            g.update(s, -1.0)
            g.update(i, 1.0)
            chosen[s], chosen[i] = False, True
            selected[pos] = i
            history.append(g.logdet)
            n_ex += 1
            changed = True
        g.A = np.linalg.inv(g.info)
        g.refresh()
        if not changed:
            break
    return n_ex


def _best_e(g: _Greedy, info: FloatArray, chosen: NDArray[np.bool_]) -> int:
    """The candidate whose addition to ``info`` gives the largest smallest eigenvalue."""
    lam, V = np.linalg.eigh(0.5 * (info + info.T))
    q = min(E_SUBSPACE, lam.size)
    Vq = V[:, :q]
    JV = g.J @ Vq  # (M, r, q)
    R = np.diag(lam[:q])[None] + np.swapaxes(JV, 1, 2) @ JV
    score = np.linalg.eigvalsh(R)[:, 0]
    score[chosen] = -np.inf
    top = np.argsort(-score, kind="stable")[:E_EXACT]
    top = top[np.isfinite(score[top])]
    exact = [lambda_min(info + g.J[i].T @ g.J[i]) for i in top]
    return int(top[int(np.argmax(exact))])


def _exchange_e(
    g: _Greedy, selected: list[int], chosen: NDArray[np.bool_], history: list[float]
) -> int:
    n_ex = 0
    for _ in range(EXCHANGE_PASSES):
        changed = False
        for pos in range(len(selected)):
            s = selected[pos]
            current = lambda_min(g.info)
            without = g.info - g.J[s].T @ g.J[s]
            chosen[s] = False
            i = _best_e(g, without, chosen)
            value = lambda_min(without + g.J[i].T @ g.J[i])
            if i != s and value > current + EXCHANGE_GAIN * max(abs(current), 1e-300):
                g.info = without + g.J[i].T @ g.J[i]
                chosen[i] = True
                selected[pos] = i
                history.append(value)
                n_ex += 1
                changed = True
            else:
                chosen[s] = True
        if not changed:
            break
    g.A = np.linalg.inv(g.info)
    return n_ex


# --------------------------------------------------------------------------- the tour
def path_length(q: FloatArray, start: FloatArray) -> float:
    """Total joint travel [rad or m] from ``start`` (n,) through ``q`` (N, n) in order.

    The sum over the moves of the sum over the joints of ``|dq|``.
    """
    pts = np.vstack([start[None, :], q])
    return float(np.abs(np.diff(pts, axis=0)).sum())


def visiting_order(q: FloatArray, start: FloatArray, *, two_opt: bool = True) -> IntArray:
    """An order (N,) to visit the configurations ``q`` (N, n) from ``start`` (n,).

    A greedy nearest-neighbour tour in joint space (distance: the sum of ``|dq|`` over the
    joints), improved by 2-opt moves (reversing a stretch of the path) while they shorten
    it; the given order, improved the same way, is kept when it ends shorter (2-opt stops at
    a local optimum), so the tour is never longer than either. Up to
    :data:`EXACT_TOUR` configurations every order is tried. The path starts at ``start``
    and ends at the last configuration.
    """
    N = q.shape[0]
    if N == 0:
        return np.zeros(0, dtype=np.int64)
    pts = np.vstack([start[None, :], q])
    D = np.abs(pts[:, None, :] - pts[None, :, :]).sum(axis=2)  # (N + 1, N + 1)
    order = [0]
    free = np.ones(N + 1, dtype=bool)
    free[0] = False
    for _ in range(N):
        d = np.where(free, D[order[-1]], np.inf)
        k = int(np.argmin(d))
        order.append(k)
        free[k] = False
    path = np.array(order)
    if not two_opt:
        return path[1:] - 1
    if N <= EXACT_TOUR:
        return _shortest(D)
    path = _two_opt(path, D)
    given = _two_opt(np.arange(N + 1), D)
    if _length(given, D) < _length(path, D):
        path = given
    return path[1:] - 1


EXACT_TOUR = 7
"""Up to this many configurations :func:`visiting_order` tries every order (5,040 at 7)."""


def _length(path: IntArray, D: FloatArray) -> float:
    return float(D[path[:-1], path[1:]].sum())


def _shortest(D: FloatArray) -> IntArray:
    """The shortest open path from node 0 over all the others (all orders, vectorised)."""
    import itertools

    N = D.shape[0] - 1
    perms = np.array(list(itertools.permutations(range(1, N + 1))), dtype=np.int64)
    paths = np.hstack([np.zeros((perms.shape[0], 1), dtype=np.int64), perms])
    lengths = D[paths[:, :-1], paths[:, 1:]].sum(axis=1)
    return perms[int(np.argmin(lengths))] - 1


def _two_opt(path: IntArray, D: FloatArray) -> IntArray:
    """2-opt on an open path with a fixed first node (vectorised over the second cut)."""
    n = path.size
    improved = True
    sweeps = 0
    while improved and sweeps < 50:
        improved = False
        sweeps += 1
        for i in range(1, n - 1):
            # reverse path[i:j+1]: edges (i-1, i) and (j, j+1) become (i-1, j) and (i, j+1)
            a = path[i - 1]
            b = path[i]
            js = np.arange(i + 1, n)
            c = path[js]
            nxt = np.where(js + 1 < n, path[np.minimum(js + 1, n - 1)], -1)
            old = D[a, b] + np.where(nxt >= 0, D[c, np.maximum(nxt, 0)], 0.0)
            new = D[a, c] + np.where(nxt >= 0, D[b, np.maximum(nxt, 0)], 0.0)
            delta = new - old
            j = int(np.argmin(delta))
            if delta[j] < -1e-12:
                jj = int(js[j])
                path[i : jj + 1] = path[i : jj + 1][::-1].copy()
                improved = True
    return path


__all__ = [
    "CRITERIA",
    "Design",
    "greedy_design",
    "batch_log_det",
    "lambda_min",
    "log_det",
    "path_length",
    "visiting_order",
]

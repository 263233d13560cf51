"""Residuals, Jacobians and normal equations of a problem, model by model and chunk by chunk.

Each measurement model evaluates its residuals and the Jacobian of its predictions on a
chunk of its samples, per parameter block it touches (views of its kinematic pass where it
can); the normal equations ``H = J^T W J``, ``g = J^T W r`` are accumulated block by block
(``J_b^T W J_c`` and ``J_b^T W r``, one BLAS product per pair of blocks and chunk, on those
views: no Jacobian row is copied when a model's rows share one weight), and placed into the
requested columns once at the end. The tall stacked Jacobian is never formed. The
problem's methods call these.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator, Mapping
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.problem import compliance
from kalibrot_pin.problem._protocols import ProblemLike
from kalibrot_pin.problem.measurements import Evaluation, MeasurementModel
from kalibrot_pin.problem.options import FD_STEP
from kalibrot_pin.problem.state import CalibrationState, NormalEquations, Observations

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
K = TypeVar("K")
RESIDUAL_MEMO = 2
"""Residual sets kept per state (the training and the held-out measurements)."""


def chunks(
    problem: ProblemLike, obs: Observations
) -> Iterator[tuple[int, MeasurementModel, IntArray | None, slice]]:
    """``(model index, model, sample rows or None, slice into the concatenated samples)``.

    The samples of every model, in model order, cut into chunks of ``problem.chunk_size``;
    a constraint model (no data rows) is one chunk of all its constraints.
    """
    offset = 0
    for i, model in enumerate(problem.measurements):
        rows = obs.samples[i] if i < len(obs.samples) else None
        if rows is None:
            n = model.n_constraints
            yield i, model, None, slice(offset, offset + n)
            offset += n
            continue
        for start in range(0, rows.size, problem.chunk_size):
            idx = rows[start : start + problem.chunk_size]
            yield i, model, idx, slice(offset + start, offset + start + idx.size)
        offset += rows.size


def n_samples(problem: ProblemLike, obs: Observations) -> int:
    """Total number of samples (all models)."""
    return sum(
        (m.n_constraints if s is None else s.size)
        for m, s in zip(problem.measurements, obs.samples, strict=True)
    )


def sample_dofs(problem: ProblemLike, obs: Observations) -> NDArray[np.int64]:
    """Rows with a non-zero weight per sample, all models' samples in order (see :func:`chunks`)."""
    parts = []
    for m, rows in zip(problem.measurements, obs.samples, strict=True):
        n = m.n_constraints if rows is None else rows.size
        parts.append(np.full(n, int(np.count_nonzero(problem.row_weights_of(m))), dtype=np.int64))
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def residuals_by_model(
    problem: ProblemLike, state: CalibrationState, obs: Observations
) -> dict[str, FloatArray]:
    """Unweighted residuals per model: name -> (M_i, R_i), measured minus predicted.

    The last :data:`RESIDUAL_MEMO` residual sets of a state are kept with it (read-only;
    copies are returned): the solver's result, the plausibility check and the noise-level
    estimate all ask for the residuals at the final state on the training measurements
    (between them, the held-out ones), and each would otherwise cost a forward pass over
    all the data.
    """
    memo: list[tuple[tuple[MeasurementModel, ...], Observations, dict[str, FloatArray]]]
    memo = state._cached("_residuals_memo", list)
    kept = _kept_residuals(memo, problem, obs)
    if kept is not None:
        return {name: r.copy() for name, r in kept.items()}
    parts: dict[str, list[FloatArray]] = {m.name: [] for m in problem.measurements}
    seen = compliance.deflected(problem, state, obs)
    for _, model, idx, _ in chunks(problem, obs):
        used = seen if model.joint_driven else obs
        parts[model.name].append(model.evaluate(state, used, idx, False).residuals.T)
    out = {m.name: _stacked(parts[m.name], m.rows_per_sample) for m in problem.measurements}
    kept = {name: r.copy() for name, r in out.items()}
    for r in kept.values():
        r.setflags(write=False)
    memo.insert(0, (problem.measurements, obs, kept))
    del memo[RESIDUAL_MEMO:]
    return out


def _same_models(a: tuple[MeasurementModel, ...], b: tuple[MeasurementModel, ...]) -> bool:
    """Whether two problems' model tuples hold the same model objects, in order."""
    return len(a) == len(b) and all(x is y for x, y in zip(a, b, strict=True))


def _kept_residuals(
    memo: list[tuple[tuple[MeasurementModel, ...], Observations, dict[str, FloatArray]]],
    problem: ProblemLike,
    obs: Observations,
) -> dict[str, FloatArray] | None:
    """The kept residuals of ``problem``'s models on ``obs`` (moved to the memo's front), or None."""
    for i, (models, seen, kept) in enumerate(memo):
        if _same_models(models, problem.measurements) and seen.same_measurements(obs):
            memo.insert(0, memo.pop(i))
            return kept
    return None


def _stacked(parts: list[FloatArray], n_rows: int) -> FloatArray:
    """A model's chunks of residuals (Mc, R) one under the other (M, R); (0, R) without any."""
    return np.concatenate(parts, axis=0) if parts else np.zeros((0, n_rows))


def sq_norms(problem: ProblemLike, state: CalibrationState, obs: Observations) -> FloatArray:
    """Per-sample weighted squared residual norms ``s_m``, all models in order (no Jacobian)."""
    out = np.empty(n_samples(problem, obs))
    weights = [problem.row_weights_of(m) for m in problem.measurements]
    seen = compliance.deflected(problem, state, obs)
    for i, model, idx, sl in chunks(problem, obs):
        res = model.evaluate(state, seen if model.joint_driven else obs, idx, False).residuals
        out[sl] = weights[i] @ (res * res)
    return out


def _columns_of(
    problem: ProblemLike, model: MeasurementModel, columns: IntArray
) -> list[tuple[str, IntArray, IntArray]]:
    """The requested columns that belong to each block of ``model``.

    Returns:
        ``(block, local indices in the block, positions in columns)`` per block.
    """
    out = []
    for b in compliance.touched_blocks(problem, model):
        sl = problem.layout.slices[b]
        pos = np.flatnonzero((columns >= sl.start) & (columns < sl.stop))
        if pos.size:
            out.append((b, columns[pos] - sl.start, pos))
    return out


def _rows_of(J: FloatArray, local: IntArray) -> tuple[FloatArray, IntArray]:
    """The rows of a block's Jacobian ``J`` (n_b, R, Mc) to accumulate, flat (n, R Mc).

    Returns the rows and, per requested local index, its row among them. The whole block
    or a contiguous run of it is a view; a scattered selection of at least half the block
    is accumulated on the whole block (a few extra products cost less than copying the
    rows); otherwise the rows are copied.
    """
    n_b = J.shape[0]
    flat = J.reshape(n_b, -1)
    lo, hi = int(local[0]), int(local[-1]) + 1
    if hi - lo == local.size and np.all(np.diff(local) == 1):
        return flat[lo:hi], local - lo
    if 2 * local.size >= n_b:
        return flat, local
    return flat[local], np.arange(local.size)


def _groups(
    jacobians: Mapping[str, FloatArray], parts: list[tuple[str, IntArray, IntArray]]
) -> tuple[list[FloatArray], list[IntArray], list[IntArray]]:
    """The requested blocks of a chunk as at most two groups of flat rows (n_g, R Mc).

    Blocks that are consecutive rows of one array (a model's blocks laid out together)
    are one group, a view (:func:`_merged`); then the group with the most rows stays a
    view (:func:`_rows_of`) and the others, small, are stacked into one array, so that a
    chunk costs one or three products (rank-k updates and one product of the groups)
    whatever the number of blocks.

    Returns:
        Per group: its rows, per requested column its row among them, and its positions in
        the requested columns.
    """
    picked = _merged([(*_rows_of(jacobians[b], local), pos) for b, local, pos in parts])
    big = max(range(len(picked)), key=lambda a: picked[a][0].shape[0])
    A, s, p = picked[big]
    rows, sel, pos = [A], [s], [p]
    rest = [x for a, x in enumerate(picked) if a != big]
    if rest:
        offsets = np.cumsum([0] + [A_.shape[0] for A_, _, _ in rest])
        rows.append(np.concatenate([A_ for A_, _, _ in rest]) if len(rest) > 1 else rest[0][0])
        sel.append(np.concatenate([s_ + o for (_, s_, _), o in zip(rest, offsets, strict=False)]))
        pos.append(np.concatenate([p_ for _, _, p_ in rest]))
    return rows, sel, pos


def _root(a: np.ndarray) -> np.ndarray:
    while isinstance(a.base, np.ndarray):
        a = a.base
    return a


def _start(A: FloatArray) -> int:
    """Address of ``A``'s first element."""
    return int(A.__array_interface__["data"][0])


def _follows(P: FloatArray, A: FloatArray) -> bool:
    """Whether the C-contiguous 2-D rows ``A`` start where the rows ``P`` end (same layout)."""
    return (
        A.flags.c_contiguous
        and P.flags.c_contiguous
        and A.ndim == P.ndim == 2
        and A.shape[1] == P.shape[1]
        and A.dtype == P.dtype
        and _start(A) == _start(P) + P.shape[0] * P.strides[0]
    )


def _merged(
    picked: list[tuple[FloatArray, IntArray, IntArray]],
) -> list[tuple[FloatArray, IntArray, IntArray]]:
    """Merge groups ``(rows, sel, pos)`` whose rows follow each other in one array.

    Two C-contiguous row blocks of the same allocation, the second starting where the first
    ends, are one view of both (their ``sel`` offset, their ``pos`` concatenated). The
    groups come out in the order of their first column (deterministic across runs).
    """
    if len(picked) < 2:
        return picked

    order = sorted(picked, key=lambda x: _start(x[0]))
    out = [order[0]]
    roots = [_root(order[0][0])]
    for A, s, p in order[1:]:
        P, ps, pp = out[-1]
        root = _root(A)
        if root is roots[-1] and _follows(P, A):
            both = np.lib.stride_tricks.as_strided(
                P, shape=(P.shape[0] + A.shape[0], P.shape[1]), strides=P.strides, writeable=False
            )
            out[-1] = (both, np.concatenate([ps, s + P.shape[0]]), np.concatenate([pp, p]))
        else:
            out.append((A, s, p))
            roots.append(root)
    # the groups of separate allocations in the order of their columns, not of their
    # addresses: the products (and their rounding) are then the same in every run
    return sorted(out, key=lambda x: int(x[2].min()) if x[2].size else -1)


def _add(acc: dict[K, FloatArray], key: K, value: FloatArray) -> None:
    """``acc[key] += value`` (``value`` is a fresh array, kept on the first call)."""
    if key in acc:
        acc[key] += value
    else:
        acc[key] = value


def _fd_evaluation(
    problem: ProblemLike,
    model: MeasurementModel,
    state: CalibrationState,
    obs: Observations,
    idx: IntArray | None,
    columns: IntArray,
) -> tuple[Evaluation, list[tuple[str, IntArray, IntArray]]]:
    """Residuals and the Jacobian of the predictions by central differences (baseline).

    Two evaluations per requested parameter, step :data:`FD_STEP` on the retraction (the
    same coordinates as the analytic Jacobian); ``obs`` are the measured joint values (each
    state deflects them by its own compliances).
    """

    def residuals(at: CalibrationState) -> FloatArray:
        used = compliance.deflected(problem, at, obs) if model.joint_driven else obs
        return model.evaluate(at, used, idx, False).residuals

    ev = Evaluation(residuals(state))
    N = problem.layout.size
    J = np.empty((columns.size, *ev.residuals.shape))
    for ci, c in enumerate(columns):
        d = np.zeros(N)
        d[c] = FD_STEP
        plus = residuals(state.retract(d))
        minus = residuals(state.retract(-d))
        J[ci] = (minus - plus) / (2.0 * FD_STEP)  # residual = measured - predicted
    return Evaluation(ev.residuals, {"*": J}), [
        ("*", np.arange(columns.size), np.arange(columns.size))
    ]


def normal_equations(
    problem: ProblemLike,
    state: CalibrationState,
    obs: Observations,
    columns: NDArray[np.int64],
    point_weights: FloatArray | None = None,
) -> NormalEquations:
    """Accumulate ``H = J^T W J`` and ``g = J^T W r`` over the models and chunks.

    Args:
        problem: The calibration problem.
        state: Current parameters.
        obs: Observations.
        columns: Indices of the parameter columns (into ``problem.parameter_names``).
        point_weights: Optional per-sample IRLS weights (order of :func:`sq_norms`).

    Returns:
        The :class:`NormalEquations` (``cost`` is the *linear* cost ``0.5 sum s_m``).
    """
    columns = np.asarray(columns, dtype=np.int64)
    memo: list[tuple[ProblemLike, Observations, IntArray, NormalEquations]] = []
    if point_weights is None:  # the last unweighted pass of a state is kept with it
        memo = state._cached("_normal_equations_memo", list)
        hit = _memo_lookup(memo, problem, obs, columns)
        if hit is not None:
            return hit
    s_all = np.empty(n_samples(problem, obs))
    weights = [problem.row_weights_of(m) for m in problem.measurements]
    parts_of = [_columns_of(problem, m, columns) for m in problem.measurements]
    fd = problem.jacobian_method == "fd"
    acc = _Accumulation(len(problem.measurements))
    t_kin = t_acc = 0.0
    n_res = 0
    for i, model, idx, sl in chunks(problem, obs):
        w = weights[i]
        t0 = time.perf_counter()
        ev, parts = _evaluated(problem, model, state, obs, idx, columns, parts_of[i], fd)
        t1 = time.perf_counter()
        res = ev.residuals
        s_all[sl] = w @ (res * res)
        n_res += int(np.count_nonzero(w)) * res.shape[1]
        if parts:
            assert ev.jacobians is not None
            pw = None if point_weights is None else point_weights[sl]
            acc.add(i, _groups(ev.jacobians, parts), res, w, pw)
        t_acc += time.perf_counter() - t1
        t_kin += t1 - t0
    t1 = time.perf_counter()
    H, g = acc.placed(columns.size)
    t_acc += time.perf_counter() - t1
    ne = NormalEquations(
        H=0.5 * (H + H.T),
        g=g,
        cost=0.5 * float(s_all.sum()),
        sq_norms=s_all,
        n_residuals=n_res,
        kinematics_time=t_kin,
        accumulate_time=t_acc,
    )
    if point_weights is None:
        kept = dataclasses.replace(ne, H=ne.H.copy(), g=ne.g.copy(), sq_norms=s_all.copy())
        memo[:] = [(problem, obs, columns.copy(), kept)]
    return ne


def _evaluated(
    problem: ProblemLike,
    model: MeasurementModel,
    state: CalibrationState,
    obs: Observations,
    idx: IntArray | None,
    columns: IntArray,
    parts: list[tuple[str, IntArray, IntArray]],
    fd: bool,
) -> tuple[Evaluation, list[tuple[str, IntArray, IntArray]]]:
    """A chunk's evaluation and its requested columns per block (:func:`_columns_of`).

    The model's own Jacobian on the requested blocks ``parts``, or central differences
    (``fd``) on the requested columns.
    """
    if fd:
        return _fd_evaluation(problem, model, state, obs, idx, columns)
    return _analytic(problem, model, state, obs, idx, bool(parts)), parts


def _analytic(
    problem: ProblemLike,
    model: MeasurementModel,
    state: CalibrationState,
    obs: Observations,
    idx: IntArray | None,
    jacobian: bool,
) -> Evaluation:
    """A chunk's residuals and (with ``jacobian``) the model's Jacobian.

    At the joint values the geometry sees (``obs`` deflected by the state's compliances),
    with the compliances' rows (:mod:`kalibrot_pin.problem.compliance`).
    """
    if not model.joint_driven:
        return model.evaluate(state, obs, idx, jacobian)
    used = compliance.deflected(problem, state, obs)
    ev = model.evaluate(state, used, idx, jacobian)
    if ev.jacobians is None or not compliance.has_compliance(problem):
        return ev
    jac = dict(ev.jacobians)
    compliance.add_jacobian(problem, model, obs, idx, jac)
    return Evaluation(ev.residuals, jac)


_GroupKey = tuple[int, bytes]
"""A group of requested columns of a model: (model index, its positions in the columns)."""


class _Accumulation:
    """``J_b^T W J_c`` and ``J_b^T W r`` per model and group of requested columns.

    Accumulated chunk by chunk on the groups' rows (:func:`_groups`), and placed into
    ``H`` and ``g`` once at the end (:meth:`placed`).
    """

    def __init__(self, n_models: int) -> None:
        self.H: dict[tuple[_GroupKey, _GroupKey], FloatArray] = {}
        self.g: dict[_GroupKey, FloatArray] = {}
        self.sel: dict[_GroupKey, IntArray] = {}
        self.pos: dict[_GroupKey, IntArray] = {}
        self.scale = [1.0] * n_models  # a model's one row weight, applied at the end

    def add(
        self,
        i: int,
        groups: tuple[list[FloatArray], list[IntArray], list[IntArray]],
        res: FloatArray,
        w: FloatArray,
        pw: FloatArray | None,
    ) -> None:
        """Add a chunk of model ``i``.

        Args:
            i: The model's index.
            groups: Its requested blocks as groups of rows (:func:`_groups`).
            res: Its residuals (R, Mc).
            w: Its row weights (R,).
            pw: The IRLS weights of its samples (Mc,), or None.
        """
        rows, sel_i, pos_i = groups
        keys = []  # a group is known by the requested columns it holds
        for s_a, p_a in zip(sel_i, pos_i, strict=True):
            key = (i, p_a.tobytes())
            self.sel[key], self.pos[key] = s_a, p_a
            keys.append(key)
        left, right, r, scale = _weighted(rows, res, w, pw)
        if scale is not None:
            self.scale[i] = scale
        for a, A in enumerate(left):
            _add(self.g, keys[a], A @ r)
            for c in range(a, len(right)):  # a rank-k update when c == a
                _add(self.H, (keys[a], keys[c]), A @ right[c].T)

    def placed(self, nc: int) -> tuple[FloatArray, FloatArray]:
        """``H`` (nc, nc) (its upper part and the blocks' mirror) and ``g`` (nc,)."""
        H = np.zeros((nc, nc))
        g = np.zeros(nc)
        sel, pos = self.sel, self.pos
        for (ka, kc), Hc in self.H.items():
            blk = self.scale[ka[0]] * Hc[np.ix_(sel[ka], sel[kc])]
            H[np.ix_(pos[ka], pos[kc])] += blk
            if kc != ka:
                H[np.ix_(pos[kc], pos[ka])] += blk.T
        for ka, gc in self.g.items():
            g[pos[ka]] += self.scale[ka[0]] * gc[sel[ka]]
        return H, g


def _weighted(
    rows: list[FloatArray], res: FloatArray, w: FloatArray, pw: FloatArray | None
) -> tuple[list[FloatArray], list[FloatArray], FloatArray, float | None]:
    """The factors ``(left, right, r, scale)`` with ``J^T W J = scale sum left^T right``.

    One row weight and no IRLS weights: the rows themselves and the weight as ``scale``
    (``H = w J^T J``, ``g = w J^T r``); non-negative weights: ``W^1/2 J`` on both sides
    (Gram products); else ``W J`` on the left. ``res`` is (R, Mc), ``w`` (R,), ``pw``
    (Mc,) or None.
    """
    r = res.reshape(-1)
    if pw is None and np.all(w == w[0]):
        return rows, rows, r, float(w[0])
    pw = np.ones(res.shape[1]) if pw is None else pw
    wr = (w[:, None] * pw[None, :]).reshape(-1)
    if np.all(wr >= 0.0):  # J^T W J = (W^1/2 J)^T (W^1/2 J): Gram products
        sw = np.sqrt(wr)
        scaled = [A * sw for A in rows]
        return scaled, scaled, r * sw, None
    return [A * wr for A in rows], rows, r, None


def _memo_lookup(
    memo: list[tuple[ProblemLike, Observations, IntArray, NormalEquations]],
    problem: ProblemLike,
    obs: Observations,
    columns: IntArray,
) -> NormalEquations | None:
    """The normal equations of the kept pass (:func:`_from_memo`), or None."""
    for seen_problem, seen_obs, seen_cols, seen in memo:
        hit = _from_memo(problem, obs, columns, seen_problem, seen_obs, seen_cols, seen)
        if hit is not None:
            return hit
    return None


def _same_setup(problem: ProblemLike, seen: ProblemLike) -> bool:
    """The same measurement models, weights, chunk size and Jacobian method."""
    return (
        seen.chunk_size == problem.chunk_size
        and seen.jacobian_method == problem.jacobian_method
        and _same_models(seen.measurements, problem.measurements)
        and np.array_equal(seen.weights, problem.weights)
    )


def _from_memo(
    problem: ProblemLike,
    obs: Observations,
    columns: IntArray,
    seen_problem: ProblemLike,
    seen_obs: Observations,
    seen_cols: IntArray,
    seen: NormalEquations,
) -> NormalEquations | None:
    """The normal equations of a kept pass over ``columns``, if it covers them, else None.

    The same measurement models, weights, chunk size and Jacobian method, the same
    measurements, and every requested column among the kept ones (then ``H`` and ``g`` are
    the kept ones' rows and columns; no time is spent in the models).
    """
    if not _same_setup(problem, seen_problem):
        return None
    where = {int(c): i for i, c in enumerate(seen_cols)}
    if not all(int(c) in where for c in columns) or not seen_obs.same_measurements(obs):
        return None
    pos = np.array([where[int(c)] for c in columns], dtype=np.int64)
    return dataclasses.replace(
        seen,
        H=seen.H[np.ix_(pos, pos)],
        g=seen.g[pos],
        sq_norms=seen.sq_norms.copy(),
        kinematics_time=0.0,
        accumulate_time=0.0,
    )


def jacobian(
    problem: ProblemLike,
    state: CalibrationState,
    obs: Observations,
    columns: ArrayLike | None,
    name: str,
) -> FloatArray:
    """Jacobian of the *predictions* (M, R, N) of the model ``name`` (tests, small problems)."""
    cols = np.arange(problem.layout.size) if columns is None else np.asarray(columns)
    cols = cols.astype(np.int64)
    i = next(k for k, m in enumerate(problem.measurements) if m.name == name)
    model = problem.measurements[i]
    rows = obs.samples[i]
    ev = _analytic(problem, model, state, obs, rows, True)
    assert ev.jacobians is not None
    R, M = ev.residuals.shape
    J = np.zeros((cols.size, R, M))
    for b, local, pos in _columns_of(problem, model, cols):
        J[pos] = ev.jacobians[b][local]
    return np.ascontiguousarray(np.moveaxis(J, (0, 1, 2), (2, 1, 0)))


__all__ = [
    "chunks",
    "jacobian",
    "n_samples",
    "normal_equations",
    "residuals_by_model",
    "sample_dofs",
    "sq_norms",
]

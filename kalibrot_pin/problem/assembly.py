"""Residuals, Jacobians and normal equations of a problem, model by model and chunk by chunk.

Each measurement model evaluates its residuals and the Jacobian of its predictions on a
chunk of its samples, per parameter block it touches (views of its kinematic pass where it
can); the columns asked for are gathered block by block into one (n, R Mc) array and the
normal equations ``H = J^T W J``, ``g = J^T W r`` accumulated with one BLAS product per
chunk. The tall stacked Jacobian is never formed. The problem's methods call these.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.problem.measurements import Evaluation, MeasurementModel
from kalibrot_pin.problem.options import FD_STEP
from kalibrot_pin.problem.state import CalibrationState, NormalEquations, Observations

if TYPE_CHECKING:
    from kalibrot_pin.problem.problem import CalibrationProblem

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def chunks(
    problem: CalibrationProblem, obs: Observations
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


def n_samples(problem: CalibrationProblem, obs: Observations) -> int:
    """Total number of samples (all models)."""
    return sum(
        (m.n_constraints if s is None else s.size)
        for m, s in zip(problem.measurements, obs.samples, strict=True)
    )


def sample_dofs(problem: CalibrationProblem, obs: Observations) -> NDArray[np.int64]:
    """Rows with a non-zero weight per sample, all models' samples in order (see :func:`chunks`)."""
    parts = []
    for m, rows in zip(problem.measurements, obs.samples, strict=True):
        n = m.n_constraints if rows is None else rows.size
        parts.append(np.full(n, int(np.count_nonzero(problem.row_weights_of(m))), dtype=np.int64))
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def residuals_by_model(
    problem: CalibrationProblem, state: CalibrationState, obs: Observations
) -> dict[str, FloatArray]:
    """Unweighted residuals per model: name -> (M_i, R_i), measured minus predicted."""
    parts: dict[str, list[FloatArray]] = {m.name: [] for m in problem.measurements}
    for _, model, idx, _ in chunks(problem, obs):
        parts[model.name].append(model.evaluate(state, obs, idx, False).residuals.T)
    return {
        m.name: np.concatenate(parts[m.name], axis=0)
        if parts[m.name]
        else np.zeros((0, m.rows_per_sample))
        for m in problem.measurements
    }


def sq_norms(problem: CalibrationProblem, state: CalibrationState, obs: Observations) -> FloatArray:
    """Per-sample weighted squared residual norms ``s_m``, all models in order (no Jacobian)."""
    out = np.empty(n_samples(problem, obs))
    weights = [problem.row_weights_of(m) for m in problem.measurements]
    for i, model, idx, sl in chunks(problem, obs):
        res = model.evaluate(state, obs, idx, False).residuals
        out[sl] = weights[i] @ (res * res)
    return out


def _columns_of(
    problem: CalibrationProblem, model: MeasurementModel, columns: IntArray
) -> list[tuple[str, IntArray, IntArray]]:
    """The requested columns that belong to each block of ``model``.

    Returns:
        ``(block, local indices in the block, positions in columns)`` per block.
    """
    out = []
    for b in model.blocks:
        sl = problem.layout.slices[b]
        pos = np.flatnonzero((columns >= sl.start) & (columns < sl.stop))
        if pos.size:
            out.append((b, columns[pos] - sl.start, pos))
    return out


def _gather(ev: Evaluation, parts: list[tuple[str, IntArray, IntArray]]) -> FloatArray:
    """The requested Jacobian columns of a chunk, stacked: (n, R, Mc)."""
    assert ev.jacobians is not None
    blocks = []
    for b, local, _ in parts:
        J = ev.jacobians[b]
        if local.size == J.shape[0] and np.array_equal(local, np.arange(local.size)):
            blocks.append(J)
        else:
            blocks.append(J[local])
    return blocks[0] if len(blocks) == 1 else np.concatenate(blocks, axis=0)


def _fd_evaluation(
    problem: CalibrationProblem,
    model: MeasurementModel,
    state: CalibrationState,
    obs: Observations,
    idx: IntArray | None,
    columns: IntArray,
) -> tuple[Evaluation, list[tuple[str, IntArray, IntArray]]]:
    """Residuals and the Jacobian of the predictions by central differences (baseline).

    Two evaluations per requested parameter, step :data:`FD_STEP` on the retraction (the
    same coordinates as the analytic Jacobian).
    """
    ev = model.evaluate(state, obs, idx, False)
    N = problem.layout.size
    J = np.empty((columns.size, *ev.residuals.shape))
    for ci, c in enumerate(columns):
        d = np.zeros(N)
        d[c] = FD_STEP
        plus = model.evaluate(state.retract(d), obs, idx, False).residuals
        minus = model.evaluate(state.retract(-d), obs, idx, False).residuals
        J[ci] = (minus - plus) / (2.0 * FD_STEP)  # residual = measured - predicted
    return Evaluation(ev.residuals, {"*": J}), [
        ("*", np.arange(columns.size), np.arange(columns.size))
    ]


def normal_equations(
    problem: CalibrationProblem,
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
    nc = columns.size
    H = np.zeros((nc, nc))
    g = np.zeros(nc)
    s_all = np.empty(n_samples(problem, obs))
    weights = [problem.row_weights_of(m) for m in problem.measurements]
    parts_of = [_columns_of(problem, m, columns) for m in problem.measurements]
    fd = problem.jacobian_method == "fd"
    t_kin = t_acc = 0.0
    n_res = 0
    for i, model, idx, sl in chunks(problem, obs):
        w = weights[i]
        t0 = time.perf_counter()
        if fd:
            ev, parts = _fd_evaluation(problem, model, state, obs, idx, columns)
        else:
            parts = parts_of[i]
            ev = model.evaluate(state, obs, idx, bool(parts))
        t1 = time.perf_counter()
        res = ev.residuals
        s_all[sl] = w @ (res * res)
        n_res += int(np.count_nonzero(w)) * res.shape[1]
        if parts:
            A = _gather(ev, parts)  # (n, R, Mc)
            n = A.shape[0]
            if point_weights is None and np.all(w == 1.0):
                Af = A.reshape(n, -1)
                Hc = Af @ Af.T
                gc = Af @ res.reshape(-1)
            else:
                pw = np.ones(res.shape[1]) if point_weights is None else point_weights[sl]
                wr = w[:, None] * pw[None, :]
                Af = A.reshape(n, -1)
                Aw = (A * wr[None]).reshape(n, -1)
                Hc = Aw @ Af.T
                gc = Af @ (res * wr).reshape(-1)
            pos = np.concatenate([p for _, _, p in parts])
            H[np.ix_(pos, pos)] += Hc
            g[pos] += gc
        t_acc += time.perf_counter() - t1
        t_kin += t1 - t0
    return NormalEquations(
        H=0.5 * (H + H.T),
        g=g,
        cost=0.5 * float(s_all.sum()),
        sq_norms=s_all,
        n_residuals=n_res,
        kinematics_time=t_kin,
        accumulate_time=t_acc,
    )


def jacobian(
    problem: CalibrationProblem,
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
    ev = model.evaluate(state, obs, rows, True)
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

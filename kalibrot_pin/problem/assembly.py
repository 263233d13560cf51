"""Residuals, Jacobians and normal equations of a calibration problem, chunk by chunk.

One chain pass per chunk of configurations gives the residuals and the Jacobian of the
predictions on a small *basis* of columns (the chain's DH, base and tool columns, the
marker coordinates, the tracked-frame rotation); a parameter column is a combination of
basis columns (:func:`basis_matrix`). The normal equations ``H = S^T H_b S`` are
accumulated from block Gram products on views of the chain pass's arrays, never from the
tall stacked Jacobian. :class:`kalibrot_pin.problem.CalibrationProblem` calls these.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.geometry import se3
from kalibrot_pin.model import chain_pass, orientation_rows
from kalibrot_pin.problem.options import FD_STEP, ORIENTATION_COMPONENTS
from kalibrot_pin.problem.state import CalibrationState, NormalEquations, Observations

if TYPE_CHECKING:
    from kalibrot_pin.problem.problem import CalibrationProblem

FloatArray = NDArray[np.float64]


def chunk(
    problem: CalibrationProblem, state: CalibrationState, obs: Observations, jacobian: bool
) -> tuple[FloatArray, list[tuple[FloatArray | None, FloatArray | None]] | None]:
    """Residuals (R, Mc) and, if asked, the Jacobian of the predictions on the *basis*.

    The basis columns (see :func:`basis_matrix`) are the chain's 4 n + 12 columns, then
    (K > 1) one column per marker coordinate, then (orientation measured) the 3 rotation
    increments of the tracked frame. The Jacobian comes as groups ``(position rows
    (Ng, 3 K, Mc) or None, orientation rows (Ng, o, Mc) or None)`` so that the normal
    equations are formed block by block, without stacking or copying the rows.
    """
    model = state.sensor_model()
    K = problem.n_markers
    cp = chain_pass(model, obs.q, jacobian=jacobian, points=state.markers[:K])
    Mc = obs.q.shape[0]
    R_tool = cp.rotation  # (3, 3, Mc)
    o_rows = len(ORIENTATION_COMPONENTS[problem.orientation])
    res = np.empty((3 * K + o_rows, Mc))
    for k in range(K):
        res[3 * k : 3 * k + 3] = obs.points[:, k, :].T - cp.points[k]
    R_pred = None
    if o_rows:
        R_pred = np.einsum("ijm,jk->ikm", R_tool, state.marker_rotation)
        if problem.orientation == "log":
            assert obs.rotations is not None
            err = se3.log3(np.einsum("mji,jkm->mik", obs.rotations, R_pred))
            res[3 * K :] = -err.T
        else:
            assert obs.quaternions is not None
            qm = se3.quat_from_matrix(np.moveaxis(R_pred, -1, 0))
            flip = np.einsum("mi,mi->m", qm, obs.quaternions) < 0.0
            qm[flip] = -qm[flip]
            res[3 * K :] = (obs.quaternions - qm).T
    if not jacobian:
        return res, None
    assert cp.jacobian_points is not None and cp.jacobian_angular is not None
    groups: list[tuple[FloatArray | None, FloatArray | None]] = []
    J_o = None
    if o_rows:
        assert R_pred is not None
        J_o = orientation_rows_of(problem, cp.jacobian_angular, R_pred, obs)
    groups.append((cp.jacobian_points if K else None, J_o))
    if K > 1:  # marker k moves point k only
        E = np.zeros((3 * K, 3 * K, Mc))
        for k in range(K):
            for a in range(3):
                E[3 * k + a, 3 * k : 3 * k + 3] = R_tool[:, a]
        groups.append((E, None))
    if o_rows:  # tracked-frame rotation: world angular velocity R_tool R_X e_j
        assert R_pred is not None
        w = np.einsum("ijm,jk->kim", R_tool, state.marker_rotation)  # (3, 3, Mc)
        groups.append((None, orientation_rows_of(problem, w, R_pred, obs)))
    return res, groups


def fd_chunk(
    problem: CalibrationProblem,
    state: CalibrationState,
    obs: Observations,
    columns: NDArray[np.int64],
) -> tuple[FloatArray, list[tuple[FloatArray | None, FloatArray | None]]]:
    """Residuals and the Jacobian of the predictions by central differences (baseline).

    Two forward passes per requested parameter, step :data:`FD_STEP` on the retraction
    (the same coordinates as the analytic Jacobian).
    """
    res, _ = chunk(problem, state, obs, False)
    K3 = 3 * problem.n_markers
    N = len(problem.parameter_names)
    J = np.empty((columns.size, res.shape[0], res.shape[1]))
    for ci, c in enumerate(columns):
        d = np.zeros(N)
        d[c] = FD_STEP
        plus, _ = chunk(problem, state.retract(d), obs, False)
        minus, _ = chunk(problem, state.retract(-d), obs, False)
        J[ci] = (minus - plus) / (2.0 * FD_STEP)  # residual = measured - predicted
    return res, [(J[:, :K3] if K3 else None, J[:, K3:] if J.shape[1] > K3 else None)]


def basis_matrix(
    problem: CalibrationProblem, state: CalibrationState, columns: NDArray[np.int64]
) -> FloatArray:
    """``S`` (Nb, Nc): each requested parameter column as a combination of basis columns.

    DH, base and tool columns are chain columns; a measurement-frame increment is the
    chain's base increment through ``Ad(base^-1)``; with one marker its coordinates are
    the tool translations; markers (K > 1) and the tracked-frame rotation have their own
    basis columns.
    """
    n4 = problem.model.n_params
    N0 = n4 + 12
    K = problem.n_markers
    o_rows = len(ORIENTATION_COMPONENTS[problem.orientation])
    n_mk = 3 * K if K > 1 else 0
    S = np.zeros((N0 + n_mk + (3 if o_rows else 0), columns.size))
    kinds = problem.parameter_kinds
    Ad = None
    for ci, c in enumerate(columns):
        kind = kinds[c]
        if kind in ("dh", "base", "tool"):
            S[c, ci] = 1.0
        elif kind == "frame":
            if Ad is None:
                Ad = se3.adjoint(se3.inverse(state.model.base))
            S[n4 : n4 + 6, ci] = Ad[:, c - N0]
        elif kind == "marker":
            k, axis = divmod(int(c - (N0 + 6)), 3)
            if K == 1:
                S[n4 + 6 + axis, ci] = 1.0
            else:
                S[N0 + 3 * k + axis, ci] = 1.0
        elif o_rows:  # marker rotation (no effect on positions)
            S[N0 + n_mk + int(c - (N0 + 6 + 3 * K)), ci] = 1.0
    return S


def orientation_rows_of(
    problem: CalibrationProblem, w: FloatArray, R_pred: FloatArray, obs: Observations
) -> FloatArray:
    """Orientation rows (N, o, Mc) of the problem's form from world angular rows ``w``."""
    if problem.orientation == "log":
        return orientation_rows(w, R_pred, "log", obs.rotations)
    return orientation_rows(w, R_pred, "quaternion", obs.quaternions)


def residuals(
    problem: CalibrationProblem, state: CalibrationState, obs: Observations
) -> FloatArray:
    """Unweighted residuals (M, n_rows): measured minus predicted, per configuration."""
    out = np.empty((obs.n_samples, problem.n_rows))
    for start in range(0, obs.n_samples, problem.chunk_size):
        sl = slice(start, start + problem.chunk_size)
        res, _ = chunk(problem, state, obs.subset(sl), False)
        out[sl] = res.T
    return out


def jacobian(
    problem: CalibrationProblem,
    state: CalibrationState,
    obs: Observations,
    columns: ArrayLike | None = None,
) -> FloatArray:
    """Jacobian of the *predictions* (M, n_rows, N) (for tests and small problems)."""
    cols = np.arange(len(problem.parameter_names)) if columns is None else np.asarray(columns)
    cols = cols.astype(np.int64)
    S = basis_matrix(problem, state, cols)
    _, groups = chunk(problem, state, obs, True)
    assert groups is not None
    K3 = 3 * problem.n_markers
    R = problem.n_rows
    M = obs.n_samples
    blocks = []
    for Jp, Jo in groups:
        ng = (Jp if Jp is not None else Jo).shape[0]  # type: ignore[union-attr]
        blk = np.zeros((ng, R, M))
        if Jp is not None:
            blk[:, :K3] = Jp
        if Jo is not None:
            blk[:, K3:] = Jo
        blocks.append(blk)
    J = np.einsum("bc,brm->crm", S, np.concatenate(blocks, axis=0))
    return np.ascontiguousarray(np.moveaxis(J, (0, 1, 2), (2, 1, 0)))


def sq_norms(problem: CalibrationProblem, state: CalibrationState, obs: Observations) -> FloatArray:
    """Per-configuration weighted squared residual norms ``s_m`` (M,), FK only."""
    w = problem.row_weights
    out = np.empty(obs.n_samples)
    for start in range(0, obs.n_samples, problem.chunk_size):
        sl = slice(start, start + problem.chunk_size)
        res, _ = chunk(problem, state, obs.subset(sl), False)
        out[sl] = w @ (res * res)
    return out


def normal_equations(
    problem: CalibrationProblem,
    state: CalibrationState,
    obs: Observations,
    columns: NDArray[np.int64],
    point_weights: FloatArray | None = None,
) -> NormalEquations:
    """Accumulate ``H = J^T W J`` and ``g = J^T W r`` over chunks of configurations.

    The Gram matrix of the basis columns is accumulated block by block (one BLAS
    product per block and chunk, on views of the chain pass's arrays: no row is copied
    when the weights are all one), then ``H = S^T H_b S`` and ``g = S^T g_b`` with the
    small combination matrix ``S`` of :func:`basis_matrix`.

    Args:
        problem: The calibration problem.
        state: Current parameters.
        obs: Observations.
        columns: Indices of the parameter columns (into ``problem.parameter_names``).
        point_weights: Optional per-configuration IRLS weights (M,).

    Returns:
        The :class:`NormalEquations` (``cost`` is the *linear* cost ``0.5 sum s_m``).
    """
    w = problem.row_weights
    K3 = 3 * problem.n_markers
    columns = np.asarray(columns, dtype=np.int64)
    if problem.jacobian_method == "fd":
        S = np.eye(columns.size)
    else:
        S = basis_matrix(problem, state, columns)
    Nb = S.shape[0]
    Hb = np.zeros((Nb, Nb))
    gb = np.zeros(Nb)
    s_all = np.empty(obs.n_samples)
    unit = bool(np.all(w == 1.0)) and point_weights is None
    t_kin = t_acc = 0.0
    for start in range(0, obs.n_samples, problem.chunk_size):
        sl = slice(start, start + problem.chunk_size)
        t0 = time.perf_counter()
        groups: list[tuple[FloatArray | None, FloatArray | None]] | None
        if problem.jacobian_method == "fd":
            res, groups = fd_chunk(problem, state, obs.subset(sl), columns)
        else:
            res, groups = chunk(problem, state, obs.subset(sl), True)
        t1 = time.perf_counter()
        assert groups is not None
        s_all[sl] = w @ (res * res)
        wr = None
        if not unit:
            pw = np.ones(res.shape[1]) if point_weights is None else point_weights[sl]
            wr = w[:, None] * pw[None, :]
        parts = []  # per group: (offset, [(flat rows, flat weighted rows, residual part)])
        off = 0
        for Jp, Jo in groups:
            ng = (Jp if Jp is not None else Jo).shape[0]  # type: ignore[union-attr]
            items = []
            for blk, rows in ((Jp, slice(0, K3)), (Jo, slice(K3, None))):
                if blk is None or blk.shape[1] == 0:
                    continue
                A = blk.reshape(ng, -1)
                r = res[rows]
                if wr is None:
                    items.append((rows, A, A, r.reshape(-1)))
                else:
                    ww = wr[rows].reshape(-1)
                    items.append((rows, A, A * ww, (r * wr[rows]).reshape(-1)))
            parts.append((off, ng, items))
            off += ng
        for i, (oi, ni, items_i) in enumerate(parts):
            for _rows, A, _Aw, rw in items_i:
                gb[oi : oi + ni] += A @ rw
            for oj, nj, items_j in parts[i:]:
                blk_h = np.zeros((ni, nj))
                for rows_i, _A, Aw, _rw in items_i:
                    for rows_j, Aj, _Awj, _rwj in items_j:
                        if rows_i == rows_j:
                            blk_h += Aw @ Aj.T
                Hb[oi : oi + ni, oj : oj + nj] += blk_h
                if oj != oi:
                    Hb[oj : oj + nj, oi : oi + ni] += blk_h.T
        t_acc += time.perf_counter() - t1
        t_kin += t1 - t0
    H = S.T @ Hb @ S
    return NormalEquations(
        H=0.5 * (H + H.T),
        g=S.T @ gb,
        cost=0.5 * float(s_all.sum()),
        sq_norms=s_all,
        n_residuals=int(np.count_nonzero(w) * obs.n_samples),
        kinematics_time=t_kin,
        accumulate_time=t_acc,
    )

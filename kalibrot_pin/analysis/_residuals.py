"""Registration residuals of the nominal model on the data: the slip checks' yardstick."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.analysis._findings import SUSPICIOUS_ANGLE
from kalibrot_pin.geometry import kabsch, project_rotation, se3
from kalibrot_pin.model import chain_pass
from kalibrot_pin.problem import MARKER_ROTATION_BLOCK, CalibrationProblem, Observations

FloatArray = NDArray[np.float64]


def position_residual(
    p_tool: FloatArray,
    R_tool: FloatArray,
    points: FloatArray,
    markers: FloatArray | None = None,
) -> float:
    """RMS distance [m] after registering the frame and marker positions (alternated).

    Args:
        p_tool: Model tool positions (M, 3) [m] in the model world frame.
        R_tool: Model tool rotations (M, 3, 3).
        points: Measured points (M, K, 3) [m] in the sensor frame.
        markers: Fixed marker positions (K, 3) [m] in the tool frame, or None to fit them.

    Returns:
        ``sqrt(mean ||T p_k(q) - y_k||^2)`` at the (locally) best rigid ``T`` and markers.
    """
    M, K, _ = points.shape
    fixed = markers is not None
    markers = np.zeros((K, 3)) if markers is None else np.asarray(markers, dtype=float)
    meas = points.reshape(-1, 3)
    frame = np.eye(4)
    with np.errstate(all="ignore"):
        for _ in range(1 if fixed else 60):
            pts = p_tool[:, None, :] + np.einsum("mij,kj->mki", R_tool, markers)
            frame = kabsch(pts.reshape(-1, 3), meas)
            Rf, tf = frame[:3, :3], frame[:3, 3]
            local = np.einsum("ji,mkj->mki", Rf, points - tf) - p_tool[:, None, :]
            new = np.einsum("mji,mkj->mki", R_tool, local).mean(axis=0)
            done = float(np.abs(new - markers).max()) < 1e-12
            markers = new
            if done:
                break
        pts = p_tool[:, None, :] + np.einsum("mij,kj->mki", R_tool, markers)
        pred = pts.reshape(-1, 3) @ frame[:3, :3].T + frame[:3, 3]
        value = float(np.sqrt(np.mean(np.sum((pred - meas) ** 2, axis=1))))
        if not fixed and not done and math.isfinite(value):
            # the alternation crawls along a valley (e.g. markers along the only rotation
            # axis of an R-P-P chain): Gauss-Newton on the frame and markers from there
            fit = _gauss_newton(
                p_tool, R_tool, points, 1.0, frame[:3, :3], frame[:3, 3], markers, scale=False
            )
            value = min(value, math.sqrt(fit[4] / (M * K)))
    return value if math.isfinite(value) else math.inf


def position_scale(
    p_tool: FloatArray,
    R_tool: FloatArray,
    points: FloatArray,
    markers: FloatArray | None = None,
) -> float:
    """Size of the measured point cloud relative to the model's, by a similarity registration.

    Fits ``y_k ~ s R p_k(q) + t`` (scale ``s``, rotation ``R``, translation ``t``, and the
    marker positions ``p_k = p_tool + R_tool m_k`` unless they are given) in least squares.
    A rigid registration cannot absorb a scale, so ``s`` is the ratio of the data's span to
    the span the model predicts over the same configurations: about 1 for data in the
    model's length unit, 10, 100 or 1000 (or their inverses) after a length-unit slip.

    The start alternates Kabsch rotations with the exact linear solve for ``s``, ``s m_k``
    and ``R^T t`` given the rotation; Gauss-Newton steps on all of them (halved until the
    cost decreases) then converge quadratically.

    Args:
        p_tool: Model tool positions (M, 3) [m] in the model world frame.
        R_tool: Model tool rotations (M, 3, 3).
        points: Measured points (M, K, 3) [m] in the sensor frame.
        markers: Fixed marker positions (K, 3) [m] in the tool frame, or None to fit them.

    Returns:
        The scale ``s`` (dimensionless, >= 0; 0 when the data do not fit any positive scale).
    """
    M, K, _ = points.shape
    fixed = markers is not None
    mk = np.zeros((K, 3)) if markers is None else np.asarray(markers, dtype=float)
    meas = points.reshape(-1, 3)
    eye, tool = _derivative_blocks(R_tool, K)

    def marker_points(m: FloatArray) -> FloatArray:
        return p_tool[:, None, :] + np.einsum("mij,kj->mki", R_tool, m)  # (M, K, 3)

    with np.errstate(all="ignore"):
        R = kabsch(marker_points(mk).reshape(-1, 3), meas)[:3, :3]
        s, t = 0.0, np.zeros(3)
        for _ in range(10):  # start: R by Kabsch, the rest linear given R
            local = np.einsum("ji,mkj->mki", R, points)  # R^T y = s p_k + t'
            if fixed:
                cols = [marker_points(mk)[..., None]]
            else:  # s p_k = s p_tool + R_m u_k with u_k = s m_k
                cols = [np.broadcast_to(p_tool[:, None, :, None], (M, K, 3, 1)), tool]
            A = np.concatenate([*cols, eye], axis=3).reshape(3 * M * K, -1)
            sol = np.linalg.lstsq(A, local.reshape(-1), rcond=None)[0]
            s = float(sol[0])
            if not (math.isfinite(s) and s > 1e-12):
                return 0.0
            if not fixed:
                mk = sol[1 : 1 + 3 * K].reshape(K, 3) / s
            t = R @ sol[-3:]
            R = kabsch(marker_points(mk).reshape(-1, 3), meas)[:3, :3]

        s = _gauss_newton(p_tool, R_tool, points, s, R, t, mk, fixed_markers=fixed)[0]
    return s if math.isfinite(s) and s > 0 else 0.0


def _derivative_blocks(R_tool: FloatArray, K: int) -> tuple[FloatArray, FloatArray]:
    """``d t`` (identity, (M, K, 3, 3)) and ``d(R_tool m_k)/d m`` ((M, K, 3, 3 K), block k)."""
    M = R_tool.shape[0]
    eye = np.broadcast_to(np.eye(3), (M, K, 3, 3))
    tool = np.zeros((M, K, 3, 3 * K))
    for k in range(K):
        tool[:, k, :, 3 * k : 3 * k + 3] = R_tool
    return eye, tool


def _gauss_newton(
    p_tool: FloatArray,
    R_tool: FloatArray,
    points: FloatArray,
    s: float,
    R: FloatArray,
    t: FloatArray,
    mk: FloatArray,
    *,
    scale: bool = True,
    fixed_markers: bool = False,
) -> tuple[float, FloatArray, FloatArray, FloatArray, float]:
    """Gauss-Newton on ``y_k ~ s R (p_tool + R_tool m_k) + t`` from the given values.

    The unknowns are the rotation vector of ``R``, ``t``, and ``s`` and the markers unless
    ``scale`` is False or ``fixed_markers``; a step that does not lower the cost is halved
    (up to 20 times). Returns ``(s, R, t, markers, cost)``, cost ``sum ||r||^2`` [m^2].
    """
    M, K, _ = points.shape
    eye, tool = _derivative_blocks(R_tool, K)

    def marker_points(m: FloatArray) -> FloatArray:
        return p_tool[:, None, :] + np.einsum("mij,kj->mki", R_tool, m)  # (M, K, 3)

    def residual(s: float, R: FloatArray, t: FloatArray, m: FloatArray) -> FloatArray:
        return points - s * np.einsum("ij,mkj->mki", R, marker_points(m)) - t

    with np.errstate(all="ignore"):
        r = residual(s, R, t, mk)
        cost = float(np.sum(r * r))
        for _ in range(30):
            q = marker_points(mk)
            cols = [-np.einsum("ij,mkj->mki", R, q)[..., None]] if scale else []
            cols += [s * np.einsum("ij,mkjl->mkil", R, se3.skew(q)), -eye]
            if not fixed_markers:
                cols.append(-s * np.einsum("ij,mkjl->mkil", R, tool))
            J = np.concatenate(cols, axis=3).reshape(3 * M * K, -1)
            step: FloatArray = np.asarray(
                np.linalg.lstsq(J, -r.reshape(-1), rcond=None)[0], dtype=np.float64
            )
            ds, rest = (float(step[0]), step[1:]) if scale else (0.0, step)
            for _halving in range(20):  # the full step, else halved until the cost drops
                trial = (
                    s + ds,
                    R @ se3.exp3(rest[:3]),
                    t + rest[3:6],
                    mk if fixed_markers else mk + rest[6:].reshape(K, 3),
                )
                r_new = residual(*trial)
                new_cost = float(np.sum(r_new * r_new))
                if new_cost < cost:
                    break
                ds, rest = 0.5 * ds, 0.5 * rest
            if not new_cost < cost:
                break
            s, R, t, mk = trial
            small = max(abs(ds), float(np.abs(rest).max())) <= 1e-12 * (1.0 + abs(s))
            r, cost = r_new, new_cost
            if small:
                break
    return s, R, t, mk, cost


def orientation_residual(
    R_tool: FloatArray, R_meas: FloatArray, marker_rotation: FloatArray | None = None
) -> float:
    """RMS angle [rad] of ``R_meas ~ A R_tool B`` after fitting both rotations ``A``, ``B``.

    Args:
        R_tool: Model tool rotations (M, 3, 3).
        R_meas: Measured rotations (M, 3, 3) in the sensor frame.
        marker_rotation: Fixed ``B`` (3, 3), or None to fit it.

    Returns:
        The RMS rotation angle of the remaining error (alternating two-sided Procrustes,
        started from a few ``B`` so that a half-turn marker rotation is found too).
    """
    best = math.inf
    starts = [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0])]
    starts.append(np.diag([-1.0, -1.0, 1.0]))
    fixed = marker_rotation is not None
    if fixed:
        starts = [np.asarray(marker_rotation, dtype=float)]
    for B in starts:
        A = np.eye(3)
        for _ in range(30):
            A_new = project_rotation(np.tensordot(R_meas, R_tool @ B, axes=([0, 2], [0, 2])))
            if not fixed:
                B = project_rotation(np.tensordot(A_new @ R_tool, R_meas, axes=([0, 1], [0, 1])))
            done = float(np.abs(A_new - A).max()) < 1e-12
            A = A_new
            if done:
                break
        E = A @ R_tool @ B
        c = (np.einsum("mij,mij->m", E, R_meas) - 1.0) / 2.0
        ang = np.arccos(np.clip(c, -1.0, 1.0))
        best = min(best, float(np.sqrt(np.mean(ang**2))))
        if best <= SUSPICIOUS_ANGLE:
            break
    return best


def reach_bound(problem: CalibrationProblem, q: FloatArray) -> float:
    """Upper bound [m] of the distance from the base to the tool (and markers)."""
    model = problem.model
    P = np.abs(model.params)
    total = float(P[:, 0].sum() + P[:, 2].sum())
    prismatic = np.array([t == "prismatic" for t in model.joint_types])
    if prismatic.any() and q.size:
        total += float(np.abs(q[:, prismatic]).max(axis=0).sum())
    total += float(np.linalg.norm(model.tool[:3, 3]))
    if problem.markers.size:
        total += float(np.linalg.norm(problem.markers, axis=1).max())
    return max(total, 1e-3)


def _fk(
    problem: CalibrationProblem, q: FloatArray, obs: Observations | None = None
) -> tuple[FloatArray, FloatArray]:
    """Nominal tool poses (p (M, 3), R (M, 3, 3)) in the frame the sensor's frame maps from.

    One chain: the world. A sensor on the robot (several chains): the sensor link's frame
    (the default sensor's :meth:`~kalibrot_pin.problem.SensorMeasurement.reference_tool`,
    with the main chain's joints ``q`` and the other chains' joints of ``obs``).
    """
    if problem.chain_models:
        assert obs is not None and problem.sensor is not None
        sub = dataclasses.replace(obs, q=q)
        return problem.sensor.reference_tool(problem.initial, sub, np.arange(q.shape[0]))
    cp = chain_pass(problem.model, q, jacobian=False)
    return cp.position.T, np.moveaxis(cp.rotation, -1, 0)


def _fmt_len(v: float) -> str:
    if not math.isfinite(v):
        return "inf"
    if abs(v) < 0.1:
        return f"{v * 1e3:.3g} mm"
    return f"{v:.3g} m"


def _fixed_markers(problem: CalibrationProblem) -> tuple[FloatArray | None, FloatArray | None]:
    """The problem's marker positions / rotation when they are not estimated (else None)."""
    layout, est = problem.layout, problem.estimate
    est_mk = bool(np.any(est & layout.mask(roles=["marker"], kinds=["point"])))
    est_rx = bool(np.any(est & layout.mask(blocks=[MARKER_ROTATION_BLOCK])))
    return (
        None if est_mk else problem.markers,
        None if est_rx else problem.marker_rotation,
    )

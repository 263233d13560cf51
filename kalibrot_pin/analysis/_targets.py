"""Where the fixed points and planes of a campaign plan are, and the candidates that touch them.

:func:`plan_targets` checks the sockets (fixed points) or planes a user gives, or places
default ones within the marker's reach; :func:`socket_pool` and :func:`plane_pool` draw the
candidates that seat the marker in each socket or put it on each plane, by inverse
kinematics (:func:`kalibrot_pin.analysis._candidates.target_pool`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.analysis._candidates import CandidatePool, SelfCollision, merge, target_pool
from kalibrot_pin.exceptions import PlanningError
from kalibrot_pin.model import DHModel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

SOCKET_SPACING = 0.2
"""Distance [m] between the two default sockets."""
_NEAREST_CHUNK = 512
"""Plane targets per search of the nearest reachable marker position."""


# --------------------------------------------------------------------------- targets
def plan_targets(
    measure: str,
    model: DHModel,
    sockets: ArrayLike | None,
    planes: ArrayLike | None,
    reach: FloatArray,
) -> dict[str, FloatArray]:
    """The fixed points (label -> (3,) [m]) or planes (label -> unit (4,)) of a campaign.

    Args:
        measure: The measurement type (none but fixed points and planes have targets).
        model: The robot's nominal model.
        sockets: Fixed points (S, 3) [m] in the world frame, or None (two default ones).
        planes: Planes (P, 4) ``(n_x, n_y, n_z, d)``, or None (a default horizontal one).
        reach: Reachable marker positions (H, 3) [m] that place the defaults.

    Raises:
        PlanningError: Sockets or planes of the wrong shape, not finite, or a zero normal.
    """
    if measure == "fixed-points":
        return _sockets(model, sockets, reach)
    if measure == "plane":
        return _planes(planes, reach)
    return {}


SOCKET_GAP = 1e-3
"""[m] Two planned sockets closer than this are one socket given twice."""


def _sockets(model: DHModel, sockets: ArrayLike | None, reach: FloatArray) -> dict[str, FloatArray]:
    P = _default_sockets(model, reach) if sockets is None else np.asarray(sockets, float)
    P = np.atleast_2d(P)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 1 or not np.all(np.isfinite(P)):
        raise PlanningError(f"sockets: expected finite points (S, 3) [m], got shape {P.shape}")
    gaps = np.linalg.norm(P[:, None] - P[None], axis=2) + np.eye(P.shape[0])
    if np.any(gaps < SOCKET_GAP):
        i, j = sorted(np.argwhere(gaps < SOCKET_GAP)[0])
        raise PlanningError(
            f"sockets: sockets {i + 1} and {j + 1} are the same place ({gaps[i, j] * 1e3:.3g} mm "
            "apart); give each socket once"
        )
    return {f"P{i + 1}": P[i] for i in range(P.shape[0])}


def _planes(planes: ArrayLike | None, reach: FloatArray) -> dict[str, FloatArray]:
    V = _default_plane(reach) if planes is None else np.asarray(planes, float)
    V = np.atleast_2d(V)
    if V.ndim != 2 or V.shape[1] != 4 or not np.all(np.isfinite(V)):
        raise PlanningError(f"plane: expected (n_x, n_y, n_z, d) per plane, got shape {V.shape}")
    out = {}
    for i, v in enumerate(V):
        norm = float(np.linalg.norm(v[:3]))
        if abs(norm - 1.0) > 1e-6:
            raise PlanningError(
                f"plane {i + 1}: the normal has length {norm:.6g}; expected a unit normal "
                "(n . p = d with |n| = 1)"
            )
        out[f"plane{i + 1}" if V.shape[0] > 1 else "plane"] = v / norm
    return out


def _default_sockets(model: DHModel, reach: FloatArray) -> FloatArray:
    """Two sockets 0.2 m apart in front of the robot (+x of the world), at mid height."""
    horizontal = np.linalg.norm(reach[:, :2] - model.base[:2, 3], axis=1)
    r = 0.5 * float(np.quantile(horizontal, 0.95))
    z = float(np.median(reach[:, 2]))
    o = model.base[:3, 3]
    c = np.array([o[0] + r, o[1], z])
    return np.array([c - [0, SOCKET_SPACING / 2, 0], c + [0, SOCKET_SPACING / 2, 0]])


def _default_plane(reach: FloatArray) -> FloatArray:
    """A horizontal plane (0, 0, 1, d) at the median height of the reachable marker positions."""
    return np.array([0.0, 0.0, 1.0, float(np.quantile(reach[:, 2], 0.35))])


# --------------------------------------------------------------------------- pools
def socket_pool(
    model: DHModel,
    sockets: dict[str, FloatArray],
    size: int,
    limits: FloatArray,
    rng: np.random.Generator,
    marker: FloatArray,
    collision: SelfCollision,
) -> CandidatePool:
    """About ``size`` candidates that seat the marker in the sockets, as many per socket.

    Inverse kinematics from uniform starts within ``limits`` (n, 2).

    Raises:
        PlanningError: No configuration seats the marker in one of the sockets.
    """
    per = max(1, size // len(sockets))
    pools = []
    for lab, P in sockets.items():
        starts = limits[:, 0] + rng.random((per, limits.shape[0])) * (limits[:, 1] - limits[:, 0])
        targets = np.broadcast_to(P, (per, 3)).copy()
        pool = target_pool(
            model, targets, [lab] * per, starts, limits, marker=marker, collision=collision
        )
        if pool.size == 0:
            raise PlanningError(
                f"fixed point {lab} at {np.round(P, 6).tolist()} m: no configuration seats the "
                f"marker there ({rejections(pool)}); move the socket within reach"
            )
        pools.append(pool)
    return merge(pools)


def rejections(pool: CandidatePool) -> str:
    """``"N tried: n1 reason1, n2 reason2"`` of a pool, for messages."""
    return f"{pool.drawn} tried: " + ", ".join(f"{n} {why}" for why, n in pool.rejected.items())


def plane_pool(
    model: DHModel,
    planes: dict[str, FloatArray],
    size: int,
    limits: FloatArray,
    rng: np.random.Generator,
    marker: FloatArray,
    collision: SelfCollision,
    volume_q: FloatArray,
    reach: FloatArray,
) -> CandidatePool:
    """About ``size`` candidates that put the marker on the planes, as many per plane.

    The targets are drawn uniformly on a disc of each plane about the reachable positions'
    centroid; inverse kinematics start from the working-volume configuration ``volume_q``
    (H, n) whose marker position ``reach`` (H, 3) [m] is nearest.
    """
    per = max(1, size // len(planes))
    pools = []
    radius = 0.6 * float(np.quantile(np.linalg.norm(reach - reach.mean(axis=0), axis=1), 0.9))
    for lab, v in planes.items():
        targets = _disc_targets(v, reach, radius, per, rng)
        near = _nearest(targets, reach)
        pools.append(
            target_pool(
                model,
                targets,
                [lab] * per,
                volume_q[near],
                limits,
                marker=marker,
                collision=collision,
            )
        )
    return merge(pools)


def _disc_targets(
    plane: FloatArray, reach: FloatArray, radius: float, n: int, rng: np.random.Generator
) -> FloatArray:
    """``n`` points (n, 3) [m] uniform on the plane's disc of ``radius`` about the centroid."""
    normal, d = plane[:3], float(plane[3])
    centre = reach.mean(axis=0)
    centre = centre - (normal @ centre - d) * normal
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(normal, u)
    rr = radius * np.sqrt(rng.random(n))
    a = rng.uniform(0.0, 2 * np.pi, n)
    return centre + (rr * np.cos(a))[:, None] * u + (rr * np.sin(a))[:, None] * w


def _nearest(targets: FloatArray, reach: FloatArray) -> IntArray:
    """Index (n,) of the nearest row of ``reach`` to each target, in chunks."""
    n = targets.shape[0]
    near = np.empty(n, dtype=np.int64)
    for s in range(0, n, _NEAREST_CHUNK):
        t = targets[s : s + _NEAREST_CHUNK]
        near[s : s + _NEAREST_CHUNK] = np.argmin(
            ((t[:, None, :] - reach[None, :, :]) ** 2).sum(axis=2), axis=1
        )
    return near

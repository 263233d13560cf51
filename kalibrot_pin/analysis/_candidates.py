"""The candidate pool of a campaign plan: configurations the robot can safely be measured in.

A candidate respects the joint limits less a margin, keeps the marker inside the sensor's
working volume (a box, or a cone of line of sight) when one is given, and is free of
self-collision on the URDF's collision geometry (Pinocchio's collision API, the pairs of
adjacent links and those an SRDF disables removed). Free-space candidates are drawn
uniformly within the limits; the candidates of a fixed-point or plane-contact campaign are
reached by inverse kinematics (:func:`kalibrot_pin.data.reach_points`) from uniform starts.
Every rejection is counted by its reason.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.data import DEFAULT_PRISMATIC_RANGE, DEFAULT_REVOLUTE_RANGE, reach_points
from kalibrot_pin.exceptions import PlanningError, URDFError
from kalibrot_pin.model import DHModel, chain_pass

if TYPE_CHECKING:  # pragma: no cover
    from kalibrot_pin.urdf import URDFChain

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

logger = logging.getLogger("kalibrot_pin.analysis")

REJECT_LIMITS = "beyond the joint limits (less the margin)"
REJECT_IK = "marker not brought to the target (inverse kinematics)"
REJECT_VOLUME = "marker outside the working volume"
REJECT_COLLISION = "self-collision"
MAX_DRAW_FACTOR = 30
"""Free-space candidates are drawn in rounds until the pool is full or this many times its
size were drawn (then the pool is what was found)."""
IK_REACHED = 1e-8
"""Distance [m] below which inverse kinematics put the marker at its target."""


# --------------------------------------------------------------------------- volume
@dataclass(frozen=True)
class WorkingVolume:
    """Where the marker may be: a sensor's working volume or line of sight (world frame).

    The world frame is the model's (the URDF root link). Build it with :meth:`box` or
    :meth:`cone`.

    Attributes:
        kind: ``"box"`` or ``"cone"``.
        lower, upper: The box's corners (3,) [m].
        apex: The cone's apex (the sensor) (3,) [m].
        axis: The cone's unit axis (its line of sight) (3,).
        half_angle: The cone's half opening angle [rad].
        near, far: Distances from the apex along which the cone is cut [m].
    """

    kind: str
    lower: FloatArray = field(default_factory=lambda: np.full(3, -np.inf))
    upper: FloatArray = field(default_factory=lambda: np.full(3, np.inf))
    apex: FloatArray = field(default_factory=lambda: np.zeros(3))
    axis: FloatArray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    half_angle: float = math.pi
    near: float = 0.0
    far: float = math.inf

    @classmethod
    def box(cls, lower: ArrayLike, upper: ArrayLike) -> WorkingVolume:
        """An axis-aligned box ``lower <= p <= upper`` (3,) [m] in the world frame."""
        lo = _vector(lower, "box lower corner")
        hi = _vector(upper, "box upper corner")
        if np.any(lo >= hi):
            raise PlanningError(
                f"working volume box: lower corner {lo.tolist()} is not below the upper "
                f"corner {hi.tolist()} on every axis"
            )
        return cls("box", lower=lo, upper=hi)

    @classmethod
    def cone(
        cls,
        apex: ArrayLike,
        axis: ArrayLike,
        half_angle: float,
        far: float = math.inf,
        near: float = 0.0,
    ) -> WorkingVolume:
        """A cone of line of sight from ``apex`` (3,) [m] along ``axis`` (3,).

        ``half_angle`` [rad] in (0, pi/2]; points between ``near`` and ``far`` [m] from the
        apex (measured along the axis).
        """
        a = _vector(apex, "cone apex")
        d = _vector(axis, "cone axis")
        norm = float(np.linalg.norm(d))
        if norm == 0:
            raise PlanningError("working volume cone: the axis is zero")
        if not (0 < half_angle <= math.pi / 2):
            raise PlanningError(
                f"working volume cone: half angle {half_angle!r} rad is not in (0, pi/2]"
            )
        if not (0 <= near < far):
            raise PlanningError(f"working volume cone: expected 0 <= near < far, got {near}, {far}")
        return cls("cone", apex=a, axis=d / norm, half_angle=float(half_angle), near=near, far=far)

    def contains(self, points: ArrayLike) -> BoolArray:
        """Which of the points (M, 3) [m] are inside."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        if self.kind == "box":
            return np.all((p >= self.lower) & (p <= self.upper), axis=1)
        v = p - self.apex
        along = v @ self.axis
        dist = np.linalg.norm(v, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = np.where(dist > 0, along / np.where(dist > 0, dist, 1.0), 1.0)
        return (cos >= math.cos(self.half_angle)) & (along >= self.near) & (along <= self.far)

    def describe(self) -> str:
        """One line for the plan's notes."""
        if self.kind == "box":
            return f"box {self.lower.tolist()} .. {self.upper.tolist()} m"
        return (
            f"cone from {self.apex.tolist()} m along {np.round(self.axis, 6).tolist()}, half angle "
            f"{math.degrees(self.half_angle):.4g} deg, {self.near:.4g} .. {self.far:.4g} m"
        )


def _vector(value: ArrayLike, what: str) -> FloatArray:
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as err:
        raise PlanningError(f"working volume: {what} must be 3 numbers, got {value!r}") from err
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise PlanningError(f"working volume: {what} must be 3 finite numbers, got {value!r}")
    return v


# --------------------------------------------------------------------------- limits
def planning_limits(model: DHModel, margin: float) -> FloatArray:
    """Joint ranges (n, 2) a plan may use: the limits, each side moved in by ``margin``.

    ``margin`` is a fraction of each joint's range (0.02: 2 % of the range off each limit).
    Infinite limits get the defaults of :func:`kalibrot_pin.data.random_configurations`
    (revolute [-pi, pi] rad, prismatic [0, 0.5] m); a continuous joint (a revolute joint
    without limits) keeps its whole turn, without margin.
    """
    if not (math.isfinite(margin) and 0 <= margin < 0.5):
        raise PlanningError(
            f"margin: expected a fraction of the joint range in [0, 0.5), got {margin!r}"
        )
    default = np.array(
        [DEFAULT_PRISMATIC_RANGE if p else DEFAULT_REVOLUTE_RANGE for p in model.is_prismatic]
    )
    lim = default if model.joint_limits is None else np.array(model.joint_limits, dtype=float)
    lim = np.where(np.isfinite(lim), lim, default)
    span = np.where(continuous_joints(model), 0.0, lim[:, 1] - lim[:, 0])
    return np.column_stack([lim[:, 0] + margin * span, lim[:, 1] - margin * span])


def continuous_joints(model: DHModel) -> BoolArray:
    """Revolute joints without finite limits (their angles wrap)."""
    if model.joint_limits is None:
        return np.array([not p for p in model.is_prismatic])
    lim = np.asarray(model.joint_limits, dtype=float)
    return np.array([not p for p in model.is_prismatic]) & ~np.all(np.isfinite(lim), axis=1)


def within(q: FloatArray, limits: FloatArray) -> BoolArray:
    """Which configurations (M, n) are within the ranges (n, 2)."""
    return np.all((q >= limits[:, 0]) & (q <= limits[:, 1]), axis=1)


def marker_positions(model: DHModel, q: FloatArray, marker: FloatArray) -> FloatArray:
    """World positions (M, 3) [m] of the marker (3,) in the tool frame."""
    cp = chain_pass(model, q, jacobian=False, points=marker[None, :])
    return np.ascontiguousarray(cp.points[0].T)


# --------------------------------------------------------------------------- self-collision
class SelfCollision:
    """Self-collision of a URDF robot on its collision geometry (Pinocchio, coal).

    All pairs of collision objects, less those on the same or adjacent joints and those
    an SRDF disables (given, or found as ``../srdf/<name>.srdf`` next to the URDF). The
    joints off the chain sit at Pinocchio's neutral value (as everywhere in the package).

    Attributes:
        available: Whether there is collision geometry to check.
        note: One line saying what is checked (or why nothing is).
        n_pairs: Number of collision pairs checked.
        srdf: The SRDF used, or None.
    """

    def __init__(self, chain: URDFChain | None, srdf: str | Path | None = None) -> None:
        self.chain = chain
        self.srdf: Path | None = None
        self.n_pairs = 0
        self._pool: Any = None
        self.available = False
        if chain is None:
            self.note = (
                "no URDF (a bare DH model): no collision geometry; only the joint limits apply"
            )
            return
        import pinocchio as pin

        pm = chain.pinocchio_model()
        gm = chain.pinocchio_geometry(pm, "collision")
        if gm.ngeoms == 0:
            self.note = (
                f"{chain.source} has no collision geometry: self-collision is not checked, only "
                "the joint limits apply"
            )
            return
        gm.addAllCollisionPairs()
        _remove_adjacent_pairs(pm, gm)
        path = _remove_srdf_pairs(chain, pm, gm, srdf)
        self.srdf = path
        self.n_pairs = len(gm.collisionPairs)
        self._model = pm
        self._geometry = gm
        self._pool = pin.GeometryPool(pm, gm, 1)
        self.available = self.n_pairs > 0
        names = f"{gm.ngeoms} collision objects, {self.n_pairs} pairs checked"
        why = "adjacent links" + (f" and the SRDF {path.name}" if path is not None else "")
        self.note = f"self-collision checked on {names} (pairs of {why} left out)"
        if not self.available:
            self.note = f"{chain.source}: every collision pair is disabled ({why}); only the joint limits apply"

    def colliding(self, q: ArrayLike) -> BoolArray:
        """Which configurations (M, n) of the chain are in self-collision (one C++ batch)."""
        qq = np.atleast_2d(np.asarray(q, dtype=float))
        if not self.available or qq.shape[0] == 0:
            return np.zeros(qq.shape[0], dtype=bool)
        import pinocchio as pin

        assert self.chain is not None
        Q = np.asfortranarray(self.chain.pinocchio_configuration(qq).T)
        out = pin.computeCollisionsInParallel(1, self._pool, Q, True, False)
        return np.asarray(out, dtype=bool).reshape(-1)


def _remove_adjacent_pairs(pm: Any, gm: Any) -> None:
    """Remove the pairs of objects on the same or adjacent joints from the geometry ``gm``."""
    import pinocchio as pin

    # copies: the pairs Pinocchio hands out are references into a vector that shrinks
    adjacent = [
        (int(cp.first), int(cp.second))
        for cp in gm.collisionPairs
        if _adjacent(
            pm,
            gm.geometryObjects[cp.first].parentJoint,
            gm.geometryObjects[cp.second].parentJoint,
        )  # fmt: skip
    ]
    for a, b in adjacent:
        gm.removeCollisionPair(pin.CollisionPair(a, b))


def _remove_srdf_pairs(chain: URDFChain, pm: Any, gm: Any, srdf: str | Path | None) -> Path | None:
    """Remove the pairs an SRDF disables (given, or the robot's own); the SRDF used.

    Raises:
        PlanningError: The given SRDF does not exist.
        URDFError: The SRDF cannot be read.
    """
    import pinocchio as pin

    if srdf is not None and not Path(srdf).is_file():
        raise PlanningError(f"SRDF file not found: {srdf}")
    path = Path(srdf) if srdf is not None else _find_srdf(chain)
    if path is not None:
        try:
            pin.removeCollisionPairs(pm, gm, str(path))
        except (RuntimeError, ValueError) as err:
            raise URDFError(f"{path}: cannot read the SRDF: {err}") from err
    return path


def _adjacent(pm: Any, a: int, b: int) -> bool:
    return bool(a == b or pm.parents[a] == b or pm.parents[b] == a)


def _find_srdf(chain: URDFChain) -> Path | None:
    if chain.urdf_path is None:
        return None
    stem = chain.urdf_path.stem
    folder = chain.urdf_path.parent.parent / "srdf"
    for name in dict.fromkeys((stem, stem.removesuffix("_robot"))):
        p = folder / f"{name}.srdf"
        if p.is_file():
            return p
    return None


# --------------------------------------------------------------------------- pools
@dataclass(frozen=True, eq=False)
class CandidatePool:
    """Configurations a plan may choose from, and why others were rejected.

    Attributes:
        q: Candidates (M, n) [rad or m].
        labels: Per candidate, the fixed point or plane it touches (``""``: free space).
        drawn: Configurations tried.
        rejected: Reason -> number of configurations rejected for it (first reason only).
    """

    q: FloatArray
    labels: tuple[str, ...]
    drawn: int
    rejected: dict[str, int]

    @property
    def size(self) -> int:
        """Number of candidates M."""
        return int(self.q.shape[0])

    def counts(self) -> dict[str, int]:
        """``drawn``, ``kept`` and the rejections, for the plan."""
        return {"drawn": self.drawn, "kept": self.size, **self.rejected}


def _reject(rejected: dict[str, int], reason: str, mask: BoolArray) -> None:
    n = int(np.count_nonzero(mask))
    if n:
        rejected[reason] = rejected.get(reason, 0) + n


def free_pool(
    model: DHModel,
    size: int,
    limits: FloatArray,
    rng: np.random.Generator,
    *,
    marker: FloatArray,
    volume: WorkingVolume | None,
    collision: SelfCollision,
) -> CandidatePool:
    """Uniform configurations within ``limits`` (n, 2), marker in ``volume``, no self-collision.

    Raises:
        PlanningError: Not one configuration qualifies.
    """
    found: list[FloatArray] = []
    n_found = drawn = 0
    rejected: dict[str, int] = {}
    while n_found < size and drawn < MAX_DRAW_FACTOR * size:
        batch = max(64, int(1.25 * (size - n_found)) + 16)
        q = limits[:, 0] + rng.random((batch, limits.shape[0])) * (limits[:, 1] - limits[:, 0])
        drawn += batch
        keep = np.ones(batch, dtype=bool)
        if volume is not None:
            inside = volume.contains(marker_positions(model, q, marker))
            keep &= inside
        hit = np.zeros(batch, dtype=bool)
        hit[keep] = collision.colliding(q[keep])
        keep &= ~hit
        # count the draws up to the one that fills the pool (the rest are not used)
        last = np.flatnonzero(np.cumsum(keep) == size - n_found)
        used = int(last[0]) + 1 if last.size else batch
        drawn += used - batch
        if volume is not None:
            _reject(rejected, REJECT_VOLUME, ~inside[:used])
        _reject(rejected, REJECT_COLLISION, hit[:used])
        found.append(q[:used][keep[:used]])
        n_found += int(np.count_nonzero(keep[:used]))
    q = np.vstack(found)[:size] if found else np.zeros((0, limits.shape[0]))
    if q.shape[0] == 0:
        raise PlanningError(
            f"no candidate configuration found in {drawn} draws within the joint limits: "
            + ", ".join(f"{n} {why}" for why, n in rejected.items())
            + "; widen the working volume or reduce the margin"
        )
    return CandidatePool(q, ("",) * q.shape[0], drawn, rejected)


def target_pool(
    model: DHModel,
    targets: FloatArray,
    labels: Sequence[str],
    starts: FloatArray,
    limits: FloatArray,
    *,
    marker: FloatArray,
    collision: SelfCollision,
) -> CandidatePool:
    """Configurations that put the marker at ``targets`` (M, 3) [m], from ``starts`` (M, n).

    Inverse kinematics from each start; kept when it reaches its target, within
    ``limits`` (revolute angles taken modulo a turn) and free of self-collision.
    """
    q, _ = reach_points(model, starts, targets, marker=marker)
    # a revolute joint's angle is taken modulo a turn, as close to its range's middle as can be
    rev = ~np.asarray(model.is_prismatic, dtype=bool)
    mid = 0.5 * (limits[rev, 0] + limits[rev, 1])
    q[:, rev] -= 2 * np.pi * np.round((q[:, rev] - mid) / (2 * np.pi))
    rejected: dict[str, int] = {}
    err = np.linalg.norm(marker_positions(model, q, marker) - targets, axis=1)
    keep = np.isfinite(err) & (err < IK_REACHED)
    _reject(rejected, REJECT_IK, ~keep)
    inside = within(q, limits)
    _reject(rejected, REJECT_LIMITS, keep & ~inside)
    keep &= inside
    hit = np.zeros(q.shape[0], dtype=bool)
    hit[keep] = collision.colliding(q[keep])
    _reject(rejected, REJECT_COLLISION, hit)
    keep &= ~hit
    lab = tuple(str(s) for s, k in zip(labels, keep, strict=True) if k)
    return CandidatePool(q[keep], lab, int(q.shape[0]), rejected)


def merge(pools: Sequence[CandidatePool]) -> CandidatePool:
    """One pool of several (their candidates in order, their counts added)."""
    rejected: dict[str, int] = {}
    for p in pools:
        for k, v in p.rejected.items():
            rejected[k] = rejected.get(k, 0) + v
    n = pools[0].q.shape[1]
    q = np.vstack([p.q for p in pools]) if pools else np.zeros((0, n))
    labels = tuple(s for p in pools for s in p.labels)
    return CandidatePool(q, labels, sum(p.drawn for p in pools), rejected)


__all__ = [
    "MAX_DRAW_FACTOR",
    "CandidatePool",
    "SelfCollision",
    "WorkingVolume",
    "free_pool",
    "planning_limits",
    "target_pool",
]

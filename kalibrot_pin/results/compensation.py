"""Compensated commands: the joint values that put the real arm where the user wants it.

A calibration says where the real arm goes for a command ``q``: its calibrated geometry
(``model``: DH table, base and tool) at the angles it sees, ``theta = q + c * tau(q)`` with
joint compliance (``c`` [rad/(N m), m/N], ``tau`` the gravity torques of the inertial model at
the command, see ``docs/solvers.md``), else ``theta = q``. :func:`compensate` inverts it:

* **configurations** ``q_d`` (M, n), as the user's controller understands them, that is on the
  **nominal** model (the DH parameters the calibration started from: RESULT.json
  ``parameters[*].initial``): the target tool pose is ``T = FK_nominal(q_d)``;
* or **tool poses** ``T`` (M, 4, 4) in the model's world frame (the URDF root link).

It finds the commands ``q_c`` with ``FK_calibrated(q_c + c * tau(q_c)) = T``: Gauss-Newton on
the 6-D pose error ``e = (p - p_T [m], log(R_T^T R) [rad])`` (3-D, the position only, with
``positions_only``), vectorised over every row (one numpy pass over all the rows still moving
per iteration, a backtracking line search on ``|e|^2``), within the joint limits (the commands
are clipped to them). The step is ``dq = J^+ (-e) + (I - J^+ J) (q_ref - q)``: for a 6-joint arm
the Newton step; for a redundant arm (7 joints) the command is the **minimum-norm correction**
from the reference ``q_ref`` (``q_d``, or the seed of a pose): the null space stays where the
user put it. The torques are held during a solve and recomputed at its commands (Pinocchio,
row by row, once per round, not per iteration) until the deflections change by less than
:data:`DEFLECTION_TOLERANCE`: a few rounds, since ``c * dtau/dq`` is about 1e-3.

The predicted residual of each row (the calibrated model's pose at its command against the
target) is what the model promises, not the arm's accuracy, which is the calibration's own
(its held-out errors). A row whose residual stays above the tolerance (a pose out of reach,
a singular configuration, a joint limit in the way) keeps its closest command, is flagged
(``converged`` False, with the reason) and is named in a
:class:`~kalibrot_pin.exceptions.DataWarning`: never silently wrong.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import DataWarning, ProblemError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import (
    DHModel,
    as_configurations,
    chain_pass,
    forward_kinematics,
    orientation_rows,
    split_table,
)
from kalibrot_pin.results.result import CalibrationResult
from kalibrot_pin.results.result_file import MAX_ANGLE, MAX_LENGTH, Fields, SavedResult, kind_of

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

COMPENSATION_TOLERANCE = 1e-9
"""A row is reached when its predicted position error is at most this [m] and its rotation
error at most this [rad]."""
MAX_ITERATIONS = 100
"""Gauss-Newton iterations per row and round at most."""
MAX_ROUNDS = 10
"""Rounds of torque updates at most (joint compliance)."""
DEFLECTION_TOLERANCE = 1e-13
"""[rad, m] The torques are recomputed until no deflection ``c * tau`` changes by more."""
STEP_TOLERANCE = 1e-12
"""[rad, m] A reached row stops when its next step is smaller than this."""
MAX_STEP = 0.5
"""[rad, m] Largest change of a joint in one iteration (longer steps are shortened)."""
LINE_SEARCH = 30
"""Halvings of a step before a row is stalled."""
SINGULAR_RATIO = 1e-6
"""A row whose Jacobian's smallest to largest singular value is below this is singular."""
LIMIT_GAP = 1e-12
"""[rad, m] A command this close to a joint limit is at it."""
PIVOT_RCOND = 1e-10
"""Relative cut-off of the singular values in the pseudo-inverse of the Jacobian."""
DAMPING_ZONE = 1e-2
"""A Jacobian whose smallest singular value is below this fraction of its largest is damped."""
DAMPING = 1e-3
"""The damping there, at most this fraction of the largest singular value."""
POSE_COLUMNS = ("x", "y", "z", "qx", "qy", "qz", "qw")
"""The columns of a table of poses: position [m], quaternion (x, y, z, w)."""
QUATERNION_TOLERANCE = 1e-3
"""A pose's quaternion whose norm is further than this from 1 is refused."""
ROTATION_TOLERANCE = 1e-6
"""A pose's rotation block further than this from orthonormal is refused."""


@dataclass(frozen=True, eq=False)
class Compensation:
    """The compensated commands of M targets (immutable; arrays read-only).

    Attributes:
        commands: The commands ``q_c`` (M, n) [rad, m for prismatic joints], in the order
            of ``joint_names``.
        reference: The configurations the commands start from and stay closest to (M, n)
            [rad, m]: the desired ``q_d``, or the seeds of the poses.
        targets: The target tool poses ``T_world_tool`` (M, 4, 4) [m] in the model's world
            frame (``FK_nominal(q_d)``, or the poses given).
        position_error: Predicted distance (M,) [m] of the calibrated tool origin from the
            target's at the command (deflection included).
        rotation_error: Predicted rotation angle (M,) [rad] between the calibrated tool
            frame and the target's.
        converged: Per row (M,) whether both errors are within the tolerance (the position
            alone with ``positions_only``).
        reasons: Per row why it was not reached: ``""`` (reached), ``"joint limit"``,
            ``"singular"`` or ``"unreachable"`` (out of reach, or no descent from the seed).
        iterations: Gauss-Newton iterations per row (M,), over every round.
        deflection: The deflections ``c * tau(q_c)`` (M, n) [rad, m] at the commands (zeros
            without compliance).
        joint_names: The chain's joints.
        rounds: Rounds of torque updates (1 without compliance).
    """

    commands: FloatArray
    reference: FloatArray
    targets: FloatArray
    position_error: FloatArray
    rotation_error: FloatArray
    converged: BoolArray
    reasons: tuple[str, ...]
    iterations: NDArray[np.int64]
    deflection: FloatArray
    joint_names: tuple[str, ...]
    rounds: int = 1

    @property
    def correction(self) -> FloatArray:
        """``commands - reference`` (M, n) [rad, m]: what the compensation changes."""
        return self.commands - self.reference

    @property
    def n_rows(self) -> int:
        """Number of targets M."""
        return int(self.commands.shape[0])


@dataclass(frozen=True, eq=False)
class _Arm:
    """What a calibration says of the arm: calibrated and nominal models, compliance."""

    model: DHModel
    nominal: DHModel
    compliance: FloatArray | None
    gravity: Any

    def deflection(self, q: FloatArray) -> FloatArray:
        """``c * tau(q)`` (M, n) [rad, m]: zeros without compliance."""
        if self.compliance is None:
            return np.zeros_like(q)
        return _torques(self.gravity, self.model.joint_names, q) * self.compliance


# --------------------------------------------------------------------------- the arm
def _arm_of(result: Any) -> _Arm:
    """The arm of a :class:`SavedResult` or a :class:`CalibrationResult`."""
    if isinstance(result, SavedResult):
        return _saved_arm(result)
    if isinstance(result, CalibrationResult):
        return _result_arm(result)
    raise ProblemError(
        "`result` must be a SavedResult (kalibrot_pin.results.read_result) or a "
        f"CalibrationResult (kalibrot_pin.calibrate), got {type(result).__name__}"
    )


def _saved_arm(saved: SavedResult) -> _Arm:
    """RESULT.json: its model, the nominal one from ``parameters``, the compliances."""
    f = Fields(saved.path)
    rows = f.get(saved.payload, "parameters", "parameters")
    if not isinstance(rows, list) or not rows:
        raise f.fail("parameters", f"expected the parameter table, got {kind_of(rows)}")
    initial = {}
    for i, row in enumerate(rows):
        name = f.string(f.get(row, "name", f"parameters[{i}].name"), f"parameters[{i}].name")
        key = f"parameters[{i}].initial"
        bound = MAX_ANGLE if name.endswith(("_rx", "_ry", "_rz")) else MAX_LENGTH
        initial[name] = f.number(f.get(row, "initial", key), key, bound)
    c = None
    if saved.compliance:
        c = np.array([saved.compliance[j] for j in saved.model.joint_names], dtype=float)
    return _Arm(
        saved.model, _nominal(saved.model, initial), c, saved.gravity() if c is not None else None
    )


def _result_arm(result: CalibrationResult) -> _Arm:
    """A calibration's model, the nominal one from its parameter table, its compliances."""
    from kalibrot_pin.problem import COMPLIANCE_BLOCK

    initial = {p.name: float(p.initial) for p in result.parameters}
    c = gravity = None
    if COMPLIANCE_BLOCK in result.problem.layout:
        c = np.asarray(result.state.values[COMPLIANCE_BLOCK], dtype=float).copy()
        gravity = result.problem.options.gravity
    return _Arm(result.model, _nominal(result.model, initial), c, gravity)


def _nominal(model: DHModel, initial: Mapping[str, float]) -> DHModel:
    """``model`` with the calibration's initial (nominal) values of its parameters.

    DH parameters by name (``d1``, ``theta1``, ...), base and tool by their coordinates
    (``base_x .. base_rz``: translation [m] and rotation vector [rad]); a parameter the
    table does not hold was not part of the calibration: its value is the model's.
    """
    names = model.parameter_names
    vector = np.array([initial.get(n, v) for n, v in zip(names, model.vector, strict=True)])
    return model.replace(
        params=vector.reshape(model.n_joints, 4),
        base=_nominal_pose(model.base, initial, "base"),
        tool=_nominal_pose(model.tool, initial, "tool"),
    )


def _nominal_pose(T: FloatArray, initial: Mapping[str, float], prefix: str) -> FloatArray:
    """The pose of the coordinates ``<prefix>_x .. <prefix>_rz`` (the model's where absent)."""
    axes = ("x", "y", "z", "rx", "ry", "rz")
    if not any(f"{prefix}_{a}" in initial for a in axes):
        return T
    now = np.concatenate([T[:3, 3], se3.log3(T[:3, :3])])
    c = [initial.get(f"{prefix}_{a}", float(v)) for a, v in zip(axes, now, strict=True)]
    return se3.transform(se3.exp3(np.array(c[3:])), np.array(c[:3]))


def _torques(gravity: Any, joints: tuple[str, ...], q: FloatArray) -> FloatArray:
    """The gravity torques (M, n) [N m, N] of the chain's joints at ``q`` (M, n)."""
    names = list(gravity.joint_names)
    missing = [j for j in joints if j not in names]
    if missing:
        raise ProblemError(f"the inertial model has no joint(s) {missing} of the chain")
    order = [names.index(j) for j in joints]
    full = np.zeros((q.shape[0], len(names)))
    full[:, order] = q
    tau = np.asarray(gravity.torques(full), dtype=float)[:, order]
    if tau.shape != q.shape or not np.all(np.isfinite(tau)):
        raise ProblemError(
            f"the joint torques of the inertial model ({getattr(gravity, 'source', '?')}) are "
            f"not finite numbers of shape {q.shape}"
        )
    return tau


# --------------------------------------------------------------------------- the inputs
def _limits(arm: _Arm, limits: ArrayLike | None) -> FloatArray | None:
    """The joint limits (n, 2) [rad, m]: given, or the model's own, or None."""
    if limits is None:
        own = arm.model.joint_limits
        return None if own is None else np.asarray(own, dtype=float)
    n = arm.model.n_joints
    try:
        lim = np.array(limits, dtype=float)
    except (TypeError, ValueError) as err:
        raise ProblemError(f"`limits` must be numbers (n, 2) [rad, m]: {err}") from None
    if lim.shape != (n, 2) or np.any(np.isnan(lim)) or np.any(lim[:, 0] > lim[:, 1]):
        raise ProblemError(
            f"`limits` must be ({n}, 2) lower and upper joint limits [rad, m], lower <= "
            f"upper, got {np.array2string(lim, threshold=20)}"
        )
    return lim


def _target_poses(poses: Any) -> FloatArray:
    """Target poses (M, 4, 4) of (M, 4, 4) transforms, (M, 7) ``x,y,z,qx,qy,qz,qw`` or a table."""
    try:
        arr = np.array(_pose_table(poses), dtype=float)
    except (TypeError, ValueError) as err:
        raise ProblemError(f"`poses` must be numeric: {err}") from None
    if arr.ndim == 2 and arr.shape[1] == 7:
        return _poses_from_rows(arr)
    if arr.shape == (4, 4):
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ProblemError(
            f"`poses` must be (M, 4, 4) transforms or (M, 7) rows x,y,z,qx,qy,qz,qw, got shape "
            f"{arr.shape}"
        )
    _check_transforms(arr)
    return arr


def _pose_table(poses: Any) -> Any:
    """The values (M, 7) of a table of poses by its column names; anything else unchanged."""
    table = split_table(poses)
    if table is None:
        return poses
    values, names = table
    if names is None:
        return values
    missing = [c for c in POSE_COLUMNS if c not in names]
    if missing:
        raise ProblemError(
            f"`poses`: the table's columns {names} lack {missing}; expected x,y,z,qx,qy,qz,qw"
        )
    return values[:, [names.index(c) for c in POSE_COLUMNS]]


def _poses_from_rows(arr: FloatArray) -> FloatArray:
    """(M, 7) rows ``x,y,z,qx,qy,qz,qw`` [m] -> (M, 4, 4); quaternions of unit norm."""
    if not np.all(np.isfinite(arr)):
        r = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise ProblemError(f"`poses` row {r}: a value is not finite")
    norm = np.linalg.norm(arr[:, 3:], axis=1)
    bad = np.abs(norm - 1.0) > QUATERNION_TOLERANCE
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise ProblemError(
            f"`poses` row {r}: the quaternion qx,qy,qz,qw has norm {norm[r]:.6g}; expected a "
            f"unit quaternion (|norm - 1| <= {QUATERNION_TOLERANCE:g})"
        )
    T = np.zeros((arr.shape[0], 4, 4))
    T[:, :3, :3] = se3.matrix_from_quat(arr[:, 3:] / norm[:, None])
    T[:, :3, 3] = arr[:, :3]
    T[:, 3, 3] = 1.0
    return T


def _check_transforms(T: FloatArray) -> None:
    """Refuse a target that is not a finite proper rigid transform."""
    R = T[:, :3, :3]
    off = np.abs(np.einsum("mji,mjk->mik", R, R) - np.eye(3)).max(axis=(1, 2))
    bad = ~np.all(np.isfinite(T), axis=(1, 2))
    bad |= (off > ROTATION_TOLERANCE) | (np.linalg.det(R) < 0)
    bad |= np.abs(T[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) > 1e-12
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise ProblemError(
            f"`poses` row {r}: not a rigid transform (finite, rotation orthonormal to "
            f"{ROTATION_TOLERANCE:g} with determinant +1, last row 0 0 0 1)"
        )


def _references(arm: _Arm, q: Any, poses: Any, seed: Any) -> tuple[FloatArray, FloatArray]:
    """(reference configurations (M, n), target poses (M, 4, 4)) of the inputs."""
    if (q is None) == (poses is None):
        raise ProblemError("give the targets: either `q` (configurations) or `poses`, not both")
    if q is not None:
        if seed is not None:
            raise ProblemError("`seed` is for `poses`: configurations start at themselves")
        ref = as_configurations(arm.nominal, q, "q")
        return ref, forward_kinematics(arm.nominal, ref).transforms()
    targets = _target_poses(poses)
    M = targets.shape[0]
    start = arm.nominal.neutral_configuration() if seed is None else seed
    ref = as_configurations(arm.nominal, start, "seed")
    if ref.shape[0] == 1:
        ref = np.repeat(ref, M, axis=0)
    if ref.shape[0] != M:
        raise ProblemError(f"`seed` has {ref.shape[0]} rows for {M} poses; give one or {M}")
    return ref, targets


# --------------------------------------------------------------------------- the solver
@dataclass(frozen=True)
class _Goal:
    """The targets and how close to get (the rows of one solve)."""

    position: FloatArray  # (M, 3) [m]
    rotation: FloatArray  # (M, 3, 3)
    reference: FloatArray  # (M, n)
    deflection: FloatArray  # (M, n) held during a solve
    positions_only: bool
    tolerance: float

    def rows(self, idx: NDArray[np.int64]) -> _Goal:
        """The goal of the rows ``idx``."""
        return _Goal(
            self.position[idx], self.rotation[idx], self.reference[idx], self.deflection[idx],
            self.positions_only, self.tolerance,
        )  # fmt: skip


def _errors(
    model: DHModel, goal: _Goal, q: FloatArray, jacobian: bool
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray | None]:
    """Pose errors at the commands ``q`` (M, n): (e (M, R), |dp| (M,), angle (M,), J or None).

    ``e = (p - p_T, log(R_T^T R))`` [m, rad] (``R = 3`` with positions only) at the deflected
    angles ``q + deflection``; ``J`` (M, R, n): its derivative with respect to ``q``.
    """
    cp = chain_pass(model, q + goal.deflection, jacobian=jacobian, angular=True)
    dp = cp.position.T - goal.position
    R = np.moveaxis(cp.rotation, -1, 0)
    r = se3.log3(np.einsum("mji,mjk->mik", goal.rotation, R))
    e = dp if goal.positions_only else np.concatenate([dp, r], axis=1)
    J = None
    if jacobian:
        assert cp.jacobian_points is not None and cp.jacobian_angular is not None
        cols = [model.parameter_names.index(n) for n in model.joint_offset_names]
        rows = cp.jacobian_points[cols, 0:3]  # (n, 3, M)
        if not goal.positions_only:
            rot = orientation_rows(cp.jacobian_angular[cols], cp.rotation, "log", goal.rotation)
            rows = np.concatenate([rows, rot], axis=1)
        J = np.ascontiguousarray(np.moveaxis(rows, (0, 1, 2), (2, 1, 0)))
    return e, np.linalg.norm(dp, axis=1), np.linalg.norm(r, axis=1), J


def _within(goal: _Goal, dp: FloatArray, angle: FloatArray) -> BoolArray:
    """Rows whose errors are within the tolerance."""
    ok = dp <= goal.tolerance
    return ok if goal.positions_only else ok & (angle <= goal.tolerance)


def _direction(J: FloatArray, e: FloatArray, q: FloatArray, ref: FloatArray) -> FloatArray:
    """``J^+ (-e) + (I - J^+ J) (ref - q)`` (M, n), each row at most :data:`MAX_STEP` long.

    ``J^+`` is damped near a singularity (``s_min < DAMPING_ZONE s_max``: the singular-value
    filter ``s / (s^2 + lambda^2)``, ``lambda`` up to ``DAMPING s_max``), which keeps the
    step finite where the arm loses a direction; the null-space projector is not damped.
    """
    U, s, Vt = np.linalg.svd(J, full_matrices=False)  # (M, R, k), (M, k), (M, k, n)
    top = np.maximum(s[:, :1], 1e-300)
    zone = DAMPING_ZONE * top[:, 0]
    low = s[:, -1]
    lam2 = np.where(low < zone, (DAMPING * top[:, 0]) ** 2 * (1.0 - (low / zone) ** 2), 0.0)
    filt = np.where(s > PIVOT_RCOND * top, s / (s * s + lam2[:, None]), 0.0)
    coef = filt * np.einsum("mrk,mr->mk", U, -e)
    dq = np.einsum("mkn,mk->mn", Vt, coef)
    null = ref - q
    keep = (s > PIVOT_RCOND * top).astype(float)
    null = null - np.einsum("mkn,mk->mn", Vt, keep * np.einsum("mkn,mn->mk", Vt, null))
    dq = dq + null
    size = np.abs(dq).max(axis=1)
    scale = np.where(size > MAX_STEP, MAX_STEP / np.maximum(size, 1e-300), 1.0)
    return dq * scale[:, None]


def _clip(q: FloatArray, limits: FloatArray | None) -> FloatArray:
    """``q`` (M, n) within the joint limits (n, 2), or unchanged without limits."""
    return q if limits is None else np.clip(q, limits[:, 0], limits[:, 1])


def _line_search(
    model: DHModel, goal: _Goal, q: FloatArray, dq: FloatArray, cost: FloatArray, limits: Any
) -> tuple[FloatArray, BoolArray]:
    """(the new commands, the rows that moved): halve each row's step until it helps.

    A step helps when it decreases ``|e|^2`` (Armijo, 1e-4), or ends within the tolerance.
    """
    q = q.copy()
    moved = np.zeros(q.shape[0], dtype=bool)
    t = np.ones(q.shape[0])
    todo = np.arange(q.shape[0])
    for _ in range(LINE_SEARCH):
        trial = _clip(q[todo] + t[todo, None] * dq[todo], limits)
        e, dp, angle, _ = _errors(model, goal.rows(todo), trial, jacobian=False)
        new = np.einsum("mr,mr->m", e, e)
        ok = (new <= cost[todo] * (1.0 - 1e-4 * t[todo])) | _within(goal.rows(todo), dp, angle)
        q[todo[ok]] = trial[ok]
        moved[todo[ok]] = True
        todo = todo[~ok]
        if not todo.size:
            break
        t[todo] *= 0.5
    return q, moved


def _solve(
    model: DHModel, goal: _Goal, q: FloatArray, limits: Any, max_iterations: int
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Gauss-Newton over every row at once (the torques held): (commands, iterations)."""
    q = _clip(q.copy(), limits)
    iterations = np.zeros(q.shape[0], dtype=np.int64)
    active = np.arange(q.shape[0])
    for _ in range(max_iterations):
        if not active.size:
            break
        sub = goal.rows(active)
        e, dp, angle, J = _errors(model, sub, q[active], jacobian=True)
        assert J is not None
        dq = _direction(J, e, q[active], sub.reference)
        small = np.abs(dq).max(axis=1) <= STEP_TOLERANCE
        finished = small.copy()  # reached, or stalled where no step is left
        go = active[~finished]
        if go.size:
            keep = ~finished
            cost = np.einsum("mr,mr->m", e[keep], e[keep])
            new, moved = _line_search(model, goal.rows(go), q[go], dq[keep], cost, limits)
            q[go] = new
            iterations[go] += 1
            stalled = ~moved
            finished[np.flatnonzero(keep)[stalled]] = True
        active = active[~finished]
    return q, iterations


def _reasons(model: DHModel, goal: _Goal, q: FloatArray, ok: BoolArray, limits: Any) -> list[str]:
    """Why each row was not reached: ``""``, joint limit, singular or unreachable."""
    out = [""] * q.shape[0]
    bad = np.flatnonzero(~ok)
    if not bad.size:
        return out
    _, _, _, J = _errors(model, goal.rows(bad), q[bad], jacobian=True)
    assert J is not None
    s = np.linalg.svd(J, compute_uv=False)  # (B, min(R, n)), descending
    singular = s[:, -1] < SINGULAR_RATIO * np.maximum(s[:, 0], 1e-300)
    at_limit = np.zeros(bad.size, dtype=bool)
    if limits is not None:
        gap = np.minimum(np.abs(q[bad] - limits[:, 0]), np.abs(q[bad] - limits[:, 1]))
        at_limit = np.any(gap <= LIMIT_GAP, axis=1)
    for k, r in enumerate(bad):
        out[r] = "joint limit" if at_limit[k] else "singular" if singular[k] else "unreachable"
    return out


def _frozen(*arrays: Any) -> None:
    for a in arrays:
        a.setflags(write=False)


def compensate(
    result: Any,
    q: Any = None,
    *,
    poses: Any = None,
    seed: Any = None,
    limits: ArrayLike | None = None,
    positions_only: bool = False,
    tolerance: float = COMPENSATION_TOLERANCE,
    max_iterations: int = MAX_ITERATIONS,
    warn: bool = True,
) -> Compensation:
    """The commands that put the calibrated, deflected arm on the targets.

    Give the targets as configurations ``q`` (the tool poses the nominal model reaches there)
    or as tool ``poses``; see the module's docstring for the method.

    Args:
        result: A :class:`~kalibrot_pin.results.SavedResult` (:func:`read_result` of a
            RESULT.json) or a :class:`~kalibrot_pin.results.CalibrationResult`.
        q: Desired configurations ``q_d`` (M, n) or (n,) [rad, m for prismatic joints], on
            the nominal model (what the user's controller understands); a table is read by
            its joint names.
        poses: Or target tool poses in the model's world frame (the URDF root link):
            (M, 4, 4) transforms [m], (M, 7) rows ``x, y, z [m], qx, qy, qz, qw``, or a table
            with these columns.
        seed: With ``poses``: the starting configurations (n,) or (M, n) [rad, m] (default:
            zero); the command of a redundant arm stays closest to it.
        limits: Joint limits (n, 2) [rad, m] the commands stay within (default: the
            calibrated model's own; RESULT.json records none, the command line reads them
            from the robot); a start outside them is moved inside.
        positions_only: Reach the tool positions alone (an arm of fewer than 6 joints).
        tolerance: A row is reached within this position [m] and rotation [rad] error.
        max_iterations: Gauss-Newton iterations per row and round at most.
        warn: Name the rows not reached in a :class:`~kalibrot_pin.exceptions.DataWarning`.

    Returns:
        A :class:`Compensation`: commands, predicted residuals, flags.

    Raises:
        ProblemError: Neither or both of ``q`` and ``poses``, bad shapes, a pose that is not
            rigid (or a quaternion not of unit norm), an inertial model that lacks a joint.
        DatasetError: Configurations that are not finite numbers of the chain's joints.
    """
    arm = _arm_of(result)
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ProblemError(f"`tolerance` must be a number > 0 [m, rad], got {tolerance!r}")
    if (
        isinstance(max_iterations, bool)
        or not isinstance(max_iterations, int)
        or max_iterations < 1
    ):
        raise ProblemError(f"`max_iterations` must be an integer >= 1, got {max_iterations!r}")
    lim = _limits(arm, limits)
    ref, targets = _references(arm, q, poses, seed)
    ref = _clip(ref, lim)
    goal = _Goal(
        targets[:, :3, 3], targets[:, :3, :3], ref, arm.deflection(ref), bool(positions_only),
        float(tolerance),
    )  # fmt: skip
    commands, iterations, rounds = _rounds(arm, goal, lim, max_iterations)
    deflection = arm.deflection(commands)
    final = _Goal(
        goal.position, goal.rotation, ref, deflection, goal.positions_only, goal.tolerance
    )
    _, dp, angle, _ = _errors(arm.model, final, commands, jacobian=False)
    ok = _within(final, dp, angle)
    reasons = _reasons(arm.model, final, commands, ok, lim)
    if warn and not ok.all():
        warnings.warn(_failure_text(reasons), DataWarning, stacklevel=2)
    _frozen(commands, ref, targets, dp, angle, ok, iterations, deflection)
    return Compensation(
        commands, ref, targets, dp, angle, ok, tuple(reasons), iterations, deflection,
        tuple(arm.model.joint_names), rounds,
    )  # fmt: skip


def _rounds(
    arm: _Arm, goal: _Goal, limits: Any, max_iterations: int
) -> tuple[FloatArray, NDArray[np.int64], int]:
    """Solve, recompute the torques at the commands, solve again until they settle."""
    q = goal.reference
    total = np.zeros(q.shape[0], dtype=np.int64)
    for k in range(1, MAX_ROUNDS + 1):
        q, iterations = _solve(arm.model, goal, q, limits, max_iterations)
        total += iterations
        if arm.compliance is None:
            return q, total, k
        deflection = arm.deflection(q)
        change = float(np.abs(deflection - goal.deflection).max(initial=0.0))
        goal = _Goal(
            goal.position, goal.rotation, goal.reference, deflection, goal.positions_only,
            goal.tolerance,
        )  # fmt: skip
        if change <= DEFLECTION_TOLERANCE:
            return q, total, k
    return q, total, MAX_ROUNDS


def _failure_text(reasons: list[str]) -> str:
    """One line naming the rows (from 0) not reached, and why."""
    bad = [i for i, r in enumerate(reasons) if r]
    shown = ", ".join(f"row {i} ({reasons[i]})" for i in bad[:10])
    more = f" and {len(bad) - 10} more" if len(bad) > 10 else ""
    return (
        f"{len(bad)} of {len(reasons)} target(s) not reached: {shown}{more}; their commands are "
        "the closest found (converged = false), with the predicted residual"
    )


__all__ = [
    "COMPENSATION_TOLERANCE",
    "DEFLECTION_TOLERANCE",
    "MAX_ITERATIONS",
    "Compensation",
    "compensate",
]

"""Compensated commands: the joint values that put the real arm where the user wants it.

A calibration says where the real arm goes for a command ``q``: its calibrated geometry
(``model``: DH table, base and tool) at the angles it sees, ``theta = q + c * tau(q)`` with
joint compliance (``c`` [rad/(N m), m/N], ``tau`` the gravity torques of the calibration's
inertial model at the command, its payload included, see ``docs/solvers.md``), else
``theta = q``. :func:`compensate` inverts it.

**The target.** The pose ``T_root_tool`` of the **tool frame** in the **robot's root frame**
(the calibrated model's world frame: the URDF root link, where the chain's base hangs). The
tool frame is the calibrated tip frame (RESULT.json ``robot.tip``, the model's tool
included), or with ``marker=k`` the frame of marker ``k`` (``markers[k]``, fixed to the tip:
the point a tracker measured). The **sensor frame** of the calibration
(``measurement_frame``, where the tracker stands) is **not** part of the target: it says
where the measurements were taken, not where the arm should go. Targets are given as

* **configurations** ``q_d`` (M, n), as the user's controller understands them, that is on
  the **nominal** model (the values the calibration started from: RESULT.json
  ``parameters[*].initial``): the target is ``T = FK_nominal(q_d)`` (no deflection);
* or **tool poses** ``T`` (M, 4, 4) in the root frame.

What the calibration could not determine (its gauge: the parameters an estimated sensor
frame absorbs; the unidentifiable ones) stays nominal in the calibrated model: the commands
correct only what the data identified.

**The method.** Find the commands ``q_c`` with ``FK_calibrated(q_c + c * tau(q_c)) = T``:
Gauss-Newton on the pose error ``e = ((p - p_T) / l, log(R_T^T R))`` (``l`` =
:data:`ROTATION_LENGTH`, 0.1 m: a rotation error weighs as the displacement it causes at a
tool's length; the position alone with ``positions_only``), vectorised over the rows (one numpy pass over every row still moving per
iteration, a backtracking line search on ``|e|^2``). The commands stay in a box: the joint
limits and, for configurations, at most ``max_correction`` from ``q_d``; a joint at a side
of the box that the descent pushes outward is held there (projected Gauss-Newton). The step
is ``dq = J^+ (-e) + (I - J^+ J) (q_ref - q)``: for a 6-joint arm the Newton step; for a
redundant arm (7 joints, or positions only) the **minimum-norm correction** from the
reference ``q_ref`` (``q_d``, or the seed of a pose). The torques are held during a solve and
recomputed at its commands (Pinocchio, row by row, once per round, not per iteration) until
the deflections change by less than :data:`DEFLECTION_TOLERANCE`: a few rounds, since
``c * dtau/dq`` is about 1e-3.

**Why a correction bound.** On an arm whose calibration moves the tool by millimetres and
milliradians, a correction is a few milliradians, except near a **singularity** (a UR5's
wrist with ``q5`` near 0 or pi, its stretched or folded elbow, the wrist centre on the first
axis): there the exact pose needs a joint motion of the error over the Jacobian's smallest
singular value, tenths of a radian for a 0.01 rad error. Such a command swings the wrist to
correct an error the nominal command barely shows: the row keeps the best command within the
bound and is flagged ``singular`` instead.

The predicted residual of each row (the calibrated model's pose at its command against the
target) is what the model promises, not the arm's accuracy, which is the calibration's own
(its held-out errors). A row whose residual stays above the tolerance keeps its closest
command, is flagged (``converged`` False, :attr:`Compensation.status` and a reason naming the
joints) and is named in a :class:`~kalibrot_pin.exceptions.DataWarning`: never silently wrong.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.data.csv import POSE_COLUMNS, QUATERNION_TOLERANCE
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
IntArray = NDArray[np.int64]

COMPENSATION_TOLERANCE = 1e-9
"""A row is reached when its predicted position error is at most this [m] and its rotation
error at most this [rad]."""
MAX_CORRECTION = 0.1
"""[rad, m for prismatic joints] Default largest change of a joint from its desired value
``q_d`` (about 5.7 deg): ten times what millimetre and milliradian errors need on a
well-conditioned arm; a target that needs more is near a singularity."""
MAX_ITERATIONS = 100
"""Gauss-Newton iterations per row and round at most."""
MAX_ROUNDS = 10
"""Rounds of torque updates at most (joint compliance)."""
DEFLECTION_TOLERANCE = 1e-13
"""[rad, m] The torques are recomputed until no deflection ``c * tau`` changes by more."""
STEP_TOLERANCE = 1e-12
"""[rad, m] A row stops when its next step is smaller than this."""
MAX_STEP = 0.5
"""[rad, m] Largest change of a joint in one iteration (longer steps are shortened)."""
LINE_SEARCH = 30
"""Halvings of a step before a row is stalled."""
ROTATION_LENGTH = 0.1
"""[m] A rotation error counts as the displacement it causes this far from the tool origin
(the size of a tool): the pose error is ``((p - p_T) / ROTATION_LENGTH, log(R_T^T R))``,
which decides the compromise of a row that cannot be reached (1 mm weighs as 10 mrad)."""
SINGULAR_RATIO = 0.02
"""A configuration whose (dimensionless) pose Jacobian has a smallest to largest singular
value ratio below this is near a singularity (where the reasons say so); its position rows
are divided by the arm's reach (the sum of its link lengths and offsets)."""
LIMIT_GAP = 1e-9
"""[rad, m] A command this close to a side of its box (a joint limit, the correction
bound) is at it."""
PIVOT_RCOND = 1e-10
"""Relative cut-off of the singular values in the pseudo-inverse of the Jacobian."""
DAMPING_ZONE = 1e-2
"""A Jacobian whose smallest singular value is below this fraction of its largest is damped."""
DAMPING = 1e-3
"""The damping there, at most this fraction of the largest singular value."""
ROTATION_TOLERANCE = 1e-6
"""A pose's rotation block further than this from orthonormal is refused."""
STATUSES = ("reached", "joint limit", "singular", "correction limit", "unreachable")
"""What :attr:`Compensation.status` holds: reached; held at a joint limit; near a
singularity (the exact pose needs more than the correction bound); the bound on a
well-conditioned arm (a calibration far from the nominal robot); out of reach nearby."""


@dataclass(frozen=True, eq=False)
class Compensation:
    """The compensated commands of M targets (immutable; arrays read-only).

    Attributes:
        commands: The commands ``q_c`` (M, n) [rad, m for prismatic joints], in the order
            of ``joint_names``: what to send to the robot's controller.
        reference: The configurations the commands start from and stay closest to (M, n)
            [rad, m]: the desired ``q_d``, or the seeds of the poses.
        targets: The target tool poses ``T_root_tool`` (M, 4, 4) [m] in the robot's root
            frame (``FK_nominal(q_d)``, or the poses given).
        position_error: Predicted distance (M,) [m] of the calibrated tool origin at the
            command (deflection included) from the target's.
        rotation_error: Predicted rotation angle (M,) [rad] between the calibrated tool
            frame at the command and the target's.
        converged: Per row (M,) whether both errors are within the tolerance (the position
            alone with ``positions_only``).
        status: Per row, one of :data:`STATUSES`: ``"reached"``, ``"joint limit"``,
            ``"singular"``, ``"correction limit"`` or ``"unreachable"``.
        reasons: Per row why it was not reached, naming the joints and values [rad, m]
            (``""`` when reached); it starts with its status.
        iterations: Gauss-Newton iterations per row (M,), over every round.
        deflection: The deflections ``c * tau(q_c)`` (M, n) [rad, m] at the commands (zeros
            without compliance): the arm sees ``commands + deflection``.
        joint_names: The chain's joints.
        tool: The tool frame: ``"tip"`` or ``"marker <k>"`` (k from 1, RESULT.json's
            ``markers[k - 1]``).
        rounds: Rounds of torque updates (1 without compliance).
    """

    commands: FloatArray
    reference: FloatArray
    targets: FloatArray
    position_error: FloatArray
    rotation_error: FloatArray
    converged: BoolArray
    status: tuple[str, ...]
    reasons: tuple[str, ...]
    iterations: IntArray
    deflection: FloatArray
    joint_names: tuple[str, ...]
    tool: str = "tip"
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
    tool: str = "tip"

    def deflection(self, q: FloatArray) -> FloatArray:
        """``c * tau(q)`` (M, n) [rad, m]: zeros without compliance."""
        if self.compliance is None:
            return np.zeros_like(q)
        return _torques(self.gravity, self.model.joint_names, q) * self.compliance


# --------------------------------------------------------------------------- the arm
def _arm_of(result: Any, marker: int | None) -> _Arm:
    """The arm of a :class:`SavedResult` or a :class:`CalibrationResult`, its tool chosen."""
    if isinstance(result, SavedResult):
        arm, markers = _saved_arm(result), result.markers
    elif isinstance(result, CalibrationResult):
        arm, markers = _result_arm(result), result.markers
    else:
        raise ProblemError(
            "`result` must be a SavedResult (kalibrot_pin.results.read_result) or a "
            f"CalibrationResult (kalibrot_pin.calibrate), got {type(result).__name__}"
        )
    if marker is None:
        return arm
    if isinstance(marker, bool) or not isinstance(marker, int | np.integer):
        raise ProblemError(f"`marker` must be an integer index of the markers, got {marker!r}")
    if not 0 <= int(marker) < len(markers):
        raise ProblemError(
            f"`marker` {marker} is not one of the calibration's {len(markers)} marker(s) "
            f"(indices 0 to {len(markers) - 1})"
        )
    M = np.asarray(markers[int(marker)], dtype=float)
    return replace(
        arm,
        model=arm.model.replace(tool=arm.model.tool @ M),
        nominal=arm.nominal.replace(tool=arm.nominal.tool @ M),
        tool=f"marker {int(marker) + 1}",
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
    gravity = saved.gravity() if c is not None else None
    return _Arm(saved.model, _nominal(saved.model, initial), c, gravity)


def _result_arm(result: CalibrationResult) -> _Arm:
    """A calibration's model, the nominal one from its parameter table, its compliances."""
    from kalibrot_pin.problem import COMPLIANCE_BLOCK

    initial = {p.name: float(p.initial) for p in result.parameters}
    c = gravity = None
    if COMPLIANCE_BLOCK in result.problem.layout:
        c = np.asarray(result.state.values[COMPLIANCE_BLOCK], dtype=float).copy()
        gravity = result.problem.options.gravity
        if gravity is None:
            raise ProblemError(
                "the calibration's compliances act on measured torques and it has no inertial "
                "model: compensate needs the torques at the commands (ProblemOptions.gravity)"
            )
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


def _reach(model: DHModel) -> float:
    """A length scale [m] of the arm: the sum of its link lengths and offsets and tool."""
    d = np.where(np.array(model.hayati), 0.0, np.abs(model.params[:, 0]))
    total = np.sum(d + np.abs(model.params[:, 2])) + np.linalg.norm(model.tool[:3, 3])
    return float(max(total, 1e-3))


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


def _bound(value: Any, n: int, configurations: bool) -> FloatArray:
    """The largest correction per joint (n,) [rad, m] (inf: none)."""
    if value is None:
        value = MAX_CORRECTION if configurations else math.inf
    try:
        b = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    except (TypeError, ValueError):
        raise ProblemError(
            f"`max_correction` must be a number or {n} numbers > 0 [rad, m], got {value!r}"
        ) from None
    if np.any(np.isnan(b)) or np.any(b <= 0):
        raise ProblemError(f"`max_correction` must be > 0 [rad, m] (inf: no bound), got {value!r}")
    return b


def _target_poses(poses: Any) -> FloatArray:
    """Target poses (M, 4, 4) of (M, 4, 4) transforms, (M, 7) ``x,y,z,qx,qy,qz,qw`` or a table."""
    try:
        arr = np.array(_pose_table(poses), dtype=float)
    except (TypeError, ValueError) as err:
        raise ProblemError(f"`poses` must be numeric: {err}") from None
    if arr.ndim == 1 and arr.shape[0] == 7:
        arr = arr[None]
    if arr.ndim == 2 and arr.shape[1] == 7:
        return _poses_from_rows(arr)
    if arr.shape == (4, 4):
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (4, 4) or arr.shape[0] == 0:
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
    bad = ~np.all(np.isfinite(T), axis=(1, 2))
    R = np.where(bad[:, None, None], np.eye(3), T[:, :3, :3])
    off = np.abs(np.einsum("mji,mjk->mik", R, R) - np.eye(3)).max(axis=(1, 2))
    bad |= (off > ROTATION_TOLERANCE) | (np.linalg.det(R) < 0)
    bad |= ~(np.abs(np.nan_to_num(T[:, 3]) - [0.0, 0.0, 0.0, 1.0]).max(axis=1) <= 1e-12)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise ProblemError(
            f"`poses` row {r}: not a rigid transform (finite, rotation orthonormal to "
            f"{ROTATION_TOLERANCE:g} with determinant +1, last row 0 0 0 1)"
        )


def _references(arm: _Arm, q: Any, poses: Any, seed: Any) -> tuple[FloatArray, FloatArray, bool]:
    """(reference configurations (M, n), target poses (M, 4, 4), targets are configurations)."""
    if (q is None) == (poses is None):
        raise ProblemError("give the targets: either `q` (configurations) or `poses`, not both")
    if q is not None:
        if seed is not None:
            raise ProblemError("`seed` is for `poses`: configurations start at themselves")
        ref = as_configurations(arm.nominal, q, "q")
        return ref, forward_kinematics(arm.nominal, ref).transforms(), True
    targets = _target_poses(poses)
    M = targets.shape[0]
    start = arm.nominal.neutral_configuration() if seed is None else seed
    ref = as_configurations(arm.nominal, start, "seed")
    if ref.shape[0] == 1:
        ref = np.repeat(ref, M, axis=0)
    if ref.shape[0] != M:
        raise ProblemError(f"`seed` has {ref.shape[0]} rows for {M} poses; give one or {M}")
    return ref, targets, False


def _check_within(q: FloatArray, limits: FloatArray | None, joints: tuple[str, ...]) -> None:
    """Refuse a desired configuration beyond the joint limits (the arm cannot be there)."""
    if limits is None:
        return
    out = (q < limits[:, 0] - LIMIT_GAP) | (q > limits[:, 1] + LIMIT_GAP)
    if out.any():
        r, j = (int(v) for v in np.argwhere(out)[0])
        raise ProblemError(
            f"`q` row {r}, joint {joints[j]}: {q[r, j]:.6g} is beyond the joint limits "
            f"[{limits[j, 0]:.6g}, {limits[j, 1]:.6g}] [rad, m]"
        )


# --------------------------------------------------------------------------- the solver
@dataclass(frozen=True)
class _Goal:
    """The targets of some rows, their box and how close to get."""

    position: FloatArray  # (M, 3) [m]
    rotation: FloatArray  # (M, 3, 3)
    reference: FloatArray  # (M, n) [rad, m]
    deflection: FloatArray  # (M, n) held during a solve
    lower: FloatArray  # (M, n) the box: joint limits and correction bound
    upper: FloatArray  # (M, n)
    length: float  # [m] the scale of the position error
    positions_only: bool
    tolerance: float

    def rows(self, idx: IntArray) -> _Goal:
        """The goal of the rows ``idx``."""
        return replace(
            self,
            position=self.position[idx],
            rotation=self.rotation[idx],
            reference=self.reference[idx],
            deflection=self.deflection[idx],
            lower=self.lower[idx],
            upper=self.upper[idx],
        )

    def clip(self, q: FloatArray) -> FloatArray:
        """``q`` (M, n) within the box."""
        return np.clip(q, self.lower, self.upper)


@dataclass(frozen=True)
class _Errors:
    """Pose errors at some commands: scaled ``e`` (M, R), ``|dp|`` [m], angle [rad], J."""

    e: FloatArray
    position: FloatArray
    angle: FloatArray
    jacobian: FloatArray | None  # (M, R, n): d e / d q

    @property
    def cost(self) -> FloatArray:
        """``|e|^2`` (M,)."""
        return np.einsum("mr,mr->m", self.e, self.e)


def _errors(model: DHModel, goal: _Goal, q: FloatArray, jacobian: bool) -> _Errors:
    """Pose errors at the commands ``q`` (M, n), at the deflected angles ``q + deflection``.

    ``e = ((p - p_T) / l, log(R_T^T R))``, ``l`` = ``goal.length`` (the first half alone with
    positions only); the Jacobian is with respect to ``q`` (the deflection held).
    """
    cp = chain_pass(model, q + goal.deflection, jacobian=jacobian, angular=True)
    dp = cp.position.T - goal.position
    R = np.moveaxis(cp.rotation, -1, 0)
    r = se3.log3(np.einsum("mji,mjk->mik", goal.rotation, R))
    e = dp / goal.length if goal.positions_only else np.concatenate([dp / goal.length, r], 1)
    J = None
    if jacobian:
        assert cp.jacobian_points is not None and cp.jacobian_angular is not None
        cols = [model.parameter_names.index(n) for n in model.joint_offset_names]
        rows = cp.jacobian_points[cols, 0:3] / goal.length  # (n, 3, M)
        if not goal.positions_only:
            rot = orientation_rows(cp.jacobian_angular[cols], cp.rotation, "log", goal.rotation)
            rows = np.concatenate([rows, rot], axis=1)
        J = np.ascontiguousarray(np.moveaxis(rows, (0, 1, 2), (2, 1, 0)))
    return _Errors(e, np.linalg.norm(dp, axis=1), np.linalg.norm(r, axis=1), J)


def _within(goal: _Goal, err: _Errors) -> BoolArray:
    """Rows whose errors are within the tolerance."""
    ok = err.position <= goal.tolerance
    return ok if goal.positions_only else ok & (err.angle <= goal.tolerance)


def _held(goal: _Goal, q: FloatArray, gradient: FloatArray) -> BoolArray:
    """Joints (M, n) at a side of the box that the descent ``-gradient`` pushes outward."""
    low = (q <= goal.lower + LIMIT_GAP) & (gradient > 0)
    high = (q >= goal.upper - LIMIT_GAP) & (gradient < 0)
    return low | high


def _filter(s: FloatArray, free: IntArray) -> tuple[FloatArray, FloatArray]:
    """(the damped inverse singular values, the kept directions) (M, k) of a Jacobian.

    The rank is at most the number of ``free`` joints of each row; the smallest of those
    singular values below ``DAMPING_ZONE s_max`` brings the filter ``s / (s^2 + lambda^2)``,
    ``lambda`` up to ``DAMPING s_max``: the step stays finite where the arm loses a direction.
    """
    top = np.maximum(s[:, 0], 1e-300)
    last = np.clip(np.minimum(free, s.shape[1]) - 1, 0, None)
    low = np.take_along_axis(s, last[:, None], axis=1)[:, 0]
    zone = DAMPING_ZONE * top
    lam2 = np.where(low < zone, (DAMPING * top) ** 2 * (1.0 - (low / zone) ** 2), 0.0)
    keep = s > PIVOT_RCOND * top[:, None]
    filt = np.divide(s, s * s + lam2[:, None], out=np.zeros_like(s), where=keep)
    return filt, keep.astype(float)


def _direction(J: FloatArray, e: FloatArray, q: FloatArray, goal: _Goal) -> FloatArray:
    """The projected Gauss-Newton step (M, n), each row at most :data:`MAX_STEP` long.

    ``J^+ (-e) + (I - J^+ J) (ref - q)`` over the joints not held at a side of the box (the
    held ones do not move); ``J^+`` damped near a singularity (:func:`_filter`).
    """
    held = _held(goal, q, np.einsum("mrn,mr->mn", J, e))
    free = ~held
    Jf = J * free[:, None, :]
    U, s, Vt = np.linalg.svd(Jf, full_matrices=False)  # (M, R, k), (M, k), (M, k, n)
    filt, keep = _filter(s, free.sum(axis=1))
    dq = np.einsum("mkn,mk->mn", Vt, filt * np.einsum("mrk,mr->mk", U, -e))
    null = (goal.reference - q) * free
    null = null - np.einsum("mkn,mk->mn", Vt, keep * np.einsum("mkn,mn->mk", Vt, null))
    dq = (dq + null) * free
    size = np.abs(dq).max(axis=1)
    scale = np.where(size > MAX_STEP, MAX_STEP / np.maximum(size, 1e-300), 1.0)
    return dq * scale[:, None]


def _line_search(
    model: DHModel, goal: _Goal, q: FloatArray, dq: FloatArray, cost: FloatArray
) -> tuple[FloatArray, BoolArray]:
    """(the new commands, the rows that moved): halve each row's step until it helps.

    A step helps when it decreases ``|e|^2`` (Armijo, 1e-4) or ends within the tolerance;
    the trial commands are projected into the box.
    """
    q = q.copy()
    moved = np.zeros(q.shape[0], dtype=bool)
    t = np.ones(q.shape[0])
    todo = np.arange(q.shape[0])
    for _ in range(LINE_SEARCH):
        sub = goal.rows(todo)
        trial = sub.clip(q[todo] + t[todo, None] * dq[todo])
        err = _errors(model, sub, trial, jacobian=False)
        ok = (err.cost <= cost[todo] * (1.0 - 1e-4 * t[todo])) | _within(sub, err)
        q[todo[ok]] = trial[ok]
        moved[todo[ok]] = True
        todo = todo[~ok]
        if not todo.size:
            break
        t[todo] *= 0.5
    return q, moved


def _solve(
    model: DHModel, goal: _Goal, q: FloatArray, max_iterations: int
) -> tuple[FloatArray, IntArray]:
    """Projected Gauss-Newton over every row at once (the torques held): (commands, iterations)."""
    q = goal.clip(q.copy())
    iterations = np.zeros(q.shape[0], dtype=np.int64)
    active = np.arange(q.shape[0])
    for _ in range(max_iterations):
        if not active.size:
            break
        sub = goal.rows(active)
        err = _errors(model, sub, q[active], jacobian=True)
        assert err.jacobian is not None
        dq = _direction(err.jacobian, err.e, q[active], sub)
        go = np.abs(dq).max(axis=1) > STEP_TOLERANCE  # the others: reached, or no step left
        rows = active[go]
        if rows.size:
            new, moved = _line_search(model, goal.rows(rows), q[rows], dq[go], err.cost[go])
            q[rows] = new
            iterations[rows] += 1
            go[np.flatnonzero(go)[~moved]] = False  # stalled: no step helps
        active = active[go]
    return q, iterations


def _rounds(arm: _Arm, goal: _Goal, max_iterations: int) -> tuple[FloatArray, IntArray, _Goal, int]:
    """Solve, recompute the torques at the commands, solve again until they settle.

    Returns the commands, the iterations per row, the goal with the final deflections and
    the number of rounds.
    """
    q = goal.reference
    total = np.zeros(q.shape[0], dtype=np.int64)
    for k in range(1, MAX_ROUNDS + 1):
        q, iterations = _solve(arm.model, goal, q, max_iterations)
        total += iterations
        if arm.compliance is None:
            return q, total, goal, k
        deflection = arm.deflection(q)
        change = float(np.abs(deflection - goal.deflection).max(initial=0.0))
        goal = replace(goal, deflection=deflection)
        if change <= DEFLECTION_TOLERANCE:
            return q, total, goal, k
    return q, total, goal, MAX_ROUNDS


# --------------------------------------------------------------------------- the verdicts
def _singular_ratio(arm: _Arm, goal: _Goal, q: FloatArray) -> FloatArray:
    """Smallest over largest singular value (M,) of the dimensionless pose Jacobian at ``q``.

    Its position rows are divided by the arm's reach (:func:`_reach`).
    """
    scaled = replace(goal, length=_reach(arm.nominal))
    J = _errors(arm.model, scaled, q, jacobian=True).jacobian
    assert J is not None
    s = np.linalg.svd(J, compute_uv=False)
    return np.asarray(s[:, -1] / np.maximum(s[:, 0], 1e-300))


def _unit(model: DHModel, j: int) -> str:
    return "m" if model.joint_types[j] == "prismatic" else "rad"


def _joint_list(model: DHModel, mask: BoolArray, values: FloatArray) -> str:
    """``name (value unit)`` of the joints in ``mask``, joined by "and"."""
    return " and ".join(
        f"{model.joint_names[j]} ({values[j]:.4g} {_unit(model, int(j))})"
        for j in np.flatnonzero(mask)
    )


def _limit_reason(model: DHModel, q: FloatArray, ref: FloatArray, limits: FloatArray) -> str:
    """Why a row at a joint limit was not reached (``q``, ``ref`` (n,))."""
    low = np.abs(q - limits[:, 0]) <= LIMIT_GAP
    j = int(np.flatnonzero(low | (np.abs(q - limits[:, 1]) <= LIMIT_GAP))[0])
    side, value = ("lower", limits[j, 0]) if low[j] else ("upper", limits[j, 1])
    itself = " (the target configuration is at it)" if abs(ref[j] - value) <= LIMIT_GAP else ""
    return (
        f"joint limit: {model.joint_names[j]} is held at its {side} limit {value:.6g} "
        f"{_unit(model, j)}{itself}; the pose needs it beyond"
    )


def _bound_reason(model: DHModel, at: BoolArray, bound: FloatArray, ratio: float) -> str:
    """Why a row at the correction bound was not reached."""
    names = _joint_list(model, at, bound)
    if ratio < SINGULAR_RATIO:
        return (
            f"singular: the target configuration is near a singularity (smallest singular "
            f"value of the pose Jacobian {ratio:.2g} of its largest): the exact pose needs "
            f"more than the largest correction of {names}"
        )
    return (
        f"correction limit: the pose needs more than the largest correction of {names} (a "
        "calibration this far from the nominal robot needs a larger max_correction)"
    )


def _unreachable_reason(ratio: float) -> str:
    if ratio < SINGULAR_RATIO:
        return (
            "unreachable: at the edge of the calibrated arm's workspace (the command is a "
            f"singular configuration: smallest singular value {ratio:.2g} of the largest)"
        )
    return "unreachable: no command near the start reaches it (the closest is kept)"


def _verdicts(
    arm: _Arm, goal: _Goal, q: FloatArray, ok: BoolArray, limits: FloatArray | None,
    bound: FloatArray,
) -> tuple[list[str], list[str]]:  # fmt: skip
    """(status, reason) of every row: reached, joint limit, singular, correction or reach."""
    status, reasons = ["reached"] * q.shape[0], [""] * q.shape[0]
    bad = np.flatnonzero(~ok)
    if not bad.size:
        return status, reasons
    sub = goal.rows(bad)
    at_ref = _singular_ratio(arm, sub, sub.reference)
    at_q = _singular_ratio(arm, sub, q[bad])
    err = _errors(arm.model, sub, q[bad], jacobian=True)
    assert err.jacobian is not None
    # the joints the projection holds: at a side of the box the descent pushes outward
    held = _held(sub, q[bad], np.einsum("mrn,mr->mn", err.jacobian, err.e))
    at_bound = held & (np.abs(q[bad] - sub.reference) >= bound - 2 * LIMIT_GAP)
    for k, r in enumerate(bad):
        if limits is not None and np.any(held[k] & ~at_bound[k]):
            text = _limit_reason(arm.model, q[r], goal.reference[r], limits)
        elif np.any(at_bound[k]):
            text = _bound_reason(arm.model, at_bound[k], bound, float(at_ref[k]))
        else:
            text = _unreachable_reason(float(at_q[k]))
        status[r], reasons[r] = text.split(":", 1)[0], text
    return status, reasons


def _failure_text(reasons: list[str], n_joints: int, positions_only: bool) -> str:
    """One line naming the rows (from 0) not reached, and why."""
    bad = [i for i, r in enumerate(reasons) if r]
    shown = "; ".join(f"row {i}: {reasons[i]}" for i in bad[:5])
    more = f"; and {len(bad) - 5} more" if len(bad) > 5 else ""
    hint = ""
    if n_joints < 6 and not positions_only:
        hint = f" (a {n_joints}-joint arm cannot reach every pose: positions_only=True)"
    return (
        f"{len(bad)} of {len(reasons)} target(s) not reached{hint}: {shown}{more}; their "
        "commands are the closest found (converged False), with the predicted residual"
    )


def _frozen(*arrays: Any) -> None:
    for a in arrays:
        a.setflags(write=False)


def _check_settings(tolerance: float, max_iterations: int) -> None:
    if not (isinstance(tolerance, int | float) and math.isfinite(tolerance) and tolerance > 0):
        raise ProblemError(f"`tolerance` must be a number > 0 [m, rad], got {tolerance!r}")
    if (
        isinstance(max_iterations, bool)
        or not isinstance(max_iterations, int)
        or max_iterations < 1
    ):
        raise ProblemError(f"`max_iterations` must be an integer >= 1, got {max_iterations!r}")


def _goal(
    arm: _Arm, ref: FloatArray, targets: FloatArray, lim: FloatArray | None, bound: FloatArray,
    positions_only: bool, tolerance: float,
) -> _Goal:  # fmt: skip
    """The goal of every row: targets, box (limits and correction bound), scale."""
    lower, upper = ref - bound, ref + bound
    if lim is not None:
        lower, upper = np.maximum(lower, lim[:, 0]), np.minimum(upper, lim[:, 1])
    return _Goal(
        position=targets[:, :3, 3], rotation=targets[:, :3, :3], reference=ref,
        deflection=arm.deflection(ref), lower=lower, upper=upper,
        length=ROTATION_LENGTH, positions_only=bool(positions_only),
        tolerance=float(tolerance),
    )  # fmt: skip


def compensate(
    result: Any,
    q: Any = None,
    *,
    poses: Any = None,
    seed: Any = None,
    marker: int | None = None,
    limits: ArrayLike | None = None,
    max_correction: ArrayLike | None = None,
    positions_only: bool = False,
    tolerance: float = COMPENSATION_TOLERANCE,
    max_iterations: int = MAX_ITERATIONS,
    warn: bool = True,
) -> Compensation:
    """The commands that put the calibrated, deflected arm on the targets.

    Give the targets as desired configurations ``q`` (the tool poses the nominal model
    reaches there) or as tool ``poses`` in the robot's root frame (the URDF root link; not
    the calibration's sensor frame); the tool is the calibrated tip frame, or marker
    ``marker``'s. The commands ``q_c`` solve ``FK_calibrated(q_c + c tau(q_c)) = T`` (the
    compliance and payload of the calibration, if any), within the joint limits and the
    correction bound; see the module's docstring for the method and the frames.

    Args:
        result: A :class:`~kalibrot_pin.results.SavedResult` (:func:`read_result` of a
            RESULT.json) or a :class:`~kalibrot_pin.results.CalibrationResult`.
        q: Desired configurations ``q_d`` (M, n) or (n,) [rad, m for prismatic joints], on
            the nominal model (what the user's controller understands), within the joint
            limits; a table is read by its joint names.
        poses: Or target tool poses ``T_root_tool`` in the robot's root frame: (M, 4, 4)
            transforms [m], (M, 7) rows ``x, y, z [m], qx, qy, qz, qw``, or a table with
            these columns.
        seed: With ``poses``: the starting configurations (n,) or (M, n) [rad, m] (default:
            zero, moved within the limits); the command of a redundant arm stays closest to
            it.
        marker: The tool is the frame of the calibration's marker ``marker`` (0 = the first,
            RESULT.json ``markers[0]``, fixed to the tip) instead of the tip frame.
        limits: Joint limits (n, 2) [rad, m] the commands stay within (default: the
            calibrated model's own; RESULT.json records none, the command line reads them
            from the robot).
        max_correction: Largest ``|q_c - q_ref|`` per joint, a number or (n,) [rad, m]
            (``math.inf``: no bound). Default: :data:`MAX_CORRECTION` for configurations,
            no bound for poses (their seed is only a start).
        positions_only: Reach the tool positions alone (an arm of fewer than 6 joints; a
            6-joint arm then keeps the minimum-norm correction).
        tolerance: A row is reached within this position [m] and rotation [rad] error.
        max_iterations: Gauss-Newton iterations per row and round at most.
        warn: Name the rows not reached in a :class:`~kalibrot_pin.exceptions.DataWarning`.

    Returns:
        A :class:`Compensation`: commands, predicted residuals, status and reasons.

    Raises:
        ProblemError: Neither or both of ``q`` and ``poses``, bad shapes, a configuration
            beyond the joint limits, a pose that is not rigid (or a quaternion not of unit
            norm), an unknown marker, an inertial model that lacks a joint.
        DatasetError: Configurations that are not finite numbers of the chain's joints.
    """
    arm = _arm_of(result, marker)
    _check_settings(tolerance, max_iterations)
    lim = _limits(arm, limits)
    ref, targets, configurations = _references(arm, q, poses, seed)
    if configurations:
        _check_within(ref, lim, arm.model.joint_names)
    elif lim is not None:
        ref = np.clip(ref, lim[:, 0], lim[:, 1])
    bound = _bound(max_correction, arm.model.n_joints, configurations)
    goal = _goal(arm, ref, targets, lim, bound, positions_only, tolerance)
    commands, iterations, final, rounds = _rounds(arm, goal, max_iterations)
    err = _errors(arm.model, final, commands, jacobian=False)
    ok = _within(final, err)
    status, reasons = _verdicts(arm, final, commands, ok, lim, bound)
    if warn and not ok.all():
        text = _failure_text(reasons, arm.model.n_joints, final.positions_only)
        warnings.warn(text, DataWarning, stacklevel=2)
    dp, angle, deflection = err.position, err.angle, final.deflection.copy()
    _frozen(commands, ref, targets, dp, angle, ok, iterations, deflection)
    return Compensation(
        commands, ref, targets, dp, angle, ok, tuple(status), tuple(reasons), iterations,
        deflection, tuple(arm.model.joint_names), arm.tool, rounds,
    )  # fmt: skip


__all__ = ["MAX_CORRECTION", "STATUSES", "Compensation", "compensate"]

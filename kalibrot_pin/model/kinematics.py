"""Batched forward kinematics and the analytic pose Jacobian of a :class:`DHModel`.

Everything here is numpy only and vectorised over the M configurations: there is
no Python loop over data points, only over the (few) elementary motions of the
chain. Internally the arrays are structure-of-arrays, shape (3, M), which keeps
every operation a contiguous elementwise pass.

Jacobian columns are, in order, the 4 n DH parameters (:attr:`DHModel.parameter_names`),
then 6 **base** and 6 **tool** parameters (:data:`kalibrot_pin.model.dh.BASE_TOOL_NAMES`):
local SE(3) increments ``base <- base · exp(xi)``, ``tool <- tool · exp(xi)`` with
``xi = (x, y, z, rx, ry, rz)`` (translation along, then rotation about, the frame's own
axes; the derivative at ``xi = 0`` is the same for any retraction).

Rows: 3 position rows (derivative of the tool origin in the world frame, metres per
unit parameter), then orientation rows in one of these forms:

* ``"angular"``: world-frame angular velocity ``w`` with ``dR = [w]x R`` (3 rows);
* ``"local"``: tool-frame angular velocity ``R^T w`` (3 rows);
* ``"log"``: derivative of the rotation-vector error ``log(R_ref^T R)`` (3 rows, exact:
  the inverse right Jacobian of SO(3) is applied); ``R_ref`` defaults to ``R`` itself;
* ``"quaternion"``: derivative of the tool quaternion ``(qx, qy, qz, qw)`` (4 rows, the
  paper's 7-row form), with the sign of the quaternion chosen to agree with a reference
  quaternion (or ``qw >= 0``), so that residual and derivative use the same sign;
* ``"none"``: position rows only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model.dh import DHModel, link_structure

FloatArray = NDArray[np.float64]
Orientation = Literal["angular", "local", "log", "quaternion", "none"]
ORIENTATIONS: tuple[str, ...] = ("angular", "local", "log", "quaternion", "none")


def split_table(x: object) -> tuple[NDArray[Any], list[str] | None] | None:
    """Values and column names of a table (a pandas ``DataFrame`` or alike), else None.

    A table is recognised by duck typing (pandas is not a dependency): an object with
    ``columns`` and ``to_numpy()`` is a table of rows; one with ``index`` and ``to_numpy()``
    but no ``columns`` (a pandas ``Series``) is one row whose names are its index.

    Returns:
        None when ``x`` is not a table; else ``(values, names)``: ``values = x.to_numpy()``
        and ``names`` the labels as strings, or None when they are the default positions
        ``0 .. C-1`` (no names were given).
    """
    if not hasattr(x, "to_numpy"):
        return None
    labels = getattr(x, "columns", None)
    if labels is None:
        labels = getattr(x, "index", None)
        if labels is None or callable(labels):
            return None
    labels = list(labels)
    values = np.asarray(x.to_numpy())  # type: ignore[attr-defined]
    positional = all(
        isinstance(c, (int, np.integer)) and not isinstance(c, bool) and int(c) == i
        for i, c in enumerate(labels)
    )
    return values, None if positional else [str(c) for c in labels]


def joint_columns(
    q: object, joint_names: Sequence[str], label: str = "q", where: str = ""
) -> object:
    """Joint values of a table (a ``DataFrame``, see :func:`split_table`) by column name.

    Args:
        q: A table, or anything else (returned as it is).
        joint_names: The joints wanted, in order.
        label: The argument's name in messages (``"q"``).
        where: Text after the name in messages (e.g. which set).

    Returns:
        ``q`` itself when it is not a table or its columns are positional, else its values
        with the columns in the order of ``joint_names``.

    Raises:
        DatasetError: A named table that lacks a joint or names one twice.
    """
    table = split_table(q)
    if table is None:
        return q
    values, names = table
    if names is None:
        return values
    joints = list(joint_names)
    _check_joint_columns(names, joints, label, where)
    return values[..., [names.index(j) for j in joints]]


def _check_joint_columns(names: list[str], joints: list[str], label: str, where: str) -> None:
    """Raise DatasetError unless every joint names exactly one of the table's columns."""
    missing = [j for j in joints if j not in names]
    twice = sorted({j for j in joints if names.count(j) > 1})
    if missing or twice:
        what = f"name {twice} twice" if twice and not missing else f"lack {missing}"
        raise DatasetError(
            f"`{label}`{where}: the table's columns {names} {what}; expected one column per "
            f"joint named {joints} (in any order), or plain numbers (`{label}.to_numpy()`) "
            "in the joints' order"
        )


def _quaternion_table(reference: object) -> object:
    """Reference quaternions (M, 4) (x, y, z, w) of a table, by its column names."""
    table = split_table(reference)
    if table is None:
        return reference
    values, names = table
    if names is None:
        return values
    missing = [f"q{a}" for a in "xyzw" if f"q{a}" not in names]
    if missing:
        raise ProblemError(
            f"`reference`: the table's columns {names} lack {missing}; expected quaternion "
            "columns qx, qy, qz, qw (in any order)"
        )
    return values[:, [names.index(f"q{a}") for a in "xyzw"]]


def as_configurations(model: DHModel, q: ArrayLike, name: str = "q") -> FloatArray:
    """Validate joint values: (M, n) or (n,) -> float array (M, n), finite.

    A table (a pandas ``DataFrame`` of rows, or a ``Series`` for one configuration: see
    :func:`split_table`) is read by its column names: the model's joints are taken in the
    model's order whatever the table's order (other columns are left out); a table whose
    names do not include every joint is refused. Default labels ``0 .. n-1`` are positional.

    Raises:
        DatasetError: Not numeric, wrong shape, a non-finite value, or a table whose column
            names are not the joints'.
    """
    q = joint_columns(q, model.joint_names, name)  # type: ignore[assignment]
    try:
        arr = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"`{name}` must be numeric: {err}") from err
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != model.n_joints:
        raise DatasetError(
            f"`{name}` must have shape (M, {model.n_joints}) for a {model.n_joints}-joint chain, "
            f"got {np.shape(q)}"
        )
    if not np.all(np.isfinite(arr)):
        r, c = np.argwhere(~np.isfinite(arr))[0]
        raise DatasetError(f"`{name}` row {r}, joint {model.joint_names[c]}: value is not finite")
    return arr


def _rotate(
    cols: list[FloatArray], axis: int, c: FloatArray | float, s: FloatArray | float
) -> None:
    """In place on the column list: R <- R · Rot(axis, angle) given cos/sin."""
    a, b = (axis + 1) % 3, (axis + 2) % 3
    ca, cb = cols[a], cols[b]
    cols[a] = c * ca + s * cb
    cols[b] = c * cb - s * ca


def _cross(u: FloatArray, v: FloatArray) -> FloatArray:
    """Cross product of (3, M) arrays (or (3, 1) broadcasts)."""
    return np.stack(
        [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
    )


def _apply_constant(
    cols: list[FloatArray], p: FloatArray, T: FloatArray
) -> tuple[list[FloatArray], FloatArray]:
    """(R, p) <- (R, p) · T for a constant (4, 4) transform T."""
    C = T[:3, :3]
    t = T[:3, 3]
    p_new = p + cols[0] * t[0] + cols[1] * t[1] + cols[2] * t[2]
    new_cols = [cols[0] * C[0, j] + cols[1] * C[1, j] + cols[2] * C[2, j] for j in range(3)]
    return new_cols, p_new


@dataclass(frozen=True)
class ChainPass:
    """One pass down the chain (structure of arrays; internal to the package).

    Attributes:
        position: Tool origin in the world frame, shape (3, M) [m].
        rotation: Tool orientation, shape (3, 3, M): ``rotation[:, j, m]`` is column j.
        points: World positions of the K tool-frame points asked for, shape (K, 3, M) (the
            tool origin, K = 1, by default).
        jacobian_points: Derivatives of those points, shape (4 n + 12, 3 K, M) (rows
            ``3 k .. 3 k + 2`` belong to point k), or None.
        jacobian_angular: World angular-velocity rows, shape (4 n + 12, 3, M), or None.
        frames: World poses of frames 0..n, shape (M, n + 1, 4, 4), or None.
    """

    position: FloatArray
    rotation: FloatArray
    points: FloatArray
    jacobian_points: FloatArray | None
    jacobian_angular: FloatArray | None
    frames: FloatArray | None

    @property
    def jacobian(self) -> FloatArray | None:
        """Rows of the first point then the angular rows, shape (4 n + 12, 6, M), or None."""
        if self.jacobian_points is None or self.jacobian_angular is None:
            return None
        return np.concatenate([self.jacobian_points[:, 0:3], self.jacobian_angular], axis=1)


def _cross_into(out: FloatArray, w: FloatArray, d: FloatArray, tmp: FloatArray) -> None:
    """``out = w x d`` for (3, M) arrays (``w`` may broadcast), without temporaries."""
    for i in range(3):
        a, b = (i + 1) % 3, (i + 2) % 3
        np.multiply(w[a], d[b], out=out[i])
        np.multiply(w[b], d[a], out=tmp)
        out[i] -= tmp


# One Jacobian column of the chain: (column, "R" or "T", world axis (3, M), world origin
# of the elementary motion (3, M)), recorded on the way down.
_Record = tuple[int, str, FloatArray, FloatArray]


def _rotate_element(
    cols: list[FloatArray], axis: int, value: float, joint: FloatArray | None
) -> None:
    """In place: R <- R · Rot(axis, value [+ joint]) (a zero constant angle is skipped)."""
    if joint is not None:
        ang = joint + value
        _rotate(cols, axis, np.cos(ang), np.sin(ang))
    elif value != 0.0:
        _rotate(cols, axis, np.cos(value), np.sin(value))


def _translate_element(
    p: FloatArray, direction: FloatArray, value: float, joint: FloatArray | None
) -> FloatArray:
    """``p + direction · (value [+ joint])`` (``p`` itself for a zero constant offset)."""
    if joint is not None:
        return p + direction * (joint + value)
    if value != 0.0:
        return p + direction * value
    return p


def _link_pass(
    cols: list[FloatArray],
    p: FloatArray,
    model: DHModel,
    i: int,
    qi: FloatArray,
    records: list[_Record] | None,
) -> FloatArray:
    """Move the frame (``cols`` in place, ``p`` returned) through link ``i``'s motions.

    With ``records``, each elementary motion's Jacobian column is appended (a rotation's
    axis is taken after the rotation, which leaves it unchanged; a translation's before).
    """
    st = link_structure(model.convention, model.joint_types[i], model.hayati[i])
    params = model.params
    for k, (kind, axis, col) in enumerate(st.elements):
        value = params[i, col]
        joint = qi if k == st.joint_at else None
        if kind == "R":
            _rotate_element(cols, axis, value, joint)
            if records is not None:
                records.append((4 * i + col, "R", cols[axis], p))
        else:
            if records is not None:
                records.append((4 * i + col, "T", cols[axis], p))
            p = _translate_element(p, cols[axis], value, joint)
    return p


def _split_transform(T: FloatArray) -> tuple[list[FloatArray], FloatArray]:
    """Columns (3, 1) of the rotation and the origin (3, 1) of a (4, 4) transform (views)."""
    return [T[:3, j : j + 1] for j in range(3)], T[:3, 3:4]


def _broadcast_frame(
    cols: list[FloatArray], p: FloatArray, M: int
) -> tuple[list[FloatArray], FloatArray]:
    """A frame's columns and origin as read-only (3, M) views (no copy)."""
    return [np.broadcast_to(c, (3, M)) for c in cols], np.broadcast_to(p, (3, M))


def _tool_offsets(points: FloatArray | None) -> FloatArray:
    """Tool-frame points (K, 3) [m]: ``points``, or the tool origin (1, 3) by default."""
    if points is None:
        return np.zeros((1, 3))
    return np.asarray(points, dtype=float).reshape(-1, 3)


def _tool_points(cols: list[FloatArray], p: FloatArray, offsets: FloatArray) -> FloatArray:
    """World positions (K, 3, M) of the tool-frame points ``offsets`` (K, 3) [m]."""
    K = offsets.shape[0]
    P = np.empty((K, 3, p.shape[1]))
    for kk in range(K):
        m = offsets[kk]
        P[kk] = p + cols[0] * m[0] + cols[1] * m[1] + cols[2] * m[2]
    return P


def _translation_rows(J: FloatArray, w: FloatArray, K: int) -> None:
    """Rows (3 K, M) of a translation along the world axis ``w``: ``w`` for every point."""
    for kk in range(K):
        J[3 * kk : 3 * kk + 3] = w


def _rotation_rows(
    J: FloatArray, w: FloatArray, o: FloatArray, P: FloatArray, diff: FloatArray, tmp: FloatArray
) -> None:
    """Rows (3 K, M) of a rotation about the world axis ``w`` through ``o``: ``w x (P_k - o)``.

    ``diff`` (3, M) and ``tmp`` (M,) are scratch arrays.
    """
    for kk in range(P.shape[0]):
        np.subtract(P[kk], o, out=diff)
        _cross_into(J[3 * kk : 3 * kk + 3], w, diff, tmp)


def _chain_rows(
    records: list[_Record],
    P: FloatArray,
    Jp: FloatArray,
    Jw: FloatArray | None,
    diff: FloatArray,
    tmp: FloatArray,
) -> None:
    """The 4 n DH columns of the points' (and the angular) Jacobian, from the records."""
    K = P.shape[0]
    for c, kind, w, o in records:
        if kind == "R":
            _rotation_rows(Jp[c], w, o, P, diff, tmp)
            if Jw is not None:
                Jw[c] = w
        else:
            _translation_rows(Jp[c], w, K)
            if Jw is not None:
                Jw[c] = 0.0


def _base_tool_rows(
    model: DHModel,
    cols: list[FloatArray],
    p: FloatArray,
    P: FloatArray,
    Jp: FloatArray,
    Jw: FloatArray | None,
    diff: FloatArray,
    tmp: FloatArray,
) -> None:
    """The 6 base then 6 tool columns: local increments of ``base`` and of ``tool``.

    A base increment moves the points about the base frame's axes and origin, a tool
    increment about the tool frame's (``cols``, ``p``: the tool frame in the world).
    """
    K = P.shape[0]
    off = model.n_params
    B = model.base
    base_o = B[:3, 3:4]
    for j in range(3):
        w_b = B[:3, j : j + 1]
        _translation_rows(Jp[off + j], w_b, K)
        _rotation_rows(Jp[off + 3 + j], w_b, base_o, P, diff, tmp)
        _translation_rows(Jp[off + 6 + j], cols[j], K)
        _rotation_rows(Jp[off + 9 + j], cols[j], p, P, diff, tmp)
        if Jw is not None:
            Jw[off + j] = 0.0
            Jw[off + 3 + j] = w_b
            Jw[off + 6 + j] = 0.0
            Jw[off + 9 + j] = cols[j]


def _jacobian(
    model: DHModel,
    records: list[_Record],
    cols: list[FloatArray],
    p: FloatArray,
    P: FloatArray,
    angular: bool,
    out: FloatArray | None,
) -> tuple[FloatArray, FloatArray | None]:
    """The points' Jacobian (4 n + 12, 3 K, M) and the angular rows (or None).

    The points' rows are written into ``out`` (of that shape) when given; the angular rows
    (4 n + 12, 3, M) are built only when ``angular``.
    """
    K, _, M = P.shape
    N = model.n_params + 12
    Jp = np.empty((N, 3 * K, M)) if out is None else out
    Jw = np.empty((N, 3, M)) if angular else None
    tmp = np.empty(M)
    diff = np.empty((3, M))
    _chain_rows(records, P, Jp, Jw, diff, tmp)
    _base_tool_rows(model, cols, p, P, Jp, Jw, diff, tmp)
    return Jp, Jw


def _frame_array(frame_list: list[tuple[list[FloatArray], FloatArray]], M: int) -> FloatArray:
    """World poses (M, n + 1, 4, 4) of the frames recorded on the way down."""
    F = np.zeros((M, len(frame_list), 4, 4))
    for i, (fc, fp) in enumerate(frame_list):
        for j in range(3):
            F[:, i, :3, j] = np.broadcast_to(fc[j], (3, M)).T
        F[:, i, :3, 3] = np.broadcast_to(fp, (3, M)).T
        F[:, i, 3, 3] = 1.0
    return F


def chain_pass(
    model: DHModel,
    q: FloatArray,
    *,
    jacobian: bool = True,
    frames: bool = False,
    points: FloatArray | None = None,
    angular: bool = True,
    out: FloatArray | None = None,
) -> ChainPass:
    """Forward kinematics (and optionally the Jacobian) in one vectorised pass.

    Args:
        model: The robot model.
        q: Joint values, shape (M, n) [rad or m], already validated.
        jacobian: Whether to build the Jacobian of the points and the world angular rows
            of the tool frame with respect to the 4 n + 12 parameters.
        frames: Whether to return the world pose of every DH frame 0..n.
        points: Points rigidly attached to the tool, shape (K, 3) [m] in the tool frame,
            whose positions and position Jacobians are wanted (default: the tool origin).
            K may be 0 (angular rows only).
        angular: Whether to build the world angular rows with the Jacobian (``False``:
            ``jacobian_angular`` is None, for callers that measure positions only).
        out: An array (4 n + 12, 3 K, M) to write the points' Jacobian into (it is then
            ``jacobian_points``), e.g. rows of a caller's larger array; default: a new one.

    Returns:
        A :class:`ChainPass`.
    """
    M = q.shape[0]
    qT = np.ascontiguousarray(q.T)
    cols, p = _broadcast_frame(*_split_transform(model.base), M)
    records: list[_Record] | None = [] if jacobian else None
    frame_list: list[tuple[list[FloatArray], FloatArray]] = [(list(cols), p)] if frames else []
    for i in range(model.n_joints):
        p = _link_pass(cols, p, model, i, qT[i], records)
        if frames:
            frame_list.append((list(cols), p))
    cols, p = _broadcast_frame(*_apply_constant(cols, p, model.tool), M)
    P = _tool_points(cols, p, _tool_offsets(points))
    shape = (model.n_params + 12, 3 * P.shape[0], M)
    if jacobian and out is not None and out.shape != shape:
        raise ValueError(f"`out` must have shape {shape}, got {out.shape}")
    Jp = Jw = None
    if records is not None:
        Jp, Jw = _jacobian(model, records, cols, p, P, angular, out)
    return ChainPass(
        position=np.ascontiguousarray(p),
        rotation=np.stack(cols, axis=1),  # (3, 3, M)
        points=P,
        jacobian_points=Jp,
        jacobian_angular=Jw,
        frames=_frame_array(frame_list, M) if frames else None,
    )


@dataclass(frozen=True)
class FKResult:
    """Tool poses of M configurations (and optionally every intermediate DH frame).

    Attributes:
        positions: Tool origins in the world frame, shape (M, 3) [m].
        rotations: Tool orientations in the world frame, shape (M, 3, 3).
        frames: World poses of DH frames 0..n, shape (M, n + 1, 4, 4) (frame 0 is ``base``;
            the tool is not included), or None when not requested.
    """

    positions: FloatArray
    rotations: FloatArray
    frames: FloatArray | None = None

    def quaternions(self) -> FloatArray:
        """Tool orientations as unit quaternions (x, y, z, w), w >= 0, shape (M, 4)."""
        return se3.quat_from_matrix(self.rotations)

    def transforms(self) -> FloatArray:
        """Tool poses as homogeneous transforms ``T_world_tool``, shape (M, 4, 4)."""
        M = self.positions.shape[0]
        T = np.zeros((M, 4, 4))
        T[:, :3, :3] = self.rotations
        T[:, :3, 3] = self.positions
        T[:, 3, 3] = 1.0
        return T


def forward_kinematics(model: DHModel, q: ArrayLike, *, frames: bool = False) -> FKResult:
    """Tool poses for a batch of configurations, in one vectorised pass.

    Args:
        model: The robot model.
        q: Joint values, shape (M, n) or (n,) [rad for revolute, m for prismatic joints],
            or a table whose columns are named after the joints (:func:`as_configurations`).
        frames: Also return the world pose of every DH frame 0..n (for plots).

    Returns:
        An :class:`FKResult` with positions (M, 3) [m] and rotations (M, 3, 3) of the tool
        frame in the world frame (``base · L_1 ··· L_n · tool``).

    Example:
        >>> from kalibrot_pin import DHModel, forward_kinematics
        >>> arm = DHModel([[0, 0, 1.0, 0], [0, 0, 0.5, 0]], "rr")
        >>> forward_kinematics(arm, [0.0, 0.0]).positions.round(3).tolist()
        [[1.5, 0.0, 0.0]]
    """
    qq = as_configurations(model, q)
    cp = chain_pass(model, qq, jacobian=False, frames=frames)
    return FKResult(
        positions=np.ascontiguousarray(cp.position.T),
        rotations=np.ascontiguousarray(np.moveaxis(cp.rotation, -1, 0)),
        frames=cp.frames,
    )


def orientation_rows(
    jac_angular: FloatArray,
    rotation: FloatArray,
    orientation: str,
    reference: FloatArray | None = None,
) -> FloatArray:
    """Convert world angular-velocity rows into the requested orientation rows.

    Args:
        jac_angular: World angular rows, shape (N, 3, M).
        rotation: Tool rotations, shape (3, 3, M) (structure of arrays).
        orientation: One of ``"angular"``, ``"local"``, ``"log"``, ``"quaternion"``.
        reference: For ``"log"``: reference rotations (M, 3, 3), the error is
            ``log(R_ref^T R)``. For ``"quaternion"``: reference quaternions (M, 4) (x, y, z, w)
            whose sign the model quaternion follows.

    Returns:
        Rows of shape (N, 3, M) (or (N, 4, M) for quaternions).
    """
    if orientation == "angular":
        return jac_angular
    # local angular velocity: R^T w ; R[:, j, m] is column j -> (R^T w)_j = col_j . w
    local = np.einsum("ijm,kim->kjm", rotation, jac_angular)
    if orientation == "local":
        return local
    R = np.moveaxis(rotation, -1, 0)  # (M, 3, 3)
    if orientation == "log":
        if reference is None:
            return local
        ref = np.asarray(reference, dtype=float)
        r = se3.log3(np.einsum("mji,mjk->mik", ref, R))
        Jinv = se3.jr_inv(r)  # (M, 3, 3)
        return np.einsum("mab,kbm->kam", Jinv, local)
    if orientation == "quaternion":
        quat = model_quaternions(rotation, reference)  # (M, 4)
        v = quat[:, :3].T  # (3, M)
        s = quat[:, 3]
        w = jac_angular  # (N, 3, M)
        out = np.empty((w.shape[0], 4, w.shape[2]))
        wxv = np.stack(
            [
                w[:, 1] * v[2] - w[:, 2] * v[1],
                w[:, 2] * v[0] - w[:, 0] * v[2],
                w[:, 0] * v[1] - w[:, 1] * v[0],
            ],
            axis=1,
        )
        out[:, 0:3] = 0.5 * (s * w + wxv)
        out[:, 3] = -0.5 * np.einsum("kim,im->km", w, v)
        return out
    raise ProblemError(f"unknown orientation {orientation!r}; expected one of {ORIENTATIONS}")


def model_quaternions(rotation: FloatArray, reference: FloatArray | None = None) -> FloatArray:
    """Quaternions (M, 4) (x, y, z, w) of rotations (3, 3, M), sign-aligned with ``reference``.

    Without a reference the sign gives ``w >= 0``. With a reference (M, 4), each quaternion is
    flipped so that its dot product with the reference is non-negative (a quaternion and its
    negative are the same rotation).
    """
    quat = se3.quat_from_matrix(np.moveaxis(rotation, -1, 0))
    if reference is not None:
        ref = np.asarray(reference, dtype=float)
        flip = np.einsum("mi,mi->m", quat, ref) < 0.0
        quat = np.where(flip[:, None], -quat, quat)
    return quat


def pose_jacobian(
    model: DHModel,
    q: ArrayLike,
    *,
    orientation: str = "angular",
    reference: ArrayLike | None = None,
    base_tool: bool = True,
) -> FloatArray:
    """Analytic Jacobian of the tool pose with respect to every geometric parameter.

    Args:
        model: The robot model.
        q: Joint values, shape (M, n) or (n,), or a table whose columns are named after the
            joints (:func:`as_configurations`).
        orientation: Form of the orientation rows: ``"angular"`` (world angular velocity),
            ``"local"`` (tool-frame angular velocity), ``"log"`` (rotation-vector error
            ``log(R_ref^T R)``), ``"quaternion"`` (4 rows, ``qx, qy, qz, qw``) or ``"none"``.
        reference: Reference rotations (M, 3, 3) for ``"log"`` or quaternions (M, 4) for
            ``"quaternion"`` (see :func:`orientation_rows`); a table of quaternions is read
            by its column names ``qx, qy, qz, qw``.
        base_tool: Include the 6 base and 6 tool columns after the 4 n DH columns.

    Returns:
        Array of shape (M, rows, 4 n [+ 12]) with rows = 3 + 3 (or 3 + 4 for quaternions,
        3 for ``"none"``). Position rows are in metres per unit parameter, in the world frame.

    Raises:
        ProblemError: Unknown ``orientation`` (a ``ValueError``).

    Example:
        >>> from kalibrot_pin import DHModel, pose_jacobian
        >>> arm = DHModel([[0, 0, 1.0, 0]], "r")
        >>> pose_jacobian(arm, [0.0], orientation="none", base_tool=False)[0].round(3).tolist()
        [[0.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]
    """
    if orientation not in ORIENTATIONS:
        raise ProblemError(f"unknown orientation {orientation!r}; expected one of {ORIENTATIONS}")
    qq = as_configurations(model, q)
    cp = chain_pass(model, qq, jacobian=True)
    J = cp.jacobian
    assert J is not None
    if not base_tool:
        J = J[: model.n_params]
    pos = J[:, 0:3]
    if orientation == "none":
        rows = pos
    else:
        ref = None if reference is None else np.asarray(_quaternion_table(reference), dtype=float)
        rot = orientation_rows(J[:, 3:6], cp.rotation, orientation, ref)
        rows = np.concatenate([pos, rot], axis=1)
    return np.ascontiguousarray(np.moveaxis(rows, (0, 1, 2), (2, 1, 0)))

"""The DH robot model: an immutable value type with Kalibrot's parameter order.

Conventions
-----------
Per joint ``i`` the model holds four numbers, stored in the columns
``(d, theta, a, alpha)`` of :attr:`DHModel.params` (Kalibrot's order; metres and
radians). A revolute joint adds ``q_i`` to ``theta_i``; a prismatic joint adds
``q_i`` to ``d_i``. The link transform is

* ``standard`` (distal, the paper's equation 1): ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``;
* ``modified`` (proximal, Craig): ``Rx(alpha) Tx(a) Rz(theta) Tz(d)``, where ``a_i`` and
  ``alpha_i`` describe the link *before* joint ``i`` (Craig's ``a_{i-1}``, ``alpha_{i-1}``).

A link may use **Hayati's variant**, for a joint axis (nearly) parallel to the
previous one, where ``d`` is ill-defined: the first column then holds ``beta``,
a rotation about y that replaces ``d``:

* standard Hayati: ``Rz(theta) Tx(a) Rx(alpha) Ry(beta)``;
* modified Hayati: ``Rx(alpha) Tx(a) Ry(beta) Rz(theta)``.

Hayati links must be revolute. The tool pose in the world (measurement or base)
frame is ``T_world_tool = base · L_1(q_1) ··· L_n(q_n) · tool``.

Transforms are named ``T_a_b``: the pose of frame ``b`` in frame ``a`` (maps ``b``
coordinates to ``a`` coordinates), the reading of Pinocchio's ``oMi``.

Flat parameter names are ``d1, theta1, a1, alpha1, d2, ...`` (``beta<i>`` in place of
``d<i>`` on Hayati links), in the order of ``params.reshape(-1)``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import ConventionError, ModelError

FloatArray = NDArray[np.float64]
Convention = Literal["standard", "modified"]
JointType = Literal["revolute", "prismatic"]

CONVENTIONS: tuple[str, ...] = ("standard", "modified")
JOINT_TYPES: tuple[str, ...] = ("revolute", "prismatic")
PARAMS_PER_LINK = 4
BASE_TOOL_NAMES: tuple[str, ...] = (
    "base_x", "base_y", "base_z", "base_rx", "base_ry", "base_rz",
    "tool_x", "tool_y", "tool_z", "tool_rx", "tool_ry", "tool_rz",
)  # fmt: skip

_JOINT_TYPE_ALIASES = {
    "r": "revolute",
    "revolute": "revolute",
    "continuous": "revolute",
    "p": "prismatic",
    "prismatic": "prismatic",
}


def _frozen_array(value: ArrayLike, name: str, shape: tuple[int, ...]) -> FloatArray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ModelError(f"`{name}` must be numeric, got {value!r}") from err
    if arr.shape != shape:
        raise ModelError(f"`{name}` must have shape {shape}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


def _check_transform(T: FloatArray, name: str) -> None:
    if not np.all(np.isfinite(T)):
        raise ModelError(f"`{name}` has non-finite entries")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-12):
        raise ModelError(f"`{name}` last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > 1e-6 or np.linalg.det(R) < 0.0:
        raise ModelError(
            f"`{name}` rotation part is not a rotation (orthonormality error {err:.2e})"
        )


def _params_array(value: ArrayLike) -> FloatArray:
    """The DH table as a new float array (n, 4), n >= 1 (not yet checked for finiteness)."""
    try:
        params = np.array(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ModelError(f"`params` must be a numeric (n, 4) array: {err}") from err
    if params.ndim != 2 or params.shape[1] != PARAMS_PER_LINK or params.shape[0] < 1:
        raise ModelError(
            f"`params` must have shape (n, 4) with n >= 1 (columns d, theta, a, alpha), "
            f"got {params.shape}"
        )
    return params


def _hayati_flags(hayati: Sequence[bool], n: int) -> tuple[bool, ...]:
    """Per link whether it is a Hayati link (default: none), checked to have n entries."""
    flags = tuple(bool(h) for h in hayati) if len(hayati) else (False,) * n
    if len(flags) != n:
        raise ModelError(f"`hayati` has {len(flags)} entries but the model has {n} links")
    return flags


def _joint_names(joint_names: Sequence[str], n: int) -> tuple[str, ...]:
    """The n joint names as strings (default ``q1 .. qn``), checked to be unique."""
    names = (
        tuple(str(s) for s in joint_names)
        if len(joint_names)
        else tuple(f"q{i + 1}" for i in range(n))
    )
    if len(names) != n:
        raise ModelError(f"`joint_names` has {len(names)} entries but the model has {n} joints")
    if len(set(names)) != n:
        dup = sorted({s for s in names if names.count(s) > 1})
        raise ModelError(f"`joint_names` must be unique; repeated: {dup}")
    return names


def _check_finite(params: FloatArray, hayati: Sequence[bool]) -> None:
    """Raise ModelError naming every DH parameter that is not finite."""
    pnames = _parameter_names(hayati)
    bad = ~np.isfinite(params.reshape(-1))
    if np.any(bad):
        which = [pnames[k] for k in np.flatnonzero(bad)]
        raise ModelError(f"DH parameters must be finite; not finite: {', '.join(which)}")


def _check_hayati_joints(
    hayati: Sequence[bool], joint_types: Sequence[str], names: Sequence[str]
) -> None:
    """Raise ConventionError for the first Hayati link whose joint is not revolute."""
    for i, (h, jt) in enumerate(zip(hayati, joint_types, strict=True)):
        if h and jt != "revolute":
            raise ConventionError(
                f"link {i + 1} ({names[i]}): Hayati's variant needs a revolute joint"
            )


def _joint_limits(value: ArrayLike, names: Sequence[str]) -> FloatArray:
    """The joint limits as a read-only (n, 2) array, lower <= upper, no NaN."""
    lim = _frozen_array(value, "joint_limits", (len(names), 2))
    if np.any(np.isnan(lim)):
        raise ModelError("`joint_limits` contains NaN")
    bad_rows = np.flatnonzero(lim[:, 0] > lim[:, 1])
    if bad_rows.size:
        i = int(bad_rows[0])
        raise ModelError(
            f"joint {names[i]}: lower limit {lim[i, 0]} is above upper limit {lim[i, 1]}"
        )
    return lim


def parse_joint_types(joint_types: str | Sequence[str]) -> tuple[str, ...]:
    """Normalise joint types: ``"rrp"`` or ``["revolute", "prismatic"]`` -> full names."""
    items: Sequence[str] = list(joint_types) if isinstance(joint_types, str) else joint_types
    out = []
    for i, jt in enumerate(items):
        key = str(jt).strip().lower()
        if key not in _JOINT_TYPE_ALIASES:
            raise ModelError(
                f"joint {i + 1}: unknown joint type {jt!r}; expected one of 'revolute' ('r'), "
                "'prismatic' ('p')"
            )
        out.append(_JOINT_TYPE_ALIASES[key])
    return tuple(out)


@dataclass(frozen=True, eq=False)
class DHModel:
    """A serial robot described link by link with DH parameters (immutable).

    Attributes:
        params: DH parameters, shape (n, 4), columns ``(d, theta, a, alpha)`` in metres and
            radians; on Hayati links column 0 holds ``beta`` [rad] instead of ``d``.
        joint_types: Per joint ``"revolute"`` or ``"prismatic"``, length n.
        convention: ``"standard"`` (distal) or ``"modified"`` (Craig, proximal).
        hayati: Per link, whether Hayati's variant is used (length n, default all False).
        base: ``T_world_0``, pose of the DH base frame 0 in the world frame, shape (4, 4).
        tool: ``T_n_tool``, pose of the tool frame in the last DH frame n, shape (4, 4).
        joint_names: Names of the joints, length n (default ``q1 .. qn``).
        joint_limits: Optional (n, 2) lower and upper joint limits [rad or m].
        name: Optional robot name, used in reports and generated URDFs.
    """

    params: FloatArray
    joint_types: tuple[str, ...]
    convention: str = "standard"
    hayati: tuple[bool, ...] = ()
    base: FloatArray = field(default_factory=lambda: np.eye(4))
    tool: FloatArray = field(default_factory=lambda: np.eye(4))
    joint_names: tuple[str, ...] = ()
    joint_limits: FloatArray | None = None
    name: str = "robot"

    def __post_init__(self) -> None:
        params = _params_array(self.params)
        n = params.shape[0]
        jt = parse_joint_types(self.joint_types)
        if len(jt) != n:
            raise ModelError(f"`joint_types` has {len(jt)} entries but `params` has {n} rows")
        if self.convention not in CONVENTIONS:
            raise ConventionError(
                f"unknown DH convention {self.convention!r}; expected one of {CONVENTIONS}"
            )
        hayati = _hayati_flags(self.hayati, n)
        names = _joint_names(self.joint_names, n)
        object.__setattr__(self, "joint_types", jt)
        object.__setattr__(self, "hayati", hayati)
        object.__setattr__(self, "joint_names", names)
        _check_finite(params, hayati)
        _check_hayati_joints(hayati, jt, names)
        params.setflags(write=False)
        object.__setattr__(self, "params", params)
        base = _frozen_array(self.base, "base", (4, 4))
        tool = _frozen_array(self.tool, "tool", (4, 4))
        _check_transform(base, "base")
        _check_transform(tool, "tool")
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "tool", tool)
        if self.joint_limits is not None:
            object.__setattr__(self, "joint_limits", _joint_limits(self.joint_limits, names))

    # ------------------------------------------------------------------ views
    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return int(self.params.shape[0])

    @property
    def n_params(self) -> int:
        """Number of DH parameters, 4 n."""
        return PARAMS_PER_LINK * self.n_joints

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Flat DH parameter names ``d1, theta1, a1, alpha1, ...`` (``beta<i>`` on Hayati links)."""
        return _parameter_names(self.hayati)

    @property
    def joint_offset_names(self) -> tuple[str, ...]:
        """Names of the joint zero offsets (n,), the parameters the joint values add to.

        ``theta<i>`` of a revolute joint, ``d<i>`` of a prismatic one. Estimating only these (``calibrate(..., estimate=model.joint_offset_names)``, CLI
        ``--estimate offsets``) is the smallest calibration, for small datasets.
        """
        return tuple(
            f"{'d' if t == 'prismatic' else 'theta'}{i + 1}" for i, t in enumerate(self.joint_types)
        )

    @property
    def vector(self) -> FloatArray:
        """The DH parameters as a flat vector (4 n,), in :attr:`parameter_names` order."""
        return self.params.reshape(-1).copy()

    @property
    def is_prismatic(self) -> NDArray[np.bool_]:
        """Boolean mask (n,) of prismatic joints."""
        return np.array([t == "prismatic" for t in self.joint_types])

    def with_vector(self, x: ArrayLike) -> DHModel:
        """Return a copy whose DH parameters are the flat vector ``x`` (4 n,)."""
        arr = np.asarray(x, dtype=float)
        if arr.shape != (self.n_params,):
            raise ModelError(
                f"parameter vector must have shape ({self.n_params},), got {arr.shape}"
            )
        return dataclasses.replace(self, params=arr.reshape(self.n_joints, PARAMS_PER_LINK))

    def replace(self, **changes: object) -> DHModel:
        """Return a copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    @classmethod
    def from_vector(
        cls,
        x: ArrayLike,
        joint_types: str | Sequence[str],
        **kwargs: object,
    ) -> DHModel:
        """Build a model from a flat parameter vector ``[d1 theta1 a1 alpha1 d2 ...]`` (4 n,)."""
        arr = np.asarray(x, dtype=float)
        if arr.ndim != 1 or arr.size % PARAMS_PER_LINK:
            raise ModelError(f"parameter vector length must be a multiple of 4, got {arr.shape}")
        return cls(
            params=arr.reshape(-1, PARAMS_PER_LINK),
            joint_types=tuple(joint_types),
            **kwargs,  # type: ignore[arg-type]
        )

    def neutral_configuration(self) -> FloatArray:
        """The zero joint configuration (n,)."""
        return np.zeros(self.n_joints)

    def __repr__(self) -> str:
        types = "".join("p" if t == "prismatic" else "r" for t in self.joint_types)
        hay = [i + 1 for i, h in enumerate(self.hayati) if h]
        extra = f", hayati links {hay}" if hay else ""
        return f"DHModel({self.name!r}, {self.convention}, joints {types!r}{extra})"

    def allclose(self, other: DHModel, atol: float = 1e-12) -> bool:
        """Whether two models have the same structure and parameters within ``atol``."""
        return (
            self.joint_types == other.joint_types
            and self.convention == other.convention
            and self.hayati == other.hayati
            and bool(np.allclose(self.params, other.params, atol=atol, rtol=0.0))
            and bool(np.allclose(self.base, other.base, atol=atol, rtol=0.0))
            and bool(np.allclose(self.tool, other.tool, atol=atol, rtol=0.0))
        )


def _parameter_names(hayati: Sequence[bool]) -> tuple[str, ...]:
    names = []
    for i, h in enumerate(hayati):
        k = i + 1
        names += [f"beta{k}" if h else f"d{k}", f"theta{k}", f"a{k}", f"alpha{k}"]
    return tuple(names)


# ---------------------------------------------------------------------------
# Elementary structure of a link, shared by kinematics and the Pinocchio bridge.
# Each link is a product of elementary motions (kind, axis, column) where kind is
# "R" (rotation) or "T" (translation), axis 0/1/2 = x/y/z, column indexes params
# (or -1 for no parameter). ``joint_at`` is the position of the elementary the joint
# variable adds to.
@dataclass(frozen=True)
class LinkStructure:
    """Elementary motions of one link (private helper, exposed for the Pinocchio bridge)."""

    elements: tuple[tuple[str, int, int], ...]
    joint_at: int


def link_structure(convention: str, joint_type: str, hayati: bool) -> LinkStructure:
    """The elementary motions of a link: ``((kind, axis, column), ...)`` and the joint's slot."""
    revolute = joint_type == "revolute"
    if convention == "standard":
        if hayati:
            return LinkStructure((("R", 2, 1), ("T", 0, 2), ("R", 0, 3), ("R", 1, 0)), 0)
        return LinkStructure(
            (("R", 2, 1), ("T", 2, 0), ("T", 0, 2), ("R", 0, 3)), 0 if revolute else 1
        )
    if convention == "modified":
        if hayati:
            return LinkStructure((("R", 0, 3), ("T", 0, 2), ("R", 1, 0), ("R", 2, 1)), 3)
        return LinkStructure(
            (("R", 0, 3), ("T", 0, 2), ("R", 2, 1), ("T", 2, 0)), 2 if revolute else 3
        )
    raise ConventionError(f"unknown DH convention {convention!r}; expected one of {CONVENTIONS}")


def elementary_matrix(kind: str, axis: int, value: float) -> FloatArray:
    """(4, 4) transform of one elementary motion: rotation [rad] or translation [m] on an axis."""
    T = np.eye(4)
    if kind == "T":
        T[axis, 3] = value
        return T
    c, s = math.cos(value), math.sin(value)
    a, b = (axis + 1) % 3, (axis + 2) % 3
    T[a, a] = c
    T[a, b] = -s
    T[b, a] = s
    T[b, b] = c
    return T


def link_transform(model: DHModel, i: int, q: float = 0.0) -> FloatArray:
    """(4, 4) transform ``T_{i-1}_{i}`` of link ``i`` (0-based) at joint value ``q``."""
    st = link_structure(model.convention, model.joint_types[i], model.hayati[i])
    T = np.eye(4)
    for k, (kind, axis, col) in enumerate(st.elements):
        value = model.params[i, col] if col >= 0 else 0.0
        if k == st.joint_at:
            value = value + q
        T = T @ elementary_matrix(kind, axis, value)
    return T


def split_link(model: DHModel, i: int) -> tuple[FloatArray, str, int, FloatArray]:
    """Split link ``i`` as ``pre · J(q) · post`` with constant ``pre`` and ``post`` (4, 4).

    Returns ``(pre, kind, axis, post)`` where ``J`` is the joint's elementary motion
    (``kind`` "R" or "T" about/along ``axis``). Used to place Pinocchio joints.
    """
    st = link_structure(model.convention, model.joint_types[i], model.hayati[i])
    pre = np.eye(4)
    post = np.eye(4)
    kind_j, axis_j = st.elements[st.joint_at][:2]
    for k, (kind, axis, col) in enumerate(st.elements):
        value = model.params[i, col] if col >= 0 else 0.0
        E = elementary_matrix(kind, axis, value)
        if k <= st.joint_at:
            pre = pre @ E
        else:
            post = post @ E
    return pre, kind_j, axis_j, post

"""URDF -> DH: extract the serial chain between two URDF frames as an exact :class:`DHModel`.

:func:`dh_from_urdf` reads a URDF (a file or an XML string), walks the kinematic tree
from a base link down to a tip frame (a link, or a joint: the joint's child link), skips
fixed joints, ignores branches (gripper fingers, sensors, other limbs) and builds a DH
model whose forward kinematics equals the URDF's for every configuration.

Conventions
-----------
* The DH model's **world frame is the base link frame**: ``model.base`` is
  ``T_baselink_DH0`` and ``model.tool`` is ``T_DHn_tip``.
* **DH q equals the URDF joint value** (``q_dh == q_urdf``, no sign or offset), also for
  negative or non-z axes: the DH z axis of each joint is taken along the URDF's signed
  axis, so CSV columns are URDF joint values. :meth:`URDFChain.to_dh_q` only validates.
* Joint axis lines are computed at the zero configuration; successive frames follow the
  common normal of consecutive axis lines (skew, intersecting, parallel and coincident
  cases, with ``|z1 x z2|^2`` as denominator so nearly parallel axes do not cancel).
* Consecutive axes parallel within ``parallel_tolerance`` make classic DH ill-defined
  (the common normal slides or lands metres away). For a revolute joint the link then
  uses **Hayati's variant** (``beta`` about y replaces ``d``): in the standard
  convention link ``i`` when axes ``i`` and ``i + 1`` are parallel, in the modified
  convention link ``i + 1``. :attr:`URDFChain.hayati_links` lists them (1-based).
* Per body, :attr:`URDFChain.link_offsets` holds the constant ``T_DHk_linkk`` between DH
  frame ``k`` and the URDF link frame moved by joint ``k`` (``k = 0``: the base link).

Continuous joints (``nq = 2`` in Pinocchio) are one revolute DH joint; use
:meth:`URDFChain.pinocchio_configuration` to build Pinocchio configurations.
"""

from __future__ import annotations

import logging
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin import _se3
from kalibrot_pin.dh import CONVENTIONS, DHModel, link_transform, split_link
from kalibrot_pin.exceptions import ConventionError, DatasetError, FrameNotFound, URDFError

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio

FloatArray = NDArray[np.float64]
logger = logging.getLogger(__name__)

MOVING_TYPES: tuple[str, ...] = ("revolute", "continuous", "prismatic")
KNOWN_TYPES: tuple[str, ...] = (
    "revolute",
    "continuous",
    "prismatic",
    "fixed",
    "floating",
    "planar",
)
DEFAULT_PARALLEL_TOLERANCE = 0.05  # rad
_EPS_PAR = 1e-12  # |z1 x z2| below this: numerically exactly parallel
_EPS_SMALL = 1e-9  # m: offsets below this keep a "nice" angle and a signed tiny length
_EPS_TINY = 1e-14  # m: rounding noise


# ----------------------------------------------------------------------------- parsing
@dataclass(frozen=True)
class URDFJoint:
    """One ``<joint>`` of a URDF, as parsed (SI units).

    Attributes:
        name: Joint name.
        type: URDF joint type (``revolute``, ``continuous``, ``prismatic``, ``fixed``, ...).
        parent: Parent link name.
        child: Child link name.
        origin: ``T_parent_joint`` (= pose of the child link frame at q = 0), shape (4, 4).
        axis: Unit joint axis in the joint (child) frame, shape (3,).
        limits: ``(lower, upper)`` [rad or m]; ``(-inf, inf)`` when absent or continuous.
        mimic: Name of the mimicked joint, or None.
    """

    name: str
    type: str
    parent: str
    child: str
    origin: FloatArray
    axis: FloatArray
    limits: tuple[float, float]
    mimic: str | None = None

    def motion(self, q: float) -> FloatArray:
        """(4, 4) motion of the joint at value ``q`` (rotation about / translation along axis)."""
        if self.type in ("revolute", "continuous"):
            return _se3.transform(_se3.exp3(self.axis * q))
        if self.type == "prismatic":
            return _se3.transform(None, self.axis * q)
        return np.eye(4)


@dataclass(frozen=True)
class URDFTree:
    """The kinematic tree of a URDF (links and joints), parsed once.

    Attributes:
        name: Robot name (``<robot name>``).
        links: Link names, in file order.
        joints: Joints by name (top-level ``<joint>`` elements only).
        parent_joint: For each child link, the name of its parent joint.
        source: File path or ``"<string>"``, for messages.
    """

    name: str
    links: tuple[str, ...]
    joints: dict[str, URDFJoint]
    parent_joint: dict[str, str]
    source: str

    @property
    def roots(self) -> tuple[str, ...]:
        """Links without a parent joint."""
        return tuple(lk for lk in self.links if lk not in self.parent_joint)

    def path_to(self, link: str) -> list[str]:
        """Joint names from the root of ``link``'s tree down to ``link``."""
        out: list[str] = []
        seen = {link}
        while link in self.parent_joint:
            jn = self.parent_joint[link]
            out.append(jn)
            link = self.joints[jn].parent
            if link in seen:  # pragma: no cover - excluded by the single-parent check
                raise URDFError(f"{self.source}: kinematic loop through link {link!r}")
            seen.add(link)
        return out[::-1]


def _floats(text: str | None, n: int, default: Sequence[float], where: str) -> FloatArray:
    if text is None:
        return np.array(default, dtype=float)
    parts = text.replace(",", " ").split()
    try:
        vals = np.array([float(s) for s in parts], dtype=float)
    except ValueError:
        vals = np.array([])
    if vals.shape != (n,) or not np.all(np.isfinite(vals)):
        raise URDFError(f"{where}: expected {n} finite numbers, got {text!r}")
    return vals


def _origin_matrix(elem: ET.Element | None, where: str) -> FloatArray:
    if elem is None:
        return np.eye(4)
    xyz = _floats(elem.get("xyz"), 3, (0.0, 0.0, 0.0), f"{where} <origin xyz>")
    rpy = _floats(elem.get("rpy"), 3, (0.0, 0.0, 0.0), f"{where} <origin rpy>")
    return _se3.transform(_se3.matrix_from_rpy(rpy), xyz)


def _read_source(urdf: str | os.PathLike[str]) -> tuple[str, Path | None]:
    """Return ``(xml_text, path or None)`` for a file path or an XML string."""
    if isinstance(urdf, str) and ("<" in urdf or "\n" in urdf):
        # XML text (a file name has neither a tag nor a line break): parse errors name it
        return urdf.lstrip("\ufeff"), None  # a UTF-8 BOM is not part of the XML
    path = Path(urdf)
    if not path.is_file():
        shown = str(path) if len(str(path)) <= 200 else str(path)[:200] + "..."
        raise URDFError(f"URDF file not found: {shown}")
    try:
        return path.read_text(encoding="utf-8-sig"), path
    except (OSError, UnicodeDecodeError) as err:
        raise URDFError(f"cannot read URDF file {path}: {err}") from err


def parse_urdf(text: str, source: str = "<string>") -> URDFTree:
    """Parse URDF XML text into a :class:`URDFTree` (no meshes are loaded).

    Args:
        text: The URDF XML text.
        source: File name used in error messages.

    Raises:
        URDFError: Malformed XML, a joint referring to an unknown link, a link with two
            parent joints (a loop), a bad number or a zero-length axis.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise URDFError(f"{source}: malformed XML: {err}") from err
    if root.tag != "robot":
        raise URDFError(f"{source}: root element is <{root.tag}>, expected <robot>")
    links: list[str] = []
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise URDFError(f"{source}: a <link> has no name")
        if name in links:
            raise URDFError(f"{source}: link {name!r} is defined twice")
        links.append(name)
    link_set = set(links)
    joints: dict[str, URDFJoint] = {}
    parent_joint: dict[str, str] = {}
    for el in root.findall("joint"):
        name = el.get("name")
        if not name:
            raise URDFError(f"{source}: a <joint> has no name")
        where = f"{source}: joint {name!r}"
        if name in joints:
            raise URDFError(f"{where} is defined twice")
        jtype = el.get("type", "")
        if jtype not in KNOWN_TYPES:
            raise URDFError(f"{where}: unknown type {jtype!r}; expected one of {KNOWN_TYPES}")
        pe, ce = el.find("parent"), el.find("child")
        parent = pe.get("link") if pe is not None else None
        child = ce.get("link") if ce is not None else None
        if not parent or not child:
            raise URDFError(f"{where}: needs <parent link=...> and <child link=...>")
        for role, lk in (("parent", parent), ("child", child)):
            if lk not in link_set:
                raise URDFError(f"{where}: {role} link {lk!r} is not defined")
        if child in parent_joint:
            raise URDFError(
                f"{where}: link {child!r} is already the child of joint {parent_joint[child]!r} "
                "(a kinematic loop; a URDF must be a tree)"
            )
        axis = np.array([1.0, 0.0, 0.0])
        if jtype in MOVING_TYPES:
            ae = el.find("axis")
            axis = _floats(ae.get("xyz") if ae is not None else None, 3, (1.0, 0.0, 0.0),
                           f"{where} <axis xyz>")  # fmt: skip
            norm = float(np.linalg.norm(axis))
            if norm < 1e-9:
                raise URDFError(f"{where}: zero-length <axis xyz={ae.get('xyz')!r}>")  # type: ignore[union-attr]
            axis = axis / norm
        lo, hi = -math.inf, math.inf
        le = el.find("limit")
        if le is not None and jtype in ("revolute", "prismatic"):
            lo = float(_floats(le.get("lower"), 1, (0.0,), f"{where} <limit lower>")[0])
            hi = float(_floats(le.get("upper"), 1, (0.0,), f"{where} <limit upper>")[0])
            if lo > hi:
                raise URDFError(f"{where}: <limit> lower {lo} is above upper {hi}")
        me = el.find("mimic")
        joints[name] = URDFJoint(
            name=name,
            type=jtype,
            parent=parent,
            child=child,
            origin=_origin_matrix(el.find("origin"), where),
            axis=axis,
            limits=(lo, hi),
            mimic=me.get("joint") if me is not None else None,
        )
        parent_joint[child] = name
    if not links:
        raise URDFError(f"{source}: no <link> element")
    return URDFTree(
        name=root.get("name", "robot"),
        links=tuple(links),
        joints=joints,
        parent_joint=parent_joint,
        source=source,
    )


# ----------------------------------------------------------------------------- geometry
def _unit(v: FloatArray) -> FloatArray:
    return v / np.linalg.norm(v)


def _perp_unit(v: FloatArray, z: FloatArray) -> FloatArray | None:
    """Component of ``v`` perpendicular to unit ``z``, normalised (None if too small)."""
    w = v - (v @ z) * z
    n = float(np.linalg.norm(w))
    return w / n if n > 1e-6 else None


def _frame(origin: FloatArray, x: FloatArray, z: FloatArray) -> FloatArray:
    """(4, 4) frame with unit z, x made exactly orthogonal to z."""
    z = _unit(z)
    x = _unit(x - (x @ z) * z)
    return _se3.transform(np.column_stack([x, np.cross(z, x), z]), origin)


def _project_on_line(point: FloatArray, p: FloatArray, u: FloatArray) -> FloatArray:
    return p + ((point - p) @ u) * u


def _common_normal(
    p1: FloatArray, u1: FloatArray, p2: FloatArray, u2: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Feet ``(f1, f2)`` of the common normal of two non-parallel lines (unit directions).

    Solved in the frame where line 1 is the z axis, with ``|u1 x u2|^2`` as denominator.
    """
    c = np.cross(u1, u2)
    D = float(c @ c)
    w = p2 - p1
    # components of u2 and w perpendicular to u1
    u2p = u2 - (u2 @ u1) * u1
    wp = w - (w @ u1) * u1
    k = float(wp @ u2p) / D
    f2 = p2 - k * u2
    f1 = p1 + ((f2 - p1) @ u1) * u1
    return f1, f2


def _rot_z(theta: float) -> FloatArray:
    return _se3.rot_z(theta)


def _standard_link(
    p: FloatArray, u: FloatArray, hayati: bool, parallel: bool
) -> tuple[float, float, float, float]:
    """Standard DH parameters of a link from the next axis line in the link's frame i-1.

    Args:
        p: A point of axis i+1 in frame i-1 coordinates [m].
        u: Unit direction of axis i+1 in frame i-1 coordinates.
        hayati: Use Hayati's variant (``Rz(theta) Tx(a) Rx(alpha) Ry(beta)``).
        parallel: The axes are exactly parallel (choose the common normal with ``d = 0``).

    Returns:
        ``(d or beta, theta, a, alpha)``.
    """
    if hayati or parallel:
        # point of axis i+1 in the plane z = 0 of frame i-1
        s = -p[2] / u[2]
        f = p + s * u
        if abs(f[1]) < _EPS_TINY:
            theta, a = 0.0, float(f[0])
        else:
            theta, a = math.atan2(f[1], f[0]), float(math.hypot(f[0], f[1]))
        up = _rot_z(-theta) @ u
        alpha = math.atan2(-up[1], up[2])
        if hayati:
            beta = math.atan2(up[0], math.hypot(up[1], up[2]))
            return beta, theta, a, alpha
        return 0.0, theta, a, alpha
    D = u[0] ** 2 + u[1] ** 2
    k = (p[0] * u[0] + p[1] * u[1]) / D
    d = float(p[2] - u[2] * k)
    nx, ny = p[0] - k * u[0], p[1] - k * u[1]
    a = math.hypot(nx, ny)
    cx, cy = -u[1], u[0]  # e_z x u: exact direction of the normal, precise unless parallel
    if a >= math.sqrt(D):
        theta = math.atan2(ny, nx)
    else:
        theta = math.atan2(cy, cx)
        if a > _EPS_SMALL:  # x from the normal's sign (a > 0)
            if nx * cx + ny * cy < 0:
                theta = theta - math.copysign(math.pi, theta)
        elif abs(theta) > math.pi / 2:  # intersecting: the x closest to the previous one
            theta = theta - math.copysign(math.pi, theta)
        a = nx * math.cos(theta) + ny * math.sin(theta)
    up = _rot_z(-theta) @ u
    alpha = math.atan2(-up[1], up[2])
    return d, theta, float(a), alpha


def _modified_params(T: FloatArray, hayati: bool) -> tuple[float, float, float, float]:
    """Modified DH parameters ``(d or beta, theta, a, alpha)`` of a link transform T (4, 4)."""
    R, p = T[:3, :3], T[:3, 3]
    if hayati:
        alpha = math.atan2(-R[1, 2], R[2, 2])
        beta = math.atan2(R[0, 2], math.hypot(R[1, 2], R[2, 2]))
        M = (_se3.rot_x(alpha) @ _se3.rot_y(beta)).T @ R
        theta = math.atan2(M[1, 0], M[0, 0])
        return beta, theta, float(p[0]), alpha
    alpha = math.atan2(-R[1, 2], R[2, 2])
    theta = math.atan2(-R[0, 1], R[0, 0])
    d = -math.sin(alpha) * p[1] + math.cos(alpha) * p[2]
    return float(d), theta, float(p[0]), alpha


@dataclass(frozen=True)
class _Axes:
    points: FloatArray  # (n, 3) in the base link frame
    dirs: FloatArray  # (n, 3) unit, signed as the URDF axis


def _first_frame(p1: FloatArray, u1: FloatArray) -> FloatArray:
    """DH frame 0: z along axis 1, origin at the base origin's projection, x from base x."""
    origin = _project_on_line(np.zeros(3), p1, u1)
    x = _perp_unit(np.array([1.0, 0.0, 0.0]), u1)
    if x is None:
        x = _perp_unit(np.array([0.0, 1.0, 0.0]), u1)
    assert x is not None
    return _frame(origin, x, u1)


def _last_x(T_tip: FloatArray, z: FloatArray, fallback: FloatArray) -> FloatArray:
    for v in (T_tip[:3, 0], T_tip[:3, 1], fallback):
        x = _perp_unit(v, z)
        if x is not None:
            return x
    raise AssertionError("unreachable")  # pragma: no cover


def _build_standard(
    axes: _Axes, revolute: Sequence[bool], T_tip: FloatArray, tol: float, use_hayati: bool
) -> tuple[FloatArray, FloatArray, tuple[bool, ...]]:
    n = axes.points.shape[0]
    params = np.zeros((n, 4))
    hay = [False] * n
    F = _first_frame(axes.points[0], axes.dirs[0])
    base = F.copy()
    for i in range(n):
        R, o = F[:3, :3], F[:3, 3]
        if i < n - 1:
            p = R.T @ (axes.points[i + 1] - o)
            u = R.T @ axes.dirs[i + 1]
            sin_angle = math.hypot(u[0], u[1])
            parallel = sin_angle < _EPS_PAR
            h = use_hayati and revolute[i] and sin_angle < math.sin(tol) and abs(u[2]) > 0
            if not h and not parallel and sin_angle < math.sin(tol):
                logger.warning(
                    "axes %d and %d are nearly parallel (%.2e rad) but link %d cannot use "
                    "Hayati's variant; the common normal may be far away",
                    i + 1, i + 2, sin_angle, i + 1,
                )  # fmt: skip
            params[i] = _standard_link(p, u, h, parallel and not h)
            hay[i] = h
        else:
            Tloc = _se3.inverse(F) @ T_tip
            tp = Tloc[:3, 3]
            tx = _last_x(Tloc, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
            params[i] = (tp[2], math.atan2(tx[1], tx[0]), 0.0, 0.0)
        probe = DHModel(params[i : i + 1], ("revolute",), hayati=(hay[i],))
        F = F @ link_transform(probe, 0, 0.0)
    return params, base, tuple(hay)


def _build_modified(
    axes: _Axes, revolute: Sequence[bool], T_tip: FloatArray, tol: float, use_hayati: bool
) -> tuple[FloatArray, FloatArray, tuple[bool, ...]]:
    n = axes.points.shape[0]
    P, U = axes.points, axes.dirs
    hay = [False] * n  # link index (0-based) using Hayati
    parallel = [False] * n  # pair (i, i+1) exactly parallel
    for i in range(n - 1):
        s = float(np.linalg.norm(np.cross(U[i], U[i + 1])))
        parallel[i] = s < _EPS_PAR
        hay[i + 1] = use_hayati and revolute[i + 1] and s < math.sin(tol)
        if not hay[i + 1] and not parallel[i] and s < math.sin(tol):
            logger.warning(
                "axes %d and %d are nearly parallel (%.2e rad) but link %d cannot use "
                "Hayati's variant; the common normal may be far away",
                i + 1, i + 2, s, i + 2,
            )  # fmt: skip
    origins = np.zeros((n, 3))
    feet_next = [np.zeros(3)] * n  # foot on axis i+1 of the normal leaving axis i
    origins[n - 1] = _project_on_line(T_tip[:3, 3], P[n - 1], U[n - 1])
    for i in range(n - 2, -1, -1):
        if hay[i + 1] or parallel[i]:
            origins[i] = _project_on_line(origins[i + 1], P[i], U[i])
            feet_next[i] = origins[i + 1]
        else:
            f1, f2 = _common_normal(P[i], U[i], P[i + 1], U[i + 1])
            origins[i] = f1
            feet_next[i] = f2
    F0 = _first_frame(P[0], U[0])
    frames = [F0]
    x_prev = F0[:3, 0]
    for i in range(n):
        z = U[i]
        if i == n - 1:
            x = _last_x(T_tip, z, x_prev)
        else:
            v = feet_next[i] - origins[i]
            c = np.cross(z, U[i + 1])
            nv, nc = float(np.linalg.norm(v)), float(np.linalg.norm(c))
            if nv > _EPS_SMALL and nv >= nc:
                x = v / nv
            elif not parallel[i] and not hay[i + 1]:
                x = c / nc
                if (nv > _EPS_SMALL and x @ v < 0) or (nv <= _EPS_SMALL and x @ x_prev < 0):
                    x = -x
            elif nv > _EPS_SMALL:
                x = v / nv
            else:
                xp = _perp_unit(x_prev, z)
                x = xp if xp is not None else _last_x(np.eye(4), z, x_prev)
        F = _frame(origins[i], x, z)
        frames.append(F)
        x_prev = F[:3, 0]
    params = np.zeros((n, 4))
    for i in range(n):
        T = _se3.inverse(frames[i]) @ frames[i + 1]
        params[i] = _modified_params(T, hay[i])
    return params, F0, tuple(hay)


# ----------------------------------------------------------------------------- the chain
@dataclass(frozen=True, eq=False)
class URDFChain:
    """A serial chain of a URDF with its exact DH model (immutable).

    Attributes:
        model: The DH model; world = base link frame, ``joint_names`` = URDF joint names,
            ``joint_limits`` from the URDF (``+-inf`` for continuous joints).
        base_link: Name of the base link (the DH world frame).
        tip: The tip frame as requested (a link or a joint name).
        tip_link: The URDF link whose frame is the tip (``model.tool`` ends there).
        joint_names: URDF names of the n moving joints of the chain, base to tip.
        urdf_joint_types: URDF types of those joints (``revolute``/``continuous``/``prismatic``).
        fixed_joint_names: URDF names of the fixed joints on the way, base to tip.
        path_joint_names: All joints from base link to tip link, in order.
        path_links: Links from base link to tip link, in order (``len(path_joint_names) + 1``).
        path_bodies: For each path link, the DH body it moves with (0 = base, i = after
            joint i).
        link_offsets: ``T_DHk_linkk``, shape (n + 1, 4, 4): pose of the URDF link moved by
            joint k (the child of joint k; k = 0: the base link) in DH frame k.
        link_poses: Pose of each path link in the base link frame at q = 0, shape
            (len(path_links), 4, 4).
        hayati_links: 1-based indices of the links that use Hayati's variant.
        urdf_text: The source URDF XML text (verbatim).
        urdf_path: The source file, or None when built from a string.
        package_dirs: Directories to resolve ``package://`` mesh paths.
    """

    model: DHModel
    base_link: str
    tip: str
    tip_link: str
    joint_names: tuple[str, ...]
    urdf_joint_types: tuple[str, ...]
    fixed_joint_names: tuple[str, ...]
    path_joint_names: tuple[str, ...]
    path_links: tuple[str, ...]
    path_bodies: tuple[int, ...]
    link_offsets: FloatArray
    link_poses: FloatArray
    hayati_links: tuple[int, ...]
    urdf_text: str = field(repr=False)
    urdf_path: Path | None = None
    package_dirs: tuple[str, ...] = ()

    def __repr__(self) -> str:
        src = self.urdf_path.name if self.urdf_path else "<string>"
        return (
            f"URDFChain({src}: {self.base_link!r} -> {self.tip!r}, {self.model.n_joints} joints, "
            f"{self.model.convention}, hayati links {list(self.hayati_links)})"
        )

    @property
    def n_joints(self) -> int:
        """Number of moving joints n."""
        return self.model.n_joints

    @property
    def source(self) -> str:
        """The URDF file name, or ``"<string>"``, for messages."""
        return str(self.urdf_path) if self.urdf_path else "<string>"

    def to_dh_q(self, q_urdf: ArrayLike) -> FloatArray:
        """DH joint values (M, n) of URDF joint values (M, n) or (n,): equal by construction.

        The sign of negative axes is handled inside the DH model (its z axes follow the URDF
        axes), so this only validates the shape and finiteness and returns a float copy.
        """
        from kalibrot_pin.kinematics import as_configurations

        return as_configurations(self.model, q_urdf, name="q_urdf").copy()

    # ---------------------------------------------------------------- Pinocchio helpers
    def pinocchio_model(self) -> pinocchio.Model:
        """A ``pinocchio.Model`` of the whole URDF (no geometry), from the stored text."""
        import pinocchio as pin

        return pin.buildModelFromXML(self.urdf_text)

    def pinocchio_geometry(
        self, model: pinocchio.Model | None = None, kind: str = "visual"
    ) -> pinocchio.GeometryModel:
        """Pinocchio geometry (``"visual"`` or ``"collision"``) of the URDF.

        Meshes are resolved through :attr:`package_dirs` and the URDF's own directory.

        Args:
            model: The model from :meth:`pinocchio_model` (built when None).
            kind: ``"visual"`` or ``"collision"``.
        """
        import pinocchio as pin

        kinds = {"visual": pin.GeometryType.VISUAL, "collision": pin.GeometryType.COLLISION}
        if kind not in kinds:
            raise URDFError(f"unknown geometry kind {kind!r}; expected one of {tuple(kinds)}")
        pm = self.pinocchio_model() if model is None else model
        dirs = list(self.package_dirs)
        if self.urdf_path is not None:
            dirs.append(str(self.urdf_path.parent))
        try:
            return pin.buildGeomFromUrdfString(pm, self.urdf_text, kinds[kind], package_dirs=dirs)
        except (RuntimeError, ValueError) as err:
            raise URDFError(f"{self.source}: cannot load the {kind} geometry: {err}") from err

    @cached_property
    def _pin_indices(self) -> tuple[int, int, tuple[tuple[int, int], ...], int]:
        import pinocchio as pin

        pm = self.pinocchio_model()
        tip_id = _pin_frame_id(pm, self.tip_link, self.source)
        base_id = _pin_frame_id(pm, self.base_link, self.source)
        idx = []
        for name in self.joint_names:
            jid = pm.getJointId(name)
            idx.append((int(pm.joints[jid].idx_q), int(pm.joints[jid].nq)))
        del pin
        return tip_id, base_id, tuple(idx), int(pm.nq)

    @property
    def tip_frame_id(self) -> int:
        """Id of the tip link's BODY frame in :meth:`pinocchio_model`."""
        return self._pin_indices[0]

    @property
    def base_frame_id(self) -> int:
        """Id of the base link's BODY frame in :meth:`pinocchio_model`."""
        return self._pin_indices[1]

    def pinocchio_configuration(self, q: ArrayLike) -> FloatArray:
        """Pinocchio configurations (M, nq) of chain joint values (M, n) or (n,).

        Joints outside the chain are at Pinocchio's neutral value; continuous joints are
        written as ``(cos q, sin q)``.
        """
        import pinocchio as pin

        qq = self.to_dh_q(q)
        pm = self.pinocchio_model()
        out = np.tile(pin.neutral(pm), (qq.shape[0], 1))
        for c, (iq, nq) in enumerate(self._pin_indices[2]):
            if nq == 2:
                out[:, iq] = np.cos(qq[:, c])
                out[:, iq + 1] = np.sin(qq[:, c])
            else:
                out[:, iq] = qq[:, c]
        return out

    def pinocchio_tip_poses(self, q: ArrayLike) -> FloatArray:
        """Reference loop: Pinocchio's ``T_baselink_tip`` (M, 4, 4) for joint values (M, n)."""
        import pinocchio as pin

        pm = self.pinocchio_model()
        data = pm.createData()
        Q = self.pinocchio_configuration(q)
        out = np.empty((Q.shape[0], 4, 4))
        for m in range(Q.shape[0]):
            pin.framesForwardKinematics(pm, data, Q[m])
            T_b = data.oMf[self.base_frame_id].homogeneous
            out[m] = _se3.inverse(T_b) @ data.oMf[self.tip_frame_id].homogeneous
        return out


def _not_found(name: str, available: Sequence[str], kind: str, source: str) -> FrameNotFound:
    """A :class:`FrameNotFound` whose message starts with the file name."""
    err = FrameNotFound(name, available, kind=kind)
    err.args = (f"{source}: {err.args[0]}",)
    return err


def _pin_frame_id(pm: Any, link: str, source: str) -> int:
    import pinocchio as pin

    if not pm.existFrame(link, pin.FrameType.BODY):
        raise _not_found(link, [f.name for f in pm.frames], "Pinocchio BODY frame", source)
    return int(pm.getFrameId(link, pin.FrameType.BODY))


def _resolve_tip(tree: URDFTree, tip: str) -> str:
    if tip in tree.links:
        return tip
    if tip in tree.joints:
        return tree.joints[tip].child
    raise _not_found(tip, [*tree.links, *tree.joints], "tip link or joint", tree.source)


def dh_from_urdf(
    urdf: str | os.PathLike[str],
    tip: str,
    base: str | None = None,
    *,
    package_dirs: Sequence[str | os.PathLike[str]] | None = None,
    convention: str = "standard",
    parallel_tolerance: float = DEFAULT_PARALLEL_TOLERANCE,
    hayati: bool = True,
    name: str | None = None,
) -> URDFChain:
    """Extract the serial chain ``base -> tip`` of a URDF as an exact DH model.

    Args:
        urdf: Path to a URDF file, or the URDF XML text itself.
        tip: The tip frame: a link name, or a joint name (its child link's frame).
        base: The base link (the DH world frame); default: the root link of the tree.
        package_dirs: Directories for ``package://`` mesh paths (kept for viewers).
        convention: ``"standard"`` (default) or ``"modified"`` DH.
        parallel_tolerance: Angle [rad] below which consecutive axes count as parallel
            and a revolute link uses Hayati's variant.
        hayati: Allow Hayati's variant (False: classic DH everywhere, possibly with huge d).
        name: Name of the DH model (default: the URDF robot name).

    Returns:
        A :class:`URDFChain` whose ``model`` has the URDF's forward kinematics:
        ``T_baselink_tip(q) = forward_kinematics(chain.model, q)`` with ``q`` the URDF joint
        values of ``chain.joint_names``.

    Raises:
        URDFError: Missing file, malformed XML, tip not below base, a mimic joint or an
            unsupported joint type (floating, planar) in the chain, no moving joint.
        FrameNotFound: Unknown base or tip (the message lists the valid names).
    """
    if convention not in CONVENTIONS:
        raise ConventionError(
            f"unknown DH convention {convention!r}; expected one of {CONVENTIONS}"
        )
    if not (0.0 <= float(parallel_tolerance) < math.pi / 4):
        raise URDFError(f"`parallel_tolerance` must be in [0, pi/4) rad, got {parallel_tolerance}")
    text, path = _read_source(urdf)
    source = str(path) if path is not None else "<string>"
    tree = parse_urdf(text, source)
    tip_link = _resolve_tip(tree, tip)
    if base is None:
        roots = tree.roots
        if len(roots) != 1:
            raise URDFError(f"{source}: {len(roots)} root links {list(roots)}; pass `base`")
        base = roots[0]
    elif base not in tree.links:
        raise _not_found(base, tree.links, "base link", source)
    full = tree.path_to(tip_link)
    parents = [tree.joints[j].parent for j in full]
    if base == tip_link:
        raise URDFError(f"{source}: tip {tip!r} is the base link {base!r}; no joint in between")
    if base not in parents:
        raise URDFError(
            f"{source}: tip {tip!r} (link {tip_link!r}) is not below base link {base!r}; "
            f"its ancestors are {parents[::-1]}"
        )
    path_joints = full[parents.index(base) :]
    moving: list[URDFJoint] = []
    fixed: list[str] = []
    links = [base]
    bodies = [0]
    poses = [np.eye(4)]
    T = np.eye(4)
    for jn in path_joints:
        j = tree.joints[jn]
        where = f"{source}: joint {jn!r}"
        if j.type in ("floating", "planar"):
            raise URDFError(f"{where} of type {j.type!r} is inside the chain; not supported")
        if j.type in MOVING_TYPES and j.mimic is not None:
            raise URDFError(
                f"{where} mimics joint {j.mimic!r} inside the chain (not a serial chain of "
                "independent joints)"
            )
        if j.type in MOVING_TYPES:
            moving.append(j)
        else:
            fixed.append(jn)
        T = T @ j.origin
        links.append(j.child)
        bodies.append(len(moving))
        poses.append(T.copy())
    if not moving:
        raise URDFError(f"{source}: no moving joint between {base!r} and {tip!r}")
    poses_arr = np.array(poses)
    child_pose = {lk: poses_arr[k] for k, lk in enumerate(links)}
    points = np.array([child_pose[j.child][:3, 3] for j in moving])
    dirs = np.array([child_pose[j.child][:3, :3] @ j.axis for j in moving])
    revolute = [j.type != "prismatic" for j in moving]
    T_tip = poses_arr[-1]
    axes = _Axes(points, dirs)
    builder = _build_standard if convention == "standard" else _build_modified
    params, T_base, hay = builder(axes, revolute, T_tip, float(parallel_tolerance), hayati)
    jtypes = tuple("prismatic" if j.type == "prismatic" else "revolute" for j in moving)
    limits = np.array([j.limits for j in moving], dtype=float)
    model = DHModel(
        params=params,
        joint_types=jtypes,
        convention=convention,
        hayati=hay,
        base=T_base,
        tool=np.eye(4),
        joint_names=tuple(j.name for j in moving),
        joint_limits=limits,
        name=name if name is not None else tree.name,
    )
    frames = dh_frames(model)
    model = model.replace(tool=_se3.inverse(frames[-1]) @ T_tip)
    offsets = np.empty((len(moving) + 1, 4, 4))
    offsets[0] = _se3.inverse(frames[0])
    for i, j in enumerate(moving):
        offsets[i + 1] = _se3.inverse(frames[i + 1]) @ child_pose[j.child]
    return URDFChain(
        model=model,
        base_link=base,
        tip=tip,
        tip_link=tip_link,
        joint_names=model.joint_names,
        urdf_joint_types=tuple(j.type for j in moving),
        fixed_joint_names=tuple(fixed),
        path_joint_names=tuple(path_joints),
        path_links=tuple(links),
        path_bodies=tuple(bodies),
        link_offsets=offsets,
        link_poses=poses_arr,
        hayati_links=tuple(i + 1 for i, h in enumerate(hay) if h),
        urdf_text=text,
        urdf_path=path,
        package_dirs=tuple(str(p) for p in (package_dirs or ())),
    )


def dh_frames(model: DHModel, q: ArrayLike | None = None) -> FloatArray:
    """World poses of DH frames 0..n of ``model`` at one configuration (default zero).

    Returns:
        Shape (n + 1, 4, 4); frame 0 is ``model.base``.
    """
    qq = np.zeros(model.n_joints) if q is None else np.asarray(q, dtype=float).reshape(-1)
    if qq.shape != (model.n_joints,):
        raise DatasetError(f"`q` must have shape ({model.n_joints},), got {qq.shape}")
    out = np.empty((model.n_joints + 1, 4, 4))
    T = np.array(model.base)
    out[0] = T
    for i in range(model.n_joints):
        T = T @ link_transform(model, i, float(qq[i]))
        out[i + 1] = T
    return out


def joint_frames(model: DHModel) -> FloatArray:
    """World poses at q = 0 of the frame right after each joint's elementary motion.

    Frame i (0-based) has its z axis on joint i's axis line and its origin on that line;
    it moves rigidly with body i + 1. Shape (n, 4, 4).
    """
    F = dh_frames(model)
    out = np.empty((model.n_joints, 4, 4))
    for i in range(model.n_joints):
        pre, _kind, _axis, _post = split_link(model, i)
        out[i] = F[i] @ pre
    return out


__all__ = [
    "DEFAULT_PARALLEL_TOLERANCE",
    "URDFChain",
    "URDFJoint",
    "URDFTree",
    "dh_frames",
    "dh_from_urdf",
    "joint_frames",
    "parse_urdf",
]

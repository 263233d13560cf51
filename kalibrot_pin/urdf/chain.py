"""URDF -> DH: extract the serial chain between two URDF frames as an exact :class:`DHModel`.

:func:`dh_from_urdf` reads a URDF (a file or an XML string), walks the kinematic tree
from a base link down to a tip frame (a link, or a joint: the joint's child link), skips
fixed joints, ignores branches (gripper fingers, sensors, other limbs) and builds a DH
model whose forward kinematics equals the URDF's for every configuration.

Conventions
-----------
* The DH model's **world frame is the URDF root link frame** (Pinocchio's world of a
  fixed-base ``buildModelFromUrdf``): ``model.base`` is ``T_root_DH0 = T_root_baselink ·
  T_baselink_DH0`` and ``model.tool`` is ``T_DHn_tip``, so ``forward_kinematics(chain.model,
  q)`` equals Pinocchio's ``oMf[tip]`` for every chain. The joints between the root and the
  base link (none unless ``base`` is given below the root) are taken at zero, which is
  Pinocchio's neutral value (a free-flyer or floating root joint at the identity);
  :attr:`URDFChain.base_link_pose` is the resulting ``T_root_baselink``. The DH table itself
  is fitted in the base link frame (DH frame 0's x axis follows the base link's x axis).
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
  frame ``k`` and the URDF link frame moved by joint ``k`` (``k = 0``: the base link);
  :attr:`URDFChain.link_poses` the path links' poses in the root frame at q = 0.

Continuous joints (``nq = 2`` in Pinocchio) are one revolute DH joint; use
:meth:`URDFChain.pinocchio_configuration` to build Pinocchio configurations.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import ConventionError, FrameNotFound, URDFError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import CONVENTIONS, DHModel
from kalibrot_pin.urdf.fit import (
    DEFAULT_PARALLEL_TOLERANCE,
    _Axes,
    _build_modified,
    _build_standard,
    dh_frames,
)
from kalibrot_pin.urdf.tree import KNOWN_TYPES as KNOWN_TYPES
from kalibrot_pin.urdf.tree import MOVING_TYPES, URDFJoint, URDFTree, _read_source, parse_urdf

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class URDFChain:
    """A serial chain of a URDF with its exact DH model (immutable).

    Attributes:
        model: The DH model; world = the URDF root link frame, ``joint_names`` = URDF joint
            names, ``joint_limits`` from the URDF (``+-inf`` for continuous joints).
        base_link: Name of the chain's base link (the parent of its first joint).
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
        link_poses: Pose of each path link in the URDF root frame at q = 0, shape
            (len(path_links), 4, 4).
        hayati_links: 1-based indices of the links that use Hayati's variant.
        urdf_text: The source URDF XML text (verbatim).
        urdf_path: The source file, or None when built from a string.
        package_dirs: Directories to resolve ``package://`` mesh paths.
        root_link: The URDF root link above the base link (the DH world frame).
        base_link_pose: ``T_root_baselink`` (4, 4): the base link in the root frame, the
            joints in between at zero (identity when the base link is the root).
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
    root_link: str = ""
    base_link_pose: FloatArray = field(default_factory=lambda: np.eye(4), repr=False)

    def __repr__(self) -> str:
        src = self.urdf_path.name if self.urdf_path else "<string>"
        return (
            f"URDFChain({src}: {self.base_link!r} -> {self.tip!r}, {self.model.n_joints} joints, "
            f"{self.model.convention}, hayati links {list(self.hayati_links)})"
        )

    @cached_property
    def tree(self) -> URDFTree:
        """The whole URDF as a :class:`~kalibrot_pin.urdf.URDFTree`, parsed once.

        :func:`dh_from_urdf` keeps the tree it parsed here; a chain made otherwise (e.g.
        ``dataclasses.replace(chain, urdf_text=...)``) parses :attr:`urdf_text` on first use.
        """
        return parse_urdf(self.urdf_text, self.source)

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
        from kalibrot_pin.model import as_configurations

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
        """Reference loop: Pinocchio's ``oMf[tip]`` = ``T_root_tip`` (M, 4, 4) for joint values (M, n).

        Joints off the chain are at Pinocchio's neutral value; this equals
        ``forward_kinematics(self.model, q)``.
        """
        import pinocchio as pin

        pm = self.pinocchio_model()
        data = pm.createData()
        Q = self.pinocchio_configuration(q)
        out = np.empty((Q.shape[0], 4, 4))
        for m in range(Q.shape[0]):
            pin.framesForwardKinematics(pm, data, Q[m])
            out[m] = data.oMf[self.tip_frame_id].homogeneous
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


def _root_pose(tree: URDFTree, link: str) -> tuple[str, FloatArray]:
    """The root link above ``link`` and ``T_root_link`` (4, 4), the joints in between at zero.

    Zero is Pinocchio's neutral value of every joint type (a ``floating`` or ``planar``
    joint at the identity, a continuous joint at ``(cos, sin) = (1, 0)``), so the pose equals
    Pinocchio's ``oMf[link]`` at ``pinocchio.neutral`` of a fixed-base model.
    """
    T = np.eye(4)
    path = tree.path_to(link)
    for jn in path:
        T = T @ tree.joints[jn].origin
    root = tree.joints[path[0]].parent if path else link
    return root, T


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
    world: str = "root",
) -> URDFChain:
    """Extract the serial chain ``base -> tip`` of a URDF as an exact DH model.

    Args:
        urdf: Path to a URDF file, or the URDF XML text itself.
        tip: The tip frame: a link name, or a joint name (its child link's frame).
        base: The chain's base link; default: the root link of the tree, or the child of a
            ``floating`` / ``planar`` root joint (one with no moving joint above it). The DH
            world frame is the root link in any case (joints above ``base`` at zero, a
            free-flyer at the identity).
        package_dirs: Directories for ``package://`` mesh paths (kept for viewers).
        convention: ``"standard"`` (default) or ``"modified"`` DH.
        parallel_tolerance: Angle [rad] below which consecutive axes count as parallel
            and a revolute link uses Hayati's variant.
        hayati: Allow Hayati's variant (False: classic DH everywhere, possibly with huge d).
        name: Name of the DH model (default: the URDF robot name).
        world: ``"root"`` (default): the DH world frame is the URDF root link;
            ``"base"``: it is the base link itself (a branch hanging from another chain's
            tip, :func:`dh_tree_from_urdf`); :attr:`URDFChain.root_link` names it.

    Returns:
        A :class:`URDFChain` whose ``model`` has the URDF's forward kinematics:
        ``T_root_tip(q) = forward_kinematics(chain.model, q)`` (Pinocchio's ``oMf[tip]``)
        with ``q`` the URDF joint values of ``chain.joint_names``, joints off the chain at 0.

    Raises:
        URDFError: Missing file, malformed XML, tip not below base, a mimic joint or an
            unsupported joint type (floating, planar) in the chain, no moving joint.
        FrameNotFound: Unknown base or tip (the message lists the valid names).
    """
    _check_fit_options(convention, parallel_tolerance)
    text, path = _read_source(urdf)
    source = str(path) if path is not None else "<string>"
    tree = parse_urdf(text, source)
    tip_link = _resolve_tip(tree, tip)
    base = _resolve_base(tree, base, tip_link, source)
    path_joints = _path_joints(tree, base, tip, tip_link, source)
    _check_gripper(tree, path_joints, tip, source)
    walk = _walk_path(tree, path_joints, base, source)
    if not walk.moving:
        raise URDFError(f"{source}: no moving joint between {base!r} and {tip!r}")
    model = _fitted_model(
        walk, convention, float(parallel_tolerance), hayati, name if name is not None else tree.name
    )
    # the DH frames were fitted in the base link frame (so the DH table does not depend on
    # where the base link sits); the model's world frame is the URDF root: every pose below
    # is in the root frame, with the joints between the root and the base link at zero
    root_link, T_root_base = _world_frame(tree, base, world)
    model = model.replace(base=T_root_base @ model.base)
    poses = T_root_base @ walk.poses
    frames = dh_frames(model)
    model = model.replace(tool=se3.inverse(frames[-1]) @ poses[-1])
    chain = URDFChain(
        model=model,
        base_link=base,
        root_link=root_link,
        base_link_pose=T_root_base,
        tip=tip,
        tip_link=tip_link,
        joint_names=model.joint_names,
        urdf_joint_types=tuple(j.type for j in walk.moving),
        fixed_joint_names=tuple(walk.fixed),
        path_joint_names=tuple(walk.joints),
        path_links=tuple(walk.links),
        path_bodies=tuple(walk.bodies),
        link_offsets=_link_offsets(frames, T_root_base, walk, poses),
        link_poses=poses,
        hayati_links=tuple(i + 1 for i, h in enumerate(model.hayati) if h),
        urdf_text=text,
        urdf_path=path,
        package_dirs=tuple(str(p) for p in (package_dirs or ())),
    )
    chain.__dict__["tree"] = tree  # the cached_property's slot: the text is parsed once
    return chain


def _check_fit_options(convention: str, parallel_tolerance: float) -> None:
    """Raise unless the convention is known and the tolerance in [0, pi/4) rad."""
    if convention not in CONVENTIONS:
        raise ConventionError(
            f"unknown DH convention {convention!r}; expected one of {CONVENTIONS}"
        )
    if not (0.0 <= float(parallel_tolerance) < math.pi / 4):
        raise URDFError(f"`parallel_tolerance` must be in [0, pi/4) rad, got {parallel_tolerance}")


def _resolve_base(tree: URDFTree, base: str | None, tip_link: str, source: str) -> str:
    """The chain's base link: ``base`` (a link of the tree) or the default one."""
    if base is None:
        return _default_base(tree, tip_link, source)
    if base not in tree.links:
        raise _not_found(base, tree.links, "base link", source)
    return base


def _default_base(tree: URDFTree, tip_link: str, source: str) -> str:
    """The default base link above ``tip_link``: the root, or the child of a free root joint.

    A floating (free-flyer) or planar ROOT joint (no moving joint above it) cannot be in a
    serial chain: by default the chain starts below it, the joint at the identity
    (Pinocchio's neutral).
    """
    roots = tree.roots
    if len(roots) != 1:
        raise URDFError(f"{source}: {len(roots)} root links {list(roots)}; pass `base`")
    base = roots[0]
    for jn in tree.path_to(tip_link):
        jtype = tree.joints[jn].type
        if jtype in MOVING_TYPES:
            break
        if jtype in ("floating", "planar"):
            base = tree.joints[jn].child
    return base


def _path_joints(tree: URDFTree, base: str, tip: str, tip_link: str, source: str) -> list[str]:
    """The joints from ``base`` down to ``tip_link``, in order (refused unless below)."""
    full = tree.path_to(tip_link)
    parents = [tree.joints[j].parent for j in full]
    if base == tip_link:
        raise URDFError(f"{source}: tip {tip!r} is the base link {base!r}; no joint in between")
    if base not in parents:
        raise URDFError(
            f"{source}: tip {tip!r} (link {tip_link!r}) is not below base link {base!r}; "
            f"its ancestors are {parents[::-1]}. If the measurements are expressed in the "
            f"frame of {base!r} (a sensor on the robot), use dh_chains_from_urdf (the command "
            f"line's --sensor {base})"
        )
    return full[parents.index(base) :]


@dataclass(frozen=True)
class _ChainPath:
    """The URDF path of a chain, base link to tip link, at q = 0 (in the base link frame).

    Attributes:
        joints: The joint names, in order.
        moving: The moving joints, in order.
        fixed: The names of the fixed joints, in order.
        links: The links, base link first (``len(joints) + 1``).
        bodies: Per link, the number of moving joints above it on the path (its DH body).
        poses: Per link, its pose in the base link frame, shape (len(links), 4, 4).
    """

    joints: list[str]
    moving: list[URDFJoint]
    fixed: list[str]
    links: list[str]
    bodies: list[int]
    poses: FloatArray

    def child_poses(self, poses: FloatArray) -> dict[str, FloatArray]:
        """Link name -> its entry of ``poses`` (one per link of the path)."""
        return {lk: poses[k] for k, lk in enumerate(self.links)}


def _check_gripper(tree: URDFTree, path: list[str], tip: str, source: str) -> None:
    """Refuse a chain through a gripper joint: the tip is on a finger, not the hand.

    A gripper joint is a moving joint that a sibling (a joint of the same parent link)
    mimics, or whose name says ``finger``. The message names the links before it that
    move with the hand (its parent link and what hangs from it on fixed joints).
    """
    for name in path:
        j = tree.joints[name]
        why = _gripper_reason(tree, j)
        if why is not None:
            links = _rigid_links(tree, j.parent)
            raise URDFError(
                f"{source}: tip {tip!r} is behind the gripper joint {j.name!r} ({why}): a "
                f"calibration chain ends at the hand; choose a tip before it: "
                f"{' or '.join(links)}"
            )


def _gripper_reason(tree: URDFTree, j: URDFJoint) -> str | None:
    """Why the joint ``j`` is a gripper joint (see :func:`_check_gripper`), or None."""
    if j.type not in MOVING_TYPES:
        return None
    for other in tree.joints.values():
        if other.name != j.name and other.parent == j.parent and other.mimic == j.name:
            return f"a finger: joint {other.name!r} mimics it"
    return "a finger joint" if "finger" in j.name.lower() else None


def _rigid_links(tree: URDFTree, link: str) -> list[str]:
    """``link`` and the links below it on fixed joints only (they move with it)."""
    out = [link]
    for lk in out:  # grows while iterated: breadth first
        out += [j.child for j in tree.joints.values() if j.parent == lk and j.type == "fixed"]
    return out


def _check_chain_joint(j: URDFJoint, source: str) -> None:
    """Refuse a joint that cannot be part of a serial chain (free, planar or mimic)."""
    where = f"{source}: joint {j.name!r}"
    if j.type in ("floating", "planar"):
        raise URDFError(f"{where} of type {j.type!r} is inside the chain; not supported")
    if j.type in MOVING_TYPES and j.mimic is not None:
        raise URDFError(
            f"{where} mimics joint {j.mimic!r} inside the chain (not a serial chain of "
            "independent joints)"
        )


def _walk_path(tree: URDFTree, path_joints: list[str], base: str, source: str) -> _ChainPath:
    """Walk the path's joints at q = 0: moving and fixed joints, links, bodies and poses."""
    moving: list[URDFJoint] = []
    fixed: list[str] = []
    links = [base]
    bodies = [0]
    poses = [np.eye(4)]
    T = np.eye(4)
    for jn in path_joints:
        j = tree.joints[jn]
        _check_chain_joint(j, source)
        if j.type in MOVING_TYPES:
            moving.append(j)
        else:
            fixed.append(jn)
        T = T @ j.origin
        links.append(j.child)
        bodies.append(len(moving))
        poses.append(T.copy())
    return _ChainPath(path_joints, moving, fixed, links, bodies, np.array(poses))


def _fitted_model(
    walk: _ChainPath, convention: str, tolerance: float, hayati: bool, name: str
) -> DHModel:
    """The DH model fitted to the path's joint axes, in the base link frame (tool: identity)."""
    moving = walk.moving
    child_pose = walk.child_poses(walk.poses)
    points = np.array([child_pose[j.child][:3, 3] for j in moving])
    dirs = np.array([child_pose[j.child][:3, :3] @ j.axis for j in moving])
    revolute = [j.type != "prismatic" for j in moving]
    builder = _build_standard if convention == "standard" else _build_modified
    params, T_base, hay = builder(_Axes(points, dirs), revolute, walk.poses[-1], tolerance, hayati)
    return DHModel(
        params=params,
        joint_types=tuple("prismatic" if j.type == "prismatic" else "revolute" for j in moving),
        convention=convention,
        hayati=hay,
        base=T_base,
        tool=np.eye(4),
        joint_names=tuple(j.name for j in moving),
        joint_limits=np.array([j.limits for j in moving], dtype=float),
        name=name,
    )


def _world_frame(tree: URDFTree, base: str, world: str) -> tuple[str, FloatArray]:
    """The DH world link and ``T_world_baselink`` (4, 4): the URDF root, or the base link."""
    if world not in ("root", "base"):
        raise URDFError(f"`world` must be 'root' or 'base', got {world!r}")
    if world == "base":
        return base, np.eye(4)
    return _root_pose(tree, base)


def _link_offsets(
    frames: FloatArray, T_root_base: FloatArray, walk: _ChainPath, poses: FloatArray
) -> FloatArray:
    """``T_DHk_linkk`` (n + 1, 4, 4): the base link, then each moving joint's child link."""
    child_pose = walk.child_poses(poses)
    offsets = np.empty((len(walk.moving) + 1, 4, 4))
    offsets[0] = se3.inverse(frames[0]) @ T_root_base
    for i, j in enumerate(walk.moving):
        offsets[i + 1] = se3.inverse(frames[i + 1]) @ child_pose[j.child]
    return offsets


def common_ancestor(tree: URDFTree, a: str, b: str) -> str:
    """The deepest link above (or equal to) both links ``a`` and ``b`` of ``tree``."""
    pa = [tree.joints[j].parent for j in tree.path_to(a)] + [a]
    pb = set([tree.joints[j].parent for j in tree.path_to(b)] + [b])
    common = [lk for lk in pa if lk in pb]
    if not common:
        raise URDFError(f"{tree.source}: links {a!r} and {b!r} are in different trees")
    return common[-1]


def dh_chains_from_urdf(
    urdf: str | os.PathLike[str],
    tip: str,
    sensor: str,
    base: str | None = None,
    **options: Any,
) -> tuple[URDFChain, URDFChain]:
    """The two chains of a sensor on the robot: ``base -> tip`` and ``base -> sensor``.

    A camera on a robot's head watching a board in its hand measures through two branches
    of one tree; the prediction runs from the sensor up to their common ancestor and down to
    the tip (:class:`~kalibrot_pin.problem.TreeSensorMeasurement`).

    Args:
        urdf: Path to a URDF file, or its XML text.
        tip: The tip frame (a link or a joint).
        sensor: The link whose frame the measurements are expressed in (a camera's optical
            frame); its fixed joints on the way form the sensor mount (the chain's tool).
        base: The link both chains start from; default: the deepest common ancestor of
            ``tip`` and ``sensor`` (joints above it cancel from the measurement).
        **options: Passed to :func:`dh_from_urdf` (``package_dirs``, ``convention``...).

    Returns:
        ``(tip_chain, sensor_chain)``, both with the world frame of the URDF root.

    Raises:
        URDFError: No moving joint between the base and the tip or the sensor, the sensor
            below the tip or the tip below the sensor, unknown links (see
            :func:`dh_from_urdf`).
    """
    text, path = _read_source(urdf)
    source = str(path) if path is not None else "<string>"
    tree = parse_urdf(text, source)
    tip_link = _resolve_tip(tree, tip)
    if sensor not in tree.links:
        raise _not_found(sensor, tree.links, "sensor link", source)
    ancestor = common_ancestor(tree, tip_link, sensor)
    if ancestor in (tip_link, sensor):
        lower, upper = (sensor, tip_link) if ancestor == tip_link else (tip_link, sensor)
        raise URDFError(
            f"{source}: {lower!r} is below {upper!r}: one serial chain, not two branches; "
            f"calibrate the chain {upper!r} -> {lower!r} without a sensor link"
        )
    if base is None:
        base = ancestor
    src = path if path is not None else text
    return (
        dh_from_urdf(src, tip, base, **options),
        dh_from_urdf(src, sensor, base, **options),
    )


def dh_tree_from_urdf(
    urdf: str | os.PathLike[str],
    tips: Sequence[str],
    base: str | None = None,
    **options: Any,
) -> tuple[URDFChain, dict[str, URDFChain]]:
    """Several tips on one trunk (two hands on a torso): the trunk and one branch per tip.

    Args:
        urdf: Path to a URDF file, or its XML text.
        tips: Two or more tip frames (links or joints), each on its own branch.
        base: The trunk's base link (default as in :func:`dh_from_urdf`).
        **options: Passed to :func:`dh_from_urdf` (``package_dirs``, ``convention``...).

    Returns:
        ``(trunk, branches)``: the chain ``base -> fork`` (the deepest common ancestor of
        the tips; world: the URDF root) and, by tip name, the chains ``fork -> tip`` whose
        world is the fork link (the trunk's tool frame), so that ``T_root_tip(q) =
        FK_trunk(q_trunk) · FK_branch(q_branch)``.

    Raises:
        URDFError: Fewer than two tips, a tip below another, or no moving joint between
            the base and the fork (arms on a fixed base: calibrate each arm on its own).
    """
    if len(tips) < 2 or len(set(tips)) != len(tips):
        raise URDFError(
            f"several tips on one trunk need two or more distinct tips, got {list(tips)}"
        )
    text, path = _read_source(urdf)
    source = str(path) if path is not None else "<string>"
    tree = parse_urdf(text, source)
    fork = _fork(tree, tips, source)
    src = path if path is not None else text
    try:
        trunk = dh_from_urdf(src, fork, base, **options)
    except URDFError as err:
        if "no moving joint" not in str(err):
            raise
        raise URDFError(
            f"{source}: the tips {list(tips)} fork at {fork!r} with no moving joint above it: "
            "nothing is shared between the branches; calibrate each tip on its own"
        ) from None
    return trunk, {t: dh_from_urdf(src, t, fork, world="base", **options) for t in tips}


def _fork(tree: URDFTree, tips: Sequence[str], source: str) -> str:
    """The deepest common ancestor of the tips' links, none of which may be it."""
    links = [_resolve_tip(tree, t) for t in tips]
    fork = links[0]
    for lk in links[1:]:
        fork = common_ancestor(tree, fork, lk)
    for t, lk in zip(tips, links, strict=True):
        if lk == fork:
            raise URDFError(
                f"{source}: tip {t!r} is above the other tips; expected one branch each"
            )
    return fork


__all__ = [
    "URDFChain",
    "common_ancestor",
    "dh_chains_from_urdf",
    "dh_from_urdf",
    "dh_tree_from_urdf",
]

"""What a calibration changed in a URDF: the joint ``<origin>`` changes, joint by joint.

Two sources, one answer (:class:`OriginChange` per joint):

* :func:`urdf_origin_changes` compares two URDF files (or texts): the nominal one and the
  calibrated one that :func:`~kalibrot_pin.urdf.write_calibrated_urdf` wrote, joint by
  joint (by name), optionally only along the chain root -> ``tip``; joints one file has
  and the other has not (the added ``marker_1`` link, a ``measurement_frame`` root) are
  listed as added or removed;
* :func:`calibration_origin_changes` computes the same from the chain a calibration
  started from and the calibrated DH model (no file needed), and, given the covariance of
  the calibrated parameters, the 1-sigma standard deviation of every number, propagated
  by central differences of the map parameters -> joint origins.

Per joint, in the frames of the URDF:

* ``translation``: the change of the origin's ``xyz`` [m], in the parent link's frame (the
  numbers of the ``xyz`` attribute);
* ``rotation``: the rotation vector [rad] of the origin's rotation change
  ``R_old^T R_new``, in the joint's own frame; for a revolute joint without the part about
  the joint's own axis, which is the joint's **zero offset** (``zero_offset`` [rad]: the
  joint now reads ``q`` where it used to read ``q + zero_offset``). What is left is the tilt
  of the axis (always perpendicular to it). For a prismatic joint the zero offset is the
  shift along its axis [m] (also part of ``translation``).

``format_origin_changes`` writes the table in mm and degrees (``kalibrot-pin diff``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import URDFError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import BASE_TOOL_NAMES, DHModel
from kalibrot_pin.urdf.chain import URDFChain, _resolve_tip
from kalibrot_pin.urdf.export import calibrated_link_poses, nearest_rpy
from kalibrot_pin.urdf.tree import URDFJoint, URDFTree, _read_source, parse_urdf

FloatArray = NDArray[np.float64]

UNCHANGED_TOL = 1e-12
"""An origin whose matrix entries all move by less than this [m, or rotation entries] is
unchanged (the calibrated URDF writes every float exactly)."""
ORIGIN_FD_STEP = 1e-6
"""Central-difference step [m or rad] of the parameters -> origins map (for the std)."""
_REVOLUTE = ("revolute", "continuous")


@dataclass(frozen=True, eq=False)
class OriginChange:
    """How one joint's ``<origin>`` changed (nominal -> calibrated).

    Attributes:
        joint: Joint name.
        type: URDF joint type (of the calibrated joint when it exists).
        parent: Parent link. child: child link.
        old: Nominal origin ``T_parent_child`` (4, 4), or None for an added joint.
        new: Calibrated origin (4, 4), or None for a removed joint.
        translation: Change of ``xyz`` (3,) [m], parent link frame (zeros when added/removed).
        rotation: Rotation vector (3,) [rad] of the change, joint frame, without the zero
            offset (revolute joints).
        zero_offset: Rotation about the joint axis [rad] (revolute, continuous) or shift along
            it [m] (prismatic); None for other joints.
        translation_std: 1-sigma std (3,) [m] of ``translation``, or None.
        rotation_std: 1-sigma std [rad] of :attr:`rotation_angle`, or None.
        zero_offset_std: 1-sigma std of ``zero_offset`` (its unit), or None.
    """

    joint: str
    type: str
    parent: str
    child: str
    old: FloatArray | None
    new: FloatArray | None
    translation: FloatArray
    rotation: FloatArray
    zero_offset: float | None
    translation_std: FloatArray | None = None
    rotation_std: float | None = None
    zero_offset_std: float | None = None

    @property
    def status(self) -> str:
        """``"changed"``, ``"added"`` (only in the calibrated URDF) or ``"removed"``."""
        if self.old is None:
            return "added"
        return "removed" if self.new is None else "changed"

    @property
    def rotation_angle(self) -> float:
        """Angle [rad] of :attr:`rotation` (the axis tilt of a revolute joint)."""
        return float(np.linalg.norm(self.rotation))

    @property
    def zero_offset_unit(self) -> str:
        """``"rad"``, ``"m"`` (prismatic) or ``""`` (no zero offset)."""
        if self.zero_offset is None:
            return ""
        return "m" if self.type == "prismatic" else "rad"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (SI units; origins as ``xyz`` [m] and ``rpy`` [rad])."""

        def origin(T: FloatArray | None, ref: FloatArray | None) -> dict[str, list[float]] | None:
            if T is None:
                return None
            rpy = nearest_rpy(T[:3, :3], np.zeros(3) if ref is None else ref)
            return {"xyz": [float(v) for v in T[:3, 3]], "rpy": [float(v) for v in rpy]}

        old = origin(self.old, None)
        return {
            "joint": self.joint,
            "type": self.type,
            "status": self.status,
            "parent": self.parent,
            "child": self.child,
            "old": old,
            "new": origin(self.new, None if old is None else np.array(old["rpy"])),
            "translation": [float(v) for v in self.translation],
            "rotation": [float(v) for v in self.rotation],
            "rotation_angle": self.rotation_angle,
            "zero_offset": self.zero_offset,
            "translation_std": None
            if self.translation_std is None
            else [float(v) for v in self.translation_std],
            "rotation_std": self.rotation_std,
            "zero_offset_std": self.zero_offset_std,
        }


# ----------------------------------------------------------------------------- the numbers
def _features(joint_type: str, axis: FloatArray, old: FloatArray, new: FloatArray) -> FloatArray:
    """``[translation (3), rotation vector without the zero offset (3), zero offset]`` (7,)."""
    t = new[:3, 3] - old[:3, 3]
    dR = old[:3, :3].T @ new[:3, :3]
    offset = 0.0
    if joint_type in _REVOLUTE:
        x, y, z, w = se3.quat_from_matrix(dR)
        along = float(np.dot([x, y, z], axis))
        if w < 0:  # the same rotation; the twist angle in (-pi, pi]
            along, w = -along, -w
        offset = 2.0 * math.atan2(along, w)
        dR = dR @ se3.exp3(-offset * axis)  # the swing: dR = swing · twist
    elif joint_type == "prismatic":
        offset = float(np.dot(t, old[:3, :3] @ axis))
    return np.concatenate([t, se3.log3(dR), [offset]])


def _change(
    joint: URDFJoint, old: FloatArray | None, new: FloatArray | None, jtype: str | None = None
) -> OriginChange:
    jt = jtype or joint.type
    moving = jt in _REVOLUTE or jt == "prismatic"
    if old is None or new is None:
        zero = np.zeros(3)
        return OriginChange(joint.name, jt, joint.parent, joint.child, old, new, zero, zero, None)
    f = _features(jt, joint.axis, old, new)
    return OriginChange(
        joint.name, jt, joint.parent, joint.child, old, new, f[:3], f[3:6],
        float(f[6]) if moving else None,
    )  # fmt: skip


def _changed(old: FloatArray, new: FloatArray, tol: float) -> bool:
    return bool(np.abs(new - old).max() > tol)


def _tree(urdf: str | os.PathLike[str] | URDFTree) -> URDFTree:
    if isinstance(urdf, URDFTree):
        return urdf
    text, path = _read_source(urdf)
    return parse_urdf(text, str(path) if path is not None else "<string>")


def urdf_origin_changes(
    nominal: str | os.PathLike[str] | URDFTree,
    calibrated: str | os.PathLike[str] | URDFTree,
    *,
    tip: str | None = None,
    tol: float = UNCHANGED_TOL,
) -> tuple[OriginChange, ...]:
    """The joint-origin changes between two URDFs, joint by joint (matched by name).

    Args:
        nominal: The nominal URDF: a file path, its XML text or a parsed :class:`URDFTree`.
        calibrated: The calibrated URDF (same forms).
        tip: Only the joints from the nominal tree's root down to this link (or to this
            joint's child link), plus the joints the calibrated URDF added below it
            (markers, a calibrated tool link).
        tol: Entries of the origin matrices that move by less than this count as unchanged.

    Returns:
        One :class:`OriginChange` per changed, added or removed joint: changed joints in
        the nominal file's order, then added ones, then removed ones (without std).

    Raises:
        URDFError: A file cannot be read or parsed, or the two share no joint name (two
            different robots).
        FrameNotFound: ``tip`` is neither a link nor a joint of the nominal URDF.
    """
    a, b = _tree(nominal), _tree(calibrated)
    if a.joints and b.joints and not set(a.joints) & set(b.joints):
        raise URDFError(
            f"{b.source} and {a.source} share no joint name: not a calibration of that "
            "robot (the joints are matched by name)"
        )
    if tip is None:
        return (*_nominal_changes(a, b, list(a.joints), tol), *_added_changes(a, b, None))
    link = _resolve_tip(a, tip)
    names = a.path_to(link)
    # the links an added joint may hang from: the path's, then those added below them
    below = {a.joints[n].child for n in names}
    below.add(a.joints[names[0]].parent if names else link)
    return (*_nominal_changes(a, b, names, tol), *_added_changes(a, b, below))


def _nominal_changes(
    a: URDFTree, b: URDFTree, names: Sequence[str], tol: float
) -> list[OriginChange]:
    """The joints ``names`` of ``a`` that ``b`` changed (origin or type) or removed."""
    out = []
    for name in names:
        ja, jb = a.joints[name], b.joints.get(name)
        if jb is None:
            out.append(_change(ja, ja.origin, None))
        elif _changed(ja.origin, jb.origin, tol) or ja.type != jb.type:
            out.append(_change(jb, ja.origin, jb.origin))
    return out


def _added_changes(a: URDFTree, b: URDFTree, below: set[str] | None) -> list[OriginChange]:
    """The joints of ``b`` that ``a`` has not, in ``b``'s order.

    With ``below``, only those hanging from these links (each added child joins them).
    """
    out = []
    for name, jb in b.joints.items():
        if name in a.joints:
            continue
        if below is not None and jb.parent not in below:
            continue
        out.append(_change(jb, None, jb.origin))
        if below is not None:
            below.add(jb.child)
    return out


# ----------------------------------------------------------------------------- a calibration
def _path_joints(chain: URDFChain) -> list[URDFJoint]:
    return [chain.tree.joints[n] for n in chain.path_joint_names]


def _origin_features(chain: URDFChain, model: DHModel, joints: Sequence[URDFJoint]) -> FloatArray:
    """(L + 1, 7) features of the path joints and of the calibrated tool link's joint."""
    poses, residual = calibrated_link_poses(chain, model)
    out = np.zeros((len(joints) + 1, 7))
    for k, j in enumerate(joints):
        out[k] = _features(j.type, j.axis, j.origin, se3.inverse(poses[k]) @ poses[k + 1])
    out[-1] = _features("fixed", np.zeros(3), np.eye(4), residual)
    return out


def _perturbed(model: DHModel, name: str, step: float) -> DHModel:
    """``model`` with the coordinate ``name`` moved by ``step`` (DH value, base/tool pose)."""
    if name in model.parameter_names:
        x = model.vector.copy()
        x[model.parameter_names.index(name)] += step
        return model.with_vector(x)
    which, axis = name.split("_", 1)
    T = model.base if which == "base" else model.tool
    c = np.concatenate([T[:3, 3], se3.log3(T[:3, :3])])  # the result's pose coordinates
    c[("x", "y", "z", "rx", "ry", "rz").index(axis)] += step
    moved = se3.transform(se3.exp3(c[3:]), c[:3])
    return model.replace(base=moved) if which == "base" else model.replace(tool=moved)


def calibration_origin_changes(
    chain: URDFChain,
    calibrated: DHModel,
    *,
    covariance: ArrayLike | None = None,
    covariance_names: Sequence[str] | None = None,
    others: Sequence[tuple[URDFChain, DHModel, Sequence[str] | None]] = (),
    tol: float = UNCHANGED_TOL,
) -> tuple[OriginChange, ...]:
    """The joint-origin changes a calibration makes to its URDF, with their std.

    The calibrated origins are those :func:`~kalibrot_pin.urdf.calibrated_urdf_text`
    writes. With a covariance, each number's 1-sigma standard deviation comes from
    ``J C J^T``, ``J`` the central-difference derivative (step :data:`ORIGIN_FD_STEP`) of the
    origins with respect to the covariance's parameters.

    Args:
        chain: The chain the calibration started from.
        calibrated: The calibrated DH model (``chain.model``'s parametrisation).
        covariance: Covariance (P, P) of the calibrated parameters in the coordinates of
            their values (``CalibrationResult.covariance``): DH values [m, rad], and for
            ``base_*`` / ``tool_*`` the translation [m] and rotation vector [rad].
        covariance_names: The P names of its rows (``CalibrationResult.covariance_names``);
            names that do not move the URDF (sensor frame, markers) are ignored.
        others: The other chains of a tree calibration, as ``calibrated_urdf_text`` patches
            them: ``(chain, calibrated model, names)``, ``names`` the covariance's names
            in that chain's own terms (``d1 ...``, ``base_x ...``, ``tool_x ...``; any
            other name is ignored) or None for no std. A chain that hangs from the tip link
            takes the calibrated tool pose into its base, as the export does (the tip then
            gets no ``<tip>_calibrated`` row).
        tol: Entries that move by less than this count as unchanged (and have no row).

    Returns:
        One :class:`OriginChange` per changed joint of the chain (root to tip), then the
        fixed joint of a calibrated tool link when the tip needs one (``<tip>_calibrated``),
        then those of each of ``others``.

    Raises:
        URDFError: ``calibrated`` does not fit the chain, or the covariance's shape does
            not match its names.
    """
    joints = _path_joints(chain)
    poses, residual = calibrated_link_poses(chain, calibrated)
    base = _origin_features(chain, calibrated, joints)
    stds: FloatArray | None = None
    if covariance is not None:
        stds = _feature_std(chain, calibrated, joints, base, covariance, covariance_names)
    out = _path_changes(joints, poses, stds, tol)
    hangs = [o.root_link == chain.tip_link and o.base_link == chain.tip_link for o, *_ in others]
    if not any(hangs) and _changed(np.eye(4), residual, tol):
        out.append(_tool_link_change(chain, residual, None if stds is None else stds[-1]))
    for (other, model, names), hanging in zip(others, hangs, strict=True):
        if hanging:  # the branch's base moves with the calibrated tool frame
            model = model.replace(base=residual @ model.base)
        out.extend(_other_changes(other, model, covariance, names, tol))
    return tuple(out)


def _path_changes(
    joints: Sequence[URDFJoint], poses: FloatArray, stds: FloatArray | None, tol: float
) -> list[OriginChange]:
    """The path joints whose calibrated origin (from the link ``poses``) changed, with std."""
    out = []
    for k, j in enumerate(joints):
        new = se3.inverse(poses[k]) @ poses[k + 1]
        if not _changed(j.origin, new, tol):
            continue
        out.append(_with_std(_change(j, j.origin, new), None if stds is None else stds[k]))
    return out


def _tool_link_change(
    chain: URDFChain, residual: FloatArray, std: FloatArray | None
) -> OriginChange:
    """The fixed joint of the ``<tip>_calibrated`` link that carries the tool's change."""
    name = f"{chain.tip_link}_calibrated"
    tool = URDFJoint(f"{name}_joint", "fixed", chain.tip_link, name, np.eye(4),
                     np.array([0.0, 0.0, 1.0]), (-np.inf, np.inf))  # fmt: skip
    return _with_std(_change(tool, np.eye(4), residual), std)


def _other_changes(
    other: URDFChain,
    model: DHModel,
    covariance: ArrayLike | None,
    names: Sequence[str] | None,
    tol: float,
) -> tuple[OriginChange, ...]:
    """The changes of another chain of the tree, with std when it names its covariance."""
    with_std = covariance is not None and names is not None
    return calibration_origin_changes(
        other,
        model,
        covariance=covariance if with_std else None,
        covariance_names=names if with_std else None,
        tol=tol,
    )


def _feature_std(
    chain: URDFChain,
    model: DHModel,
    joints: Sequence[URDFJoint],
    base: FloatArray,
    covariance: ArrayLike,
    names: Sequence[str] | None,
) -> FloatArray:
    """(L + 1, 5): std of dx, dy, dz, of the rotation angle and of the zero offset."""
    C = np.asarray(covariance, dtype=float)
    names = list(names or ())
    if C.ndim != 2 or C.shape != (len(names), len(names)):
        raise URDFError(
            f"`covariance` has shape {C.shape} but {len(names)} covariance_names are given"
        )
    movers = set(model.parameter_names) | set(BASE_TOOL_NAMES)
    cols = [i for i, n in enumerate(names) if n in movers]
    J = np.zeros((*base.shape, len(cols)))
    for c, i in enumerate(cols):
        plus = _origin_features(chain, _perturbed(model, names[i], ORIGIN_FD_STEP), joints)
        minus = _origin_features(chain, _perturbed(model, names[i], -ORIGIN_FD_STEP), joints)
        J[:, :, c] = (plus - minus) / (2.0 * ORIGIN_FD_STEP)
    Cs = C[np.ix_(cols, cols)]
    out = np.zeros((base.shape[0], 5))
    for k in range(base.shape[0]):
        Ck = J[k] @ Cs @ J[k].T  # (7, 7)
        out[k, :3] = np.sqrt(np.clip(np.diag(Ck)[:3], 0.0, None))
        w = base[k, 3:6]
        Cw = Ck[3:6, 3:6]
        angle = float(np.linalg.norm(w))
        if angle > 0:
            u = w / angle
            out[k, 3] = math.sqrt(max(float(u @ Cw @ u), 0.0))
        else:  # no direction: the largest std of any direction
            out[k, 3] = math.sqrt(max(float(np.linalg.eigvalsh(Cw)[-1]), 0.0))
        out[k, 4] = math.sqrt(max(float(Ck[6, 6]), 0.0))
    return out


def _with_std(change: OriginChange, std: FloatArray | None) -> OriginChange:
    if std is None:
        return change
    import dataclasses

    return dataclasses.replace(
        change,
        translation_std=std[:3].copy(),
        rotation_std=float(std[3]),
        zero_offset_std=None if change.zero_offset is None else float(std[4]),
    )


# ----------------------------------------------------------------------------- text
def _num(value: float, decimals: int) -> str:
    text = f"{value:.{decimals}f}"
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text  # no "-0.000"


def _pm(value: float, std: float | None, decimals: int) -> str:
    if std is None or not math.isfinite(std):
        return _num(value, decimals)
    return f"{_num(value, decimals)} ± {_num(std, decimals)}"


def format_origin_changes(changes: Sequence[OriginChange], *, decimals: int = 3) -> str:
    """The changes as a text table in mm and degrees (what ``kalibrot-pin diff`` prints).

    One row per changed joint: ``dx dy dz`` [mm] (parent link frame), the rotation [deg]
    (for a revolute joint: the tilt of its axis) and the zero offset [deg] (revolute) or
    [mm] (prismatic; the units in the header, and in the cells when both kinds changed);
    ``± std`` (1 sigma) when known. Added and removed joints follow, with
    their origin (``xyz`` [mm], ``rpy`` [deg]).
    """
    if not changes:
        return "no joint origin changed"
    changed = [c for c in changes if c.status == "changed"]
    w = max([len("joint"), *(len(c.joint) for c in changed)])
    offset, mixed = _zero_offset_title(changed)
    header = (
        f"{'joint':<{w}} {'type':<10} {'dx [mm]':>10} {'dy [mm]':>10} {'dz [mm]':>10} "
        f"{'rotation [deg]':>15} {offset:>18}"
    )
    lines = [header]
    lines += [_changed_row(c, (w, len(offset)), decimals, mixed) for c in changed]
    if any(c.translation_std is not None for c in changes):
        lines.append("(± one standard deviation)")
    lines += [_added_or_removed_row(c, decimals) for c in changes if c.status != "changed"]
    return "\n".join(lines)


def _changed_row(c: OriginChange, widths: tuple[int, int], decimals: int, unit: bool) -> str:
    """A changed joint's row: ``dx dy dz`` [mm], rotation [deg], zero offset [deg or mm].

    ``widths``: of the joint and zero offset columns; ``unit``: write the zero offset's unit
    in the cell (revolute and prismatic joints mixed).
    """
    t, ts = c.translation * 1e3, c.translation_std
    cells = [
        _pm(float(t[i]), None if ts is None else float(ts[i]) * 1e3, decimals) for i in range(3)
    ]
    rot = _pm(
        math.degrees(c.rotation_angle),
        None if c.rotation_std is None else math.degrees(c.rotation_std),
        decimals,
    )
    off = _zero_offset_cell(c, decimals, unit)
    width, off_width = widths
    return (
        f"{c.joint:<{width}} {c.type:<10} {cells[0]:>10} {cells[1]:>10} {cells[2]:>10} "
        f"{rot:>15} {off:>{max(18, off_width)}}"
    )


def _zero_offset_title(changed: Sequence[OriginChange]) -> tuple[str, bool]:
    """(The zero offset column's title with its units, whether both units occur)."""
    units = sorted({_zero_offset_unit(c) for c in changed if c.zero_offset is not None})
    return f"zero offset [{', '.join(units or ['deg'])}]", len(units) > 1


def _zero_offset_unit(c: OriginChange) -> str:
    """The unit of a joint's zero offset in the table: mm (prismatic) or deg."""
    return "mm" if c.type == "prismatic" else "deg"


def _zero_offset_cell(c: OriginChange, decimals: int, unit: bool) -> str:
    """The zero offset in deg (revolute) or mm (prismatic) with its std, ``-`` for none.

    ``unit``: followed by its unit.
    """
    if c.zero_offset is None:
        return "-"
    scale = 1e3 if c.type == "prismatic" else 180.0 / math.pi
    std = None if c.zero_offset_std is None else c.zero_offset_std * scale
    text = _pm(c.zero_offset * scale, std, decimals)
    return f"{text} {_zero_offset_unit(c)}" if unit else text


def _added_or_removed_row(c: OriginChange, decimals: int) -> str:
    """An added or removed joint's line: its origin, ``xyz`` [mm] and ``rpy`` [deg]."""
    T = c.new if c.new is not None else c.old
    assert T is not None
    xyz = " ".join(_num(v * 1e3, decimals) for v in T[:3, 3])
    rpy = " ".join(_num(math.degrees(v), decimals) for v in nearest_rpy(T[:3, :3]))
    return f"{c.status}: {c.joint} ({c.type}, {c.parent} -> {c.child}): xyz {xyz} mm, rpy {rpy} deg"


__all__ = [
    "ORIGIN_FD_STEP",
    "UNCHANGED_TOL",
    "OriginChange",
    "calibration_origin_changes",
    "format_origin_changes",
    "urdf_origin_changes",
]

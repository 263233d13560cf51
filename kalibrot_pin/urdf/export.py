"""DH -> URDF: write a calibrated URDF by patching the original, or generate one from a DH model.

:func:`calibrated_urdf_text` / :func:`write_calibrated_urdf` take the :class:`URDFChain`
a calibration started from and the calibrated :class:`DHModel`, and rewrite **only** the
``<origin>`` of the chain's joints (moving joints and the fixed joints on the way) in the
**original XML text**. Everything else (meshes with their ``package://`` paths, inertias,
limits, ``<mimic>``, ``<transmission>``, ``<gazebo>``, comments, formatting) is kept
verbatim; yourdfpy's writer would drop several of these tags.

How the calibrated geometry is mapped onto the URDF:

* the URDF root stays the world frame (as in :func:`~kalibrot_pin.urdf.dh_from_urdf`); the
  links above the chain's base link and those before its first moving joint do not move;
* every URDF link moved by joint ``k`` keeps its pose relative to the frame right after
  joint ``k``'s elementary motion (:func:`kalibrot_pin.urdf.joint_frames`), whose z axis is
  the joint axis line: so each joint axis still passes through its child link origin and
  the ``<axis>`` elements never need to change;
* the tip link is placed at ``F_n · tool`` of the calibrated model (the fixed joint leading
  to it absorbs the tool change). If the tip is directly the child of the last moving joint,
  an extra fixed link ``<tip>_calibrated`` carries the calibrated tool pose;
* joint zero offsets (theta, d) are folded into the origins, never into
  ``<calibration rising>`` (which Pinocchio and robot_state_publisher ignore);
* a patched ``rpy`` is, of the equivalent triples ``(r, p, y)`` and
  ``(r + pi, pi - p, y + pi)`` (each angle up to a multiple of 2 pi), the one nearest the
  ``rpy`` the original file wrote (:func:`nearest_rpy`): a 0.5 deg change of
  ``0 1.5708 0`` stays near ``0 1.5708 0`` instead of flipping to ``-3.12 1.56 -3.12``.
  Near pitch +-90 deg roll and yaw are coupled, so they can still move much more than the
  rotation does; ``kalibrot-pin diff`` reports the rotation angle itself.

:func:`urdf_from_dh` generates a URDF from a bare DH model (cylinders along the links, one
link per DH frame and a ``tool`` link).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin import files
from kalibrot_pin.exceptions import URDFError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel
from kalibrot_pin.urdf._text import (
    _fmt,
    _indent_before,
    _rpy,
    _scan_joints,
    _set_attr,
    _Span,
    origin_attributes,
)
from kalibrot_pin.urdf.chain import URDFChain
from kalibrot_pin.urdf.fit import dh_frames, joint_frames
from kalibrot_pin.urdf.tree import URDFTree, parse_urdf

FloatArray = NDArray[np.float64]
logger = logging.getLogger(__name__)

MEASUREMENT_FRAME_LINK = "measurement_frame"
MARKER_LINK_PREFIX = "marker_"
_UNCHANGED_TOL = 1e-14
_RPY_ATTR_RE = re.compile(r"\brpy\s*=\s*(?:\"([^\"]*)\"|'([^']*)')")


def nearest_rpy(R: ArrayLike, reference: ArrayLike = (0.0, 0.0, 0.0)) -> FloatArray:
    """Roll, pitch, yaw [rad] of ``R`` nearest ``reference``, among the equivalent triples.

    ``R = Rz(y) Ry(p) Rx(r)`` holds for ``(r, p, y)`` (Pinocchio's ``matrixToRpy``, pitch in
    [-pi/2, pi/2]) and for ``(r + pi, pi - p, y + pi)``, and for either with any angle moved
    by a multiple of 2 pi. Each candidate's angles are moved by the multiple of 2 pi that
    puts them nearest the reference's; the candidate with the smaller largest difference
    wins (the first one on a tie).

    Args:
        R: Rotation matrix (3, 3).
        reference: The rpy triple (3,) [rad] to stay near, e.g. the one the original URDF
            wrote for this origin.

    Returns:
        The triple (3,) [rad]; ``matrix_from_rpy`` of it is ``R`` to rounding.
    """
    ref = np.asarray(reference, dtype=float).reshape(3)
    r, p, y = _rpy(np.asarray(R, dtype=float))
    best: FloatArray | None = None
    best_gap = np.inf
    for cand in (np.array([r, p, y]), np.array([r + np.pi, np.pi - p, y + np.pi])):
        cand = cand + 2.0 * np.pi * np.round((ref - cand) / (2.0 * np.pi))
        gap = float(np.max(np.abs(cand - ref)))
        if gap < best_gap - 1e-12:
            best, best_gap = cand, gap
    assert best is not None
    return best


def _written_rpy(tag: str) -> FloatArray:
    """The ``rpy`` an ``<origin .../>`` tag wrote (zeros when absent or unreadable)."""
    m = _RPY_ATTR_RE.search(tag)
    if m is None:
        return np.zeros(3)
    try:
        vals = np.array([float(v) for v in (m.group(1) or m.group(2) or "").split()])
    except ValueError:
        return np.zeros(3)
    return vals if vals.shape == (3,) and np.all(np.isfinite(vals)) else np.zeros(3)


def _check_rigid(T: ArrayLike, what: str) -> FloatArray:
    try:
        arr = np.array(T, dtype=float)
    except (TypeError, ValueError) as err:
        raise URDFError(f"{what} must be a numeric (4, 4) transform: {err}") from err
    if arr.shape == (3,):
        arr = se3.transform(None, arr)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise URDFError(
            f"{what} must be a finite (4, 4) transform or a (3,) point, got {arr.shape}"
        )
    R = arr[:3, :3]
    if (
        np.abs(R.T @ R - np.eye(3)).max() > 1e-6
        or np.linalg.det(R) < 0
        or not np.allclose(arr[3], [0, 0, 0, 1])
    ):
        raise URDFError(f"{what} is not a rigid transform (rotation not orthonormal)")
    return arr


# ----------------------------------------------------------------------------- export
def calibrated_link_poses(chain: URDFChain, calibrated: DHModel) -> tuple[FloatArray, FloatArray]:
    """Calibrated poses (in the URDF root frame, q = 0) of the chain's path links.

    Returns:
        ``(poses, tip_residual)``: poses (L, 4, 4) of :attr:`URDFChain.path_links`, and the
        residual transform (4, 4) from the placed tip link to the calibrated tool pose
        (identity unless the tip link is the child of the last moving joint).
    """
    _check_compatible(chain, calibrated)
    J = joint_frames(chain.model)
    Jc = joint_frames(calibrated)
    Fc = dh_frames(calibrated)
    moves = [Jc[k] @ se3.inverse(J[k]) for k in range(chain.n_joints)]
    poses = np.empty_like(chain.link_poses)
    for k, (body, T) in enumerate(zip(chain.path_bodies, chain.link_poses, strict=True)):
        poses[k] = T if body == 0 else moves[body - 1] @ T
    T_tool = Fc[-1] @ calibrated.tool
    tree_joints = chain.tree.joints
    last = tree_joints[chain.path_joint_names[-1]]
    residual = np.eye(4)
    if last.type == "fixed":
        poses[-1] = T_tool
    else:
        residual = se3.inverse(poses[-1]) @ T_tool
    return poses, residual


def _check_compatible(chain: URDFChain, calibrated: DHModel) -> None:
    if not isinstance(calibrated, DHModel):
        raise URDFError(f"`calibrated` must be a DHModel, got {type(calibrated).__name__}")
    if calibrated.n_joints != chain.n_joints or calibrated.joint_types != chain.model.joint_types:
        raise URDFError(
            f"calibrated model has joints {calibrated.joint_types} but the chain "
            f"{chain.base_link!r} -> {chain.tip!r} of {chain.source} has {chain.model.joint_types}"
        )
    if calibrated.convention != chain.model.convention or calibrated.hayati != chain.model.hayati:
        # the joint frames (where link meshes hang) are only comparable in one parametrisation
        raise URDFError(
            f"calibrated model is {calibrated.convention} DH with Hayati links "
            f"{[i + 1 for i, h in enumerate(calibrated.hayati) if h]} but the chain of "
            f"{chain.source} is {chain.model.convention} with Hayati links "
            f"{list(chain.hayati_links)}; calibrate chain.model's parameters"
        )


def calibrated_urdf_text(
    chain: URDFChain,
    calibrated: DHModel,
    *,
    measurement_frame: ArrayLike | None = None,
    markers: Sequence[ArrayLike] | None = None,
    others: Sequence[tuple[Any, ...]] = (),
) -> str:
    """The original URDF text with the chain's joint origins set to the calibrated model.

    Args:
        chain: The chain the calibration started from (:func:`~kalibrot_pin.urdf.dh_from_urdf`).
        calibrated: The calibrated DH model: ``chain.model`` with new parameters, base and
            tool (same joints, convention and Hayati links; world frame = the URDF root).
        measurement_frame: Optional ``T_meas_root`` (4, 4): pose of the URDF root link in
            the measurement frame (``CalibrationResult.measurement_frame``). Adds a link
            ``measurement_frame`` as the new root, with a fixed joint
            ``measurement_frame_joint`` to the old root.
        markers: Optional marker poses ``T_tip_marker`` ((4, 4) or (3,) points [m]) in the
            calibrated tip frame; adds links ``marker_1, marker_2, ...`` fixed to the tip.
        others: Other chains of the same URDF and their calibrated models, patched the same
            way (a sensor branch with its mount, a second arm): ``(chain, model)`` or
            ``(chain, model, markers)`` with markers fixed to that chain's tip (numbered after
            ``markers``, in order). The chains must not share joints: siblings from a
            common ancestor (world: the URDF root), or branches hanging from this chain's
            tip (world: that tip link, :func:`~kalibrot_pin.urdf.dh_tree_from_urdf`), whose
            base is then taken in the calibrated tool frame.

    Returns:
        The patched URDF XML text. Only the ``<origin>`` elements of joints whose placement
        changed are rewritten (or inserted when the joint had none).

    Raises:
        URDFError: Incompatible model, bad transforms or a new link name that already exists.
    """
    add_tool_link = True
    if others:
        mine = set(chain.path_joint_names)
        text = chain.urdf_text
        first = len(markers or ()) + 1
        _, residual = calibrated_link_poses(chain, calibrated)
        for item in others:
            other, model = item[0], item[1]
            extra = list(item[2]) if len(item) > 2 else []
            shared = sorted(mine & set(other.path_joint_names))
            if shared:
                raise URDFError(
                    f"{chain.source}: chains {chain.tip!r} and {other.tip!r} share joints "
                    f"{shared}; patch the branches from their common ancestor"
                )
            mine |= set(other.path_joint_names)
            if other.root_link == chain.tip_link and other.base_link == chain.tip_link:
                # a branch hangs from the calibrated tool frame, the tip link times `residual`
                model = model.replace(base=residual @ model.base)
                add_tool_link = bool(markers)
            moved = dataclasses.replace(other, urdf_text=text)
            moved.__dict__.pop("tree", None)
            text = _patched(moved, model, None, extra, first)
            first += len(extra)
        chain = dataclasses.replace(chain, urdf_text=text)
        chain.__dict__.pop("tree", None)
    return _patched(chain, calibrated, measurement_frame, markers, 1, add_tool_link)


def _patched(
    chain: URDFChain,
    calibrated: DHModel,
    measurement_frame: ArrayLike | None,
    markers: Sequence[ArrayLike] | None,
    first: int,
    add_tool_link: bool = True,
) -> str:
    """One chain patched into its text; markers numbered from ``first``.

    ``add_tool_link``: whether a calibrated tool pose off the tip link gets its own link (not
    when branches hanging from the tip absorb it).
    """
    poses, residual = calibrated_link_poses(chain, calibrated)
    text = chain.urdf_text
    source = chain.source
    tree = chain.tree
    spans, robot_open, robot_close = _scan_joints(text, source)
    edits = _origin_edits(chain, poses, spans)
    existing = set(tree.links)
    if measurement_frame is not None:
        head = _measurement_frame_text(measurement_frame, tree, existing, source)
        edits.append((robot_open, robot_open, head))
    tail = _tip_links_text(chain, residual, markers, first, add_tool_link, existing)
    if tail:
        edits.append((robot_close, robot_close, tail + "\n"))
    out = text
    for a, b, rep in sorted(edits, key=lambda e: e[0], reverse=True):
        out = out[:a] + rep + out[b:]
    parse_urdf(out, f"patched {source}")  # the result must still be a valid tree
    return out


def _origin_edits(
    chain: URDFChain, poses: FloatArray, spans: dict[str, _Span]
) -> list[tuple[int, int, str]]:
    """Text edits ``(start, end, replacement)`` of the path joints whose origin changed.

    A joint's ``<origin>`` tag gets the new ``xyz`` and ``rpy`` (the rpy nearest the one it
    wrote); a joint without one gets an ``<origin>`` inserted after its start tag.
    """
    text, source, tree = chain.urdf_text, chain.source, chain.tree
    edits: list[tuple[int, int, str]] = []
    for k, jn in enumerate(chain.path_joint_names):
        new = se3.inverse(poses[k]) @ poses[k + 1]
        old = tree.joints[jn].origin
        if np.abs(new - old).max() <= _UNCHANGED_TOL:
            continue
        span = spans.get(jn)
        if span is None:  # pragma: no cover - parse_urdf and the scanner agree on joints
            raise URDFError(f"{source}: cannot locate <joint name={jn!r}> in the text")
        xyz, _ = origin_attributes(new)
        reference = np.zeros(3) if span.origin is None else _written_rpy(text[slice(*span.origin)])
        rpy = " ".join(_fmt(v) for v in nearest_rpy(new[:3, :3], reference))
        if span.origin is not None:
            a, b = span.origin
            tag = _set_attr(_set_attr(text[a:b], "xyz", xyz), "rpy", rpy)
            edits.append((a, b, tag))
        else:
            ind = _indent_before(text, span.start)
            inserted = f'\n{ind}  <origin xyz="{xyz}" rpy="{rpy}"/>'
            edits.append((span.start_tag_end, span.start_tag_end, inserted))
    return edits


def _measurement_frame_text(
    measurement_frame: ArrayLike, tree: URDFTree, existing: set[str], source: str
) -> str:
    """The new root link ``measurement_frame`` and its fixed joint to the old root."""
    T_mr = _check_rigid(measurement_frame, "`measurement_frame`")
    roots = tree.roots
    if len(roots) != 1:
        raise URDFError(f"{source}: {len(roots)} root links {list(roots)}; cannot add a parent")
    if MEASUREMENT_FRAME_LINK in existing:
        raise URDFError(f"{source}: a link named {MEASUREMENT_FRAME_LINK!r} already exists")
    xyz, rpy = origin_attributes(T_mr)
    return (
        f'\n  <link name="{MEASUREMENT_FRAME_LINK}"/>\n'
        f'  <joint name="{MEASUREMENT_FRAME_LINK}_joint" type="fixed">\n'
        f'    <parent link="{MEASUREMENT_FRAME_LINK}"/>\n'
        f'    <child link="{roots[0]}"/>\n'
        f'    <origin xyz="{xyz}" rpy="{rpy}"/>\n'
        f"  </joint>"
    )


def _tip_links_text(
    chain: URDFChain,
    residual: FloatArray,
    markers: Sequence[ArrayLike] | None,
    first: int,
    add_tool_link: bool,
    existing: set[str],
) -> str:
    """The fixed links added below the tip: ``<tip>_calibrated``, then the markers."""
    source = chain.source
    tail: list[str] = []
    tip_parent = chain.tip_link
    if add_tool_link and np.abs(residual - np.eye(4)).max() > 1e-12:
        tool_link = f"{chain.tip_link}_calibrated"
        if tool_link in existing:
            raise URDFError(f"{source}: a link named {tool_link!r} already exists")
        logger.warning(
            "tip %r is the child of the last moving joint; the calibrated tool pose goes to a "
            "new fixed link %r",
            chain.tip_link,
            tool_link,
        )
        tail.append(_fixed_link_text(tool_link, chain.tip_link, residual))
        tip_parent = tool_link
    for i, mk in enumerate(markers or ()):
        T_tm = _check_rigid(mk, f"`markers[{i}]`")
        name = f"{MARKER_LINK_PREFIX}{first + i}"
        if name in existing:
            raise URDFError(f"{source}: a link named {name!r} already exists")
        tail.append(_fixed_link_text(name, tip_parent, T_tm))
    return "".join(tail)


def _fixed_link_text(name: str, parent: str, T: FloatArray) -> str:
    xyz, rpy = origin_attributes(T)
    return (
        f'  <link name="{name}"/>\n'
        f'  <joint name="{name}_joint" type="fixed">\n'
        f'    <parent link="{parent}"/>\n'
        f'    <child link="{name}"/>\n'
        f'    <origin xyz="{xyz}" rpy="{rpy}"/>\n'
        f"  </joint>\n"
    )


def write_calibrated_urdf(
    chain: URDFChain,
    calibrated: DHModel,
    path: str | os.PathLike[str],
    *,
    measurement_frame: ArrayLike | None = None,
    markers: Sequence[ArrayLike] | None = None,
    others: Sequence[tuple[Any, ...]] = (),
    force: bool = False,
    transaction: files.OutputTransaction | None = None,
) -> Path:
    """Write the calibrated URDF (see :func:`calibrated_urdf_text`) atomically to ``path``.

    Args:
        chain: The chain the calibration started from.
        calibrated: The calibrated DH model.
        path: Output file; never the chain's input URDF. Its folder must exist.
        measurement_frame: Optional ``T_meas_root`` (4, 4), see :func:`calibrated_urdf_text`.
        markers: Optional marker poses in the tip frame, see :func:`calibrated_urdf_text`.
        others: Other chains and their calibrated models, see :func:`calibrated_urdf_text`.
        force: Overwrite an existing output file.
        transaction: Write within this :class:`~kalibrot_pin.files.OutputTransaction`
            (committed by its owner with the other outputs) instead of on its own.

    Returns:
        The path written.

    Raises:
        OutputError: ``path`` is the input file, exists without ``force``, is being written
            by another run, or cannot be written.
    """
    with files.joined(transaction) as tx:
        tx.add_inputs([chain.urdf_path])
        tx.ensure_file(path, force=force)
        tx.reserve()  # before any work
        text = calibrated_urdf_text(
            chain, calibrated, measurement_frame=measurement_frame, markers=markers, others=others
        )
        tx.write_text(path, text)
    return Path(path)


__all__ = [
    "MARKER_LINK_PREFIX",
    "MEASUREMENT_FRAME_LINK",
    "calibrated_link_poses",
    "calibrated_urdf_text",
    "nearest_rpy",
    "write_calibrated_urdf",
]

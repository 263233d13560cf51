"""URDF text -> :class:`URDFTree`: the links and joints of a URDF, parsed and validated.

Only the kinematic elements are read (``<link name>``, ``<joint>`` with its type, parent,
child, origin, axis, limits and mimic); no mesh is loaded. Numbers, names, joint types and
the tree shape (one parent joint per link) are checked here, with messages naming the file.
:func:`kalibrot_pin.urdf.dh_from_urdf` walks the result.

The text must mean the same to Pinocchio's URDF parser (which expands no entity): a DOCTYPE
with an internal subset, an ``<!ENTITY>`` declaration and any entity reference other than
the five predefined ones (``&amp; &lt; &gt; &quot; &apos;``) are refused up front (character
references ``&#...;`` are accepted). Numbers are plain ASCII decimals. Parsing is linear in
the size of the text.
"""

from __future__ import annotations

import gc
import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import URDFError
from kalibrot_pin.geometry import se3

FloatArray = NDArray[np.float64]

MOVING_TYPES: tuple[str, ...] = ("revolute", "continuous", "prismatic")
KNOWN_TYPES: tuple[str, ...] = (
    "revolute",
    "continuous",
    "prismatic",
    "fixed",
    "floating",
    "planar",
)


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
            return se3.transform(se3.exp3(self.axis * q))
        if self.type == "prismatic":
            return se3.transform(None, self.axis * q)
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


# plain ASCII decimal notation only: no "1_0", no full-width or other Unicode digits, no
# "nan"/"inf" (Python's float() accepts all of these, the URDF's C++ readers do not);
# numbers are separated by blanks (or commas), one regex per attribute
_DECIMAL = r"([+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)"
_SEP = r"[ \t\n\r,]"
_NUMBERS_RE = {
    n: re.compile(_SEP + "*" + (_SEP + "+").join([_DECIMAL] * n) + _SEP + "*") for n in (1, 3)
}


def _floats(text: str | None, n: int, default: Sequence[float], where: str) -> list[float]:
    """``n`` finite numbers of an attribute value in plain ASCII decimal notation."""
    if text is None:
        return list(default)
    m = _NUMBERS_RE[n].fullmatch(text)
    if m is not None:
        vals = [float(g) for g in m.groups()]
        if all(map(math.isfinite, vals)):
            return vals
    raise URDFError(f"{where}: expected {n} finite numbers, got {text!r}")


def _origin(elem: ET.Element | None, where: str) -> tuple[list[float], list[float]]:
    """``(xyz, rpy)`` of an ``<origin>`` element (zeros when absent) [m, rad]."""
    if elem is None:
        return [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    xyz = _floats(elem.get("xyz"), 3, (0.0, 0.0, 0.0), f"{where} <origin xyz>")
    rpy = _floats(elem.get("rpy"), 3, (0.0, 0.0, 0.0), f"{where} <origin rpy>")
    return xyz, rpy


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


# comments, CDATA sections and processing instructions: their text is not markup
_NOT_MARKUP_RE = re.compile(r"<!--.*?-->|<!\[CDATA\[.*?\]\]>|<\?.*?\?>", re.S)
_DTD_RE = re.compile(r"<!DOCTYPE\b[^>\[]*\[|<!ENTITY\b")
_ENTITY_REF_RE = re.compile(r"&(?!(?:amp|lt|gt|quot|apos);)([A-Za-z_:][\w.:\-]*);")


def _check_no_entities(text: str, source: str) -> None:
    """Refuse entity declarations and references that Pinocchio's parser would not expand."""
    masked = _NOT_MARKUP_RE.sub(lambda m: " " * len(m.group(0)), text)
    dtd = _DTD_RE.search(masked)
    ref = _ENTITY_REF_RE.search(masked)
    if dtd is None and ref is None:
        return
    if dtd is not None and (ref is None or dtd.start() < ref.start()):
        line = text.count("\n", 0, dtd.start()) + 1
        raise URDFError(
            f"{source}, line {line}: entity declarations (<!DOCTYPE ... [ ... ]> or <!ENTITY>) "
            "are not supported (Pinocchio's URDF parser does not expand them); expected a URDF "
            "without a DOCTYPE internal subset"
        )
    assert ref is not None
    line = text.count("\n", 0, ref.start()) + 1
    raise URDFError(
        f"{source}, line {line}: entity reference '&{ref.group(1)};' is not supported "
        "(Pinocchio's URDF parser does not expand entities); expected plain text, "
        "&amp; &lt; &gt; &quot; &apos; or a character reference &#...;"
    )


def parse_urdf(text: str, source: str = "<string>") -> URDFTree:
    """Parse URDF XML text into a :class:`URDFTree` (no meshes are loaded), in linear time.

    Args:
        text: The URDF XML text.
        source: File name used in error messages.

    Raises:
        URDFError: Malformed XML, an entity declaration or a reference to an entity other
            than the five predefined ones, a joint referring to an unknown link, a link with
            two parent joints (a loop), a bad number or a zero-length axis.
    """
    if not isinstance(text, str):
        raise URDFError(f"{source}: expected the URDF XML text, got {type(text).__name__}")
    _check_no_entities(text, source)
    # the cyclic garbage collector would scan the growing tree again and again (3x the time of
    # a 280,000-link file); the elements hold no reference cycles, so it is paused meanwhile
    paused = gc.isenabled()
    gc.disable()
    try:
        return _parse_tree(text, source)
    finally:
        if paused:
            gc.enable()


def _parse_tree(text: str, source: str) -> URDFTree:
    root = _robot_element(text, source)
    links = _link_names(root, source)
    # one pass over the joints checks them in file order (the first bad one is reported);
    # the origin matrices are then built in one vectorised step
    table = _JointTable(set(links))
    for el in root.findall("joint"):
        table.add(el, source)
    joints = table.joints()
    if not links:
        raise URDFError(f"{source}: no <link> element")
    return URDFTree(
        name=root.get("name", "robot"),
        links=tuple(links),
        joints=joints,
        parent_joint=table.parent_joint,
        source=source,
    )


def _robot_element(text: str, source: str) -> ET.Element:
    """The ``<robot>`` root element of the XML text."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise URDFError(f"{source}: malformed XML: {err}") from err
    if root.tag != "robot":
        raise URDFError(f"{source}: root element is <{root.tag}>, expected <robot>")
    return root


def _link_names(root: ET.Element, source: str) -> list[str]:
    """The names of the top-level ``<link>`` elements, in file order (each named once)."""
    links: list[str] = []
    link_set: set[str] = set()
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise URDFError(f"{source}: a <link> has no name")
        if name in link_set:
            raise URDFError(f"{source}: link {name!r} is defined twice")
        links.append(name)
        link_set.add(name)
    return links


class _JointTable:
    """The joints read so far, column by column (origins are built at the end, at once)."""

    def __init__(self, link_set: set[str]) -> None:
        self.link_set = link_set
        self.fields: list[tuple[str, str, str, str, tuple[float, float], str | None]] = []
        self.xyzs: list[list[float]] = []
        self.rpys: list[list[float]] = []
        self.axes: list[list[float]] = []
        self.parent_joint: dict[str, str] = {}
        self.names: set[str] = set()

    def add(self, el: ET.Element, source: str) -> None:
        """Check one ``<joint>`` element and append it (errors name the file and joint)."""
        name = el.get("name")
        if not name:
            raise URDFError(f"{source}: a <joint> has no name")
        where = f"{source}: joint {name!r}"
        if name in self.names:
            raise URDFError(f"{where} is defined twice")
        self.names.add(name)
        jtype = el.get("type", "")
        if jtype not in KNOWN_TYPES:
            raise URDFError(f"{where}: unknown type {jtype!r}; expected one of {KNOWN_TYPES}")
        parent, child = self._links(el, where)
        axis = _joint_axis(el, jtype, where)
        limits = _joint_limits(el, jtype, where)
        xyz, rpy = _origin(el.find("origin"), where)
        me = el.find("mimic")
        mimic = me.get("joint") if me is not None else None
        self.fields.append((name, jtype, parent, child, limits, mimic))
        self.xyzs.append(xyz)
        self.rpys.append(rpy)
        self.axes.append(axis)
        self.parent_joint[child] = name

    def _links(self, el: ET.Element, where: str) -> tuple[str, str]:
        """``(parent, child)`` links of a joint: both defined, the child not yet a child."""
        pe, ce = el.find("parent"), el.find("child")
        parent = pe.get("link") if pe is not None else None
        child = ce.get("link") if ce is not None else None
        if not parent or not child:
            raise URDFError(f"{where}: needs <parent link=...> and <child link=...>")
        for role, lk in (("parent", parent), ("child", child)):
            if lk not in self.link_set:
                raise URDFError(f"{where}: {role} link {lk!r} is not defined")
        if child in self.parent_joint:
            raise URDFError(
                f"{where}: link {child!r} is already the child of joint "
                f"{self.parent_joint[child]!r} (a kinematic loop; a URDF must be a tree)"
            )
        return parent, child

    def joints(self) -> dict[str, URDFJoint]:
        """The joints by name, in file order, with their origin matrices built at once."""
        origins = np.zeros((len(self.fields), 4, 4))
        if self.fields:
            origins[:, :3, :3] = se3.matrix_from_rpy(np.array(self.rpys, dtype=float))
            origins[:, :3, 3] = np.array(self.xyzs, dtype=float)
            origins[:, 3, 3] = 1.0
        axis_arr = np.array(self.axes, dtype=float).reshape(-1, 3)
        joints: dict[str, URDFJoint] = {}
        for k, (name, jtype, parent, child, limits, mimic) in enumerate(self.fields):
            joints[name] = URDFJoint(
                name=name,
                type=jtype,
                parent=parent,
                child=child,
                origin=origins[k],
                axis=axis_arr[k],
                limits=limits,
                mimic=mimic,
            )
        return joints


def _joint_axis(el: ET.Element, jtype: str, where: str) -> list[float]:
    """Unit ``<axis xyz>`` of a moving joint (default x; ``[1, 0, 0]`` for other types)."""
    if jtype not in MOVING_TYPES:
        return [1.0, 0.0, 0.0]
    ae = el.find("axis")
    axis = _floats(ae.get("xyz") if ae is not None else None, 3, (1.0, 0.0, 0.0),
                   f"{where} <axis xyz>")  # fmt: skip
    norm = math.hypot(*axis)
    if norm < 1e-9:
        raise URDFError(f"{where}: zero-length <axis xyz={ae.get('xyz')!r}>")  # type: ignore[union-attr]
    return [a / norm for a in axis]


def _joint_limits(el: ET.Element, jtype: str, where: str) -> tuple[float, float]:
    """``(lower, upper)`` of a revolute or prismatic joint's ``<limit>`` (else infinite)."""
    le = el.find("limit")
    if le is None or jtype not in ("revolute", "prismatic"):
        return -math.inf, math.inf
    lo = _floats(le.get("lower"), 1, (0.0,), f"{where} <limit lower>")[0]
    hi = _floats(le.get("upper"), 1, (0.0,), f"{where} <limit upper>")[0]
    if lo > hi:
        raise URDFError(f"{where}: <limit> lower {lo} is above upper {hi}")
    return lo, hi


__all__ = ["KNOWN_TYPES", "MOVING_TYPES", "URDFJoint", "URDFTree", "parse_urdf"]

"""URDF text for the writers: exact origin attributes, and the joints located in the text.

:func:`origin_attributes` writes a transform as ``xyz`` / ``rpy`` strings that read back to
the same floats. :func:`_scan_joints` finds the top-level ``<joint>`` elements and their
first ``<origin>`` in the original text (comments, CDATA, processing instructions and the
DOCTYPE masked), so that :func:`kalibrot_pin.urdf.export.calibrated_urdf_text` can rewrite
those few tags and keep every other character.
"""

from __future__ import annotations

import re

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import URDFError

FloatArray = NDArray[np.float64]


# ----------------------------------------------------------------------------- numbers
def _fmt(x: float) -> str:
    x = float(x)
    if abs(x) < 1e-15:
        return "0"
    s = repr(x)
    return s[:-2] if s.endswith(".0") else s


def _rpy(R: FloatArray) -> FloatArray:
    import pinocchio as pin

    return np.asarray(pin.rpy.matrixToRpy(np.ascontiguousarray(R)), dtype=float)


def origin_attributes(T: FloatArray) -> tuple[str, str]:
    """URDF ``(xyz, rpy)`` attribute strings of a (4, 4) transform (round-trip exact)."""
    xyz = " ".join(_fmt(v) for v in T[:3, 3])
    rpy = " ".join(_fmt(v) for v in _rpy(T[:3, :3]))
    return xyz, rpy


# ----------------------------------------------------------------------------- XML scan
_MASK_RE = re.compile(r"<!--.*?-->|<!\[CDATA\[.*?\]\]>|<\?.*?\?>|<!DOCTYPE[^>]*>", re.S)
_TAG_RE = re.compile(r"<(/?)([A-Za-z_][\w:.\-]*)((?:[^>\"']|\"[^\"]*\"|'[^']*')*?)(/?)>")
_NAME_RE = re.compile(r"\bname\s*=\s*(?:\"([^\"]*)\"|'([^']*)')")


def _mask(text: str) -> str:
    return _MASK_RE.sub(lambda m: " " * len(m.group(0)), text)


class _Span:
    __slots__ = ("start", "start_tag_end", "end", "origin")

    def __init__(self, start: int, start_tag_end: int) -> None:
        self.start = start
        self.start_tag_end = start_tag_end
        self.end = -1
        self.origin: tuple[int, int] | None = None


def _scan_joints(text: str, source: str) -> tuple[dict[str, _Span], int, int]:
    """Spans of top-level ``<joint>`` elements, end of ``<robot>`` start tag, ``</robot>``."""
    scan = _JointScan(source)
    for m in _TAG_RE.finditer(_mask(text)):
        closing, tag, attrs, selfclose = m.group(1), m.group(2), m.group(3), m.group(4)
        if closing:
            scan.close(m, tag)
        else:
            scan.open(m, tag, attrs, bool(selfclose))
    if scan.robot_open < 0 or scan.robot_close < 0:
        raise URDFError(f"{source}: no <robot> ... </robot> element")
    return scan.joints, scan.robot_open, scan.robot_close


class _JointScan:
    """The state of :func:`_scan_joints`: the open tags and the joints found so far."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.stack: list[str] = []
        self.joints: dict[str, _Span] = {}
        self.current: _Span | None = None  # the top-level joint being read
        self.robot_open = -1  # end of the <robot> start tag
        self.robot_close = -1  # start of </robot>

    def close(self, m: re.Match[str], tag: str) -> None:
        """A closing tag ``</tag>``: it must close the innermost open tag."""
        stack = self.stack
        if not stack or stack[-1] != tag:
            raise URDFError(f"{self.source}: unbalanced </{tag}> at character {m.start()}")
        stack.pop()
        if tag == "joint" and self.current is not None and len(stack) == 1:
            self.current.end = m.end()
            self.current = None
        if tag == "robot" and not stack:
            self.robot_close = m.start()

    def open(self, m: re.Match[str], tag: str, attrs: str, selfclose: bool) -> None:
        """A start (or self-closing) tag: the robot, a top-level joint or its origin."""
        stack = self.stack
        if tag == "robot" and not stack:
            self.robot_open = m.end()
        elif tag == "joint" and stack == ["robot"] and not selfclose:
            self._open_joint(m, attrs)
        elif tag == "origin" and stack == ["robot", "joint"]:
            self._note_origin(m)
        if not selfclose:
            stack.append(tag)

    def _open_joint(self, m: re.Match[str], attrs: str) -> None:
        """A top-level ``<joint>`` start tag: a new span if it has a name."""
        nm = _NAME_RE.search(attrs)
        if nm:
            self.current = _Span(m.start(), m.end())
            self.joints[nm.group(1) if nm.group(1) is not None else nm.group(2)] = self.current

    def _note_origin(self, m: re.Match[str]) -> None:
        """An ``<origin>`` directly in a joint: the first one is the joint's."""
        if self.current is not None and self.current.origin is None:
            self.current.origin = (m.start(), m.end())


def _set_attr(tag: str, attr: str, value: str) -> str:
    pat = re.compile(r"(\b" + attr + r"\s*=\s*)(\"[^\"]*\"|'[^']*')")
    if pat.search(tag):
        return pat.sub(lambda m: m.group(1) + f'"{value}"', tag, count=1)
    m = re.match(r"<origin\b", tag)
    assert m is not None
    return tag[: m.end()] + f' {attr}="{value}"' + tag[m.end() :]


def _indent_before(text: str, pos: int) -> str:
    line_start = text.rfind("\n", 0, pos) + 1
    prefix = text[line_start:pos]
    return prefix if prefix.strip() == "" else ""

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
    masked = _mask(text)
    stack: list[str] = []
    joints: dict[str, _Span] = {}
    current: _Span | None = None
    robot_open = robot_close = -1
    for m in _TAG_RE.finditer(masked):
        closing, tag, attrs, selfclose = m.group(1), m.group(2), m.group(3), m.group(4)
        if closing:
            if not stack or stack[-1] != tag:
                raise URDFError(f"{source}: unbalanced </{tag}> at character {m.start()}")
            stack.pop()
            if tag == "joint" and current is not None and len(stack) == 1:
                current.end = m.end()
                current = None
            if tag == "robot" and not stack:
                robot_close = m.start()
            continue
        if tag == "robot" and not stack:
            robot_open = m.end()
        if tag == "joint" and stack == ["robot"] and not selfclose:
            nm = _NAME_RE.search(attrs)
            if nm:
                current = _Span(m.start(), m.end())
                joints[nm.group(1) if nm.group(1) is not None else nm.group(2)] = current
        if tag == "origin" and stack == ["robot", "joint"] and current is not None:
            if current.origin is None:
                current.origin = (m.start(), m.end())
        if not selfclose:
            stack.append(tag)
    if robot_open < 0 or robot_close < 0:
        raise URDFError(f"{source}: no <robot> ... </robot> element")
    return joints, robot_open, robot_close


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

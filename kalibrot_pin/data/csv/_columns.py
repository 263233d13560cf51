"""Column roles of a measurement CSV header: joints, marker points, orientation, ignored.

Maps the header names to the joint columns, the ``x,y,z`` / ``x1,y1,z1,...`` point
columns and the one optional orientation (quaternion ``qx,qy,qz,qw`` or roll-pitch-yaw
``phix,phiy,phiz``), checking that the naming scheme is complete and consistent.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from kalibrot_pin.exceptions import DatasetError

TIME_COLUMNS: frozenset[str] = frozenset({"t", "time", "timestamp", "stamp", "time_s"})
"""Column names ignored (with a :class:`DataWarning`) when the joint names are not given."""

_POINT_RE = re.compile(r"^([xyz])([0-9]*)$")
_QUAT_RE = re.compile(r"^q([xyzw])([0-9]*)$")
_RPY_RE = re.compile(r"^phi([xyz])([0-9]*)$")


@dataclass(frozen=True)
class _Layout:
    joints: tuple[int, ...]
    joint_names: tuple[str, ...]
    points: tuple[tuple[int, int, int], ...]
    quat: tuple[int, int, int, int] | None
    rpy: tuple[int, int, int] | None
    ignored: tuple[str, ...]
    absent: tuple[str, ...] = ()


def _measurement_kind(name: str) -> tuple[str, str, int | None] | None:
    """(kind, axis, marker number or None) of a measurement column name, else None."""
    for kind, rx in (("point", _POINT_RE), ("quat", _QUAT_RE), ("rpy", _RPY_RE)):
        m = rx.match(name)
        if m:
            num = m.group(2)
            return kind, m.group(1), (int(num) if num else None)
    return None


_Groups = dict[tuple[str, int | None], dict[str, int]]
"""Measurement columns by (kind, marker number or None): axis -> column index."""

_ORIENTATION_AXES = {"quat": ("q", "xyzw"), "rpy": ("phi", "xyz")}
"""Per orientation kind: the column-name prefix and the axes (``qx..qw``, ``phix..phiz``)."""


def _given_names(joint_names: Sequence[str] | None) -> tuple[str, ...] | None:
    """The caller's joint names as strings (None when not given), refused when repeated."""
    if joint_names is None:
        return None
    given = tuple(str(s) for s in joint_names)
    if len(set(given)) != len(given):
        dup = sorted({s for s in given if given.count(s) > 1})
        raise DatasetError(f"`joint_names` must be unique; repeated: {dup}")
    return given


def _group_columns(header: tuple[str, ...], reserved: set[str]) -> tuple[_Groups, list[str]]:
    """The measurement columns grouped by (kind, marker), and the other column names."""
    groups: _Groups = {}
    others: list[str] = []
    for j, c in enumerate(header):
        if c in reserved:
            continue
        mk = _measurement_kind(c)
        if mk is None:
            others.append(c)
            continue
        kind, axis, num = mk
        groups.setdefault((kind, num), {})[axis] = j
    return groups, others


def _require_axes(
    cols: dict[str, int], prefix: str, axes: str, suffix: str, what: str, source: str
) -> None:
    """Refuse a column group lacking some of its axes (``x1`` and ``y1`` without ``z1``)."""
    names = [f"{prefix}{a}{suffix}" for a in axes]
    missing = [name for a, name in zip(axes, names, strict=True) if a not in cols]
    if missing:
        have = [name for a, name in zip(axes, names, strict=True) if a in cols]
        raise DatasetError(
            f"{source}: {what} columns {have} without {missing}; expected all of " + ",".join(names)
        )


def _check_marker_naming(nums: list[int | None], source: str) -> None:
    """Refuse unnumbered ``x,y,z`` next to numbered markers."""
    if None not in nums:
        return
    if 1 in nums:
        raise DatasetError(
            f"{source}: header has both unnumbered x,y,z and numbered x1,y1,z1 columns; "
            "expected one marker naming scheme"
        )
    if len(nums) > 1:
        raise DatasetError(
            f"{source}: header mixes unnumbered x,y,z with numbered markers {nums[1:]}; "
            "expected x1,y1,z1,x2,... when there are several markers"
        )


def _check_marker_numbers(numbered: list[int], source: str) -> None:
    """Refuse marker numbers that are not 1, 2, ..., K."""
    if numbered and numbered != list(range(1, len(numbered) + 1)):
        raise DatasetError(
            f"{source}: markers are numbered {numbered}; expected consecutive numbers from 1 "
            f"(x1,y1,z1, x2,y2,z2, ...)"
        )


def _point_columns(groups: _Groups, source: str) -> list[tuple[int, int, int]]:
    """The (x, y, z) column indices of each marker, in marker order."""
    point_keys = sorted((k for k in groups if k[0] == "point"), key=lambda k: k[1] or 0)
    nums = [k[1] for k in point_keys]
    _check_marker_naming(nums, source)
    points: list[tuple[int, int, int]] = []
    for key in point_keys:
        cols = groups[key]
        _require_axes(cols, "", "xyz", "" if key[1] is None else str(key[1]), "point", source)
        points.append((cols["x"], cols["y"], cols["z"]))
    _check_marker_numbers([n for n in nums if n is not None], source)
    return points


def _orientation_keys(groups: _Groups, source: str) -> list[tuple[str, int | None]]:
    """The orientation column groups: at most one, of marker 1 (or unnumbered)."""
    ori_keys = [k for k in groups if k[0] != "point"]
    for kind, num in ori_keys:
        if num not in (None, 1):
            names = "qx,qy,qz,qw" if kind == "quat" else "phix,phiy,phiz"
            raise DatasetError(
                f"{source}: orientation columns for marker {num} ({kind}); only the orientation "
                f"of the frame of marker 1 is supported ({names} or numbered 1)"
            )
    if len(ori_keys) > 1:
        kinds = {k for k, _ in ori_keys}
        what = "both quaternion and roll-pitch-yaw" if len(kinds) > 1 else "two sets of"
        raise DatasetError(
            f"{source}: header has {what} orientation columns; expected one orientation"
        )
    return ori_keys


def _orientation_columns(
    groups: _Groups, ori_keys: list[tuple[str, int | None]], orientation: str, source: str
) -> tuple[tuple[int, int, int, int] | None, tuple[int, int, int] | None]:
    """The (quaternion, rpy) column indices (None when absent or ``orientation="ignore"``)."""
    if not ori_keys:
        return None, None
    kind, num = ori_keys[0]
    cols = groups[(kind, num)]
    prefix, axes = _ORIENTATION_AXES[kind]
    _require_axes(cols, prefix, axes, "" if num is None else "1", "orientation", source)
    if orientation == "ignore":
        return None, None
    if kind == "quat":
        return (cols["x"], cols["y"], cols["z"], cols["w"]), None
    return None, (cols["x"], cols["y"], cols["z"])


def _check_measured(
    header: tuple[str, ...],
    source: str,
    has_points: bool,
    has_orientation: bool,
    orientation: str,
    contacts: bool,
) -> None:
    """Refuse a header without the required orientation, or without any measurement."""
    if orientation == "require" and not has_orientation:
        raise DatasetError(
            f"{source}: orientation was required but the header has no qx,qy,qz,qw or "
            "phix,phiy,phiz columns"
        )
    if not has_points and not has_orientation and not contacts:
        raise DatasetError(
            f"{source}: no measurement columns; expected x,y,z (or x1,y1,z1,...) and/or "
            f"qx,qy,qz,qw / phix,phiy,phiz; header is {list(header)}"
        )


def _given_joints(
    header: tuple[str, ...],
    source: str,
    given: tuple[str, ...],
    others: list[str],
    optional_joints: Sequence[str],
) -> tuple[tuple[str, ...], list[str], list[str]]:
    """(joint names, ignored columns, absent optional joints) for the caller's joint names."""
    present = set(header)
    missing = [s for s in given if s not in present]
    optional = set(optional_joints)
    absent = [s for s in missing if s in optional]
    missing = [s for s in missing if s not in absent]
    if missing:
        raise DatasetError(
            f"{source}: joint column(s) {missing} missing; the header has {list(header)}"
            + _did_you_mean(missing, others)
        )
    return given, list(others), absent


def _did_you_mean(missing: Sequence[str], others: Sequence[str]) -> str:
    """``; column 'elbow_jiont': did you mean elbow_joint?`` for each misspelt joint column.

    ``others``: the header's columns that are neither measurements nor joints; each missing
    joint is matched to the closest of them (:func:`difflib.get_close_matches`), each
    column at most once.
    """
    import difflib

    free = list(others)
    hints = []
    for name in missing:
        close = difflib.get_close_matches(name, free, n=1, cutoff=0.6)
        if close:
            free.remove(close[0])
            hints.append(f"; column {close[0]!r}: did you mean {name}?")
    return "".join(hints)


def _header_joints(
    header: tuple[str, ...], source: str, others: list[str]
) -> tuple[tuple[str, ...], list[str], list[str]]:
    """(joint names, ignored time columns, no absent joint) read off the header alone."""
    ignored = [c for c in others if c.lower() in TIME_COLUMNS]
    jnames = tuple(c for c in others if c.lower() not in TIME_COLUMNS)
    if not jnames:
        raise DatasetError(
            f"{source}: no joint columns; expected one column per joint (e.g. q1,q2,...) "
            f"besides the measurement columns; header is {list(header)}"
        )
    return jnames, ignored, []


def _layout(
    header: tuple[str, ...],
    source: str,
    joint_names: Sequence[str] | None,
    orientation: str,
    contacts: bool = False,
    optional_joints: Sequence[str] = (),
) -> _Layout:
    given = _given_names(joint_names)
    groups, others = _group_columns(header, set(given or ()))
    points = _point_columns(groups, source)
    ori_keys = _orientation_keys(groups, source)
    quat, rpy = _orientation_columns(groups, ori_keys, orientation, source)
    has_orientation = quat is not None or rpy is not None
    _check_measured(header, source, bool(points), has_orientation, orientation, contacts)
    if given is not None:
        jnames, ignored, absent = _given_joints(header, source, given, others, optional_joints)
    else:
        jnames, ignored, absent = _header_joints(header, source, others)
    if orientation == "ignore":
        ignored += [header[j] for k in ori_keys for j in groups[k].values()]
    index = {c: j for j, c in enumerate(header)}
    return _Layout(
        joints=tuple(index.get(s, -1) for s in jnames),
        joint_names=jnames,
        points=tuple(points),
        quat=quat,
        rpy=rpy,
        ignored=tuple(ignored),
        absent=tuple(absent),
    )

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


def _layout(
    header: tuple[str, ...],
    source: str,
    joint_names: Sequence[str] | None,
    orientation: str,
    contacts: bool = False,
    optional_joints: Sequence[str] = (),
) -> _Layout:
    index = {c: j for j, c in enumerate(header)}
    given = None if joint_names is None else tuple(str(s) for s in joint_names)
    if given is not None and len(set(given)) != len(given):
        dup = sorted({s for s in given if given.count(s) > 1})
        raise DatasetError(f"`joint_names` must be unique; repeated: {dup}")
    reserved = set(given or ())
    groups: dict[tuple[str, int | None], dict[str, int]] = {}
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
    # points ---------------------------------------------------------------
    point_keys = sorted((k for k in groups if k[0] == "point"), key=lambda k: k[1] or 0)
    nums = [k[1] for k in point_keys]
    if None in nums and 1 in nums:
        raise DatasetError(
            f"{source}: header has both unnumbered x,y,z and numbered x1,y1,z1 columns; "
            "expected one marker naming scheme"
        )
    if None in nums and len(nums) > 1:
        raise DatasetError(
            f"{source}: header mixes unnumbered x,y,z with numbered markers {nums[1:]}; "
            "expected x1,y1,z1,x2,... when there are several markers"
        )
    points: list[tuple[int, int, int]] = []
    for key in point_keys:
        cols = groups[key]
        suffix = "" if key[1] is None else str(key[1])
        missing = [f"{a}{suffix}" for a in "xyz" if a not in cols]
        if missing:
            have = [f"{a}{suffix}" for a in "xyz" if a in cols]
            raise DatasetError(
                f"{source}: point columns {have} without {missing}; expected all of "
                f"x{suffix},y{suffix},z{suffix}"
            )
        points.append((cols["x"], cols["y"], cols["z"]))
    numbered = [n for n in nums if n is not None]
    if numbered and numbered != list(range(1, len(numbered) + 1)):
        raise DatasetError(
            f"{source}: markers are numbered {numbered}; expected consecutive numbers from 1 "
            f"(x1,y1,z1, x2,y2,z2, ...)"
        )
    # orientation ----------------------------------------------------------
    quat = rpy = None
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
    if ori_keys:
        kind, num = ori_keys[0]
        cols = groups[(kind, num)]
        suffix = "" if num is None else "1"
        axes = "xyzw" if kind == "quat" else "xyz"
        prefix = "q" if kind == "quat" else "phi"
        missing = [f"{prefix}{a}{suffix}" for a in axes if a not in cols]
        if missing:
            have = [f"{prefix}{a}{suffix}" for a in axes if a in cols]
            raise DatasetError(
                f"{source}: orientation columns {have} without {missing}; expected all of "
                + ",".join(f"{prefix}{a}{suffix}" for a in axes)
            )
        if orientation != "ignore":
            if kind == "quat":
                quat = (cols["x"], cols["y"], cols["z"], cols["w"])
            else:
                rpy = (cols["x"], cols["y"], cols["z"])
    if orientation == "require" and quat is None and rpy is None:
        raise DatasetError(
            f"{source}: orientation was required but the header has no qx,qy,qz,qw or "
            "phix,phiy,phiz columns"
        )
    if not points and quat is None and rpy is None and not contacts:
        raise DatasetError(
            f"{source}: no measurement columns; expected x,y,z (or x1,y1,z1,...) and/or "
            f"qx,qy,qz,qw / phix,phiy,phiz; header is {list(header)}"
        )
    # joints ---------------------------------------------------------------
    ignored: list[str] = []
    absent: list[str] = []
    if given is not None:
        missing = [s for s in given if s not in index]
        absent = [s for s in missing if s in set(optional_joints)]
        missing = [s for s in missing if s not in absent]
        if missing:
            raise DatasetError(
                f"{source}: joint column(s) {missing} missing; the header has {list(header)}"
            )
        jnames = given
        ignored = others
    else:
        ignored = [c for c in others if c.lower() in TIME_COLUMNS]
        jnames = tuple(c for c in others if c.lower() not in TIME_COLUMNS)
        if not jnames:
            raise DatasetError(
                f"{source}: no joint columns; expected one column per joint (e.g. q1,q2,...) "
                f"besides the measurement columns; header is {list(header)}"
            )
    if orientation == "ignore":
        ignored += [header[j] for k in ori_keys for j in groups[k].values()]
    return _Layout(
        joints=tuple(index.get(s, -1) for s in jnames),
        joint_names=jnames,
        points=tuple(points),
        quat=quat,
        rpy=rpy,
        ignored=tuple(ignored),
        absent=tuple(absent),
    )

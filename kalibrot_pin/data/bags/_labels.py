"""Labels of still windows: ``--point LABEL@T0:T1`` time ranges or a ``std_msgs/String`` topic.

A labelled window is a ``point`` row of a fixed-point set (a ball seated in the socket of
that label). A window takes the label in force over its whole averaging interval; a window
across which the label changes is left out (``label_changed``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import DatasetError

FloatArray = NDArray[np.float64]

LABEL_PATTERN = re.compile(r"[A-Za-z0-9_.\-/]+")
"""The characters of a ``point`` label (letters, digits, ``_ - . /``; ``/`` after a placement)."""

_RANGE_RE = re.compile(r"^\s*(?P<label>[^@]+?)\s*@\s*(?P<t0>[^:]+?)\s*:\s*(?P<t1>.+?)\s*$")


def check_label(label: str, where: str) -> str:
    """``label`` if it is a valid ``point`` label, else a :class:`DatasetError` naming ``where``."""
    if not LABEL_PATTERN.fullmatch(label):
        raise DatasetError(
            f"{where}: {label!r} is not a point label (letters, digits and _ - . / only)"
        )
    return label


@dataclass(frozen=True)
class PointRange:
    """The still windows of a time range are the rows of one fixed point.

    Attributes:
        label: The ``point`` label (letters, digits, ``_ - . /``; ``front/hole_0`` names
            the placement ``front``).
        start: Start of the range [s since the bag's first message, on the joints' clock].
        end: End of the range [s], after ``start``.
    """

    label: str
    start: float
    end: float

    def __post_init__(self) -> None:
        check_label(self.label, "point range")
        if not (np.isfinite(self.start) and np.isfinite(self.end) and self.end > self.start):
            raise DatasetError(
                f"point range {self.label}@{self.start}:{self.end}: expected T0 < T1 [s]"
            )

    @classmethod
    def parse(cls, text: str) -> PointRange:
        """``LABEL@T0:T1`` (seconds since the bag's first message), e.g. ``hole_0@12.5:80``.

        Raises:
            DatasetError: The text is not of that form.
        """
        m = _RANGE_RE.match(text)
        times = None if m is None else _seconds(m.group("t0"), m.group("t1"))
        if m is None or times is None:
            raise DatasetError(
                f"point range {text!r}: expected LABEL@T0:T1 in seconds since the bag's "
                "first message (e.g. hole_0@12.5:80)"
            )
        return cls(m.group("label"), *times)


def _seconds(a: str, b: str) -> tuple[float, float] | None:
    """Two decimal numbers, or None."""
    try:
        return float(a), float(b)
    except ValueError:
        return None


def _check_disjoint(ranges: Sequence[PointRange]) -> list[PointRange]:
    order = sorted(ranges, key=lambda r: r.start)
    for a, b in zip(order, order[1:], strict=False):
        if b.start < a.end:
            raise DatasetError(
                f"point ranges {a.label}@{a.start:g}:{a.end:g} and {b.label}@{b.start:g}:"
                f"{b.end:g} overlap; give disjoint time ranges"
            )
    return order


def range_labels(
    ranges: Sequence[PointRange], lo: FloatArray, hi: FloatArray
) -> tuple[NDArray[np.str_], NDArray[np.bool_]]:
    """The label of each window ``[lo, hi]`` from time ranges, and where it changes.

    Args:
        ranges: Disjoint labelled time ranges.
        lo: The windows' averaging starts, shape (W,) [s].
        hi: Their ends, shape (W,) [s].

    Returns:
        ``(labels, changed)``: the label of the range holding the whole window ("" for
        none), shape (W,); and whether a range boundary falls inside the window, shape (W,).
    """
    order = _check_disjoint(ranges)
    starts = np.array([r.start for r in order])
    ends = np.array([r.end for r in order])
    names = np.array([r.label for r in order] + [""], dtype=object)

    def which(t: FloatArray) -> NDArray[np.int64]:
        k = np.searchsorted(starts, t, side="right") - 1
        inside = (k >= 0) & (t <= ends[np.maximum(k, 0)])
        return np.where(inside, k, -1)

    a, b = which(lo), which(hi)
    labels = np.where(a == b, names[a], "").astype(str)
    return labels, a != b


def topic_labels(
    t: FloatArray, texts: Sequence[str], lo: FloatArray, hi: FloatArray, topic: str
) -> tuple[NDArray[np.str_], NDArray[np.bool_]]:
    """The label of each window from a label topic (each text in force until the next one).

    Args:
        t: The label messages' times, shape (L,), sorted [s].
        texts: Their texts ("" ends a label).
        lo: The windows' averaging starts, shape (W,) [s].
        hi: Their ends, shape (W,) [s].
        topic: The topic, for messages.

    Returns:
        ``(labels, changed)`` as :func:`range_labels`.
    """
    for k, label in enumerate(texts):
        if label:
            check_label(label, f"{topic}, message {k + 1} (t = {t[k]:.3f} s)")
    text = np.array([""] + list(texts), dtype=object)
    changes = np.cumsum(np.r_[0, text[1:] != text[:-1]])
    a = np.searchsorted(t, lo, side="right")  # index into `text` (0: before every message)
    b = np.searchsorted(t, hi, side="right")
    changed = changes[b] != changes[a]
    labels = np.where(changed, "", text[a]).astype(str)
    return labels, changed

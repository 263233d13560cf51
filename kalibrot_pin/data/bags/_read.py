"""The topics of a ROS bag read with ``rosbags``: joint states, measurements, labels.

One pass over the bag's messages (ROS 1 ``.bag`` files, ROS 2 bag folders with sqlite3 or
mcap storage), each deserialised once and reduced to its numbers by a small collector per
topic; the collectors' lists become arrays at the end. Times are kept as integer
nanoseconds: a header stamp, or the time the bag recorded the message (the receive time)
when the stamp is zero or ``clock="receive"``.

``rosbags`` is imported here only, when a bag is read (``pip install -e '.[ros]'``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import DatasetError, KalibrotError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

ROSBAGS_HINT = (
    "reading ROS bags needs the rosbags package: pip install -e '.[ros]' (or pip install rosbags)"
)
"""What an import without ``rosbags`` says."""

JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
MEASURE_TYPES: tuple[str, ...] = (
    "geometry_msgs/msg/PointStamped",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/TransformStamped",
    TF_MESSAGE,
)
"""The message types a measurement topic may carry (a point, or a pose: position + orientation)."""

_NS = 1_000_000_000
_MEASURE_RE = re.compile(r"^(?P<topic>[^:\s]+)(?::(?P<frames>.*))?$")


@dataclass(frozen=True)
class MeasureTopic:
    """One measurement stream: a topic, and for transforms the frames of the one measured.

    Attributes:
        topic: The topic name (``/tracker/point``, ``/tf``).
        parent: For transforms (``/tf``, ``TransformStamped``): the parent frame (the
            sensor's), or None for any.
        child: For transforms: the child frame (the tracked marker's), or None for any.
    """

    topic: str
    parent: str | None = None
    child: str | None = None

    @classmethod
    def parse(cls, text: str) -> MeasureTopic:
        """``TOPIC`` or ``TOPIC:PARENT->CHILD`` (or ``TOPIC:CHILD``), e.g. ``/tf:tracker->tool``.

        Raises:
            DatasetError: The text is not of that form.
        """
        m = _MEASURE_RE.match(text.strip())
        frames = None if m is None else m.group("frames")
        if m is None or frames == "":
            raise DatasetError(
                f"measurement topic {text!r}: expected TOPIC or TOPIC:PARENT->CHILD "
                "(e.g. /tracker/point, /tf:tracker->tool_marker)"
            )
        if frames is None:
            return cls(m.group("topic"))
        parent, _, child = frames.rpartition("->")
        if not child.strip() or ("->" in frames and not parent.strip()):
            raise DatasetError(
                f"measurement topic {text!r}: expected TOPIC:PARENT->CHILD with both frames named"
            )
        return cls(m.group("topic"), _frame(parent) or None, _frame(child))

    def __str__(self) -> str:
        if self.child is None:
            return self.topic
        return f"{self.topic}:{self.parent + '->' if self.parent else ''}{self.child}"


def _frame(name: str) -> str:
    """A frame id as compared: without spaces or the leading '/' of ROS 1 names."""
    return name.strip().lstrip("/")


@dataclass(frozen=True)
class Stream:
    """A measurement topic's samples, time-sorted.

    Attributes:
        spec: The topic (and frames) read.
        msgtype: Its message type.
        t: Sample times, shape (S,) [ns, int64], on the stream's clock (see ``clock``).
        points: Measured positions, shape (S, 3) [m], in ``frame``.
        quats: Measured orientations (x, y, z, w), shape (S, 4), or None (points only).
        frame: The frame the samples are in (the header's ``frame_id``), "" when unnamed.
        clock: ``"header"``, ``"receive"`` or ``"mixed"`` (receive time where a stamp is 0).
    """

    spec: MeasureTopic
    msgtype: str
    t: IntArray
    points: FloatArray
    quats: FloatArray | None
    frame: str
    clock: str


@dataclass(frozen=True)
class JointStream:
    """The JointState samples that hold every joint of the robot, time-sorted.

    Attributes:
        topic: The topic read.
        t: Sample times, shape (N,) [ns, int64].
        q: Joint values in the robot's joint order, shape (N, n) [rad, or m].
        velocity: The messages' velocities in that order, shape (N, n), or None when a
            message leaves the field empty.
        messages: Messages on the topic.
        skipped: Messages without the robot's joints (another chain, a gripper alone).
        clock: ``"header"``, ``"receive"`` or ``"mixed"``.
    """

    topic: str
    t: IntArray
    q: FloatArray
    velocity: FloatArray | None
    messages: int
    skipped: int
    clock: str


@dataclass(frozen=True)
class Recording:
    """What :func:`read_bag` took from a bag.

    Attributes:
        path: The bag.
        start: The bag's first receive time [ns].
        end: The bag's last receive time [ns].
        joints: The joint stream.
        streams: One per measurement topic, in the order given.
        labels: The label topic's ``(receive times [ns], texts)``, or None.
        label_topic: The label topic, or "".
    """

    path: Path
    start: int
    end: int
    joints: JointStream
    streams: tuple[Stream, ...]
    labels: tuple[IntArray, tuple[str, ...]] | None
    label_topic: str = ""


def _stamps(recv: list[int], stamp: list[int], clock: str) -> tuple[IntArray, str]:
    """The sample times [ns] (header stamps, receive time where a stamp is 0) and the clock."""
    r = np.asarray(recv, dtype=np.int64)
    if clock == "receive":
        return r, "receive"
    s = np.asarray(stamp, dtype=np.int64)
    zero = s == 0
    if not np.any(zero):
        return s, "header"
    return np.where(zero, r, s), "receive" if np.all(zero) else "mixed"


class _Joints:
    """Collects JointState messages: times, the names key, positions and velocities."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.recv: list[int] = []
        self.stamp: list[int] = []
        self.key: list[int] = []
        self.pos: list[Any] = []
        self.vel: list[Any] = []
        self.keys: dict[tuple[str, ...], int] = {}

    def add(self, msg: Any, t: int) -> None:
        st = msg.header.stamp
        names = tuple(msg.name)
        key = self.keys.get(names)
        if key is None:
            key = self.keys[names] = len(self.keys)
        self.recv.append(t)
        self.stamp.append(st.sec * _NS + st.nanosec)
        self.key.append(key)
        self.pos.append(msg.position)
        self.vel.append(msg.velocity)

    def finish(self, joint_names: Sequence[str], clock: str) -> JointStream:
        want = list(joint_names)
        keys = np.asarray(self.key, dtype=np.int64)
        rows: list[IntArray] = []
        q_parts: list[FloatArray] = []
        v_parts: list[FloatArray | None] = []
        for names, key in self.keys.items():
            if not set(want) <= set(names):
                continue
            idx = np.flatnonzero(keys == key)
            cols = np.array([names.index(j) for j in want])
            rows.append(idx)
            q_parts.append(self._values(self.pos, idx, len(names), "position")[:, cols])
            vel = self._velocities(idx, len(names))
            v_parts.append(None if vel is None else vel[:, cols])
        if not rows:
            self._missing(want)
        order = np.concatenate(rows)
        t, clock_used = _stamps(self.recv, self.stamp, clock)
        t = t[order]
        sort = np.argsort(t, kind="stable")
        q = np.vstack(q_parts)[sort]
        vel_all = None if any(v is None for v in v_parts) else np.vstack(v_parts)[sort]  # type: ignore[arg-type]
        skipped = len(self.key) - order.size
        return JointStream(self.topic, t[sort], q, vel_all, len(self.key), skipped, clock_used)

    def _lengths(self, arrays: list[Any], idx: IntArray) -> IntArray:
        return np.fromiter((len(arrays[i]) for i in idx), dtype=np.int64, count=idx.size)

    def _values(self, arrays: list[Any], idx: IntArray, n: int, field: str) -> FloatArray:
        """The ``field`` of the messages ``idx``, shape (len(idx), n)."""
        lengths = self._lengths(arrays, idx)
        bad = np.flatnonzero(lengths != n)
        if bad.size:
            i = int(idx[bad[0]])
            raise DatasetError(
                f"JointState message {i + 1} on {self.topic} has {int(lengths[bad[0]])} "
                f"{field} value(s) for {n} joint name(s)"
            )
        return np.asarray([arrays[i] for i in idx], dtype=float).reshape(idx.size, n)

    def _velocities(self, idx: IntArray, n: int) -> FloatArray | None:
        """The velocities of the messages ``idx``, or None when one leaves them out."""
        if np.any(self._lengths(self.vel, idx) != n):
            return None
        return self._values(self.vel, idx, n, "velocity")

    def _missing(self, want: list[str]) -> None:
        if not self.keys:
            raise DatasetError(f"no JointState message on {self.topic}")
        names = max(self.keys, key=lambda k: int(np.sum(np.asarray(self.key) == self.keys[k])))
        missing = [j for j in want if j not in names]
        raise DatasetError(
            f"JointState messages on {self.topic} have no joint {missing[0]!r} of the robot "
            f"(missing: {missing}; the messages have: {list(names)})"
        )


class _Measure:
    """Collects one measurement topic's samples (a point or a pose per message)."""

    def __init__(self, spec: MeasureTopic, msgtype: str) -> None:
        self.spec = spec
        self.msgtype = msgtype
        self.recv: list[int] = []
        self.stamp: list[int] = []
        self.values: list[float] = []
        self.frames: set[str] = set()
        self.pairs: set[tuple[str, str]] = set()
        self.pose = msgtype != MEASURE_TYPES[0]
        self.add = {
            "geometry_msgs/msg/PointStamped": self._point,
            "geometry_msgs/msg/PoseStamped": self._pose,
            "geometry_msgs/msg/TransformStamped": self._transform,
            TF_MESSAGE: self._tf,
        }[msgtype]

    def _header(self, header: Any, t: int) -> None:
        st = header.stamp
        self.recv.append(t)
        self.stamp.append(st.sec * _NS + st.nanosec)
        self.frames.add(header.frame_id)

    def _point(self, msg: Any, t: int) -> None:
        self._header(msg.header, t)
        p = msg.point
        self.values += (p.x, p.y, p.z)

    def _pose(self, msg: Any, t: int) -> None:
        self._header(msg.header, t)
        p, o = msg.pose.position, msg.pose.orientation
        self.values += (p.x, p.y, p.z, o.x, o.y, o.z, o.w)

    def _transform(self, msg: Any, t: int) -> None:
        pair = (_frame(msg.header.frame_id), _frame(msg.child_frame_id))
        self.pairs.add(pair)
        if self._wanted(pair):
            self._header(msg.header, t)
            p, o = msg.transform.translation, msg.transform.rotation
            self.values += (p.x, p.y, p.z, o.x, o.y, o.z, o.w)

    def _tf(self, msg: Any, t: int) -> None:
        for tr in msg.transforms:
            self._transform(tr, t)

    def _wanted(self, pair: tuple[str, str]) -> bool:
        s = self.spec
        return (s.child is None or pair[1] == s.child) and (s.parent is None or pair[0] == s.parent)

    def finish(self, clock: str) -> Stream:
        if not self.recv:
            self._nothing()
        if len(self.frames) > 1:
            raise DatasetError(
                f"{self.spec}: the samples are in several frames {sorted(self.frames)}; "
                "measure one frame per topic (TOPIC:PARENT->CHILD for transforms)"
            )
        width = 7 if self.pose else 3
        values = np.asarray(self.values, dtype=float).reshape(-1, width)
        t, clock_used = _stamps(self.recv, self.stamp, clock)
        sort = np.argsort(t, kind="stable")
        values = values[sort]
        quats = _unit_quaternions(values[:, 3:], self.spec) if self.pose else None
        frame = next(iter(self.frames)).lstrip("/")
        return Stream(self.spec, self.msgtype, t[sort], values[:, :3], quats, frame, clock_used)

    def _nothing(self) -> None:
        if self.msgtype in (TF_MESSAGE, "geometry_msgs/msg/TransformStamped"):
            seen = ", ".join(f"{a}->{b}" for a, b in sorted(self.pairs)[:20]) or "none"
            raise DatasetError(
                f"{self.spec}: no transform {self.spec.parent or '*'}->{self.spec.child or '*'} "
                f"on {self.spec.topic} (transforms there: {seen})"
            )
        raise DatasetError(f"{self.spec}: no message on {self.spec.topic}")


def _unit_quaternions(q: FloatArray, spec: MeasureTopic) -> FloatArray:
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~(np.abs(norm - 1.0) <= 1e-3))
    if bad.size:
        raise DatasetError(
            f"{spec}: sample {int(bad[0]) + 1} has a quaternion of norm {norm[bad[0]]:.6g}; "
            "expected unit quaternions"
        )
    return q / norm[:, None]


class _Labels:
    """Collects std_msgs/String messages: receive times and texts."""

    def __init__(self) -> None:
        self.recv: list[int] = []
        self.text: list[str] = []

    def add(self, msg: Any, t: int) -> None:
        self.recv.append(t)
        self.text.append(msg.data.strip())


def _rosbags() -> Any:
    try:
        from rosbags import highlevel, typesys
    except ImportError as err:
        raise KalibrotError(ROSBAGS_HINT) from err
    return highlevel, typesys


def bag_paths(path: Path) -> list[Path]:
    """The paths ``rosbags`` opens for ``path`` (a ROS 2 folder, its files, a ROS 1 bag)."""
    if not path.exists():
        raise DatasetError(f"{path}: no such bag (a ROS 2 bag folder or a ROS 1 .bag file)")
    if path.is_file() and path.suffix != ".bag":
        if (path.parent / "metadata.yaml").is_file():
            return [path.parent]  # metadata.yaml or the .db3 / .mcap file of a ROS 2 bag
        raise DatasetError(
            f"{path}: not a ROS 1 .bag file, and no metadata.yaml beside it (a ROS 2 bag is "
            "a folder with metadata.yaml; a bare .mcap file needs its folder's metadata.yaml)"
        )
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise DatasetError(f"{path}: not a ROS 2 bag folder (no metadata.yaml in it)")
    return [path]


def bag_files(path: str | Path) -> list[Path]:
    """The bag and, for a ROS 2 bag folder, the files in it: inputs no output may replace."""
    p = Path(path)
    if p.is_file() and p.suffix != ".bag" and (p.parent / "metadata.yaml").is_file():
        p = p.parent  # a file of a ROS 2 bag folder
    files = sorted(q for q in p.iterdir() if q.is_file()) if p.is_dir() else []
    return [p, *files]


def _topic_list(topics: dict[str, Any]) -> str:
    return ", ".join(f"{name} ({info.msgtype})" for name, info in sorted(topics.items()))


def _connections(
    reader: Any, topic: str, expected: Sequence[str], what: str, path: Path
) -> tuple[list[Any], str]:
    """The connections of ``topic``, checked to carry one of the ``expected`` types."""
    topics = reader.topics
    if topic not in topics:
        raise DatasetError(
            f"{path}: no topic {topic} ({what}); the bag's topics: {_topic_list(topics)}"
        )
    info = topics[topic]
    if info.msgtype not in expected:
        raise DatasetError(
            f"{path}: {topic} carries {info.msgtype}, expected {what}: {' or '.join(expected)}"
        )
    return list(info.connections), str(info.msgtype)


def read_bag(
    path: Path,
    joints_topic: str,
    measures: Sequence[MeasureTopic],
    joint_names: Sequence[str],
    *,
    label_topic: str | None = None,
    clock: str = "header",
) -> Recording:
    """Read a bag's joint states, measurement topics and label topic, in one pass.

    Args:
        path: A ROS 2 bag folder (or its ``metadata.yaml``, ``.db3`` or ``.mcap`` file) or
            a ROS 1 ``.bag`` file.
        joints_topic: The ``sensor_msgs/JointState`` topic.
        measures: The measurement topics (:data:`MEASURE_TYPES`).
        joint_names: The robot's joints, in the order of the output's columns.
        label_topic: A ``std_msgs/String`` topic of labels, or None.
        clock: ``"header"`` (header stamps; the receive time where a stamp is zero) or
            ``"receive"`` (the time the bag recorded each message).

    Returns:
        The :class:`Recording`.

    Raises:
        KalibrotError: ``rosbags`` is not installed (the message says how to install it).
        DatasetError: A topic is missing (the message lists the bag's topics) or carries
            another type, a JointState lacks a joint of the robot (named, with the joints
            the messages have), a transform is not on the topic, a message is malformed.
    """
    highlevel, typesys = _rosbags()
    paths = bag_paths(Path(path))
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    try:
        with highlevel.AnyReader(paths, default_typestore=store) as reader:
            return _read(
                reader, Path(path), joints_topic, measures, joint_names, label_topic, clock
            )
    except highlevel.AnyReaderError as err:
        raise DatasetError(f"{path}: cannot read the bag: {err}") from err


def _read(
    reader: Any,
    path: Path,
    joints_topic: str,
    measures: Sequence[MeasureTopic],
    joint_names: Sequence[str],
    label_topic: str | None,
    clock: str,
) -> Recording:
    handlers: dict[int, Any] = {}
    conns, _ = _connections(reader, joints_topic, (JOINT_STATE,), "joint states", path)
    joints = _Joints(joints_topic)
    handlers.update({c.id: joints.add for c in conns})
    collectors = []
    for spec in measures:
        conns, msgtype = _connections(reader, spec.topic, MEASURE_TYPES, "measurements", path)
        col = _Measure(spec, msgtype)
        collectors.append(col)
        _chain(handlers, conns, col.add)
    labels = None
    if label_topic is not None:
        conns, _ = _connections(reader, label_topic, (STRING,), "labels", path)
        labels = _Labels()
        handlers.update({c.id: labels.add for c in conns})
    _decode(reader, handlers)
    return Recording(
        path=path,
        start=int(reader.start_time),
        end=int(reader.end_time),
        joints=joints.finish(joint_names, clock),
        streams=tuple(c.finish(clock) for c in collectors),
        labels=None
        if labels is None
        else (np.asarray(labels.recv, dtype=np.int64), tuple(labels.text)),
        label_topic=label_topic or "",
    )


def _chain(handlers: dict[int, Any], conns: list[Any], add: Any) -> None:
    """Register ``add`` for the connections; a topic measured twice (two --measure) gets both."""
    for c in conns:
        first = handlers.get(c.id)
        if first is None:
            handlers[c.id] = add
        else:

            def both(msg: Any, t: int, a: Any = first, b: Any = add) -> None:
                a(msg, t)
                b(msg, t)

            handlers[c.id] = both


def _decode(reader: Any, handlers: dict[int, Any]) -> None:
    """Deserialise every message of the handled connections once and hand it over."""
    by_id = {c.id: c for c in reader.connections if c.id in handlers}
    deserialize = reader.deserialize
    for conn, t, raw in reader.messages(connections=list(by_id.values())):
        handlers[conn.id](deserialize(raw, conn.msgtype), t)

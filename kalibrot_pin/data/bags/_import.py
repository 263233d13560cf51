"""``import_bag``: a ROS bag's still windows as the rows of a measurement set.

The steps, each on whole arrays: the joint speed of every JointState sample (central
differences of the positions over :data:`SPEED_SPAN`, or the messages' velocities), the
still windows (:func:`~kalibrot_pin.data.bags._windows.still_windows`), the clock offset of
each measurement topic (:func:`~kalibrot_pin.data.bags._clock.estimate_offset`, used with
``time_offset="auto"``), then the means of the joints and of every measurement over each
window's averaging interval, their spreads, the labels, and the verdict on each window.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.data.bags._clock import OffsetEstimate, estimate_offset
from kalibrot_pin.data.bags._labels import PointRange, range_labels, topic_labels
from kalibrot_pin.data.bags._read import MeasureTopic, Recording, Stream, bag_files, read_bag
from kalibrot_pin.data.bags._windows import (
    finite_difference_velocity,
    quaternion_means,
    still_windows,
    window_ids,
    window_means,
)
from kalibrot_pin.data.measurements import MeasurementSet
from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.files import OutputTransaction, joined
from kalibrot_pin.geometry import matrix_from_quat

FloatArray = NDArray[np.float64]

STILL_SPEED = 0.01
"""Default joint speed below which the robot is still [rad/s, or m/s for prismatic joints]."""
MIN_STILL = 0.5
"""Default shortest still window [s]."""
MARGIN = 0.1
"""Default margin [s] cut from both ends of a still window before averaging (settling, clocks)."""
MAX_SPREAD = 1e-3
"""Default largest spread (RMS distance from the window mean) of a measured point [m]."""
MAX_ANGLE_SPREAD = 0.01
"""Default largest spread (RMS angle from the window mean) of a measured orientation [rad]."""
MIN_WINDOW_SAMPLES = 5
"""Default fewest measurement samples in a window (fewer: the window has no measurement)."""
MAX_OFFSET = 1.0
"""Default largest clock offset searched by the estimate, either sign [s]."""
SPEED_SPAN = 0.1
"""Time span of the central differences giving the joint speed [s]."""
SPEED_SOURCES = ("positions", "velocity")
CLOCKS = ("header", "receive")
WINDOW_STATUSES = (
    "kept",
    "no_measurement",
    "spread",
    "angle_spread",
    "label_changed",
    "unlabelled",
)
"""The verdicts on a still window: kept, or the reason it was left out."""

_NS = 1e9
_CLOCK_SLACK = 60.0  # [s]: stamps further than this outside the recording are another clock
_REASONS = {
    "no_measurement": "without a measurement on {topic} (occluded?)",
    "spread": "with a point spread beyond {max_spread_mm:g} mm on {topic} (still moving?)",
    "angle_spread": "with an orientation spread beyond {max_angle_deg:.3g} deg on {topic}",
    "label_changed": "across which the label changes",
    "unlabelled": "outside every labelled range (nothing measured there)",
}


@dataclass(frozen=True)
class StillOptions:
    """What a still window is and when it is kept (the thresholds of :func:`import_bag`).

    Attributes:
        speed: Joint speed below which the robot is still [rad/s, or m/s for prismatic
            joints], every joint at once.
        min_duration: Shortest still window [s].
        margin: Cut from both ends of a window before averaging [s] (the arm settling, a
            residual clock offset); ``min_duration`` must exceed twice the margin.
        max_spread: Largest RMS distance of a window's measured points from their mean [m].
        max_angle_spread: Largest RMS angle of its orientations from their mean [rad].
        min_samples: Fewest measurement samples making a window measured.
        speed_from: ``"positions"`` (central differences over :data:`SPEED_SPAN`) or
            ``"velocity"`` (the JointState velocities, which must be filled).
    """

    speed: float = STILL_SPEED
    min_duration: float = MIN_STILL
    margin: float = MARGIN
    max_spread: float = MAX_SPREAD
    max_angle_spread: float = MAX_ANGLE_SPREAD
    min_samples: int = MIN_WINDOW_SAMPLES
    speed_from: str = "positions"

    def __post_init__(self) -> None:
        for name in ("speed", "min_duration", "max_spread", "max_angle_spread"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise DatasetError(f"`{name}` must be a positive number, got {value!r}")
        if not (isinstance(self.margin, (int, float)) and 0 <= 2 * self.margin < self.min_duration):
            raise DatasetError(
                f"`margin` (--margin) must be >= 0 and below half the shortest still window "
                f"(`min_duration`, --min-still: {self.min_duration:g} s), got {self.margin!r}"
            )
        if not (isinstance(self.min_samples, int) and self.min_samples >= 1):
            raise DatasetError(f"`min_samples` must be an integer >= 1, got {self.min_samples!r}")
        if self.speed_from not in SPEED_SOURCES:
            raise DatasetError(
                f"`speed_from` must be one of {SPEED_SOURCES}, got {self.speed_from!r}"
            )


@dataclass(frozen=True, eq=False)
class BagWindows:
    """Every still window found, kept or left out, with its quality figures (W windows).

    Times are seconds since the bag's first message, on the joints' clock. The figures
    per measurement topic have one column per topic (K, the order of the ``--measure``).

    Attributes:
        start: First joint sample of each still window, shape (W,) [s].
        end: Last joint sample, shape (W,) [s].
        joint_samples: Joint samples averaged (inside the margins), shape (W,).
        joint_spread: RMS deviation of the joint values from their mean, shape (W,) [rad].
        samples: Measurement samples averaged per topic, shape (W, K).
        spread: RMS distance of the measured points from their mean, shape (W, K) [m]
            (NaN without samples).
        angle_spread: RMS angle of the measured orientations from their mean, shape (W,)
            [rad] (NaN without an orientation).
        label: The ``point`` label of each window ("" for none), shape (W,).
        status: The verdict (:data:`WINDOW_STATUSES`), shape (W,).
        topic: The measurement topic the verdict is about ("" for none), shape (W,).
        row: The window's line in the written CSV (header = line 1), 0 when left out,
            shape (W,).
    """

    start: FloatArray
    end: FloatArray
    joint_samples: NDArray[np.int64]
    joint_spread: FloatArray
    samples: NDArray[np.int64]
    spread: FloatArray
    angle_spread: FloatArray
    label: NDArray[np.str_]
    status: NDArray[np.str_]
    topic: NDArray[np.str_]
    row: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.start.size)

    @property
    def kept(self) -> NDArray[np.bool_]:
        """Mask (W,) of the windows kept as rows."""
        return np.asarray(self.status == "kept")

    def left_out(self) -> dict[tuple[str, str], int]:
        """The windows left out, counted by (status, topic)."""
        pairs = zip(self.status[~self.kept].tolist(), self.topic[~self.kept].tolist(), strict=True)
        return dict(Counter(pairs))

    def csv_text(self, topics: Sequence[str]) -> str:
        """The windows as CSV text: one line per window, spreads in metres and radians.

        Columns: ``window, start, end, duration, joint_samples, joint_spread``, then per
        measurement topic ``k`` (1-based) ``samples<k>, spread<k>``, then ``angle_spread,
        label, status, topic, row``; ``topics`` (K names) are written in a first comment line.
        """
        K = self.samples.shape[1]
        head = ["window", "start", "end", "duration", "joint_samples", "joint_spread"]
        head += [f"{c}{k + 1}" for k in range(K) for c in ("samples", "spread")]
        head += ["angle_spread", "label", "status", "topic", "row"]
        lines = [
            "# measurement topics: " + ", ".join(f"{k + 1} = {t}" for k, t in enumerate(topics))
        ]
        lines.append(",".join(head))
        for w in range(len(self)):
            cells = [str(w + 1), _num(self.start[w]), _num(self.end[w])]
            cells += [_num(self.end[w] - self.start[w]), str(self.joint_samples[w])]
            cells.append(_num(self.joint_spread[w]))
            for k in range(K):
                cells += [str(self.samples[w, k]), _num(self.spread[w, k])]
            cells += [_num(self.angle_spread[w]), str(self.label[w]), str(self.status[w])]
            cells += [str(self.topic[w]), str(self.row[w]) if self.row[w] else ""]
            lines.append(",".join(cells))
        return "\n".join(lines) + "\n"


def _num(x: float) -> str:
    return "" if not math.isfinite(x) else f"{x:.9g}"


@dataclass(frozen=True, eq=False)
class BagImport:
    """What :func:`import_bag` made of a bag: the rows, every window, the clocks.

    Attributes:
        data: The kept windows as a :class:`MeasurementSet` (joint values in the robot's
            order [rad or m], the measured points [m] of each topic as markers 1..K, the
            orientation of the first topic when it carries one, ``point`` labels), ready
            for :func:`~kalibrot_pin.data.csv.write_measurements` or a calibration.
        windows: Every still window found (:class:`BagWindows`).
        source: The bag.
        joints_topic: The JointState topic.
        measure_topics: The measurement topics as given (``/tf:tracker->tool``), K of them.
        labels_from: ``"ranges"`` (``point_ranges``), the label topic, or "" (no labels).
        options: The thresholds used.
        clocks: Per topic (the joints', then each measurement's): ``"header"``,
            ``"receive"`` (no stamps, or ``clock="receive"``) or ``"mixed"``.
        time_offsets: The clock offset used per measurement topic [s] (a sample stamped
            ``t`` is taken at ``t - offset`` on the joints' clock).
        offset_estimates: The offset estimated from the data per measurement topic.
        frame: The measurement frame (the topics' ``frame_id``), "" when unnamed.
        orientation_topic: The topic the orientations come from, or "".
        joint_messages: JointState messages on the joint topic.
        skipped_joint_messages: Of them, those without the robot's joints (left aside).
        measure_messages: Samples per measurement topic (K,).
        duration: The recording's length [s].
        notes: Remarks on the import (an orientation not used, stamps missing).
    """

    data: MeasurementSet
    windows: BagWindows
    source: str
    joints_topic: str
    measure_topics: tuple[str, ...]
    labels_from: str
    options: StillOptions
    clocks: dict[str, str]
    time_offsets: tuple[float, ...]
    offset_estimates: tuple[OffsetEstimate, ...]
    frame: str
    orientation_topic: str
    joint_messages: int
    skipped_joint_messages: int
    measure_messages: tuple[int, ...]
    duration: float
    notes: tuple[str, ...] = ()

    def __repr__(self) -> str:
        return (
            f"BagImport({self.data.n_samples} rows of {len(self.windows)} still windows, "
            f"from {self.source!r})"
        )

    def reasons(self) -> list[tuple[str, int]]:
        """The windows left out as ``(reason in words, count)``, most frequent first."""
        o = self.options
        fill = {
            "max_spread_mm": o.max_spread * 1e3,
            "max_angle_deg": math.degrees(o.max_angle_spread),
        }
        out = [
            (_REASONS[status].format(topic=topic, **fill), n)
            for (status, topic), n in self.windows.left_out().items()
        ]
        return sorted(out, key=lambda x: -x[1])

    def spread_figures(self) -> list[dict[str, Any]]:
        """Per measurement topic: the mean and largest spread of the kept windows [m]."""
        kept = self.windows.kept
        out = []
        for k, topic in enumerate(self.measure_topics):
            s = self.windows.spread[kept, k]
            s = s[np.isfinite(s)]
            out.append(
                {
                    "topic": topic,
                    "mean": float(s.mean()) if s.size else None,
                    "max": float(s.max()) if s.size else None,
                    "all_windows_max": _nanmax(self.windows.spread[:, k]),
                }
            )
        return out

    def summary(self) -> str:
        """A few lines for people: streams, windows found, kept, left out and why, spreads, clocks."""
        o, w = self.options, self.windows
        lines = [
            f"{self.joints_topic}: {self.joint_messages} JointState messages over "
            f"{self.duration:.1f} s ({self.clocks[self.joints_topic]} stamps)"
            + (
                f", {self.skipped_joint_messages} without the robot's joints left aside"
                if self.skipped_joint_messages
                else ""
            ),
            f"still windows (every joint below {o.speed:g} rad/s for at least {o.min_duration:g} s,"
            f" averaged {o.margin:g} s inside each end): {len(w)} found, {int(w.kept.sum())} kept",
        ]
        lines += [f"  left out: {n} {why}" for why, n in self.reasons()]
        lab = self.data.label("point")
        if self.labels_from and lab is not None:
            n_lab = int(np.sum(lab != ""))
            groups = len(set(lab.tolist()) - {""})
            where = "time ranges" if self.labels_from == "ranges" else self.labels_from
            lines.append(f"  {n_lab} rows labelled as {groups} fixed point(s) (from {where})")
        for fig, est, used, n in zip(
            self.spread_figures(), self.offset_estimates, self.time_offsets, self.measure_messages,
            strict=True,
        ):  # fmt: skip
            lines.append(_stream_line(fig, n, self.clocks[fig["topic"]], o))
            lines.append(_offset_line(fig["topic"], est, used))
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """The import's figures as JSON values (the windows counted, not listed)."""
        return {
            "source": self.source,
            "joints_topic": self.joints_topic,
            "measure_topics": list(self.measure_topics),
            "labels_from": self.labels_from,
            "options": {
                k: (v if not isinstance(v, float) or math.isfinite(v) else None)
                for k, v in dataclasses.asdict(self.options).items()
            },
            "clocks": dict(self.clocks),
            "time_offsets": dict(zip(self.measure_topics, self.time_offsets, strict=True)),
            "offset_estimates": {
                t: e.to_dict()
                for t, e in zip(self.measure_topics, self.offset_estimates, strict=True)
            },
            "frame": self.frame,
            "orientation_topic": self.orientation_topic,
            "joint_messages": self.joint_messages,
            "skipped_joint_messages": self.skipped_joint_messages,
            "measure_messages": dict(zip(self.measure_topics, self.measure_messages, strict=True)),
            "duration": self.duration,
            "windows": {
                "found": len(self.windows),
                "kept": int(self.windows.kept.sum()),
                "left_out": [
                    {"status": s, "topic": t, "count": n}
                    for (s, t), n in sorted(self.windows.left_out().items())
                ],
            },
            "rows": self.data.n_samples,
            "spread": self.spread_figures(),
            "angle_spread_max": _nanmax(self.windows.angle_spread[self.windows.kept]),
            "notes": list(self.notes),
        }

    def write(
        self,
        path: str | Path,
        windows: str | Path | None = None,
        *,
        force: bool = False,
        transaction: OutputTransaction | None = None,
    ) -> tuple[Path, Path]:
        """Write the rows (the measurement CSV) and the windows (a side CSV), all or none.

        Args:
            path: The measurement CSV (read by ``kalibrot-pin calibrate --data``).
            windows: The windows' CSV (:meth:`BagWindows.csv_text`); default
                :func:`windows_path` of ``path``.
            force: Replace existing files (never the bag).
            transaction: Join this :class:`~kalibrot_pin.files.OutputTransaction` (its owner
                commits) instead of writing on its own.

        Returns:
            The two paths written.
        """
        from kalibrot_pin.data.csv import write_measurements

        out = Path(path)
        side = windows_path(out) if windows is None else Path(windows)
        with joined(transaction) as tx:
            tx.add_inputs(bag_files(self.source))
            tx.ensure_file(out, label="measurement CSV", force=force)
            tx.ensure_file(side, label="windows CSV", force=force)
            tx.reserve()
            write_measurements(out, self.data, transaction=tx)
            tx.write_text(side, self.windows.csv_text(self.measure_topics))
        return out, side


def _nanmax(values: FloatArray) -> float | None:
    v = values[np.isfinite(values)]
    return float(v.max()) if v.size else None


def _stream_line(fig: dict[str, Any], n: int, clock: str, o: StillOptions) -> str:
    if fig["mean"] is None:
        return f"{fig['topic']}: {n} samples ({clock} stamps), no window kept"
    return (
        f"{fig['topic']}: {n} samples ({clock} stamps); spread of the kept windows: mean "
        f"{fig['mean'] * 1e3:.4f} mm, max {fig['max'] * 1e3:.4f} mm (limit {o.max_spread * 1e3:g} mm)"
    )


def _offset_line(topic: str, est: OffsetEstimate, used: float) -> str:
    if not np.isfinite(est.offset):
        return f"{topic}: clock offset not estimated (no motion seen by both streams); used {used:+.4f} s"
    trust = "" if est.reliable else ", not reliable"
    return (
        f"{topic}: clock offset estimated {est.offset:+.4f} s (correlation {est.correlation:.2f}"
        f"{trust}); used {used:+.4f} s"
    )


def windows_path(path: str | Path) -> Path:
    """The default windows file beside a measurement CSV: ``data.csv`` -> ``data.windows.csv``."""
    p = Path(path)
    stem = p.name[:-4] if p.name.lower().endswith(".csv") else p.name
    return p.with_name(f"{stem}.windows.csv")


# --------------------------------------------------------------------------- the import
@dataclass(frozen=True)
class _Streams:
    """The recording's times in seconds since the bag's start, with the joint speeds."""

    t_joints: FloatArray
    q: FloatArray
    speed: FloatArray  # every joint: max |v| (NaN: unknown, counts as moving)
    speed_time: FloatArray  # the time each velocity is at (differences: their midpoint)
    speed_norm: FloatArray  # |v|, for the clock estimate
    t_measure: tuple[FloatArray, ...]  # on each stream's own clock


def import_bag(
    path: str | Path,
    joints_topic: str,
    measure_topics: Sequence[str | MeasureTopic] = (),
    *,
    robot_joint_names: Sequence[str],
    point_ranges: Sequence[str | PointRange] = (),
    point_topic: str | None = None,
    options: StillOptions | None = None,
    time_offset: float | str = 0.0,
    max_offset: float = MAX_OFFSET,
    clock: str = "header",
    positions_only: bool = False,
) -> BagImport:
    """Import a calibration campaign recorded as a ROS bag: one row per still window.

    A row is a window where every joint of the robot is still (``options.speed`` for at
    least ``options.min_duration``): the joint values and each measurement averaged over
    the window without its ``options.margin`` at both ends (points: the mean;
    orientations: the quaternion average, the eigenvector method), their spread kept in
    :attr:`BagImport.windows`. A window whose measurement is missing (occlusion) or spread
    beyond the limits is left out and counted. With ``point_ranges`` or ``point_topic``
    the windows of a label are the ``point`` rows of a fixed point (a ball in a socket),
    which need no measurement.

    Args:
        path: A ROS 2 bag folder (sqlite3 or mcap; or a file in it) or a ROS 1 ``.bag``.
        joints_topic: The ``sensor_msgs/JointState`` topic; its names may come in any
            order and include other joints (a gripper), mapped to ``robot_joint_names``.
        measure_topics: The measurement topics, markers 1..K in that order:
            ``geometry_msgs`` ``PointStamped``, ``PoseStamped``, ``TransformStamped``, or a
            ``tf2_msgs/TFMessage`` topic with the transform's frames, ``/tf:PARENT->CHILD``
            (:class:`MeasureTopic`). All in one frame, the measurement frame.
        robot_joint_names: The robot's joints (the CSV's joint columns), in order.
        point_ranges: ``LABEL@T0:T1`` time ranges [s since the bag's first message]
            (:class:`PointRange`).
        point_topic: A ``std_msgs/String`` topic of labels, each in force until the next
            (an empty text ends it).
        options: The still-window thresholds (:class:`StillOptions`; default: the
            module's defaults).
        time_offset: The measurements' clock offset [s] (a sample stamped ``t`` is taken at
            ``t - time_offset`` on the joints' clock), or ``"auto"``: each topic's estimate
            (:attr:`BagImport.offset_estimates`), which must be reliable.
        max_offset: Largest offset searched by the estimate, either sign [s].
        clock: ``"header"`` (header stamps, the receive time where a stamp is zero) or
            ``"receive"`` (the time the bag recorded each message, for every topic).
        positions_only: Leave the orientations of pose topics out.

    Returns:
        The :class:`BagImport`.

    Raises:
        KalibrotError: ``rosbags`` is not installed (``pip install -e '.[ros]'``).
        DatasetError: A topic is missing (the bag's topics are listed) or of another
            type, a JointState lacks a joint of the robot (named, with the joints it has),
            the streams' clocks do not overlap, invalid options, or no window is kept (the
            reasons counted).
    """
    opts = options if options is not None else StillOptions()
    specs = [s if isinstance(s, MeasureTopic) else MeasureTopic.parse(s) for s in measure_topics]
    ranges = [r if isinstance(r, PointRange) else PointRange.parse(r) for r in point_ranges]
    _check_arguments(specs, ranges, point_topic, time_offset, max_offset, clock)
    rec = read_bag(
        Path(path), joints_topic, specs, robot_joint_names, label_topic=point_topic, clock=clock
    )
    streams = _times(rec, opts)
    start, end = still_windows(
        streams.t_joints, streams.speed, opts.speed, opts.min_duration, _max_gap(streams.t_joints)
    )
    edges = np.r_[start, end]
    estimates = tuple(
        _estimate(streams, s, t, max_offset, edges, opts.speed)
        for s, t in zip(rec.streams, streams.t_measure, strict=True)
    )
    offsets = _offsets(time_offset, estimates, specs)
    return _assemble(
        rec,
        streams,
        (start, end),
        opts,
        ranges,
        estimates,
        offsets,
        positions_only,
        robot_joint_names,
    )


def _check_arguments(
    specs: Sequence[MeasureTopic],
    ranges: Sequence[PointRange],
    point_topic: str | None,
    time_offset: float | str,
    max_offset: float,
    clock: str,
) -> None:
    if not specs and not ranges and point_topic is None:
        raise DatasetError(
            "nothing to import: give a measurement topic, or labels (point ranges or a label "
            "topic) for ball-in-socket rows"
        )
    if ranges and point_topic is not None:
        raise DatasetError("give point ranges or a label topic, not both")
    if clock not in CLOCKS:
        raise DatasetError(f"`clock` must be one of {CLOCKS}, got {clock!r}")
    _check_offsets(time_offset, max_offset)
    topics = [str(s) for s in specs]
    if len(set(topics)) != len(topics):
        raise DatasetError(f"a measurement topic is given twice: {topics}")


def _seconds(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_offsets(time_offset: float | str, max_offset: float) -> None:
    if not (time_offset == "auto" or _seconds(time_offset)):
        raise DatasetError(
            f"`time_offset` must be a number of seconds or 'auto', got {time_offset!r}"
        )
    if not (_seconds(max_offset) and max_offset > 0):
        raise DatasetError(f"`max_offset` must be a positive number of seconds, got {max_offset!r}")


def _times(rec: Recording, opts: StillOptions) -> _Streams:
    """Seconds since the bag's start, the joint speeds, and the clocks checked."""
    duration = (rec.end - rec.start) / _NS
    tj = (rec.joints.t - rec.start) / _NS
    _check_clock(tj, duration, rec.joints.topic)
    if opts.speed_from == "velocity":
        if rec.joints.velocity is None:
            raise DatasetError(
                f"{rec.joints.topic}: the JointState messages leave `velocity` empty; "
                "take the speed from the positions"
            )
        vel = rec.joints.velocity
        centre = tj
    else:
        centre, vel = finite_difference_velocity(tj, rec.joints.q, SPEED_SPAN)
    with np.errstate(invalid="ignore"):
        speed = np.max(np.abs(vel), axis=1)
    tm = tuple((s.t - rec.start) / _NS for s in rec.streams)
    for s, t in zip(rec.streams, tm, strict=True):
        _check_clock(t, duration, str(s.spec))
    return _Streams(tj, rec.joints.q, speed, centre, np.linalg.norm(vel, axis=1), tm)


def _check_clock(t: FloatArray, duration: float, topic: str) -> None:
    if t[0] < -_CLOCK_SLACK or t[-1] > duration + _CLOCK_SLACK:
        raise DatasetError(
            f"{topic}: the header stamps run from {t[0]:+.6g} s to {t[-1]:+.6g} s of a "
            f"{duration:.1f} s recording: another clock (simulated time, a device's own "
            "clock)? Use the receive times (clock='receive', --clock receive)"
        )


def _estimate(
    streams: _Streams,
    s: Stream,
    t: FloatArray,
    max_offset: float,
    edges: FloatArray,
    moving: float,
) -> OffsetEstimate:
    centre, vel = finite_difference_velocity(t, s.points, SPEED_SPAN)
    return estimate_offset(
        streams.speed_time, streams.speed_norm, centre, np.linalg.norm(vel, axis=1),
        max_offset=max_offset, edges=edges, moving=moving,
    )  # fmt: skip


def _offsets(
    time_offset: float | str, estimates: Sequence[OffsetEstimate], specs: Sequence[MeasureTopic]
) -> tuple[float, ...]:
    if time_offset != "auto":
        return tuple(float(time_offset) for _ in specs)
    for spec, est in zip(specs, estimates, strict=True):
        if not est.reliable:
            raise DatasetError(
                f"{spec}: the clock offset cannot be estimated (correlation "
                f"{est.correlation:.2f} of the joint and measurement speeds; the robot must "
                "move while measured); give the offset in seconds"
            )
    return tuple(e.offset for e in estimates)


@dataclass
class _Window:
    """The figures of every window being assembled (W rows each)."""

    lo: FloatArray
    hi: FloatArray
    q: FloatArray
    joint_samples: NDArray[np.int64]
    joint_spread: FloatArray
    points: FloatArray  # (W, K, 3)
    samples: NDArray[np.int64]  # (W, K)
    spread: FloatArray  # (W, K)
    quats: FloatArray | None = None  # (W, 4)
    angle_spread: FloatArray | None = None


def _averages(
    rec: Recording,
    streams: _Streams,
    still: tuple[FloatArray, FloatArray],
    opts: StillOptions,
    offsets: Sequence[float],
    orient: int,
) -> _Window:
    start, end = still
    lo, hi = start + opts.margin, end - opts.margin
    W, K = start.size, len(rec.streams)
    ids = window_ids(streams.t_joints, lo, hi)
    q, n_joint, joint_spread = window_means(ids, streams.q, W)
    win = _Window(lo, hi, q, n_joint, joint_spread, np.full((W, K, 3), np.nan),
                  np.zeros((W, K), dtype=np.int64), np.full((W, K), np.nan))  # fmt: skip
    for k, (s, t) in enumerate(zip(rec.streams, streams.t_measure, strict=True)):
        ids = window_ids(t - offsets[k], lo, hi)
        win.points[:, k], win.samples[:, k], win.spread[:, k] = window_means(ids, s.points, W)
        if k == orient and s.quats is not None:
            win.quats, win.angle_spread = quaternion_means(ids, s.quats, W)
    return win


def _max_gap(t: FloatArray) -> float:
    """Largest time between two joint samples of one window [s]: 5 sampling periods."""
    return 5.0 * float(np.median(np.diff(t))) if t.size > 1 else np.inf


def _labels(
    rec: Recording, ranges: Sequence[PointRange], win: _Window
) -> tuple[NDArray[np.str_], NDArray[np.bool_], str]:
    W = win.lo.size
    if ranges:
        labels, changed = range_labels(ranges, win.lo, win.hi)
        return labels, changed, "ranges"
    if rec.labels is not None:
        t = (rec.labels[0] - rec.start) / _NS
        labels, changed = topic_labels(t, rec.labels[1], win.lo, win.hi, rec.label_topic)
        return labels, changed, rec.label_topic
    return np.full(W, "", dtype=str), np.zeros(W, dtype=bool), ""


def _verdicts(
    win: _Window,
    labels: NDArray[np.str_],
    changed: NDArray[np.bool_],
    opts: StillOptions,
    topics: Sequence[str],
) -> tuple[NDArray[np.str_], NDArray[np.str_]]:
    """Each window's status and the topic it is about (the first check failing wins)."""
    W, K = win.samples.shape
    labelled = labels != ""
    measured = win.samples >= opts.min_samples  # (W, K)
    status = np.where(changed, "label_changed", "kept").astype(object)
    topic = np.full(W, "", dtype=object)
    names = np.asarray(topics, dtype=object)

    def mark(mask: NDArray[np.bool_], name: str) -> None:
        hit = np.any(mask, axis=1) & (status == "kept")
        status[hit] = name
        topic[hit] = names[np.argmax(mask[hit], axis=1)]

    if K == 0:
        status[(status == "kept") & ~labelled] = "unlabelled"
        return status.astype(str), topic.astype(str)
    mark(~measured & ~labelled[:, None], "no_measurement")
    mark(measured & (win.spread > opts.max_spread), "spread")
    if win.angle_spread is not None:
        bad = np.zeros((W, K), dtype=bool)
        bad[:, 0] = measured[:, 0] & (win.angle_spread > opts.max_angle_spread)
        mark(bad, "angle_spread")
    return status.astype(str), topic.astype(str)


def _assemble(
    rec: Recording,
    streams: _Streams,
    still: tuple[FloatArray, FloatArray],
    opts: StillOptions,
    ranges: Sequence[PointRange],
    estimates: tuple[OffsetEstimate, ...],
    offsets: tuple[float, ...],
    positions_only: bool,
    joint_names: Sequence[str],
) -> BagImport:
    topics = [str(s.spec) for s in rec.streams]
    orient, notes = _orientation(rec.streams, positions_only)
    start, end = still
    win = _averages(rec, streams, still, opts, offsets, orient)
    labels, changed, labels_from = _labels(rec, ranges, win)
    status, topic = _verdicts(win, labels, changed, opts, topics)
    kept = status == "kept"
    row = np.zeros(start.size, dtype=np.int64)
    row[kept] = np.arange(2, 2 + int(kept.sum()))
    windows = BagWindows(
        start, end, win.joint_samples, win.joint_spread, win.samples, win.spread,
        np.full(start.size, np.nan) if win.angle_spread is None else win.angle_spread,
        labels, status, topic, row,
    )  # fmt: skip
    data = _rows(rec, win, kept, labels, opts, joint_names, windows)
    notes += _clock_notes(rec)
    return BagImport(
        data=data,
        windows=windows,
        source=str(rec.path),
        joints_topic=rec.joints.topic,
        measure_topics=tuple(topics),
        labels_from=labels_from,
        options=opts,
        clocks={
            rec.joints.topic: rec.joints.clock,
            **{t: s.clock for t, s in zip(topics, rec.streams, strict=True)},
        },
        time_offsets=offsets,
        offset_estimates=estimates,
        frame=_frame_of(rec.streams),
        orientation_topic=topics[orient] if win.quats is not None else "",
        joint_messages=rec.joints.messages,
        skipped_joint_messages=rec.joints.skipped,
        measure_messages=tuple(int(s.t.size) for s in rec.streams),
        duration=(rec.end - rec.start) / _NS,
        notes=tuple(notes),
    )


def _orientation(streams: Sequence[Stream], positions_only: bool) -> tuple[int, list[str]]:
    """The stream whose orientation the rows keep (the first, if it has one), and notes."""
    notes = []
    has = [s.quats is not None for s in streams]
    for k, s in enumerate(streams):
        if has[k] and (k > 0 or positions_only):
            why = "positions only" if positions_only else "one orientation per row: marker 1's"
            notes.append(f"{s.spec}: orientations not used ({why})")
    return (0 if has and has[0] and not positions_only else -1), notes


def _clock_notes(rec: Recording) -> list[str]:
    out = []
    for name, clock in [(rec.joints.topic, rec.joints.clock)] + [
        (str(s.spec), s.clock) for s in rec.streams
    ]:
        if clock == "mixed":
            out.append(f"{name}: some messages have no header stamp; their receive time is used")
    return out


def _frame_of(streams: Sequence[Stream]) -> str:
    frames = {s.frame for s in streams if s.frame}
    if len(frames) > 1:
        named = ", ".join(f"{s.spec} in {s.frame!r}" for s in streams if s.frame)
        raise DatasetError(
            f"the measurement topics are in different frames ({named}); the rows' points "
            "must share one measurement frame"
        )
    return next(iter(frames), "")


def _rows(
    rec: Recording,
    win: _Window,
    kept: NDArray[np.bool_],
    labels: NDArray[np.str_],
    opts: StillOptions,
    joint_names: Sequence[str],
    windows: BagWindows,
) -> MeasurementSet:
    if not np.any(kept):
        raise DatasetError(_nothing_kept(rec, windows))
    pts = win.points[kept]
    lab = labels[kept]
    measured = win.samples[kept] >= opts.min_samples  # a labelled row may lack it: NaN
    pts[~np.all(measured, axis=1)] = np.nan
    rot = None
    if win.quats is not None:
        q = win.quats[kept]
        rot = matrix_from_quat(np.where(np.isfinite(q), q, [0.0, 0.0, 0.0, 1.0]))
        rot[~measured[:, 0]] = np.nan
    return MeasurementSet(
        q=win.q[kept],
        joint_names=tuple(joint_names),
        points=pts,
        rotations=rot,
        source=str(rec.path),
        labels={"point": tuple(lab.tolist())} if np.any(lab != "") else None,
    )


def _nothing_kept(rec: Recording, windows: BagWindows) -> str:
    if len(windows) == 0:
        return (
            f"{rec.path}: no still window on {rec.joints.topic} (every joint below the speed "
            "threshold for the minimum time); the thresholds (speed, minimum duration) may be "
            "too strict for this robot's noise"
        )
    counts = ", ".join(
        f"{n} {s}{' on ' + t if t else ''}" for (s, t), n in windows.left_out().items()
    )
    return f"{rec.path}: no still window kept: {len(windows)} found, left out: {counts}"

"""A simulated calibration campaign recorded as a ROS 2 bag (and the bundled example bag).

The robot moves between configurations (minimum-jerk moves) and rests ``still`` seconds at
each; ``sensor_msgs/JointState`` is published at ``rate`` Hz (the joints in another order,
plus a gripper joint), a tracker at ``tracker_rate`` Hz whose stamps are late by ``lag``
seconds, silent (occluded) around the poses listed in ``occluded``. The tracker publishes a
``PointStamped``, a ``PoseStamped`` or a ``tf2_msgs/TFMessage`` on ``/tf`` (the transform
``tracker -> tool_marker`` among others); a ``std_msgs/String`` topic can carry labels.

Used by ``tests/test_bags.py`` and ``benchmarks/bench_bags.py`` (loaded with importlib), and
run as a script it writes the bundled example, ``examples/data/ur5_campaign`` (a perturbed
UR5, 24 poses, two occluded, 30 Hz, exact joint values, mcap with zstd chunks)::

    python docs/scripts/bag_campaign.py [--out examples/data/ur5_campaign] [--force]

Needs ``rosbags`` (``pip install -e '.[ros]'``).
"""

from __future__ import annotations

import argparse
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
from kalibrot_pin.geometry import matrix_from_rpy, quat_from_matrix, transform

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "data" / "ur5_campaign"
FRAME = transform(matrix_from_rpy(np.array([0.05, -0.04, 1.9])), np.array([1.8, -0.4, 0.3]))
"""The tracker's pose of the robot's base (T_sensor_world) [m, rad]."""
MARKER = np.array([0.012, -0.018, 0.1])
"""The marker in the tool frame [m]."""
EPOCH = 1_760_000_000.0
"""The campaign's first instant [s, Unix time]."""


@dataclass
class Campaign:
    """A simulated recording: joint samples, tracker samples, the still poses' times.

    Times are seconds (Unix time); ``still`` holds each pose's still interval (first and
    last instant the robot rests there), on the true clock.
    """

    joint_names: tuple[str, ...]
    configurations: np.ndarray  # (P, n) the poses
    still: np.ndarray  # (P, 2) [s]
    t_joints: np.ndarray  # (N,) true = stamp
    q: np.ndarray  # (N, n) recorded joint values (with encoder noise)
    t_tracker: np.ndarray  # (S,) true times of the visible tracker samples
    stamps: np.ndarray  # (S,) their stamps (t_tracker + lag)
    points: np.ndarray  # (S, 3) measured marker position in the tracker frame [m]
    quats: np.ndarray  # (S, 4) measured marker orientation (x, y, z, w)
    labels: list[tuple[float, str]] = field(default_factory=list)  # (time, text) messages


def _timeline(
    q: np.ndarray, still: float, speed: float, t0: float
) -> tuple[np.ndarray, np.ndarray]:
    """Segment boundaries: still, move, still, ... and each move's duration."""
    dq = np.abs(np.diff(q, axis=0)).max(axis=1)
    moves = np.maximum(1.0, 1.875 * dq / speed)  # minimum jerk: peak speed 1.875 dq / T
    lengths = np.empty(2 * q.shape[0] - 1)
    lengths[0::2] = still
    lengths[1::2] = moves
    return t0 + np.r_[0.0, np.cumsum(lengths)], moves


def trajectory(q: np.ndarray, bounds: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Joint values (len(t), n) at times ``t``: still at pose i, minimum-jerk moves between."""
    seg = np.clip(np.searchsorted(bounds, t, side="right") - 1, 0, bounds.size - 2)
    pose = seg // 2
    moving = seg % 2 == 1
    tau = np.clip((t - bounds[seg]) / (bounds[seg + 1] - bounds[seg]), 0.0, 1.0)
    s = np.where(moving, tau**3 * (10 - 15 * tau + 6 * tau**2), 0.0)
    nxt = np.minimum(pose + 1, q.shape[0] - 1)
    return q[pose] + s[:, None] * (q[nxt] - q[pose])


def simulate_campaign(
    true,
    configurations: np.ndarray,
    *,
    still: float = 1.5,
    speed: float = 1.5,
    rate: float = 100.0,
    tracker_rate: float = 100.0,
    lag: float = 0.05,
    noise: float = 5e-5,
    angle_noise: float = 2e-4,
    joint_noise: float = 2e-6,
    occluded: Sequence[int] = (),
    rng: np.random.Generator | int | None = 0,
) -> Campaign:
    """The recording of a campaign on the ``true`` robot (a DHModel) through its poses."""
    gen = np.random.default_rng(rng)
    q = np.asarray(configurations, dtype=float)
    bounds, _ = _timeline(q, still, speed, EPOCH)
    end = bounds[-1]
    t_j = EPOCH + np.arange(0.0, end - EPOCH, 1.0 / rate)
    q_j = trajectory(q, bounds, t_j) + gen.normal(0.0, joint_noise, (t_j.size, q.shape[1]))
    t_m = (
        EPOCH + gen.uniform(0, 1.0 / tracker_rate) + np.arange(0.0, end - EPOCH, 1.0 / tracker_rate)
    )
    still_times = np.stack([bounds[0::2], bounds[1::2]], axis=1)
    visible = np.ones(t_m.size, dtype=bool)
    for i in occluded:  # silent from 0.3 s before the pose to 0.3 s after
        visible &= ~((t_m > still_times[i, 0] - 0.3) & (t_m < still_times[i, 1] + 0.3))
    t_m = t_m[visible]
    meas = simulate_measurements(
        true, trajectory(q, bounds, t_m), measurement_frame=FRAME, markers=[MARKER],
        orientation=True, noise_position=noise, noise_orientation=angle_noise, rng=gen,
    )  # fmt: skip
    return Campaign(
        tuple(true.joint_names), q, still_times, t_j, q_j, t_m, t_m + lag,
        meas.points[:, 0], quat_from_matrix(meas.rotations),
    )  # fmt: skip


def _time(store, t: float):
    ns = int(round(t * 1e9))
    return store.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def write_bag(
    path: Path,
    c: Campaign,
    *,
    measure: str | None = "point",
    storage: str = "sqlite3",
    compress: bool = False,
    gripper: bool = True,
    shuffle: bool = True,
    zero_stamps: bool = False,
    label_topic: str | None = None,
    transport: float = 0.002,
) -> Path:
    """Write the campaign as a ROS 2 bag folder at ``path``.

    ``measure``: ``"point"`` (``/tracker/point``, PointStamped), ``"pose"``
    (``/tracker/pose``, PoseStamped) or ``"tf"`` (``/tf``: ``world -> base_link`` and
    ``tracker -> tool_marker`` in every message) or None (no tracker); ``storage``: ``"sqlite3"`` or ``"mcap"``
    (``compress``: zstd chunks); ``zero_stamps``: the tracker leaves its stamps at zero (its
    receive times are then the stamps' would-be values); the receive time of every message
    is its true time plus ``transport`` (plus the lag for the tracker).
    """
    from rosbags.rosbag2 import CompressionMode, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    names = list(c.joint_names)
    order = np.random.default_rng(1).permutation(len(names)) if shuffle else np.arange(len(names))
    js_names = [names[i] for i in order] + (["gripper_finger_joint"] if gripper else [])
    writer = Writer(path, version=9, storage_plugin=plugin)
    if compress:
        writer.set_compression(CompressionMode.STORAGE, _zstd())
    empty = np.array([], dtype=float)
    with writer:
        jc = writer.add_connection(
            "/joint_states", T["sensor_msgs/msg/JointState"].__msgtype__, typestore=ts
        )
        for t, q in zip(c.t_joints, c.q[:, order], strict=True):
            pos = np.r_[q, 0.02] if gripper else q
            msg = T["sensor_msgs/msg/JointState"](
                header=T["std_msgs/msg/Header"](stamp=_time(ts, t), frame_id=""),
                name=js_names, position=pos, velocity=empty, effort=empty,
            )  # fmt: skip
            writer.write(jc, _ns(t + transport), ts.serialize_cdr(msg, msg.__msgtype__))
        if measure is not None:
            _write_tracker(writer, ts, c, measure, zero_stamps, transport)
        if label_topic is not None:
            lc = writer.add_connection(label_topic, "std_msgs/msg/String", typestore=ts)
            for t, text in c.labels:
                msg = T["std_msgs/msg/String"](data=text)
                writer.write(lc, _ns(t), ts.serialize_cdr(msg, msg.__msgtype__))
    return path


def _zstd():
    from rosbags.rosbag2 import CompressionFormat

    return CompressionFormat.ZSTD


def _write_tracker(
    writer, ts, c: Campaign, measure: str, zero_stamps: bool, transport: float
) -> None:
    T = ts.types
    kind = {"point": "geometry_msgs/msg/PointStamped", "pose": "geometry_msgs/msg/PoseStamped",
            "tf": "tf2_msgs/msg/TFMessage"}[measure]  # fmt: skip
    topic = {"point": "/tracker/point", "pose": "/tracker/pose", "tf": "/tf"}[measure]
    conn = writer.add_connection(topic, kind, typestore=ts)
    Header, Point, Quat = (
        T["std_msgs/msg/Header"],
        T["geometry_msgs/msg/Point"],
        T["geometry_msgs/msg/Quaternion"],
    )
    base = T["geometry_msgs/msg/TransformStamped"]
    zero = T["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
    for stamp, p, o in zip(c.stamps, c.points, c.quats, strict=True):
        header = Header(stamp=zero if zero_stamps else _time(ts, stamp), frame_id="tracker")
        if measure == "point":
            msg = T[kind](header=header, point=Point(x=p[0], y=p[1], z=p[2]))
        elif measure == "pose":
            pose = T["geometry_msgs/msg/Pose"](
                position=Point(x=p[0], y=p[1], z=p[2]),
                orientation=Quat(x=o[0], y=o[1], z=o[2], w=o[3]),
            )
            msg = T[kind](header=header, pose=pose)
        else:
            V = T["geometry_msgs/msg/Vector3"]
            robot = base(header=Header(stamp=header.stamp, frame_id="world"), child_frame_id="base_link",
                         transform=T["geometry_msgs/msg/Transform"](translation=V(x=0.0, y=0.0, z=0.0), rotation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)))  # fmt: skip
            tool = base(header=header, child_frame_id="tool_marker",
                        transform=T["geometry_msgs/msg/Transform"](translation=V(x=p[0], y=p[1], z=p[2]), rotation=Quat(x=o[0], y=o[1], z=o[2], w=o[3])))  # fmt: skip
            msg = T[kind](transforms=[robot, tool])
        writer.write(conn, _ns(stamp + transport), ts.serialize_cdr(msg, msg.__msgtype__))


def socket_labels(c: Campaign, groups: Sequence[tuple[str, int]]) -> list[tuple[str, float, float]]:
    """Label a campaign whose poses are groups of seatings: ``(label, first, last)`` times.

    ``groups``: ``(label, number of poses)`` in the order of the poses. Sets ``c.labels``
    (a label message 0.2 s after the previous group's last still pose ends, an empty one
    0.2 s after the group's last) and returns each group's time range, from 0.2 s after the
    previous group to 0.2 s after its own last pose (true times [s]).
    """
    out, first = [], 0
    c.labels = []
    for label, n in groups:
        begin = c.still[first - 1, 1] + 0.2 if first else c.still[0, 0] - 0.5
        end = c.still[first + n - 1, 1] + 0.2
        c.labels += [(begin, label), (end, "")]
        out.append((label, begin, end))
        first += n
    return out


def ur5_campaign(n_poses: int = 40, *, seed: int = 0, **kw) -> tuple[object, object, Campaign]:
    """A perturbed UR5 (nominal, true) and its campaign through ``n_poses`` random poses."""
    from kalibrot_pin.urdf import load_robot_chain

    nominal = load_robot_chain("ur5").model
    rng = np.random.default_rng(seed)
    true = perturb_model(nominal, rng=rng)
    q = random_configurations(np.tile([-np.pi, np.pi], (6, 1)), n_poses, rng)
    return nominal, true, simulate_campaign(true, q, rng=rng, **kw)


def main(argv: list[str] | None = None) -> int:
    """Write the bundled example bag."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=EXAMPLE)
    parser.add_argument("--force", action="store_true", help="replace an existing bag")
    args = parser.parse_args(argv)
    if args.out.exists():
        if not args.force:
            parser.error(f"{args.out} exists (--force replaces it)")
        shutil.rmtree(args.out)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    _, _, c = ur5_campaign(
        24, seed=7, rate=30.0, tracker_rate=30.0, speed=3.0, joint_noise=0.0, occluded=(5, 17)
    )
    write_bag(args.out, c, storage="mcap", compress=True)
    size = sum(p.stat().st_size for p in args.out.iterdir())
    print(
        f"wrote {args.out}: {c.t_joints.size} joint states, {c.t_tracker.size} tracker points, {size / 1e3:.0f} kB"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

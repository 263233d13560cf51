"""ROS bags in, calibration rows out (issue 25): ``import_bag`` and ``kalibrot-pin import-bag``.

The bags are written with rosbags' writer from a simulated UR5 campaign
(``docs/scripts/bag_campaign.py``): a perturbed UR5 moving between 40 random poses
(minimum-jerk moves) and still 1.5 s at each, ``/joint_states`` at 100 Hz with the joints in
another order plus a gripper joint, a tracker at 100 Hz (0.05 mm noise) whose stamps are
late by 0.05 s and which is silent around three of the poses. The oracle is a calibration of
the ideal rows (the 37 visible poses, measured exactly) judged on a separate held-out set.
"""

from __future__ import annotations

import builtins
import dataclasses
import importlib.util
import json
import math
import re
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from kalibrot_pin.cli import main
from kalibrot_pin.data import (
    perturb_model,
    random_configurations,
    simulate_fixed_points,
    simulate_measurements,
)
from kalibrot_pin.data.bags import (
    MeasureTopic,
    PointRange,
    StillOptions,
    import_bag,
    windows_path,
)
from kalibrot_pin.data.bags._clock import estimate_offset
from kalibrot_pin.data.bags._windows import quaternion_means, still_windows, window_means
from kalibrot_pin.data.csv import read_measurements, write_measurements
from kalibrot_pin.exceptions import DatasetError, KalibrotError, RankDeficientWarning
from kalibrot_pin.geometry import matrix_from_quat
from kalibrot_pin.solvers import calibrate
from kalibrot_pin.urdf import load_robot_chain

ROOT = Path(__file__).resolve().parents[1]
HAVE_ROSBAGS = importlib.util.find_spec("rosbags") is not None
needs_rosbags = pytest.mark.skipif(not HAVE_ROSBAGS, reason="rosbags not installed (.[ros])")
OCCLUDED = (3, 11, 25)
LAG = 0.05


def _script():
    path = ROOT / "docs" / "scripts" / "bag_campaign.py"
    spec = importlib.util.spec_from_file_location("_bag_campaign", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


bc = _script()


def _fit(nominal, data, test) -> float:
    """Held-out position RMS [m] of a calibration of ``data`` (positions only)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficientWarning)
        result = calibrate(nominal, dataclasses.replace(data, rotations=None), test=test)
    assert result.success, result.message
    return float(result.test_errors.position_rms)


# --------------------------------------------------------------------------- the campaign
@pytest.fixture(scope="module")
def campaign():
    nominal, true, c = bc.ur5_campaign(40, occluded=OCCLUDED, lag=LAG)
    rng = np.random.default_rng(5)
    q = random_configurations(np.tile([-np.pi, np.pi], (6, 1)), 200, rng)
    test = simulate_measurements(
        true, q, measurement_frame=bc.FRAME, markers=[bc.MARKER], noise_position=2e-5, rng=rng
    )
    visible = np.setdiff1d(np.arange(40), OCCLUDED)
    ideal = simulate_measurements(
        true, c.configurations[visible], measurement_frame=bc.FRAME, markers=[bc.MARKER],
        orientation=True,
    )  # fmt: skip
    return {"nominal": nominal, "true": true, "c": c, "test": test, "ideal": ideal,
            "visible": visible, "ideal_rms": _fit(nominal, ideal, test)}  # fmt: skip


@pytest.fixture(scope="module")
def bags(campaign, tmp_path_factory):
    """The campaign as bags, written once: sqlite3 (PointStamped), mcap (zstd), /tf."""
    folder = tmp_path_factory.mktemp("bags")
    c = campaign["c"]
    return {
        "sqlite": bc.write_bag(folder / "sqlite", c),
        "mcap": bc.write_bag(folder / "mcap", c, storage="mcap", compress=True),
        "tf": bc.write_bag(folder / "tf", c, measure="tf", storage="mcap"),
    }


MEASURE = {"sqlite": "/tracker/point", "mcap": "/tracker/point", "tf": "/tf:tracker->tool_marker"}


@needs_rosbags
@pytest.mark.parametrize("kind", ["sqlite", "mcap", "tf"])
def test_a_campaign_bag_gives_one_row_per_visible_still_pose(kind, campaign, bags):
    """40 still poses, 3 occluded: 37 rows, the right ones, whose calibration predicts
    held-out points as well as the ideal rows' (measured: ratio 1.003-1.006)."""
    nominal, c = campaign["nominal"], campaign["c"]
    res = import_bag(
        bags[kind], "/joint_states", [MEASURE[kind]], robot_joint_names=nominal.joint_names,
        time_offset="auto",
    )  # fmt: skip
    w = res.windows
    assert len(w) == 40 and res.data.n_samples == 37
    assert np.flatnonzero(~w.kept).tolist() == list(OCCLUDED)
    assert set(w.status[~w.kept]) == {"no_measurement"}
    assert res.skipped_joint_messages == 0 and res.joint_messages == c.t_joints.size
    # the windows are the true still poses (found a little wider: below 0.01 rad/s)
    rel = c.still - c.t_joints[0] - 0.002  # the bag starts with the first joint state
    assert np.all(np.abs(w.start - rel[:, 0]) < 0.2) and np.all(np.abs(w.end - rel[:, 1]) < 0.2)
    # joints mapped from the shuffled JointState (+ gripper) to the URDF's order
    assert res.data.joint_names == nominal.joint_names
    np.testing.assert_allclose(res.data.q, c.configurations[campaign["visible"]], atol=1e-5)
    ideal = campaign["ideal"]
    err = np.linalg.norm(res.data.points[:, 0] - ideal.points[:, 0], axis=1)
    assert err.max() < 3e-5  # 0.05 mm noise averaged over ~130 samples
    est = res.offset_estimates[0]
    assert est.reliable and abs(est.offset - LAG) < 0.005, est
    assert res.time_offsets == (est.offset,)
    spread = w.spread[w.kept, 0]
    assert np.all(np.abs(spread / (math.sqrt(3) * 5e-5) - 1) < 0.2)  # the tracker noise
    if kind == "tf":  # the orientation of the TransformStamped: the quaternion average
        assert res.orientation_topic == MEASURE["tf"] and res.frame == "tracker"
        R = res.data.rotations @ np.swapaxes(ideal.rotations, 1, 2)
        angle = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1))
        assert angle.max() < 1e-4
        assert np.all(w.angle_spread[w.kept] < 1e-3)
    else:
        assert res.data.rotations is None
    ratio = _fit(nominal, res.data, campaign["test"]) / campaign["ideal_rms"]
    print(f"{kind}: {res.data.n_samples} rows, held-out RMS ratio to the ideal rows {ratio:.4f}")
    assert ratio < 1.10


@needs_rosbags
def test_the_command_line_writes_a_csv_that_calibrate_reads(campaign, bags, tmp_path, capsys):
    """import-bag, then calibrate --data on the written CSV; the held-out error matches."""
    out = tmp_path / "data.csv"
    test = write_measurements(tmp_path / "test.csv", campaign["test"])
    code = main(["import-bag", str(bags["sqlite"]), "--joints", "/joint_states", "--measure",
                 "/tracker/point", "--robot", "ur5", "--out", str(out)])  # fmt: skip
    cap = capsys.readouterr()
    assert code == 0, cap.err
    assert "40 found, 37 kept" in cap.err
    assert "left out: 3 without a measurement on /tracker/point" in cap.err
    assert re.search(r"hint: /tracker/point: the data suggest --time-offset 0\.0[45]\d", cap.err)
    assert f"wrote {out}: 37 rows" in cap.out
    side = windows_path(out)
    assert side.name == "data.windows.csv" and side.is_file()
    lines = [ln for ln in side.read_text().splitlines() if not ln.startswith("#")]
    head = lines[0].split(",")
    rows = [dict(zip(head, ln.split(","), strict=True)) for ln in lines[1:]]
    assert len(rows) == 40 and [r["status"] for r in rows].count("kept") == 37
    assert [int(r["row"]) for r in rows if r["row"]] == list(range(2, 39))
    assert float(rows[0]["spread1"]) < 2e-4
    header = out.read_text().splitlines()[0].split(",")
    assert header == [*campaign["nominal"].joint_names, "x", "y", "z"]
    result = tmp_path / "r.json"
    code = main(["calibrate", "--robot", "ur5", "--data", str(out), "--test", str(test),
                 "--out", str(tmp_path / "u.urdf"), "--result", str(result), "--quiet"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    rms = json.loads(result.read_text())["test"]["position_rms"]
    assert rms < 1.10 * campaign["ideal_rms"]
    # again: refused without --force (nothing changed), replaced with it; --json for scripts
    before = out.read_bytes()
    args = ["import-bag", str(bags["sqlite"]), "--joints", "/joint_states", "--measure",
            "/tracker/point", "--robot", "ur5", "--out", str(out), "--time-offset", "auto"]  # fmt: skip
    assert main(args) == 2 and out.read_bytes() == before
    assert "--force" in capsys.readouterr().err
    assert main([*args, "--force", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["rows"] == 37 and payload["windows"]["found"] == 40
    assert payload["windows"]["left_out"] == [
        {"status": "no_measurement", "topic": "/tracker/point", "count": 3}
    ]
    assert abs(payload["time_offsets"]["/tracker/point"] - LAG) < 0.005
    assert payload["outputs"]["windows"] == str(side)


@needs_rosbags
def test_loose_thresholds_show_in_the_spreads_and_cost_held_out_accuracy(campaign, bags):
    """Windows taken while the arm still moves (0.1 rad/s, 0.3 s, no margin): their spread
    is ~17x the tracker's noise (measured: mean 1.48 mm against 0.087 mm), the default
    limit (1 mm) flags most of them, and kept anyway they cost ~50x the held-out error of
    the ideal rows (measured: 1.74 mm against 0.034 mm; the default thresholds: 1.006x)."""
    nominal = campaign["nominal"]
    loose = StillOptions(speed=0.1, min_duration=0.3, margin=0.0)
    good = import_bag(bags["sqlite"], "/joint_states", ["/tracker/point"],
                      robot_joint_names=nominal.joint_names)  # fmt: skip
    flagged = import_bag(bags["sqlite"], "/joint_states", ["/tracker/point"],
                         robot_joint_names=nominal.joint_names, options=loose)  # fmt: skip
    kept = import_bag(
        bags["sqlite"], "/joint_states", ["/tracker/point"], robot_joint_names=nominal.joint_names,
        options=dataclasses.replace(loose, max_spread=math.inf),
    )  # fmt: skip
    good_spread = good.spread_figures()[0]["mean"]
    loose_spread = kept.spread_figures()[0]["mean"]
    print(f"spread: default {good_spread * 1e3:.4f} mm, loose {loose_spread * 1e3:.4f} mm")
    assert loose_spread > 10 * good_spread
    n_spread = int(np.sum(flagged.windows.status == "spread"))
    assert n_spread >= 20  # flagged by their spread
    assert "point spread beyond 1 mm" in flagged.summary()
    ideal = campaign["ideal_rms"]
    good_ratio = _fit(nominal, good.data, campaign["test"]) / ideal
    loose_ratio = _fit(nominal, kept.data, campaign["test"]) / ideal
    print(f"held-out RMS / ideal rows: default {good_ratio:.3f}, loose {loose_ratio:.1f}")
    assert good_ratio < 1.10 and loose_ratio > 10


# --------------------------------------------------------------------------- clocks
@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """A 12-pose campaign (50 Hz) for the clock tests: stamps late by 0.4 s."""
    nominal, true, c = bc.ur5_campaign(12, seed=2, lag=0.4, rate=50.0, tracker_rate=50.0)
    folder = tmp_path_factory.mktemp("short")
    return {
        "nominal": nominal, "true": true, "c": c,
        "stamped": bc.write_bag(folder / "stamped", c),
        "unstamped": bc.write_bag(folder / "unstamped", c, zero_stamps=True),
    }  # fmt: skip


@needs_rosbags
def test_a_large_clock_offset_is_estimated_and_undone(short):
    """0.4 s late: without the offset the windows hold moving samples (spread far beyond
    the limit: left out); with ``time_offset="auto"`` (or the value) every pose is a row."""
    names = short["nominal"].joint_names
    raw = import_bag(short["stamped"], "/joint_states", ["/tracker/point"], robot_joint_names=names)
    est = raw.offset_estimates[0]
    assert abs(est.offset - 0.4) < 0.01 and est.reliable
    assert np.sum(raw.windows.status == "spread") >= 8
    auto = import_bag(short["stamped"], "/joint_states", ["/tracker/point"],
                      robot_joint_names=names, time_offset="auto")  # fmt: skip
    assert auto.data.n_samples == 12
    given = import_bag(short["stamped"], "/joint_states", ["/tracker/point"],
                       robot_joint_names=names, time_offset=0.4)  # fmt: skip
    assert given.data.n_samples == 12 and given.time_offsets == (0.4,)
    truth = simulate_measurements(short["true"], short["c"].configurations,
                                  measurement_frame=bc.FRAME, markers=[bc.MARKER])  # fmt: skip
    np.testing.assert_allclose(given.data.points, truth.points, atol=5e-5)


@needs_rosbags
def test_zero_stamps_fall_back_to_the_receive_time(short):
    """A tracker that leaves its header stamps at zero: its receive times are used (here
    0.402 s late: the lag and 2 ms of transport), said in ``clocks``."""
    names = short["nominal"].joint_names
    res = import_bag(short["unstamped"], "/joint_states", ["/tracker/point"],
                     robot_joint_names=names, time_offset="auto")  # fmt: skip
    assert res.clocks == {"/joint_states": "header", "/tracker/point": "receive"}
    assert abs(res.offset_estimates[0].offset - 0.402) < 0.01
    assert res.data.n_samples == 12
    every = import_bag(short["stamped"], "/joint_states", ["/tracker/point"],
                       robot_joint_names=names, clock="receive")  # fmt: skip
    assert set(every.clocks.values()) == {"receive"}


def test_the_offset_estimate_on_known_profiles():
    """Speed profiles of a known lag, different scales per move and holes (occlusion)."""
    t = np.arange(0.0, 60.0, 0.01)
    phase = t % 6.0
    tau = np.clip((phase - 1.5) / 4.0, 0, 1)
    bell = 30 * tau**2 * (1 - tau) ** 2
    scale = 1.0 + (t // 6.0) % 3  # another lever per move
    edges = np.r_[np.arange(1.5, 60, 6.0), np.arange(5.5, 60, 6.0)]
    tm = np.arange(0.004, 60.0, 0.01)
    for lag in (-0.3, 0.0, 0.07, 0.5):
        b = np.interp(tm - lag, t, bell * scale) * 0.3
        hole = (tm > 20) & (tm < 27)
        est = estimate_offset(
            t, bell, tm[~hole], b[~hole], max_offset=1.0, edges=edges, moving=0.01
        )
        assert abs(est.offset - lag) < 2e-3, (lag, est)
        assert est.correlation > 0.99
    still = estimate_offset(t, 0 * t, tm, 0 * tm, max_offset=1.0, edges=edges, moving=0.01)
    assert not still.reliable and not np.isfinite(still.offset)


# --------------------------------------------------------------------------- ball in sockets
@pytest.fixture(scope="module")
def sockets(tmp_path_factory):
    nominal = load_robot_chain("ur5").model
    true = perturb_model(nominal, rng=3)
    labels = ("hole_0", "hole_1", "hole_2", "hole_3")
    fp = simulate_fixed_points(true, 4, 8, marker=bc.MARKER, labels=labels, rng=4)
    c = bc.simulate_campaign(true, fp.q, rng=5)
    ranges = bc.socket_labels(c, [(name, 8) for name in labels])
    folder = tmp_path_factory.mktemp("sockets")
    return {
        "nominal": nominal, "fp": fp, "c": c, "ranges": ranges,
        "topic": bc.write_bag(folder / "topic", c, measure=None, label_topic="/socket"),
        "plain": bc.write_bag(folder / "plain", c, measure=None),
    }  # fmt: skip


@needs_rosbags
@pytest.mark.parametrize("how", ["ranges", "topic"])
def test_ball_in_sockets_from_a_bag(how, sockets, tmp_path, capsys):
    """Four sockets, eight seatings each, labelled by --point time ranges or a String topic:
    32 ``point`` rows that calibrate reads as fixed points."""
    c = sockets["c"]
    if how == "ranges":
        start = c.t_joints[0] + 0.002  # the bag's first message
        opts = [a for name, t0, t1 in sockets["ranges"]
                for a in ("--point", f"{name}@{t0 - start:.3f}:{t1 - start:.3f}")]  # fmt: skip
        bag = sockets["plain"]
    else:
        opts, bag = ["--point-topic", "/socket"], sockets["topic"]
    out = tmp_path / "sockets.csv"
    assert main(["import-bag", str(bag), "--joints", "/joint_states", "--robot", "ur5",
                 "--out", str(out), *opts]) == 0, capsys.readouterr().err  # fmt: skip
    assert "32 rows labelled as 4 fixed point(s)" in capsys.readouterr().err
    data = read_measurements(out, joint_names=sockets["nominal"].joint_names)
    fp = sockets["fp"]
    assert data.n_samples == 32 and data.n_markers == 0
    assert data.label("point").tolist() == list(fp.label("point"))
    np.testing.assert_allclose(data.q, fp.q, atol=1e-5)
    code = main(["calibrate", "--robot", "ur5", "--data", str(out),
                 "--out", str(tmp_path / "u.urdf"), "--result", str(tmp_path / "r.json"), "--quiet"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    payload = json.loads((tmp_path / "r.json").read_text())
    names = {p["name"] for p in payload["parameters"]}
    assert {f"point_hole_{k}_{a}" for k in range(4) for a in "xyz"} <= names


@needs_rosbags
def test_a_label_boundary_inside_a_window_leaves_it_out(sockets):
    c, names = sockets["c"], sockets["nominal"].joint_names
    start = c.t_joints[0] + 0.002
    mid = 0.5 * (c.still[2].sum()) - start  # inside the third seating's still window
    res = import_bag(sockets["plain"], "/joint_states", robot_joint_names=names,
                     point_ranges=[f"A@0:{mid:.3f}", f"B@{mid:.3f}:{c.still[7, 1] - start + 0.2:.3f}"])  # fmt: skip
    status = res.windows.status
    assert status[2] == "label_changed"
    assert list(res.windows.label[:8]) == ["A", "A", "", "B", "B", "B", "B", "B"]
    assert set(status[8:]) == {"unlabelled"}  # no --measure topic, no label: nothing there
    assert res.data.n_samples == 7


def test_point_ranges_and_measure_topics_parse():
    assert PointRange.parse("front/hole_0@12.5:80") == PointRange("front/hole_0", 12.5, 80.0)
    for bad in ("hole_0", "hole 0@1:2", "h@2:1", "h@a:b"):
        with pytest.raises(DatasetError, match="point range|point label"):
            PointRange.parse(bad)
    assert MeasureTopic.parse("/tf:tracker->tool") == MeasureTopic("/tf", "tracker", "tool")
    assert MeasureTopic.parse("/tf:/tool") == MeasureTopic("/tf", None, "tool")
    assert str(MeasureTopic.parse("/tf:a->b")) == "/tf:a->b"
    for bad in ("/tf:", "/tf:->b", "/tf:a->"):
        with pytest.raises(DatasetError, match="measurement topic"):
            MeasureTopic.parse(bad)


# --------------------------------------------------------------------------- the numbers
def test_window_means_and_quaternion_average_against_loops_and_scipy():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    ids = rng.integers(-1, 4, 400)
    values = rng.normal(size=(400, 3))
    mean, count, spread = window_means(ids, values, 5)
    for w in range(5):
        v = values[ids == w]
        assert count[w] == len(v)
        if len(v):
            np.testing.assert_allclose(mean[w], v.mean(axis=0), atol=1e-12)
            np.testing.assert_allclose(spread[w], np.sqrt(np.mean(np.sum((v - v.mean(0)) ** 2, 1))))
        else:
            assert np.all(np.isnan(mean[w])) and np.isnan(spread[w])
    centre = Rotation.random(4, random_state=1)
    q = np.empty((400, 4))
    for w in range(4):
        noise = Rotation.from_rotvec(rng.normal(0, 0.05, (400, 3)))
        q[ids == w] = (centre[w] * noise[ids == w]).as_quat()
    q[::3] *= -1  # the sign of a quaternion is not the rotation's
    avg, ang = quaternion_means(ids, q, 5)
    for w in range(4):
        ref = Rotation.from_quat(q[ids == w]).mean()
        dot = abs(float(avg[w] @ ref.as_quat()))
        assert dot > 1 - 1e-12 and avg[w, 3] >= 0
        angles = (Rotation.from_quat(q[ids == w]) * ref.inv()).magnitude()
        np.testing.assert_allclose(ang[w], np.sqrt(np.mean(angles**2)), rtol=1e-6)
    assert np.all(np.isnan(avg[4]))


def test_still_windows_are_runs_below_the_threshold_broken_by_gaps():
    t = np.r_[np.arange(0, 1, 0.01), np.arange(1.5, 3, 0.01)]  # a 0.5 s gap at 1 s
    speed = np.where((t > 0.2) & (t < 2.5), 0.0, 1.0)
    speed[150] = np.nan  # unknown: moving
    start, end = still_windows(t, speed, 0.01, 0.3, max_gap=0.05)
    np.testing.assert_allclose(start, [0.21, 1.5, 2.01], atol=1e-9)
    np.testing.assert_allclose(end, [0.99, 1.99, 2.49], atol=1e-9)


@needs_rosbags
def test_the_bundled_example_bag_imports_as_its_page_says():
    """``examples/data/ur5_campaign`` (docs/ros.md): 24 poses, 2 occluded, 0.05 s late."""
    res = import_bag(ROOT / "examples" / "data" / "ur5_campaign", "/joint_states",
                     ["/tracker/point"], robot_joint_names=load_robot_chain("ur5").model.joint_names)  # fmt: skip
    assert (len(res.windows), res.data.n_samples) == (24, 22)
    assert abs(res.offset_estimates[0].offset - 0.05) < 0.005
    assert "24 found, 22 kept" in res.summary()


# --------------------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def small(tmp_path_factory):
    nominal, true, c = bc.ur5_campaign(5, seed=4, rate=50.0, tracker_rate=50.0, lag=0.0)
    folder = tmp_path_factory.mktemp("small")
    return {"nominal": nominal, "c": c, "bag": bc.write_bag(folder / "bag", c, measure="tf")}


@needs_rosbags
def test_errors_name_the_topic_the_type_and_the_joint(small):
    bag, names = small["bag"], small["nominal"].joint_names
    with pytest.raises(DatasetError, match=r"no topic /tracker/point .*topics: /joint_states "
                                           r"\(sensor_msgs/msg/JointState\), /tf"):  # fmt: skip
        import_bag(bag, "/joint_states", ["/tracker/point"], robot_joint_names=names)
    with pytest.raises(DatasetError, match="/tf carries tf2_msgs/msg/TFMessage, expected joint"):
        import_bag(bag, "/tf", ["/tf:tracker->tool_marker"], robot_joint_names=names)
    with pytest.raises(DatasetError, match=r"no joint 'elbow' .*have: \[.*'gripper_finger_joint'"):
        import_bag(bag, "/joint_states", ["/tf:tracker->tool_marker"],
                   robot_joint_names=[*names[:2], "elbow"])  # fmt: skip
    with pytest.raises(
        DatasetError, match=r"no transform tracker->tool on /tf .*tracker->tool_marker"
    ):
        import_bag(bag, "/joint_states", ["/tf:tracker->tool"], robot_joint_names=names)
    with pytest.raises(DatasetError, match="several frames"):
        import_bag(bag, "/joint_states", ["/tf"], robot_joint_names=names)
    with pytest.raises(DatasetError, match=r"different frames .*tracker->tool_marker in 'tracker'"):
        import_bag(bag, "/joint_states", ["/tf:tracker->tool_marker", "/tf:world->base_link"],
                   robot_joint_names=names)  # fmt: skip
    with pytest.raises(DatasetError, match="no such bag"):
        import_bag(bag / "nope", "/joint_states", ["/tf"], robot_joint_names=names)
    with pytest.raises(DatasetError, match="no metadata.yaml"):
        import_bag(bag.parent, "/joint_states", ["/tf"], robot_joint_names=names)
    with pytest.raises(DatasetError, match="nothing to import"):
        import_bag(bag, "/joint_states", robot_joint_names=names)
    with pytest.raises(DatasetError, match=r"`margin` \(--margin\) must be"):
        StillOptions(margin=0.3, min_duration=0.5)
    with pytest.raises(DatasetError, match="JointState messages leave `velocity` empty"):
        import_bag(bag, "/joint_states", ["/tf:tracker->tool_marker"], robot_joint_names=names,
                   options=StillOptions(speed_from="velocity"))  # fmt: skip


@needs_rosbags
def test_the_command_line_errors_are_one_line_and_write_nothing(small, tmp_path, capsys):
    bag = small["bag"]
    base = ["import-bag", str(bag), "--joints", "/joint_states", "--robot", "ur5"]
    cases = [
        (["--measure", "/nope", "--out", str(tmp_path / "a.csv")], "no topic /nope"),
        (["--measure", "/tf:tracker->tool_marker", "--out", str(bag / "metadata.yaml")],
         "is also an input"),
        (["--measure", "/tf:tracker->tool_marker", "--out", str(tmp_path / "a.csv"),
          "--speed", "0"], "--speed: expected a speed > 0"),
        (["--measure", "/tf:tracker->tool_marker", "--out", str(tmp_path / "a.csv"),
          "--time-offset", "soon"], "--time-offset"),
    ]  # fmt: skip
    for extra, phrase in cases:
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("kalibrot-pin: error:"), err
        assert phrase in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    assert (bag / "metadata.yaml").read_text().startswith("rosbag2_bagfile_information")


def test_without_rosbags_the_message_says_how_to_install_it(monkeypatch, tmp_path, capsys):
    real = builtins.__import__

    def no_rosbags(name, *args, **kwargs):
        if name == "rosbags" or name.startswith("rosbags."):
            raise ImportError(f"No module named {name!r}")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rosbags)
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "metadata.yaml").write_text("x")
    with pytest.raises(KalibrotError, match=r"pip install -e '\.\[ros\]'"):
        import_bag(tmp_path / "bag", "/joint_states", ["/p"], robot_joint_names=["a"])
    code = main(["import-bag", str(tmp_path / "bag"), "--joints", "/j", "--measure", "/p",
                 "--robot", "ur5", "--out", str(tmp_path / "d.csv")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "pip install -e '.[ros]'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "d.csv").exists()


# --------------------------------------------------------------------------- other bags
def _write_custom(path: Path, topics: dict, *, ros1: bool = False) -> Path:
    """A bag of given messages: ``{topic: (msgtype, [(t [s], builder(types) -> msg)])}``."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer = Writer1(path)
        serialize = store.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer as Writer2

        writer = Writer2(path, version=9)
        serialize = store.serialize_cdr
    with writer:
        for topic, (msgtype, items) in topics.items():
            conn = writer.add_connection(topic, msgtype, typestore=store)
            for t, build in items:
                msg = build(store.types, t)
                writer.write(conn, int(round(t * 1e9)), serialize(msg, msgtype))
    return path


def _header(T, t, frame=""):
    ns = int(round(t * 1e9))
    stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    if "seq" in T["std_msgs/msg/Header"].__dataclass_fields__:  # ROS 1
        return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def _two_arm_topics(q_of_t, points_of_t, times, *, velocity=False, split_gripper=False):
    """JointState (a, b; velocities filled), gripper-only states, two PointStamped topics."""

    def joint(T, t):
        q = q_of_t(t)
        v = (q_of_t(t + 1e-4) - q) / 1e-4 if velocity else np.array([], dtype=float)
        e = np.array([], dtype=float)
        return T["sensor_msgs/msg/JointState"](header=_header(T, t), name=["b", "a"],
                                               position=q[::-1].copy(), velocity=v[::-1].copy(),
                                               effort=e)  # fmt: skip

    def gripper(T, t):
        e = np.array([], dtype=float)
        return T["sensor_msgs/msg/JointState"](header=_header(T, t), name=["finger"],
                                               position=np.array([0.01]), velocity=e, effort=e)  # fmt: skip

    def point(k):
        def build(T, t):
            p = points_of_t(t)[k]
            P = T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2])
            return T["geometry_msgs/msg/PointStamped"](header=_header(T, t, "cam"), point=P)

        return build

    topics = {"/joint_states": ("sensor_msgs/msg/JointState", [(t, joint) for t in times])}
    if split_gripper:
        topics["/joint_states"][1].extend((t + 0.003, gripper) for t in times[::5])
        topics["/joint_states"][1].sort(key=lambda x: x[0])
    topics["/m1"] = ("geometry_msgs/msg/PointStamped", [(t + 0.001, point(0)) for t in times])
    topics["/m2"] = ("geometry_msgs/msg/PointStamped", [(t + 0.002, point(1)) for t in times])
    return topics


def _steps(t):
    """Two joints: still 1 s at each of 4 poses, smooth 1 s moves between."""
    poses = np.array([[0.0, 0.0], [0.5, -0.3], [1.0, 0.2], [0.4, 0.9]])
    k = np.clip(t // 2.0, 0, 3).astype(int)
    tau = np.clip((t % 2.0) - 1.0, 0, 1)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    nxt = np.minimum(k + 1, 3)
    return poses[k] + s * (poses[nxt] - poses[k])


def _points(t):
    q = _steps(t)
    return np.array(
        [[np.cos(q[0]), np.sin(q[0]), q[1]], [np.cos(q[0]) * 2, np.sin(q[0]) * 2, q[1]]]
    )


@needs_rosbags
@pytest.mark.parametrize("ros1", [False, True])
def test_two_markers_velocities_gripper_states_and_ros1(ros1, tmp_path):
    """Two PointStamped topics are markers 1 and 2; a publisher of the gripper alone on the
    joint topic is left aside; the velocity field gives the same windows; ROS 1 bags too."""
    times = np.arange(0.0, 8.0, 0.01) + 1.7e9
    name = "b.bag" if ros1 else "b"
    bag = _write_custom(
        tmp_path / name,
        _two_arm_topics(lambda t: _steps(t - 1.7e9), lambda t: _points(t - 1.7e9), times,
                        velocity=True, split_gripper=True),
        ros1=ros1,
    )  # fmt: skip
    for source in ("positions", "velocity"):
        res = import_bag(bag, "/joint_states", ["/m1", "/m2"], robot_joint_names=["a", "b"],
                         options=StillOptions(speed_from=source))  # fmt: skip
        assert res.data.n_samples == 4 and res.data.n_markers == 2, res.summary()
        assert res.skipped_joint_messages == len(times[::5])
        truth = np.array([[0.0, 0.0], [0.5, -0.3], [1.0, 0.2], [0.4, 0.9]])
        np.testing.assert_allclose(res.data.q, truth, atol=1e-9)
        np.testing.assert_allclose(
            res.data.points, np.stack([_points(2.0 * k + 0.5) for k in range(4)]), atol=1e-9
        )
        assert res.frame == "cam"
    out = res.write(tmp_path / "two.csv")
    assert out[1] == tmp_path / "two.windows.csv"
    header = (tmp_path / "two.csv").read_text().splitlines()[0]
    assert header == "a,b,x1,y1,z1,x2,y2,z2"
    assert "samples2,spread2" in (tmp_path / "two.windows.csv").read_text()


@needs_rosbags
def test_malformed_messages_are_named(tmp_path):
    def joint(T, t):
        e = np.array([], dtype=float)
        return T["sensor_msgs/msg/JointState"](header=_header(T, t), name=["a", "b"],
                                               position=np.zeros(3), velocity=e, effort=e)  # fmt: skip

    def label(T, t):
        return T["std_msgs/msg/String"](data="hole 0")

    def point(T, t):
        P = T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0)
        return T["geometry_msgs/msg/PointStamped"](header=_header(T, t, "cam"), point=P)

    times = np.arange(0.0, 2.0, 0.01) + 1.7e9
    bad = _write_custom(tmp_path / "bad", {
        "/joint_states": ("sensor_msgs/msg/JointState", [(t, joint) for t in times]),
        "/p": ("geometry_msgs/msg/PointStamped", [(t, point) for t in times]),
    })  # fmt: skip
    with pytest.raises(
        DatasetError, match=r"message 1 on /joint_states has 3 position value\(s\) for 2"
    ):
        import_bag(bad, "/joint_states", ["/p"], robot_joint_names=["a", "b"])
    ok = _write_custom(tmp_path / "labels", _two_arm_topics(
        lambda t: _steps(t - 1.7e9), lambda t: _points(t - 1.7e9), times))  # fmt: skip
    with pytest.raises(DatasetError, match="no topic /socket"):
        import_bag(
            ok, "/joint_states", ["/m1"], robot_joint_names=["a", "b"], point_topic="/socket"
        )
    labelled = tmp_path / "labelled"
    topics = _two_arm_topics(lambda t: _steps(t - 1.7e9), lambda t: _points(t - 1.7e9), times)
    topics["/socket"] = ("std_msgs/msg/String", [(times[0], label)])
    _write_custom(labelled, topics)
    with pytest.raises(DatasetError, match=r"/socket, message 1 .*'hole 0' is not a point label"):
        import_bag(labelled, "/joint_states", ["/m1"], robot_joint_names=["a", "b"],
                   point_topic="/socket")  # fmt: skip
    with pytest.raises(DatasetError, match="point ranges or a label topic, not both"):
        import_bag(labelled, "/joint_states", ["/m1"], robot_joint_names=["a", "b"],
                   point_topic="/socket", point_ranges=["A@0:1"])  # fmt: skip


@needs_rosbags
def test_a_pose_topic_gives_the_orientation_of_marker_1(small, tmp_path):
    c, names = small["c"], small["nominal"].joint_names
    bag = bc.write_bag(tmp_path / "pose", c, measure="pose")
    res = import_bag(bag, "/joint_states", ["/tracker/pose"], robot_joint_names=names)
    assert res.data.n_samples == 5 and res.orientation_topic == "/tracker/pose"
    R = matrix_from_quat(c.quats[len(c.quats) // 2])  # sanity: unit rotations
    assert np.allclose(R @ R.T, np.eye(3))
    only = import_bag(bag, "/joint_states", ["/tracker/pose"], robot_joint_names=names,
                      positions_only=True)  # fmt: skip
    assert only.data.rotations is None and "orientations not used" in only.summary()
    np.testing.assert_allclose(only.data.points, res.data.points)

"""The command line's less-travelled branches, through ``main([...])``.

Issue 21 (item 4) split the commands into small helpers; these are the branches no other
test reached: each one's behaviour is checked here. Every bad input gives exit code 2, ONE
line ``kalibrot-pin: error: ...`` on stderr, no traceback, and nothing written.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import FIGAROH

from kalibrot_pin.analysis import DEFAULT_MARKER
from kalibrot_pin.cli import get_argument_parser, main
from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.data.csv import read_measurements, write_measurements
from kalibrot_pin.data.model_file import read_dh_model
from kalibrot_pin.data.paper import paper_configurations
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.urdf import dh_chains_from_urdf, load_robot_chain, load_robot_description

REPO = Path(__file__).resolve().parents[1]
PLANAR = REPO / "urdf" / "planar_3r.urdf"
UR5_JOINTS = list(load_robot_chain("ur5").model.joint_names)
TIAGO_URDF = FIGAROH / "tiago_hey5.urdf"
TIAGO_DATA = FIGAROH / "tiago_eye_hand_palhey5_401.csv"
TIAGO_TIP, TIAGO_CAMERA = "hand_tool_link", "xtion_rgb_optical_frame"


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the command prints its own warnings on stderr
        code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_error(result: tuple[int, str, str], *fragments: str) -> str:
    code, _, err = result
    assert code == 2, err
    assert "Traceback" not in err
    lines = [s for s in err.splitlines() if s.startswith("kalibrot-pin: error:")]
    assert len(lines) == 1, err
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


def files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def dh_model_file(path: Path) -> Path:
    """A one-joint DH model without joint limits (a 1 m link)."""
    path.write_text(
        json.dumps(
            {
                "format": "kalibrot-pin/dh-model@1",
                "joints": [
                    {"name": "q1", "type": "revolute", "d": 0, "theta": 0, "a": 1, "alpha": 0}
                ],
            }
        ),
        "utf-8",
    )
    return path


@pytest.fixture(scope="module")
def ur5_tool(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A UR5 to wrist_3_link (the child of the last moving joint) with the marker at the tip.

    Its calibrated URDF carries the calibrated tool in a new ``wrist_3_link_calibrated`` link.
    """
    d = tmp_path_factory.mktemp("ur5 tool")
    steps = [
        ["simulate", "--robot", "ur5", "--tip", "wrist_3_link", "--perturb", "--marker", "0,0,0",
         "--samples", 60, "--seed", 1, "--out", d / "train.csv"],
        ["calibrate", "--robot", "ur5", "--tip", "wrist_3_link", "--markers", "tool",
         "--data", d / "train.csv", "--out", d / "cal.urdf", "--result", d / "r.json", "--quiet"],
    ]  # fmt: skip
    for step in steps:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            assert main([str(a) for a in step]) == 0, step
    assert "wrist_3_link_calibrated" in (d / "cal.urdf").read_text(encoding="utf-8")
    return {"dir": d, "data": d / "train.csv", "cal": d / "cal.urdf", "result": d / "r.json"}


@pytest.fixture(scope="module")
def tiago_tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """RESULT.json of FIGAROH's TIAGo eye-hand data: the arm and the head camera (a tree)."""
    d = tmp_path_factory.mktemp("tiago tree")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main([
            "calibrate", "--urdf", str(TIAGO_URDF), "--tip", TIAGO_TIP, "--sensor", TIAGO_CAMERA,
            "--data", str(TIAGO_DATA), "--result", str(d / "r.json"), "--quiet",
        ])  # fmt: skip
    assert code == 0
    return d / "r.json"


# ------------------------------------------------------------------------------ calibrate
def test_calibrate_takes_the_measurements_once(tmp_path, capsys):
    out = tmp_path / "o.urdf"
    assert_error(
        run(capsys, "calibrate", "--robot", "ur5", "--sockets", tmp_path, "--data",
            tmp_path / "d.csv", "--out", out),
        "--sockets: give the measurements once (--sockets, --data or --dataset)",
    )  # fmt: skip
    assert_error(
        run(capsys, "calibrate", "--robot", "ur5", "--out", out),
        "give the measurements: --data TRAIN.csv (or --sockets DIR..., --dataset DIR)",
    )
    assert files(tmp_path) == []


def test_max_rotation_residual_is_in_degrees(tmp_path, capsys):
    csv = tmp_path / "d.csv"
    assert (
        main(["simulate", "--robot", "ur5", "--orientation", "--orientation-noise", "0.01",
              "--samples", "60", "--out", str(csv)])
        == 0
    )  # fmt: skip
    capsys.readouterr()
    res = tmp_path / "r.json"
    # about 1 deg RMS of orientation noise: above a 0.5 deg limit, below a 3 deg one (in
    # radians, 0.5 would be 29 deg and let the fit through); the geometry with orientations
    # (the selection may leave the orientations out, and their limit with them)
    code, _, err = run(capsys, "calibrate", "--robot", "ur5", "--data", csv, "--result", res,
                       "--max-rotation-residual", "0.5", "--model", "geometry")  # fmt: skip
    assert code == 4 and "0.5 deg" in err and not res.exists()
    code, _, err = run(capsys, "calibrate", "--robot", "ur5", "--data", csv, "--result", res,
                       "--max-rotation-residual", "3", "--quiet", "--model", "geometry")  # fmt: skip
    assert code == 0, err
    rms = json.loads(res.read_text(encoding="utf-8"))["train"]["orientation_rms"]
    assert math.radians(0.5) < rms < math.radians(3)


def test_urdf_needs_a_tip(tmp_path, capsys):
    assert_error(
        run(capsys, "calibrate", "--urdf", PLANAR, "--data", tmp_path / "d.csv", "--out",
            tmp_path / "o.urdf"),
        "--tip FRAME is required with --urdf",
    )  # fmt: skip
    assert files(tmp_path) == []


def test_exclude_rows_of_several_files_needs_rows(ur5_tool, tmp_path, capsys):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    text = ur5_tool["data"].read_text(encoding="utf-8")
    a.write_text(text, "utf-8")
    b.write_text(text, "utf-8")
    assert_error(
        run(capsys, "calibrate", "--robot", "ur5", "--tip", "wrist_3_link", "--data", a, b,
            "--exclude-rows", ",", "--out", tmp_path / "o.urdf"),
        "--exclude-rows: expected comma-separated rows, got ','; name each row FILE:LINE (e.g.",
    )  # fmt: skip
    assert files(tmp_path) == ["a.csv", "b.csv"]


def _dataset(folder: Path, **measurements: object) -> Path:
    folder.mkdir()
    (folder / "m.csv").write_text("q1,x,y,z\n0,1,0,0\n1,0.5,0.8,0\n0.5,0.9,0.5,0\n", "utf-8")
    dh_model_file(folder / "model.json")
    spec = {
        "format": "kalibrot-pin/dataset@1",
        "robot": {"dh": "model.json"},
        "measurements": {"train": "m.csv", **measurements},
    }
    (folder / "dataset.json").write_text(json.dumps(spec), "utf-8")
    return folder


def test_a_dataset_choice_is_not_made_twice(tmp_path, capsys):
    marked = _dataset(tmp_path / "marked", markers=[1])
    tested = _dataset(tmp_path / "tested", test="m.csv")
    res = tmp_path / "r.json"
    assert_error(
        run(capsys, "calibrate", "--dataset", marked, "--use-markers", "1", "--result", res),
        f"--use-markers: the dataset {marked} already selects markers [1]",
    )
    assert_error(
        run(capsys, "calibrate", "--dataset", tested, "--test", tested / "m.csv", "--result", res),
        f"--test: the dataset {tested} already has a test set",
    )
    assert not res.exists()


def test_load_robot_with_a_sensor_on_a_named_robot():
    from kalibrot_pin.cli._common import _load_robot

    args = get_argument_parser().parse_args(
        ["calibrate", "--robot", "tiago", "--sensor", TIAGO_CAMERA, "--data", "d.csv"]
    )
    robot = _load_robot(args)
    desc = load_robot_description("tiago")
    arm, head = dh_chains_from_urdf(
        desc.urdf_path, desc.default_tip, TIAGO_CAMERA, package_dirs=desc.package_dirs
    )
    assert robot.source == "robot:tiago" and robot.inputs == ()
    assert robot.chain.tip == desc.default_tip and robot.sensor_chain.tip == TIAGO_CAMERA
    assert robot.joint_names == arm.model.joint_names + head.model.joint_names
    assert "head_1_joint" in robot.joint_names and "arm_1_joint" in robot.joint_names
    np.testing.assert_array_equal(robot.sensor_chain.model.params, head.model.params)


# ------------------------------------------------------------------------------- evaluate
def test_evaluate_uses_the_calibrated_tool_link(ur5_tool, capsys):
    code, out, err = run(capsys, "evaluate", "--urdf", ur5_tool["cal"], "--result",
                         ur5_tool["result"], "--data", ur5_tool["data"], "--json")  # fmt: skip
    assert code == 0, err
    train = json.loads(ur5_tool["result"].read_text(encoding="utf-8"))["train"]["position_rms"]
    np.testing.assert_allclose(json.loads(out)["calibrated"]["position_rms"], train, rtol=1e-6)
    # the chain to wrist_3_link itself lacks the calibrated tool: not RESULT.json's model
    assert_error(
        run(capsys, "evaluate", "--urdf", ur5_tool["cal"], "--tip", "wrist_3_link", "--result",
            ur5_tool["result"], "--data", ur5_tool["data"]),
        "is neither the calibrated model of", "their tip poses differ by up to",
    )  # fmt: skip


def test_evaluate_refuses_a_robot_with_other_joints(ur5_tool, tmp_path, capsys):
    line = assert_error(
        run(capsys, "evaluate", "--urdf", PLANAR, "--tip", "tool", "--result",
            ur5_tool["result"], "--data", ur5_tool["data"]),
        "has joints ['joint_1', 'joint_2', 'joint_3'] but",
    )  # fmt: skip
    assert f"model.joint_names are {UR5_JOINTS}" in line
    text = Path(load_robot_description("ur5").urdf_path).read_text(encoding="utf-8")
    tag = '<joint name="wrist_3_joint" type="revolute">'
    assert text.count(tag) == 1
    other = tmp_path / "ur5_prismatic.urdf"
    other.write_text(text.replace(tag, tag.replace("revolute", "prismatic")), "utf-8")
    line = assert_error(
        run(capsys, "evaluate", "--urdf", other, "--result", ur5_tool["result"], "--data",
            ur5_tool["data"]),
        "has joint types", "model.joint_types are",
    )  # fmt: skip
    assert re.search(r"has joint types \[[^]]*'prismatic'\] but", line)


def test_evaluate_sensor_needs_a_calibrated_sensor(ur5_tool, capsys):
    assert_error(
        run(capsys, "evaluate", "--robot", "ur5", "--sensor", "forearm_link", "--result",
            ur5_tool["result"], "--data", ur5_tool["data"]),
        f"--sensor forearm_link: {ur5_tool['result']} calibrated no sensor on the robot (no "
        "robot.sensor); leave --sensor out",
    )  # fmt: skip


# ----------------------------------------------------------------------------------- view
def test_view_uses_the_calibrated_tool_link(ur5_tool, tmp_path, capsys):
    # --calibrated is checked against RESULT.json's model: it passes only through the chain
    # to wrist_3_link_calibrated (the chain to wrist_3_link is refused by evaluate above)
    page = tmp_path / "v.html"
    code, out, err = run(capsys, "view", "--robot", "ur5", "--result", ur5_tool["result"],
                         "--calibrated", ur5_tool["cal"], "--html", page, "--cylinders")  # fmt: skip
    assert code == 0, err
    assert page.is_file() and f"wrote {page}" in out


def test_view_checks_the_robot_and_data_against_the_result(ur5_tool, tmp_path, capsys):
    page = tmp_path / "v.html"
    line = assert_error(
        run(capsys, "view", "--urdf", PLANAR, "--tip", "tool", "--result", ur5_tool["result"],
            "--html", page),
        "the robot's joints ['joint_1', 'joint_2', 'joint_3'] are not those of",
    )  # fmt: skip
    assert f"model.joint_names are {UR5_JOINTS}" in line
    data = read_measurements(ur5_tool["data"], joint_names=UR5_JOINTS)
    two = tmp_path / "two.csv"
    points = np.concatenate([data.points, data.points + 0.01], axis=1)
    write_measurements(two, MeasurementSet(data.q, UR5_JOINTS, points))
    assert_error(
        run(capsys, "view", "--robot", "ur5", "--result", ur5_tool["result"], "--data", two,
            "--html", page),
        f"--data {two} has 2 markers but --result {ur5_tool['result']} has 1 (choose them "
        "with --use-markers)",
    )  # fmt: skip
    assert not page.exists()


def test_view_calibrated_dh_model_needs_a_tip(tmp_path, capsys):
    model = dh_model_file(tmp_path / "model.json")
    assert_error(
        run(capsys, "view", "--dh", model, "--calibrated", PLANAR, "--html", tmp_path / "v.html"),
        "--tip FRAME is required with --calibrated",
    )
    assert files(tmp_path) == ["model.json"]


def test_view_without_result_draws_the_points_in_the_sensor_frame(ur5_tool, tmp_path, capsys):
    page = tmp_path / "v.html"
    code, out, err = run(capsys, "view", "--robot", "ur5", "--tip", "wrist_3_link", "--data",
                         ur5_tool["data"], "--html", page, "--cylinders")  # fmt: skip
    assert code == 0, err
    assert (
        f"kalibrot-pin: warning: {ur5_tool['data']}: the measured points are drawn in the "
        "sensor's frame, not the robot's; give --result RESULT.json to place them on the robot"
    ) in err
    assert page.is_file() and f"wrote {page}" in out


def test_view_of_a_tree_needs_its_urdf_and_no_calibrated(tiago_tree, tmp_path, capsys):
    page = tmp_path / "v.html"
    assert_error(
        run(capsys, "view", "--dh", tmp_path / "m.json", "--result", tiago_tree, "--html", page),
        f"--result {tiago_tree} calibrates several chains: give the robot's URDF (--urdf FILE "
        "or --robot NAME) to draw them",
    )  # fmt: skip
    assert_error(
        run(capsys, "view", "--urdf", TIAGO_URDF, "--result", tiago_tree, "--calibrated",
            TIAGO_URDF, "--html", page),
        f"--result {tiago_tree} calibrates several chains: the calibrated robot is rebuilt "
        "from it; drop --calibrated",
    )  # fmt: skip
    assert not page.exists()


# ------------------------------------------------------------------------------- datasets
def test_datasets_listing_errors(tmp_path, capsys):
    assert_error(
        run(capsys, "datasets", tmp_path),
        f"{tmp_path}: no dataset folder (no dataset.json) found",
    )
    # the older form is datasets generate NAME FOLDER: argparse names the missing FOLDER
    assert_error(
        run(capsys, "datasets", "--generate", "paper-3r"),
        "datasets generate: the following arguments are required: FOLDER",
    )
    assert files(tmp_path) == []


def test_datasets_listing_shows_the_test_set_and_the_warnings(tmp_path, capsys):
    folder = _dataset(tmp_path / "twice", test="m.csv")
    # marker 2 a copy of marker 1 in every row: counted twice, a warning
    (folder / "m.csv").write_text(
        "q1,x1,y1,z1,x2,y2,z2\n0,1,0,0,1,0,0\n1,0.5,0.8,0,0.5,0.8,0\n0.5,0.9,0.5,0,0.9,0.5,0\n",
        "utf-8",
    )
    code, out, err = run(capsys, "datasets", tmp_path)
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].startswith("ok twice: ") and lines[0].endswith(
        "1 joints; 3 samples, 2 marker(s); test 3 samples"
    )
    warned = [s for s in lines if s.startswith("   warning: ")]
    assert len(warned) == 2 and all("markers 1 = 2 are identical in every row" in s for s in warned)


# ----------------------------------------------------------------------------------- plan
def test_plan_options_of_other_measurements_are_refused(tmp_path, capsys):
    out = tmp_path / "p.csv"
    assert_error(
        run(capsys, "plan", "--robot", "ur5", "--count", 5, "--out", out, "--plane", "0,0,1,0.1"),
        "--plane applies to --measure plane only",
    )
    assert_error(
        run(capsys, "plan", "--robot", "ur5", "--count", 5, "--out", out, "--measure",
            "fixed-points", "--socket-positions", ";"),
        "--socket-positions: expected X,Y,Z[;X,Y,Z...] [m], got ';'",
    )  # fmt: skip
    assert files(tmp_path) == []


def test_plan_against_a_plane(tmp_path, capsys):
    out, res = tmp_path / "p.csv", tmp_path / "p.json"
    code, stdout, err = run(capsys, "plan", "--robot", "ur5", "--measure", "plane", "--plane",
                            "0,0,1,0.1", "--count", 30, "--pool", 300, "--out", out, "--result",
                            res)  # fmt: skip
    assert code == 0, err
    data = read_measurements(out, joint_names=UR5_JOINTS)
    assert data.n_samples == 30 and set(data.labels) == {"plane"}
    plan = json.loads(res.read_text(encoding="utf-8"))
    model_mm = plan["predicted_model_rms"] * 1e3
    assert (
        f"predicted error of the calibrated model over the working volume: {model_mm:.4g} mm "
        "(after the rigid motion"
    ) in stdout
    # the contacts lie on the plane n . p = 0.1 (predicted with the nominal robot)
    chain = load_robot_chain("ur5")
    tips = forward_kinematics(chain.model, data.q)
    p = np.einsum("mij,j->mi", tips.rotations, np.asarray(DEFAULT_MARKER)) + tips.positions
    np.testing.assert_allclose(p[:, 2], 0.1, atol=1e-6)


def test_plan_of_poses_predicts_the_orientation(tmp_path, capsys):
    out, res = tmp_path / "p.csv", tmp_path / "p.json"
    code, stdout, err = run(capsys, "plan", "--robot", "ur5", "--measure", "pose", "--count", 12,
                            "--pool", 300, "--out", out, "--result", res)  # fmt: skip
    assert code == 0, err
    rms = json.loads(res.read_text(encoding="utf-8"))["predicted_orientation_rms"]
    assert rms > 0
    assert f"predicted held-out orientation RMS: {math.degrees(rms):.4g} deg" in stdout


# ------------------------------------------------------------------------------- simulate
def test_simulate_paper_protocol_on_the_joint_limits(tmp_path, capsys):
    out = tmp_path / "s.csv"
    code, _, err = run(capsys, "simulate", "--robot", "ur5", "--protocol", "paper", "--noise", 0,
                       "--out", out)  # fmt: skip
    assert code == 0, err
    limits = load_robot_chain("ur5").model.joint_limits
    assert np.all(np.isfinite(limits))
    q = read_measurements(out, joint_names=UR5_JOINTS).q
    np.testing.assert_allclose(q, paper_configurations(limits[:, 0], limits[:, 1]), atol=1e-12)


def test_simulate_paper_protocol_without_limits_and_the_true_dh_model(tmp_path, capsys):
    model = dh_model_file(tmp_path / "model.json")
    out, true = tmp_path / "s.csv", tmp_path / "true.json"
    code, stdout, err = run(capsys, "simulate", "--dh", model, "--protocol", "paper", "--perturb",
                            "--noise", 0, "--out", out, "--true-out", true)  # fmt: skip
    assert code == 0, err
    assert f"wrote {true} (the simulated true robot)" in stdout
    data = read_measurements(out, joint_names=["q1"])
    np.testing.assert_allclose(data.q, paper_configurations([-np.pi], [np.pi]), atol=1e-12)
    nominal, truth = read_dh_model(model).model, read_dh_model(true).model
    assert np.abs(truth.params - nominal.params).max() > 1e-5  # the perturbed robot
    tips = forward_kinematics(truth, data.q)
    np.testing.assert_allclose(data.points[:, 0], tips.positions, atol=1e-9)

"""A sensor on the robot itself: a head camera watching a board in the hand (two branches).

The prediction runs from the camera up to the common ancestor of the two branches and down
to the hand, ``p = inv(FK_sensor(q)) · FK_tip(q) · m``. The oracle is Pinocchio on a URDF:
the simulated robot is a perturbed TIAGo URDF, its measurements come from Pinocchio's
frame placements, and the calibrated URDF written by the command line must predict held-out
measurements the same way. The real case is FIGAROH's TIAGo eye-hand file (tests/data,
Apache-2.0).
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pinocchio as pin
import pytest
from conftest import FIGAROH

from kalibrot_pin.cli import main
from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.data.csv import read_measurements, write_measurements
from kalibrot_pin.exceptions import FrameNotFound, URDFError
from kalibrot_pin.geometry import exp3, transform
from kalibrot_pin.model import SENSOR_CHAIN, KinematicTree
from kalibrot_pin.problem import CalibrationProblem, ProblemOptions
from kalibrot_pin.urdf import calibrated_urdf_text, dh_chains_from_urdf

URDF = FIGAROH / "tiago_hey5.urdf"
DATA = FIGAROH / "tiago_eye_hand_palhey5_401.csv"
TIP, CAMERA = "hand_tool_link", "xtion_rgb_optical_frame"
POSITION_NOISE = 0.5e-3  # [m] per coordinate
ANGLE_NOISE = math.radians(0.1)


@pytest.fixture(scope="module")
def chains():
    return dh_chains_from_urdf(URDF, TIP, CAMERA)


def _joints(chains) -> list[str]:
    arm, head = chains
    return list(arm.model.joint_names) + list(head.model.joint_names)


def _random_q(chains, M: int, rng: np.random.Generator) -> np.ndarray:
    arm, head = chains
    limits = np.vstack([arm.model.joint_limits, head.model.joint_limits])
    lo = np.maximum(limits[:, 0], -2.0)
    hi = np.minimum(limits[:, 1], 2.0)
    return rng.uniform(lo + 0.05, hi - 0.05, (M, lo.size))


def _pinocchio_poses(urdf_text: str, joints: list[str], q: np.ndarray) -> np.ndarray:
    """``inv(oMf[camera]) · oMf[marker_1]`` (M, 4, 4) by Pinocchio, joints off both at zero."""
    model = pin.buildModelFromXML(urdf_text)
    data = model.createData()
    cam, board = model.getFrameId(CAMERA), model.getFrameId("marker_1")
    idx = [model.joints[model.getJointId(j)].idx_q for j in joints]
    out = np.empty((q.shape[0], 4, 4))
    for m in range(q.shape[0]):  # the oracle, one configuration at a time
        x = pin.neutral(model)
        x[idx] = q[m]
        pin.framesForwardKinematics(model, data, x)
        out[m] = (data.oMf[cam].inverse() * data.oMf[board]).homogeneous
    return out


def _perturbed(model, rng, length: float, angle: float, base: bool = False):
    params = model.params.copy()
    units = np.tile([0, 1, 0, 1], (model.n_joints, 1)).astype(bool)  # d, theta, a, alpha
    units[np.asarray(model.hayati), 0] = True  # beta replaces d on Hayati links
    params += np.where(
        units, rng.normal(0, angle, params.shape), rng.normal(0, length, params.shape)
    )
    out = model.replace(params=params)
    if base:
        T = transform(exp3(rng.normal(0, angle, 3)), rng.normal(0, length, 3))
        out = out.replace(base=model.base @ T)
    return out


def _true_robot(chains, rng):
    """A TIAGo whose arm, arm mount, head and camera mount are all off by mm and mrad."""
    arm, head = chains
    true_arm = _perturbed(arm.model, rng, 2e-3, 4e-3, base=True)
    true_head = _perturbed(head.model, rng, 2e-3, 4e-3)
    mount = transform(exp3(rng.normal(0, 0.01, 3)), rng.normal(0, 5e-3, 3))
    true_head = true_head.replace(tool=head.model.tool @ mount)
    board = transform(exp3([0.3, -0.2, 0.1]), [0.05, 0.02, 0.12])
    return calibrated_urdf_text(arm, true_arm, markers=[board], others=[(head, true_head)])


def _measure(text, chains, q, rng) -> MeasurementSet:
    T = _pinocchio_poses(text, _joints(chains), q)
    pts = T[:, None, :3, 3] + rng.normal(0, POSITION_NOISE, (q.shape[0], 1, 3))
    rot = np.array([R @ exp3(rng.normal(0, ANGLE_NOISE, 3)) for R in T[:, :3, :3]])
    return MeasurementSet(q, _joints(chains), pts, rotations=rot)


@pytest.fixture(scope="module")
def simulated(chains, tmp_path_factory):
    rng = np.random.default_rng(17)
    text = _true_robot(chains, rng)
    folder = tmp_path_factory.mktemp("head_camera")
    (folder / "true.urdf").write_text(text)
    for name, M in (("train", 300), ("test", 150)):
        data = _measure(text, chains, _random_q(chains, M, rng), rng)
        write_measurements(folder / f"{name}.csv", data, orientation_format="rpy")
    return folder


def test_the_head_camera_jacobian_is_exact_against_central_differences(chains):
    arm, head = chains
    rng = np.random.default_rng(3)
    q = _random_q(chains, 12, rng)
    pts = rng.normal(size=(12, 1, 3))
    rot = np.array([exp3(rng.normal(size=3)) for _ in range(12)])
    for orientation in ("log", "quaternion"):
        data = MeasurementSet(q, _joints(chains), pts, rotations=rot)
        pb = CalibrationProblem.for_data(
            KinematicTree(arm.model, sensor_chain=head.model),
            data,
            ProblemOptions(orientation=orientation),
        )
        obs = pb.observations(data)
        state = pb.initial.retract(rng.normal(0, 0.02, pb.layout.size))
        J = pb.jacobian(state, obs)
        N, h = pb.layout.size, 1e-6
        fd = np.empty_like(J)
        for c in range(N):
            d = np.zeros(N)
            d[c] = h
            fd[:, :, c] = (
                pb.residuals(state.retract(-d), obs) - pb.residuals(state.retract(d), obs)
            ) / (2 * h)
        np.testing.assert_allclose(J, fd, atol=2e-7)
        # the tip chain, the sensor chain and the mount all move the prediction
        for block in ("dh", "base", "dh:sensor", "tool:sensor"):
            sl = pb.layout.slices[block]
            assert np.abs(J[:, :, sl]).max() > 1e-3, block


def test_a_simulated_head_camera_reaches_the_noise_floor_and_pinocchio_agrees(
    chains, simulated, tmp_path, capsys
):
    out, result = tmp_path / "calibrated.urdf", tmp_path / "RESULT.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main([
            "calibrate", "--urdf", str(URDF), "--tip", TIP, "--sensor", CAMERA,
            "--data", str(simulated / "train.csv"), "--test", str(simulated / "test.csv"),
            "--out", str(out), "--result", str(result), "--quiet",
        ])  # fmt: skip
    assert code == 0
    r = json.loads(result.read_text())
    floor = math.sqrt(3) * POSITION_NOISE  # 3-D RMS of the noise itself
    held = r["test"]["position_rms"]
    assert held < 1.15 * floor, (held, floor)
    assert r["measurement_frame"] == {"xyz": [0.0, 0.0, 0.0], "quat_xyzw": [0.0, 0.0, 0.0, 1.0]}
    estimated = {p["name"] for p in r["parameters"] if p["estimated"]}
    assert {f"mount_{a}" for a in ("x", "y", "z", "rx", "ry", "rz")} <= estimated
    assert {"sensor_a1", "sensor_alpha1", "base_rz"} <= estimated  # pan-tilt axes, arm mount
    # `evaluate` rebuilds both chains from RESULT.json and finds the same held-out error
    capsys.readouterr()
    assert (
        main(["evaluate", "--result", str(result), "--data", str(simulated / "test.csv"), "--json"])
        == 0
    )
    again = json.loads(capsys.readouterr().out)["calibrated"]
    np.testing.assert_allclose(again["position_rms"], held, rtol=1e-9)
    assert set(r["chains"]) == {"sensor"}
    # the README's formula with the sensor link: Pinocchio on the calibrated URDF
    test = read_measurements(simulated / "test.csv", joint_names=_joints(chains))
    T = _pinocchio_poses(out.read_text(), _joints(chains), test.q)
    err = T[:, :3, 3] - test.points[:, 0]
    rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    np.testing.assert_allclose(rms, held, rtol=1e-6)
    truth = _pinocchio_poses((simulated / "true.urdf").read_text(), _joints(chains), test.q)
    model_error = np.sqrt(np.mean(np.sum((T[:, :3, 3] - truth[:, :3, 3]) ** 2, axis=1)))
    assert model_error < 0.5 * floor  # the calibrated robot, not only its fit to the noise


def test_the_nominal_robot_is_far_from_the_simulated_one(chains, simulated):
    test = read_measurements(simulated / "test.csv", joint_names=_joints(chains))
    arm, head = chains
    T = _pinocchio_poses(
        calibrated_urdf_text(arm, arm.model, markers=[np.eye(4)], others=[(head, head.model)]),
        _joints(chains),
        test.q,
    )
    # without calibration the board is centimetres off: the test above is not trivial
    spread = np.linalg.norm(T[:, :3, 3] - test.points[:, 0], axis=1)
    assert np.median(spread) > 0.05


def test_tiago_eye_hand_five_fold_through_the_command_line(tmp_path):
    result = tmp_path / "RESULT.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main([
            "calibrate", "--urdf", str(URDF), "--tip", TIP, "--sensor", CAMERA,
            "--data", str(DATA), "--kfold", "5", "--result", str(result), "--quiet",
        ])  # fmt: skip
    assert code == 0
    r = json.loads(result.read_text())
    cv = r["kfold"]
    assert cv["position_rms"] <= 12.3e-3  # FIGAROH 1.0.2's camera-on-head model: 12.3 mm
    # by default the model is chosen by cross-validation (issue 22): at or below 11.4 mm
    assert cv["position_rms"] <= 11.4e-3
    assert r["selection"]["chosen"] == "geometry, positions only"
    assert cv["reference"]["position_rms"] > 20e-3  # the nominal robot: about 25 mm
    estimated = {p["name"] for p in r["parameters"] if p["estimated"]}
    assert {f"mount_{a}" for a in ("x", "y", "z", "rx", "ry", "rz")} <= estimated
    # the head's zero offsets are a rotation of the camera mount (head_2) and of the arm's
    # mount about the pan axis (head_1): not identifiable from this data, and the base
    # parameters say with what they combine
    assert {"sensor_theta1", "sensor_theta2"} <= set(r["unidentifiable"])
    combos = r["base_parameters"]
    assert any(c.startswith("base_rz ") and "sensor_theta1" in c for c in combos), combos
    assert any(c.startswith("mount_rx ") and "sensor_theta2" in c for c in combos), combos


def test_an_absent_joint_of_a_branch_is_held_at_zero_and_named(chains, simulated, tmp_path):
    lines = (simulated / "train.csv").read_text().splitlines()
    header = lines[0].split(",")
    k = header.index("head_2_joint")
    cut = [",".join(c for i, c in enumerate(line.split(",")) if i != k) for line in lines]
    path = tmp_path / "no_tilt.csv"
    path.write_text("\n".join(cut) + "\n")
    with pytest.warns(UserWarning, match=r"\['head_2_joint'\] missing; held at zero"):
        data = read_measurements(path, joint_names=_joints(chains), optional_joints=_joints(chains))
    assert np.all(data.q[:, -1] == 0.0)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--dh", "model.json", "--sensor", CAMERA], "--sensor LINK needs the robot's URDF"),
        (["--urdf", str(URDF), "--tip", TIP, "--sensor", "no_such_link"], "no_such_link"),
        (["--urdf", str(URDF), "--tip", "arm_7_link", "--sensor", TIP], "is below"),
    ],
)
def test_bad_sensor_options_are_one_clear_error(argv, message, tmp_path, capsys):
    (tmp_path / "model.json").write_text("{}")
    argv = [str(tmp_path / a) if a == "model.json" else a for a in argv]
    code = main(["calibrate", *argv, "--data", str(DATA), "--result", str(tmp_path / "r.json")])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err


def test_the_tip_not_below_the_base_names_the_sensor_option():
    with pytest.raises(URDFError, match="--sensor xtion_rgb_optical_frame"):
        from kalibrot_pin.urdf import dh_from_urdf

        dh_from_urdf(URDF, TIP, CAMERA)
    with pytest.raises(FrameNotFound):
        dh_chains_from_urdf(URDF, TIP, "xtion")
    assert SENSOR_CHAIN == "sensor"


def test_a_sensor_frame_off_by_quarter_turns_is_found_by_the_registration(tmp_path):
    """``xtion_rgb_frame`` is the optical frame turned by 90 deg twice: the mount absorbs it."""
    out = {}
    for link in (CAMERA, "xtion_rgb_frame"):
        result = tmp_path / f"{link}.json"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            code = main([
                "calibrate", "--urdf", str(URDF), "--tip", TIP, "--sensor", link,
                "--data", str(DATA), "--result", str(result), "--quiet",
            ])  # fmt: skip
        assert code == 0
        out[link] = json.loads(result.read_text())["train"]["position_rms"]
    np.testing.assert_allclose(out["xtion_rgb_frame"], out[CAMERA], rtol=1e-6)
    assert out[CAMERA] < 12e-3


def test_the_3d_view_moves_the_camera_frame_and_draws_both_branches(chains):
    """The measured points go through the camera's frame at each configuration."""
    from test_viewer import _segments, _sphere_centres, _track

    from kalibrot_pin.model import forward_kinematics
    from kalibrot_pin.solvers import calibrate
    from kalibrot_pin.viewer import DHTree, calibration_scene, urdf_scene_robots

    arm, head = chains
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data = read_measurements(DATA, joint_names=_joints(chains))
        result = calibrate(KinematicTree(arm.model, sensor_chain=head.model), data)
        head_cal = result.state.chain_model(SENSOR_CHAIN)
        nominal, calibrated = urdf_scene_robots(arm, result.model, others=[(head, head_cal)])
    assert isinstance(calibrated, DHTree)  # no meshes in tests/data: cylinders, both chains
    sub = data.subset(np.arange(30))
    scene = calibration_scene(nominal, calibrated, result, sub, center_view=False)
    cam = _track(scene, "/meshcat/measurements/frame")
    np.testing.assert_allclose(
        cam, forward_kinematics(head_cal, sub.q[:, 7:]).transforms(), atol=1e-6
    )
    measured = _sphere_centres(scene, "measured", 30)
    expected = np.einsum("mij,mj->mi", cam[:, :3, :3], sub.points[:, 0]) + cam[:, :3, 3]
    np.testing.assert_allclose(measured, expected, atol=1e-5)
    # the error segments are the residuals of the result, in metres
    seg = _segments(scene)
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    np.testing.assert_allclose(
        lengths, np.linalg.norm(result.residuals(sub)[:, :3], axis=1), atol=1e-5
    )
    # the head's cylinders move with the head joints: its tool is the camera
    tool = _track(scene, "/meshcat/calibrated/xtion_rgb_optical_frame/frames/tool")
    np.testing.assert_allclose(tool[:, :3, 3], cam[:, :3, 3], atol=1e-6)


def test_the_report_lists_the_head_joints_the_export_changes(tmp_path):
    """The report's URDF table has the sensor chain's joints (head_2, the camera mount),
    with the numbers ``diff`` reads from the exported file."""
    import re

    from kalibrot_pin.urdf import urdf_origin_changes

    out, report = tmp_path / "cal.urdf", tmp_path / "report"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main([
            "calibrate", "--urdf", str(URDF), "--tip", TIP, "--sensor", CAMERA,
            "--data", str(DATA), "--out", str(out), "--report", str(report), "--quiet",
        ])  # fmt: skip
    assert code == 0
    table = re.search(
        r'<table class="urdf-changes">(.*?)</table>', (report / "index.html").read_text(), re.S
    ).group(1)
    rows = [
        re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", r, re.S)
        for r in re.findall(r"<tr[^>]*>(.*?)</tr>", table, re.S)
    ][1:]
    changes = {c.joint: c for c in urdf_origin_changes(URDF, out) if c.joint != "marker_1_joint"}
    shown = {r[0]: r for r in rows if not r[0].startswith("marker_")}
    assert set(shown) == set(changes)
    assert {"head_2_joint", "xtion_rgb_optical_joint"} <= set(shown)  # the sensor branch
    for name in ("head_2_joint", "xtion_rgb_optical_joint"):
        dx, std = (float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", shown[name][1]))
        assert dx == pytest.approx(changes[name].translation[0] * 1e3, abs=std)
        assert 0 < std < 5.0  # mm: the mount and the head are estimated, with their std


@pytest.mark.parametrize("command", ["dh", "simulate", "plan"])
def test_commands_of_one_chain_refuse_a_sensor_or_several_tips(command, tmp_path, capsys):
    """dh, simulate and plan work on one chain: --sensor and --tip A,B are refused, not
    silently dropped (they planned and simulated the arm alone)."""
    out = ["--out", str(tmp_path / "x.csv")] if command != "dh" else []
    extra = ["--count", "40"] if command == "plan" else []
    base = [command, "--urdf", str(URDF), *out, *extra]
    assert main([*base, "--tip", TIP, "--sensor", CAMERA]) == 2
    assert "unrecognized arguments: --sensor" in capsys.readouterr().err
    assert main([*base, "--tip", f"{TIP},{CAMERA}"]) == 2
    assert "this command takes one tip" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


def test_view_result_of_the_head_camera_puts_the_points_through_the_moving_camera(chains, tmp_path):
    """`view --result` of a tree: the measured points go through the calibrated camera
    frame of each configuration (Pinocchio on the exported URDF), next to the predictions."""
    from test_cli_view import _centres, _commands

    cal, result, page = tmp_path / "cal.urdf", tmp_path / "R.json", tmp_path / "view.html"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main([
            "calibrate", "--urdf", str(URDF), "--tip", TIP, "--sensor", CAMERA,
            "--data", str(DATA), "--out", str(cal), "--result", str(result), "--quiet",
        ]) == 0  # fmt: skip
        # the sensor link and the tip come from RESULT.json
        code = main(["view", "--urdf", str(URDF), "--result", str(result), "--data", str(DATA),
                     "--html", str(page)])  # fmt: skip
        data = read_measurements(DATA, joint_names=_joints(chains))
    assert code == 0
    M = data.n_samples
    model = pin.buildModelFromXML(cal.read_text())
    pdata = model.createData()
    cam_f, marker_f = model.getFrameId(CAMERA), model.getFrameId("marker_1")
    idx = [model.joints[model.getJointId(j)].idx_q for j in data.joint_names]
    measured, predicted = np.empty((M, 3)), np.empty((M, 3))
    for m in range(M):
        x = pin.neutral(model)
        x[idx] = data.q[m]
        pin.framesForwardKinematics(model, pdata, x)
        measured[m] = pdata.oMf[cam_f].act(data.points[m, 0])
        predicted[m] = pdata.oMf[marker_f].translation
    cmds = _commands(page)
    np.testing.assert_allclose(_centres(cmds, "measured", M), measured, atol=2e-5)
    np.testing.assert_allclose(_centres(cmds, "predicted", M), predicted, atol=2e-5)
    rms = np.sqrt(np.mean(np.sum((measured - predicted) ** 2, axis=1)))
    train = json.loads(result.read_text())["train"]["position_rms"]
    assert rms == pytest.approx(train, rel=1e-6)  # the drawn errors are the fit's residuals

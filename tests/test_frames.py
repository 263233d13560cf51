"""One meaning of the measurement frame: the pose of the URDF ROOT in the sensor frame.

For every robot of example-robot-data, a campaign is simulated with Pinocchio on the URDF
FILE (an oracle independent of the DH code: ``buildModelFromUrdf``, fixed base, joints off
the chain at their neutral value) with a known sensor pose ``S = T_sensor_root`` and
marker; it is calibrated through the library and through the command line, and
``measurement_frame @ oMf(tip) @ marker`` must reproduce the measurements with the
nominal URDF, with the calibrated URDF file, from the library's result and from
RESULT.json. A library ``to_dict()`` file fed to ``kalibrot-pin evaluate`` must give the
numbers of the command line's RESULT.json. Before, the library's frame was the pose of the
chain's BASE LINK (643 mm off for the Kinova, whose root ``base`` is turned 90 deg).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from kalibrot_pin.cli import main
from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.data.csv import write_measurements
from kalibrot_pin.geometry import exp3, inverse, pose_from_xyz_quat, transform
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.solvers import SolverOptions, calibrate
from kalibrot_pin.urdf import (
    available_robots,
    calibrated_urdf_text,
    dh_from_urdf,
    load_robot_chain,
    load_robot_description,
)

ROBOTS = available_robots()
NOISE = 1e-5  # m, per coordinate
SENSOR = transform(exp3(np.array([0.3, -0.5, 0.9])), np.array([1.1, -0.4, 0.35]))  # T_sensor_root
MARKER = np.array([0.01, -0.02, 0.06])  # in the tip frame [m]


def pin_tip_poses(model, tip: str, names, q: np.ndarray, q_extra: dict | None = None):
    """Pinocchio ``oMf[tip]`` (M, 4, 4): chain joints from ``q``, the others neutral."""
    import pinocchio as pin

    data = model.createData()
    fid = model.getFrameId(tip, pin.FrameType.BODY)
    assert fid < len(model.frames), tip
    out = np.empty((q.shape[0], 4, 4))
    for m in range(q.shape[0]):
        Q = pin.neutral(model)
        values = dict(zip(names, q[m], strict=True), **(q_extra or {}))
        for name, v in values.items():
            j = model.joints[model.getJointId(name)]
            if j.nq == 2:  # continuous
                Q[j.idx_q : j.idx_q + 2] = np.cos(v), np.sin(v)
            else:
                Q[j.idx_q] = v
        pin.framesForwardKinematics(model, data, Q)
        out[m] = data.oMf[fid].homogeneous
    return out


def configurations(chain, m: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lim = np.where(np.isfinite(chain.model.joint_limits), chain.model.joint_limits, np.pi)
    lim[:, 0] = np.where(np.isfinite(chain.model.joint_limits[:, 0]), lim[:, 0], -np.pi)
    return rng.uniform(lim[:, 0], lim[:, 1], (m, chain.n_joints))


def predict(frame: np.ndarray, T_tip: np.ndarray, marker: np.ndarray) -> np.ndarray:
    """``frame @ T_tip @ marker`` (M, 3)."""
    return (frame @ T_tip @ np.r_[marker, 1.0])[:, :3]


def simulate(robot: str, m: int, seed: int, base: str | None = None):
    """Measurements of Pinocchio on the URDF file, sensor SENSOR, marker MARKER."""
    import pinocchio as pin

    chain = load_robot_chain(robot, base=base)
    desc = load_robot_description(robot)
    pm = pin.buildModelFromUrdf(str(desc.urdf_path))
    q = configurations(chain, m, seed)
    T = pin_tip_poses(pm, chain.tip_link, chain.joint_names, q)
    rng = np.random.default_rng(seed + 1)
    points = predict(SENSOR, T, MARKER) + rng.normal(0.0, NOISE, (m, 3))
    data = MeasurementSet(q=q, joint_names=chain.joint_names, points=points[:, None, :])
    return chain, pm, data


# ------------------------------------------------------------------ the DH world frame
@pytest.mark.parametrize("robot", ROBOTS)
def test_dh_world_frame_is_the_urdf_root_for_every_robot(robot: str) -> None:
    """forward_kinematics(chain.model) is Pinocchio's oMf[tip] on the URDF file, also with
    a free-flyer root joint at the identity (how Pinocchio users load talos or tiago)."""
    import pinocchio as pin

    chain = load_robot_chain(robot)
    path = str(load_robot_description(robot).urdf_path)
    q = configurations(chain, 6, seed=len(robot))
    T_dh = forward_kinematics(chain.model, q).transforms()
    fixed = pin.buildModelFromUrdf(path)
    np.testing.assert_allclose(T_dh, pin_tip_poses(fixed, chain.tip_link, chain.joint_names, q),
                               atol=1e-12)  # fmt: skip
    flyer = pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer())
    np.testing.assert_allclose(T_dh, pin_tip_poses(flyer, chain.tip_link, chain.joint_names, q),
                               atol=1e-12)  # fmt: skip
    # the named frames: the root (at Pinocchio's origin), and the base link in it
    data = fixed.createData()
    pin.framesForwardKinematics(fixed, data, pin.neutral(fixed))
    root = fixed.getFrameId(chain.root_link, pin.FrameType.BODY)
    np.testing.assert_allclose(data.oMf[root].homogeneous, np.eye(4), atol=1e-15)
    np.testing.assert_allclose(
        chain.base_link_pose, data.oMf[chain.base_frame_id].homogeneous, atol=1e-12
    )


def test_kinova_root_is_not_its_base_link() -> None:
    """The case of issue 12: root ``base`` turned 90 deg about z from ``j2s6s200_link_base``."""
    chain = load_robot_chain("kinova")
    assert (chain.root_link, chain.base_link) == ("base", "j2s6s200_link_base")
    assert abs(chain.base_link_pose[0, 1] + 1.0) < 1e-9  # Rz(90 deg)


def test_base_below_moving_joints_takes_them_at_zero() -> None:
    """--base below moving joints: the DH world is still the root, the joints above at 0."""
    import pinocchio as pin

    chain = load_robot_chain("tiago", base="torso_lift_link")  # torso_lift_joint above
    assert "torso_lift_joint" not in chain.joint_names
    pm = pin.buildModelFromUrdf(str(load_robot_description("tiago").urdf_path))
    q = configurations(chain, 5, seed=2)
    T_dh = forward_kinematics(chain.model, q).transforms()
    at_zero = pin_tip_poses(pm, chain.tip_link, chain.joint_names, q)
    np.testing.assert_allclose(T_dh, at_zero, atol=1e-12)
    raised = pin_tip_poses(pm, chain.tip_link, chain.joint_names, q, {"torso_lift_joint": 0.2})
    assert np.abs(raised[:, 2, 3] - at_zero[:, 2, 3] - 0.2).max() < 1e-12  # a lift along z
    # a talos arm from torso_2_link: two revolute torso joints at zero
    sub = load_robot_chain("talos", base="torso_2_link")
    pm = pin.buildModelFromUrdf(str(load_robot_description("talos").urdf_path))
    q = configurations(sub, 5, seed=3)
    np.testing.assert_allclose(
        forward_kinematics(sub.model, q).transforms(),
        pin_tip_poses(pm, sub.tip_link, sub.joint_names, q),
        atol=1e-12,
    )


FLOATING = """<?xml version="1.0"?>
<robot name="flyer">
  <link name="world"/><link name="pelvis"/><link name="l1"/><link name="l2"/><link name="hand"/>
  <joint name="root_joint" type="floating"><parent link="world"/><child link="pelvis"/>
    <origin xyz="0.1 -0.2 0.9" rpy="0.1 0.2 0.3"/></joint>
  <joint name="j1" type="revolute"><parent link="pelvis"/><child link="l1"/>
    <origin xyz="0 0.1 0.2" rpy="0 0 0.4"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.3 0 0" rpy="1.2 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="hand_joint" type="fixed"><parent link="l2"/><child link="hand"/>
    <origin xyz="0.2 0.05 0" rpy="0 0.3 0"/></joint>
</robot>
"""


def test_floating_root_joint_is_at_the_identity() -> None:
    """A URDF with a floating root joint: the chain starts below it (by default), the DH
    world is the root ``world`` with the free-flyer at Pinocchio's neutral (identity)."""
    import pinocchio as pin

    chain = dh_from_urdf(FLOATING, "hand")
    assert (chain.root_link, chain.base_link, chain.joint_names) == (
        "world",
        "pelvis",
        ("j1", "j2"),
    )
    pm = pin.buildModelFromXML(FLOATING)
    assert pm.nq == 7 + 2  # Pinocchio made the floating joint a free-flyer
    q = configurations(chain, 6, seed=4)
    np.testing.assert_allclose(
        forward_kinematics(chain.model, q).transforms(),
        pin_tip_poses(pm, "hand", chain.joint_names, q),
        atol=1e-12,
    )
    assert dh_from_urdf(FLOATING, "hand", "pelvis").model.base == pytest.approx(chain.model.base)


@pytest.mark.parametrize("robot", ["kinova", "ur5"])
def test_exported_measurement_frame_link_is_the_root_pose(robot: str) -> None:
    """calibrated_urdf_text(measurement_frame=T_sensor_root): Pinocchio on the text gives
    oMf[marker] = T_sensor_root @ FK(calibrated) @ marker, the first joint placed once."""
    import pinocchio as pin

    chain = load_robot_chain(robot)
    rng = np.random.default_rng(7)
    cal = chain.model.with_vector(chain.model.vector + rng.normal(0, 1e-3, chain.model.n_params))
    text = calibrated_urdf_text(chain, cal, measurement_frame=SENSOR, markers=[MARKER])
    pm = pin.buildModelFromXML(text)
    q = configurations(chain, 5, seed=8)
    T = pin_tip_poses(pm, "marker_1", chain.joint_names, q)
    np.testing.assert_allclose(
        T[:, :3, 3], predict(SENSOR, forward_kinematics(cal, q).transforms(), MARKER), atol=1e-12
    )
    # without the measurement frame: oMf[tip] of the calibrated text is FK(calibrated)
    pm = pin.buildModelFromXML(calibrated_urdf_text(chain, cal))
    tip = chain.tip_link
    if pm.existFrame(f"{tip}_calibrated"):
        tip = f"{tip}_calibrated"
    np.testing.assert_allclose(
        pin_tip_poses(pm, tip, chain.joint_names, q),
        forward_kinematics(cal, q).transforms(),
        atol=1e-12,
    )


# ------------------------------------------------- library and command line, every robot
def _evaluate_json(capsys: pytest.CaptureFixture[str], *args: object) -> dict:
    code = main(["evaluate", *(str(a) for a in args), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)["calibrated"]


def _frame_and_marker(payload: dict) -> tuple[np.ndarray, np.ndarray]:
    mf, mk = payload["measurement_frame"], payload["markers"][0]
    frame = pose_from_xyz_quat(np.array(mf["xyz"]), np.array(mf["quat_xyzw"]))
    return frame, np.array(mk["xyz"])


@pytest.mark.parametrize("robot", ROBOTS)
def test_library_and_cli_measurement_frames_predict_with_pinocchio(
    robot: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import pinocchio as pin

    chain, pm, data = simulate(robot, 30, seed=len(robot))
    T_nominal = pin_tip_poses(pm, chain.tip_link, chain.joint_names, data.q)
    meas = data.points[:, 0]
    tol = 8 * NOISE  # the largest of 3 x 30 Gaussian coordinates stays below 4.5 sigma
    # the library
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unidentifiable parameters are held: expected
        res = calibrate(chain.model, data, options=SolverOptions(max_iter=15))
    assert np.abs(res.measurement_frame[:3, 3] - SENSOR[:3, 3]).max() < 1e-3
    lib_pred = predict(res.measurement_frame, T_nominal, res.markers[0][:3, 3])
    assert np.abs(lib_pred - meas).max() < tol
    # the command line: RESULT.json and the calibrated URDF file in Pinocchio
    csv, out, result = tmp_path / "d.csv", tmp_path / "cal.urdf", tmp_path / "RESULT.json"
    write_measurements(csv, data)
    # the data are the nominal robot's: no model predicts them better, so the default choice
    # (cross-validation) would write nothing (exit 5); the geometry is fitted as above
    args = ["calibrate", "--robot", robot, "--data", csv, "--out", out, "--result", result,
            "--select", "off"]  # fmt: skip
    code = main([str(a) for a in [*args, "--max-iter", "15", "--quiet"]])
    capsys.readouterr()
    assert code in (0, 1)  # 1: max_iter reached (the fit is at the noise floor anyway)
    payload = json.loads(result.read_text(encoding="utf-8"))
    frame, marker = _frame_and_marker(payload)
    np.testing.assert_allclose(frame, res.measurement_frame, atol=1e-6)  # one meaning
    cal = pin.buildModelFromUrdf(str(out))
    T_cal = pin_tip_poses(cal, chain.tip_link, chain.joint_names, data.q)
    assert np.abs(predict(frame, T_cal, marker) - meas).max() < tol
    via_marker_link = pin_tip_poses(cal, "marker_1", chain.joint_names, data.q)
    assert np.abs(predict(frame, via_marker_link, np.zeros(3)) - meas).max() < tol
    # the named frame of the base link
    mb = payload["measurement_frame_base_link"]
    T_sb = pose_from_xyz_quat(np.array(mb["xyz"]), np.array(mb["quat_xyzw"]))
    np.testing.assert_allclose(T_sb, frame @ chain.base_link_pose, atol=1e-9)
    assert payload["root_link"] == chain.root_link
    # evaluate: the library's to_dict() file and RESULT.json give the same numbers
    lib_file = tmp_path / "library.json"
    lib_file.write_text(json.dumps(res.to_dict()), encoding="utf-8")
    from_lib = _evaluate_json(capsys, "--result", lib_file, "--data", csv)
    from_cli = _evaluate_json(capsys, "--result", result, "--data", csv)
    from_urdf = _evaluate_json(capsys, "--urdf", out, "--result", result, "--data", csv)
    rms = res.train_errors.position_rms
    assert from_lib["position_rms"] == pytest.approx(rms, rel=1e-9)
    assert from_cli["position_rms"] == pytest.approx(payload["train"]["position_rms"], rel=1e-9)
    assert from_urdf["position_rms"] == pytest.approx(from_cli["position_rms"], rel=1e-9)
    assert from_lib["position_rms"] == pytest.approx(from_cli["position_rms"], rel=1e-3)
    assert from_cli["position_rms"] < 2 * NOISE


def test_cli_base_below_moving_joints(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--base torso_lift_link on tiago: RESULT.json's frame is the root pose with the torso
    at 0, and the calibrated URDF predicts with the torso at 0."""
    import pinocchio as pin

    chain, pm, data = simulate("tiago", 30, seed=11, base="torso_lift_link")
    csv, out, result = tmp_path / "d.csv", tmp_path / "cal.urdf", tmp_path / "R.json"
    write_measurements(csv, data)
    args = ["calibrate", "--robot", "tiago", "--base", "torso_lift_link", "--data", csv]
    args += ["--out", out, "--result", result, "--max-iter", "15", "--quiet", "--select", "off"]
    assert main([str(a) for a in args]) in (0, 1)  # (the nominal robot's data: see above)
    capsys.readouterr()
    payload = json.loads(result.read_text(encoding="utf-8"))
    frame, marker = _frame_and_marker(payload)
    assert np.abs(frame[:3, 3] - SENSOR[:3, 3]).max() < 1e-3
    cal = pin.buildModelFromUrdf(str(out))
    T = pin_tip_poses(cal, chain.tip_link, chain.joint_names, data.q)
    assert np.abs(predict(frame, T, marker) - data.points[:, 0]).max() < 8 * NOISE
    assert payload["robot"]["base_link"] == "torso_lift_link"
    mb = payload["measurement_frame_base_link"]
    T_sb = pose_from_xyz_quat(np.array(mb["xyz"]), np.array(mb["quat_xyzw"]))
    np.testing.assert_allclose(inverse(frame) @ T_sb, chain.base_link_pose, atol=1e-9)

"""The calibrated URDF of a kinematic tree against Pinocchio, with an independent truth.

``write_calibrated_urdf(..., others=...)`` patches several chains of one URDF: two arms
hanging from a torso (TALOS), or an arm and a head camera from a common ancestor (TIAGo).
Here the calibrated state is built by hand (every chain's DH parameters moved, the tools far
from identity: 0.3 rad and 5 cm, so that the torso's calibrated tool frame, where the arms
hang, is far from its link), exported, loaded with Pinocchio, and every tip and marker
frame Pinocchio places is compared, at random configurations, with the package's own
prediction: the measurement model's (``p = T_sensor_world · T_tip(q) · m``, or
``inv(S(q)) · T_tip(q) · m`` for a camera on the robot) and the chains' forward kinematics
composed down the tree. The truth is the state, not a URDF written by the function under
test.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import FIGAROH

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.geometry import exp3, transform
from kalibrot_pin.model import SENSOR_CHAIN, KinematicTree, forward_kinematics
from kalibrot_pin.problem import (
    CalibrationProblem,
    ProblemOptions,
    TreeSensorMeasurement,
    base_block,
    dh_block,
    marker_block,
    tool_block,
)
from kalibrot_pin.urdf import (
    dh_chains_from_urdf,
    dh_tree_from_urdf,
    load_robot_description,
    write_calibrated_urdf,
)

FRAME = transform(exp3([0.1, -0.2, 2.5]), [1.5, -0.4, 0.9])  # T_sensor_world
TOL = 1e-9


def _far(axis, offset) -> np.ndarray:
    """A tool residual far from identity: 0.3 rad about ``axis``, ``offset`` of 5 cm."""
    a, t = np.asarray(axis, float), np.asarray(offset, float)
    return transform(exp3(0.3 * a / np.linalg.norm(a)), 0.05 * t / np.linalg.norm(t))


def _calibrated(model, rng, tool: np.ndarray, base: bool = True):
    """``model`` with every DH parameter moved (2 mm, 3 mrad), the base moved and the tool
    times ``tool``."""
    angle = np.tile([False, True, False, True], (model.n_joints, 1))
    angle[np.asarray(model.hayati), 0] = True
    params = model.params + np.where(
        angle, rng.normal(0, 3e-3, model.params.shape), rng.normal(0, 2e-3, model.params.shape)
    )
    out = model.replace(params=params, tool=model.tool @ tool)
    if base:
        out = out.replace(base=model.base @ transform(exp3(rng.normal(0, 3e-3, 3)),
                                                      rng.normal(0, 2e-3, 3)))  # fmt: skip
    return out


def _pinocchio(path, joints: list[str], q: np.ndarray, frames: list[str]) -> np.ndarray:
    """World poses (len(frames), M, 4, 4) of ``frames`` by Pinocchio (other joints neutral)."""
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    ids = [model.getFrameId(f) for f in frames]
    assert all(i < model.nframes for i in ids), frames
    idx = []
    for j in joints:
        joint = model.joints[model.getJointId(j)]
        assert joint.nq == 1, j
        idx.append(joint.idx_q)
    out = np.empty((len(frames), q.shape[0], 4, 4))
    for m in range(q.shape[0]):  # the oracle, one configuration at a time
        x = pin.neutral(model)
        x[idx] = q[m]
        pin.forwardKinematics(model, data, x)
        pin.updateFramePlacements(model, data)
        for k, f in enumerate(ids):
            out[k, m] = data.oMf[f].homogeneous
    return out


def _random_q(models, rng, M: int) -> np.ndarray:
    limits = np.vstack([m.joint_limits for m in models])
    lo, hi = np.maximum(limits[:, 0], -2.5), np.minimum(limits[:, 1], 2.5)
    return rng.uniform(lo, hi, (M, lo.size))


# --------------------------------------------------------------------------- two arms
@pytest.fixture(scope="module")
def talos():
    return load_robot_description("talos")


@pytest.mark.parametrize(
    "tips",
    [
        ("gripper_left_base_link", "gripper_right_base_link"),  # behind fixed joints
        ("arm_left_7_link", "arm_right_7_link"),  # the last moving joints' children
    ],
    ids=["fixed-tips", "moving-tips"],
)
def test_two_arms_on_a_torso_pinocchio_places_every_tip_and_marker_as_predicted(
    talos, tips, tmp_path
) -> None:
    rng = np.random.default_rng(5)
    trunk, branches = dh_tree_from_urdf(talos.urdf_path, tips)
    trunk_cal = _calibrated(trunk.model, rng, _far([1, 2, -1], [0.5, -1, 2]), base=False)
    cal = {
        t: _calibrated(c.model, rng, _far(axis, offset))
        for (t, c), axis, offset in zip(
            branches.items(), ([0, 1, 1], [1, -1, 0.5]), ([1, 1, 0], [-1, 0, 2]), strict=True
        )
    }
    marker_poses = [_far([2, 0, 1], [0, 1, -2]), _far([-1, 1, 1], [2, 0, 1])]
    out = write_calibrated_urdf(
        trunk, trunk_cal, tmp_path / "talos_calibrated.urdf", markers=[],
        others=[(c, cal[t], [mk]) for (t, c), mk in zip(branches.items(), marker_poses,
                                                          strict=True)],
    )  # fmt: skip

    joints = list(trunk.model.joint_names) + [
        n for c in branches.values() for n in c.model.joint_names
    ]
    q = _random_q([trunk.model, *(c.model for c in branches.values())], rng, 25)
    # the package's prediction: the tree measurement model, with the state built by hand
    tree = KinematicTree(trunk.model, branches={t: c.model for t, c in branches.items()})
    sensors = [
        TreeSensorMeasurement(name=f"sensor:{t}", tip_chains=("", t), marker_columns=(k,))
        for k, t in enumerate(branches)
    ]
    problem = CalibrationProblem.build(tree, sensors, ProblemOptions(measurement_frame=FRAME))
    values = {"dh": trunk_cal.params, "base": trunk_cal.base, "tool": trunk_cal.tool}
    for k, (t, model) in enumerate(cal.items()):
        values |= {dh_block(t): model.params, base_block(t): model.base, tool_block(t): model.tool}
        values[marker_block(k + 1)] = marker_poses[k][:3, 3]
    state = problem.initial.replace(**values)
    data = MeasurementSet(q, joints, np.zeros((q.shape[0], 2, 3)))
    points, _ = problem.predict_rows(state, problem.observations(data))
    # ... and the chains' forward kinematics composed down the tree (world: the URDF root)
    n0 = trunk.model.n_joints
    torso = forward_kinematics(trunk_cal, q[:, :n0]).transforms()
    start = n0
    frames, expected = [], []
    for k, (t, chain) in enumerate(branches.items()):
        n = chain.model.n_joints
        T_tip = torso @ forward_kinematics(cal[t], q[:, start : start + n]).transforms()
        start += n
        moving = chain.tree.joints[chain.path_joint_names[-1]].type != "fixed"
        frames += [f"{chain.tip_link}_calibrated" if moving else chain.tip_link, f"marker_{k + 1}"]
        expected += [T_tip, T_tip @ marker_poses[k]]
    placed = _pinocchio(out, joints, q, frames)
    for name, T_pin, T_pred in zip(frames, placed, expected, strict=True):
        np.testing.assert_allclose(T_pin, T_pred, rtol=0, atol=TOL, err_msg=name)
    for k in range(2):  # the measurement model's points: the marker frames' origins
        seen = placed[2 * k + 1, :, :3, 3] @ FRAME[:3, :3].T + FRAME[:3, 3]
        np.testing.assert_allclose(seen, points[:, k], rtol=0, atol=TOL, err_msg=f"marker_{k + 1}")
    # the torso's calibrated tool frame is far from its link: the arms hang from the former
    placed_torso = _pinocchio(out, joints, q[:1], [trunk.tip_link])[0, 0]
    gap = np.linalg.inv(placed_torso) @ torso[0]
    assert np.linalg.norm(gap[:3, 3]) > 0.03


# --------------------------------------------------------------------------- head camera
def test_a_head_camera_and_an_arm_pinocchio_sees_the_board_as_predicted(tmp_path) -> None:
    arm, head = dh_chains_from_urdf(
        FIGAROH / "tiago_hey5.urdf", "hand_tool_link", "xtion_rgb_optical_frame"
    )
    rng = np.random.default_rng(6)
    arm_cal = _calibrated(arm.model, rng, _far([1, 0, 1], [1, -2, 0]))
    head_cal = _calibrated(head.model, rng, _far([0, 1, -1], [2, 1, 1]), base=False)  # mount
    board = _far([1, 1, 0], [0, 1, 2])
    out = write_calibrated_urdf(
        arm, arm_cal, tmp_path / "tiago_calibrated.urdf", markers=[board],
        others=[(head, head_cal)],
    )  # fmt: skip
    joints = list(arm.model.joint_names) + list(head.model.joint_names)
    q = _random_q([arm.model, head.model], rng, 25)
    problem = CalibrationProblem.build(
        KinematicTree(arm.model, sensor_chain=head.model),
        [TreeSensorMeasurement(name="sensor", orientation="log", sensor_chains=(SENSOR_CHAIN,))],
    )
    state = problem.initial.replace(
        **{
            "dh": arm_cal.params, "base": arm_cal.base, "tool": arm_cal.tool,
            dh_block(SENSOR_CHAIN): head_cal.params, base_block(SENSOR_CHAIN): head_cal.base,
            tool_block(SENSOR_CHAIN): head_cal.tool, marker_block(1): board[:3, 3],
            "marker_rot": board[:3, :3],
        }
    )  # fmt: skip
    data = MeasurementSet(
        q, joints, np.zeros((q.shape[0], 1, 3)), rotations=np.tile(np.eye(3), (q.shape[0], 1, 1))
    )
    points, rotations = problem.predict_rows(state, problem.observations(data))
    T_hand = forward_kinematics(arm_cal, q[:, : arm.model.n_joints]).transforms()
    T_cam = forward_kinematics(head_cal, q[:, arm.model.n_joints :]).transforms()
    placed = _pinocchio(out, joints, q, [arm.tip_link, head.tip_link, "marker_1"])
    np.testing.assert_allclose(placed[0], T_hand, rtol=0, atol=TOL, err_msg="hand")
    np.testing.assert_allclose(placed[1], T_cam, rtol=0, atol=TOL, err_msg="camera")
    np.testing.assert_allclose(placed[2], T_hand @ board, rtol=0, atol=TOL, err_msg="board")
    seen = np.linalg.inv(placed[1]) @ placed[2]  # the board in the camera's frame
    np.testing.assert_allclose(seen[:, :3, 3], points[:, 0], rtol=0, atol=TOL)
    np.testing.assert_allclose(seen[:, :3, :3], rotations, rtol=0, atol=TOL)

"""Two arms on one torso: both hands measured, the shared torso estimated once (TALOS).

The simulated robot is example-robot-data's TALOS with its torso, both arms and both arm
mounts off by millimetres and milliradians; a motion-capture system in the world sees one
marker on each hand (columns ``x1..z1`` left, ``x2..z2`` right). The measurements come from
Pinocchio's frame placements on the perturbed URDF; the calibrated URDF the command line
writes must predict held-out measurements of both hands at the noise floor in Pinocchio.
"""

from __future__ import annotations

import json
import math
import re
import warnings

import numpy as np
import pinocchio as pin
import pytest

from kalibrot_pin.cli import main
from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.data.csv import read_measurements, write_measurements
from kalibrot_pin.exceptions import URDFError
from kalibrot_pin.geometry import exp3, transform
from kalibrot_pin.model import KinematicTree
from kalibrot_pin.problem import CalibrationProblem
from kalibrot_pin.urdf import (
    calibrated_urdf_text,
    dh_tree_from_urdf,
    load_robot_description,
    urdf_origin_changes,
)

TIPS = ("gripper_left_base_link", "gripper_right_base_link")
NOISE = 0.3e-3  # [m] per coordinate
FRAME = transform(exp3([0.1, -0.2, 2.5]), [1.5, -0.4, 0.9])  # T_mocap_world


@pytest.fixture(scope="module")
def talos():
    desc = load_robot_description("talos")
    trunk, branches = dh_tree_from_urdf(desc.urdf_path, TIPS)
    return desc, trunk, branches


def _joints(trunk, branches) -> list[str]:
    return list(trunk.model.joint_names) + [
        n for c in branches.values() for n in c.model.joint_names
    ]


def _perturbed(model, rng, base: bool):
    params = model.params.copy()
    angle = np.tile([False, True, False, True], (model.n_joints, 1))
    angle[np.asarray(model.hayati), 0] = True
    params += np.where(angle, rng.normal(0, 3e-3, params.shape), rng.normal(0, 2e-3, params.shape))
    out = model.replace(params=params)
    if base:
        T = transform(exp3(rng.normal(0, 3e-3, 3)), rng.normal(0, 2e-3, 3))
        out = out.replace(base=model.base @ T)
    return out


def _oracle(text: str, joints: list[str], q: np.ndarray) -> np.ndarray:
    """Both markers (M, 2, 3) in the mocap frame, by Pinocchio (other joints at zero)."""
    model = pin.buildModelFromXML(text)
    data = model.createData()
    frames = [model.getFrameId(f"marker_{k}") for k in (1, 2)]
    idx = [model.joints[model.getJointId(j)].idx_q for j in joints]
    out = np.empty((q.shape[0], 2, 3))
    for m in range(q.shape[0]):  # the oracle, one configuration at a time
        x = pin.neutral(model)
        x[idx] = q[m]
        pin.framesForwardKinematics(model, data, x)
        for k, f in enumerate(frames):
            out[m, k] = FRAME[:3, :3] @ data.oMf[f].translation + FRAME[:3, 3]
    return out


@pytest.fixture(scope="module")
def simulated(talos, tmp_path_factory):
    _, trunk, branches = talos
    rng = np.random.default_rng(3)
    markers = [np.array([0.02, 0.05, -0.12]), np.array([-0.03, -0.04, -0.1])]
    text = calibrated_urdf_text(
        trunk,
        _perturbed(trunk.model, rng, base=False),
        others=[
            (c, _perturbed(c.model, rng, base=True), [transform(None, mk)])
            for c, mk in zip(branches.values(), markers, strict=True)
        ],
    )
    joints = _joints(trunk, branches)
    limits = np.vstack(
        [trunk.model.joint_limits] + [c.model.joint_limits for c in branches.values()]
    )
    folder = tmp_path_factory.mktemp("talos")
    (folder / "true.urdf").write_text(text)
    for name, M in (("train", 300), ("test", 150)):
        q = rng.uniform(limits[:, 0] + 0.05, limits[:, 1] - 0.05, (M, len(joints)))
        pts = _oracle(text, joints, q) + rng.normal(0, NOISE, (M, 2, 3))
        write_measurements(folder / f"{name}.csv", MeasurementSet(q, joints, pts))
    return folder


def test_both_hands_jacobians_are_exact_against_central_differences(talos):
    _, trunk, branches = talos
    rng = np.random.default_rng(1)
    joints = _joints(trunk, branches)
    data = MeasurementSet(
        rng.uniform(-0.5, 0.5, (10, len(joints))), joints, rng.normal(size=(10, 2, 3))
    )
    pb = CalibrationProblem.for_data(
        KinematicTree(trunk.model, branches={t: c.model for t, c in branches.items()}), data
    )
    obs = pb.observations(data)
    state = pb.initial.retract(rng.normal(0, 0.02, pb.layout.size))
    N, h = pb.layout.size, 1e-6
    for m in pb.measurements:
        J = pb.jacobian(state, obs, model=m.name)
        fd = np.empty_like(J)
        for c in range(N):
            d = np.zeros(N)
            d[c] = h
            minus = pb.residuals_by_model(state.retract(-d), obs)[m.name]
            plus = pb.residuals_by_model(state.retract(d), obs)[m.name]
            fd[:, :, c] = (minus - plus) / (2 * h)
        np.testing.assert_allclose(J, fd, atol=2e-7)
        # each hand depends on the shared torso and on its own arm only
        torso = pb.layout.slices["dh"]
        assert np.abs(J[:, :, torso]).max() > 1e-2
        other = [t for t in TIPS if not m.name.endswith(t)][0]
        assert np.all(J[:, :, pb.layout.slices[f"dh:{other}"]] == 0.0)


def test_simulated_talos_both_hands_at_the_noise_floor_torso_once(
    talos, simulated, tmp_path, capsys
):
    desc, trunk, branches = talos
    out, result = tmp_path / "talos_calibrated.urdf", tmp_path / "RESULT.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main([
            "calibrate", "--robot", "talos", "--tip", ",".join(TIPS),
            "--data", str(simulated / "train.csv"), "--test", str(simulated / "test.csv"),
            "--out", str(out), "--result", str(result), "--report", str(tmp_path / "report"),
            "--quiet",
        ])  # fmt: skip
    assert code == 0
    r = json.loads(result.read_text())
    # the report's URDF table: the joints of the torso and of both arms the export moved
    table = re.search(r'<table class="urdf-changes">(.*?)</table>',
                      (tmp_path / "report" / "index.html").read_text(), re.S).group(1)  # fmt: skip
    shown = re.findall(r"<tr[^>]*>\s*<t[dh][^>]*>(.*?)</t[dh]>", table, re.S)[1:]
    moved = [c.joint for c in urdf_origin_changes(desc.urdf_path, out)]
    assert [j for j in shown if not j.startswith("marker_")] == [
        j for j in moved if not j.startswith("marker_")
    ]
    assert any(j.startswith("arm_left") for j in shown) and any(
        j.startswith("arm_right") for j in shown
    )
    floor = math.sqrt(3) * NOISE
    assert r["test"]["position_rms"] < 1.15 * floor
    capsys.readouterr()  # `evaluate` rebuilds the trunk and both branches from RESULT.json
    test_csv = str(simulated / "test.csv")
    assert main(["evaluate", "--result", str(result), "--data", test_csv, "--json"]) == 0
    again = json.loads(capsys.readouterr().out)["calibrated"]
    np.testing.assert_allclose(again["position_rms"], r["test"]["position_rms"], rtol=1e-9)
    # `view --result` draws both hands' points in the robot's frame, by their predictions
    from test_cli_view import _centres, _commands

    page = tmp_path / "view.html"
    assert main(["view", "--robot", "talos", "--result", str(result), "--data", test_csv,
                 "--html", str(page), "--cylinders"]) == 0  # fmt: skip
    n = 2 * sum(1 for _ in open(test_csv)) - 2  # two markers per configuration
    gap = _centres(_commands(page), "measured", n) - _centres(_commands(page), "predicted", n)
    assert np.sqrt(np.mean(np.sum(gap**2, axis=1))) < 1.15 * floor
    # the torso's parameters exist once, unprefixed, and are estimated (they are shared)
    names = [p["name"] for p in r["parameters"]]
    estimated = {p["name"] for p in r["parameters"] if p["estimated"]}
    torso = [n for n in names if n.rstrip("0123456789").endswith(("d", "theta", "a", "alpha"))]
    torso = [n for n in torso if not n.startswith("gripper_")]
    assert sorted(torso) == sorted(trunk.model.parameter_names)
    assert {"a1", "alpha1", "d2"} & estimated
    assert set(r["robot"]["branches"]) == set(TIPS)
    # every hand at the noise floor in Pinocchio, with the calibrated URDF and frame
    joints = _joints(trunk, branches)
    test = read_measurements(simulated / "test.csv", joint_names=joints)
    model = pin.buildModelFromXML(out.read_text())
    data = model.createData()
    frame = pin.XYZQUATToSE3(r["measurement_frame"]["xyz"] + r["measurement_frame"]["quat_xyzw"])
    idx = [model.joints[model.getJointId(j)].idx_q for j in joints]
    truth = _oracle((simulated / "true.urdf").read_text(), joints, test.q)
    for k in (1, 2):
        f = model.getFrameId(f"marker_{k}")
        pred = np.empty((test.n_samples, 3))
        for m in range(test.n_samples):
            x = pin.neutral(model)
            x[idx] = test.q[m]
            pin.framesForwardKinematics(model, data, x)
            pred[m] = (frame * data.oMf[f]).translation
        held = np.sqrt(np.mean(np.sum((pred - test.points[:, k - 1]) ** 2, axis=1)))
        assert held < 1.15 * floor, (k, held, floor)
        model_error = np.sqrt(np.mean(np.sum((pred - truth[:, k - 1]) ** 2, axis=1)))
        assert model_error < 0.6 * floor, (k, model_error)


def test_tips_without_a_shared_moving_joint_are_refused(talos):
    desc, _, _ = talos
    with pytest.raises(URDFError, match="two or more distinct tips"):
        dh_tree_from_urdf(desc.urdf_path, [TIPS[0]])
    with pytest.raises(URDFError, match="above the other tips"):
        dh_tree_from_urdf(desc.urdf_path, ["torso_2_link", TIPS[0]])

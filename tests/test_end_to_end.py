"""End to end through the command line: simulate, ``calibrate``, predict with Pinocchio.

A "true" robot is an example-robot-data arm with its joint origins off by ~1 mm and
0.15 deg and its joint zero offsets off by ~0.2 deg, measured position-only (0.05 mm noise)
by a sensor of unknown pose through a marker 10 cm from the flange. After
``kalibrot-pin calibrate``, held-out points are predicted from the exported URDF and
RESULT.json ALONE, with Pinocchio directly (not through kalibrot_pin):
``p = measurement_frame * oMf[tip](q) * markers[k]``. Their RMS must sit at the noise floor
``sqrt(3) * 0.05 mm``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from kalibrot_pin.cli import main
from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
from kalibrot_pin.data.csv import read_measurements, write_measurements
from kalibrot_pin.geometry import matrix_from_rpy, transform
from kalibrot_pin.urdf import load_robot_chain

NOISE = 5e-5
FLOOR = math.sqrt(3.0) * NOISE
ROBOTS = {"ur5": "tool0", "panda": "panda_hand_tcp", "kinova": "j2s6s200_end_effector"}


def pinocchio_predict(
    urdf: Path, result: Path, csv: Path, tip: str
) -> tuple[np.ndarray, np.ndarray]:
    """Predicted and measured points (M, K, 3) from a URDF + RESULT.json, by Pinocchio only."""
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    payload = json.loads(result.read_text(encoding="utf-8"))

    def pose(entry: dict) -> pin.SE3:
        return pin.XYZQUATToSE3(np.r_[entry["xyz"], entry["quat_xyzw"]])

    frame = pose(payload["measurement_frame"])
    markers = [pose(m) for m in payload["markers"]]
    meas = read_measurements(csv)
    fid = model.getFrameId(tip)
    assert fid < model.nframes, tip
    pred = np.empty_like(meas.points)
    for m, qm in enumerate(meas.q):
        q = pin.neutral(model)
        for name, value in zip(meas.joint_names, qm, strict=True):
            joint = model.joints[model.getJointId(name)]
            if joint.nq == 2:  # continuous joint: (cos, sin)
                q[joint.idx_q : joint.idx_q + 2] = (np.cos(value), np.sin(value))
            else:
                q[joint.idx_q] = value
        pin.framesForwardKinematics(model, data, q)
        T = frame * data.oMf[fid]
        for k, marker in enumerate(markers):
            pred[m, k] = (T * marker).translation
    return pred, meas.points


def _simulate(robot: str, folder: Path, seed: int) -> tuple[Path, Path]:
    rng = np.random.default_rng(seed)
    chain = load_robot_chain(robot, ROBOTS[robot])
    true = perturb_model(chain.model, rng=rng)
    frame = transform(matrix_from_rpy(np.array([0.05, -0.04, 1.9])), np.array([1.8, -0.4, 0.3]))
    marker = [np.array([0.012, -0.018, 0.1])]  # 10 cm from the flange
    paths = []
    for name, m in (("train", 300), ("test", 150)):
        q = random_configurations(chain.model, m, rng)
        data = simulate_measurements(
            true, q, measurement_frame=frame, markers=marker, noise_position=NOISE, rng=rng
        )
        paths.append(write_measurements(folder / f"{name}.csv", data))
    return paths[0], paths[1]


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_calibrate_then_predict_with_pinocchio(robot: str, tmp_path: Path) -> None:
    train, test = _simulate(robot, tmp_path, seed=11)
    out, res = tmp_path / "calibrated.urdf", tmp_path / "result.json"
    code = main(
        ["calibrate", "--robot", robot, "--tip", ROBOTS[robot], "--data", str(train)]
        + ["--test", str(test), "--out", str(out), "--result", str(res), "--quiet"]
    )
    assert code == 0
    pred, meas = pinocchio_predict(out, res, test, ROBOTS[robot])
    rms = float(np.sqrt(np.mean(np.sum((pred - meas) ** 2, axis=2))))
    print(f"{robot}: held-out RMS {rms * 1e3:.4f} mm, ratio to floor {rms / FLOOR:.3f}")
    assert rms < 1.15 * FLOOR, f"{robot}: held-out RMS {rms * 1e3:.4f} mm"
    assert rms > 0.7 * FLOOR  # not fitting the noise of the held-out set
    payload = json.loads(res.read_text(encoding="utf-8"))
    # the engine's own held-out figure agrees with the Pinocchio prediction
    assert payload["test"]["position_rms"] == pytest.approx(rms, rel=1e-6)
    assert payload["format"] == "kalibrot-pin/result@1"
    names = {p["name"] for p in payload["parameters"]}
    assert {"frame_x", "marker1_z"} <= names


def test_nominal_urdf_is_far_off(tmp_path: Path) -> None:
    """The same prediction with only the frame and marker fitted stays ~1 mm off."""
    train, test = _simulate("ur5", tmp_path, seed=3)
    out, res = tmp_path / "nominal.urdf", tmp_path / "result.json"
    args = ["calibrate", "--robot", "ur5", "--data", str(train), "--test", str(test)]
    args += ["--estimate", "frame,markers", "--out", str(out), "--result", str(res), "--quiet"]
    assert main(args) == 0
    pred, meas = pinocchio_predict(out, res, test, "tool0")
    rms = float(np.sqrt(np.mean(np.sum((pred - meas) ** 2, axis=2))))
    assert rms > 10 * FLOOR


def test_root_link_frame_when_base_is_not_the_root(tmp_path: Path) -> None:
    """--base below the URDF root: RESULT.json still gives the ROOT pose in the sensor."""
    # a chain from shoulder_link: the first joint is off the chain (at 0 in the prediction)
    rng = np.random.default_rng(5)
    chain = load_robot_chain("ur5", "tool0", "shoulder_link")
    frame = transform(matrix_from_rpy(np.array([0.3, 0.1, -0.7])), np.array([0.5, 0.2, -0.1]))
    data = simulate_measurements(
        chain.model,
        random_configurations(chain.model, 60, rng),
        measurement_frame=frame,
        markers=[np.array([0.0, 0.0, 0.1])],
        rng=rng,
    )
    csv = tmp_path / "sub.csv"
    write_measurements(csv, data)
    out, res = tmp_path / "cal.urdf", tmp_path / "res.json"
    args = ["calibrate", "--robot", "ur5", "--base", "shoulder_link", "--data", str(csv)]
    args += ["--estimate", "frame,markers", "--out", str(out), "--result", str(res), "--quiet"]
    assert main(args) == 0
    payload = json.loads(res.read_text(encoding="utf-8"))
    assert payload["root_link"] == "world"
    assert payload["measurement_frame"] != payload["measurement_frame_base_link"]
    pred, meas = pinocchio_predict(out, res, csv, "tool0")
    np.testing.assert_allclose(pred, meas, atol=1e-8)


def test_demo_outputs_predict_with_pinocchio(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """``kalibrot-pin demo``: its URDF + result.json predict its test.csv at the noise floor."""
    out = tmp_path / "démo out"
    assert main(["demo", "--out", str(out), "--no-report"]) == 0
    assert "noise floor" in capsys.readouterr().out
    pred, meas = pinocchio_predict(
        out / "ur5_calibrated.urdf", out / "result.json", out / "test.csv", "tool0"
    )
    rms = float(np.sqrt(np.mean(np.sum((pred - meas) ** 2, axis=2))))
    assert rms < 1.15 * FLOOR
    assert main(["demo", "--out", str(out), "--no-report"]) == 2  # exists, no --force

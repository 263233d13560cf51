"""Compensated commands (issue 22, item 2): ``kalibrot_pin.results.compensate`` and
``kalibrot-pin compensate``.

The oracles are independent of the package's own predictions: Pinocchio's forward kinematics
of URDF files (the simulated true robot, the nominal URDF, the calibrated URDF written by
``calibrate``) and Pinocchio's ``computeGeneralizedGravity`` for the torques of a compliant
arm. A simulated "true" robot is the nominal one with perturbed joint origins and offsets
(``perturb_model``), except the parameters the calibration's gauge holds (``d1``, ``theta1``:
an estimated sensor frame absorbs them, so no calibration from a tracker of unknown pose can
see them; a true robot with them off would be reached only up to that rigid motion).
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kalibrot_pin.cli import main
from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
from kalibrot_pin.data.csv import read_configurations, write_measurements
from kalibrot_pin.exceptions import DatasetError, DataWarning, ProblemError
from kalibrot_pin.geometry import se3
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.results import (
    MAX_CORRECTION,
    STATUSES,
    Compensation,
    compensate,
    read_result,
)
from kalibrot_pin.solvers import calibrate
from kalibrot_pin.urdf import gravity_model, load_robot_chain, write_calibrated_urdf

NOISE = 5e-5  # 0.05 mm tracker
MARKER = [0.01, -0.02, 0.1]
FRAME = se3.transform(
    se3.matrix_from_rpy(np.array([0.02, -0.03, 2.4])), np.array([2.1, -0.6, 0.35])
)


class _Pin:
    """Pinocchio on a URDF file: a frame's pose and the gravity torques of a chain's joints."""

    def __init__(self, urdf, joints):
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.data = self.model.createData()
        self.joints = [self.model.joints[self.model.getJointId(j)] for j in joints]

    def _full(self, row):
        full = pin.neutral(self.model)
        for joint, v in zip(self.joints, row, strict=True):
            if joint.nq == 2:
                full[joint.idx_q : joint.idx_q + 2] = [math.cos(v), math.sin(v)]
            else:
                full[joint.idx_q] = v
        return full

    def pose(self, frame, q):
        """``T_root_frame`` (M, 4, 4) at the joint values ``q`` (M, n)."""
        fid = self.model.getFrameId(frame)
        assert fid < len(self.model.frames), frame
        out = []
        for row in np.atleast_2d(q):
            pin.framesForwardKinematics(self.model, self.data, self._full(row))
            out.append(self.data.oMf[fid].homogeneous.copy())
        return np.array(out)

    def gravity(self, q):
        """Gravity torques (M, n) [N m] of the chain's joints."""
        out = []
        for row in np.atleast_2d(q):
            tau = pin.computeGeneralizedGravity(self.model, self.data, self._full(row))
            out.append([tau[j.idx_v] for j in self.joints])
        return np.array(out)


def _pose_errors(A, T):
    """(position [m], rotation [rad]) errors (M,) of poses A against T, both (M, 4, 4)."""
    dp = np.linalg.norm(A[:, :3, 3] - T[:, :3, 3], axis=1)
    dr = np.linalg.norm(se3.log3(np.einsum("mji,mjk->mik", T[:, :3, :3], A[:, :3, :3])), axis=1)
    return dp, dr


class _Case(dict):
    """A fixture's objects (a short repr for hypothesis' reports)."""

    def __repr__(self):
        return f"<{', '.join(self)}>"


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def _truth(nominal, seed):
    """A perturbed robot whose gauge parameters (d1, theta1) are nominal (module docstring)."""
    truth = perturb_model(nominal, rng=seed)
    params = truth.params.copy()
    params[0, :2] = nominal.params[0, :2]
    return truth.replace(params=params)


def _well_conditioned(pinned, frame, q, ratio=0.03):
    """Rows (M,) whose Pinocchio frame Jacobian (position rows over 1 m) is far from singular."""
    out = []
    fid = pinned.model.getFrameId(frame)
    for row in q:
        full = pinned._full(row)
        J = pin.computeFrameJacobian(
            pinned.model, pinned.data, full, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        cols = [j.idx_v for j in pinned.joints]
        s = np.linalg.svd(J[:, cols], compute_uv=False)
        out.append(s[-1] / s[0] > ratio)
    return np.array(out)


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def ur5(tmp_path_factory):
    """A UR5 off by ~1 mm / 0.15 deg, measured by a tracker of unknown pose (positions and
    orientations of a marker 10 cm from the flange), calibrated; its true URDF."""
    chain = load_robot_chain("ur5")
    nominal = chain.model
    truth = _truth(nominal, 3)
    q = random_configurations(nominal, 150, rng=1)
    data = simulate_measurements(
        truth, q, measurement_frame=FRAME, markers=[MARKER], orientation=True,
        noise_position=NOISE, noise_orientation=1e-4, rng=2,
    )  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(nominal, data)
    assert result.success
    folder = tmp_path_factory.mktemp("ur5")
    write_calibrated_urdf(chain, truth, folder / "true.urdf", markers=[MARKER])
    write_calibrated_urdf(chain, result.model, folder / "cal.urdf", markers=list(result.markers))
    joints = nominal.joint_names
    return _Case(
        {
            "chain": chain,
            "result": result,
            "true": _Pin(folder / "true.urdf", joints),
            "cal": _Pin(folder / "cal.urdf", joints),
            "nominal": _Pin(chain.urdf_path, joints),
            "limits": np.array([[-2 * math.pi, 2 * math.pi]] * 6),
        }
    )


@pytest.fixture(scope="module")
def panda():
    """A Panda off by ~1 mm with joint compliances of 20-100 kN m/rad (a sag, c < 0),
    measured at a marker by a tracker (positions), calibrated with compliance."""
    chain = load_robot_chain("panda")
    nominal = chain.model
    truth = _truth(nominal, 7)
    c_true = -1.0 / np.random.default_rng(7).uniform(20e3, 100e3, nominal.n_joints)
    inertial = _Pin(chain.urdf_path, nominal.joint_names)
    q = random_configurations(nominal, 200, rng=1)
    seen = q + c_true * inertial.gravity(q)
    data = simulate_measurements(truth, seen, markers=[[0.0, 0.02, 0.1]], noise_position=NOISE,
                                 rng=2)  # fmt: skip
    data = dataclasses.replace(data, q=q)  # the commands, as the controller logged them
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(
            nominal, data, problem=ProblemOptions(compliance=True, gravity=gravity_model(chain))
        )
    assert result.success
    return {"chain": chain, "truth": truth, "c": c_true, "result": result, "inertial": inertial}


# --------------------------------------------------------------------------- (a) the true UR5
def test_the_true_ur5_reaches_the_nominal_poses_at_the_commands(ur5):
    """60 desired configurations: the true robot (Pinocchio on its URDF) at the commands puts
    the marker frame on its nominal pose (Pinocchio on the nominal URDF, times the calibrated
    marker) within the calibration's accuracy: measured 5.9 mm / 9.2 mrad RMS at the desired
    configurations, 0.013 mm / 0.029 mrad at the commands (noise 0.05 mm, 0.1 mrad)."""
    result = ur5["result"]
    qd = random_configurations(result.model, 60, rng=5)
    comp = compensate(result, qd, marker=0, limits=ur5["limits"], warn=False)
    M = result.markers[0]
    target = ur5["nominal"].pose(ur5["chain"].tip_link, qd) @ M
    np.testing.assert_allclose(comp.targets, target, atol=1e-12)
    ok = comp.converged  # the others are near a singularity: flagged (another test)
    assert ok.sum() >= 45
    before = _pose_errors(ur5["true"].pose("marker_1", qd), target)
    after = _pose_errors(ur5["true"].pose("marker_1", comp.commands), target)
    assert _rms(before[0][ok]) > 3e-3 and _rms(before[1][ok]) > 5e-3  # millimetres, mrad
    assert _rms(after[0][ok]) < NOISE and after[0][ok].max() < 2 * NOISE
    assert _rms(after[1][ok]) < 1e-4
    assert _rms(after[0][ok]) < _rms(before[0][ok]) / 100
    # what the commands change: a few milliradians, within the default bound
    assert np.abs(comp.correction).max() <= MAX_CORRECTION + 1e-12
    assert 1e-3 < np.median(np.abs(comp.correction[ok])) < 0.05


def test_the_tip_target_is_the_calibrated_urdfs_tip(ur5):
    """The default tool frame is the tip (tool0): the calibrated URDF's tool0 at the commands
    is the nominal URDF's at the desired configurations, to the tolerance (reached rows)."""
    result = ur5["result"]
    qd = random_configurations(result.model, 30, rng=11)
    comp = compensate(result, qd, limits=ur5["limits"], warn=False)
    assert comp.tool == "tip"
    tip = ur5["chain"].tip_link
    target = ur5["nominal"].pose(tip, qd)
    dp, dr = _pose_errors(ur5["cal"].pose(tip, comp.commands), target)
    ok = comp.converged
    assert ok.sum() >= 20
    assert dp[ok].max() < 1e-9 and dr[ok].max() < 1e-9
    np.testing.assert_allclose(comp.position_error, dp, atol=1e-12)
    np.testing.assert_allclose(comp.rotation_error, dr, atol=1e-12)


# --------------------------------------------------------------------------- (b) compliance
def test_the_deflected_true_panda_reaches_the_targets(panda, tmp_path):
    """Joint compliance: the true Panda deflects by ``c tau(q)`` at the commands (the torques
    from Pinocchio's computeGeneralizedGravity): the marker reaches the nominal position within
    the noise (measured 5.3 mm RMS before, 0.025 mm after; 0.45 mm if the deflection were
    ignored), with the minimum-norm correction of the redundant arm and rounds of torques."""
    chain, result = panda["chain"], panda["result"]
    nominal_pin = panda["inertial"]
    qd = random_configurations(result.model, 40, rng=5)
    comp = compensate(result, qd, marker=0, positions_only=True, warn=False)
    assert comp.converged.all() and comp.rounds > 1
    c_fit = np.asarray(result.state.values["compliance"])
    tau = nominal_pin.gravity(comp.commands)
    np.testing.assert_allclose(comp.deflection, c_fit * tau, rtol=1e-9, atol=1e-15)
    write_calibrated_urdf(chain, panda["truth"], tmp_path / "true.urdf", markers=[[0.0, 0.02, 0.1]])
    true = _Pin(tmp_path / "true.urdf", result.model.joint_names)
    target = nominal_pin.pose(chain.tip_link, qd) @ result.markers[0]
    c = panda["c"]

    def reached(q):
        return np.linalg.norm(true.pose("marker_1", q)[:, :3, 3] - target[:, :3, 3], axis=1)

    before = reached(qd + c * nominal_pin.gravity(qd))
    after = reached(comp.commands + c * tau)
    rigid = reached(comp.commands)  # as if the arm did not deflect
    assert _rms(before) > 3e-3
    assert _rms(after) < NOISE and after.max() < 2 * NOISE
    assert _rms(rigid) > 5 * _rms(after)  # the compliance is what the commands compensate
    assert np.abs(comp.correction).max() < 0.1


# --------------------------------------------------------------------------- (c) --poses
PAYLOAD = (2.0, [0.0, 0.0, 0.05])  # kg, m in the tip frame


def _with_payload(pinned, link):
    """``pinned`` with :data:`PAYLOAD` on ``link`` (its inertia added to the parent joint)."""
    frame = pinned.model.frames[pinned.model.getFrameId(link)]
    inertia = pin.Inertia(PAYLOAD[0], frame.placement.act(np.array(PAYLOAD[1])), np.zeros((3, 3)))
    pinned.model.inertias[frame.parentJoint] += inertia
    pinned.data = pinned.model.createData()
    return pinned


def test_poses_by_inverse_kinematics_on_the_calibrated_urdf_with_compliance(panda, tmp_path):
    """calibrate --model compliance --payload 2,0,0,0.05 writes the calibrated URDF and
    RESULT.json; compensate --poses turns tool poses (with seeds) into commands: Pinocchio on
    that URDF at ``q_c + c tau(q_c)`` (c from RESULT.json, tau from Pinocchio with the 2 kg
    payload on the tip) is the pose to 1e-9; without the payload's torques it is not."""
    chain = panda["chain"]
    heavy = _with_payload(_Pin(chain.urdf_path, chain.model.joint_names), chain.tip_link)
    q = random_configurations(chain.model, 150, rng=21)
    data = simulate_measurements(
        panda["truth"], q + panda["c"] * heavy.gravity(q), markers=[[0.0, 0.02, 0.1]],
        noise_position=NOISE, rng=22,
    )  # fmt: skip
    write_measurements(tmp_path / "train.csv", dataclasses.replace(data, q=q))
    urdf, result = tmp_path / "cal.urdf", tmp_path / "r.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(["calibrate", "--robot", "panda", "--data", str(tmp_path / "train.csv"),
                     "--model", "compliance", "--payload", "2,0,0,0.05", "--out", str(urdf),
                     "--result", str(result), "--quiet"])  # fmt: skip
    assert code == 0
    chain = panda["chain"]
    joints = chain.model.joint_names
    lim = chain.model.joint_limits
    inner = lim[:, :1] + np.array([0.15, 0.85]) * (lim[:, 1:] - lim[:, :1])  # off the limits
    seeds = random_configurations(inner, 40, rng=23)
    # well-conditioned targets near the seeds (near a singularity an exact pose may need a
    # long way from the seed, as any inverse kinematics)
    seeds = seeds[_well_conditioned(panda["inertial"], chain.tip_link, seeds + 0.05)][:12]
    poses = panda["inertial"].pose(chain.tip_link, seeds + 0.05)
    xyz, quat = poses[:, :3, 3], se3.quat_from_matrix(poses[:, :3, :3])
    lines = [",".join([*joints, "x", "y", "z", "qx", "qy", "qz", "qw"])]
    lines += [",".join(repr(float(v)) for v in [*s, *p, *qq])
              for s, p, qq in zip(seeds, xyz, quat, strict=True)]  # fmt: skip
    (tmp_path / "poses.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "commands.csv"
    code = main(["compensate", "--result", str(result), "--poses", str(tmp_path / "poses.csv"),
                 "--out", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    table = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding="utf-8")
    q = np.column_stack([table[j] for j in joints]).astype(float)
    assert np.all(table["converged"] == 1)
    c = np.array([json.loads(result.read_text())["compliance"]["joints"][j] for j in joints])
    cal = _Pin(urdf, joints)
    dp, dr = _pose_errors(cal.pose(chain.tip_link, q + c * heavy.gravity(q)), poses)
    assert dp.max() < 1e-9 and dr.max() < 1e-9
    assert np.abs(q - seeds).max() < 0.5  # started from the seeds
    light = _pose_errors(cal.pose(chain.tip_link, q + c * panda["inertial"].gravity(q)), poses)
    assert light[0].max() > 1e-5  # the payload's torques are in the commands


# --------------------------------------------------------------------------- properties
@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_every_row_is_reached_or_flagged_with_its_true_residual(ur5, seed):
    """Random targets over the joint ranges: each row is reached (the calibrated URDF's tool0
    at the command is the nominal pose to 1e-9) or flagged with a status and a reason and its
    predicted residual equals Pinocchio's; commands within the limits and the bound;
    well-conditioned targets off the joint limits are all reached."""
    result = ur5["result"]
    qd = random_configurations(result.model, 8, rng=seed)
    comp = compensate(result, qd, limits=ur5["limits"], warn=False)
    tip = ur5["chain"].tip_link
    dp, dr = _pose_errors(ur5["cal"].pose(tip, comp.commands), ur5["nominal"].pose(tip, qd))
    np.testing.assert_allclose(comp.position_error, dp, atol=1e-12)
    np.testing.assert_allclose(comp.rotation_error, dr, atol=1e-12)
    for k in range(comp.n_rows):
        assert comp.status[k] in STATUSES
        assert comp.converged[k] == (comp.status[k] == "reached") == (comp.reasons[k] == "")
        if comp.converged[k]:
            assert dp[k] <= 1e-9 and dr[k] <= 1e-9
        else:
            assert comp.reasons[k].startswith(comp.status[k] + ":")
    assert np.all(np.abs(comp.commands) <= 2 * math.pi)
    assert np.abs(comp.correction).max() <= MAX_CORRECTION + 1e-12
    inside = np.all(np.abs(qd) < 2 * math.pi - MAX_CORRECTION, axis=1)  # off the limits
    assert comp.converged[_well_conditioned(ur5["nominal"], tip, qd) & inside].all()


# --------------------------------------------------------------------------- flags
def test_a_target_near_a_singularity_is_flagged_and_the_bound_is_why(ur5):
    """q5 = 0.02 rad (the wrist's axes 4 and 6 nearly aligned): the exact pose needs a large
    swing of the wrist; within the default bound the row is flagged singular, with the joint;
    without a bound it is reached with a correction far beyond the default."""
    result = ur5["result"]
    qd = np.array([[0.3, -1.2, 1.4, -0.8, 0.02, 0.5]])
    with pytest.warns(DataWarning, match="row 0: singular"):
        bounded = compensate(result, qd)
    assert bounded.status == ("singular",)
    assert "near a singularity" in bounded.reasons[0] and "(0.1 rad)" in bounded.reasons[0]
    assert np.abs(bounded.correction).max() == pytest.approx(MAX_CORRECTION)
    exact = compensate(result, qd, max_correction=math.inf)
    assert exact.converged[0] and np.abs(exact.correction).max() > MAX_CORRECTION
    # the bounded command still beats the desired configuration, on the calibrated model
    tip = ur5["chain"].tip_link
    target = ur5["nominal"].pose(tip, qd)
    assert bounded.position_error[0] < _pose_errors(ur5["cal"].pose(tip, qd), target)[0][0]


def test_a_joint_at_its_limit_is_flagged_with_the_joint(ur5):
    """Limits that hold the elbow at its desired value: the pose needs it beyond: the row is
    flagged "joint limit", naming the elbow and saying that the target is at it; the command
    respects the limit exactly."""
    result = ur5["result"]
    qd = np.array([[0.3, -1.2, 1.4, -0.8, 1.1, 0.5]])
    limits = ur5["limits"].copy()
    limits[2] = [1.4, 1.4]
    comp = compensate(result, qd, limits=limits, warn=False)
    assert comp.status == ("joint limit",)
    assert "elbow_joint is held at its" in comp.reasons[0]
    assert "the target configuration is at it" in comp.reasons[0]
    assert comp.commands[0, 2] == 1.4
    with pytest.raises(ProblemError, match=r"`q` row 0, joint elbow_joint: 1.5 is beyond"):
        compensate(result, qd + [0, 0, 0.1, 0, 0, 0], limits=limits)


def test_library_input_errors(ur5):
    result = ur5["result"]
    q = np.zeros(6)
    with pytest.raises(ProblemError, match="either `q`"):
        compensate(result)
    with pytest.raises(ProblemError, match="either `q`"):
        compensate(result, q, poses=np.eye(4))
    with pytest.raises(ProblemError, match="`marker` 1 is not one of the calibration's 1"):
        compensate(result, q, marker=1)
    with pytest.raises(ProblemError, match="`seed` is for `poses`"):
        compensate(result, q, seed=q)
    with pytest.raises(ProblemError, match="row 0: the quaternion"):
        compensate(result, poses=[[0.3, 0.1, 0.4, 0, 0, 0, 2.0]])
    with pytest.raises(ProblemError, match="row 1: not a rigid transform"):
        compensate(result, poses=np.stack([np.eye(4), 2 * np.eye(4)]))
    with pytest.raises(ProblemError, match="`max_correction` must be > 0"):
        compensate(result, q, max_correction=0.0)
    with pytest.raises(DatasetError, match="must have shape"):
        compensate(result, np.zeros(5))
    with pytest.raises(ProblemError, match="SavedResult"):
        compensate(object(), q)
    comp = compensate(result, q, warn=False)
    assert isinstance(comp, Compensation)
    with pytest.raises(ValueError):
        comp.commands[0, 0] = 1.0  # read-only


# --------------------------------------------------------------------------- the CLI
@pytest.fixture(scope="module")
def ur5_files(tmp_path_factory):
    """A UR5 calibrated through the command line (positions, tracker of unknown pose)."""
    folder = tmp_path_factory.mktemp("cli")
    chain = load_robot_chain("ur5")
    truth = _truth(chain.model, 5)
    q = random_configurations(chain.model, 100, rng=3)
    data = simulate_measurements(truth, q, measurement_frame=FRAME, markers=[MARKER],
                                 noise_position=NOISE, rng=4)  # fmt: skip
    write_measurements(folder / "train.csv", data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(["calibrate", "--robot", "ur5", "--data", str(folder / "train.csv"),
                     "--out", str(folder / "cal.urdf"), "--result", str(folder / "r.json"),
                     "--quiet"])  # fmt: skip
    assert code == 0
    joints = chain.model.joint_names
    # two rows at a wrist singularity (flagged), the others well inside the workspace
    qd = np.array([
        [0.3, -1.2, 1.4, -0.8, 1.1, 0.5],
        [0.3, -1.2, 1.4, -0.8, 0.02, 0.5],
        [-1.0, -2.0, 1.0, 0.5, -1.5, 2.0],
        [2.0, -0.7, -1.9, -1.0, 2.2, -0.3],
        [0.1, -1.5, 0.9, 1.2, -0.01, 0.0],
    ])  # fmt: skip
    text = (
        ",".join(joints) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in qd) + "\n"
    )
    (folder / "targets.csv").write_text(text)
    return {"folder": folder, "joints": joints, "qd": qd, "chain": chain}


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _read_commands(path, joints):
    table = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    return table, np.column_stack([table[j] for j in joints]).astype(float)


def test_cli_writes_commands_with_flags_and_residuals(ur5_files, tmp_path, capsys):
    """Exit 0; the flagged rows (a wrist singularity) are named in the warning by their line;
    COMMANDS.csv's residual columns equal Pinocchio's evaluation of the calibrated URDF at the
    commands against the nominal URDF at the targets (in mm and deg as asked)."""
    f = ur5_files["folder"]
    out = tmp_path / "c.csv"
    code, stdout, err = _run(["compensate", "--result", f / "r.json", "--data",
                              f / "targets.csv", "--out", out, "--length-unit", "mm"], capsys)  # fmt: skip
    assert code == 0, err
    assert "reached 3 of 5, 2 singular" in stdout and "d1, theta1" in stdout
    assert "2 of 5 target(s) not reached: row 3 (singular), row 6 (singular)" in err
    table, q = _read_commands(out, ur5_files["joints"])
    assert list(table["converged"]) == [1, 0, 1, 1, 0]
    assert table["reason"][1].startswith("singular: ") and "wrist_" in table["reason"][1]
    assert table["reason"][0] == ""
    joints = ur5_files["joints"]
    tip = ur5_files["chain"].tip_link
    cal, nominal = _Pin(f / "cal.urdf", joints), _Pin(ur5_files["chain"].urdf_path, joints)
    dp, dr = _pose_errors(cal.pose(tip, q), nominal.pose(tip, ur5_files["qd"]))
    assert dp[1] > 1e-6  # a real residual to compare
    np.testing.assert_allclose(table["position_error"], dp * 1e3, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(table["rotation_error"], dr, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(
        table["correction"], np.abs(q - ur5_files["qd"]).max(axis=1), rtol=1e-12
    )


def test_cli_units_and_marker(ur5_files, tmp_path, capsys):
    """Targets in degrees with --angle-unit deg give the commands of the same targets in
    radians, in degrees; --marker 1 --positions-only reaches the marker's point."""
    f = ur5_files["folder"]
    deg = tmp_path / "deg.csv"
    rows = np.degrees(ur5_files["qd"])
    deg.write_text(",".join(ur5_files["joints"]) + "\n"
                   + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n")  # fmt: skip
    base = ["compensate", "--result", f / "r.json", "--quiet"]
    assert _run([*base, "--data", f / "targets.csv", "--out", tmp_path / "rad.csv"], capsys)[0] == 0
    assert _run([*base, "--data", deg, "--angle-unit", "deg", "--out", tmp_path / "d.csv"],
                capsys)[0] == 0  # fmt: skip
    _, q_rad = _read_commands(tmp_path / "rad.csv", ur5_files["joints"])
    _, q_deg = _read_commands(tmp_path / "d.csv", ur5_files["joints"])
    np.testing.assert_allclose(np.radians(q_deg), q_rad, atol=1e-9)
    out = tmp_path / "m.csv"
    assert _run([*base, "--data", f / "targets.csv", "--marker", "1", "--positions-only",
                 "--out", out], capsys)[0] == 0  # fmt: skip
    table, q = _read_commands(out, ur5_files["joints"])
    assert np.all(table["converged"] == 1)
    saved = read_result(f / "r.json")
    joints, tip = ur5_files["joints"], ur5_files["chain"].tip_link
    M = saved.markers[0]
    cal, nominal = _Pin(f / "cal.urdf", joints), _Pin(ur5_files["chain"].urdf_path, joints)
    reached = (cal.pose(tip, q) @ M)[:, :3, 3]
    wanted = (nominal.pose(tip, ur5_files["qd"]) @ M)[:, :3, 3]
    assert np.abs(reached - wanted).max() < 1e-9


BAD = [
    # (what, argv (placeholders), phrase in the error)
    ("missing joint column", ["--data", "{nojoint}"], "joint column(s) ['elbow_joint'] missing"),
    ("degrees read as rad", ["--data", "{deg}"], "look like degrees: give --angle-unit deg"),
    ("mm read as m", ["--poses", "{mm}"], "give --length-unit with the file's unit"),
    ("unit quaternion", ["--poses", "{badquat}"], "row 3, columns qx,qy,qz,qw"),
    ("pose column", ["--poses", "{targets}"], "pose column(s) ['x', 'y', 'z', 'qx'"),
    ("unreadable RESULT.json", ["--data", "{targets}", "--result", "{garbage}"], "garbage.json"),
    ("missing RESULT.json", ["--data", "{targets}", "--result", "{missing}"], "file not found"),
    ("existing --out", ["--data", "{targets}", "--out", "{existing}"], "exists; pass --force"),
    ("--out is an input", ["--data", "{targets}", "--out", "{targets}"], "is also an input file"),
    ("--out in no folder", ["--data", "{targets}", "--out", "{nodir}"], "does not exist"),
    ("--seed with --data", ["--data", "{targets}", "--seed", "0,0,0,0,0,0"], "--poses only"),
    ("--marker beyond", ["--data", "{targets}", "--marker", "2"], "has 1 marker(s)"),
    ("--marker 0", ["--data", "{targets}", "--marker", "0"], "give 1 to 1"),
    ("--max-correction", ["--data", "{targets}", "--max-correction", "-1"], "a number > 0"),
    ("--max-correction nan", ["--data", "{targets}", "--max-correction", "nan"], "(or inf)"),
]


@pytest.mark.parametrize("what, argv, phrase", BAD, ids=[b[0] for b in BAD])
def test_cli_bad_input_is_one_line_exit_2_and_writes_nothing(
    ur5_files, tmp_path, capsys, what, argv, phrase
):
    """Every bad input: one ``kalibrot-pin: error:`` line naming the file, row or column, exit
    2, no file created or changed (the targets, an existing --out)."""
    f = ur5_files["folder"]
    joints = ur5_files["joints"]
    (tmp_path / "nojoint.csv").write_text(
        ",".join(j for j in joints if j != "elbow_joint") + "\n0,0,0,0,0\n"
    )
    (tmp_path / "deg.csv").write_text(",".join(joints) + "\n10,-60,80,-40,60,30\n")
    pose = "x,y,z,qx,qy,qz,qw\n"
    (tmp_path / "mm.csv").write_text(pose + "400,100,300,0,0,0,1\n")
    (tmp_path / "badquat.csv").write_text(pose + "0.4,0.1,0.3,0,0,0,1\n0.4,0.1,0.3,0,0,0,3\n")
    (tmp_path / "targets.csv").write_text((f / "targets.csv").read_text())
    (tmp_path / "garbage.json").write_text("{not json")
    (tmp_path / "existing.csv").write_text("keep me\n")
    names = {n: tmp_path / f"{n}.csv" for n in ("nojoint", "deg", "mm", "badquat", "targets",
                                                 "existing")}  # fmt: skip
    names.update(garbage=tmp_path / "garbage.json", missing=tmp_path / "missing.json",
                 nodir=tmp_path / "nodir" / "c.csv")  # fmt: skip
    args = [a.format(**{k: str(v) for k, v in names.items()}) for a in argv]
    full = ["compensate", "--result", str(f / "r.json"), "--out", str(tmp_path / "c.csv")]
    full += args  # a later --result / --out wins
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    code, _, err = _run(full, capsys)
    assert code == 2, err
    lines = err.strip().splitlines()
    errors = [line for line in lines if line.startswith("kalibrot-pin: error: ")]
    assert len(errors) == 1, lines
    assert phrase in errors[0]
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_cli_force_replaces_and_examples_in_help(ur5_files, tmp_path, capsys):
    """--force replaces an existing --out; the help ends with runnable examples."""
    f = ur5_files["folder"]
    out = tmp_path / "c.csv"
    out.write_text("old\n")
    argv = ["compensate", "--result", f / "r.json", "--data", f / "targets.csv", "--out", out]
    assert _run([*argv, "--quiet", "--force"], capsys)[0] == 0
    assert out.read_text().startswith(",".join(ur5_files["joints"]))
    code, stdout, _ = _run(["compensate", "--help"], capsys)
    assert code == 0
    tail = stdout.rstrip().split("examples:\n")[-1].splitlines()
    assert 2 <= len(tail) <= 4
    assert all(line.startswith("  kalibrot-pin compensate ") for line in tail)


# --------------------------------------------------------------------------- the reader
def test_read_configurations_units_lines_and_columns(tmp_path):
    """Degrees and millimetres to SI; line numbers of the file in messages; poses need every
    joint column or none; ignored columns are named once."""
    path = tmp_path / "t.csv"
    path.write_text("# a comment\na,b,stamp\n90,1000,7\n-45,-500,8\n")
    with pytest.warns(DataWarning, match=r"ignoring column\(s\) \['stamp'\]"):
        got = read_configurations(path, joint_names=["a", "b"], angle_unit="deg",
                                  length_unit="mm", prismatic_joints=["b"])  # fmt: skip
    np.testing.assert_allclose(got.q, [[math.pi / 2, 1.0], [-math.pi / 4, -0.5]])
    assert list(got.rows) == [3, 4] and got.positions is None
    path.write_text("a,b,x,y,z,qx,qy,qz,qw\n0,0,1,2,3,0,0,0,1\n0,,1,2,3,0,0,0,1\n")
    with pytest.raises(DatasetError, match=r"t.csv, row 3"):
        read_configurations(path, joint_names=["a", "b"], poses=True)
    path.write_text("a,x,y,z,qx,qy,qz,qw\n0,1,2,3,0,0,0,1\n")
    with pytest.raises(DatasetError, match=r"\['b'\] missing \(the starting configurations"):
        read_configurations(path, joint_names=["a", "b"], poses=True)
    path.write_text("point,x,y,z,qx,qy,qz,qw\nA,,2,3,0,0,0,1\n")  # a contact row's empty cell
    with pytest.warns(DataWarning), pytest.raises(DatasetError, match="row 2, column 'x'"):
        read_configurations(path, joint_names=["a", "b"], poses=True)
    path.write_text("x,y,z,qx,qy,qz,qw\n1,2,3,0,0,0.7071068,0.7071068\n")
    got = read_configurations(path, joint_names=["a", "b"], poses=True, length_unit="cm")
    assert got.q is None
    np.testing.assert_allclose(got.positions, [[0.01, 0.02, 0.03]])
    np.testing.assert_allclose(got.rotations[0], se3.rot_z(math.pi / 2), atol=1e-6)


def test_a_prismatic_joint_is_compensated_in_metres(stanford, tmp_path):
    """The Stanford arm (a prismatic third joint), calibrated from poses: the commands put the
    calibrated arm's tool (Pinocchio on its generated URDF) on the nominal poses; a bound of
    0.1 mm on the prismatic joint holds it there and the reason says so in metres."""
    from kalibrot_pin.urdf import urdf_from_dh

    nominal = stanford.replace(
        joint_limits=[[-math.pi, math.pi]] * 2 + [[0.0, 0.5]] + [[-math.pi, math.pi]] * 3
    )
    truth = perturb_model(nominal, rng=4)
    q = random_configurations(nominal, 80, rng=5)
    data = simulate_measurements(truth, q, orientation=True, noise_position=1e-6, rng=6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(nominal, data)
    for name, model in (("cal", result.model), ("nom", nominal)):
        (tmp_path / f"{name}.urdf").write_text(urdf_from_dh(model))
    cal, nom = (_Pin(tmp_path / f"{n}.urdf", nominal.joint_names) for n in ("cal", "nom"))
    inner = np.array([[-2.5, 2.5]] * 2 + [[0.1, 0.4]] + [[-2.5, 2.5]] * 3)
    qd = random_configurations(inner, 20, rng=7)
    qd = qd[_well_conditioned(nom, "tool", qd)]
    comp = compensate(result, qd, warn=False)
    assert comp.converged.all() and np.abs(comp.correction[:, 2]).max() > 1e-4
    dp, dr = _pose_errors(cal.pose("tool", comp.commands), nom.pose("tool", qd))
    assert dp.max() < 1e-9 and dr.max() < 1e-9
    bound = [0.1, 0.1, 1e-4, 0.1, 0.1, 0.1]
    held = compensate(result, qd, max_correction=bound, warn=False)
    k = int(np.argmax(np.abs(comp.correction[:, 2])))
    assert not held.converged[k] and "(0.0001 m)" in held.reasons[k]
    assert abs(held.correction[k, 2]) <= 1e-4 + 1e-12

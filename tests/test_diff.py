"""What a calibration changed in a URDF: rpy near the nominal, joint-origin changes, their std.

The std of the changes is checked against a Monte Carlo oracle (the map from parameters to
joint origins evaluated on samples of the parameters' distribution); the zero offset of a
joint against a pure ``theta`` change; the two ways of computing the changes (from two
URDF files, from the chain and the calibrated model) against each other.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_urdf import serial_xml

from kalibrot_pin import cli
from kalibrot_pin.data import perturb_model
from kalibrot_pin.exceptions import FrameNotFound, URDFError
from kalibrot_pin.geometry import log3, matrix_from_rpy
from kalibrot_pin.urdf import (
    calibrated_urdf_text,
    calibration_origin_changes,
    dh_from_urdf,
    format_origin_changes,
    load_robot_chain,
    nearest_rpy,
    urdf_origin_changes,
    write_calibrated_urdf,
)

# j2 sits at pitch 1.5708 (just past 90 deg): the principal rpy of its rotation is (pi, ., pi)
PITCHED = serial_xml(
    [
        ("revolute", (0, 0, 0.1), (0, 0, 0), (0, 0, 1)),
        ("revolute", (0.3, 0, 0), (0, 1.5708, 0), (0, 0, 1)),
        ("revolute", (0, 0, 0.2), (0, 0, 0), (0, 0, 1)),
    ]
)


def written_rpy(text: str, joint: str) -> np.ndarray:
    m = re.search(rf'<joint name="{joint}".*?<origin [^>]*rpy="([^"]*)"', text, re.S)
    assert m, joint
    return np.array([float(v) for v in m.group(1).split()])


def moved(model, name: str, step: float):
    x = model.vector.copy()
    x[model.parameter_names.index(name)] += step
    return model.with_vector(x)


# ----------------------------------------------------------------------------- rpy
def test_nearest_rpy_of_a_half_degree_change_past_pitch_90():
    # the triple: a 0.53 deg change of "0 1.5708 0", written as its other branch
    R = matrix_from_rpy(np.array([-3.1155, 1.5615, -3.1155]))
    R0 = matrix_from_rpy(np.array([0.0, 1.5708, 0.0]))
    assert math.degrees(np.linalg.norm(log3(R0.T @ R))) == pytest.approx(0.532, abs=1e-3)
    rpy = nearest_rpy(R, (0.0, 1.5708, 0.0))
    np.testing.assert_allclose(rpy, [0.0261, 1.5801, 0.0261], atol=1e-4)
    np.testing.assert_allclose(matrix_from_rpy(rpy), R, atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-4.0, 4.0), min_size=3, max_size=3),
    st.lists(st.floats(-7.0, 7.0), min_size=3, max_size=3),
)
def test_nearest_rpy_is_an_equivalent_triple_nearest_the_reference(rpy, ref):
    R = matrix_from_rpy(np.array(rpy))
    out = nearest_rpy(R, ref)
    np.testing.assert_allclose(matrix_from_rpy(out), R, atol=1e-12)
    # no other exact triple (either branch, any 2 pi shifts) is nearer the reference
    gap = np.max(np.abs(out - np.array(ref)))
    r, p, y = out
    for cand in (np.array([r, p, y]), np.array([r + np.pi, np.pi - p, y + np.pi])):
        for shift in np.ndindex(3, 3, 3):
            c = cand + 2 * np.pi * (np.array(shift) - 1)
            assert np.max(np.abs(c - np.array(ref))) >= gap - 1e-9


def test_calibrated_urdf_keeps_the_rpy_branch_of_the_nominal():
    chain = dh_from_urdf(PITCHED, "tip")
    # d1 moves j2's origin without turning it: its rpy must stay what the file wrote
    text = calibrated_urdf_text(chain, moved(chain.model, "d1", 1e-3))
    np.testing.assert_allclose(written_rpy(text, "j2"), [0.0, 1.5708, 0.0], atol=1e-12)
    # a 0.5 deg zero offset of j2 turns it about its own axis: a triple near the nominal
    text = calibrated_urdf_text(chain, moved(chain.model, "theta2", math.radians(0.5)))
    rpy = written_rpy(text, "j2")
    assert np.max(np.abs(rpy - [0.0, 1.5708, 0.0])) < math.pi / 2  # not the (pi, ., pi) branch
    np.testing.assert_allclose(rpy, nearest_rpy(matrix_from_rpy(rpy), (0.0, 1.5708, 0.0)))


# ----------------------------------------------------------------------------- changes
def test_a_theta_change_is_the_zero_offset_of_its_joint_only():
    chain = dh_from_urdf(PITCHED, "tip")
    for k, joint in enumerate(("j1", "j2", "j3")):
        changes = calibration_origin_changes(chain, moved(chain.model, f"theta{k + 1}", 2e-3))
        assert [c.joint for c in changes] == [joint]
        (c,) = changes
        assert c.zero_offset == pytest.approx(2e-3, rel=1e-9)
        assert np.abs(c.translation).max() < 1e-15 and c.rotation_angle < 1e-12


def test_changes_from_files_equal_changes_from_the_model(tmp_path):
    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, rng=3)
    marker = np.array([0.01, -0.02, 0.1])
    out = write_calibrated_urdf(chain, true, tmp_path / "cal.urdf", markers=[marker])
    from_files = urdf_origin_changes(chain.urdf_path, out)
    from_model = calibration_origin_changes(chain, true)
    changed = [c for c in from_files if c.status == "changed"]
    assert [c.joint for c in changed] == [c.joint for c in from_model]
    for a, b in zip(changed, from_model, strict=True):
        np.testing.assert_allclose(a.translation, b.translation, atol=1e-12)
        np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-12)
        assert a.zero_offset == pytest.approx(b.zero_offset, abs=1e-12)
    added = [c for c in from_files if c.status == "added"]
    assert [(c.joint, c.parent) for c in added] == [("marker_1_joint", "tool0")]
    np.testing.assert_allclose(added[0].new[:3, 3], marker, atol=1e-15)
    # --tip keeps the chain and what hangs below its tip; a URDF against itself: nothing
    on_chain = urdf_origin_changes(chain.urdf_path, out, tip="tool0")
    assert [c.joint for c in on_chain] == [c.joint for c in from_files]
    assert (
        urdf_origin_changes(chain.urdf_path, out, tip="wrist_1_link")[-1].joint == "wrist_1_joint"
    )
    assert urdf_origin_changes(chain.urdf_path, chain.urdf_path) == ()
    with pytest.raises(FrameNotFound, match=r"unknown tip link or joint 'nope'; available: "):
        urdf_origin_changes(chain.urdf_path, out, tip="nope")


def features(change) -> np.ndarray:
    offset = 0.0 if change.zero_offset is None else change.zero_offset
    return np.r_[change.translation, change.rotation_angle, offset]


def test_std_of_the_changes_matches_monte_carlo():
    chain = load_robot_chain("ur5")
    calibrated = perturb_model(chain.model, rng=4)
    rng = np.random.default_rng(0)
    names = [n for n in chain.model.parameter_names if not n.startswith(("d1", "theta1"))]
    A = rng.normal(size=(len(names), len(names)))
    C = (A @ A.T / len(names) + np.eye(len(names))) * (2e-5) ** 2  # correlated, ~20 um / urad
    with_std = calibration_origin_changes(chain, calibrated, covariance=C, covariance_names=names)
    idx = [calibrated.parameter_names.index(n) for n in names]
    samples = []
    for dx in rng.multivariate_normal(np.zeros(len(names)), C, size=150):
        x = calibrated.vector.copy()
        x[idx] += dx
        sample = calibration_origin_changes(chain, calibrated.with_vector(x))
        assert [c.joint for c in sample] == [c.joint for c in with_std]
        samples.append([features(c) for c in sample])
    empirical = np.std(np.array(samples), axis=0, ddof=1)  # (joints, 5)
    checked = 0
    for k, c in enumerate(with_std):
        offset = 0.0 if c.zero_offset_std is None else c.zero_offset_std
        reported = np.r_[c.translation_std, c.rotation_std, offset]
        moving = empirical[k] > 1e-12  # d1, theta1 are not in C: what only they move is fixed
        assert np.all(reported[~moving] < 1e-12), (c.joint, reported)
        ratio = reported[moving] / empirical[k][moving]
        assert np.all((ratio > 0.75) & (ratio < 1.33)), (c.joint, ratio)
        checked += int(moving.sum())
    assert checked >= 25


def test_std_of_the_tool_pose_and_ignored_names():
    chain = load_robot_chain("ur5")
    cal = perturb_model(chain.model, rng=5)
    names = ["tool_x", "tool_rz", "marker1_x"]  # the marker does not move the URDF
    C = np.diag([1e-4, 1e-3, 5.0]) ** 2
    (tool,) = [c for c in calibration_origin_changes(chain, cal, covariance=C,
                                                      covariance_names=names)
               if c.joint == "wrist_3_link-tool0_fixed_joint"]  # fmt: skip
    # tool_x moves the tool's origin by 0.1 mm along one direction; tool_rz turns it in place
    assert np.linalg.norm(tool.translation_std) == pytest.approx(1e-4, rel=1e-4)
    with pytest.raises(URDFError, match=r"`covariance` has shape \(3, 3\) but 2"):
        calibration_origin_changes(chain, cal, covariance=C, covariance_names=names[:2])


def test_format_in_mm_and_degrees_with_std():
    chain = dh_from_urdf(PITCHED, "tip")
    cal = moved(moved(chain.model, "theta2", math.radians(0.25)), "d1", 1.5e-3)
    C = np.diag([1e-5, 2e-5]) ** 2
    text = format_origin_changes(
        calibration_origin_changes(chain, cal, covariance=C, covariance_names=["d1", "theta2"])
    )
    lines = text.splitlines()
    assert lines[0].split()[:3] == ["joint", "type", "dx"]
    assert lines[0].endswith("zero offset [deg]")  # the units in the header
    j2 = next(line for line in lines if line.startswith("j2 "))
    assert "1.500 ± 0.010" in j2  # dz [mm] of the d1 change, 1 sigma of 10 um
    assert j2.rstrip().endswith(" 0.250 ± 0.001")  # the zero offset [deg]
    assert lines[-1] == "(± one standard deviation)"
    assert format_origin_changes(()) == "no joint origin changed"


# ----------------------------------------------------------------------------- command line
def test_cli_diff(tmp_path, capsys):
    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, rng=3)
    cal = write_calibrated_urdf(chain, true, tmp_path / "cal.urdf", markers=[(0, 0, 0.1)])
    assert cli.main(["diff", "--robot", "ur5", str(cal)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"{cal} against ") and out[0].endswith("ur5_robot.urdf:")
    rows = {line.split()[0]: line for line in out[2:]}
    expected = {c.joint: c for c in calibration_origin_changes(chain, true)}
    assert set(expected) <= set(rows)
    lift = rows["shoulder_lift_joint"].split()
    c = expected["shoulder_lift_joint"]
    assert float(lift[2]) == pytest.approx(c.translation[0] * 1e3, abs=6e-4)
    assert out[1].endswith("zero offset [deg]")  # units in the header, none in the cells
    assert float(lift[-1]) == pytest.approx(math.degrees(c.zero_offset), abs=6e-4)
    assert out[-1].startswith("added: marker_1_joint (fixed, tool0 -> marker_1): xyz 0.000")
    nominal = str(chain.urdf_path)
    assert cli.main(["diff", nominal, str(cal), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {d["joint"] for d in data} == {*expected, "marker_1_joint"}


@pytest.mark.parametrize(
    "argv, phrase",
    [
        (["diff", "a.urdf"], "diff: give one nominal and one calibrated URDF (--urdf "),
        (["diff", "--robot", "ur5", "a.urdf", "b.urdf"], "got --robot ur5 and 2 URDF file(s)"),
        (["diff", "--urdf", "a.urdf"], "calibrated CALIBRATED.urdf; or NOMINAL.urdf CALIBRATED"),
        (["diff", "--calibrated", "a.urdf", "b.urdf", "c.urdf"], "got --calibrated a.urdf and 2"),
        (["diff", "missing.urdf", "other.urdf"], "URDF file not found: missing.urdf"),
    ],
)
def test_cli_diff_bad_input(argv, phrase, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("kalibrot-pin: error: ") and phrase in err[0]


def test_cli_diff_help(capsys):
    assert cli.main(["diff", "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: kalibrot-pin diff") and "--tip LINK" in out


def test_diff_of_two_different_robots_is_an_error(capsys):
    """A UR5 against a Panda gave a table of every joint removed and added, exit 0."""
    from kalibrot_pin.cli import main
    from kalibrot_pin.urdf import load_robot_description

    ur5, panda = (load_robot_description(r).urdf_path for r in ("ur5", "panda"))
    assert main(["diff", str(ur5), str(panda)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("kalibrot-pin: error: ") and "share no joint name" in err
    assert len(err.strip().splitlines()) == 1

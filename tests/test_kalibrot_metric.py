"""Kalibrot's printed cost (``kalibrot_metric``) and its quaternion sign rule, without its files.

The figures on Kalibrot's own test files are in ``tests/test_kalibrot_datasets.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kalibrot_pin.data.csv import read_kalibrot_pair
from kalibrot_pin.data.paper import kalibrot_metric, kalibrot_quaternions
from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.geometry import exp3, quat_from_matrix, rot_x, rot_y, rot_z
from kalibrot_pin.model import DHModel, forward_kinematics

ARM = DHModel([[0.0, 0.0, 1.0, 0.0]], "r")  # one revolute joint about z, a 1 m link


def _branch_oracle(R: np.ndarray) -> np.ndarray:
    """Textbook (Shepperd) quaternion formulas, one branch per case of the rule (x, y, z, w)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 1e-12:
        w = math.sqrt(1 + tr) / 2
        return np.array(
            [
                (R[2, 1] - R[1, 2]) / (4 * w),
                (R[0, 2] - R[2, 0]) / (4 * w),
                (R[1, 0] - R[0, 1]) / (4 * w),
                w,
            ]
        )
    if R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        x = math.sqrt(1 + R[0, 0] - R[1, 1] - R[2, 2]) / 2
        return np.array(
            [
                x,
                (R[0, 1] + R[1, 0]) / (4 * x),
                (R[0, 2] + R[2, 0]) / (4 * x),
                (R[2, 1] - R[1, 2]) / (4 * x),
            ]
        )
    if R[1, 1] > R[2, 2]:
        y = math.sqrt(1 - R[0, 0] + R[1, 1] - R[2, 2]) / 2
        return np.array(
            [
                (R[0, 1] + R[1, 0]) / (4 * y),
                y,
                (R[1, 2] + R[2, 1]) / (4 * y),
                (R[0, 2] - R[2, 0]) / (4 * y),
            ]
        )
    z = math.sqrt(1 - R[0, 0] - R[1, 1] + R[2, 2]) / 2
    return np.array(
        [
            (R[0, 2] + R[2, 0]) / (4 * z),
            (R[1, 2] + R[2, 1]) / (4 * z),
            z,
            (R[1, 0] - R[0, 1]) / (4 * z),
        ]
    )


def test_the_metric_of_a_hand_computed_case():
    # two configurations of the 1 m arm: q = 0 (tool at x = 1, identity rotation) and
    # q = pi/2 (tool at y = 1, a quarter turn about z: quaternion (0, 0, s, s), s = sqrt(1/2))
    Q = [[0.0], [np.pi / 2]]
    s = math.sqrt(0.5)
    P_m = np.array(
        [
            [1.1, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],  # 0.1 m off in x
            [0.0, 1.0, 0.2, 0.0, 0.0, 0.7, 0.7],  # 0.2 m off in z, quaternion (0, 0, .7, .7)
        ]
    )
    quat = (0.7 - s) ** 2
    expected_all = (0.1**2 + 0.2**2 + 2 * quat) / 2
    assert kalibrot_metric(ARM, Q, P_m) == pytest.approx(expected_all, rel=1e-12)
    assert kalibrot_metric(ARM, Q, P_m, variant="aligned") == pytest.approx(expected_all, rel=1e-12)
    # Kalibrot's 1-based dim and the component names agree; the other components are ignored
    assert kalibrot_metric(ARM, Q, P_m, [1, 2, 6, 7]) == pytest.approx((0.1**2 + 2 * quat) / 2)
    assert kalibrot_metric(ARM, Q, P_m, ("x", "y", "qz", "qw")) == kalibrot_metric(
        ARM, Q, P_m, [1, 2, 6, 7]
    )
    assert kalibrot_metric(ARM, Q, P_m, ["z"]) == pytest.approx(0.2**2 / 2)
    # the weights multiply the residual: a scalar, per component, per point and component
    assert kalibrot_metric(ARM, Q, P_m, ["x", "z"], W=3.0) == pytest.approx(9 * (0.01 + 0.04) / 2)
    assert kalibrot_metric(ARM, Q, P_m, ["x", "z"], W=[2.0, 0.0]) == pytest.approx(4 * 0.01 / 2)
    per_point = [[1.0, 0.0], [0.0, 10.0]]
    assert kalibrot_metric(ARM, Q, P_m, ["x", "z"], W=per_point) == pytest.approx(
        (0.01 + 100 * 0.04) / 2
    )
    # no 1/2 and not a sum: the mean over points of the squared residual
    assert kalibrot_metric(ARM, Q[:1], P_m[:1], ["x"]) == pytest.approx(0.01)


def test_the_sign_rule_on_each_branch():
    deg = np.radians
    # trace > 0: the w branch, w > 0 (also for a rotation about -x)
    np.testing.assert_allclose(kalibrot_quaternions(np.eye(3)), [0, 0, 0, 1], atol=1e-15)
    h = deg(119.0) / 2
    np.testing.assert_allclose(
        kalibrot_quaternions(rot_x(-deg(119.0))), [-math.sin(h), 0, 0, math.cos(h)], atol=1e-14
    )
    # trace <= 0: the largest diagonal entry's component is positive and w may be negative
    h = deg(150.0) / 2
    for rot, k in ((rot_x, 0), (rot_y, 1), (rot_z, 2)):
        q = kalibrot_quaternions(rot(-deg(150.0)))
        want = np.zeros(4)
        want[k], want[3] = math.sin(h), -math.cos(h)
        np.testing.assert_allclose(q, want, atol=1e-14)
        # this package's own quaternion has w >= 0: the opposite sign
        np.testing.assert_allclose(quat_from_matrix(rot(-deg(150.0))), -want, atol=1e-14)
    # a batch keeps its shape
    assert kalibrot_quaternions(np.stack([np.eye(3)] * 5)).shape == (5, 4)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
        lambda v: np.linalg.norm(v) > 1e-3
    ),
    st.floats(0.0, math.pi),
)
def test_the_sign_rule_is_the_branch_formula_of_the_rule(axis, angle):
    R = exp3(np.asarray(axis) / np.linalg.norm(axis) * angle)
    q = kalibrot_quaternions(R)
    np.testing.assert_allclose(q, _branch_oracle(R), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-12)
    # the same rotation as this package's quaternion, up to sign
    ours = quat_from_matrix(R)
    assert abs(abs(float(q @ ours)) - 1.0) < 1e-12


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_the_aligned_variant_ignores_quaternion_signs(seed):
    rng = np.random.default_rng(seed)
    arm = DHModel([[0.1, 0.3, 0.5, 1.2], [0.0, -0.4, 0.4, -2.0], [0.2, 0.0, 0.3, 0.7]], "rrr")
    Q = rng.uniform(-np.pi, np.pi, (40, 3))
    fk = forward_kinematics(arm, Q)
    q_meas = quat_from_matrix(fk.rotations) + rng.normal(0, 0.05, (40, 4))  # raw, noisy
    P_m = np.concatenate([fk.positions + rng.normal(0, 0.01, (40, 3)), q_meas], axis=1)
    flipped = P_m.copy()
    rows = rng.random(40) < 0.5
    flipped[rows, 3:] *= -1
    aligned = kalibrot_metric(arm, Q, P_m, variant="aligned")
    assert kalibrot_metric(arm, Q, flipped, variant="aligned") == pytest.approx(aligned, rel=1e-12)
    # an oracle with this package's own quaternion sign (w >= 0), aligned the same way
    ours = quat_from_matrix(fk.rotations)
    ours[np.sum(ours * P_m[:, 3:], axis=1) < 0] *= -1
    r = P_m - np.concatenate([fk.positions, ours], axis=1)
    assert aligned == pytest.approx(np.mean(np.sum(r**2, axis=1)), rel=1e-12)
    # Kalibrot's own variant is never below the aligned one, and equal without quaternions
    assert kalibrot_metric(arm, Q, P_m) >= aligned - 1e-15
    assert kalibrot_metric(arm, Q, flipped, ["x", "y", "z"]) == kalibrot_metric(
        arm, Q, P_m, ["x", "y", "z"], variant="aligned"
    )


def test_the_kalibrot_variant_jumps_where_a_model_quaternion_changes_branch():
    # the arm's rotation about z by q: the w branch while trace = 1 + 2 cos q > 1e-12, the z
    # branch (z > 0) beyond; at q = -120 deg the quaternion (0, 0, -sin 60, cos 60) turns
    # into (0, 0, sin 60, -cos 60). One configuration of M sits there; the measured poses
    # are the model's at theta1 = 0. Moving theta1 across the boundary by 2e-9 rad moves
    # that point's model quaternion from q to -q: the cost jumps by |2 q|^2 / M = 4 / M.
    M = 10
    Q = np.linspace(-np.radians(120.0), np.radians(100.0), M)[:, None]
    fk = forward_kinematics(ARM, Q)
    P_m = np.concatenate([fk.positions, quat_from_matrix(fk.rotations)], axis=1)
    before = ARM.with_vector([0.0, 1e-9, 1.0, 0.0])  # w branch at the first point
    after = ARM.with_vector([0.0, -1e-9, 1.0, 0.0])  # z branch there
    assert kalibrot_metric(before, Q, P_m) < 1e-15
    assert kalibrot_metric(after, Q, P_m) == pytest.approx(4.0 / M, rel=1e-8)
    only_z_w = kalibrot_metric(after, Q, P_m, ["qz", "qw"])
    assert only_z_w == pytest.approx(4.0 / M, rel=1e-8)  # qx = qy = 0: all of it in qz, qw
    # the aligned variant does not see the branch
    assert kalibrot_metric(after, Q, P_m, variant="aligned") < 1e-15
    assert kalibrot_metric(after, Q, P_m, ["x", "y", "z"]) < 1e-15


def test_bad_input_is_named():
    Q = np.zeros((3, 1))
    P_m = np.zeros((3, 7))
    P_m[:, 6] = 1.0
    with pytest.raises(DatasetError, match=r"`P_m` must have shape \(3, 7\), got \(3, 6\)"):
        kalibrot_metric(ARM, Q, P_m[:, :6])
    with pytest.raises(DatasetError, match=r"transpose Kalibrot's 7 x m P_m"):
        kalibrot_metric(ARM, np.zeros((4, 1)), np.zeros((7, 4)))
    with pytest.raises(DatasetError, match=r"`Q` must have shape \(M, 1\)"):
        kalibrot_metric(ARM, np.zeros((3, 2)), P_m)
    with pytest.raises(DatasetError, match="row 1, component y: value is not finite"):
        bad = P_m.copy()
        bad[1, 1] = np.nan
        kalibrot_metric(ARM, Q, bad)
    with pytest.raises(ProblemError, match="1-based index 1..7"):
        kalibrot_metric(ARM, Q, P_m, [0, 1])
    with pytest.raises(ProblemError, match="unknown component 'rz'"):
        kalibrot_metric(ARM, Q, P_m, ["x", "rz"])
    with pytest.raises(ProblemError, match="given twice"):
        kalibrot_metric(ARM, Q, P_m, ["x", 1])
    with pytest.raises(ProblemError, match="variant"):
        kalibrot_metric(ARM, Q, P_m, variant="sign")  # type: ignore[arg-type]
    with pytest.raises(ProblemError, match=r"`W` must be .* \(2,\) or \(3, 2\)"):
        kalibrot_metric(ARM, Q, P_m, ["x", "y"], W=[1.0, 1.0, 1.0])
    with pytest.raises(DatasetError, match=r"\(M, 3, 3\)"):
        kalibrot_quaternions(np.eye(4))


def test_read_kalibrot_pair_names_the_tolerance_noisy_quaternions_need(tmp_path):
    # Kalibrot's noisy pose files add noise of 0.05 to every quaternion component, not renormalised
    q_csv, p_csv = tmp_path / "Q_3r_3.csv", tmp_path / "P_m_3r_3.csv"
    q_csv.write_text("q1,q2,q3\n0,0,0\n0.1,0.2,0.3\n0.2,0.1,0.0\n")
    p_csv.write_text(
        "x,y,z,qx,qy,qz,qw\n"
        "3.5,0.0,0.0,0.0,0.0,0.0,1.0\n"
        "3.4,1.1,0.0,0.05,-0.06,0.17,0.95\n"  # norm 0.968246
        "3.3,1.0,0.0,0.1,0.0,0.2,1.1\n"  # norm 1.12250: the largest, 0.1225 off
    )
    with pytest.raises(DatasetError) as err:
        read_kalibrot_pair(q_csv, p_csv)
    assert str(err.value) == (
        f"{p_csv}, row 3, columns qx,qy,qz,qw: quaternion norm 0.968246; expected a unit "
        "quaternion (|norm - 1| <= 0.001); the largest |norm - 1| in the file is 0.122: "
        "quaternion_tolerance=0.2 accepts and renormalises them (read_kalibrot_pair's "
        "argument, or measurements.quaternion_tolerance in a dataset.json)"
    )
    data = read_kalibrot_pair(q_csv, p_csv, quaternion_tolerance=0.2)
    np.testing.assert_allclose(np.linalg.det(data.rotations), 1.0)
    p_csv.write_text(
        p_csv.read_text().replace("1.1\n", "0.0\n").replace(",0.1,0.0,0.2,", ",0.0,0.0,0.0,")
    )
    with pytest.raises(DatasetError, match=r"row 4 is 1 off: not a quaternion\?"):
        read_kalibrot_pair(q_csv, p_csv, quaternion_tolerance=0.2)

import numpy as np
import pinocchio as pin
from hypothesis import given, settings
from hypothesis import strategies as st

from kalibrot_pin.geometry import se3

vectors = st.lists(st.floats(-np.pi, np.pi), min_size=3, max_size=3).map(np.array)


@settings(max_examples=200, deadline=None)
@given(vectors)
def test_exp_log_match_pinocchio(w):
    R = se3.exp3(w)
    np.testing.assert_allclose(R, pin.exp3(w), atol=1e-13)
    np.testing.assert_allclose(se3.exp3(se3.log3(R)), R, atol=1e-9)
    np.testing.assert_allclose(se3.log3(R), pin.log3(R), atol=1e-6)
    np.testing.assert_allclose(se3.jr_inv(se3.log3(R)), pin.Jlog3(R), atol=1e-6)


def test_log_near_pi_and_zero():
    for angle in (np.pi, np.pi - 1e-9, np.pi - 1e-4, 1e-12, 0.0):
        for axis in (
            np.array([1.0, 0, 0]),
            np.array([0, 1.0, 1.0]) / np.sqrt(2),
            np.array([0.3, -0.5, 0.8]),
        ):
            axis = axis / np.linalg.norm(axis)
            R = se3.exp3(angle * axis)
            np.testing.assert_allclose(se3.exp3(se3.log3(R)), R, atol=1e-10)
            assert abs(np.linalg.norm(se3.log3(R)) - angle) < 1e-8


@settings(max_examples=200, deadline=None)
@given(vectors)
def test_quaternion_and_rpy_round_trips(w):
    R = se3.exp3(w)
    q = se3.quat_from_matrix(R)
    assert q[3] >= 0
    np.testing.assert_allclose(se3.matrix_from_quat(q), R, atol=1e-12)
    qp = pin.Quaternion(R).coeffs()
    np.testing.assert_allclose(abs(q @ qp), 1.0, atol=1e-12)
    rpy = se3.rpy_from_matrix(R)
    np.testing.assert_allclose(se3.matrix_from_rpy(rpy), R, atol=1e-12)
    np.testing.assert_allclose(se3.matrix_from_rpy(rpy), pin.rpy.rpyToMatrix(rpy), atol=1e-12)


def test_inverse():
    T = pin.SE3.Random().homogeneous
    np.testing.assert_allclose(se3.inverse(T) @ T, np.eye(4), atol=1e-14)

import numpy as np
import pinocchio as pin
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import configurations, dh_models

from kalibrot_pin.model import forward_kinematics, pinocchio_tool_poses, to_pinocchio_model


@settings(max_examples=30, deadline=None)
@given(dh_models(), st.integers(0, 100))
def test_pinocchio_model_structure(model, seed):
    pm = to_pinocchio_model(model)
    assert pm.nq == model.n_joints
    assert [pm.names[i] for i in range(1, pm.njoints)] == list(model.joint_names)
    for i in range(1, pm.njoints):
        short = pm.joints[i].shortname()
        expected = "JointModelPZ" if model.joint_types[i - 1] == "prismatic" else "JointModelRZ"
        assert short == expected
    q = configurations(model, 3, seed)
    T = pinocchio_tool_poses(pm, q)
    np.testing.assert_allclose(T, forward_kinematics(model, q).transforms(), atol=1e-12)


def test_joint_limits_are_copied(stanford):
    lim = np.array([[-3, 3], [-1, 1], [0, 0.7], [-3, 3], [-2, 2], [-3, 3]], dtype=float)
    pm = to_pinocchio_model(stanford.replace(joint_limits=lim))
    np.testing.assert_allclose(pm.lowerPositionLimit, lim[:, 0])
    np.testing.assert_allclose(pm.upperPositionLimit, lim[:, 1])


def test_caller_model_is_not_changed(stanford):
    before = stanford.vector
    pm = to_pinocchio_model(stanford)
    pm.jointPlacements[1] = pin.SE3.Random()
    np.testing.assert_array_equal(stanford.vector, before)

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import configurations, dh_models

from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.geometry import exp6, log3, quat_from_matrix
from kalibrot_pin.model import (
    DHModel,
    forward_kinematics,
    link_transform,
    parameter_configuration,
    pinocchio_tool_poses,
    pose_jacobian,
    to_pinocchio_model,
    to_pinocchio_parameter_model,
)

SETTINGS = settings(max_examples=40, deadline=None)


def loop_fk(model: DHModel, q: np.ndarray) -> np.ndarray:
    out = []
    for row in q:
        T = model.base.copy()
        for i in range(model.n_joints):
            T = T @ link_transform(model, i, row[i])
        out.append(T @ model.tool)
    return np.array(out)


@SETTINGS
@given(dh_models(), st.integers(0, 1000))
def test_batched_fk_equals_pinocchio(model, seed):
    q = configurations(model, 7, seed)
    fk = forward_kinematics(model, q)
    T = pinocchio_tool_poses(to_pinocchio_model(model), q)
    np.testing.assert_allclose(fk.positions, T[:, :3, 3], atol=1e-12, rtol=0)
    np.testing.assert_allclose(fk.rotations, T[:, :3, :3], atol=1e-12, rtol=0)


@SETTINGS
@given(dh_models(), st.integers(0, 1000))
def test_batched_fk_equals_loop_and_frames(model, seed):
    q = configurations(model, 5, seed)
    fk = forward_kinematics(model, q, frames=True)
    T = loop_fk(model, q)
    np.testing.assert_allclose(fk.transforms(), T, atol=1e-12, rtol=0)
    assert fk.frames.shape == (5, model.n_joints + 1, 4, 4)
    np.testing.assert_allclose(fk.frames[:, 0], np.broadcast_to(model.base, (5, 4, 4)), atol=1e-15)
    np.testing.assert_allclose(fk.frames[:, -1] @ model.tool, T, atol=1e-12)


def _perturbed(model: DHModel, k: int, h: float) -> DHModel:
    n = model.n_params
    if k < n:
        x = model.vector
        x[k] += h
        return model.with_vector(x)
    xi = np.zeros(6)
    xi[(k - n) % 6] = h
    if k - n < 6:
        return model.replace(base=model.base @ exp6(xi))
    return model.replace(tool=model.tool @ exp6(xi))


def _fd_jacobian(model, q, fn, h=1e-6):
    cols = []
    for k in range(model.n_params + 12):
        plus = fn(forward_kinematics(_perturbed(model, k, h), q))
        minus = fn(forward_kinematics(_perturbed(model, k, -h), q))
        cols.append((plus - minus) / (2 * h))
    return np.stack(cols, axis=-1)


@SETTINGS
@given(dh_models(max_joints=5), st.integers(0, 1000))
def test_jacobian_matches_central_differences(model, seed):
    q = configurations(model, 4, seed)
    fk0 = forward_kinematics(model, q)
    R_ref = fk0.rotations @ exp6(np.r_[0, 0, 0, 0.3, -0.2, 0.1])[:3, :3]
    q_ref = quat_from_matrix(R_ref)

    def pos_log(fk):
        r = log3(np.einsum("mji,mjk->mik", R_ref, fk.rotations))
        return np.concatenate([fk.positions, r], axis=1)

    def pos_quat(fk):
        quat = quat_from_matrix(fk.rotations)
        flip = np.einsum("mi,mi->m", quat, q_ref) < 0
        return np.concatenate([fk.positions, np.where(flip[:, None], -quat, quat)], axis=1)

    J_log = pose_jacobian(model, q, orientation="log", reference=R_ref)
    np.testing.assert_allclose(J_log, _fd_jacobian(model, q, pos_log), atol=1e-7, rtol=0)
    J_quat = pose_jacobian(model, q, orientation="quaternion", reference=q_ref)
    np.testing.assert_allclose(J_quat, _fd_jacobian(model, q, pos_quat), atol=1e-7, rtol=0)


@SETTINGS
@given(dh_models(), st.integers(0, 1000))
def test_jacobian_matches_pinocchio_parameter_model(model, seed):
    q = configurations(model, 4, seed)
    pm, index = to_pinocchio_parameter_model(model)
    data = pm.createData()
    fid = pm.getFrameId("tool")
    fk = forward_kinematics(model, q)
    R_ref = fk.rotations @ exp6(np.r_[0, 0, 0, -0.4, 0.25, 0.3])[:3, :3]
    J_ang = pose_jacobian(model, q, orientation="angular")
    J_loc = pose_jacobian(model, q, orientation="local")
    J_log = pose_jacobian(model, q, orientation="log", reference=R_ref)
    J_quat = pose_jacobian(model, q, orientation="quaternion")
    for m in range(q.shape[0]):
        qa = parameter_configuration(model, q[m])
        pin.computeJointJacobians(pm, data, qa)
        pin.updateFramePlacements(pm, data)
        np.testing.assert_allclose(data.oMf[fid].homogeneous, fk.transforms()[m], atol=1e-12)
        J_lwa = pin.getFrameJacobian(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)[:, index]
        J_l = pin.getFrameJacobian(pm, data, fid, pin.LOCAL)[:, index]
        np.testing.assert_allclose(J_ang[m], J_lwa, atol=1e-10, rtol=0)
        np.testing.assert_allclose(J_loc[m, 3:], J_l[3:], atol=1e-10, rtol=0)
        # log-map rows: Pinocchio's Jlog3 of the error times the local angular rows
        R_err = R_ref[m].T @ data.oMf[fid].rotation
        np.testing.assert_allclose(J_log[m, 3:], pin.Jlog3(R_err) @ J_l[3:], atol=1e-10, rtol=0)
        # quaternion rows: dQ = 1/2 Q (x) (w_local, 0), Q from Pinocchio with w >= 0
        Q = pin.Quaternion(data.oMf[fid].rotation).coeffs()  # x, y, z, w
        Q = -Q if Q[3] < 0 else Q
        v, s = Q[:3], Q[3]
        w = J_l[3:]
        dv = 0.5 * (s * w + np.cross(v[:, None], w, axis=0))
        ds = -0.5 * v @ w
        np.testing.assert_allclose(J_quat[m, 3:6], dv, atol=1e-10, rtol=0)
        np.testing.assert_allclose(J_quat[m, 6], ds, atol=1e-10, rtol=0)


def _parallel_chain(hayati: bool) -> DHModel:
    # axes 2 and 3 exactly parallel (alpha2 = 0): the UR-shoulder/elbow case
    p = np.pi / 2
    params = [[0.1, 0.0, 0.0, p], [0.0, 0.0, 0.4, 0.0], [0.0, 0.0, 0.35, 0.0], [0.1, 0.0, 0.0, p]]
    return DHModel(params, "rrrr", hayati=(False, hayati, False, False))


def test_hayati_link_is_well_conditioned_for_parallel_axes():
    rng = np.random.default_rng(3)
    q = rng.uniform(-np.pi, np.pi, (200, 4))
    ranks = {}
    for hay in (False, True):
        J = pose_jacobian(_parallel_chain(hay), q, base_tool=False)
        stacked = J.transpose(0, 1, 2).reshape(-1, J.shape[-1])
        # column-scaled singular values
        stacked = stacked / np.maximum(np.linalg.norm(stacked, axis=0), 1e-300)
        s = np.linalg.svd(stacked, compute_uv=False)
        ranks[hay] = int((s > 1e-8 * s[0]).sum())
        if hay:
            # the Hayati block of link 2 (beta2, theta2, a2, alpha2) has full rank, well conditioned
            block = stacked[:, 4:8]
            sb = np.linalg.svd(block, compute_uv=False)
            assert sb[-1] / sb[0] > 1e-2
    # the standard DH link 2 has d2 and d3 along the same axis: one more deficiency
    assert ranks[True] == ranks[False] + 1


def test_hayati_tilt_is_small_parameter_change():
    # a tilt of 1e-6 rad of axis 3 is beta2 = 1e-6 in Hayati form: FK moves continuously
    base = _parallel_chain(True)
    tilted = base.with_vector(base.vector + np.eye(16)[4] * 1e-6)
    q = np.random.default_rng(0).uniform(-1, 1, (10, 4))
    dp = forward_kinematics(tilted, q).positions - forward_kinematics(base, q).positions
    assert 0 < np.abs(dp).max() < 1e-6


def test_quaternions_and_transforms(stanford):
    q = configurations(stanford, 10, 1)
    fk = forward_kinematics(stanford, q)
    quat = fk.quaternions()
    assert quat.shape == (10, 4)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-14)
    assert np.all(quat[:, 3] >= 0)
    for m in range(10):
        R = pin.Quaternion(quat[m, 3], *quat[m, :3]).toRotationMatrix()
        np.testing.assert_allclose(R, fk.rotations[m], atol=1e-12)


def test_single_configuration_and_bad_shapes(planar_2r):
    fk = forward_kinematics(planar_2r, [0.0, np.pi / 2])
    np.testing.assert_allclose(fk.positions, [[1.0, 0.5, 0.0]], atol=1e-15)
    with pytest.raises(DatasetError, match=r"shape \(M, 2\)"):
        forward_kinematics(planar_2r, np.zeros((3, 3)))
    with pytest.raises(DatasetError, match="row 1, joint q2"):
        forward_kinematics(planar_2r, [[0, 0], [0, np.nan]])
    with pytest.raises(ValueError, match="unknown orientation"):
        pose_jacobian(planar_2r, [0, 0], orientation="euler")


def test_jacobian_shapes(stanford):
    q = configurations(stanford, 3, 0)
    assert pose_jacobian(stanford, q).shape == (3, 6, 36)
    assert pose_jacobian(stanford, q, orientation="quaternion").shape == (3, 7, 36)
    assert pose_jacobian(stanford, q, orientation="none", base_tool=False).shape == (3, 3, 24)

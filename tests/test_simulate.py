"""Tests of the simulator and the paper's test cases (kalibrot_pin.data.simulate)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import KALIBROT
from hypothesis import given, settings
from hypothesis import strategies as st

from kalibrot_pin.data import (
    perturb_model,
    random_configurations,
    simulate_fixed_points,
    simulate_measurements,
)
from kalibrot_pin.data.paper import (
    COMPONENTS,
    kalibrot_metric,
    paper_3r,
    paper_configurations,
    paper_kuka,
    paper_stanford,
)
from kalibrot_pin.exceptions import DatasetError, ModelError, ProblemError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel, forward_kinematics

CASES = [
    (paper_3r, "3r", "3r_2"),
    (paper_stanford, "stanford", "stanford_2"),
    (paper_kuka, "kuka", "Kuka"),
]


SIMULATOR = "the paper simulator against Kalibrot's files"


def _load(name: str) -> np.ndarray:
    return np.loadtxt(KALIBROT / name, delimiter=",", skiprows=1)


# --------------------------------------------------------------------------- trajectories
@pytest.mark.kalibrot_data(SIMULATOR)
@pytest.mark.parametrize("factory,robot,stem", CASES)
def test_paper_configurations_reproduce_data_bit_for_bit(factory, robot, stem):
    Q = _load(f"Q_{stem}.csv")
    spec = json.loads((KALIBROT / f"robot_{robot}.json").read_text())
    q = paper_configurations(spec["q_min"], spec["q_max"])
    assert q.shape == Q.shape == (51 * (2 ** Q.shape[1] - 1), Q.shape[1])
    np.testing.assert_array_equal(q, Q)
    np.testing.assert_array_equal(factory().configurations(), Q)


def test_paper_configurations_mask_order():
    q = paper_configurations([-1.0, -1.0], [1.0, 1.0], points=5)
    masks = (q != 0).reshape(3, 5, 2).any(axis=1)
    np.testing.assert_array_equal(masks, [[1, 1], [0, 1], [1, 0]])  # combvec order
    np.testing.assert_allclose(q[1], [1.0, 1.0])  # sin(pi/2) at k = 1 of 4
    with pytest.raises(DatasetError, match="points"):
        paper_configurations([0], [1], points=1)
    with pytest.raises(DatasetError, match=r"q_max.*shape \(2,\)"):
        paper_configurations([0, 0], [1])


def test_random_configurations_respect_limits():
    rng = np.random.default_rng(0)
    m = DHModel(np.zeros((3, 4)), "rpr", joint_limits=[[-1, 2], [0.1, 0.2], [-np.inf, np.inf]])
    q = random_configurations(m, 2000, rng)
    assert q.shape == (2000, 3)
    assert q[:, 0].min() >= -1 and q[:, 0].max() <= 2 and q[:, 0].max() > 1.9
    assert q[:, 1].min() >= 0.1 and q[:, 1].max() <= 0.2
    assert q[:, 2].min() >= -np.pi and q[:, 2].max() <= np.pi and q[:, 2].min() < -3
    q2 = random_configurations(DHModel(np.zeros((2, 4)), "rp"), 500, 1)
    assert q2[:, 1].min() >= 0 and q2[:, 1].max() <= 0.5 and q2[:, 0].min() < -3
    np.testing.assert_array_equal(
        random_configurations([[0, 1]], 4, 7), random_configurations([[0, 1]], 4, 7)
    )
    with pytest.raises(DatasetError, match="lower limit"):
        random_configurations([[1, 0]], 3)


# --------------------------------------------------------------------------- paper cases
@pytest.mark.kalibrot_data(SIMULATOR)
@pytest.mark.parametrize("factory,robot,stem", CASES)
def test_paper_cases_match_reference_json(factory, robot, stem):
    _load(f"Q_{stem}.csv")
    spec = json.loads((KALIBROT / f"robot_{robot}.json").read_text())
    case = factory()
    assert "".join(t[0] for t in case.true.joint_types) == spec["joint_types"]
    np.testing.assert_allclose(
        case.true.vector, np.reshape(spec["dh_true"], -1), rtol=0, atol=1e-15
    )
    np.testing.assert_allclose(
        case.initial.vector, np.reshape(spec["dh_init"], -1), rtol=0, atol=1e-15
    )
    np.testing.assert_allclose(case.lower, np.reshape(spec["limits_min"], -1), rtol=0, atol=1e-15)
    np.testing.assert_allclose(case.upper, np.reshape(spec["limits_max"], -1), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(case.estimate, np.reshape(spec["w_p"], -1).astype(bool))
    assert case.components == tuple(COMPONENTS[i - 1] for i in spec["dim"])
    assert case.damping == spec["damping"]["pinv"] == spec["damping"]["qp"]
    assert case.max_iter == spec["max_iter"]
    np.testing.assert_array_equal(case.q_min, spec["q_min"])
    np.testing.assert_array_equal(case.q_max, spec["q_max"])
    assert np.all(case.lower <= case.upper)


@pytest.mark.kalibrot_data(SIMULATOR)
@pytest.mark.parametrize("factory,robot,stem", CASES)
def test_true_models_reproduce_clean_poses(factory, robot, stem):
    Q = _load(f"Q_{stem}.csv")
    P = _load(f"P_m_{stem}.csv")
    fk = forward_kinematics(factory().true, Q)
    np.testing.assert_allclose(fk.positions, P[:, :3], rtol=0, atol=1e-12)
    dots = np.abs(np.sum(fk.quaternions() * P[:, 3:], axis=1))
    np.testing.assert_allclose(dots, 1.0, rtol=0, atol=1e-12)


def test_paper_case_arrays_are_frozen():
    case = paper_3r()
    with pytest.raises(ValueError):
        case.lower[0] = 1.0


# --------------------------------------------------------------------------- measurements
def _arm() -> DHModel:
    return DHModel(
        [[0.3, 0.1, 0.05, math.pi / 2], [0.0, -0.2, 0.4, 0.0], [0.1, 0.0, 0.02, -math.pi / 2]],
        "rrp",
        tool=se3.transform(se3.rot_x(0.3), [0.0, 0.0, 0.1]),
    )


def test_simulate_matches_fk_composition():
    model = _arm()
    rng = np.random.default_rng(0)
    q = random_configurations(model, 50, rng)
    S = se3.transform(se3.rot_z(0.7) @ se3.rot_y(-0.2), [1.0, -2.0, 0.5])
    marker_pose = se3.transform(se3.rot_y(0.4), [0.01, 0.02, 0.03])
    d = simulate_measurements(
        model, q, measurement_frame=S, markers=[marker_pose, [0.1, 0.0, 0.0]], orientation=True
    )
    T = forward_kinematics(model, q).transforms()
    for m in (0, 17, 49):  # a loop as oracle
        A = S @ T[m] @ marker_pose
        np.testing.assert_allclose(d.points[m, 0], A[:3, 3], atol=1e-14)
        np.testing.assert_allclose(d.points[m, 1], (S @ T[m] @ [0.1, 0, 0, 1])[:3], atol=1e-14)
        np.testing.assert_allclose(d.rotations[m], A[:3, :3], atol=1e-14)
    assert d.joint_names == model.joint_names and d.n_markers == 2


def test_noise_statistics():
    model = _arm()
    q = random_configurations(model, 4000, 1)
    clean = simulate_measurements(model, q, orientation=True)
    noisy = simulate_measurements(
        model, q, orientation=True, noise_position=1e-3, noise_orientation=0.01, rng=2
    )
    err = noisy.points - clean.points
    assert abs(err.std() - 1e-3) < 5e-5 and abs(err.mean()) < 5e-5
    rel = np.einsum("mji,mjk->mik", clean.rotations, noisy.rotations)
    angles = np.linalg.norm(np.array([se3.log3(R) for R in rel[:500]]), axis=1)
    # the norm of a 3D Gaussian vector with std s has mean s * sqrt(8 / pi)
    assert abs(angles.mean() - 0.01 * math.sqrt(8 / math.pi)) < 1e-3
    qn = simulate_measurements(model, q[:2000], orientation=True, quaternion_noise=0.05, rng=3)
    dq = se3.quat_from_matrix(qn.rotations) - se3.quat_from_matrix(clean.rotations[:2000])
    assert 0.02 < np.abs(dq).mean() < 0.06  # renormalised: direction noise kept


def test_simulate_errors():
    model = _arm()
    q = np.zeros((2, 3))
    with pytest.raises(DatasetError, match="orientation"):
        simulate_measurements(model, q, noise_orientation=0.1)
    with pytest.raises(DatasetError, match="noise_position"):
        simulate_measurements(model, q, noise_position=-1.0)
    with pytest.raises(DatasetError, match=r"markers\[0\]"):
        simulate_measurements(model, q, markers=[[1.0, 2.0]])
    with pytest.raises(DatasetError, match="measurement_frame"):
        simulate_measurements(model, q, measurement_frame=np.ones((4, 4)))
    with pytest.raises(DatasetError, match=r"shape \(M, 3\)"):
        simulate_measurements(model, np.zeros((2, 2)))


def _not_rigid() -> np.ndarray:
    T = np.eye(4)
    T[0, 0] = 2.0
    return T


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"markers": []}, r"`markers` must hold at least one marker"),
        ({"markers": [["a", "b", "c"]]}, r"`markers\[0\]` must be numeric"),
        ({"markers": [(0, 0, 0), _not_rigid()]}, r"`markers\[1\]` is not a rigid transform"),
        ({"markers": [(0, 0, math.nan)]}, r"`markers\[0\]` must be finite"),
        ({"measurement_frame": "x"}, r"`measurement_frame` must be a numeric \(4, 4\) transform"),
        ({"measurement_frame": np.eye(3)}, r"finite \(4, 4\) transform, got shape \(3, 3\)"),
        ({"measurement_frame": _not_rigid()}, r"`measurement_frame` is not a rigid transform"),
        ({"noise_position": "x"}, r"`noise_position` must be a number, got 'x'"),
        ({"orientation": True, "noise_orientation": 0.1, "quaternion_noise": 0.1}, "not both"),
        ({"quaternion_noise": 0.1}, "orientation noise was given but `orientation` is False"),
    ],
)
def test_simulate_refuses_bad_markers_frames_and_noise(kwargs, match):
    with pytest.raises(DatasetError, match=match):
        simulate_measurements(_arm(), np.zeros((2, 3)), **kwargs)


def test_simulated_marker_poses_and_quaternion_noise_are_seeded():
    model, q = _arm(), random_configurations(_arm(), 20, 4)
    pose = se3.transform(se3.rot_z(0.3), np.array([0.0, 0.1, 0.0]))
    a = simulate_measurements(
        model, q, markers=[pose], orientation=True, quaternion_noise=0.01, rng=5
    )
    b = simulate_measurements(
        model, q, markers=[pose], orientation=True, quaternion_noise=0.01, rng=5
    )
    clean = simulate_measurements(model, q, markers=[pose], orientation=True)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    np.testing.assert_array_equal(a.points, clean.points)  # the noise is on the rotations only
    tilt = np.linalg.norm(
        [se3.log3(R) for R in np.einsum("mji,mjk->mik", clean.rotations, a.rotations)], axis=1
    )
    assert 0.0 < tilt.max() < 0.2


@pytest.mark.parametrize(
    ("limits", "match"),
    [
        ("ab", "joint limits must be numeric"),
        ([[0, 1, 2]], r"joint limits must have shape \(n, 2\), got \(1, 3\)"),
        ([[0, math.inf]], "joint limits must be finite"),
        ([[0, 1], [2, 1]], "joint 2: lower limit 2.0 above upper limit 1.0"),
    ],
)
def test_random_configurations_refuse_bad_limits(limits, match):
    with pytest.raises(DatasetError, match=match):
        random_configurations(limits, 3)
    with pytest.raises(DatasetError, match="`m` must be a positive integer, got 0"):
        random_configurations([[0, 1]], 0)


def test_a_model_s_infinite_limits_are_the_default_ranges():
    m = DHModel(np.zeros((3, 4)), "rpr", joint_limits=[[-1, np.inf], [-np.inf, np.inf], [0, 1]])
    np.testing.assert_array_equal(
        random_configurations(m, 50, 7),
        random_configurations([[-1, np.pi], [0.0, 0.5], [0, 1]], 50, 7),
    )


def test_fixed_point_campaign_options():
    model = _arm()
    with pytest.raises(DatasetError, match="`labels` has 1 names for 2 points"):
        simulate_fixed_points(model, 2, 4, labels=["A"])
    with pytest.raises(DatasetError, match="could not reach point far from 3 configurations"):
        simulate_fixed_points(model, 1, 3, labels=["far"], points=[[30.0, 0.0, 0.0]], rng=1)
    clean = simulate_fixed_points(model, 2, 40, rng=2)
    noisy = simulate_fixed_points(model, 2, 40, joint_noise=1e-3, rng=2)  # same draws before
    assert clean.labels == noisy.labels and clean.distances == noisy.distances
    err = noisy.q - clean.q
    assert abs(err.std() - 1e-3) < 2e-4 and abs(err.mean()) < 2e-4


def test_kalibrot_metric_refuses_bad_inputs_and_reads_one_pose():
    case = paper_3r()
    q = random_configurations(case.true, 4, 0)
    fk = forward_kinematics(case.true, q)
    P = np.hstack([fk.positions, se3.quat_from_matrix(fk.rotations)]) + 0.01
    with pytest.raises(ProblemError, match="`model` must be a DHModel, got str"):
        kalibrot_metric("robot", q, P)
    with pytest.raises(DatasetError, match="`P_m` must be numeric"):
        kalibrot_metric(case.true, q, [["x"] * 7] * 4)
    with pytest.raises(ProblemError, match="`W` must be numeric"):
        kalibrot_metric(case.true, q, P, W="heavy")
    one = kalibrot_metric(case.true, q[:1], P[0], ("x", "y", "z"))  # one pose as a (7,) row
    assert one == pytest.approx(3 * 0.01**2, rel=1e-9)  # every position residual is 0.01 m
    assert one == kalibrot_metric(case.true, q[:1], P[:1], ("x", "y", "z"))


# --------------------------------------------------------------------------- perturbation
def test_perturb_model_scales():
    rng = np.random.default_rng(5)
    n = 400
    nominal = DHModel(
        np.zeros((n, 4)),
        "r" * (n - 100) + "p" * 100,
        hayati=[i % 2 == 1 for i in range(n - 100)] + [False] * 100,
    )
    true = perturb_model(nominal, rng=rng)
    dx = true.params - nominal.params
    hay = np.array(nominal.hayati)
    rev = ~nominal.is_prismatic
    assert abs(dx[~hay, 0].std() - 1e-3) < 1.5e-4  # d [m]
    assert abs(dx[hay, 0].std() - math.radians(0.15)) < 4e-4  # beta [rad]
    assert abs(dx[rev, 1].std() - math.radians(0.2)) < 4e-4  # joint zero offsets
    assert abs(dx[~rev, 1].std() - math.radians(0.15)) < 6e-4
    assert abs(dx[:, 2].std() - 1e-3) < 1.5e-4 and abs(dx[:, 3].std() - math.radians(0.15)) < 3e-4
    np.testing.assert_array_equal(true.base, nominal.base)
    moved = perturb_model(nominal, base_tool=True, rng=1)
    assert 0 < np.abs(moved.base - np.eye(4)).max() < 0.02
    with pytest.raises(ModelError):
        perturb_model("not a model")  # type: ignore[arg-type]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_perturbation_is_seeded_and_keeps_structure(seed):
    m = _arm()
    a, b = perturb_model(m, rng=seed), perturb_model(m, rng=seed)
    np.testing.assert_array_equal(a.params, b.params)
    assert a.joint_types == m.joint_types and a.joint_names == m.joint_names
    assert np.abs(a.params - m.params).max() < 0.05

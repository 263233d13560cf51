"""The calibration problem: Jacobian against finite differences, registration, validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import sensor_problem

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.geometry import adjoint, kabsch, se3
from kalibrot_pin.model import DHModel
from kalibrot_pin.problem import ProblemOptions, robust_rho


def _random_case(rng, orientation, convention, K=2, M=7):
    n = 4
    model = DHModel(
        rng.normal(size=(n, 4)) * 0.5,
        "rrpr",
        convention=convention,
        base=se3.exp6(rng.normal(size=6)),
        tool=se3.exp6(rng.normal(size=6)),
    )
    q = rng.normal(size=(M, n))
    R = np.stack([se3.exp3(rng.normal(size=3)) for _ in range(M)])
    data = MeasurementSet(
        q, model.joint_names, rng.normal(size=(M, K, 3)), R if orientation != "none" else None
    )
    problem = sensor_problem(model, K, orientation)
    frame, markers, R_X = (
        se3.exp6(rng.normal(size=6)),
        rng.normal(size=(K, 3)),
        se3.exp3(rng.normal(size=3)),
    )
    state = problem.initial.replace(
        frame=frame, marker_rot=R_X, **{f"marker{k + 1}": markers[k] for k in range(K)}
    )
    return problem, problem.observations(data), state


@pytest.mark.parametrize("convention", ["standard", "modified"])
@pytest.mark.parametrize("orientation", ["log", "quaternion", "none"])
def test_jacobian_matches_central_differences(orientation, convention):
    rng = np.random.default_rng(3)
    problem, obs, state = _random_case(rng, orientation, convention)
    J = problem.jacobian(state, obs)
    N = len(problem.parameter_names)
    assert J.shape == (obs.n_samples, problem.n_rows, N)
    eps = 1e-6
    for j in range(N):
        d = np.zeros(N)
        d[j] = eps
        fd = -(problem.residuals(state.retract(d), obs) - problem.residuals(state.retract(-d), obs))
        np.testing.assert_allclose(
            J[:, :, j], fd / (2 * eps), atol=2e-7, err_msg=problem.parameter_names[j]
        )


def test_normal_equations_do_not_depend_on_the_chunk_size():
    rng = np.random.default_rng(4)
    problem, obs, state = _random_case(rng, "log", "standard", M=23)
    cols = np.flatnonzero(problem.estimate)
    a = problem.normal_equations(state, obs, cols)
    b = problem.replace(chunk_size=5).normal_equations(state, obs, cols)
    np.testing.assert_allclose(a.H, b.H, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.g, b.g, rtol=1e-12, atol=1e-12)
    J = problem.jacobian(state, obs, cols)
    r = problem.residuals(state, obs)
    w = problem.row_weights
    H = np.einsum("mrj,r,mrk->jk", J, w, J)
    np.testing.assert_allclose(a.H, H, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(a.g, np.einsum("mrj,r,mr->j", J, w, r), rtol=1e-10, atol=1e-10)
    assert a.cost == pytest.approx(0.5 * np.sum(w * r * r))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_kabsch_recovers_a_rigid_transform(seed):
    rng = np.random.default_rng(seed)
    T = se3.exp6(rng.normal(size=6) * 2)
    src = rng.normal(size=(12, 3))
    dst = src @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(kabsch(src, dst), T, atol=1e-9)


def test_adjoint_maps_local_increments():
    rng = np.random.default_rng(5)
    T = se3.exp6(rng.normal(size=6))
    xi = rng.normal(size=6) * 1e-7
    lhs = T @ se3.exp6(xi) @ se3.inverse(T)
    rhs = se3.exp6(adjoint(T) @ xi)
    np.testing.assert_allclose(lhs, rhs, atol=1e-13)


def test_registration_recovers_frame_and_markers_without_noise():
    rng = np.random.default_rng(6)
    model = DHModel([[0.3, 0, 0.2, np.pi / 2], [0, 0.1, 0.4, 0], [0.05, 0, 0.3, -np.pi / 2]], "rrr")
    frame = se3.exp6(np.array([1.0, -2.0, 0.5, 0.3, -0.2, 1.0]))
    markers = np.array([[0.05, 0.02, 0.1], [-0.03, 0.04, 0.08]])
    q = rng.uniform(-2, 2, size=(40, 3))
    from kalibrot_pin.model import forward_kinematics

    fk = forward_kinematics(model, q)
    pts = fk.positions[:, None, :] + np.einsum("mij,kj->mki", fk.rotations, markers)
    pts = pts @ frame[:3, :3].T + frame[:3, 3]
    data = MeasurementSet(q, model.joint_names, pts)
    problem = sensor_problem(model, 2, "none")
    state = problem.initial_state(problem.observations(data))
    np.testing.assert_allclose(state.frame, frame, atol=1e-8)
    np.testing.assert_allclose(state.markers, markers, atol=1e-8)


def test_robust_losses_match_their_definitions():
    s = np.array([0.0, 0.5, 1.0, 4.0, 100.0])
    rho, drho = robust_rho(s, "huber", 1.0)
    np.testing.assert_allclose(rho, [0, 0.5, 1.0, 3.0, 19.0])
    np.testing.assert_allclose(drho, [1, 1, 1, 0.5, 0.1])
    rho, drho = robust_rho(s, "soft_l1", 2.0)
    np.testing.assert_allclose(rho, 8 * (np.sqrt(1 + s / 4) - 1))
    np.testing.assert_allclose(drho, 1 / np.sqrt(1 + s / 4))
    h = 1e-7
    num = (
        robust_rho(s + h, "soft_l1", 2.0)[0]
        - robust_rho(s - h + 2 * h * (s == 0), "soft_l1", 2.0)[0]
    )
    assert np.all(np.isfinite(num))


def test_default_parameters_and_bounds(planar_2r):
    p = sensor_problem(planar_2r, 1, "none")
    names = p.parameter_names
    assert names[:8] == ("d1", "theta1", "a1", "alpha1", "d2", "theta2", "a2", "alpha2")
    # d1, theta1 and d2 move a planar arm rigidly: the estimated frame absorbs them
    assert p.gauge.keys() == {"d1", "theta1", "d2"}
    assert set(p.estimated_names) == set(names[:8]) - set(p.gauge) | {
        "frame_x", "frame_y", "frame_z", "frame_rx", "frame_ry", "frame_rz",
        "marker1_x", "marker1_y", "marker1_z",
    }  # fmt: skip
    j = names.index("a1")
    assert (p.lower[j], p.upper[j]) == pytest.approx((0.9, 1.1))
    j = names.index("theta2")
    assert (p.lower[j], p.upper[j]) == pytest.approx((-0.3, 0.3))
    assert np.all(np.isinf(p.lower[8:]))
    q = sensor_problem(planar_2r, 1, "log", ProblemOptions(weights={"x": 1, "y": 1, "rz": 1}))
    np.testing.assert_array_equal(q.weights, [1, 1, 0, 0, 0, 1])


def test_invalid_problems_are_rejected_with_named_messages(planar_2r):
    with pytest.raises(ProblemError, match="unknown parameter 'a9'"):
        sensor_problem(planar_2r, 1, "log", ProblemOptions(estimate=["a9"]))
    with pytest.raises(ProblemError, match="unknown component"):
        sensor_problem(planar_2r, 1, "log", ProblemOptions(weights={"w": 1}))
    with pytest.raises(ProblemError, match="weights"):
        sensor_problem(planar_2r, 1, "log", ProblemOptions(weights=[1, 2]))
    with pytest.raises(ProblemError, match="pose parameters"):
        sensor_problem(planar_2r, 1, "log", ProblemOptions(bounds={"frame_x": (-1, 1)}))
    with pytest.raises(ProblemError, match="a1: lower bound"):
        sensor_problem(planar_2r, 1, "log", ProblemOptions(bounds={"a1": (2, 1)}))
    with pytest.raises(ProblemError, match="orientation form"):
        sensor_problem(planar_2r, 1, "euler")
    with pytest.raises(ProblemError, match="measurement_frame"):
        sensor_problem(planar_2r, 1, "log", ProblemOptions(measurement_frame="guess"))
    data = MeasurementSet(np.zeros((3, 2)), ("q1", "q2"), np.zeros((3, 1, 3)))
    with pytest.raises(ProblemError, match="needs measured orientations"):
        sensor_problem(planar_2r, 1, "log").observations(data)
    with pytest.raises(DatasetError, match="1 points per configuration but the problem expects 2"):
        sensor_problem(planar_2r, 2, "none").observations(data)


def test_finite_difference_normal_equations_match_the_analytic_ones():
    rng = np.random.default_rng(5)
    problem, obs, state = _random_case(rng, "log", "standard", M=11)
    cols = np.flatnonzero(problem.estimate)
    a = problem.normal_equations(state, obs, cols)
    fd = problem.replace(jacobian_method="fd").normal_equations(state, obs, cols)
    scale = np.sqrt(np.outer(np.diag(a.H), np.diag(a.H))) + 1e-30
    np.testing.assert_allclose(fd.H / scale, a.H / scale, atol=1e-6)
    np.testing.assert_allclose(fd.g, a.g, atol=1e-6 * (np.abs(a.g).max() + 1e-30))
    assert fd.cost == a.cost
    with pytest.raises(ProblemError, match="unknown `jacobian_method`"):
        sensor_problem(problem.model, 1, "log", ProblemOptions(jacobian_method="numeric"))


def test_an_unknown_orientation_name_is_a_problem_error():
    from kalibrot_pin.model import orientation_rows, pose_jacobian

    arm = DHModel([[0, 0, 1.0, 0]], "r")
    with pytest.raises(ProblemError, match=r"unknown orientation 'euler'; expected one of"):
        pose_jacobian(arm, [[0.0]], orientation="euler")
    w = np.zeros((1, 3, 2))
    R = np.repeat(np.eye(3)[:, :, None], 2, axis=2)
    with pytest.raises(ProblemError, match=r"unknown orientation 'rpy'") as info:
        orientation_rows(w, R, "rpy")
    assert isinstance(info.value, ValueError)  # callers catching ValueError still work


@pytest.mark.parametrize("orientation", ["none", "log"])
@pytest.mark.parametrize(
    "pick", ["all", "dh run", "most of dh", "few of dh", "one", "frame and marker"]
)
@pytest.mark.parametrize("weighting", ["unit", "one weight", "rows", "points", "negative"])
def test_normal_equations_on_any_columns_match_the_dense_jacobian(orientation, pick, weighting):
    rng = np.random.default_rng(11)
    problem, obs, state = _random_case(rng, orientation, "standard", K=2, M=9)
    n4 = problem.model.n_params
    names = problem.parameter_names
    cols = {
        "all": np.arange(len(names)),
        "dh run": np.arange(3, 11),
        "most of dh": np.array([0, 2, 3, 5, 6, 7, 9, 10, 12, 14]),
        "few of dh": np.array([1, 8, 13]),
        "one": np.array([5]),
        "frame and marker": np.array(
            [j for j, n in enumerate(names) if j >= n4 + 12 and not n.startswith("marker2")]
        ),
    }[pick].astype(np.int64)
    R = problem.n_rows
    comps = problem.component_names
    if weighting == "one weight":
        problem = problem.replace(weights=np.full(len(comps), 2.5))
    elif weighting in ("rows", "points", "negative"):
        problem = problem.replace(weights=rng.uniform(0.5, 2.0, len(comps)))
    pw = None
    if weighting == "points":
        pw = rng.uniform(0.1, 1.0, obs.n_samples)
    elif weighting == "negative":
        pw = rng.uniform(0.1, 1.0, obs.n_samples)
        pw[3] = -0.5
    ne = problem.replace(chunk_size=4).normal_equations(state, obs, cols, pw)
    J = problem.jacobian(state, obs, cols)  # (M, R, n)
    r = problem.residuals(state, obs)
    W = problem.row_weights[None, :] * (np.ones(obs.n_samples) if pw is None else pw)[:, None]
    assert W.shape == (obs.n_samples, R)
    H = np.einsum("mrj,mr,mrk->jk", J, W, J)
    g = np.einsum("mrj,mr,mr->j", J, W, r)
    np.testing.assert_allclose(ne.H, H, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ne.g, g, rtol=1e-10, atol=1e-12)


def test_residuals_of_a_state_are_the_same_when_asked_again():
    rng = np.random.default_rng(12)
    problem, obs, state = _random_case(rng, "log", "standard", M=11)
    first = problem.residuals(state, obs)
    first[:] = 0.0  # the caller's copy: changing it changes nothing kept
    again = problem.residuals(state, obs)
    fresh = problem.residuals(state.retract(np.zeros(len(problem.parameter_names))), obs)
    np.testing.assert_array_equal(again, fresh)
    assert again.flags.writeable
    other = obs.subset(np.arange(5))
    assert not obs.same_measurements(other)
    np.testing.assert_array_equal(problem.residuals(state, other), fresh[:5])
    np.testing.assert_array_equal(problem.residuals(state, obs), fresh)


def test_normal_equations_asked_again_on_fewer_columns_are_those_of_a_fresh_pass():
    rng = np.random.default_rng(13)
    problem, obs, state = _random_case(rng, "log", "standard", M=13)
    cols = np.flatnonzero(problem.estimate)
    full = problem.normal_equations(state, obs, cols)
    full.H[:] = 0.0  # the caller's arrays: changing them changes nothing kept
    some = cols[[5, 1, 7]]
    again = problem.normal_equations(state, obs, some)
    fresh_state = state.retract(np.zeros(len(problem.parameter_names)))
    fresh = problem.normal_equations(fresh_state, obs, some)
    np.testing.assert_allclose(again.H, fresh.H, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(again.g, fresh.g, rtol=1e-12, atol=1e-14)
    assert again.cost == pytest.approx(fresh.cost, rel=1e-12)
    heavier = problem.replace(weights=np.array(problem.weights) * 3.0)
    np.testing.assert_allclose(
        heavier.normal_equations(state, obs, some).H, 3.0 * fresh.H, rtol=1e-12, atol=1e-14
    )
    other = obs.subset(np.arange(6))
    np.testing.assert_allclose(
        problem.normal_equations(state, other, some).H,
        problem.normal_equations(fresh_state.retract(0 * fresh_state.coordinates()), other, some).H,
        rtol=1e-12,
        atol=1e-14,
    )

"""Campaign planning (kalibrot_pin.analysis.planning): feasible candidates, the greedy exchange,
the predicted accuracy against simulated calibrations, the tour."""

from __future__ import annotations

import dataclasses
import itertools
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from planning_oracle import predicted_errors, working_volume

from kalibrot_pin.analysis import (
    DEFAULT_MARKER,
    SelfCollision,
    WorkingVolume,
    greedy_design,
    path_length,
    plan_campaign,
    planning_limits,
    visiting_order,
)
from kalibrot_pin.analysis._design import _Greedy, batch_log_det, log_det
from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
from kalibrot_pin.exceptions import PlanningError
from kalibrot_pin.geometry import matrix_from_rpy, transform
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.urdf import dh_from_urdf, load_robot_chain

MARKER = np.array(DEFAULT_MARKER)


@pytest.fixture(scope="module")
def ur5():
    return load_robot_chain("ur5")


def marker_world(model, q, marker=MARKER):
    T = forward_kinematics(model, q).transforms()
    return T[:, :3, :3] @ marker + T[:, :3, 3]


# --------------------------------------------------------------------------- the selection
def jacobians(seed: int, M: int, r: int, p: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    scale = rng.uniform(0.2, 3.0, size=(M, 1, 1))  # candidates of unequal information
    return rng.normal(size=(M, r, p)) * scale


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    r=st.sampled_from([1, 2, 3, 6]),
    p=st.integers(2, 9),
    criterion=st.sampled_from(["D", "E"]),
)
def test_the_criterion_never_decreases(seed: int, r: int, p: int, criterion: str) -> None:
    J = jacobians(seed, 40, r, p)
    count = max(2, math.ceil(p / r) + 2)
    d = greedy_design(J, count, criterion=criterion)
    h = d.history
    assert h.size >= count
    assert np.all(np.diff(h) >= -1e-9 * np.maximum(1.0, np.abs(h[1:])))
    assert len(set(d.selected.tolist())) == count  # every configuration once


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), r=st.sampled_from([1, 2, 3, 6]), p=st.integers(2, 9))
def test_the_rank_r_updates_equal_a_direct_log_det(seed: int, r: int, p: int) -> None:
    J = jacobians(seed, 30, r, p)
    ridge = 1e-3
    count = math.ceil(p / r) + 3
    d = greedy_design(J, count, ridge=ridge, exchange=False)
    for k in range(1, count + 1):
        S = d.selected[:k]
        direct = log_det(ridge * np.eye(p) + np.einsum("mrp,mrq->pq", J[S], J[S]))
        assert d.history[k - 1] == pytest.approx(direct, rel=1e-7, abs=1e-7)
    # after the updates, every candidate's gain log det(I + J_i A J_i^T) is the direct one
    g = _Greedy(J, ridge * np.eye(p))
    for k in d.selected:
        g.update(int(k), 1.0)
    info = ridge * np.eye(p) + np.einsum("mrp,mrq->pq", J[d.selected], J[d.selected])
    direct = [log_det(info + J[i].T @ J[i]) - log_det(info) for i in range(J.shape[0])]
    assert np.allclose(g.gains(), direct, rtol=1e-7, atol=1e-7)
    # the first pick is the best single candidate (an independent oracle)
    single = [log_det(ridge * np.eye(p) + J[i].T @ J[i]) for i in range(J.shape[0])]
    assert d.selected[0] == int(np.argmax(single))


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31), r=st.sampled_from([1, 3, 6]))
def test_the_swap_gains_equal_direct_determinants(seed: int, r: int) -> None:
    p = 5
    J = jacobians(seed, 12, r, p)
    M0 = 1e-2 * np.eye(p)
    g = _Greedy(J, M0)
    for k in (0, 3, 7):
        g.update(k, 1.0)
    info = M0 + sum(J[k].T @ J[k] for k in (0, 3, 7))
    base = log_det(info)
    for s in (0, 3, 7):
        gains = g.swap_gains(s)
        for i in range(J.shape[0]):
            direct = log_det(info - J[s].T @ J[s] + J[i].T @ J[i]) - base
            assert gains[i] == pytest.approx(direct, rel=1e-7, abs=1e-7)


def test_batch_log_det_closed_forms_match_lapack() -> None:
    rng = np.random.default_rng(0)
    for r in (1, 2, 3, 4):
        A = rng.normal(size=(50, r, r + 2))
        X = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(r)
        _, ref = np.linalg.slogdet(X)
        assert np.allclose(batch_log_det(X), ref, rtol=1e-10)
        X[0] = -np.eye(r)  # not positive definite
        assert batch_log_det(X)[0] == -np.inf


def test_exchange_reaches_the_best_pair_of_a_small_pool() -> None:
    # brute force over every pair of 14 candidates: the exchanged design is at least as good
    # as the greedy one, and here the best
    J = jacobians(3, 14, 2, 4)
    best = max(
        log_det(1e-6 * np.eye(4) + J[a].T @ J[a] + J[b].T @ J[b])
        for a, b in itertools.combinations(range(14), 2)
    )
    greedy = greedy_design(J, 2, exchange=False)
    exchanged = greedy_design(J, 2)
    assert exchanged.value >= greedy.value - 1e-12
    assert exchanged.value == pytest.approx(best, rel=1e-9)


# --------------------------------------------------------------------------- the tour
@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 12))
def test_the_tour_is_a_shorter_permutation(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-3, 3, size=(n, 4))
    start = np.zeros(4)
    order = visiting_order(q, start)
    assert sorted(order.tolist()) == list(range(n))
    length = path_length(q[order], start)
    assert length <= path_length(q, start) + 1e-9
    nearest = visiting_order(q, start, two_opt=False)
    assert length <= path_length(q[nearest], start) + 1e-9
    if n <= 6:  # up to EXACT_TOUR configurations: the shortest open path (all orders)
        shortest = min(path_length(q[list(p)], start) for p in itertools.permutations(range(n)))
        assert length == pytest.approx(shortest, rel=1e-12)


def test_the_tour_is_never_longer_than_the_given_order() -> None:
    """seed 20767, 3 configurations: nearest neighbour + 2-opt ended 1.4 % longer than the
    order given (a 2-opt local optimum); the tour now keeps the better."""
    q = np.random.default_rng(20767).uniform(-3, 3, size=(3, 4))
    start = np.zeros(4)
    assert path_length(q[visiting_order(q, start)], start) <= path_length(q, start) + 1e-12


# --------------------------------------------------------------------------- feasibility
def test_the_plan_is_deterministic_for_a_seed(ur5) -> None:
    a = plan_campaign(ur5, 14, pool_size=600, rng=3)
    b = plan_campaign(ur5, 14, pool_size=600, rng=3)
    c = plan_campaign(ur5, 14, pool_size=600, rng=4)
    assert np.array_equal(a.q, b.q)
    assert a.predicted_rms == b.predicted_rms
    assert not np.array_equal(a.q, c.q)


def test_joint_limits_margin_and_working_volume_hold(ur5) -> None:
    box = WorkingVolume.box([0.1, -0.6, -0.1], [0.8, 0.6, 0.7])
    plan = plan_campaign(ur5, 15, pool_size=600, volume=box, margin=0.05, rng=0)
    lim = np.asarray(ur5.model.joint_limits)
    span = lim[:, 1] - lim[:, 0]
    assert np.all(plan.q >= lim[:, 0] + 0.05 * span - 1e-12)
    assert np.all(plan.q <= lim[:, 1] - 0.05 * span + 1e-12)
    # the marker in the box, by Pinocchio on the URDF (an independent forward kinematics)
    T = ur5.pinocchio_tip_poses(plan.q)
    p = T[:, :3, :3] @ MARKER + T[:, :3, 3]
    assert np.all((p >= box.lower) & (p <= box.upper))
    assert plan.candidates["marker outside the working volume"] > 0
    drawn = plan.candidates["drawn"]
    assert drawn == plan.candidates["kept"] + sum(
        v for k, v in plan.candidates.items() if k not in ("drawn", "kept")
    )


def test_a_cone_of_line_of_sight_holds(ur5) -> None:
    cone = WorkingVolume.cone([2.0, 0.0, 0.4], [-1.0, 0.0, 0.0], math.radians(12))
    plan = plan_campaign(ur5, 12, pool_size=400, volume=cone, rng=1)
    p = marker_world(ur5.model, plan.q) - cone.apex
    angle = np.arccos(p @ cone.axis / np.linalg.norm(p, axis=1))
    assert np.all(angle <= math.radians(12) + 1e-12)


def _independent_collisions(chain, q: np.ndarray) -> np.ndarray:
    """Self-collision of the full URDF by Pinocchio's own API (adjacent links and the SRDF)."""
    import pinocchio as pin

    desc_dirs = list(chain.package_dirs)
    pm = pin.buildModelFromUrdf(str(chain.urdf_path))
    gm = pin.buildGeomFromUrdf(
        pm, str(chain.urdf_path), pin.GeometryType.COLLISION, package_dirs=desc_dirs
    )
    gm.addAllCollisionPairs()
    srdf = chain.urdf_path.parent.parent / "srdf" / "ur5.srdf"
    pin.removeCollisionPairs(pm, gm, str(srdf))
    pairs = [(int(c.first), int(c.second)) for c in gm.collisionPairs]
    for a, b in pairs:
        ja, jb = gm.geometryObjects[a].parentJoint, gm.geometryObjects[b].parentJoint
        if ja == jb or pm.parents[ja] == jb or pm.parents[jb] == ja:
            gm.removeCollisionPair(pin.CollisionPair(a, b))
    gd, data = pin.GeometryData(gm), pm.createData()
    out = []
    for row in q:
        full = pin.neutral(pm)
        for name, value in zip(chain.joint_names, row, strict=True):
            j = pm.joints[pm.getJointId(name)]
            if j.nq == 2:
                full[j.idx_q : j.idx_q + 2] = [math.cos(value), math.sin(value)]
            else:
                full[j.idx_q] = value
        out.append(pin.computeCollisions(pm, data, gm, gd, full, True))
    return np.array(out)


def test_a_collision_prone_pool_gives_no_colliding_plan(ur5) -> None:
    # the elbow within 0.54 rad of folded: about 70 % of such configurations fold the
    # forearm into the upper arm
    lim = np.array(ur5.model.joint_limits)
    lim[2] = [2.6, math.pi]
    folded = dataclasses.replace(ur5, model=dataclasses.replace(ur5.model, joint_limits=lim))
    probe = random_configurations(lim, 300, 0)
    assert _independent_collisions(ur5, probe).mean() > 0.5  # the pool is collision-prone
    plan = plan_campaign(folded, 15, pool_size=500, rng=0)
    assert plan.candidates["self-collision"] > plan.candidates["kept"]
    assert not np.any(_independent_collisions(ur5, plan.q))
    inner = planning_limits(folded.model, 0.02)
    assert np.all((plan.q >= inner[:, 0]) & (plan.q <= inner[:, 1]))
    assert np.all((plan.q >= lim[:, 0]) & (plan.q <= lim[:, 1]))


def test_a_urdf_without_collision_geometry_says_so() -> None:
    chain = dh_from_urdf(Path(__file__).parents[1] / "urdf" / "kuka_iiwa14.urdf", "tool")
    checker = SelfCollision(chain)
    assert not checker.available
    assert "has no collision geometry" in checker.note and "only the joint limits" in checker.note
    plan = plan_campaign(chain, 16, pool_size=400, rng=0)
    assert any("has no collision geometry" in n for n in plan.notes)
    assert "self-collision" not in plan.candidates


def test_fixed_point_candidates_seat_the_ball_in_the_socket(ur5) -> None:
    sockets = np.array([[0.45, -0.1, 0.2], [0.45, 0.15, 0.2]])
    plan = plan_campaign(ur5, 20, measure="fixed-points", sockets=sockets, pool_size=800, rng=0)
    assert set(plan.labels) == {"P1", "P2"}
    p = marker_world(ur5.model, plan.q)
    target = np.array([sockets[int(lab[1]) - 1] for lab in plan.labels])
    assert np.abs(p - target).max() < 1e-7
    # the tour visits one socket after the other
    switches = sum(a != b for a, b in itertools.pairwise(plan.labels))
    assert switches == 1
    assert plan.alignment == "rigid" and plan.predicted_rms is None
    assert set(plan.gauge) == {"d1", "theta1"}


def test_plane_contacts_lie_on_the_plane(ur5) -> None:
    plane = np.array([0.0, 0.0, 1.0, 0.15])
    plan = plan_campaign(ur5, 25, measure="plane", planes=plane, pool_size=800, rng=0)
    p = marker_world(ur5.model, plan.q)
    assert np.abs(p[:, 2] - 0.15).max() < 1e-7
    assert plan.alignment == "similarity"


def test_pose_predictions_equal_an_independent_computation(ur5) -> None:
    """The held-out orientation and position RMS of a pose plan: the noise floor (3 sigma^2)
    plus the model's error computed anew (finite differences in a chart of its own, the
    orientation rows weighted by the orientation noise, a working volume drawn anew:
    tests/planning_oracle.py), within 4 standard errors of the plan's mean over its pool of
    500 configurations (about 0.3 % and 0.7 % of the mean squares here)."""
    plan = plan_campaign(ur5, 12, measure="pose", orientation_noise=2e-3, pool_size=500, rng=0)
    assert plan.predicted_orientation_rms is not None and plan.predicted_rms is not None
    assert plan.orientation_noise == 2e-3
    oracle = predicted_errors(
        ur5.model, plan.q, working_volume(ur5, 3000, 9), plan.identifiable, MARKER, plan.noise,
        orientation_noise=2e-3,
    )  # fmt: skip
    assert oracle.orientation is not None
    oracle.assert_agrees(
        3 * 2e-3**2 + oracle.orientation, plan.predicted_orientation_rms**2, 500,
        "predicted held-out orientation RMS^2",
    )  # fmt: skip
    oracle.assert_agrees(
        3 * plan.noise**2 + oracle.position, plan.predicted_rms**2, 500,
        "predicted held-out position RMS^2",
    )  # fmt: skip


def test_too_few_configurations_are_refused(ur5) -> None:
    with pytest.raises(PlanningError, match="plan at least 9 configurations"):
        plan_campaign(ur5, 5, pool_size=300, rng=0)


def test_a_target_accuracy_gives_the_fewest_configurations(ur5) -> None:
    target = 1.02e-4
    plan = plan_campaign(ur5, target_rms=target, pool_size=500, rng=0, exchange=False)
    assert plan.predicted_rms <= target
    fewer = plan_campaign(ur5, plan.count - 1, pool_size=500, rng=0, exchange=False)
    assert fewer.predicted_rms > target
    with pytest.raises(PlanningError, match="noise floor"):
        plan_campaign(ur5, target_rms=8e-5, pool_size=300, rng=0)


def test_the_plan_beats_random_designs_from_its_pool(ur5) -> None:
    plan = plan_campaign(ur5, 12, pool_size=1000, rng=0)
    assert plan.predicted_model_rms < 0.8 * plan.random_model_rms


# --------------------------------------------------------------------------- honest prediction
def test_the_predicted_held_out_rms_is_what_calibration_achieves(ur5) -> None:
    """Simulate the planned campaign (perturbed robot, 0.05 mm noise, a sensor 2 m away),
    calibrate, and compare the held-out RMS on random configurations of the working volume
    with the prediction, against noisy held-out measurements and for the model alone."""
    from kalibrot_pin.solvers import calibrate

    sigma = 5e-5
    nominal = ur5.model
    plan = plan_campaign(ur5, 20, noise=sigma, pool_size=1500, rng=0)
    frame = transform(matrix_from_rpy(np.array([0.1, -0.2, 2.5])), np.array([1.8, -0.4, 0.3]))
    rng = np.random.default_rng(7)
    true = perturb_model(nominal, rng=rng)
    col = SelfCollision(ur5)
    qt = random_configurations(planning_limits(nominal, 0.02), 700, rng)
    qt = qt[~col.colliding(qt)][:500]
    clean = simulate_measurements(true, qt, measurement_frame=frame, markers=[MARKER])
    noisy = simulate_measurements(
        true, qt, measurement_frame=frame, markers=[MARKER], noise_position=sigma, rng=rng
    )
    total, model = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for seed in range(6):
            data = simulate_measurements(
                true,
                plan.q,
                measurement_frame=frame,
                markers=[MARKER],
                noise_position=sigma,
                rng=seed,
            )
            res = calibrate(nominal, data, test=clean)
            model.append(res.test_errors.position_rms**2)  # against the true robot
            total.append(res.evaluate(noisy).position_rms)  # against noisy measurements
    achieved_model = math.sqrt(np.mean(model))
    assert achieved_model == pytest.approx(plan.predicted_model_rms, rel=0.15)
    assert np.mean(total) == pytest.approx(plan.predicted_rms, rel=0.15)

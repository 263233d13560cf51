"""The measurement models and parameter blocks: exact Jacobians, and what each kind of
campaign identifies (fixed points with a known distance, plane contacts, mixed sets)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import configurations, dh_models, ur5_like

from kalibrot_pin.data import (
    MeasurementSet,
    perturb_model,
    simulate_fixed_points,
    simulate_measurements,
    simulate_plane_contacts,
)
from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.geometry import exp3, exp6
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.problem import (
    BLOCK_TYPES,
    MEASUREMENT_TYPES,
    CalibrationProblem,
    ComplianceBlock,
    DistanceMeasurement,
    FixedPointMeasurement,
    PlaneBlock,
    PointBlock,
    PoseBlock,
    ProblemOptions,
    RotationBlock,
    rigid_parameters,
)
from kalibrot_pin.solvers import SolverOptions, calibrate


def _contact_set(model, rng, *, fixed=True, plane=True, sensor=False):
    """A mixed set: fixed-point rows, plane rows and (optionally) tracker rows."""
    M = 6
    q = configurations(model, 3 * M, int(rng.integers(0, 2**31)))
    K = 2 if sensor else 0
    pts = np.full((3 * M, K, 3), np.nan)
    rot = None
    point = [""] * (3 * M)
    plane_ = [""] * (3 * M)
    if fixed:
        point[:M] = ["A"] * (M // 2) + ["B"] * (M - M // 2)
    if plane:
        plane_[M : 2 * M] = ["table"] * M
    if sensor:
        pts[2 * M :] = rng.normal(size=(M, K, 3))
        rot = np.full((3 * M, 3, 3), np.nan)
        rot[2 * M :] = exp3(rng.normal(size=(M, 3)))
    keep = [i for i in range(3 * M) if point[i] or plane_[i] or (sensor and i >= 2 * M)]
    labels = {"point": tuple(point[i] for i in keep), "plane": tuple(plane_[i] for i in keep)}
    dist = (("A", "B", 0.05),) if fixed else ()
    return MeasurementSet(
        q[keep], model.joint_names, pts[keep], None if rot is None else rot[keep], labels=labels,
        distances=dist,
    )  # fmt: skip


def _random_state(problem, rng):
    """A state off the nominal: every block moved by a random step."""
    delta = rng.normal(size=problem.layout.size) * 0.05
    return problem.initial.retract(delta)


PRIOR_FORMS = ("none", "number", "pair", "mapping")


def _prior(form, model, rng):
    """A ``prior`` option of one of the forms ``create`` takes (random tolerances)."""
    if form == "none":
        return None
    if form == "number":
        return float(rng.uniform(1e-3, 1e-2))
    if form == "pair":
        return (float(rng.uniform(1e-3, 1e-2)), float(rng.uniform(1e-3, 1e-2)))
    names = list(model.parameter_names)
    some = rng.choice(len(names), size=max(1, len(names) // 2), replace=False)
    return {names[i]: float(rng.uniform(1e-3, 1e-2)) for i in some}


@settings(max_examples=20, deadline=None)
@given(
    dh_models(min_joints=2, max_joints=6),
    st.integers(0, 2**31 - 1),
    st.booleans(),
    st.sampled_from(PRIOR_FORMS),
)
def test_every_model_jacobian_matches_central_differences(model, seed, sensor, prior_form):
    rng = np.random.default_rng(seed)
    data = _contact_set(model, rng, sensor=sensor)
    prior = _prior(prior_form, model, rng)
    problem = CalibrationProblem.for_data(
        model, data, ProblemOptions(measurements={"prior": prior})
    )
    assert ("prior" in [m.kind for m in problem.measurements]) == (prior is not None)
    _assert_jacobians_match_central_differences(problem, data, rng)


@pytest.mark.parametrize("prior_form", PRIOR_FORMS[1:])
def test_the_prior_jacobian_matches_central_differences(prior_form):
    """Every tolerance form, every run (the property test above draws them at random): the
    prior's rows ``(x0 - x) / sigma`` against finite differences, on a problem with fixed
    points, a plane and a tracker, at a state off the nominal."""
    rng = np.random.default_rng(PRIOR_FORMS.index(prior_form))
    model = ur5_like()
    data = _contact_set(model, rng, sensor=True)
    problem = CalibrationProblem.for_data(
        model, data, ProblemOptions(measurements={"prior": _prior(prior_form, model, rng)})
    )
    prior = next(m for m in problem.measurements if m.kind == "prior")
    _assert_jacobians_match_central_differences(problem, data, rng, only=prior.name)


def _assert_jacobians_match_central_differences(problem, data, rng, only=None):
    """Each model's analytic Jacobian (of the prediction) against central differences of
    its residuals, at a random state off the nominal, parameter by parameter."""
    obs = problem.observations(data, check=False)  # random, not seatings
    state = _random_state(problem, rng)
    N = problem.layout.size
    eps = 1e-6
    for m in problem.measurements:
        if only is not None and m.name != only:
            continue
        J = problem.jacobian(state, obs, model=m.name)
        assert np.abs(J).max() > 0, m.name  # a model that depends on nothing checks nothing
        for j in range(N):
            d = np.zeros(N)
            d[j] = eps
            plus = problem.residuals_by_model(state.retract(d), obs)[m.name]
            minus = problem.residuals_by_model(state.retract(-d), obs)[m.name]
            fd = (minus - plus) / (2 * eps)  # the prediction's derivative
            scale = 1.0 + np.abs(fd).max()
            np.testing.assert_allclose(
                J[:, :, j],
                fd,
                atol=2e-6 * scale,
                err_msg=f"{m.name} / {problem.parameter_names[j]}",
            )


def test_the_normal_equations_sum_every_model():
    rng = np.random.default_rng(3)
    model = ur5_like()
    data = _contact_set(model, rng, sensor=True)
    problem = CalibrationProblem.for_data(model, data)
    obs = problem.observations(data, check=False)  # random, not seatings
    state = _random_state(problem, rng)
    cols = np.flatnonzero(problem.estimate)
    ne = problem.normal_equations(state, obs, cols)
    H = np.zeros((cols.size, cols.size))
    g = np.zeros(cols.size)
    res = problem.residuals_by_model(state, obs)
    for m in problem.measurements:
        J = problem.jacobian(state, obs, cols, model=m.name)  # (M, R, n)
        w = problem.row_weights_of(m)
        H += np.einsum("mrj,r,mrk->jk", J, w, J)
        g += np.einsum("mrj,r,mr->j", J, w, res[m.name])
    np.testing.assert_allclose(ne.H, H, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ne.g, g, rtol=1e-10, atol=1e-12)
    chunked = problem.replace(chunk_size=2).normal_equations(state, obs, cols)
    np.testing.assert_allclose(chunked.H, ne.H, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", sorted(BLOCK_TYPES))
def test_a_block_retracts_and_reads_its_coordinates(kind):
    rng = np.random.default_rng(4)
    block, value = {
        "pose": (PoseBlock("f", "sensor", "f", prefix="f"), exp6(rng.normal(size=6))),
        "rotation": (RotationBlock("r", "marker", "r", prefix="r"), exp3(rng.normal(size=3))),
        "point": (PointBlock("p", "marker", "p", prefix="p"), rng.normal(size=3)),
        "plane": (PlaneBlock("t", "nuisance", "t", prefix="t"), None),
        "dh": (None, None),
        "compliance": (
            ComplianceBlock.of(("j1", "j2", "j3"), ("revolute", "prismatic", "revolute")),
            rng.normal(size=3) * 1e-5,
        ),
    }[kind]
    if kind == "dh":
        from kalibrot_pin.problem import DHBlock

        block = DHBlock.of(ur5_like())
        value = block.model.params
    if kind == "plane":
        n = rng.normal(size=3)
        n[2] = abs(n[2])
        value = np.r_[n / np.linalg.norm(n), 0.4]
    assert len(block.names) == block.size == len(block.units)
    assert block.retract(value, np.zeros(block.size)) is value  # a zero step changes nothing
    c = block.coordinates(value)
    back = block.from_coordinates(value, c + 0.0, np.ones(block.size, dtype=bool))
    np.testing.assert_allclose(block.coordinates(back), c, atol=1e-12)
    step = rng.normal(size=block.size) * 1e-3
    moved = block.retract(value, step)
    if block.additive:
        np.testing.assert_allclose(block.coordinates(moved), c + step, atol=1e-14)
    else:  # a local step of size h moves the coordinates by O(h)
        assert 1e-5 < np.linalg.norm(block.coordinates(moved) - c) < 1e-2
    lo, hi = block.default_bounds(value)
    assert lo.shape == hi.shape == (block.size,)


def test_the_plane_tangent_is_the_derivative_of_its_retraction():
    rng = np.random.default_rng(5)
    block = PlaneBlock("t", "nuisance", "t", prefix="t")
    n = np.array([0.2, -0.3, 0.9])
    value = np.r_[n / np.linalg.norm(n), 0.4]
    T = block.tangent(value)
    for a in range(2):
        d = np.zeros(3)
        d[a] = 1e-7
        fd = (block.retract(value, d)[:3] - block.retract(value, -d)[:3]) / 2e-7
        np.testing.assert_allclose(fd, T[:, a], atol=1e-7)
    assert rng is not None


def test_the_registries_name_every_kind():
    # the package's first types (a type added since registers itself and tests itself)
    assert set(MEASUREMENT_TYPES) >= {
        "sensor",
        "fixed_point",
        "distance",
        "plane",
        "prior",
        "tree_sensor",
    }
    assert set(BLOCK_TYPES) >= {"dh", "pose", "rotation", "point", "plane", "compliance"}
    for kind, cls in MEASUREMENT_TYPES.items():
        assert cls.kind == kind


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_rigid_parameters_are_those_that_move_the_whole_robot(convention):
    model = ur5_like().replace(convention=convention)
    rigid = set(rigid_parameters(model))
    q = configurations(model, 8, 5)
    T = forward_kinematics(model, q).transforms()
    for j, name in enumerate(model.parameter_names):
        x = model.vector
        x[j] += 1e-3
        T2 = forward_kinematics(model.with_vector(x), q).transforms()
        G = T2[0] @ np.linalg.inv(T[0])  # the change at one configuration, as a world motion
        moves_rigidly = np.allclose(T2, G @ T, atol=1e-12)
        assert moves_rigidly == (name in rigid), name
    if convention == "standard":
        assert rigid == {"d1", "theta1"}


# ------------------------------------------------------------------ campaigns
def _sockets(true, ball, placement, rng, noise=0.0, labels=("A", "B")):
    """Two sockets 50 mm apart at a placement: 25 configurations each."""
    q0 = np.array([0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.5])[: true.n_joints]
    P = forward_kinematics(true, q0).transforms()[0] @ np.r_[ball, 1.0]
    pts = np.array([P[:3], P[:3] + [0.05, 0.0, 0.0]]) + placement
    return simulate_fixed_points(
        true, 2, 25, marker=ball, seating_noise=noise, points=pts, labels=labels, rng=rng
    )


@pytest.fixture(scope="module")
def panda_truth():
    from kalibrot_pin.urdf import load_robot_chain

    nominal = load_robot_chain("panda").model
    true = perturb_model(nominal, rng=11)
    return nominal, true


def test_fixed_points_with_a_known_distance_recover_the_robot_without_noise(panda_truth):
    nominal, true = panda_truth
    ball = np.array([0.0, 0.0, 0.03])
    rng = np.random.default_rng(12)
    parts = [_sockets(true, ball, off, rng, labels=(f"A{k}", f"B{k}")) for k, off in
             enumerate([[0, 0, 0], [0.15, 0.25, -0.1], [-0.2, 0.1, 0.15]])]  # fmt: skip
    data = _merge(parts)
    test = _sockets(true, ball, [0.05, -0.2, 0.05], rng, labels=("C", "D"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(nominal, data, problem=ProblemOptions(markers="estimate"), test=test)
    assert res.success
    assert res.train_errors.consistency < 1e-8
    assert res.test_errors.consistency < 1e-7  # a placement it never saw
    assert abs(res.test_errors.distance_error) < 1e-7
    nominal_err = calibrate(nominal, data, options=SolverOptions(max_iter=0), test=test).test_errors
    assert nominal_err.consistency > 1e-3  # the nominal model is millimetres off
    assert set(res.problem.gauge) == {"d1", "theta1"}  # the distance fixes the scale


def test_fixed_points_with_noise_reach_the_noise_floor_on_held_out_placements(panda_truth):
    nominal, true = panda_truth
    ball = np.array([0.0, 0.0, 0.03])
    rng = np.random.default_rng(13)
    noise = 5e-5
    offsets = [[0, 0, 0], [0.15, 0.25, -0.1], [-0.2, 0.1, 0.15], [0.1, -0.25, 0.1]]
    data = _merge(
        [_sockets(true, ball, o, rng, noise, (f"A{k}", f"B{k}")) for k, o in enumerate(offsets)]
    )
    test = _merge([_sockets(true, ball, o, rng, noise, (f"C{k}", f"D{k}"))
                   for k, o in enumerate([[0.05, -0.2, 0.05], [-0.1, 0.2, -0.05]])])  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(nominal, data, test=test)
        floor = calibrate(
            true, test, problem=ProblemOptions(markers=ball), options=SolverOptions(max_iter=0)
        ).train_errors.consistency
    assert res.success
    # the true model's own consistency on the held-out sockets is the noise floor
    assert res.test_errors.consistency < 1.3 * floor, (res.test_errors.consistency, floor)


def test_without_a_distance_the_scale_is_held_and_said(panda_truth):
    nominal, true = panda_truth
    data = _sockets(true, np.zeros(3), 0.0, np.random.default_rng(14))
    data = MeasurementSet(data.q, data.joint_names, data.points, labels=data.labels)
    problem = CalibrationProblem.for_data(nominal, data)
    assert any("scale" in why for why in problem.gauge.values())
    longest = max(
        (abs(v), n) for n, v in zip(nominal.parameter_names, nominal.vector, strict=True)
        if n[0] in "da" and not n.startswith("alpha")
    )[1]  # fmt: skip
    assert longest in problem.gauge
    assert not problem.estimate[problem.layout.index(longest)]


def test_plane_contacts_identify_a_stated_rank_and_predict_more_contacts():
    from kalibrot_pin.analysis import base_parameters
    from kalibrot_pin.urdf import load_robot_chain

    nominal = load_robot_chain("ur5").model
    true = perturb_model(nominal, rng=21)
    tip = np.array([0.0, 0.0, 0.05])
    c = forward_kinematics(true, np.zeros(6)).positions[0] * 0.8
    plane = np.r_[0.0, 0.0, 1.0, c[2]]
    data = simulate_plane_contacts(true, plane, 120, marker=tip, radius=0.2, rng=22)
    more = simulate_plane_contacts(true, plane, 60, marker=tip, radius=0.2, rng=23)
    problem = CalibrationProblem.for_data(nominal, data)
    obs = problem.observations(data)
    cols = np.flatnonzero(problem.estimate)
    ne = problem.normal_equations(problem.initial_state(obs), obs, cols)
    bp = base_parameters(ne.H, [problem.parameter_names[j] for j in cols], normal=True)
    # 24 DH - 3 (gauge: d1, theta1 and the scale's a2) + 3 tip + 3 plane = 27 estimated
    assert cols.size == 27
    assert bp.rank == 21  # one plane leaves 6 directions free (docs/identifiability.md)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(nominal, data, problem=ProblemOptions(markers="estimate"), test=more)
        before = calibrate(nominal, data, options=SolverOptions(max_iter=0), test=more)
    assert res.success
    assert res.train_errors.metrics["flatness"] < 1e-8
    assert res.test_errors.metrics["flatness"] < 1e-7
    assert before.test_errors.metrics["flatness"] > 1e-4


def test_one_set_may_mix_a_tracker_and_fixed_points():
    model = ur5_like()
    true = perturb_model(model, rng=31)
    rng = np.random.default_rng(32)
    T = exp6(np.array([1.5, -0.4, 0.3, 0.1, -0.2, 2.0]))
    q = configurations(model, 60, 33)
    tracked = simulate_measurements(true, q, measurement_frame=T, markers=[[0.0, 0.0, 0.08]])
    ball = np.array([0.0, 0.0, 0.08])
    sockets = simulate_fixed_points(true, 2, 20, marker=ball, labels=("A", "B"), rng=rng)
    data = _merge([tracked, sockets])
    problem = CalibrationProblem.for_data(model, data)
    assert [m.kind for m in problem.measurements] == [
        "sensor",
        "fixed_point",
        "fixed_point",
        "distance",
    ]
    # the tracker fixes the scale; its frame is estimated and the sockets are unknown: nothing
    # fixes the robot's base pose, whose rigid parameters are held (theta1 was estimated
    # with a 0.1 rad standard deviation before: 0.7 mrad off, the cost equal to 11 digits)
    assert set(problem.gauge) == set(rigid_parameters(model)) == {"d1", "theta1"}
    assert "the estimated sensor frame absorbs them" in problem.gauge["theta1"]
    assert "fixed points do not fix the robot's base pose" in problem.gauge["theta1"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(
            model, data, problem=ProblemOptions(weights="unit")
        )  # noise-free: no noise level to weigh by
    assert res.success
    assert res.train_errors.position_rms < 1e-9
    assert res.train_errors.consistency < 1e-9
    P = res.to_dict()["points"]
    assert set(P) == {"A", "B"}


def test_contact_rows_must_be_labelled_and_labels_checked():
    q = np.zeros((3, 2))
    pts = np.full((3, 1, 3), np.nan)
    with pytest.raises(DatasetError, match="row 2: value is not finite"):
        MeasurementSet(q, ("a", "b"), pts)
    ok = MeasurementSet(q, ("a", "b"), pts, labels={"point": ("A", "A", "A")})
    assert ok.label("point").tolist() == ["A", "A", "A"]
    with pytest.raises(DatasetError, match="unknown label column"):
        MeasurementSet(q, ("a", "b"), pts, labels={"socket": ("A", "A", "A")})
    with pytest.raises(DatasetError, match="not a fixed point"):
        MeasurementSet(
            q, ("a", "b"), pts, labels={"point": ("A",) * 3}, distances=(("A", "Z", 0.05),)
        )
    with pytest.raises(ProblemError, match="point:Q, which no measurement of the problem brings"):
        CalibrationProblem.build(
            ur5_like(),
            [FixedPointMeasurement(name="fixed_point:A", label="A"),
             DistanceMeasurement.between("A", "Q", 0.05)],
        )  # fmt: skip


def _merge(parts: list[MeasurementSet]) -> MeasurementSet:
    """One set from several (points padded with NaN, labels and distances joined)."""
    K = max(p.n_markers for p in parts)
    M = sum(p.n_samples for p in parts)
    q = np.vstack([p.q for p in parts])
    pts = np.full((M, K, 3), np.nan)
    labels: dict[str, list[str]] = {"point": [], "plane": []}
    o = 0
    for p in parts:
        pts[o : o + p.n_samples, : p.n_markers] = p.points
        for key in labels:
            lab = p.label(key)
            labels[key] += [""] * p.n_samples if lab is None else list(lab)
        o += p.n_samples
    dists = tuple(d for p in parts for d in p.distances)
    return MeasurementSet(
        q, parts[0].joint_names, pts, labels={k: tuple(v) for k, v in labels.items()},
        distances=dists,
    )  # fmt: skip

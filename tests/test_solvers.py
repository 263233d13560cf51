"""Solvers: recovery, bounds, masks, invariance, failure modes, paper experiments (Table I)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import MARKER_POSE, SENSOR_FRAME, arm6, ur5_like

from kalibrot_pin.data import MeasurementSet, simulate_measurements
from kalibrot_pin.data.paper import paper_3r, paper_stanford
from kalibrot_pin.exceptions import ProblemError, RankDeficientWarning, SolverNotFound
from kalibrot_pin.model import DHModel, forward_kinematics
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import (
    CheckOptions,
    SolverOptions,
    available_solvers,
    calibrate,
    get_solver,
)

NOMINAL = arm6(name="arm6")
FRAME = SENSOR_FRAME
MARKER = MARKER_POSE


def _truth(seed=0):
    rng = np.random.default_rng(seed)
    return NOMINAL.with_vector(NOMINAL.vector + rng.normal(scale=2e-3, size=24))


def _data(model, M, seed, noise=0.0, orientation=True):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2.5, 2.5, size=(M, 6))
    return simulate_measurements(
        model, q, measurement_frame=FRAME, markers=[MARKER], orientation=orientation,
        noise_position=noise, noise_orientation=noise, rng=rng,
    )  # fmt: skip


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficientWarning)
        return fn(*args, **kwargs)


def test_registry_and_unknown_solver():
    assert available_solvers() == ("pinv", "qp")
    with pytest.raises(SolverNotFound, match="unknown solver 'lm'; available solvers: pinv, qp"):
        get_solver("lm")
    data = _data(NOMINAL, 5, 0)
    with pytest.raises(SolverNotFound, match="available solvers"):
        calibrate(NOMINAL, data, solver="lm")


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_noise_free_recovery_with_unknown_frame_and_marker(solver):
    # first find which parameters the data cannot identify, then make a truth that differs
    # from the nominal model only in identifiable ones: they must be recovered exactly
    probe = _quiet(
        calibrate,
        NOMINAL,
        _data(_truth(), 60, 1),
        options=SolverOptions(max_iter=50),
        solver=solver,
    )
    held = set(probe.unidentifiable_names) | set(probe.problem.gauge)
    assert set(probe.problem.gauge) == {"d1", "theta1"}  # the estimated frame absorbs them
    assert len(held) == 24 + 12 - (4 * 6 + 6)  # 4R + 6 identifiable with full-pose data
    x = NOMINAL.vector.copy()
    perturb = _truth().vector - NOMINAL.vector
    keep = np.array([n not in held for n in NOMINAL.parameter_names])
    true = NOMINAL.with_vector(x + perturb * keep)
    train, test = _data(true, 60, 2), _data(true, 30, 3)
    res = _quiet(
        calibrate, NOMINAL, train, options=SolverOptions(max_iter=50), solver=solver, test=test
    )
    assert res.success, res.message
    assert set(res.unidentifiable_names) | set(res.problem.gauge) == held
    np.testing.assert_allclose(res.model.vector, true.vector, atol=1e-9)
    np.testing.assert_allclose(res.measurement_frame, FRAME, atol=1e-9)
    np.testing.assert_allclose(res.markers[0], MARKER, atol=1e-9)
    np.testing.assert_allclose(res.predict(test), test.points, atol=1e-9)
    assert res.test_errors is not None and res.test_errors.position_rms < 1e-9


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_noisy_test_error_is_at_the_noise_floor(solver):
    sigma = 1e-3
    true = _truth(4)
    train, test = _data(true, 400, 5, noise=sigma), _data(true, 300, 6, noise=sigma)
    res = _quiet(calibrate, NOMINAL, train, solver=solver, test=test)
    assert res.success
    floor = np.sqrt(3) * sigma  # RMS distance of a point with i.i.d. noise per coordinate
    assert res.test_errors is not None
    assert res.test_errors.position_rms <= 1.10 * floor
    assert res.test_errors.orientation_rms <= 1.10 * np.sqrt(3) * sigma
    initial_rms = np.sqrt(
        np.mean(
            np.sum(
                (
                    _quiet(calibrate, NOMINAL, test, options=SolverOptions(max_iter=0)).predict(
                        test
                    )
                    - test.points
                )
                ** 2,
                axis=2,
            )
        )
    )
    assert initial_rms > 5 * floor


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.001, 0.05))
def test_qp_never_leaves_its_bounds(seed, width):
    rng = np.random.default_rng(seed)
    nominal = DHModel([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.5, 0.0], [0.0, 0.0, 0.3, 0.0]], "rrr")
    true = nominal.with_vector(nominal.vector + rng.normal(scale=0.05, size=12))
    q = rng.uniform(-2, 2, size=(40, 3))
    data = simulate_measurements(true, q, orientation=True)
    x0 = nominal.vector
    lo, hi = x0 - width, x0 + width * rng.uniform(0.2, 1.0, size=12)
    res = _quiet(calibrate, nominal, data, problem=ProblemOptions(bounds=(lo, hi), measurement_frame="identity", markers=None), options=SolverOptions(max_iter=15), solver="qp")  # fmt: skip
    x = res.model.vector
    assert np.all(x >= lo) and np.all(x <= hi)
    assert np.all(np.isfinite(res.x))
    for h in res.history:
        assert np.isfinite(h.cost)


def test_qp_agrees_with_pinv_without_active_bounds():
    true = _truth(7)
    data = _data(true, 80, 8, noise=1e-4)
    wide = (NOMINAL.vector - 1.0, NOMINAL.vector + 1.0)
    a = _quiet(calibrate, NOMINAL, data, problem=ProblemOptions(bounds=wide), solver="pinv")
    b = _quiet(calibrate, NOMINAL, data, problem=ProblemOptions(bounds=wide), solver="qp")
    assert not np.any(b.active_mask)
    np.testing.assert_allclose(a.x, b.x, atol=1e-8)
    assert a.nit == b.nit


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_masked_parameters_do_not_move(solver):
    true = _truth(9)
    data = _data(true, 50, 10, noise=1e-4)
    est = [
        "theta2",
        "a2",
        "theta3",
        "d4",
        "alpha5",
        *[f"frame_{c}" for c in ("x", "y", "z", "rx", "ry", "rz")],
    ]
    res = _quiet(
        calibrate,
        NOMINAL,
        data,
        problem=ProblemOptions(estimate=est, markers=MARKER),
        solver=solver,
    )
    for p in res.parameters:
        if p.name not in est:
            assert p.final == p.initial, p.name
    assert sum(p.estimated for p in res.parameters) == len(est)
    np.testing.assert_allclose(res.markers[0], MARKER, atol=0)
    assert any(abs(p.final - p.initial) > 1e-4 for p in res.parameters if p.name in est)


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_shuffling_rows_changes_nothing(solver):
    data = _data(_truth(11), 70, 12, noise=1e-3)
    perm = np.random.default_rng(13).permutation(70)
    a = _quiet(calibrate, NOMINAL, data, solver=solver)
    b = _quiet(calibrate, NOMINAL, data.subset(perm), solver=solver)
    np.testing.assert_allclose(a.x, b.x, atol=1e-10)
    assert a.nit == b.nit
    c = _quiet(calibrate, NOMINAL, data, solver=solver)
    np.testing.assert_array_equal(a.x, c.x)  # deterministic


def test_stopping_reasons_are_results_not_exceptions():
    data = _data(_truth(14), 40, 15, noise=1e-3)
    res = _quiet(calibrate, NOMINAL, data, options=SolverOptions(max_iter=1))
    assert (res.status, res.success, res.nit) == (0, False, 1)
    assert "maximum number of iterations" in res.message
    seen = []

    def cb(info):
        seen.append(info.nit)
        if info.nit == 2:
            raise StopIteration

    res = _quiet(calibrate, NOMINAL, data, options=SolverOptions(callback=cb))
    assert (res.status, res.success, res.nit, seen) == (-2, False, 2, [1, 2])
    assert "callback" in res.message
    with pytest.raises(ProblemError, match="max_iter"):
        calibrate(NOMINAL, data, options=SolverOptions(max_iter=-1))
    with pytest.raises(ProblemError, match="damping"):
        calibrate(NOMINAL, data, options=SolverOptions(damping=0.0))


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_far_off_start_and_metre_outliers_stay_sane(solver):
    true = _truth(16)
    data = _data(true, 120, 17, noise=1e-4)
    rng = np.random.default_rng(18)
    pts = data.points.copy()
    bad = rng.choice(120, size=6, replace=False)
    pts[bad] += rng.normal(scale=2.0, size=(6, 1, 3))
    dirty = MeasurementSet(data.q, data.joint_names, pts, data.rotations)
    far = NOMINAL.with_vector(NOMINAL.vector + rng.normal(scale=0.08, size=24))
    res = _quiet(
        calibrate, far, dirty, problem=ProblemOptions(loss="huber", loss_scale=0.01), solver=solver
    )
    assert np.all(np.isfinite(res.x))
    assert np.abs(res.model.params[:, [0, 2]]).max() < 2.0
    assert res.status in (0, 1, 2, 3, 5)
    if solver == "qp":
        p = res.problem
        n4 = far.n_params
        assert np.all(res.x[:n4] >= p.lower[:n4]) and np.all(res.x[:n4] <= p.upper[:n4])
    found = {o.row for o in res.outliers}
    assert {int(data.rows[i]) for i in bad} <= found
    assert len(found) <= 10
    assert res.train_errors.position_rms > 0.1  # the outliers are still in the data


def test_robust_loss_beats_linear_on_outliers():
    true = _truth(19)
    data = _data(true, 150, 20, noise=1e-4)
    test = _data(true, 100, 21, noise=0.0)
    rng = np.random.default_rng(22)
    pts = data.points.copy()
    bad = rng.choice(150, size=8, replace=False)
    pts[bad] += rng.normal(scale=0.5, size=(8, 1, 3))
    dirty = MeasurementSet(data.q, data.joint_names, pts, data.rotations)
    lin = _quiet(calibrate, NOMINAL, dirty, test=test)
    hub = _quiet(
        calibrate, NOMINAL, dirty, problem=ProblemOptions(loss="huber", loss_scale=0.002), test=test
    )
    soft = _quiet(calibrate, NOMINAL, dirty, problem=ProblemOptions(loss="soft_l1"), test=test)
    assert hub.test_errors.position_rms < 0.2 * lin.test_errors.position_rms
    assert soft.test_errors.position_rms < 0.2 * lin.test_errors.position_rms
    assert hub.test_errors.position_rms < 1e-3


def _warned_names(fn, *args, **kwargs):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res = fn(*args, **kwargs)
    msgs = [str(x.message) for x in w if issubclass(x.category, RankDeficientWarning)]
    assert msgs, "expected a RankDeficientWarning"
    return res, msgs[0]


def test_a_joint_that_never_moves_is_reported():
    true = _truth(23)
    rng = np.random.default_rng(24)
    q = rng.uniform(-2, 2, size=(80, 6))
    q[:, 2] = 0.3  # joint 3 never moves: 4 identifiable parameters fewer (4 x 5 + 6)
    data = simulate_measurements(
        true, q, measurement_frame=FRAME, markers=[MARKER], orientation=True
    )
    res, msg = _warned_names(calibrate, NOMINAL, data)
    assert res.rank == 26
    held = res.unidentifiable_names
    assert set(res.problem.gauge) == {"d1", "theta1"}  # held by the set-up, not requested
    assert len(held) == 36 - 2 - 26 and all(n in msg for n in held)
    assert res.success
    np.testing.assert_allclose(res.predict(data), data.points, atol=1e-9)


def test_identical_configurations_and_too_few_configurations():
    true = _truth(25)
    q = np.tile(np.array([[0.1, 0.5, -0.3, 0.7, 0.2, -0.4]]), (10, 1))
    data = simulate_measurements(
        true, q, measurement_frame=FRAME, markers=[MARKER], orientation=True
    )
    res, msg = _warned_names(
        calibrate, NOMINAL, data, problem=ProblemOptions(measurement_frame=FRAME, markers=[MARKER])
    )
    assert res.rank <= 6 and res.success
    np.testing.assert_allclose(res.predict(data), data.points, atol=1e-9)
    few = _data(true, 3, 26)  # 3 configurations x 6 rows = 18 < 24 + 12 parameters
    res, msg = _warned_names(calibrate, NOMINAL, few)
    assert res.rank <= 18
    np.testing.assert_allclose(res.predict(few), few.points, atol=1e-9)
    assert np.all(np.isfinite(res.x))


def test_position_only_data_cannot_give_a_marker_orientation():
    true = _truth(27)
    data = _data(true, 50, 28, orientation=False)
    est = list(NOMINAL.parameter_names[4:8]) + [
        "marker1_x",
        "marker1_y",
        "marker1_z",
        "marker_rx",
        "marker_ry",
        "marker_rz",
    ]
    res, msg = _warned_names(calibrate, NOMINAL.with_vector(np.r_[true.vector[:4], NOMINAL.vector[4:8], true.vector[8:]]), data, problem=ProblemOptions(estimate=est, measurement_frame=FRAME))  # fmt: skip
    for name in ("marker_rx", "marker_ry", "marker_rz"):
        assert name in msg
        assert not res.parameter(name).estimated
    np.testing.assert_allclose(res.model.vector[4:8], true.vector[4:8], atol=1e-9)
    np.testing.assert_allclose(res.markers[0][:3, 3], MARKER[:3, 3], atol=1e-9)


# ------------------------------------------------------------------ the paper's Table I
def _paper_run(make, solver):
    pc = make()
    data = simulate_measurements(
        pc.true,
        pc.configurations(),
        orientation=True,
        noise_position=0.1,
        quaternion_noise=0.05,
        rng=0,
    )
    est = [n for n, e in zip(pc.initial.parameter_names, pc.estimate, strict=True) if e]
    # the paper's noise, 0.1 m per coordinate (0.17 m RMS), is far beyond any real sensor:
    # the caller says so (max_residual), else the result is "not a calibration" (status -7)
    res = _quiet(calibrate, pc.initial, data, problem=ProblemOptions(estimate=est, bounds=(pc.lower, pc.upper), weights={c: 1.0 for c in pc.components}, orientation="quaternion", measurement_frame="identity", markers=None), options=SolverOptions(damping=pc.damping, max_iter=300), checks=CheckOptions(max_residual=1.0, max_rotation_residual=np.pi), solver=solver)  # fmt: skip
    return pc, data, res


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_paper_planar_3r(solver):
    pc, data, res = _paper_run(paper_3r, solver)
    assert res.success and res.rank == 6 and not res.unidentifiable_names
    assert res.nit <= 15  # the paper: 11 iterations for both solvers
    err = np.abs(res.model.vector - pc.true.vector)[pc.estimate]
    assert err.max() < 0.05  # 0.1 m noise: errors of ~1e-2 are what the data allow
    assert res.cost_history[-1] < 0.3 * res.cost_history[0]
    assert np.all(np.diff(res.cost_history) <= 0)


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_paper_stanford(solver):
    pc, data, res = _paper_run(paper_stanford, solver)
    # joint 3 prismatic with theta3 = alpha3 = a3 = 0: three exact pairs (a2, a3), (d3, d4)
    # and (theta3, theta4) act only in combination, whatever alpha3 drifts to
    assert res.success and res.rank == 21
    assert set(res.unidentifiable_names) == {"d3", "a3", "theta4"}
    bn = res.base.names
    K = res.base.K  # d4 absorbs d3, a2 absorbs a3, theta3 absorbs theta4
    for base, dep in (("d4", "d3"), ("a2", "a3"), ("theta3", "theta4")):
        assert abs(K[bn.index(base), bn.index(dep)] - 1.0) < 1e-3, (base, dep)
    assert all(h.rank == 21 for h in res.history)
    assert res.nit <= 30  # the paper: pinv 22, qp 26
    mean_cost = 2 * res.cost / data.n_samples
    assert mean_cost < 0.0375  # noise floor of the normalised-quaternion cost
    names = pc.true.parameter_names
    err = dict(zip(names, res.model.vector - pc.true.vector, strict=True))
    for n in names:
        if n not in ("theta2", "d3", "a3", "d4"):  # d3 + d4 only; theta2 may wrap by 2 pi
            assert abs(err[n]) < 0.03, n
    assert abs(np.angle(np.exp(1j * err["theta2"]))) < 0.03
    assert abs(err["d3"] + err["d4"]) < 0.03


@pytest.mark.parametrize("solver", ["pinv", "qp"])
@pytest.mark.parametrize("frame", ["identity", "estimate"])
def test_stanford_keeps_its_identifiable_subset(solver, frame):
    # once alpha3 leaves 0, theta3 and theta4 differ by a hair: the solver used to take that
    # as a rank increase, estimate both and drift along theta3 - theta4 by about 1 rad
    pc = paper_stanford()
    data = simulate_measurements(
        pc.true, pc.configurations(), orientation=True, noise_position=1e-2,
        noise_orientation=5e-3, rng=0,
    )  # fmt: skip
    first = _quiet(calibrate, pc.initial, data, problem=ProblemOptions(measurement_frame=frame, markers=None, bounds=(pc.lower, pc.upper)), options=SolverOptions(max_iter=0), solver=solver)  # fmt: skip
    res = _quiet(calibrate, pc.initial, data, problem=ProblemOptions(measurement_frame=frame, markers=None, bounds=(pc.lower, pc.upper)), solver=solver)  # fmt: skip
    expected = 21 if frame == "identity" else 25  # the frame absorbs d1 and theta1
    assert first.rank == res.rank == expected
    assert {h.rank for h in res.history} == {expected}
    assert "theta4" in res.unidentifiable_names
    assert res.success
    assert abs(res.model.params[3, 1] - pc.initial.params[3, 1]) == 0.0  # held
    assert abs(res.model.params[2, 1] - pc.true.params[2, 1]) < 0.01  # no drift


def test_a_robust_rank_increase_is_taken():
    # nominal a2 = 0 puts the tool on joint 2's axis: theta2 is unidentifiable at the start
    # only; after the first step a2 ~ 0.5 m identifies it clearly and it must be estimated
    true = DHModel([[0, 0.01, 1.0, 0], [0, -0.02, 0.5, 0]], "rr")
    rng = np.random.default_rng(0)
    q = rng.uniform(-2, 2, (50, 2))
    pts = forward_kinematics(true, q).positions + rng.normal(0, 1e-4, (50, 3))
    data = MeasurementSet(q, true.joint_names, pts)
    nominal = DHModel([[0, 0, 1.0, 0], [0, 0, 0.0, 0]], "rr")
    # a2 = 0 for a true 0.5 m is a deliberately far-off start: the explicit bounds say that
    # the caller finds a2 anywhere in [-1, 1] plausible (else status -6, implausible change)
    opts = dict(
        problem=ProblemOptions(
            estimate=["theta1", "a1", "theta2", "a2"], measurement_frame="identity",
            markers=None, weights=[1, 1, 0], bounds={"a2": (-1.0, 1.0)},
        ),
        checks=CheckOptions(check_data=False),
    )  # fmt: skip
    first = _quiet(calibrate, nominal, data, options=SolverOptions(max_iter=0), **opts)
    assert first.rank == 3 and first.unidentifiable_names == ("theta2",)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RankDeficientWarning)
        res = calibrate(nominal, data, **opts)
    assert res.success and res.rank == 4 and not res.unidentifiable_names
    np.testing.assert_allclose(res.model.vector, true.vector, atol=1e-3)


@pytest.mark.parametrize("entry", ["calibrate", "solvers.solve", "qp.solve"])
def test_rank_warning_points_at_the_callers_line(entry):
    from kalibrot_pin.problem import CalibrationProblem
    from kalibrot_pin.solvers import qp, solve

    nominal = DHModel([[0, 0, 1.0, 0], [0, 0, 0.0, 0]], "rr")  # theta2 has no effect
    q = np.random.default_rng(0).uniform(-2, 2, (20, 2))
    data = MeasurementSet(q, nominal.joint_names, forward_kinematics(nominal, q).positions)
    opts = ProblemOptions(
        estimate=["theta1", "a1", "theta2"], measurement_frame="identity", markers=None,
        weights=[1, 1, 0], orientation="none",
    )  # fmt: skip
    problem = CalibrationProblem.for_data(nominal, data, opts)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if entry == "calibrate":
            calibrate(nominal, data, problem=opts, checks=CheckOptions(check_data=False))
        elif entry == "solvers.solve":
            solve(problem, data)
        else:
            qp.solve(problem, data)
    rank = [w for w in caught if issubclass(w.category, RankDeficientWarning)]
    assert len(rank) == 1 and "theta2" in str(rank[0].message)
    assert rank[0].filename == __file__


def test_a_marker_on_the_last_axis_of_a_modified_dh_ur5_converges():
    # marker on joint 6's axis: theta5 / d5 and a6 / alpha6 are equivalent along a curved
    # manifold at the true model; the 0.1 mm marker estimate off the axis made them look
    # identifiable, and the solver crept along it (100 iterations, theta5 off by 0.18 rad)
    from kalibrot_pin.data import perturb_model, random_configurations
    from kalibrot_pin.urdf import load_robot_chain

    nominal = load_robot_chain("ur5", convention="modified").model
    rng = np.random.default_rng(11)
    true = perturb_model(nominal, rng=rng)
    marker = [np.array([0.0, 0.0, 0.1])]
    train = simulate_measurements(
        true, random_configurations(nominal, 150, rng), markers=marker, noise_position=5e-5,
        rng=rng,
    )  # fmt: skip
    test = simulate_measurements(
        true, random_configurations(nominal, 300, 5), markers=marker, noise_position=5e-5,
        rng=6,
    )  # fmt: skip
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = calibrate(nominal, train, checks=CheckOptions(check_data=False), test=test)
    assert res.success and res.nit <= 15, (res.status, res.nit)
    assert res.test_errors.position_rms < 1.05 * 5e-5 * np.sqrt(3)  # at the noise floor
    assert res.rank == 25 and res.observability.o2 < 100
    held = res.unidentifiable_names
    assert "theta6" in held and "d6" in held  # on the axis: exactly unidentifiable
    assert len({"theta5", "d5", "a6", "alpha6"} & set(held)) == 2  # two noise directions
    for name in held:  # held at the nominal values
        j = res.parameter_names.index(name)
        assert res.x[j] == res.x0[j], name
    msg = [str(w.message) for w in caught if issubclass(w.category, RankDeficientWarning)]
    assert len(msg) == 1 and "measurement noise decides" in msg[0]


def test_model_minimum_is_the_fraction_of_the_cost_left_by_the_gauss_newton_step():
    from kalibrot_pin.solvers._subset import model_minimum

    rng = np.random.default_rng(5)
    J = rng.normal(size=(30, 4)) * [1.0, 1e-3, 10.0, 1.0]  # badly scaled columns
    r = rng.normal(size=30)
    left = np.sum((r - J @ np.linalg.lstsq(J, r, rcond=None)[0]) ** 2) / np.sum(r**2)
    got = model_minimum(J.T @ J, J.T @ r, 0.5 * float(r @ r), np.ones(4))
    assert got == pytest.approx(left, rel=1e-9)
    assert model_minimum(J.T @ J, np.zeros(4), 1.0, np.ones(4)) == 1.0  # at the minimum
    assert model_minimum(np.zeros((0, 0)), np.zeros(0), 1.0, np.ones(0)) == 1.0


def _arm_session(true, M, rng, noise):
    """TALOS torso + left arm, configurations on a 4-D family (joints moving together, the
    wrist's arm_left_5 nearly still), as in the measured FIGAROH session; one marker."""
    centre = np.array([-0.2, 0.2, -0.85, 1.35, -0.05, -1.5, 0.0, 0.0, -0.12])
    L = np.zeros((9, 4))
    L[[3, 4, 7], 0] = [0.5, 0.6, 0.13]
    L[[1, 5, 8], 1] = [0.3, 0.6, 0.2]
    L[[0, 2], 2] = [0.55, 0.35]
    L[[0, 1, 5], 3] = [0.3, -0.2, 0.3]
    jitter = 0.01 * np.array([1, 1, 1, 1, 1, 1, 0.3, 1, 1])
    q = centre + rng.uniform(-1, 1, (M, 4)) @ L.T + rng.normal(0, 1, (M, 9)) * jitter
    fk = forward_kinematics(true, q)
    marker = np.array([0.056, 0.003, 0.021])
    points = fk.positions + fk.rotations @ marker + rng.normal(0, noise, (M, 3))
    return MeasurementSet(q, true.joint_names, points[:, None, :])


@pytest.mark.parametrize("seed", [0, 3])
def test_noise_directions_of_a_narrow_valley_are_held_before_the_solver_creeps(seed):
    # correlated configurations leave wrist directions (theta6, alpha7, theta8, d6, ...)
    # that the noise decides, in a narrow curved valley: the damped steps are short and each
    # lowers the cost by a steady fraction of a percent, so a check that waited for a step
    # below 0.1 % came late (iteration 6-21 here, never within 100 iterations on the
    # measured TALOS data); the Gauss-Newton model already sees the noise level at the first
    # iterations. Putting only the held parameters back after the others had moved along the
    # valley with them sent the cost 100-3000 times above the initial one.
    from kalibrot_pin.data import perturb_model
    from kalibrot_pin.urdf import load_robot_chain

    nominal = load_robot_chain("talos", "gripper_left_base_link", "base_link").model
    rng = np.random.default_rng(seed)
    true = perturb_model(nominal, rng=rng)
    train = _arm_session(true, 40, rng, 3e-4)
    test = _arm_session(true, 400, np.random.default_rng(1000 + seed), 0.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = calibrate(nominal, train, checks=CheckOptions(check_data=False), test=test)
    assert res.success and res.nit < 30, (res.status, res.nit)  # before: 30, 51
    assert max(h.cost for h in res.history) <= res.initial_cost  # LM never climbs
    msg = [str(w.message) for w in caught if issubclass(w.category, RankDeficientWarning)]
    assert len(msg) == 1 and "measurement noise decides" in msg[0]
    for name in res.unidentifiable_names:  # held at the nominal values
        j = res.parameter_names.index(name)
        assert res.x[j] == res.x0[j], name
    assert res.test_errors.position_rms < 0.45e-3  # held: no loss (0.39, 0.32 mm either way)


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_warm_start_on_a_subset_reaches_the_same_optimum(solver, monkeypatch):
    from kalibrot_pin.solvers import _lm as lm_module

    true = _truth(41)
    data = _data(true, 600, 42, noise=5e-5)
    monkeypatch.setattr(lm_module, "WARM_START_MIN", 500)
    monkeypatch.setattr(lm_module, "WARM_START_SAMPLES", 100)
    warm = calibrate(NOMINAL, data, solver=solver)
    monkeypatch.setattr(lm_module, "WARM_START_MIN", 10**9)
    cold = calibrate(NOMINAL, data, solver=solver)
    assert "warm start" in warm.message and "warm start" not in cold.message
    assert warm.success and cold.success
    np.testing.assert_allclose(warm.cost, cold.cost, rtol=1e-8)
    np.testing.assert_allclose(warm.predict(data), cold.predict(data), atol=1e-9)


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_all_parameters_with_columns_that_move_nothing(solver):
    # positions of the flange origin only, a6 = 0 held: theta6 and alpha6 of the last link
    # then have Jacobian columns of rounding noise (1e-17); with identifiable_only=False they
    # must take no step (Jacobi scaling once turned such a column into a 1e13 rad step that
    # ended the run at its second iteration) and the rest must reach the subset's optimum
    true = _truth(7).with_vector(_truth(7).vector * (np.array(NOMINAL.parameter_names) != "a6"))
    rng = np.random.default_rng(8)
    q = rng.uniform(-2.5, 2.5, size=(300, 6))
    data = simulate_measurements(true, q, orientation=False, noise_position=1e-4, rng=rng)
    kw = ProblemOptions(
        measurement_frame="identity", markers=None, orientation="none",
        estimate=["a2", "d4", "a3", "d6", "theta6", "alpha6"],
    )  # fmt: skip
    sub = _quiet(calibrate, NOMINAL, data, solver=solver, problem=kw)
    full = _quiet(
        calibrate, NOMINAL, data, solver=solver, problem=kw.replace(identifiable_only=False)
    )
    assert sub.success and full.success, (sub.message, full.message)
    names = NOMINAL.parameter_names
    assert set(sub.unidentifiable_names) == {"theta6", "alpha6"}
    for n in ("theta6", "alpha6"):
        j = names.index(n)
        assert full.model.vector[j] == NOMINAL.vector[j], n
    assert full.nit <= 10
    assert full.cost <= sub.cost * (1 + 1e-9)
    np.testing.assert_allclose(full.predict(data), sub.predict(data), atol=1e-9)


# ------------------------------------------------------------------ verdicts (issue 12)
# A solver converges on any data; a result is a success only if it is a calibration:
# status -5 nothing identified, -6 implausible DH lengths, -7 residual beyond sensor noise.
def _scaled(data, scale):
    return MeasurementSet(data.q, data.joint_names, data.points * scale, data.rotations)


def _points(model, M, seed, noise=1e-4):
    """Positions only: the tracker on the marker."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2.5, 2.5, size=(M, 6))
    return simulate_measurements(
        model, q, measurement_frame=FRAME, markers=[MARKER[:3, 3]], noise_position=noise, rng=rng
    )


@pytest.mark.parametrize("solver", ["pinv", "qp"])
@pytest.mark.parametrize("scale", [1e1, 1e2, 1e3, 1e-1, 1e-2, 1e-3])
def test_a_unit_slip_fitted_with_the_checks_off_is_never_a_success(solver, scale):
    # centimetres read as millimetres used to give "success" and links shrunk tenfold
    data = _points(_truth(7), 120, 8)
    res = _quiet(
        calibrate,
        NOMINAL,
        _scaled(data, scale),
        checks=CheckOptions(check_data=False),
        solver=solver,
    )
    assert not res.success and res.status in (-4, -6, -7), res.message
    if solver == "pinv" and res.status == -6:  # the lengths scaled by the slip: unit named
        unit = {1e1: "mm", 1e2: "cm", 1e3: "mm", 1e-1: "cm", 1e-2: "m", 1e-3: "m"}[scale]
        assert f"--length-unit {unit}" in res.message, res.message


def test_lengths_scaled_together_are_implausible_even_when_each_move_is_small():
    # a robot 8 % larger than the nominal (another model of the family, or a sensor with a
    # scale error): every length moves by less than the 0.1 m limit, together by 1.08
    true = NOMINAL.with_vector(NOMINAL.vector * np.where(_lengths(NOMINAL), 1.08, 1.0))
    res = _quiet(
        calibrate, NOMINAL, _data(true, 150, 9, noise=1e-4), checks=CheckOptions(check_data=False)
    )
    moved = np.abs(res.model.vector - NOMINAL.vector)[_lengths(NOMINAL)]
    assert moved.max() < 0.1
    assert res.status == -6 and not res.success
    assert "changed together by a factor 1.08" in res.message
    assert "another robot, or a sensor with a scale error" in res.message
    # the same change is accepted when the caller's bounds allow it
    bounds = {n: (-2.0, 2.0) for n, is_len in zip(NOMINAL.parameter_names, _lengths(NOMINAL),
                                                  strict=True) if is_len}  # fmt: skip
    ok = _quiet(
        calibrate, NOMINAL, _data(true, 150, 9, noise=1e-4), problem=ProblemOptions(bounds=bounds)
    )
    assert ok.success, ok.message


def _lengths(model):
    return np.array([n[0] in "da" and not n.startswith("alpha") for n in model.parameter_names])


def test_a_length_moved_beyond_the_default_bound_is_implausible():
    params = NOMINAL.params.copy()
    params[1, 2] += 0.15  # a2: 0.45 -> 0.60 m, a different robot
    true = NOMINAL.replace(params=params)
    res = _quiet(
        calibrate, NOMINAL, _data(true, 150, 10, noise=1e-4), checks=CheckOptions(check_data=False)
    )
    assert res.status == -6 and not res.success
    assert "a2 moved by 0.15 m (0.45 -> 0.6 m; limit 0.1 m" in res.message


@pytest.mark.parametrize(
    ("m", "options", "fragment"),
    [
        (3, {}, "None of the 22 requested robot parameters is identifiable"),
        (40, {"estimate": []}, "No parameter was requested"),
        (4, {"identifiable_only": False}, "4 configurations x 3 residual rows = 12 equations"),
    ],
)
def test_a_fit_that_identifies_nothing_is_status_minus_5(m, options, fragment):
    # three configurations (9 equations for 33 parameters) used to be a "success" whose
    # calibrated model is the nominal one plus a fitted frame and marker
    data = _points(_truth(11), m, 12)
    res = _quiet(
        calibrate, NOMINAL, data, problem=ProblemOptions(**options),
        checks=CheckOptions(check_data=False),
    )  # fmt: skip
    assert res.status == -5 and not res.success
    assert res.message.startswith("Nothing identified") and fragment in res.message


def test_registration_alone_is_a_calibration_of_the_frame():
    # asking for the frame and markers only (no robot parameter) is not "nothing identified"
    data = _data(_truth(13), 30, 14, noise=1e-4)
    names = [f"frame_{a}" for a in ("x", "y", "z", "rx", "ry", "rz")]
    names += ["marker1_x", "marker1_y", "marker1_z", "marker_rx", "marker_ry", "marker_rz"]
    res = _quiet(calibrate, NOMINAL, data, problem=ProblemOptions(estimate=names))
    assert res.success and res.status > 0, res.message


def test_a_residual_beyond_sensor_noise_is_not_a_success():
    # the data measured at a frame 0.3 m off the tip, the markers held at the tip and the
    # joint offsets and sensor frame estimated: the fit converges, centimetres off every point
    tool = np.eye(4)
    tool[:3, 3] = [0.0, 0.2, 0.25]
    data = _points(_truth(15).replace(tool=tool), 100, 16)
    est = [*NOMINAL.joint_offset_names, *(f"frame_{a}" for a in ("x", "y", "z", "rx", "ry", "rz"))]
    res = _quiet(
        calibrate,
        NOMINAL,
        data,
        problem=ProblemOptions(markers=None, estimate=est),
        checks=CheckOptions(check_data=False),
    )
    rms = res.train_errors.position_rms
    assert rms > 0.02
    assert res.status == -7 and not res.success
    assert f"training position RMS {rms * 1e3:.4g} mm > 20 mm" in res.message
    assert "Check the tip frame (--tip)" in res.message
    off = _quiet(calibrate, NOMINAL, data, problem=ProblemOptions(markers=None, estimate=est), checks=CheckOptions(check_data=False, max_residual=np.inf))  # fmt: skip
    assert off.success and off.x.tobytes() == res.x.tobytes()


def test_orientations_beyond_sensor_noise_are_not_a_success():
    data = _data(_truth(17), 120, 18, noise=0.0)
    rng = np.random.default_rng(19)
    from kalibrot_pin.geometry import exp3

    noisy = MeasurementSet(data.q, data.joint_names, data.points,
                           data.rotations @ exp3(rng.normal(scale=0.1, size=(120, 3))))  # fmt: skip
    res = _quiet(calibrate, NOMINAL, noisy, checks=CheckOptions(check_data=False))
    assert res.status == -7 and "training rotation RMS" in res.message
    assert "> 5 deg" in res.message
    ok = _quiet(
        calibrate,
        NOMINAL,
        noisy,
        checks=CheckOptions(check_data=False, max_rotation_residual=np.pi),
    )
    assert ok.success, ok.message


def test_gross_outliers_are_left_out_of_the_residual_verdict():
    data = _points(_truth(20), 150, 21)
    pts = data.points.copy()
    pts[[3, 50, 90]] += 2.0  # three points 3.5 m off: reported as outliers, not the fit
    dirty = MeasurementSet(data.q, data.joint_names, pts, rows=data.rows)
    res = _quiet(
        calibrate,
        NOMINAL,
        dirty,
        problem=ProblemOptions(loss="huber"),
        checks=CheckOptions(check_data=False),
    )
    assert res.train_errors.position_rms > 0.1  # the plain RMS counts the outliers
    assert res.success, res.message
    assert {o.index for o in res.outliers} >= {3, 50, 90}


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), True, "1"])
def test_max_residual_must_be_positive(value):
    data = _data(_truth(), 10, 0)
    with pytest.raises(ProblemError, match="`max_residual` must be a number > 0"):
        calibrate(NOMINAL, data, checks=CheckOptions(max_residual=value))


def test_verbose_output_is_logged_not_printed(capsys, caplog):
    """verbose=2 logs the per-iteration table on PROGRESS_LOGGER; the library prints nothing
    (the CLI's --verbose prints it)."""
    import logging

    from kalibrot_pin.data import simulate_measurements
    from kalibrot_pin.solvers import PROGRESS_LOGGER, calibrate

    model = ur5_like()
    rng = np.random.default_rng(3)
    q = rng.uniform(-np.pi, np.pi, (60, model.n_joints))
    data = simulate_measurements(model, q, noise_position=5e-5, rng=rng)
    with caplog.at_level(logging.INFO, logger=PROGRESS_LOGGER), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        calibrate(model, data, options=SolverOptions(verbose=2))
    assert capsys.readouterr().out == ""
    lines = [r.getMessage() for r in caplog.records if r.name == PROGRESS_LOGGER]
    assert lines[0].split() == ["iter", "cost", "trial", "cost", "lambda", "|step|", "ok"]
    assert lines[1].split()[0] == "0" and "iterations)" in lines[-1]

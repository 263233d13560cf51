"""Numerical edge cases: data that cannot identify the model, far-off starts, divergence.

Every case uses synthetic truth: the identifiable part (the predictions, and the parameters
the rank analysis keeps) must be recovered, the rest named in a RankDeficientWarning.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from strategies import ur5_like

from kalibrot_pin.data import MeasurementSet, perturb_model, simulate_measurements
from kalibrot_pin.exceptions import DatasetError, DataWarning, RankDeficientWarning
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import SolverOptions, calibrate

P2 = np.pi / 2
NOMINAL = ur5_like()
FRAME = se3.transform(se3.rot_y(0.4) @ se3.rot_z(-0.2), [0.8, -1.0, 0.3])
MARKER = [0.03, 0.01, 0.05]
TRUE = perturb_model(NOMINAL, length_std=2e-3, angle_std=2e-3, rng=5)


def _sim(q, model=TRUE, orientation=False, **kw):
    return simulate_measurements(
        model, q, measurement_frame=FRAME, markers=[MARKER], orientation=orientation, **kw
    )


def _record(fn, *args, **kwargs):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res = fn(*args, **kwargs)
    rank = [str(x.message) for x in w if issubclass(x.category, RankDeficientWarning)]
    data = [str(x.message) for x in w if issubclass(x.category, DataWarning)]
    return res, rank, data


def _held_named(res, rank_msgs):
    held = res.unidentifiable_names
    assert held, "expected parameters held at their initial values"
    assert rank_msgs and all(name in rank_msgs[-1] for name in held)
    return held


# --------------------------------------------------------------------------- rank deficiency
def test_a_joint_that_never_moves_names_the_joint_and_the_held_parameters():
    rng = np.random.default_rng(1)
    q = rng.uniform(-2, 2, (90, 6))
    q[:, 3] = 0.4
    res, rank, data = _record(calibrate, NOMINAL, _sim(q))
    assert any("joint 'q4' never moves" in m and "theta4" in m for m in data)
    held = _held_named(res, rank)
    assert "theta4" in held or "d4" in held or "alpha3" in held
    q_test = rng.uniform(-2, 2, (40, 6))
    q_test[:, 3] = 0.4  # predictions at the unexcited joint's value are identifiable
    test = _sim(q_test)
    np.testing.assert_allclose(res.predict(test), test.points, atol=1e-8)


def test_identical_configurations_fix_one_pose_only():
    q = np.tile([[0.3, -0.8, 1.1, 0.2, -0.5, 0.9]], (12, 1))
    data = _sim(q, orientation=True)
    res, rank, dw = _record(calibrate, NOMINAL, data)
    assert any("all 12 configurations are identical" in m for m in dw)
    _held_named(res, rank)
    assert res.rank <= 6
    np.testing.assert_allclose(res.predict(data), data.points, atol=1e-9)
    assert np.all(np.isfinite(res.x))


def test_fewer_configurations_than_parameters():
    q = np.random.default_rng(2).uniform(-2, 2, (4, 6))
    data = _sim(q)
    res, rank, dw = _record(calibrate, NOMINAL, data)
    assert any("4 configurations x 3 residual rows = 12 equations" in m for m in dw)
    held = _held_named(res, rank)
    assert len(held) >= len(res.problem.estimated_names) - 12
    np.testing.assert_allclose(res.predict(data), data.points, atol=1e-8)


def test_collinear_points_of_a_prismatic_axis():
    model = DHModel([[0.2, 0.0, 0.1, 0.3]], "p")
    true = model.with_vector(model.vector + [0.0, 0.0, 0.004, 0.01])
    q = np.linspace(0.0, 0.5, 30)[:, None]
    data = _sim(q, model=true)
    res, rank, dw = _record(calibrate, model, data)
    assert any("collinear" in m for m in dw)
    _held_named(res, rank)
    q_new = np.array([[0.05], [0.33], [0.61]])  # new points on the line are predicted
    new = _sim(q_new, model=true)
    np.testing.assert_allclose(res.predict(new), new.points, atol=1e-9)


def test_position_only_data_cannot_give_the_marker_orientation():
    q = np.random.default_rng(3).uniform(-2, 2, (80, 6))
    data = _sim(q)
    est = list(NOMINAL.parameter_names) + ["marker_rx", "marker_ry", "marker_rz"]
    est += ["marker1_x", "marker1_y", "marker1_z"]
    est += [f"frame_{a}" for a in ("x", "y", "z", "rx", "ry", "rz")]
    res, rank, dw = _record(calibrate, NOMINAL, data, problem=ProblemOptions(estimate=est))
    assert any("marker_rx, marker_ry, marker_rz" in m and "positions only" in m for m in dw)
    held = _held_named(res, rank)
    assert {"marker_rx", "marker_ry", "marker_rz"} <= set(held)
    np.testing.assert_allclose(res.markers[0][:3, :3], np.eye(3))  # held at the initial value
    test = _sim(np.random.default_rng(4).uniform(-2, 2, (30, 6)))
    np.testing.assert_allclose(res.predict(test), test.points, atol=1e-8)
    # an identifiable parameter is recovered exactly
    a2 = res.model.params[1, 2]
    assert abs(a2 - TRUE.params[1, 2]) < 1e-8 or "a2" in held


def test_empty_and_single_configuration_sets():
    empty = MeasurementSet(np.zeros((0, 6)), NOMINAL.joint_names, np.zeros((0, 1, 3)))
    with pytest.raises(DatasetError, match="no configuration"):
        calibrate(NOMINAL, empty)
    one = _sim(np.array([[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]]))
    res, rank, _ = _record(calibrate, NOMINAL, one)
    assert np.all(np.isfinite(res.x)) and rank
    np.testing.assert_allclose(res.predict(one), one.points, atol=1e-9)


# --------------------------------------------------------------------------- far-off, divergence
@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_a_far_off_start_stops_cleanly_inside_the_bounds(solver):
    rng = np.random.default_rng(6)
    data = _sim(rng.uniform(-2, 2, (100, 6)), noise_position=1e-4, rng=7)
    far = NOMINAL.with_vector(NOMINAL.vector + rng.normal(scale=[0.3, 0.6, 0.3, 0.6] * 6))
    res, _, _ = _record(calibrate, far, data, options=SolverOptions(max_iter=40), solver=solver)
    assert np.all(np.isfinite(res.x)) and np.isfinite(res.cost)
    # -6: lengths 0.3 m off the truth are moved back by more than a calibration corrects,
    # so the result is flagged as implausible (the far-off start is the nominal model)
    assert res.status in (-6, -4, 0, 1, 2, 3, 5) and res.message
    assert res.cost <= res.initial_cost
    moved = np.abs(res.model.vector - far.vector).reshape(-1, 4)[:, [0, 2]]
    if moved.max() > 1.5:  # a runaway link is never reported as a success
        assert res.status == -4 and not res.success
        assert "moved by" in res.message and "solver='qp'" in res.message
    else:
        assert res.status != -4
    if moved.max() >= 0.1:  # more than the default bound: never a success
        assert res.status in (-6, -4) and not res.success and "moved by" in res.message
    if solver == "qp":
        p = res.problem
        est = p.estimate
        assert np.all(res.x[est] >= p.lower[est] - 1e-12)
        assert np.all(res.x[est] <= p.upper[est] + 1e-12)


def test_the_divergence_guard_flags_a_400_m_link_only():
    from kalibrot_pin.solvers import divergence_guard

    data = _sim(np.random.default_rng(13).uniform(-2, 2, (40, 6)))
    res, _, _ = _record(calibrate, NOMINAL, data)
    assert res.success and divergence_guard(res) is res
    params = res.model.params.copy()
    params[2, 0] += 400.0
    runaway = dataclasses.replace(res, model=res.model.replace(params=params))
    flagged = divergence_guard(runaway)
    assert not flagged.success and flagged.status == -4
    assert "d3 moved by 400 m" in flagged.message
    nan = dataclasses.replace(res, x=np.full_like(res.x, np.nan))
    assert divergence_guard(nan).status == -1


def test_a_wrong_tip_frame_is_flagged_and_does_not_blow_up():
    tool = se3.transform(se3.rot_x(0.5), [0.0, 0.25, 0.4])  # data measured at another frame
    q = np.random.default_rng(8).uniform(-2, 2, (80, 6))
    data = simulate_measurements(
        TRUE.replace(tool=tool), q, measurement_frame=FRAME, orientation=True
    )
    res, _, dw = _record(
        calibrate,
        NOMINAL,
        data,
        problem=ProblemOptions(markers=None, estimate=list(NOMINAL.parameter_names)),
    )
    assert any("wrong tip frame" in m for m in dw)
    assert np.all(np.isfinite(res.x))
    if np.abs(res.model.params[:, [0, 2]]).max() > 5.0:  # the nearly parallel axes ran away
        assert res.status == -4 and not res.success and "moved by" in res.message


def test_metre_outliers_with_a_linear_loss_stay_finite_and_are_reported():
    rng = np.random.default_rng(9)
    data = _sim(rng.uniform(-2, 2, (120, 6)), noise_position=1e-4, rng=10)
    pts = data.points.copy()
    bad = rng.choice(120, size=5, replace=False)
    pts[bad] += rng.normal(scale=10.0, size=(5, 1, 3))
    dirty = MeasurementSet(data.q, data.joint_names, pts, None, rows=data.rows)
    res, _, _ = _record(calibrate, NOMINAL, dirty)
    assert np.all(np.isfinite(res.x))
    assert {int(data.rows[i]) for i in bad} <= {o.row for o in res.outliers}
    assert np.abs(res.model.params[:, [0, 2]]).max() < 5.0


@pytest.mark.parametrize("solver", ["pinv", "qp"])
def test_results_are_bitwise_deterministic(solver):
    rng = np.random.default_rng(11)
    data = _sim(rng.uniform(-2, 2, (80, 6)), orientation=True, noise_position=1e-4, rng=12)
    runs = [
        _record(
            calibrate,
            NOMINAL,
            data,
            problem=ProblemOptions(loss="huber"),
            solver=solver,
            test=0.25,
            rng=3,
        )[0]
        for _ in range(2)
    ]
    a, b = runs
    assert a.x.tobytes() == b.x.tobytes()
    assert a.cost_history.tobytes() == b.cost_history.tobytes()
    assert a.test_errors.position_rms == b.test_errors.position_rms
    assert a.status == b.status and a.nit == b.nit


@pytest.mark.parametrize("orientation", [False, True])
def test_cli_estimate_markers_asks_for_marker_rotations_only_with_orientations(orientation):
    import argparse

    from kalibrot_pin.cli._common import _Robot
    from kalibrot_pin.cli._options import _estimate_names

    model = DHModel([[0.3, 0, 0.2, 0], [0, 0, 0.25, 0]], "rr")
    args = argparse.Namespace(
        estimate="markers", fix=None, measurement_frame="estimate", markers="estimate"
    )
    from kalibrot_pin.data import MeasurementSet

    rot = np.tile(np.eye(3), (4, 1, 1)) if orientation else None
    data = MeasurementSet(np.zeros((4, 2)), model.joint_names, np.zeros((4, 2, 3)), rot)
    base = ProblemOptions(measurement_frame="estimate", markers="estimate")
    names = _estimate_names(_Robot(model=model), data, base, args)
    assert [n for n in names if n.startswith("marker") and n[6] != "_"] == [
        "marker1_x", "marker1_y", "marker1_z", "marker2_x", "marker2_y", "marker2_z",
    ]  # fmt: skip
    rotations = [n for n in names if n.startswith("marker_r")]
    assert rotations == (["marker_rx", "marker_ry", "marker_rz"] if orientation else [])

"""Variance components: noise levels from the residuals, and weights that follow them."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import MARKER_POSE, SENSOR_FRAME, arm6

from kalibrot_pin.analysis import variance_components
from kalibrot_pin.data import simulate_measurements
from kalibrot_pin.exceptions import DataWarning, ProblemError, RankDeficientWarning
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import SolverOptions, calibrate

NOMINAL = arm6()
FRAME = SENSOR_FRAME
MARKER = MARKER_POSE


def _truth(seed):
    rng = np.random.default_rng(seed)
    return NOMINAL.with_vector(NOMINAL.vector + rng.normal(scale=2e-3, size=24))


def _data(model, M, seed, sp, so):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2.5, 2.5, size=(M, 6))
    return simulate_measurements(
        model, q, measurement_frame=FRAME, markers=[MARKER], orientation=True,
        noise_position=sp, noise_orientation=so, rng=rng,
    )  # fmt: skip


def _quiet(*args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficientWarning)
        warnings.simplefilter("ignore", DataWarning)  # 3 deg of orientation noise is flagged
        return calibrate(*args, **kwargs)


@pytest.mark.parametrize(("sp", "so"), [(1e-4, 5e-2), (1e-3, 1e-3), (2e-3, 1e-4)])
def test_the_noise_levels_are_recovered(sp, so):
    true = _truth(1)
    train = _data(true, 400, 2, sp, so)
    res = _quiet(NOMINAL, train, auto_weights=True)
    vc = res.variance_components
    assert res.success and vc is not None and vc.converged
    assert vc.groups == ("position", "orientation")
    assert vc.rounds <= 4
    # the simulator's orientation noise is a rotation vector with sigma per axis
    np.testing.assert_allclose(vc.sigma, [sp, so], rtol=0.08)
    np.testing.assert_allclose(res.problem.weights[3:], (vc.sigma[0] / vc.sigma[1]) ** 2, rtol=0.03)
    np.testing.assert_array_equal(res.problem.weights[:3], 1.0)
    # the redundancies share out the residual degrees of freedom
    assert sum(vc.n_rows) == 6 * 400
    n_est = len(res.estimated_names)
    assert sum(vc.redundancy) == pytest.approx(6 * 400 - n_est, abs=1e-6)


def test_noise_weights_restore_the_position_accuracy():
    # a precise tracker (0.1 mm) with a poor orientation (3 deg): unit weights let the
    # orientation rows decide the fit and the points are predicted far worse than their noise
    sp, so = 1e-4, 5e-2
    true = _truth(3)
    train, test = _data(true, 300, 4, sp, so), _data(true, 300, 5, sp, so)
    unit = _quiet(NOMINAL, train, problem=ProblemOptions(weights="unit"), test=test)
    auto = _quiet(NOMINAL, train, test=test)  # noise-level weights by default
    floor = np.sqrt(3) * sp
    assert unit.test_errors.position_rms > 3 * floor
    assert auto.test_errors.position_rms <= 1.10 * floor
    assert auto.test_errors.orientation_rms <= unit.test_errors.orientation_rms * 1.05


def test_position_only_data_is_one_group():
    true = _truth(6)
    rng = np.random.default_rng(7)
    q = rng.uniform(-2.5, 2.5, size=(200, 6))
    data = simulate_measurements(true, q, measurement_frame=FRAME, noise_position=1e-4, rng=rng)
    plain = _quiet(NOMINAL, data, auto_weights=False)
    auto = _quiet(NOMINAL, data, auto_weights=True)
    vc = auto.variance_components
    assert vc is not None and vc.groups == ("position",) and vc.rounds == 1
    np.testing.assert_array_equal(auto.x, plain.x)
    assert vc.sigma[0] == pytest.approx(1e-4, rel=0.1)
    # the same estimate from the function, on a result computed without the option
    again = variance_components(plain, data)
    assert again.sigma == pytest.approx(vc.sigma)
    assert plain.variance_components is None


def test_the_result_records_the_weights_and_the_noise():
    train = _data(_truth(8), 200, 9, 1e-3, 1e-2)
    d = _quiet(NOMINAL, train, auto_weights=True).to_dict()
    vc = d["variance_components"]
    assert vc["groups"] == ["position", "orientation"]
    assert d["weights"][3] == pytest.approx(vc["weights"][3])
    assert vc["weights"][3] == pytest.approx((vc["sigma"][0] / vc["sigma"][1]) ** 2, rel=0.03)
    assert (
        _quiet(
            NOMINAL,
            train,
            problem=ProblemOptions(weights="unit"),
            options=SolverOptions(max_iter=2),
        ).to_dict()["variance_components"]
        is None
    )
    line = [s for s in _quiet(NOMINAL, train, auto_weights=True).summary().splitlines()
            if "noise estimated" in s]  # fmt: skip
    assert len(line) == 1 and " mm, orientation " in line[0] and " deg (" in line[0]


def test_a_robust_loss_is_refused():
    train = _data(_truth(8), 50, 9, 1e-3, 1e-2)
    with pytest.raises(ProblemError, match="auto_weights=True. needs loss='linear'"):
        calibrate(NOMINAL, train, problem=ProblemOptions(loss="huber"), auto_weights=True)


@settings(max_examples=10, deadline=None)
@given(
    log_sp=st.floats(-5.0, -2.0),
    log_so=st.floats(-4.0, -1.5),
    m=st.integers(40, 160),
    seed=st.integers(0, 2**16),
)
def test_redundancy_shares_add_up(log_sp, log_so, m, seed):
    # whatever the noise levels and the number of configurations, the two groups' shares of
    # the redundancy are each within (0, n_g) and add up to n_rows - n_estimated
    train = _data(_truth(seed), m, seed + 1, 10.0**log_sp, 10.0**log_so)
    res = _quiet(NOMINAL, train, options=SolverOptions(max_iter=30))
    vc = variance_components(res, train)
    assert vc.groups == ("position", "orientation")
    assert all(0 < r < n for r, n in zip(vc.redundancy, vc.n_rows, strict=True))
    assert sum(vc.redundancy) == pytest.approx(6 * m - len(res.estimated_names), abs=1e-6)
    # the weights they imply put both groups' variance factors on the positions' one
    assert vc.weights[:3] == (1.0, 1.0, 1.0)
    assert vc.weights[3] > 0


def test_weights_that_are_not_numbers_get_a_clear_error():
    train = _data(_truth(8), 30, 9, 1e-3, 1e-2)
    with pytest.raises(ProblemError, match=r"`weights` must be a mapping .*auto_weights=True"):
        calibrate(NOMINAL, train, problem=ProblemOptions(weights="auto"))
    with pytest.raises(ProblemError, match=r"`weights` must be a mapping component -> weight"):
        calibrate(NOMINAL, train, problem=ProblemOptions(weights=[1, 1, 1, "a", 1, 1]))

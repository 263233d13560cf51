"""Noise-level weights by default: a Panda measured in position and orientation, no flag.

Issue 14, "what it must show" 4: a simulated Panda (example-robot-data) measured with
positions and orientations (0.2 mm, 0.1 deg), calibrated with no weighting option, predicts
held-out positions within 2 % of the true model's own held-out error; unit weights
(Kalibrot's) do worse, because 0.1 deg = 1.7 mrad of orientation noise then outweighs
0.2 mm of position noise by (1.7 / 0.2)^2 = 76.

The true model's held-out error is computed the way the package reports a held-out RMS:
``calibrate(true, train, test=test, max_iter=0)`` with the true sensor frame and tracked
body given (nothing moves), its ``test_errors.position_rms`` -- the same
:class:`~kalibrot_pin.results.ErrorReport` of the same test set as the calibrated models'.
It is the realised noise of that test set (about ``sqrt(3) * 0.2 mm``), not the nominal
floor. Measured (4 seeds, 500 training and 500 held-out poses): default weights 1.007 to
1.010 times the true model's error, unit weights 1.031 to 1.051.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
from kalibrot_pin.geometry import matrix_from_rpy, transform
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import SolverOptions, calibrate
from kalibrot_pin.urdf import load_robot_chain

NOISE_POSITION = 2e-4  # [m]
NOISE_ANGLE = math.radians(0.1)  # std of each rotation-vector component [rad]
BODY = transform(matrix_from_rpy(np.array([0.3, -0.1, 0.8])), np.array([0.0, 0.03, 0.04]))
MOCAP = transform(matrix_from_rpy(np.array([0.0, 0.0, -1.2])), np.array([-1.5, 0.8, -0.9]))
SEEDS = (0, 1, 2, 3)
M_TRAIN = M_TEST = 500


def simulate_and_calibrate():
    """Per seed: (default fit, unit-weight fit, the true model evaluated the same way)."""
    chain = load_robot_chain("panda")
    runs = []
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        true = perturb_model(chain.model, rng=rng)
        train, test = (
            simulate_measurements(
                true,
                random_configurations(chain.model, m, rng),
                measurement_frame=MOCAP,
                markers=[BODY],
                orientation=True,
                noise_position=NOISE_POSITION,
                noise_orientation=NOISE_ANGLE,
                rng=rng,
            )  # fmt: skip
            for m in (M_TRAIN, M_TEST)
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the held link-1 / link-7 parameters
            default = calibrate(chain.model, train, test=test)
            unit = calibrate(chain.model, train, problem=ProblemOptions(weights="unit"), test=test)
            truth = calibrate(
                true,
                train,
                problem=ProblemOptions(measurement_frame=MOCAP, markers=[BODY]),
                options=SolverOptions(max_iter=0),
                test=test,
            )
        runs.append((default, unit, truth))
    return runs


@pytest.fixture(scope="module")
def panda_runs():
    return simulate_and_calibrate()


def test_default_weights_predict_held_out_positions_within_2_percent_of_the_true_model(
    panda_runs,
):
    ratios = []
    for default, _, truth in panda_runs:
        assert default.success
        assert np.array_equal(truth.model.vector, truth.problem.model.vector)  # nothing moved
        ratios.append(default.test_errors.position_rms / truth.test_errors.position_rms)
    assert float(np.mean(ratios)) <= 1.02, ratios
    assert max(ratios) <= 1.02, ratios


def test_unit_weights_do_worse_on_held_out_positions(panda_runs):
    default = [d.test_errors.position_rms / t.test_errors.position_rms for d, _, t in panda_runs]
    unit = [u.test_errors.position_rms / t.test_errors.position_rms for _, u, t in panda_runs]
    assert float(np.mean(unit)) > 1.02, unit  # outside the bar the default meets
    assert all(u > d for u, d in zip(unit, default, strict=True)), (unit, default)


def test_the_default_estimates_both_noise_levels(panda_runs):
    for default, unit, _ in panda_runs:
        vc = default.variance_components
        assert vc is not None and vc.converged
        assert vc.groups == ("position", "orientation")
        np.testing.assert_allclose(vc.sigma, [NOISE_POSITION, NOISE_ANGLE], rtol=0.1)
        # the orientation rows weighted by (sigma_p / sigma_o)^2 against unit position rows
        w = dict(zip(default.problem.component_names, default.problem.weights, strict=True))
        assert w["x"] == 1.0
        assert w["rx"] == pytest.approx((vc.sigma[0] / vc.sigma[1]) ** 2, rel=0.03)
        assert unit.variance_components is None

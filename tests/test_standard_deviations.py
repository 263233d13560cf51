"""The reported standard deviations match the spread of the estimates over noise draws.

A Monte Carlo check: one simulated tracker campaign (a UR5-like arm, a sensor 2 m away
rotated by 2.4 rad, a marker 10 cm from the flange) repeated over independent noise draws;
the standard deviation the calibration reports for each estimated parameter is compared
with the empirical standard deviation of its estimates, in the same coordinates (the
rotation vector of the sensor frame, not the solver's local steps).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from strategies import configurations, ur5_like

from kalibrot_pin.data import perturb_model, simulate_measurements
from kalibrot_pin.geometry import matrix_from_rpy, transform
from kalibrot_pin.solvers import CheckOptions, calibrate

DRAWS = 48
NOISE = 1e-4  # m


@pytest.fixture(scope="module")
def monte_carlo():
    nominal = ur5_like()
    true = perturb_model(nominal, rng=41)
    frame = transform(matrix_from_rpy(np.array([0.02, -0.03, 2.4])), np.array([2.1, -0.6, 0.35]))
    marker = [0.01, -0.02, 0.1]
    q = configurations(nominal, 80, 42)
    estimates, stds = [], []
    names = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for draw in range(DRAWS):
            data = simulate_measurements(
                true, q, measurement_frame=frame, markers=[marker], noise_position=NOISE,
                rng=1000 + draw,
            )  # fmt: skip
            res = calibrate(nominal, data, checks=CheckOptions(check_data=False))
            est = [p.estimated for p in res.parameters]
            if names is None:
                names = [p.name for p, e in zip(res.parameters, est, strict=True) if e]
            assert [p.name for p, e in zip(res.parameters, est, strict=True) if e] == names
            estimates.append([p.final for p in res.parameters if p.estimated])
            stds.append([p.std for p in res.parameters if p.estimated])
    return names, np.array(estimates), np.array(stds)


def test_reported_std_matches_the_empirical_spread(monte_carlo):
    names, estimates, stds = monte_carlo
    empirical = estimates.std(axis=0, ddof=1)
    reported = np.median(stds, axis=0)
    ratio = reported / empirical
    # with 48 draws the empirical std is known to about 10 %: the median ratio over all
    # parameters must be near 1, and no parameter far off
    assert 0.88 < float(np.median(ratio)) < 1.14, dict(zip(names, ratio.round(2), strict=True))
    assert np.all((ratio > 0.65) & (ratio < 1.5)), dict(zip(names, ratio.round(2), strict=True))


@pytest.mark.parametrize("group", ["frame_r", "frame_", "marker1_", "theta", "alpha", "a", "d"])
def test_each_kind_of_parameter_is_reported_in_the_convention_of_its_value(monte_carlo, group):
    names, estimates, stds = monte_carlo
    sel = [
        i for i, n in enumerate(names)
        if n.startswith(group) and not (group == "a" and n.startswith("alpha"))
    ]  # fmt: skip
    assert sel, group
    ratio = np.median(stds[:, sel], axis=0) / estimates[:, sel].std(axis=0, ddof=1)
    assert 0.8 < float(np.median(ratio)) < 1.25, (group, ratio.round(2))

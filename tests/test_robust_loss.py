"""Robust losses with the automatic scale: they down-weight corrupt rows and say so."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from strategies import configurations, ur5_like

from kalibrot_pin.data import MeasurementSet, perturb_model, simulate_measurements
from kalibrot_pin.geometry import transform
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import CheckOptions, calibrate

NOISE = 1e-4
FRAME = transform(None, np.array([2.0, 0.0, 0.3]))


@pytest.fixture(scope="module")
def campaign():
    nominal = ur5_like()
    true = perturb_model(nominal, rng=1)
    sim = dict(measurement_frame=FRAME, markers=[[0, 0, 0.1]], noise_position=NOISE)
    train = simulate_measurements(true, configurations(nominal, 100, 2), rng=3, **sim)
    test = simulate_measurements(true, configurations(nominal, 50, 4), rng=5, **sim)
    rng = np.random.default_rng(9)
    idx = rng.choice(100, 40, replace=False)  # 40 % of the rows 3 mm off
    pts = train.points.copy()
    pts[idx] += rng.normal(size=(40, 1, 3)) * 3e-3
    corrupt = MeasurementSet(train.q, train.joint_names, pts)
    return nominal, train, corrupt, test


def _fit(nominal, data, test, loss):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return calibrate(
            nominal,
            data,
            problem=ProblemOptions(loss=loss),
            checks=CheckOptions(check_data=False),
            test=test,
        )


@pytest.mark.parametrize("loss", ["huber", "soft_l1"])
def test_the_automatic_scale_down_weights_corrupt_rows(campaign, loss):
    nominal, clean, corrupt, test = campaign
    floor = _fit(nominal, clean, test, "linear").test_errors.position_rms
    plain = _fit(nominal, corrupt, test, "linear").test_errors.position_rms
    robust = _fit(nominal, corrupt, test, loss).test_errors.position_rms
    assert plain > 4.0 * floor  # least squares follows the corrupt rows
    assert robust < 1.6 * floor, (robust / floor, plain / floor)


def test_the_result_records_the_loss_and_its_scale(campaign):
    nominal, clean, _, test = campaign
    res = _fit(nominal, clean, test, "huber")
    d = res.to_dict()
    assert d["loss"]["name"] == "huber" and d["loss"]["scale"] == "automatic"
    # clean data: the scale is the 95 % quantile of the noise's squared norm (3 rows)
    expected = np.sqrt(7.8147) * NOISE
    assert d["loss"]["final_scale"] == pytest.approx(expected, rel=0.2)
    assert "robust loss huber, scale" in res.summary()
    linear = _fit(nominal, clean, test, "linear")
    assert linear.to_dict()["loss"] == {"name": "linear", "scale": "automatic", "final_scale": None}

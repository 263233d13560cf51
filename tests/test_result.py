"""CalibrationResult: JSON export, summary, predictions, evaluation."""

from __future__ import annotations

import json
import warnings

import numpy as np

from kalibrot_pin.data import simulate_measurements
from kalibrot_pin.exceptions import RankDeficientWarning
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.results import RESULT_FORMAT
from kalibrot_pin.solvers import CheckOptions, calibrate

NOMINAL = DHModel([[0.3, 0, 0.1, np.pi / 2], [0, 0.2, 0.5, 0], [0.1, 0, 0.3, -np.pi / 2]], "rrr")
FRAME = se3.exp6(np.array([0.5, 0.2, -0.1, 0.0, 0.1, 0.4]))


def _result():
    rng = np.random.default_rng(0)
    true = NOMINAL.with_vector(NOMINAL.vector + rng.normal(scale=3e-3, size=12))
    q = rng.uniform(-2, 2, size=(100, 3))
    data = simulate_measurements(
        true, q, measurement_frame=FRAME, markers=[[0.02, 0.0, 0.05], [0.0, 0.03, 0.04]],
        noise_position=1e-4, rng=1,
    )  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficientWarning)
        return calibrate(NOMINAL, data, test=0.25, rng=3), data


def test_to_dict_is_json_ready_and_complete():
    res, _ = _result()
    d = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert d["format"] == RESULT_FORMAT == "kalibrot-pin/result@1"
    assert set(d["measurement_frame"]) == {"xyz", "quat_xyzw"}
    np.testing.assert_allclose(d["measurement_frame"]["xyz"], res.measurement_frame[:3, 3])
    R = se3.matrix_from_quat(np.array(d["measurement_frame"]["quat_xyzw"]))
    np.testing.assert_allclose(R, res.measurement_frame[:3, :3], atol=1e-12)
    assert len(d["markers"]) == 2
    row = d["parameters"][0]
    assert set(row) >= {"name", "joint", "initial", "final", "std", "estimated", "identifiable"}
    assert d["iterations"] == res.nit == len(d["history"])
    assert d["train"]["n_samples"] == 75 and d["test"]["n_samples"] == 25
    assert d["rank"] == res.rank and isinstance(d["base_parameters"], list)
    assert set(d["timings"]) == {"kinematics", "normal_equations", "step", "bookkeeping", "total"}


def test_predict_evaluate_and_residuals_agree():
    res, data = _result()
    pts = res.predict(data)
    assert pts.shape == (100, 2, 3)
    np.testing.assert_allclose(res.predict(data.q), pts)
    r = res.residuals(data)
    np.testing.assert_allclose(r.reshape(100, 2, 3), data.points - pts, atol=1e-15)
    err = res.evaluate(data)
    expected = np.sqrt(np.mean(np.sum((data.points - pts) ** 2, axis=2)))
    np.testing.assert_allclose(err.position_rms, expected, rtol=1e-12)
    assert err.position_rms < 3e-4
    assert err.r2["x"] > 0.999999
    assert res.train_errors.mse["x"] < 2e-8
    assert res.success and res.cost_history[0] > res.cost_history[-1]
    assert np.all(np.isfinite(res.std[[p.estimated for p in res.parameters]]))


def test_summary_names_the_status_and_parameters():
    res, _ = _result()
    text = res.summary()
    assert "success" in text and res.message in text
    assert "theta2" in text and "position RMS" in text
    assert repr(res).startswith("CalibrationResult(solver='pinv'")
    assert res.parameter("a2").joint == "q2"


def test_a_qp_stopped_by_a_default_bound_says_so():
    from kalibrot_pin.data import MeasurementSet
    from kalibrot_pin.model import forward_kinematics

    true = DHModel([[0, 0.01, 1.15, 0], [0, -0.02, 0.5, 0]], "rr")  # a1 = nominal + 0.15 m
    nominal = DHModel([[0, 0, 1.0, 0], [0, 0, 0.5, 0]], "rr")
    q = np.random.default_rng(0).uniform(-2, 2, (40, 2))
    data = MeasurementSet(q, true.joint_names, forward_kinematics(true, q).positions)
    base = ProblemOptions(
        estimate=["theta1", "a1", "theta2", "a2"], measurement_frame="identity", markers=None,
        weights=[1, 1, 0],
    )  # fmt: skip
    opts = dict(solver="qp", checks=CheckOptions(check_data=False))
    partial = calibrate(nominal, data, problem=base.replace(bounds={"theta1": (-1.0, 1.0)}), **opts)
    assert partial.at_default_bounds == ("a1",)
    assert partial.model.params[0, 2] == 1.1  # stopped at nominal + 0.1 m
    assert "a1 ended on a default bound (nominal +- 0.1 m" in partial.message
    # the data want a1 0.15 m off its nominal: not a calibration of that nominal (issue 12)
    assert partial.status == -6 and not partial.success and "a1 moved by 0.1 m" in partial.message
    assert json.loads(json.dumps(partial.to_dict()))["at_default_bounds"] == ["a1"]
    explicit = calibrate(nominal, data, problem=base.replace(bounds={"a1": (0.9, 1.1)}), **opts)
    assert explicit.at_default_bounds == () and "default bound" not in explicit.message
    assert explicit.active_mask[explicit.parameter_names.index("a1")] == 1  # on its own bound
    free = calibrate(nominal, data, problem=base.replace(bounds={"a1": (0.5, 1.5)}), **opts)
    assert free.at_default_bounds == () and abs(free.model.params[0, 2] - 1.15) < 1e-9
    pinv = calibrate(nominal, data, problem=base, **{**opts, "solver": "pinv"})
    assert pinv.at_default_bounds == ()  # bounds are not enforced


def test_the_covariance_is_written_and_read_back_checked(tmp_path):
    """RESULT.json ``covariance`` (names, matrix) round-trips through read_result, and a
    malformed one is refused naming the key."""
    import pytest

    from kalibrot_pin.exceptions import ProblemError
    from kalibrot_pin.results import read_result, result_record, write_result

    res, _ = _result()
    record = result_record(res)
    assert record["covariance"]["names"] == list(res.covariance_names)
    path = tmp_path / "r.json"
    write_result(path, record)
    saved = read_result(path)
    assert saved.covariance_names == res.covariance_names
    np.testing.assert_array_equal(saved.covariance, res.covariance)
    std = {p["name"]: p["std"] for p in record["parameters"]}
    np.testing.assert_allclose(
        np.sqrt(np.diag(saved.covariance)), [std[n] for n in saved.covariance_names], rtol=1e-12
    )
    for change, match in (
        (lambda c: c["matrix"][0].__setitem__(1, c["matrix"][0][1] * 2 + 1), "not symmetric"),
        (lambda c: c["names"].__setitem__(0, "nope"), "'nope' is not one of the parameters"),
        (lambda c: c["matrix"].pop(), "expected .* rows"),
        (lambda c: c["names"].__setitem__(1, c["names"][0]), "a name is given twice"),
    ):
        bad = json.loads(json.dumps(record))
        change(bad["covariance"])
        path.write_text(json.dumps(bad))
        with pytest.raises(ProblemError, match=f"r.json: covariance.*{match}"):
            read_result(path)

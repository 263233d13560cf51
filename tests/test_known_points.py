"""Points of known position: a robot seated in the reference pins of its cell (issue 21).

The pins were measured once by a CMM in the robot's root frame. Unlike free sockets, they
fix the robot's base pose and its scale: the set-up holds nothing, and the held-out error
of new seatings reaches the seating noise (the true robot's own error).
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from kalibrot_pin.cli import main
from kalibrot_pin.data import perturb_model, simulate_fixed_points
from kalibrot_pin.data.csv import write_measurements
from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.problem import (
    MEASUREMENT_TYPES,
    CalibrationProblem,
    ProblemOptions,
    rigid_parameters,
)
from kalibrot_pin.problem.measurements import KnownPointMeasurement
from kalibrot_pin.solvers import calibrate
from kalibrot_pin.urdf import load_robot_chain

NOISE = 5e-5  # seating noise per coordinate [m]
BALL = np.array([0.05, 0.0, 0.1])  # the ball (a probe) on the tool, in its frame [m]
PINS = {  # the cell's reference pins in the robot's root frame [m]
    "A": np.array([0.45, -0.25, 0.10]),
    "B": np.array([0.50, 0.25, 0.05]),
    "C": np.array([0.30, 0.05, 0.45]),
}


@pytest.fixture(scope="module")
def cell():
    """(nominal UR5, true UR5, training seatings, held-out seatings): 3 pins x 20 each."""
    nominal = load_robot_chain("ur5").model
    true = perturb_model(nominal, rng=5)
    pins = np.array(list(PINS.values()))

    def seatings(seed):
        return simulate_fixed_points(
            true, 3, 20, marker=BALL, labels=list(PINS), points=pins, seating_noise=NOISE,
            spread=1.2, rng=seed,
        )  # fmt: skip

    return nominal, true, seatings(1), seatings(2)


def _pin_error(model, data):
    """RMS distance [m] of ``model``'s ball from the known pins over ``data``'s seatings."""
    p = forward_kinematics(model, data.q).positions
    p = p + np.einsum("mij,j->mi", forward_kinematics(model, data.q).rotations, BALL)
    target = np.array([PINS[x] for x in data.label("point")])
    return float(np.sqrt(np.mean(np.sum((p - target) ** 2, axis=1))))


def _known(nominal, data, **options):
    opts = ProblemOptions(measurements={"point_at": PINS}, **options)
    return CalibrationProblem.for_data(nominal, data, opts)


def test_the_type_is_registered_and_claims_its_labels(cell):
    nominal, _, train, _ = cell
    assert MEASUREMENT_TYPES["known_point"] is KnownPointMeasurement
    problem = _known(nominal, train)
    kinds = sorted(m.kind for m in problem.measurements)
    # the pins' labels are known points, not also free sockets; the distances between them
    # (simulate_fixed_points records them) are known distances
    assert kinds.count("known_point") == 3 and "fixed_point" not in kinds
    assert set(problem.given) == {"point:A", "point:B", "point:C"}
    names = problem.parameter_names
    assert not any(problem.estimate[names.index(f"point_{p}_x")] for p in PINS)


def test_known_pins_fix_the_base_pose_and_reach_the_noise_floor(cell):
    nominal, true, train, test = cell
    problem = _known(nominal, train)
    assert problem.gauge == {}  # the pins fix the base pose and the scale
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(nominal, train, problem=problem.options, test=test)
    assert res.success, res.message
    rigid = set(rigid_parameters(nominal))
    assert rigid <= set(res.estimated_names)  # d1, theta1 estimated: the pins tie the base
    floor = _pin_error(true, test)  # the true robot's own held-out error: the seating noise
    assert floor == pytest.approx(np.sqrt(3) * NOISE, rel=0.25)
    held_out = res.test_errors.metrics["point_error"]
    # the noise floor plus what the estimate's own uncertainty predicts at the held-out
    # seatings (trace(C J^T J) per seating, C the result's covariance): 60 seatings for 23
    # parameters leave the noise of the fit in the model
    obs = res.problem.observations(test)
    cols = [res.parameter_names.index(n) for n in res.covariance_names]
    e2 = (
        sum(
            np.trace(res.covariance @ (J.T @ J))
            for m in res.problem.measurements
            if m.kind == "known_point"
            for J in [
                res.problem.jacobian(res.state, obs, cols, model=m.name).reshape(-1, len(cols))
            ]
        )
        / test.n_samples
    )
    expected = np.sqrt(floor**2 + e2)
    assert held_out == pytest.approx(expected, rel=0.15), (held_out, expected, floor)
    assert held_out <= 1.25 * floor, (held_out, floor)
    assert _pin_error(nominal, test) > 20 * floor  # the nominal robot misses the pins
    # the library's figure is the calibrated model's own: forward kinematics and the ball
    ball = res.markers[0][:3, 3]
    fk = forward_kinematics(res.model, test.q)
    p = fk.positions + np.einsum("mij,j->mi", fk.rotations, ball)
    target = np.array([PINS[x] for x in test.label("point")])
    assert held_out == pytest.approx(np.sqrt(np.mean(np.sum((p - target) ** 2, axis=1))))


def test_free_sockets_leave_the_base_pose_undetermined(cell):
    nominal, _, train, _ = cell
    problem = CalibrationProblem.for_data(nominal, train)  # the same seatings, pins unknown
    assert {m.kind for m in problem.measurements} == {"fixed_point", "distance"}
    assert set(problem.gauge) == set(rigid_parameters(nominal)) == {"d1", "theta1"}
    assert all("do not fix the robot's base pose" in r for r in problem.gauge.values())


def test_a_pin_no_row_touches_or_given_twice_is_refused(cell):
    nominal, _, train, _ = cell
    with pytest.raises(ProblemError, match=r"no row has the point label 'D'"):
        CalibrationProblem.for_data(
            nominal, train, ProblemOptions(measurements={"point_at": {**PINS, "D": (0, 0, 0)}})
        )
    twice = (("A", (0.45, -0.25, 0.1)), ("A", (0.45, -0.25, 0.1)))
    with pytest.raises(ProblemError, match=r"the point 'A' is given twice"):
        CalibrationProblem.for_data(
            nominal, train, ProblemOptions(measurements={"point_at": twice})
        )


def test_the_command_line_reads_pins_in_the_length_unit(cell, tmp_path):
    nominal, _, train, test = cell
    write_measurements(tmp_path / "train.csv", train)
    write_measurements(tmp_path / "test.csv", test)
    pins_mm = [f"--point-at={k}={','.join(f'{v * 1e3:.6f}' for v in p)}" for k, p in PINS.items()]
    out = tmp_path / "r.json"
    argv = [
        "calibrate", "--robot", "ur5", "--data", tmp_path / "train.csv",
        "--test", tmp_path / "test.csv", "--result", out, "--length-unit", "mm",
    ]  # fmt: skip
    assert main([str(a) for a in argv[:-2]] + pins_mm) == 2  # mm read as metres: refused
    assert not out.exists()
    assert main([str(a) for a in argv] + pins_mm) == 0
    payload = json.loads(out.read_text(encoding="utf-8"))
    assert payload["gauge"] == {}
    assert payload["test"]["metrics"]["point_error"] < 1.25 * _pin_error(cell[1], test)
    assert payload["points"]["A"]["xyz"] == pytest.approx(list(PINS["A"]), abs=1e-9)
    assert main([str(a) for a in argv] + ["--point-at", "A=1,2"]) == 2  # malformed: exit 2

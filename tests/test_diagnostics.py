"""Data checks: unit and convention slips are detected, named and not silently fitted."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import configurations, dh_models, sensor_problem, ur5_like

from kalibrot_pin.analysis import (
    IMPROVEMENT_RATIO,
    check_data,
    diagnose,
    orientation_residual,
    position_residual,
    position_scale,
)
from kalibrot_pin.data import MeasurementSet, perturb_model, simulate_measurements
from kalibrot_pin.data.csv import read_measurements, write_measurements
from kalibrot_pin.exceptions import DatasetError, DataWarning
from kalibrot_pin.geometry import se3
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import CheckOptions, SolverOptions, calibrate

P2 = np.pi / 2
UR5 = ur5_like(("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"))
FRAME = se3.transform(se3.rot_z(0.3) @ se3.rot_x(0.2), [1.0, 2.0, 0.5])
MARKER = [0.05, 0.0, 0.02]


def _data(m=150, seed=0, orientation=True, noise=1e-4):
    true = perturb_model(UR5, length_std=2e-3, angle_std=2e-3, rng=seed)
    q = np.random.default_rng(seed + 1).uniform(-2, 2, (m, 6))
    return simulate_measurements(
        true,
        q,
        measurement_frame=FRAME,
        markers=[MARKER],
        orientation=orientation,
        noise_position=noise,
        rng=seed + 2,
    )


def _problem(data):
    return sensor_problem(UR5, data.n_markers, "log" if data.has_orientation else "none")


def _replace(data, **changes):
    kw = dict(q=data.q, joint_names=data.joint_names, points=data.points, rotations=data.rotations)
    kw.update(changes)
    return MeasurementSet(**kw)


def test_clean_data_has_no_finding_and_small_residuals():
    data = _data()
    diag = diagnose(_problem(data), data)
    assert diag.findings == ()
    assert diag.position_residual < 0.01  # nominal errors of a few mm
    assert diag.orientation_residual < 0.01
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_data(_problem(data), data)


SLIPS = [  # positions x scale: (what happened, the unit to pass)
    (1e3, "millimetres read as metres", "mm"),
    (1e2, "centimetres read as metres", "cm"),
    (1e1, "millimetres read as centimetres", "mm"),
    (1e-1, "centimetres read as millimetres", "cm"),
    (1e-2, "metres read as centimetres", "m"),
    (1e-3, "metres read as millimetres", "m"),
]


@pytest.mark.parametrize(("scale", "what", "unit"), SLIPS)
def test_length_unit_slips_are_errors_naming_the_option(scale, what, unit):
    # every slip between m, cm and mm (x10 and x100 slipped through before: issue 12, item 3)
    data = _data()
    bad = _replace(data, points=data.points * scale)
    diag = diagnose(_problem(bad), bad)
    (err,) = diag.errors
    assert err.check == "length_unit" and err.value >= IMPROVEMENT_RATIO
    assert f"positions look like {what}" in err.message
    assert f"length_unit='{unit}' / --length-unit {unit}" in err.message
    span = re.search(r"the points span ([0-9.e+-]+) times what the nominal model", err.message)
    assert span is not None and float(span.group(1)) == pytest.approx(scale, rel=0.05)
    assert "after scaling" in err.message
    with pytest.raises(DatasetError, match="positions look like"):
        calibrate(UR5, bad)


@pytest.mark.parametrize(("scale", "what", "unit"), SLIPS)
def test_unit_slips_are_found_with_the_frame_and_markers_of_a_result(scale, what, unit):
    # `evaluate` checks new data against a calibration's fixed frame and markers
    data = _data(60, orientation=False)
    bad = _replace(data, points=data.points * scale, rotations=None)
    prob = sensor_problem(UR5, 1, "none", ProblemOptions(measurement_frame=FRAME, markers=[MARKER], identifiable_only=False))  # fmt: skip
    with pytest.raises(DatasetError, match=f"{what}.*--length-unit {unit}"):
        check_data(prob, bad)
    check_data(prob, data)  # the right unit passes


def test_a_slip_with_a_prismatic_joint_scales_its_values_too():
    # the CSV reader scales prismatic joint columns by --length-unit as well
    from kalibrot_pin.data.paper import paper_stanford

    pc = paper_stanford()
    q = pc.configurations()[::20]
    data = simulate_measurements(pc.true, q, noise_position=1e-4, rng=0)
    prismatic = np.array(pc.true.is_prismatic)
    q_cm = data.q.copy()
    q_cm[:, prismatic] *= 0.1  # centimetres read as millimetres
    bad = MeasurementSet(q_cm, data.joint_names, data.points * 0.1)
    prob = sensor_problem(pc.true, 1, "none")
    with pytest.raises(DatasetError, match="centimetres read as millimetres.*--length-unit cm"):
        check_data(prob, bad)


def test_a_span_off_by_a_factor_that_is_no_unit_warns():
    data = _data(100, orientation=False)
    odd = _replace(data, points=data.points * 3.0, rotations=None)
    diag = diagnose(_problem(odd), odd)
    assert not diag.errors
    (span,) = [f for f in diag.warnings if f.check == "span"]
    assert "the points span 2.99" in span.message and "wrong robot" in span.message
    assert span.value == pytest.approx(3.0, rel=0.01)


@settings(max_examples=30, deadline=None)
@given(
    model=dh_models(2, 7),
    seed=st.integers(0, 10_000),
    log_scale=st.floats(-3.5, 3.5),
    fixed=st.booleans(),
)
def test_property_position_scale_is_the_similarity_scale(model, seed, log_scale, fixed):
    # oracle: points made by a known similarity (scale s, any rigid frame) of the model's
    # marker points; the estimate is s, invariant to the frame, with fitted or fixed markers.
    # Fitted markers need 3 joints or more: a 2-joint chain with intersecting axes moves its
    # points on a sphere, whose scale a marker farther out reproduces exactly
    from kalibrot_pin.model import forward_kinematics

    fixed = fixed or model.n_joints < 3
    q = configurations(model, 40, seed)
    fk = forward_kinematics(model, q)
    if np.ptp(fk.positions, axis=0).max() < 1e-3:
        return  # a robot whose tool does not move: no span to compare
    rng = np.random.default_rng(seed)
    marker = rng.uniform(-0.1, 0.1, 3)
    pts = fk.positions + np.einsum("mij,j->mi", fk.rotations, marker)
    s = 10.0**log_scale
    T = se3.exp6(rng.normal(size=6))
    y = s * pts @ T[:3, :3].T + T[:3, 3]
    est = position_scale(fk.positions, fk.rotations, y[:, None, :], marker[None] if fixed else None)
    if est == pytest.approx(s, rel=1e-6):
        return
    # a degenerate chain (e.g. intersecting axes moving the points on a sphere) whose points a
    # marker elsewhere reproduces at another scale: the estimate must then fit as well as s
    from kalibrot_pin.analysis import position_residual

    span = float(np.ptp(pts, axis=0).max())
    mk = marker[None] if fixed else None
    assert position_residual(fk.positions, fk.rotations, y[:, None, :] / est, mk) < 1e-6 * span


def test_position_scale_of_a_revolute_prismatic_prismatic_chain_is_exact():
    """The case hypothesis found: an R-P-P chain, markers fitted; the Gauss-Newton step
    raised the cost and the fit stopped at 1.000288 (the step is now halved)."""
    from kalibrot_pin.analysis import position_residual
    from kalibrot_pin.model import DHModel, forward_kinematics

    params = [[0.25188331141501885, 0.7557417199937491, -0.37324303402738557, -3.1262805483011644],
              [0.47110022661891815, 1.9162608201723517, 0.22524285282165313, 2.926567700908384],
              [-0.22739504331209115, -1.2883509534850959, 0.34865486367539666, 0.13875899237955425]]  # fmt: skip
    model = DHModel(np.array(params), joint_types=("revolute", "prismatic", "prismatic"))
    q = configurations(model, 40, 1)
    fk = forward_kinematics(model, q)
    rng = np.random.default_rng(1)
    marker = rng.uniform(-0.1, 0.1, 3)
    pts = fk.positions + np.einsum("mij,j->mi", fk.rotations, marker)
    T = se3.exp6(rng.normal(size=6))
    for s in (1.0, 10.0, 1e-3):
        y = s * pts @ T[:3, :3].T + T[:3, 3]
        est = position_scale(fk.positions, fk.rotations, y[:, None, :], None)
        assert est == pytest.approx(s, rel=1e-9)
    # and the rigid registration at the true scale fits exactly (the alternation alone
    # stayed at 2.9 mm on this chain)
    y = pts @ T[:3, :3].T + T[:3, 3]
    span = float(np.ptp(pts, axis=0).max())
    assert position_residual(fk.positions, fk.rotations, y[:, None, :], None) < 1e-9 * span


def test_millimetre_csv_end_to_end_and_the_fix(tmp_path):
    data = _data(80)
    path = tmp_path / "in mm.csv"
    write_measurements(path, data, length_unit="mm")
    as_metres = read_measurements(path, joint_names=UR5.joint_names)
    with pytest.raises(DatasetError, match=r"in mm\.csv: positions look like millimetres.*mm"):
        calibrate(UR5, as_metres)
    fixed = read_measurements(path, joint_names=UR5.joint_names, length_unit="mm")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(UR5, fixed)
    assert res.success and res.train_errors.position_rms < 1e-3


def test_degrees_read_as_radians_is_an_error():
    data = _data()
    bad = _replace(data, q=np.degrees(data.q))
    with pytest.raises(DatasetError, match=r"look like degrees .* angle_unit='deg'"):
        calibrate(UR5, bad)
    diag = diagnose(_problem(bad), bad)
    assert diag.errors[0].check == "angle_unit"


def test_radians_read_as_degrees_is_an_error():
    data = _data()
    bad = _replace(data, q=np.radians(data.q))
    (err,) = diagnose(_problem(bad), bad).errors
    assert err.check == "angle_unit" and "radians read as degrees" in err.message


def test_values_beyond_two_pi_that_are_not_degrees_only_warn():
    data = _data()
    q = data.q.copy()
    q[0, 5] += 4 * np.pi  # a continuous wrist joint wound up: same pose
    odd = _replace(data, q=q)
    diag = diagnose(_problem(odd), odd)
    assert not diag.errors
    assert [f.check for f in diag.warnings] == ["angle_unit"]
    assert "2 pi" in diag.warnings[0].message


def test_joint_limits_are_checked():
    data = _data()
    limits = np.tile([[-1.0, 1.0]], (6, 1))
    model = UR5.replace(joint_limits=limits)
    prob = sensor_problem(model, 1, "log")
    diag = diagnose(prob, data)
    lim = [f for f in diag.warnings if f.check == "joint_limits"]
    assert len(lim) == 6 and "outside its limits [-1, 1]" in lim[0].message
    ok = sensor_problem(UR5.replace(joint_limits=np.tile([[-2.1, 2.1]], (6, 1))), 1, "log")
    assert not [f for f in diagnose(ok, data).findings if f.check == "joint_limits"]


@pytest.mark.parametrize("order", [(3, 0, 1, 2), (1, 2, 3, 0)])
def test_quaternion_component_order_is_detected(order):
    data = _data()
    q = se3.quat_from_matrix(data.rotations)[:, list(order)]
    bad = _replace(data, rotations=se3.matrix_from_quat(q))
    diag = diagnose(_problem(bad), bad)
    (err,) = diag.errors
    assert err.check == "quaternion_order" and "reordering" in err.message
    assert diag.position_residual < 0.01  # points are fine: only the quaternions are off
    with pytest.raises(DatasetError, match="quaternions look like"):
        calibrate(UR5, bad)


def test_swapped_joint_columns_are_detected_from_the_csv_header(tmp_path):
    data = _data(100, orientation=False)
    names = list(UR5.joint_names)
    names[0], names[3] = names[3], names[0]  # the file labels the columns in the wrong order
    path = tmp_path / "swapped.csv"
    write_measurements(path, _replace(data, joint_names=tuple(names)))
    read = read_measurements(path, joint_names=UR5.joint_names)
    with pytest.raises(DatasetError, match="'shoulder_pan' and 'wrist_1' look swapped"):
        calibrate(UR5, read)
    res = calibrate(
        UR5, read, options=SolverOptions(max_iter=3), checks=CheckOptions(check_data=False)
    )  # the option turns checks off
    assert res.train_errors.position_rms > 0.01


def test_poor_fit_without_a_known_cause_only_warns():
    data = _data(100, orientation=False)
    far = UR5.with_vector(UR5.vector + np.random.default_rng(3).normal(scale=0.1, size=24))
    with pytest.warns(DataWarning, match="fits the data poorly"):
        check_data(sensor_problem(far, 1, "none"), data)


def test_registration_residuals_are_rigid_invariant_and_scale_sensitive():
    data = _data(60, noise=0.0)
    true = perturb_model(UR5, length_std=2e-3, angle_std=2e-3, rng=0)
    from kalibrot_pin.model import forward_kinematics

    fk = forward_kinematics(true, data.q)
    r = position_residual(fk.positions, fk.rotations, data.points)
    assert r < 1e-9  # the true model, any frame, the marker found in closed form
    assert position_residual(fk.positions, fk.rotations, data.points * 2) > 0.1
    R = orientation_residual(fk.rotations, data.rotations)
    assert R < 1e-7


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), axis=st.sampled_from(["mm", "deg", "swap", "quat"]))
def test_property_every_slip_is_named_and_the_clean_data_pass(seed, axis):
    data = _data(60, seed=seed)
    prob = _problem(data)
    assert not diagnose(prob, data).errors
    if axis == "mm":
        bad = _replace(data, points=data.points * 1e3)
    elif axis == "deg":
        bad = _replace(data, q=np.degrees(data.q))
    elif axis == "swap":
        bad = _replace(data, q=data.q[:, [0, 4, 2, 3, 1, 5]], rotations=None)
    else:
        bad = _replace(
            data,
            rotations=se3.matrix_from_quat(se3.quat_from_matrix(data.rotations)[:, [3, 0, 1, 2]]),
        )
    expected = {
        "mm": "length_unit",
        "deg": "angle_unit",
        "swap": "joint_order",
        "quat": "quaternion_order",
    }
    errs = diagnose(_problem(bad), bad).errors
    assert errs and errs[0].check == expected[axis]

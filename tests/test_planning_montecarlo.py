"""Campaign planning against Monte Carlo: what ``plan_campaign`` predicts is what calibrating
the planned design achieves, for every measurement type.

Each test plans a design for the UR5's DH model (no collision check: the held-out pool is then
uniform within the planning limits, as below), simulates the planned campaign many times with
the noise the plan assumes (a new "true" robot off the nominal by about 1 mm / 0.15 deg, new
noise, every run), calibrates each run with :func:`kalibrot_pin.solvers.calibrate` from the
nominal model, and measures the quantity the plan's docstring says it predicts:

* ``predicted_model_rms``: the RMS over configurations of the working volume of the calibrated
  model's position error against the true robot, noise-free (in the sensor's frame for points
  and poses; for fixed points and planes in the world frame, after the best rigid motion, and
  scale without a known distance, of the predicted marker positions);
* ``predicted_rms``: the held-out position RMS against noisy measurements (what ``calibrate``
  reports as ``test_errors.position_rms``);
* ``predicted_orientation_rms``: the held-out orientation RMS against noisy orientations.

**Tolerance.** A prediction ``e`` is of the mean squared error ``E[m]``; the Monte Carlo
estimates it by the mean of the R runs' squared errors ``m_r``, whose standard error is
``SE = std(m_r) / sqrt(R)``. The test asserts ``|mean(m_r) - e^2| <= 4 SE`` (an exact
prediction fails it with a probability of about 6e-5 for a normal mean) and that the
Monte Carlo is sharp enough to mean something (``SE`` at most :data:`MAX_RELATIVE_SE` of the
mean). The seeds are fixed: the runs are reproducible.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from kalibrot_pin.analysis import DEFAULT_MARKER, plan_campaign, planning_limits
from kalibrot_pin.data import (
    MeasurementSet,
    perturb_model,
    random_configurations,
    reach_points,
    simulate_measurements,
)
from kalibrot_pin.geometry import matrix_from_rpy, transform
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.problem.measurements import DISTANCE_STD
from kalibrot_pin.solvers import calibrate
from kalibrot_pin.urdf import load_robot_chain

MARKER = np.array(DEFAULT_MARKER)
NOISE = 5e-5  # position noise per coordinate [m] (seating, contact noise)
ORIENTATION_NOISE = 1e-3  # per rotation-vector component [rad]
Z = 4.0  # standard errors allowed between the Monte Carlo mean and the prediction
MAX_RELATIVE_SE = 0.12
HELD_OUT = 1000  # configurations of the working volume per run
FRAME = transform(matrix_from_rpy(np.array([0.1, -0.2, 2.5])), np.array([1.8, -0.4, 0.3]))


@pytest.fixture(scope="module")
def nominal():
    return load_robot_chain("ur5").model


def _held_out(model, seed: int) -> np.ndarray:
    """Configurations of the working volume: uniform within the plan's limits (2 % margin)."""
    return random_configurations(planning_limits(model, 0.02), HELD_OUT, seed)


def _assert_agrees(samples, predicted: float, what: str) -> None:
    """The Monte Carlo mean of squared errors ``samples`` [m^2 or rad^2] against
    ``predicted ** 2``, within :data:`Z` of its standard errors."""
    m = np.asarray(samples, dtype=float)
    mean = float(m.mean())
    se = float(m.std(ddof=1)) / math.sqrt(m.size)
    assert se <= MAX_RELATIVE_SE * mean, f"{what}: the Monte Carlo is too loose ({se / mean:.1%})"
    z = (mean - predicted**2) / se
    assert abs(z) <= Z, (
        f"{what}: achieved RMS {math.sqrt(mean):.4g} over {m.size} runs, predicted "
        f"{predicted:.4g} (z = {z:.1f} standard errors of the mean square)"
    )


def _world(model, q: np.ndarray, marker: np.ndarray) -> np.ndarray:
    """The marker's world positions (M, 3) [m]."""
    T = forward_kinematics(model, q).transforms()
    return T[:, :3, :3] @ marker + T[:, :3, 3]


def _aligned_mse(P: np.ndarray, Q: np.ndarray, scale: bool) -> float:
    """``min mean ||s R P_i + t - Q_i||^2`` over rotations R, translations t (and a scale s):
    Umeyama's closed form (an SVD), independent of the package's registration."""
    p, q = P - P.mean(axis=0), Q - Q.mean(axis=0)
    U, S, Vt = np.linalg.svd(q.T @ p)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / (p**2).sum()) if scale else 1.0
    return float(((s * p @ R.T - q) ** 2).sum(axis=1).mean())


def _sensor_runs(nominal, plan, runs: int, pose: bool, seed: int) -> dict[str, list[float]]:
    """Calibrate ``runs`` simulated campaigns at the plan's configurations (a tracker of
    unknown pose 2 m away); the squared held-out errors of each run."""
    rng = np.random.default_rng(seed)
    qt = _held_out(nominal, seed)
    so = ORIENTATION_NOISE if pose else 0.0
    out: dict[str, list[float]] = {"model": [], "total": [], "model_rot": [], "total_rot": []}
    sim = {"measurement_frame": FRAME, "markers": [MARKER], "orientation": pose}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the rank-deficiency warnings of every run
        for _ in range(runs):
            true = perturb_model(nominal, rng=rng)
            clean = simulate_measurements(true, qt, **sim)
            noisy = simulate_measurements(
                true, qt, **sim, noise_position=NOISE, noise_orientation=so, rng=rng
            )
            data = simulate_measurements(
                true, plan.q, **sim, noise_position=NOISE, noise_orientation=so, rng=rng
            )
            res = calibrate(nominal, data, test=clean)
            assert res.success, res.message
            measured = res.evaluate(noisy)
            out["model"].append(res.test_errors.position_rms**2)
            out["total"].append(measured.position_rms**2)
            if pose:
                out["model_rot"].append(res.test_errors.orientation_rms**2)
                out["total_rot"].append(measured.orientation_rms**2)
    return out


def test_positions_only_the_predictions_are_what_calibration_achieves(nominal) -> None:
    plan = plan_campaign(nominal, 20, noise=NOISE, pool_size=HELD_OUT, rng=0)
    runs = _sensor_runs(nominal, plan, 120, pose=False, seed=1)
    _assert_agrees(runs["model"], plan.predicted_model_rms, "model error (positions)")
    _assert_agrees(runs["total"], plan.predicted_rms, "held-out RMS (positions)")


def test_positions_and_orientations_the_predictions_are_what_calibration_achieves(
    nominal,
) -> None:
    """The orientation rows weigh by the orientation noise: the model's position and
    orientation errors, and the held-out orientation RMS against noisy orientations."""
    plan = plan_campaign(
        nominal, 15, measure="pose", noise=NOISE, orientation_noise=ORIENTATION_NOISE,
        pool_size=HELD_OUT, rng=0,
    )  # fmt: skip
    assert plan.predicted_orientation_rms is not None and plan.predicted_rms is not None
    runs = _sensor_runs(nominal, plan, 60, pose=True, seed=2)
    _assert_agrees(runs["model"], plan.predicted_model_rms, "model error (pose: positions)")
    _assert_agrees(runs["total"], plan.predicted_rms, "held-out RMS (pose: positions)")
    # the model's own orientation error: the prediction less the held-out noise 3 sigma^2
    model_rot = math.sqrt(plan.predicted_orientation_rms**2 - 3 * ORIENTATION_NOISE**2)
    _assert_agrees(runs["model_rot"], model_rot, "model orientation error (pose)")
    _assert_agrees(runs["total_rot"], plan.predicted_orientation_rms, "held-out orientation RMS")


def _contacts(true, plan, target: np.ndarray) -> np.ndarray:
    """The joint values the true robot records at the planned configurations when its marker
    is moved onto ``target`` (M, 3): inverse kinematics from each planned configuration."""
    q, ok = reach_points(true, plan.q, target, marker=MARKER)
    assert ok.all()
    assert np.abs(q - plan.q).max() < 0.1  # the planned configurations, moved a little
    return q


def test_fixed_points_with_a_known_distance_predict_the_model_error(nominal) -> None:
    """Two sockets given (``--socket-positions``), their distance known to the plan's
    accuracy (the fixture's error, one draw per run). Each seating: inverse kinematics of the
    true robot from the planned configuration to the socket plus the seating noise; the
    model error after the best rigid motion (the data cannot place the robot in the world)."""
    sockets = np.array([[0.45, -0.1, 0.2], [0.45, 0.15, 0.2]])
    plan = plan_campaign(
        nominal, 20, measure="fixed-points", sockets=sockets, noise=NOISE,
        holdout_size=HELD_OUT, rng=0,
    )  # fmt: skip
    assert plan.alignment == "rigid"
    rng = np.random.default_rng(3)
    qh = _held_out(nominal, 3)
    at = np.array([plan.targets[label] for label in plan.labels])
    distance = float(np.linalg.norm(sockets[0] - sockets[1]))
    labels = {"point": plan.labels}
    errors = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for run in range(151):
            noisy = run > 0  # run 0: noise-free, the simulation and the alignment are exact
            true = perturb_model(nominal, rng=rng)
            seated = at + rng.normal(0.0, NOISE * noisy, at.shape)
            q = _contacts(true, plan, seated)
            data = MeasurementSet(q, nominal.joint_names, np.zeros((q.shape[0], 0, 3)),
                                  labels=labels)  # fmt: skip
            known = distance + float(rng.normal(0.0, DISTANCE_STD)) * noisy
            res = calibrate(
                nominal,
                data,
                problem=ProblemOptions(measurements={"distance": [("P1", "P2", known)]}),
            )
            assert res.success, res.message
            mse = _aligned_mse(
                _world(res.model, qh, res.markers[0][:3, 3]), _world(true, qh, MARKER), False
            )
            if not noisy:
                assert math.sqrt(mse) < 1e-9
                continue
            errors.append(mse)
    _assert_agrees(errors, plan.predicted_model_rms, "model error (fixed points)")


def test_plane_contacts_predict_the_model_error(nominal) -> None:
    """Contacts with the plan's plane (contact noise along the normal), the plane unknown:
    the model error after the best similarity (no distance fixes the scale).

    The prediction leaves out the parameters the design cannot identify (held at nominal:
    here a1 and d4 move the marker within the horizontal plane, which no contact sees, and
    the scale ``a2``): the simulated robots have them at nominal, and the calibration
    estimates the plan's identifiable parameters (left to itself it lets ``a1`` and ``d4``
    join once the first steps tilt the geometry, and drifts along what the plane cannot see).
    """
    plan = plan_campaign(nominal, 30, measure="plane", noise=NOISE, holdout_size=HELD_OUT, rng=0)
    assert plan.alignment == "similarity"
    held = (set(plan.unidentifiable) | set(plan.gauge)) & set(nominal.parameter_names)
    assert {"a1", "d4", "a2"} <= held
    keep = np.array([name in held for name in nominal.parameter_names])
    plane = plan.targets["plane"]
    n, d = plane[:3], float(plane[3])
    rng = np.random.default_rng(4)
    qh = _held_out(nominal, 4)
    errors = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for run in range(201):
            noisy = run > 0
            true = perturb_model(nominal, rng=rng)
            true = true.with_vector(np.where(keep, nominal.vector, true.vector))
            p = _world(true, plan.q, MARKER)
            target = p - np.outer(p @ n - d, n)
            target += np.outer(rng.normal(0.0, NOISE * noisy, len(p)), n)
            q = _contacts(true, plan, target)
            data = MeasurementSet(q, nominal.joint_names, np.zeros((q.shape[0], 0, 3)),
                                  labels={"plane": plan.labels})  # fmt: skip
            res = calibrate(nominal, data, problem=ProblemOptions(estimate=list(plan.identifiable)))
            assert res.success, res.message
            mse = _aligned_mse(
                _world(res.model, qh, res.markers[0][:3, 3]), _world(true, qh, MARKER), True
            )
            if not noisy:
                assert math.sqrt(mse) < 1e-9
                continue
            errors.append(mse)
    _assert_agrees(errors, plan.predicted_model_rms, "model error (plane)")

"""A parameter the result reports as held is held: it ends at its initial value.

The solver estimates an identifiable subset and holds the rest "at their initial values" (the
:class:`RankDeficientWarning`, the result's parameter table). A member of the subset can stop
being identifiable during the iterations (an estimate reaches an exact geometry: a plane
estimate that becomes horizontal, a marker that reaches a joint axis); it then leaves the
subset and must go back to its initial value, not stay wherever the drift along the
near-dependence had taken it.

The plane case (after the Monte Carlo test of ``tests/test_planning_montecarlo.py``): contacts
of a UR5 with a horizontal plane, the truth off the nominal only in what the plane identifies.
The initial plane estimate, fitted to the nominal model's contacts, is tilted by about 1 deg;
through that tilt ``a1`` and ``d4`` (horizontal moves, which a horizontal plane never sees)
look weakly identifiable at the start, ``theta5`` and ``alpha5`` not (the marker estimate
starts on the flange). The solver used to estimate ``a1`` and ``d4``, let ``theta5`` and
``alpha5`` join at iteration 2 ("rank increased to 23"), drift along ``a1`` / ``d4`` while the
plane estimate levelled out, then drop them as unidentifiable where the drift had left them
(``a1`` 4.5 cm off) while reporting them held at their initial values: a perfect fit with a
model 5 cm off the truth.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from strategies import SENSOR_FRAME

from kalibrot_pin.analysis import DEFAULT_MARKER, plan_campaign
from kalibrot_pin.data import (
    MeasurementSet,
    perturb_model,
    random_configurations,
    reach_points,
    simulate_measurements,
    simulate_plane_contacts,
)
from kalibrot_pin.data.paper import paper_stanford
from kalibrot_pin.exceptions import RankDeficientWarning
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import CheckOptions, calibrate
from kalibrot_pin.urdf import load_robot_chain

MARKER = np.array(DEFAULT_MARKER)
PLANE_NOISE = 5e-5  # contact noise along the normal [m], as in the Monte Carlo test


@pytest.fixture(scope="module")
def ur5():
    return load_robot_chain("ur5").model


@pytest.fixture(scope="module")
def plane_plan(ur5):
    return plan_campaign(ur5, 30, measure="plane", noise=PLANE_NOISE, holdout_size=1000, rng=0)


def _world(model, q: np.ndarray, marker: np.ndarray) -> np.ndarray:
    """The marker's world positions (M, 3) [m]."""
    T = forward_kinematics(model, q).transforms()
    return T[:, :3, :3] @ marker + T[:, :3, 3]


def _similarity_rms(P: np.ndarray, Q: np.ndarray) -> float:
    """``sqrt(min mean ||s R P_i + t - Q_i||^2)`` over similarities (Umeyama, an SVD) [m]."""
    p, q = P - P.mean(axis=0), Q - Q.mean(axis=0)
    U, S, Vt = np.linalg.svd(q.T @ p)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / (p**2).sum())
    return float(np.sqrt(((s * p @ R.T - q) ** 2).sum(axis=1).mean()))


def _plane_run(nominal, plan, seed: int, noise: float, estimate=None):
    """Plane contacts of a true UR5 that differs from ``nominal`` only in the parameters
    the plan says the plane identifies; calibrated with the defaults (every parameter
    requested) or with ``estimate``. Returns (true model, result)."""
    held = (set(plan.unidentifiable) | set(plan.gauge)) & set(nominal.parameter_names)
    keep = np.array([name in held for name in nominal.parameter_names])
    n, d = plan.targets["plane"][:3], float(plan.targets["plane"][3])
    rng = np.random.default_rng(seed)
    true = perturb_model(nominal, rng=rng)
    true = true.with_vector(np.where(keep, nominal.vector, true.vector))
    p = _world(true, plan.q, MARKER)
    target = p - np.outer(p @ n - d, n) + np.outer(rng.normal(0.0, noise, len(p)), n)
    q, ok = reach_points(true, plan.q, target, marker=MARKER)
    assert ok.all()
    data = MeasurementSet(
        q, nominal.joint_names, np.zeros((len(q), 0, 3)), labels={"plane": plan.labels}
    )
    problem = None if estimate is None else ProblemOptions(estimate=list(estimate))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficientWarning)
        return true, calibrate(nominal, data, problem=problem)


def _assert_held_never_moved(res) -> None:
    """Every parameter the result reports as not estimated has its initial value."""
    moved = {
        row.name: (row.initial, row.final)
        for row in res.parameters
        if not row.estimated and row.final != row.initial
    }
    assert not moved, f"reported held, but moved (initial, final): {moved}"
    held = ~np.isin(res.parameter_names, res.estimated_names)
    np.testing.assert_array_equal(res.x[held], res.x0[held])


@pytest.mark.parametrize("seed", [4, 5, 6])
def test_noise_free_plane_contacts_recover_the_truth_and_hold_what_the_plane_cannot_see(
    ur5, plane_plan, seed
):
    plan = plane_plan
    assert {"a1", "d4"} <= set(plan.unidentifiable)
    true, res = _plane_run(ur5, plan, seed, noise=0.0)
    assert res.success, res.message
    _assert_held_never_moved(res)
    assert not {"a1", "d4"} & set(res.estimated_names)
    j = [res.parameter_names.index(name) for name in ("a1", "d4")]
    np.testing.assert_array_equal(res.x[j], res.x0[j])
    # the model is the truth, up to the similarity no plane fixes (the plan's gauge)
    qh = random_configurations(ur5, 500, 7)
    error = _similarity_rms(_world(res.model, qh, res.markers[0][:3, 3]), _world(true, qh, MARKER))
    assert error < 1e-8, f"model {error * 1e3:.3g} mm off the truth"


@pytest.mark.parametrize("seed", range(8, 20))
def test_noisy_plane_contacts_reach_the_model_of_the_plans_subset(ur5, plane_plan, seed):
    """With contact noise, left to itself (every parameter requested), the calibration ends
    where it ends when told the plan's identifiable parameters: the same model (the plan's
    predicted error, 0.2 mm, is the Monte Carlo's business), not millimetres to centimetres
    off with parameters held by a misled noise check, or diverged ("a1 moved by 291 m")."""
    true, res = _plane_run(ur5, plane_plan, seed, noise=PLANE_NOISE)
    _, told = _plane_run(ur5, plane_plan, seed, noise=PLANE_NOISE, estimate=plane_plan.identifiable)
    assert res.success and told.success, (res.message, told.message)
    _assert_held_never_moved(res)
    qh = random_configurations(ur5, 500, 7)
    ours = _world(res.model, qh, res.markers[0][:3, 3])
    gap = _similarity_rms(ours, _world(told.model, qh, told.markers[0][:3, 3]))
    assert gap < 1e-6, f"{gap * 1e3:.3g} mm from the model of the plan's subset"
    error = _similarity_rms(ours, _world(true, qh, MARKER))
    assert error < 5 * plane_plan.predicted_model_rms, f"model {error * 1e3:.3g} mm off"


def _ur5_plane_with_a_tip():
    """120 contacts of a UR5 with a tip 5 cm out (tests/test_measurement_models.py)."""
    nominal = load_robot_chain("ur5").model
    true = perturb_model(nominal, rng=21)
    c = forward_kinematics(true, np.zeros(6)).positions[0] * 0.8
    plane = np.r_[0.0, 0.0, 1.0, c[2]]
    tip = np.array([0.0, 0.0, 0.05])
    data = simulate_plane_contacts(true, plane, 120, marker=tip, radius=0.2, rng=22)
    return nominal, data, {"problem": ProblemOptions(markers="estimate")}


def _stanford():
    """The paper's Stanford arm with noise, the frame estimated (test_solvers.py)."""
    pc = paper_stanford()
    data = simulate_measurements(
        pc.true, pc.configurations(), orientation=True, noise_position=1e-2,
        noise_orientation=5e-3, rng=0,
    )  # fmt: skip
    opts = ProblemOptions(measurement_frame="estimate", markers=None, bounds=(pc.lower, pc.upper))
    return pc.initial, data, {"problem": opts}


def _modified_ur5_marker_on_the_last_axis():
    """Noise decides two directions once the fit is at the noise level (test_solvers.py)."""
    nominal = load_robot_chain("ur5", convention="modified").model
    rng = np.random.default_rng(11)
    true = perturb_model(nominal, rng=rng)
    data = simulate_measurements(
        true, random_configurations(nominal, 150, rng), markers=[np.array([0.0, 0.0, 0.1])],
        noise_position=5e-5, rng=rng,
    )  # fmt: skip
    return nominal, data, {"checks": CheckOptions(check_data=False)}


def _tracker_noise_free():
    """A 6-axis arm seen by a tracker of unknown pose, a marker pose, noise-free."""
    nominal = load_robot_chain("ur5").model
    true = perturb_model(nominal, rng=3)
    q = random_configurations(nominal, 40, 4)
    data = simulate_measurements(
        true, q, measurement_frame=SENSOR_FRAME, markers=[MARKER], orientation=True
    )
    return nominal, data, {"problem": ProblemOptions(weights="unit")}


@pytest.mark.parametrize(
    "setup",
    [_ur5_plane_with_a_tip, _stanford, _modified_ur5_marker_on_the_last_axis, _tracker_noise_free],
)
@pytest.mark.parametrize("solver", ["pinv", "qp"])
@pytest.mark.parametrize("warm", [False, True], ids=["cold", "warm"])
def test_a_parameter_reported_as_held_never_moves(setup, solver, warm, monkeypatch):
    """Also after a warm start on every second configuration, whose final subset need not be
    the one the full data choose at its end point."""
    from kalibrot_pin.solvers import _lm as lm_module

    nominal, data, kwargs = setup()
    if warm:
        monkeypatch.setattr(lm_module, "WARM_START_MIN", 10)
        monkeypatch.setattr(lm_module, "WARM_START_SAMPLES", data.n_samples // 2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = calibrate(nominal, data, solver=solver, **kwargs)
    assert ("warm start" in res.message) == warm
    _assert_held_never_moved(res)
    # the warning's list of held parameters is the result's
    for w in caught:
        text = str(w.message)
        if issubclass(w.category, RankDeficientWarning) and "held at their" in text:
            listed = text.split("held at their initial values: ")[1].split(" (")[0]
            assert set(listed.split(", ")) == set(res.unidentifiable_names)


def test_the_plane_case_estimates_the_plans_subset_at_every_iteration(ur5, plane_plan):
    """a1 and d4 may be in the subset at the start (the tilted initial plane makes them look
    identifiable, and theta5, alpha5 do not with the marker estimate on the flange); at the
    first rank increase the solver takes theta5 and alpha5 and holds a1 and d4 (standard
    deviations 9 to 19 times their range), instead of estimating 23 parameters: the subset
    has the plan's rank at every iteration and ends as the plan's identifiable set."""
    _, res = _plane_run(ur5, plane_plan, 4, noise=0.0)
    assert len(plane_plan.identifiable) == 21
    assert {h.rank for h in res.history} == {21}
    dh = set(ur5.parameter_names)
    assert set(res.estimated_names) & dh == set(plane_plan.identifiable) & dh
    assert res.success and res.nit <= 15, (res.status, res.nit)

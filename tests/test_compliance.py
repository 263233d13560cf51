"""Joint compliance: the block, its exact Jacobian, what the data can determine, and a Monte
Carlo check that a simulated Panda's compliances are recovered within their standard
deviations (issue 22)."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kalibrot_pin.data import (
    perturb_model,
    random_configurations,
    simulate_fixed_points,
    simulate_measurements,
)
from kalibrot_pin.data.csv import write_measurements
from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.problem import COMPLIANCE_BLOCK, CalibrationProblem, ProblemOptions
from kalibrot_pin.results import compute_errors, read_result
from kalibrot_pin.solvers import calibrate, model_candidates, select_model
from kalibrot_pin.urdf import gravity_model, load_robot_chain

NOISE = 5e-5
MARKER = [0.0, 0.02, 0.1]


@pytest.fixture(scope="module")
def panda():
    chain = load_robot_chain("panda")
    return chain, chain.model, gravity_model(chain)


def _truth(nominal, seed):
    """A perturbed Panda with compliances of stiffness 20-100 kN m/rad (a sag: c < 0)."""
    rng = np.random.default_rng(seed)
    return perturb_model(nominal, rng=seed), -1.0 / rng.uniform(20e3, 100e3, nominal.n_joints)


def _simulate(truth, c, gravity, q, seed, **kw):
    """What a tracker reads when the commanded ``q`` deflect by ``c tau(q)``; q as commanded."""
    tau = gravity.torques(q)
    data = simulate_measurements(
        truth, q + c * tau, markers=[MARKER], noise_position=NOISE, rng=seed, **kw
    )
    return dataclasses.replace(data, q=q)


class _FakeTorques:
    """A deterministic torque model of any chain (no Pinocchio): smooth in q, varied."""

    def __init__(self, joint_names, shuffle=None):
        self.joint_names = tuple(joint_names)
        self.source = "fake"
        self.shuffle = shuffle

    def torques(self, q):
        q = np.asarray(q, dtype=float)
        n = q.shape[1]
        tau = 20.0 * np.sin(q + np.arange(n)) + 5.0 * np.cos(q[:, ::-1] * 0.7)
        if self.shuffle is not None:
            tau = tau[np.random.default_rng(self.shuffle).permutation(len(tau))]
        return tau


# --------------------------------------------------------------------------- the Jacobian
@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["sensor", "sockets"]))
def test_the_compliance_jacobian_matches_central_differences(seed, kind):
    """Every joint-driven model's Jacobian with respect to the compliances (and every other
    block) against central differences of its residuals, at a state off the nominal."""
    chain = load_robot_chain("ur5")
    model = chain.model
    rng = np.random.default_rng(seed)
    torques = _FakeTorques(model.joint_names)
    if kind == "sensor":
        data = simulate_measurements(model, random_configurations(model, 12, rng=rng),
                                     markers=[MARKER])  # fmt: skip
    else:
        data = simulate_fixed_points(model, 2, 6, marker=MARKER, labels=("A", "B"), rng=rng)
    problem = CalibrationProblem.for_data(
        model, data, ProblemOptions(compliance=True, gravity=torques, estimate=None)
    )
    obs = problem.observations(data, check=False)
    delta = rng.normal(size=problem.layout.size) * 0.02
    sl = problem.layout.slices[COMPLIANCE_BLOCK]
    delta[sl] = rng.normal(size=sl.stop - sl.start) * 1e-3  # rad/(N m): large deflections
    state = problem.initial.retract(delta)
    eps = 1e-7
    for m in problem.measurements:
        J = problem.jacobian(state, obs, model=m.name)
        for j in range(problem.layout.size):
            d = np.zeros(problem.layout.size)
            d[j] = eps
            plus = problem.residuals_by_model(state.retract(d), obs)[m.name]
            minus = problem.residuals_by_model(state.retract(-d), obs)[m.name]
            fd = (minus - plus) / (2 * eps)
            np.testing.assert_allclose(
                J[:, :, j], fd, atol=1e-6 * (1 + np.abs(fd).max()),
                err_msg=f"{m.name} / {problem.parameter_names[j]}",
            )  # fmt: skip
    J = problem.jacobian(state, obs, model=problem.measurements[0].name)
    assert np.abs(J[:, :, sl]).max() > 0  # the compliances move the predictions


def test_the_fd_path_deflects_too():
    """``jacobian_method="fd"`` gives the same normal equations (compliance included)."""
    model = load_robot_chain("ur5").model
    data = simulate_measurements(model, random_configurations(model, 30, rng=1), markers=[MARKER])
    opts = ProblemOptions(compliance=True, gravity=_FakeTorques(model.joint_names))
    analytic = CalibrationProblem.for_data(model, data, opts)
    fd = CalibrationProblem.for_data(model, data, opts.replace(jacobian_method="fd"))
    obs = analytic.observations(data)
    state = analytic.initial.replace(**{COMPLIANCE_BLOCK: np.full(6, 2e-4)})
    cols = np.arange(analytic.layout.size)
    a = analytic.normal_equations(state, obs, cols)
    b = fd.normal_equations(state, obs, cols)
    np.testing.assert_allclose(a.H, b.H, rtol=1e-5, atol=1e-6 * np.abs(a.H).max())


# --------------------------------------------------------------------------- what is held
def test_a_joint_whose_torque_never_varies_is_held_and_named(panda):
    """The Panda's first joint turns about the vertical: no gravity torque, its compliance
    is held with the reason; the 7th carries a few grams: held too."""
    chain, nominal, gravity = panda
    truth, c = _truth(nominal, 1)
    data = _simulate(truth, c, gravity, random_configurations(nominal, 60, rng=2), 3)
    problem = CalibrationProblem.for_data(
        nominal, data, ProblemOptions(compliance=True, gravity=gravity)
    )
    assert set(problem.weak) == {"compliance_panda_joint1", "compliance_panda_joint7"}
    assert "vary too little" in problem.weak["compliance_panda_joint1"]
    est = dict(zip(problem.parameter_names, problem.estimate, strict=True))
    assert not est["compliance_panda_joint1"] and est["compliance_panda_joint2"]
    obs = problem.observations(data)
    assert obs.torques is not None and np.all(obs.torques[:, 0] == 0.0)  # exact zeros


def test_compliance_needs_torques_and_one_chain():
    model = load_robot_chain("ur5").model
    with pytest.raises(ProblemError, match="needs the torques"):
        ProblemOptions(compliance=True)
    data = simulate_measurements(model, random_configurations(model, 10, rng=0), markers=[MARKER])
    with pytest.raises(ProblemError, match="unknown joint"):
        CalibrationProblem.for_data(
            model,
            data,
            ProblemOptions(compliance=["elbow"], gravity=_FakeTorques(model.joint_names)),
        )
    fewer = _FakeTorques(model.joint_names[:5])
    with pytest.raises(ProblemError, match="not of the chain's joint"):
        CalibrationProblem.for_data(model, data, ProblemOptions(compliance=True, gravity=fewer))


# --------------------------------------------------------------------------- Monte Carlo
TRIALS = 12


def test_a_simulated_pandas_compliances_are_recovered_within_their_std(panda):
    """12 data sets of 600 configurations (0.05 mm tracker) of one Panda with compliances of
    20-100 kN m/rad: the estimates' errors over their standard deviations have mean 0 and
    spread 1 (joints 2-6; 1 and 7 carry no torque to speak of), and the held-out error is
    within 2 % of the true model's own; without compliance it is several times larger."""
    chain, nominal, gravity = panda
    truth, c_true = _truth(nominal, 7)
    z, ratio, rigid = [], [], []
    joints = [f"compliance_panda_joint{i}" for i in range(2, 7)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for t in range(TRIALS):
            qs = [
                random_configurations(nominal, m, rng=100 * t + i) for i, m in ((0, 600), (1, 300))
            ]
            train = _simulate(truth, c_true, gravity, qs[0], 10 * t)
            test = _simulate(truth, c_true, gravity, qs[1], 10 * t + 1)
            opts = ProblemOptions(compliance=True, gravity=gravity)
            res = calibrate(nominal, train, test=test, problem=opts)
            assert res.success, res.message
            std = dict(zip(res.covariance_names, np.sqrt(np.diag(res.covariance)), strict=True))
            est = dict(zip(res.parameter_names, res.state.coordinates(), strict=True))
            z += [(est[n] - c_true[int(n[-1]) - 1]) / std[n] for n in joints]
            own = _true_held_out(truth, c_true, gravity, res, test)
            ratio.append(res.test_errors.position_rms / own)
            plain = calibrate(nominal, train, test=test)
            rigid.append(plain.test_errors.position_rms / own)
    z = np.array(z)
    assert abs(z.mean()) < 3.0 / np.sqrt(z.size)  # unbiased
    assert 0.7 < z.std() < 1.4  # the reported std is the spread
    assert np.mean(ratio) < 1.02  # the true model's own held-out error, within 2 %
    assert np.mean(rigid) > 2.0  # the geometry alone cannot explain the sag


def _true_held_out(truth, c, gravity, res, test):
    """The held-out position RMS of the true robot (its frame and marker as simulated)."""
    problem = res.problem
    obs = problem.observations(test)
    state = problem.initial_state(obs)
    values = dict(state.values)
    values["dh"] = truth.params
    values[COMPLIANCE_BLOCK] = c
    values["marker1"] = np.array(MARKER)
    values["frame"] = np.eye(4)
    true_state = state.with_values(values)
    return compute_errors(problem, true_state, obs).position_rms


def test_on_shuffled_torques_the_selection_never_picks_compliance(panda):
    """The torques of other rows (the same values, no relation to the configuration): the
    cross-validated choice keeps the geometry; with the real torques it takes compliance."""
    chain, nominal, gravity = panda
    truth, c_true = _truth(nominal, 11)

    class Shuffled:
        joint_names = gravity.joint_names
        source = "shuffled"

        def __init__(self, seed):
            self.seed = seed

        def torques(self, q):
            tau = gravity.torques(q)
            return tau[np.random.default_rng(self.seed).permutation(len(tau))]

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for seed in range(3):
            data = _simulate(
                truth, c_true, gravity, random_configurations(nominal, 150, rng=seed), seed
            )
            picked = []
            for torques in (Shuffled(seed), gravity):
                cands = model_candidates(nominal, data, gravity=torques)
                picked.append(select_model(nominal, data, cands, seed=seed).chosen)
            assert picked[0] != "geometry + compliance", picked
            assert picked[1] == "geometry + compliance", picked


# --------------------------------------------------------------------------- the files
def test_result_json_carries_the_compliances_and_evaluate_applies_them(panda, tmp_path):
    """RESULT.json: compliance_<joint> parameters with joint and std, the compliance record;
    evaluate on new data predicts as the calibration does (the torques rebuilt)."""
    from kalibrot_pin.cli import main

    chain, nominal, gravity = panda
    truth, c_true = _truth(nominal, 13)
    train = _simulate(truth, c_true, gravity, random_configurations(nominal, 200, rng=4), 4)
    test = _simulate(truth, c_true, gravity, random_configurations(nominal, 100, rng=5), 5)
    write_measurements(tmp_path / "train.csv", train)
    write_measurements(tmp_path / "test.csv", test)
    out = tmp_path / "r.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(["calibrate", "--robot", "panda", "--data", str(tmp_path / "train.csv"),
                     "--test", str(tmp_path / "test.csv"), "--model", "compliance",
                     "--result", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    payload = json.loads(out.read_text(encoding="utf-8"))
    rows = {p["name"]: p for p in payload["parameters"]}
    assert rows["compliance_panda_joint4"]["joint"] == "panda_joint4"
    assert rows["compliance_panda_joint4"]["std"] > 0
    assert payload["compliance"]["joints"]["panda_joint4"] == pytest.approx(
        rows["compliance_panda_joint4"]["final"]
    )
    assert payload["compliance"]["inertias"]["joints"] == list(nominal.joint_names)
    saved = read_result(out)
    assert saved.compliance["panda_joint4"] == pytest.approx(c_true[3], rel=0.1)
    problem = saved.problem_for(test)
    obs = problem.observations(test)
    err = compute_errors(problem, problem.initial_state(obs), obs)
    assert err.position_rms == pytest.approx(payload["test"]["position_rms"], rel=1e-6)
    # without the compliances the same saved geometry predicts far worse
    rigid = problem.replace(initial=problem.initial.replace(**{COMPLIANCE_BLOCK: np.zeros(7)}))
    assert compute_errors(rigid, rigid.initial_state(obs), obs).position_rms > 3 * err.position_rms


def test_a_payload_adds_its_torques_and_is_recorded(panda, tmp_path):
    """--payload 2,0,0,0.05: RESULT.json records it; the rebuilt torques are the robot's and
    the payload's (Pinocchio with the payload's inertia on the last link, the oracle)."""
    import pinocchio as pin

    from kalibrot_pin.cli import main

    chain, nominal, gravity = panda
    truth, c_true = _truth(nominal, 17)
    heavy = gravity.with_payload(2.0, [0.0, 0.0, 0.05], chain.tip_link)
    train = _simulate(truth, c_true, heavy, random_configurations(nominal, 150, rng=6), 6)
    write_measurements(tmp_path / "train.csv", train)
    out = tmp_path / "r.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(["calibrate", "--robot", "panda", "--data", str(tmp_path / "train.csv"),
                     "--model", "compliance", "--payload", "2,0,0,0.05", "--result", str(out),
                     "--quiet"])  # fmt: skip
    assert code == 0
    payload = json.loads(out.read_text(encoding="utf-8"))
    assert payload["payload"] == {"mass": 2.0, "com": [0.0, 0.0, 0.05]}
    rebuilt = read_result(out).gravity()
    q = random_configurations(nominal, 5, rng=7)
    pm = pin.buildModelFromUrdf(str(chain.urdf_path))
    fid = pm.getFrameId(chain.tip_link)
    frame = pm.frames[fid]
    pm.inertias[frame.parentJoint] += pin.Inertia(
        2.0, frame.placement.act(np.array([0.0, 0.0, 0.05])), np.zeros((3, 3))
    )
    full = pin.neutral(pm)
    for m in range(5):
        full[: nominal.n_joints] = q[m]
        tau = pin.computeGeneralizedGravity(pm, pm.createData(), full)[: nominal.n_joints]
        np.testing.assert_allclose(rebuilt.torques(q[m : m + 1])[0], tau, atol=1e-9)
    assert np.abs(rebuilt.torques(q) - gravity.torques(q)).max() > 1.0  # 2 kg matter
    with pytest.raises(Exception, match="--payload: expected KG,X,Y,Z"):
        from kalibrot_pin.cli._model import _with_payload

        _with_payload(type("A", (), {"payload": "2,0,0", "length_unit": None})(), gravity)


def test_a_payload_on_a_tip_the_inertial_model_lacks(tmp_path):
    """MUKCa's ball_link is not in example-robot-data's Panda: the payload goes on the last
    joint at the tip's placement from the calibration URDF (oracle: J^T m g at the payload's
    centre, Pinocchio's frame Jacobian on the calibration URDF), and survives RESULT.json."""
    from pathlib import Path

    import pinocchio as pin

    from kalibrot_pin.urdf import dh_from_urdf, gravity_from_record

    urdf = str(Path(__file__).parent / "data" / "mukca" / "panda.urdf")
    chain = dh_from_urdf(urdf, "ball_link")
    bare = gravity_model(chain, "panda")
    com = np.array([0.01, -0.02, 0.03])
    heavy = bare.with_payload(0.8, com, chain.tip_link)
    cal = pin.buildModelFromUrdf(urdf)
    tip = cal.frames[cal.getFrameId("ball_link")]
    cal.addFrame(pin.Frame("payload", tip.parentJoint, tip.parentFrame,
                           tip.placement * pin.SE3(np.eye(3), com), pin.FrameType.OP_FRAME))  # fmt: skip
    data = cal.createData()
    q = random_configurations(chain.model, 6, rng=3)
    for m in range(6):
        full = pin.neutral(cal)
        full[:7] = q[m]
        pin.computeJointJacobians(cal, data, full)
        pin.updateFramePlacements(cal, data)
        J = pin.getFrameJacobian(cal, data, cal.getFrameId("payload"), pin.LOCAL_WORLD_ALIGNED)
        expected = J[:3, :7].T @ (0.8 * np.array([0.0, 0.0, 9.81]))
        got = heavy.torques(q[m : m + 1])[0] - bare.torques(q[m : m + 1])[0]
        np.testing.assert_allclose(got, expected, atol=1e-9)
    rebuilt = gravity_from_record(heavy.record())
    np.testing.assert_allclose(rebuilt.torques(q), heavy.torques(q), atol=1e-12)

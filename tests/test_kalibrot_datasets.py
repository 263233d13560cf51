"""Both solvers on the original Kalibrot test files reach the optimum the data allow.

The original package (README of ../shared/datasets/kalibrot) stalls at cost 0.094 (pinv) and
0.154 (qp) on Stanford. The cost here is the original's own metric: the mean over points of
the squared residual of the used components, with the model quaternion's sign aligned to the
(raw, not renormalised) measured quaternion. Errors against the true model are computed on
the noise-free files.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import KALIBROT

from kalibrot_pin.data.csv import read_kalibrot_pair
from kalibrot_pin.data.paper import paper_3r, paper_kuka, paper_stanford
from kalibrot_pin.exceptions import DataWarning, RankDeficientWarning
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.solvers import calibrate

# Kalibrot's files are not redistributable: without them these tests are skipped and the end
# of the run says so (tests/conftest.py).
pytestmark = pytest.mark.kalibrot_data("the README's Kalibrot comparison")
COMPONENTS = ("x", "y", "z", "qx", "qy", "qz", "qw")

CASES = {
    "3r": (paper_3r, "3r"),
    "stanford": (paper_stanford, "stanford"),
    "kuka": (paper_kuka, "Kuka"),
}
# (cost bound in the original metric, position RMSE [m], rotation RMS [deg]) per solver.
# Costs: the optimum over the parameters the data identify, rounded up in the last digit:
# 3r and Stanford below the README's plain Levenberg-Marquardt optima (0.02547, 0.0392);
# kuka/pinv 0.0302362, above the README's 0.0302346 (all 28 parameters free): with
# positions only and the tool on joint 7's axis, theta7 and alpha7 (and d6 / alpha6,
# theta6 / a6) act only in combination at the true model; the full LM fits the noise along
# them once a7 leaves 0 by noise (theta7 then turns by ~2 rad), which the solver now refuses.
# Two noise degrees of freedom are worth 2 sigma^2 / M = 2 x 0.01 / 6477 = 3.1e-6 of this
# metric on average; the measured difference is 1.6e-6. kuka/qp: the bound-constrained
# optimum (true values sit on 8 bounds and the noise pushes beyond them: 0.0302556, checked
# with SciPy's bounded TRF), below the original qp's 0.0302766. Errors: the README's
# figures of the original solvers, except Stanford/qp rotation: the original's 0.26 deg is at
# its stalled cost of 0.154; at the optimum the rotation error is a random variable (0.17 to
# 0.37 deg, mean 0.28 deg, over 8 simulated noise seeds of the same protocol, both with and
# without the theta3 / theta4 split); on this file it is 0.334 deg (0.29 deg when theta3 and
# theta4 were both estimated, drifting by ~1 rad), 5 % allowed.
EXPECTED = {
    ("3r", "pinv"): (0.025471, 0.0107, 0.47),
    ("3r", "qp"): (0.025471, 0.0105, 0.46),
    ("stanford", "pinv"): (0.0395, 0.0097, 1.32),
    ("stanford", "qp"): (0.0395, 0.0076, 0.334 * 1.05),
    ("kuka", "pinv"): (0.030237, 0.0065, None),
    ("kuka", "qp"): (0.030256, 0.0069, None),
}


def _raw(name: str) -> np.ndarray:
    return np.loadtxt(KALIBROT / name, delimiter=",", skiprows=1)


def kalibrot_metric(model, q, P, used) -> float:
    fk = forward_kinematics(model, q)
    quat = fk.quaternions()
    flip = np.sum(quat * P[:, 3:], axis=1) < 0
    quat[flip] *= -1
    r = P - np.concatenate([fk.positions, quat], axis=1)
    return float(np.mean(np.sum(r[:, used] ** 2, axis=1)))


def _run(case, solver, **options):
    """Calibrate a Kalibrot test file with the original's settings; (case, result, metric)."""
    make, stem = CASES[case]
    pc = make()
    data = read_kalibrot_pair(
        KALIBROT / f"Q_{stem}_3.csv", KALIBROT / f"P_m_{stem}_3.csv", quaternion_tolerance=0.5
    )
    used = [COMPONENTS.index(c) for c in pc.components]
    orientation = "quaternion" if max(used) > 2 else "none"
    if orientation == "none":
        data = data.__class__(data.q, data.joint_names, data.points, None, data.rows, data.source)
    estimate = [n for n, e in zip(pc.initial.parameter_names, pc.estimate, strict=True) if e]
    kw = dict(
        solver=solver,
        estimate=estimate,
        bounds=(pc.lower, pc.upper),
        weights={c: 1.0 for c in pc.components},
        orientation=orientation,
        measurement_frame="identity",
        markers=None,
        damping=pc.damping,
        max_iter=300,
        # the files' noise, 0.1 m per coordinate and 0.05 per quaternion component, is far
        # beyond any real sensor: the caller says so, else the fit is "not a calibration" (-7)
        max_residual=1.0,
        max_rotation_residual=np.pi,
    )
    kw.update(options)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficientWarning)
        warnings.simplefilter("ignore", DataWarning)  # the initial guesses are far off
        res = calibrate(pc.initial, data, **kw)
    P = _raw(f"P_m_{stem}_3.csv")
    q = _raw(f"Q_{stem}_3.csv")
    return pc, res, kalibrot_metric(res.model, q, P, used), kalibrot_metric(pc.initial, q, P, used)


def _errors_vs_true(pc, model, case):
    """(position RMSE [m], rotation RMS [deg]) of ``model`` against the true one."""
    stem = CASES[case][1]
    qc = _raw(f"Q_{stem}_2.csv" if case != "kuka" else "Q_Kuka.csv")
    fe, ft = forward_kinematics(model, qc), forward_kinematics(pc.true, qc)
    pos = float(np.sqrt(np.mean(np.sum((fe.positions - ft.positions) ** 2, axis=1))))
    ang = np.linalg.norm(se3.log3(np.einsum("mji,mjk->mik", ft.rotations, fe.rotations)), axis=1)
    return pos, float(np.degrees(np.sqrt(np.mean(ang**2))))


@pytest.mark.parametrize("solver", ["pinv", "qp"])
@pytest.mark.parametrize("case", ["3r", "stanford", "kuka"])
def test_reaches_the_optimum_where_the_original_stalls(case, solver):
    pc, res, metric, metric0 = _run(case, solver)
    assert res.success, res.message
    cost_bound, pos_bound, rot_bound = EXPECTED[(case, solver)]
    assert metric0 > 3 * metric
    assert metric <= cost_bound, (metric, res.nit)
    pos_rmse, rot_rms = _errors_vs_true(pc, res.model, case)
    assert pos_rmse <= pos_bound
    if rot_bound is not None:
        assert rot_rms <= rot_bound
    # the QP never leaves its box
    if solver == "qp":
        x = res.model.vector
        lo, hi = pc.lower, pc.upper
        assert np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12)
    assert res.nit < 150
    # parameters held for identifiability keep their initial values (no drift)
    x0 = pc.initial.vector
    for n in res.unidentifiable_names:
        j = pc.initial.parameter_names.index(n)
        assert abs(np.angle(np.exp(1j * (res.model.vector[j] - x0[j])))) < 1e-12, n


def test_kuka_all_parameters_reach_the_plain_lm_optimum_by_fitting_noise():
    # identifiable_only=False estimates all 28 parameters, as the original and the README's
    # plain Levenberg-Marquardt do: the cost reaches their optimum, 0.0302346, but the
    # last 1.6e-6 of it is noise (theta7 with a7, d6 and a6 move along directions the
    # positions barely see: theta7 turns by radians), and the model is further from the
    # true one than the identifiable subset's
    pc, full, metric_full, _ = _run("kuka", "pinv", identifiable_only=False)
    _, sub, metric_sub, _ = _run("kuka", "pinv")
    assert full.success, full.message
    assert metric_full <= 0.0302350
    assert metric_sub - metric_full < 2 * 2 * 0.01 / 6477  # below 2 noise dof on average
    assert _errors_vs_true(pc, full.model, "kuka")[0] > _errors_vs_true(pc, sub.model, "kuka")[0]
    assert full.nit < 60


@pytest.mark.parametrize("solver", ["pinv", "qp"])
@pytest.mark.parametrize("case", ["3r", "stanford"])
def test_noise_weights_bring_the_model_closer_to_the_truth(case, solver):
    # the files' noise is 0.1 m per coordinate and 0.05 per quaternion component: unit
    # weights are not the maximum-likelihood estimate; auto_weights finds the ratio
    pc, unit, _, _ = _run(case, solver)
    _, auto, metric, _ = _run(case, solver, auto_weights=True)
    vc = auto.variance_components
    assert auto.success and vc is not None and vc.converged
    assert vc.sigma[0] == pytest.approx(0.1, rel=0.05)
    # below 0.05: the solver fits the measured quaternions normalised to unit length,
    # which removes their radial noise (0.05 sqrt(3/4) = 0.043 on Stanford)
    assert 0.035 < vc.sigma[1] < 0.05
    pos_u, rot_u = _errors_vs_true(pc, unit.model, case)
    pos_a, rot_a = _errors_vs_true(pc, auto.model, case)
    assert pos_a < pos_u and rot_a < rot_u
    if case == "stanford":
        assert metric <= 0.0395  # still at the noise floor of the original's unit-weight metric

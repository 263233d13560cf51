"""Both solvers on the original Kalibrot test files, compared with the original in one metric.

The metric is the original's cost, ``kalibrot_pin.data.paper.kalibrot_metric``: the mean
over points of the squared residual of the used components on the raw files (measured
quaternions not renormalised), in two variants. ``"kalibrot"`` is the number the original
prints: its model quaternion has the sign of its conversion branch, so any estimate off the
exact truth flips the sign at some Stanford points near half-turns and pays ~4/M for each
(ours too: 0.0942). ``"aligned"`` chooses the model quaternion's sign to match the measured
one. The original's figures (its own algorithm, re-run in GNU Octave on these files) are
given in both. Errors against the true model are computed on the noise-free files.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import KALIBROT

from kalibrot_pin.data.csv import read_kalibrot_pair
from kalibrot_pin.data.paper import kalibrot_metric, paper_3r, paper_kuka, paper_stanford
from kalibrot_pin.exceptions import DataWarning, RankDeficientWarning
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import CheckOptions, SolverOptions, calibrate

ROOT = Path(__file__).resolve().parents[1]
# Kalibrot's files are not redistributable: without them these tests are skipped and the end
# of the run says so (tests/conftest.py).
pytestmark = pytest.mark.kalibrot_data("the README's Kalibrot comparison")
COMPONENTS = ("x", "y", "z", "qx", "qy", "qz", "qw")

CASES = {
    "3r": (paper_3r, "3r"),
    "stanford": (paper_stanford, "stanford"),
    "kuka": (paper_kuka, "Kuka"),
}
# Ours, as in docs/kalibrot.md and the README: (iterations at most, Kalibrot's own metric,
# the sign-aligned one), rounded to the 7 digits printed there. 3r and Kuka have no sign
# flips (3r's rotations stay below 120 degrees, Kuka uses positions only): one number.
# kuka/pinv is the optimum of the parameters the data identify, 0.0302362, 1.6e-6 above the
# original's all-parameter fit (below): with positions only and the tool on joint 7's axis,
# theta7 and alpha7 (and d6 / alpha6, theta6 / a6) act only in combination at the true
# model; the full fit follows the noise along them once a7 leaves 0 by noise (theta7 then
# turns by ~2 rad), which the solver refuses. Two noise degrees of freedom are worth
# 2 sigma^2 / M = 2 x 0.01 / 6477 = 3.1e-6 of this metric on average. kuka/qp: the
# bound-constrained optimum (true values sit on 8 bounds and the noise pushes beyond them:
# 0.0302556, checked with SciPy's bounded TRF), below the original qp's 0.0302766.
OURS = {
    ("3r", "pinv"): (10, 0.0254700, 0.0254700),
    ("3r", "qp"): (10, 0.0254700, 0.0254700),
    ("stanford", "pinv"): (10, 0.0942226, 0.0392217),
    ("stanford", "qp"): (10, 0.0942289, 0.0392278),
    ("kuka", "pinv"): (10, 0.0302362, 0.0302362),
    ("kuka", "qp"): (10, 0.0302556, 0.0302556),
}
# (position RMSE [m], rotation RMS [deg]) bounds against the true model: the original's
# figures (README of the dataset), except Stanford/qp rotation: the original's 0.26 deg is at
# its cost of 0.154; at the optimum the rotation error is a random variable (0.17 to 0.37
# deg, mean 0.28 deg, over 8 simulated noise seeds of the same protocol, both with and
# without the theta3 / theta4 split); on this file it is 0.334 deg, 5 % allowed.
ERRORS = {
    ("3r", "pinv"): (0.0107, 0.47),
    ("3r", "qp"): (0.0105, 0.46),
    ("stanford", "pinv"): (0.0097, 1.32),
    ("stanford", "qp"): (0.0076, 0.334 * 1.05),
    ("kuka", "pinv"): (0.0065, None),
    ("kuka", "qp"): (0.0069, None),
}
# The original's estimates on the same files with its settings (its `DH` output, in
# `model.vector` order) and the cost it printed for them ("err opt"). GNU Octave 7.3 running
# its unchanged algorithm (3r: best at iteration 2 of 29; qp: best at step 1, every later step
# rejected); stanford/pinv: its best iterate (13) of a numpy re-run of its iteration that
# matches Octave's printed cost to 10-12 digits over its first 16 iterations. Its initial
# costs ("Initial err"): 0.104645, 0.936593, 0.367702.
ORIGINAL = {
    ("3r", "pinv"): (
        [0.0, -0.021159892981909532, 0.9858314727827074, 0.0, 0.0, 0.08971780764547892,
         0.5165246662895346, 0.0, 0.0, -0.07671879300387803, 1.9925794790067604, 0.0],
        0.025470912847928094, 0.0254709,
    ),
    ("3r", "qp"): (
        [0.0, -0.02055301664752044, 0.9858017047729901, 0.0, 0.0, 0.08726746259971647,
         0.5165218854182988, 0.0, 0.0, -0.07468317577626933, 1.9925538104210734, 0.0],
        0.02547071313722142, 0.0254707,
    ),
    ("stanford", "pinv"): (
        [1.014603977499577, -1.5678631671813845, -0.004964607054114022, -1.5798009196704148,
         1.4989143150217599, 3.1244729943196847, -0.02828267517379101, -1.5830311915368913,
         0.0996740533323775, -2.3212590139038523, -0.0033730545464894963,
         -0.006091789997941197, 0.40039496423190585, 0.7563729630411298,
         -0.0026385354880708364, 1.5730346599308587, 0.0015529801947651864,
         -1.5695276105143572, 0.0016548418845483855, -1.5636238060526462,
         0.10261081769362855, 0.002805224905572709, 0.0032784967424288602,
         0.006783857438004504],
        0.09427136610337425, 0.0393478,
    ),
    ("stanford", "qp"): (
        [1.0029906383364662, -1.5707973267948965, 0.00033856072520954683, -1.5684711445269899,
         1.49785944923798, 3.141183054445185, 0.024032106779019624, -1.5707973267948965,
         0.09791261531089217, 0.0009476331232289877, -0.02596789323536152,
         -0.0005776680011016966, 0.3979126157122011, -1.5698486936446117, -1.000000000001e-06,
         1.5707973267948965, 0.0023579268743897075, -1.5690801971085604,
         0.0014251634011538394, -1.5690001095090964, 0.0978027799586261, 0.002113409935507491,
         0.003594500608901759, -0.0005249772319844832],
        0.15380269407576505, 0.0392536,
    ),
    ("kuka", "qp"): (
        [0.339459034358356, 3.1415936535897933, -1.000000000001e-06, 1.5707973267948965,
         5.3485978186100513e-05, 3.1415936535897933, 1e-06, 1.5707973267948965,
         0.40367454709207895, -1e-06, 1e-06, 1.5573651924368361, -1e-06, 3.137662677348333,
         -1.000000000001e-06, 1.5707973267948965, 0.40158150224256495, -1e-06, -1e-06,
         1.5707973267948965, 1e-06, 3.125720669743402, 1e-06, 1.56113412268373,
         0.1212850726106044, 0.0, 1e-06, 0.0],
        0.030276550761264755, 0.0302766,
    ),
}  # fmt: skip
ORIGINAL_INITIAL = {"3r": 0.104645, "stanford": 0.936593, "kuka": 0.367702}
# the original's estimates against the true model: position RMSE [mm], rotation RMS [deg]
ORIGINAL_ERRORS = {
    ("3r", "pinv"): (10.66, 0.47),
    ("3r", "qp"): (10.49, 0.46),
    ("stanford", "pinv"): (9.70, 1.32),
    ("stanford", "qp"): (7.57, 0.26),
    ("kuka", "qp"): (6.86, None),
}


def _raw(name: str) -> np.ndarray:
    return np.loadtxt(KALIBROT / name, delimiter=",", skiprows=1)


def _metric(case, model, variant="kalibrot") -> float:
    """``kalibrot_metric`` of ``model`` on the case's raw noisy files and used components."""
    make, stem = CASES[case]
    Q, P_m = _raw(f"Q_{stem}_3.csv"), _raw(f"P_m_{stem}_3.csv")
    return kalibrot_metric(model, Q, P_m, make().components, variant=variant)


def _run(case, solver, **options):
    """Calibrate a Kalibrot test file with the original's settings.

    Returns:
        (case, result, aligned metric of the result, aligned metric of the initial guess).
    """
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
    problem = ProblemOptions(
        estimate=estimate,
        bounds=(pc.lower, pc.upper),
        weights={c: 1.0 for c in pc.components},
        orientation=orientation,
        measurement_frame="identity",
        markers=None,
        identifiable_only=options.pop("identifiable_only", True),
    )
    solver_options = SolverOptions(damping=pc.damping, max_iter=300)
    # the files' noise, 0.1 m per coordinate and 0.05 per quaternion component, is far
    # beyond any real sensor: the caller says so, else the fit is "not a calibration" (-7)
    checks = CheckOptions(max_residual=1.0, max_rotation_residual=np.pi)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficientWarning)
        warnings.simplefilter("ignore", DataWarning)  # the initial guesses are far off
        res = calibrate(
            pc.initial, data, solver=solver, problem=problem, options=solver_options,
            checks=checks, **options,
        )  # fmt: skip
    return pc, res, _metric(case, res.model, "aligned"), _metric(case, pc.initial, "aligned")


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
def test_reaches_the_optimum_in_both_metrics(case, solver):
    pc, res, aligned, aligned0 = _run(case, solver)
    assert res.success, res.message
    max_iter, kalibrot, aligned_want = OURS[(case, solver)]
    # the table of docs/kalibrot.md, in both metrics, with the library's function
    assert aligned == pytest.approx(aligned_want, abs=5e-8), (aligned, res.nit)
    assert _metric(case, res.model) == pytest.approx(kalibrot, abs=5e-8)
    assert aligned0 > 3 * aligned
    assert res.nit <= max_iter  # stopped by its own test (`ftol`), not by a cap
    pos_bound, rot_bound = ERRORS[(case, solver)]
    pos_rmse, rot_rms = _errors_vs_true(pc, res.model, case)
    assert pos_rmse <= pos_bound
    if rot_bound is not None:
        assert rot_rms <= rot_bound
    # the QP never leaves its box
    if solver == "qp":
        x = res.model.vector
        lo, hi = pc.lower, pc.upper
        assert np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12)
    # parameters held for identifiability keep their initial values (no theta3 / theta4
    # drift on Stanford, where the original's pinv moves them by 2.3 rad along their sum)
    x0 = pc.initial.vector
    for n in res.unidentifiable_names:
        j = pc.initial.parameter_names.index(n)
        assert abs(np.angle(np.exp(1j * (res.model.vector[j] - x0[j])))) < 1e-12, n
    # what the result says is held, frozen and combined (docs/kalibrot.md)
    combos = [e for e in res.base.expressions if " " in e]
    if case == "stanford":  # without the fitted geometry's cross-terms (d1 + 0.00136 theta4)
        assert res.unidentifiable_names == ("d3", "a3", "theta4")
        assert [(e.split()[0], e.split()[-1]) for e in combos] == [
            ("a2", "a3"),
            ("theta3", "theta4"),
            ("d4", "d3"),
        ]
        assert all(len(e.split()) == 4 for e in combos), combos
    frozen = tuple(
        n for j, n in enumerate(pc.initial.parameter_names) if pc.lower[j] == pc.upper[j]
    )
    if solver == "qp":
        assert res.frozen_names == frozen  # Kuka: 11 parameters with min = max
        assert not set(frozen) & set(res.unidentifiable_names)
    else:
        assert res.frozen_names == ()
    # 2 cost / M is the aligned metric on renormalised quaternions: Kalibrot's number only
    # without orientation (docs/kalibrot.md, "Cost value")
    two_cost = 2 * res.cost / res.train_errors.n_samples
    if case == "kuka":
        assert two_cost == pytest.approx(aligned, rel=1e-12)
    else:
        assert two_cost < aligned - 1e-3  # 3r: 0.02281 against 0.02547


@pytest.mark.parametrize("case", ["3r", "stanford", "kuka"])
def test_the_metric_is_the_cost_the_original_printed(case):
    pc = CASES[case][0]()
    assert _metric(case, pc.initial) == pytest.approx(ORIGINAL_INITIAL[case], abs=5e-7)
    for (c, solver), (vector, printed, aligned) in ORIGINAL.items():
        if c != case:
            continue
        model = pc.initial.with_vector(np.array(vector))
        assert _metric(case, model) == pytest.approx(printed, rel=1e-12), solver
        assert _metric(case, model, "aligned") == pytest.approx(aligned, abs=5e-8), solver
        pos, rot = _errors_vs_true(pc, model, case)
        pos_want, rot_want = ORIGINAL_ERRORS[(case, solver)]
        assert pos * 1e3 == pytest.approx(pos_want, abs=0.005), solver
        if rot_want is not None:
            assert rot == pytest.approx(rot_want, abs=0.005), solver


def test_stanford_in_the_same_metric_the_originals_estimates_are_close_to_ours():
    # its 0.094 / 0.154 are its sign-sensitive cost; with signs aligned its estimates are
    # 0.32 % (pinv) and 0.07 % (qp) above ours, and in its own cost its pinv and ours are level
    ours = {}
    for solver in ("pinv", "qp"):
        _, res, aligned, _ = _run("stanford", solver)
        _, printed, orig_aligned = ORIGINAL[("stanford", solver)]
        assert aligned < orig_aligned < 1.004 * aligned
        ours[solver] = _metric("stanford", res.model)
        assert ours[solver] < printed
    assert ours["pinv"] > 0.999 * ORIGINAL[("stanford", "pinv")][1]


def test_kuka_all_parameters_reach_the_plain_lm_optimum_by_fitting_noise():
    # identifiable_only=False estimates all 28 parameters, as the original and the README's
    # plain Levenberg-Marquardt do: the cost reaches their optimum, 0.0302346, but the
    # last 1.6e-6 of it is noise (theta7 with a7, d6 and a6 move along directions the
    # positions barely see: theta7 turns by radians), and the model is further from the
    # true one than the identifiable subset's
    pc, full, metric_full, _ = _run("kuka", "pinv", identifiable_only=False)
    _, sub, metric_sub, _ = _run("kuka", "pinv")
    assert full.success, full.message
    assert metric_full <= 0.0302350  # the original's pinv: 0.0302349 at iteration 24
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


def _numbers_and_words(text: str) -> list[object]:
    """Tokens of a printed output: numbers as floats, anything else as it is."""
    out: list[object] = []
    for tok in text.split():
        try:
            out.append(float(tok))
        except ValueError:
            out.append(tok)
    return out


def test_the_3r_snippet_of_the_docs_prints_what_the_docs_show(tmp_path):
    # docs/kalibrot.md, "A Kalibrot script, translated": run in the folder of the files
    page = (ROOT / "docs" / "kalibrot.md").read_text(encoding="utf-8")
    section = page[page.index("## A Kalibrot script, translated") :]
    code = re.search(r"```python\n(.*?)```", section, re.S)
    shown = re.search(r"```text\n(.*?)```", section, re.S)
    assert code and shown and code.start() < shown.start()
    proc = subprocess.run(
        [sys.executable, "-c", code.group(1)],
        cwd=KALIBROT,
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ, MPLBACKEND="Agg"),
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    got, want = _numbers_and_words(proc.stdout), _numbers_and_words(shown.group(1))
    assert len(got) == len(want), proc.stdout
    for g, w in zip(got, want, strict=True):
        if isinstance(w, float):
            assert g == pytest.approx(w, rel=2e-6, abs=2e-6), proc.stdout
        else:
            assert g == w, proc.stdout

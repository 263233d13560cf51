"""The model chosen by cross-validation (issue 22): the one-standard-error rule, the synthetic
cases where the full model must win, MUKCa's Pandas through the command line with the
defaults, and the refusal when nothing beats the nominal robot."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from kalibrot_pin.cli import main
from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
from kalibrot_pin.data.csv import write_measurements
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import Candidate
from kalibrot_pin.solvers.selection import _one_standard_error
from kalibrot_pin.urdf import load_robot_chain

ROOT = Path(__file__).resolve().parents[1]
MUKCA = ROOT / "tests" / "data" / "mukca"


def _candidates(n):
    return [Candidate(f"c{i}", ProblemOptions(), i) for i in range(n)]


def test_the_simplest_candidate_within_one_standard_error_is_kept():
    rng = np.random.default_rng(0)
    base = rng.uniform(1.0, 2.0, 5)
    # c1 is better than c0 by far more than the folds' spread; c2 by a hair (0.01 on average,
    # +-0.1 from fold to fold): c1 is kept
    scores = [base + 1.0, base, base - 0.01 + 0.1 * np.array([1, -1, 1, -1, 0])]
    chosen, reason = _one_standard_error(_candidates(3), scores)
    assert chosen == 1 and "within one standard error" in reason
    # c2 better than c1 on every fold by 0.5: c2 is kept
    chosen, reason = _one_standard_error(_candidates(3), [base + 1, base, base - 0.5])
    assert chosen == 2 and "best" in reason
    # a candidate that failed on a fold is never kept
    failed = base - 0.5
    failed[2] = math.nan
    assert _one_standard_error(_candidates(3), [base + 1, base, failed])[0] == 1


# --------------------------------------------------------------------------- synthetic
CASES = {
    # robot, configurations, orientations
    "ur5": ("ur5", 400, False),
    "panda with orientations": ("panda", 400, True),
    "kinova": ("kinova", 400, False),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_by_default_the_full_model_reaches_the_true_models_own_error(case, tmp_path, capsys):
    """Simulated tracker data of a perturbed robot (0.05 mm, 0.5 mrad): the default choice is
    the full geometry, and its held-out error is within 2 % of the true model's own (the noise
    of the held-out set)."""
    robot, m, orientation = CASES[case]
    nominal = load_robot_chain(robot).model
    true = perturb_model(nominal, rng=3)
    kw = {"markers": [[0.0, 0.01, 0.1]], "orientation": orientation}
    sets = {}
    for name, seed, count in (("train", 1, m), ("test", 2, 300)):
        q = random_configurations(nominal, count, rng=seed)
        clean = simulate_measurements(true, q, **kw)
        sets[name] = simulate_measurements(
            true, q, noise_position=5e-5, noise_orientation=5e-4 if orientation else 0.0,
            rng=seed + 10, **kw,
        )  # fmt: skip
        if name == "test":
            own = float(np.sqrt(np.mean(np.sum((sets[name].points - clean.points) ** 2, axis=2))))
        write_measurements(tmp_path / f"{name}.csv", sets[name])
    out = tmp_path / "r.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(["calibrate", "--robot", robot, "--data", str(tmp_path / "train.csv"),
                     "--test", str(tmp_path / "test.csv"), "--result", str(out), "--quiet"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    payload = json.loads(out.read_text(encoding="utf-8"))
    assert payload["selection"]["chosen"].startswith("geometry")
    assert "prior" not in payload["selection"]["chosen"]
    assert payload["test"]["position_rms"] < 1.02 * own, (payload["test"]["position_rms"], own)


# --------------------------------------------------------------------------- MUKCa
MUKCA_TRAIN = {"panda_1": "front", "panda_2": "front_center", "panda_3": "frontcenter"}
MUKCA_OPTIMISER = {"panda_1": 0.619e-3, "panda_2": 0.440e-3, "panda_3": 0.238e-3}
"""MUKCa's own optimiser, trained on the same placement: held-out consistency [m] (issue 22)."""


def test_mukca_with_the_defaults_beats_mukcas_optimiser_on_average(tmp_path, capsys):
    """The three Pandas, trained on one placement each with the defaults (``--sockets``, the
    50 mm distance, ``--inertias panda``, nothing else), predict every other placement: the
    mean held-out consistency is at or below that of MUKCa's own optimiser."""
    chosen = {}
    for robot, placement in MUKCA_TRAIN.items():
        others = sorted(p for p in (MUKCA / robot).iterdir() if p.is_dir() and p.name != placement)
        out = tmp_path / f"{robot}.json"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            code = main(["calibrate", "--urdf", str(MUKCA / "panda.urdf"), "--tip", "ball_link",
                         "--sockets", str(MUKCA / robot / placement), "--test-sockets",
                         *[str(p) for p in others], "--distance", "hole_0:hole_1=0.050",
                         "--inertias", "panda", "--result", str(out), "--quiet"])  # fmt: skip
        assert code == 0, capsys.readouterr().err
        payload = json.loads(out.read_text(encoding="utf-8"))
        names = [c["name"] for c in payload["selection"]["candidates"]]
        assert "geometry + compliance" in names  # the URDF has no inertials: --inertias panda
        if payload["selection"]["chosen"] == "geometry + compliance":
            assert payload["compliance"]["inertias"]["source"] == "robot:panda"
        chosen[robot] = payload["test"]["metrics"]["consistency"]
    assert np.mean(list(chosen.values())) <= np.mean(list(MUKCA_OPTIMISER.values()))


# --------------------------------------------------------------------------- nominal
def test_data_the_nominal_robot_predicts_best_write_nothing(tmp_path, capsys):
    """The nominal robot is the true one (24 configurations, 1 mm noise): no candidate
    predicts held-out data better, so calibrate writes nothing and exits with 5;
    --keep-worse writes it."""
    nominal = load_robot_chain("ur5").model
    data = simulate_measurements(nominal, random_configurations(nominal, 24, rng=1),
                                 markers=[[0, 0, 0.1]], noise_position=1e-3, rng=11)  # fmt: skip
    csv = write_measurements(tmp_path / "d.csv", data)
    args = ["calibrate", "--robot", "ur5", "--data", str(csv), "--result", str(tmp_path / "r.json"),
            "--out", str(tmp_path / "c.urdf")]  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(args)
    out, err = capsys.readouterr()
    assert code == 5 and not (tmp_path / "r.json").exists() and not (tmp_path / "c.urdf").exists()
    assert "even the best model" in err and "Nothing written" in err
    assert "model selection (5-fold by rows" in out
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main([*args, "--keep-worse"]) == 0
    sel = json.loads((tmp_path / "r.json").read_text(encoding="utf-8"))["selection"]
    assert sel["worse_than_nominal"]

"""A held-out set changes a calibration's outcome only through the final model's own error.

``calibrate(..., test=...)`` fits the training data alone, through every noise-level weighting
round; the held-out data are judged once, on the final model. A refusal on them quotes that
model's figures and the rounds it took, and names a cause that fits the figures: the held-out
data when the training fit is good and the held-out error far worse, the model or the limit
when the training error is itself near the limit (issue 22, item 4).

The real case is FIGAROH's TIAGo head-camera file (tests/data/figaroh-plus): with 19 of its
401 rows held out, the first weighting round predicts them to 20.9 mm, beyond the 20 mm
limit; the final model (4 rounds) to 18.5 mm.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import FIGAROH
from strategies import MARKER_POSE, SENSOR_FRAME, arm6

from kalibrot_pin.cli import main
from kalibrot_pin.data import MeasurementSet, simulate_measurements
from kalibrot_pin.results import compute_errors, evaluation_setup
from kalibrot_pin.solvers import CheckOptions, calibrate

URDF = FIGAROH / "tiago_hey5.urdf"
DATA = FIGAROH / "tiago_eye_hand_palhey5_401.csv"
TIP, CAMERA = "hand_tool_link", "xtion_rgb_optical_frame"
# 19 of the 401 rows (0-based, header not counted): numpy's default_rng(125).permutation
HELD_OUT = (
    3,
    17,
    77,
    88,
    111,
    177,
    185,
    199,
    215,
    239,
    254,
    262,
    278,
    300,
    305,
    309,
    317,
    322,
    393,
)

NOMINAL = arm6()
INF = CheckOptions(max_residual=math.inf, max_rotation_residual=math.inf)


# -- the message's figures --------------------------------------------------------------------


def _mm(value: float) -> str:
    return f"{value * 1e3:.4g}"


def _figures(message: str) -> tuple[str, str, int]:
    """(held-out position RMS [mm], training position RMS [mm], rounds) as the message quotes."""
    held = re.search(r"held-out position RMS ([0-9.e+-]+) mm >", message)
    train = re.search(r"training (?:fits: )?position RMS ([0-9.e+-]+) mm", message)
    rounds = re.search(r"after (\d+) noise-level weighting rounds?", message)
    assert held and train and rounds, message
    return held.group(1), train.group(1), int(rounds.group(1))


BLAMES_THE_DATA = "do not belong to the calibrated robot"
FITS_NEITHER = "the model fits neither set to the limit"


# -- a fast simulated case ----------------------------------------------------------------------


def _truth() -> object:
    rng = np.random.default_rng(3)
    return NOMINAL.with_vector(NOMINAL.vector + rng.normal(scale=2e-3, size=24))


def _poses(M: int, seed: int, sp: float, so: float) -> MeasurementSet:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2.5, 2.5, size=(M, 6))
    return simulate_measurements(
        _truth(), q, measurement_frame=SENSOR_FRAME, markers=[MARKER_POSE], orientation=True,
        noise_position=sp, noise_orientation=so, rng=rng,
    )  # fmt: skip


def _calibrate(*args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return calibrate(*args, **kwargs)


def _held_out_rms(result, test: MeasurementSet) -> float:
    """The held-out position RMS [m] of ``result``'s model, computed apart from the solver."""
    err = compute_errors(*evaluation_setup(result.problem, result.state, test))
    return float(err.position_rms)


def test_an_intermediate_round_beyond_the_limit_does_not_refuse_the_final_model():
    """A precise tracker (0.1 mm) with a poor orientation (1.7 deg): the first round (unit
    weights) predicts the held-out points to about 2.5 mm, the final one (noise-level weights)
    to 0.2 mm; a limit between the first round's training and held-out errors refused the whole
    calibration after that first round."""
    train, test = _poses(100, 4, 1e-4, 3e-2), _poses(30, 7, 1e-4, 3e-2)
    first = _calibrate(NOMINAL, train, test=test, auto_weights=False, checks=INF)
    t1, h1 = first.train_errors.position_rms, first.test_errors.position_rms
    assert t1 < h1  # the set-up: the first round fits the training data better
    limit = CheckOptions(max_residual=0.5 * (t1 + h1))
    alone = _calibrate(NOMINAL, train, checks=limit)
    held = _calibrate(NOMINAL, train, test=test, checks=limit)
    assert alone.variance_components.rounds > 1
    assert _held_out_rms(alone, test) < limit.max_residual  # the final model predicts them
    assert alone.success, alone.message
    assert (held.success, held.status) == (alone.success, alone.status), held.message
    np.testing.assert_array_equal(held.x, alone.x)
    assert held.variance_components.rounds == alone.variance_components.rounds
    assert held.test_errors.position_rms == pytest.approx(_held_out_rms(alone, test), rel=1e-12)


def test_a_training_fit_near_the_limit_is_not_blamed_on_the_held_out_data():
    """5 mm of position noise per coordinate: the final model fits the training data to about
    8.4 mm and the held-out data to 8.6 mm; with a limit between the two the held-out data are
    refused, but the model (or the limit) is the cause, not the held-out data."""
    train, test = _poses(100, 4, 5e-3, 1e-2), _poses(30, 7, 5e-3, 1e-2)
    free = _calibrate(NOMINAL, train, test=test, checks=INF)
    t, h = free.train_errors.position_rms, free.test_errors.position_rms
    assert t < h < 2 * t  # the set-up
    limit = CheckOptions(max_residual=0.5 * (t + h))
    alone = _calibrate(NOMINAL, train, checks=limit)
    held = _calibrate(NOMINAL, train, test=test, checks=limit)
    assert alone.success, alone.message
    assert not held.success and held.status == -7
    np.testing.assert_array_equal(held.x, alone.x)
    np.testing.assert_array_equal(held.x, free.x)
    message = held.message
    assert _figures(message) == (
        _mm(_held_out_rms(alone, test)),
        _mm(alone.train_errors.position_rms),
        alone.variance_components.rounds,
    )
    assert FITS_NEITHER in message and "--max-residual" in message, message
    assert BLAMES_THE_DATA not in message


def test_a_good_training_fit_with_an_alien_held_out_set_blames_the_data():
    """The held-out points were measured after the tracker moved by 5 cm."""
    train, test = _poses(100, 4, 1e-4, 3e-2), _poses(30, 7, 1e-4, 3e-2)
    moved = dataclasses.replace(test, points=test.points + [0.05, 0.0, 0.0])
    alone = _calibrate(NOMINAL, train)
    held = _calibrate(NOMINAL, train, test=moved)
    assert alone.success and not held.success and held.status == -7
    np.testing.assert_array_equal(held.x, alone.x)
    assert _figures(held.message) == (
        _mm(_held_out_rms(alone, moved)),
        _mm(alone.train_errors.position_rms),
        alone.variance_components.rounds,
    )
    assert BLAMES_THE_DATA in held.message and FITS_NEITHER not in held.message


# -- the real case: FIGAROH's TIAGo head camera ------------------------------------------------


@pytest.fixture(scope="module")
def tiago(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The 401 rows as a training file of 382 and a held-out file of 19 (and one moved 10 cm)."""
    folder = tmp_path_factory.mktemp("tiago")
    header, *rows = DATA.read_text().splitlines()
    held = set(HELD_OUT)
    (folder / "train.csv").write_text(
        "\n".join([header] + [r for i, r in enumerate(rows) if i not in held]) + "\n"
    )
    test = [r for i, r in enumerate(rows) if i in held]
    (folder / "test.csv").write_text("\n".join([header, *test]) + "\n")
    moved = []
    for row in test:  # x1 is the first column
        cells = row.split(",")
        cells[0] = repr(float(cells[0]) + 0.1)
        moved.append(",".join(cells))
    (folder / "moved.csv").write_text("\n".join([header, *moved]) + "\n")
    return folder


def _cli(capsys: pytest.CaptureFixture[str], folder: Path, result: str, *extra: str):
    args = [
        "calibrate", "--urdf", str(URDF), "--tip", TIP, "--sensor", CAMERA,
        "--data", str(folder / "train.csv"), "--result", str(folder / result), "--force",
        # the geometry with orientations, weighted by their noise over several rounds (the
        # cross-validated choice would leave the orientations out here: one round)
        "--model", "geometry", *extra,
    ]  # fmt: skip
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def _printed(out: str, label: str) -> str:
    """The position RMS [mm] of the summary's ``label`` line ("train" or "test")."""
    found = re.search(rf"^  {label}: \d+ samples, position RMS ([0-9.e+-]+) mm", out, re.M)
    assert found, out
    return found.group(1)


def _error(err: str) -> str:
    (line,) = [s for s in err.splitlines() if s.startswith("kalibrot-pin: error:")]
    return line


def test_tiago_a_held_out_file_does_not_change_the_calibration(tiago, capsys):
    code, out, err = _cli(capsys, tiago, "alone.json")
    assert code == 0, err
    code, out_t, err = _cli(capsys, tiago, "held.json", "--test", str(tiago / "test.csv"))
    assert code == 0, err  # it was refused after the first round: 20.88 mm > 20 mm
    alone = json.loads((tiago / "alone.json").read_text())
    held = json.loads((tiago / "held.json").read_text())
    assert [p["final"] for p in held["parameters"]] == [p["final"] for p in alone["parameters"]]
    assert held["variance_components"] == alone["variance_components"]
    assert held["variance_components"]["rounds"] > 1
    assert (held["success"], held["status"]) == (alone["success"], alone["status"])
    assert _printed(out_t, "train") == _printed(out, "train")
    assert 15e-3 < held["test"]["position_rms"] < 20e-3


def test_tiago_a_refusal_quotes_the_final_model_and_does_not_blame_the_data(tiago, capsys):
    """With a 15 mm limit the final model's held-out error (18.5 mm, training 10.7 mm) is
    beyond it: a refusal (exit 4) with those figures, blamed on the model or the limit."""
    test = str(tiago / "test.csv")
    code, out, err = _cli(capsys, tiago, "ok.json", "--test", test, "--max-residual", "inf")
    assert code == 0, err
    reference = json.loads((tiago / "ok.json").read_text())
    code, out, err = _cli(capsys, tiago, "r.json", "--test", test, "--max-residual", "0.015")
    assert code == 4
    line = _error(err)
    rounds = reference["variance_components"]["rounds"]
    assert _figures(line) == (_printed(out, "test"), _printed(out, "train"), rounds)
    assert _figures(line)[:2] == (
        _mm(reference["test"]["position_rms"]),
        _mm(reference["train"]["position_rms"]),
    )
    assert f"({rounds} rounds)" in out  # the summary: the weights settled
    assert FITS_NEITHER in line and BLAMES_THE_DATA not in line, line
    assert not (tiago / "r.json").exists()
    assert _cli(capsys, tiago, "r.json", "--max-residual", "0.015")[0] == 0  # without --test


def test_tiago_a_held_out_file_of_a_moved_camera_blames_the_data(tiago, capsys):
    code, out, err = _cli(capsys, tiago, "m.json", "--test", str(tiago / "moved.csv"))
    assert code == 4
    line = _error(err)
    held, train, rounds = _figures(line)
    assert (held, train) == (_printed(out, "test"), _printed(out, "train"))
    assert float(held) > 50 and float(train) < 12 and rounds > 1
    assert BLAMES_THE_DATA in line and FITS_NEITHER not in line, line

"""Ball-in-socket campaigns: the folder format, the CSV label columns, and MUKCa's real Pandas.

MUKCa (tests/data/mukca, MIT): two real Franka Pandas, a ball on the flange seated by hand in
two sockets 50 mm apart, no external sensor, several placements of the fixture. The protocol
that proves something: train on one placement, report on every other one.
"""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import MUKCA

from kalibrot_pin.cli import main
from kalibrot_pin.data import MeasurementSet, parse_distance, read_sockets, with_distances
from kalibrot_pin.data.csv import read_measurements, write_measurements
from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.solvers import CheckOptions, SolverOptions, calibrate
from kalibrot_pin.urdf import dh_from_urdf

URDF = MUKCA / "panda.urdf"


@pytest.fixture(scope="module")
def panda():
    return dh_from_urdf(URDF, tip="ball_link").model


def _placement(robot: str, name: str) -> Path:
    return MUKCA / robot / name


def test_read_sockets_labels_rows_by_placement_and_socket(panda):
    data = read_sockets(
        [_placement("panda_1", "front"), _placement("panda_1", "right")], panda.joint_names,
        distances=["hole_0:hole_1=0.050"],
    )  # fmt: skip
    labels = data.label("point")
    assert set(labels) == {"front/hole_0", "front/hole_1", "right/hole_0", "right/hole_1"}
    assert data.n_markers == 0 and data.n_samples == 62 + 60
    assert data.distances == (
        ("front/hole_0", "front/hole_1", 0.05),
        ("right/hole_0", "right/hole_1", 0.05),
    )
    assert sorted(set(data.placements())) == ["front", "right"]
    first = np.loadtxt(_placement("panda_1", "front") / "hole_0.csv", delimiter=",")
    np.testing.assert_array_equal(data.q[: len(first)], first)
    assert data.rows[0] == 1  # the line in its file (the files have no header)


def test_folds_hold_out_whole_placements(panda):
    folders = [p for p in sorted((MUKCA / "panda_2").iterdir())]
    data = read_sockets(folders, panda.joint_names, distances=["hole_0:hole_1=0.050"])
    folds = data.kfold(3, rng=0, groups=data.placements())
    seen = []
    for train, test in folds:
        tr, te = set(train.placements()), set(test.placements())
        assert not tr & te and len(tr | te) == 9
        assert all(a.split("/")[0] in te for a, b, _ in test.distances)
        seen += sorted(te)
    assert sorted(seen) == sorted(p.name for p in folders)
    with pytest.raises(DatasetError, match="number of groups"):
        data.kfold(10, groups=data.placements())


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("hole_0-hole_1=0.05", "expected A:B=DISTANCE"),
        ("hole_0:hole_1=1_0", "expected A:B=DISTANCE"),
        ("hole_0:hole_1=-0.05", "must be positive"),
        ("hole_0:hole_1=0", "must be positive"),
    ],
)
def test_bad_distances_are_one_clear_error(text, message):
    with pytest.raises(DatasetError, match=message):
        parse_distance(text)


def test_bad_socket_files_name_the_file_row_and_column(tmp_path, panda):
    folder = tmp_path / "front"
    folder.mkdir()
    (folder / "hole_0.csv").write_text("0,0,0,0,0,0,0\n0,0,0,zero,0,0,0\n")
    with pytest.raises(
        DatasetError, match=r"hole_0.csv, row 2, column 4 \(panda_joint4\): 'zero' is not"
    ):
        read_sockets([folder], panda.joint_names)
    (folder / "hole_0.csv").write_text("0,0,0,0,0,0\n")
    with pytest.raises(DatasetError, match=r"row 1: 6 value\(s\), expected one per joint \(7\)"):
        read_sockets([folder], panda.joint_names)
    with pytest.raises(DatasetError, match="no socket file"):
        read_sockets(
            [tmp_path / "empty"] if (tmp_path / "empty").mkdir() is None else [], panda.joint_names
        )
    (folder / "hole_0.csv").write_text("0,0,0,0,0,0,0\n")
    with pytest.raises(DatasetError, match="no placement has both sockets"):
        read_sockets([folder], panda.joint_names, distances=["hole_0:hole_1=0.05"])


def test_a_csv_with_a_point_column_round_trips_and_mixes_with_tracker_rows(tmp_path, panda):
    data = read_sockets([_placement("panda_1", "front")], panda.joint_names)
    path = write_measurements(tmp_path / "sockets.csv", data)
    header = path.read_text().splitlines()[0].split(",")
    assert header == [*panda.joint_names, "point"]
    back = read_measurements(path, joint_names=panda.joint_names)
    np.testing.assert_array_equal(back.q, data.q)
    assert back.labels == {"point": data.labels["point"]}
    # tracker rows and socket rows in one file: empty x,y,z cells on the socket rows
    K = 1
    pts = np.full((data.n_samples, K, 3), np.nan)
    pts[:5] = 0.1
    labels = ("",) * 5 + data.labels["point"][5:]
    mixed = MeasurementSet(data.q, data.joint_names, pts, labels={"point": labels})
    path = write_measurements(tmp_path / "mixed.csv", mixed)
    again = read_measurements(path, joint_names=panda.joint_names)
    assert np.isnan(again.points[5:]).all() and np.all(again.points[:5] == 0.1)
    assert again.sensor_rows.tolist() == [True] * 5 + [False] * (data.n_samples - 5)
    bad = tmp_path / "bad.csv"
    bad.write_text("q1,x,y,z,point\n0.1,,,,\n")
    with pytest.raises(DatasetError, match=r"row 2, column 'x': empty cell"):
        read_measurements(bad)


def test_with_distances_matches_sockets_within_each_placement(panda):
    data = read_sockets(
        [_placement("panda_1", "front"), _placement("panda_1", "right")], panda.joint_names
    )
    both = with_distances(data, [("hole_0", "hole_1", 0.05)])
    assert len(both.distances) == 2
    one = with_distances(data, ["front/hole_0:front/hole_1=0.05"])
    assert one.distances == (("front/hole_0", "front/hole_1", 0.05),)


# --------------------------------------------------------------------------- MUKCa
def _held_out(result, robot: str, train: str) -> tuple[float, float, float]:
    """Mean held-out consistency, mean |distance error| and nominal consistency [m]."""
    cons, dist, nom = [], [], []
    for folder in sorted((MUKCA / robot).iterdir()):
        if folder.name == train:
            continue
        data = read_sockets([folder], result.model.joint_names, distances=["hole_0:hole_1=0.05"])
        err = result.evaluate(data)
        cons.append(err.consistency)
        dist.append(err.distance_error)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            nom.append(
                calibrate(
                    result.problem.model,
                    data,
                    options=SolverOptions(max_iter=0),
                    checks=CheckOptions(check_data=False),
                ).train_errors.consistency
            )
    return float(np.mean(cons)), float(np.mean(dist)), float(np.mean(nom))


def test_mukca_panda_2_trained_on_one_placement_predicts_the_eight_others(panda):
    train = read_sockets(
        [_placement("panda_2", "front_center")], panda.joint_names, distances=["hole_0:hole_1=0.05"]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(panda, train)
    assert res.success
    cons, dist, nominal = _held_out(res, "panda_2", "front_center")
    # the nominal model: 7.53 mm; the original authors' optimiser: 0.440 mm / 0.17 mm
    assert nominal == pytest.approx(7.53e-3, abs=0.02e-3)
    assert cons < 0.47e-3, cons
    assert dist < 0.2e-3, dist
    assert set(res.problem.gauge) == {"d1", "theta1"}


def test_mukca_cli_calibrates_sockets_and_evaluates_other_placements(tmp_path, capsys):
    out, result = tmp_path / "cal.urdf", tmp_path / "r.json"
    code = main([
        "calibrate", "--urdf", str(URDF), "--tip", "ball_link",
        "--sockets", str(_placement("panda_1", "front")),
        "--test-sockets", str(_placement("panda_1", "right")),
        "--distance", "hole_0:hole_1=0.050", "--out", str(out), "--result", str(result),
        "--quiet",
    ])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    payload = json.loads(result.read_text())
    assert set(payload["points"]) == {"front/hole_0", "front/hole_1"}
    assert payload["test"]["metrics"]["consistency"] < 0.5e-3
    assert "d1" in payload["gauge"]
    capsys.readouterr()
    code = main(["evaluate", "--result", str(result), "--sockets", str(_placement("panda_1", "right")),
                 "--distance", "hole_0:hole_1=0.050"])  # fmt: skip
    text = capsys.readouterr().out
    assert code == 0
    (line,) = [x for x in text.splitlines() if x.strip().startswith("consistency [mm]")]
    cons = float(line.split()[-1])  # the calibrated model's column
    assert cons == pytest.approx(payload["test"]["metrics"]["consistency"] * 1e3, abs=1e-4)
    assert "distance error" in text


def test_mukca_kfold_holds_out_placements(tmp_path, capsys):
    result = tmp_path / "r.json"
    code = main([
        "calibrate", "--urdf", str(URDF), "--tip", "ball_link",
        "--sockets", *[str(p) for p in sorted((MUKCA / "panda_1").iterdir())],
        "--distance", "hole_0:hole_1=0.050", "--kfold", "3", "--result", str(result), "--quiet",
        # the ball sits 0.09 mm off the last axis: link 6 is nearly free; the prior holds it
        "--prior", "0.002,0.002",
    ])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    cv = json.loads(result.read_text())["kfold"]
    assert cv["k"] == 3 and len(cv["folds"]) == 3
    tested = sorted(r for f in cv["folds"] for r in {t.split("/")[0] for t in f["test_placements"]})
    assert tested == ["back-high", "front", "right"]
    assert all(f["success"] for f in cv["folds"])
    assert cv["consistency"] < 1.5e-3


def test_a_loose_link_is_refused_with_the_prior_as_advice(tmp_path, capsys):
    """Without a prior, pooled panda_1 sockets move d6 by 0.13 m within about 3 sigma: the
    geometry alone (--model geometry) is refused, the refusal names the standard deviation
    and advises a prior, not a unit slip; by default the cross-validated choice takes the
    geometry with a prior (the geometry alone fails on its folds)."""
    result = tmp_path / "r.json"
    args = [
        "calibrate", "--urdf", str(URDF), "--tip", "ball_link",
        "--sockets", *[str(p) for p in sorted((MUKCA / "panda_1").iterdir())],
        "--distance", "hole_0:hole_1=0.050", "--result", str(result), "--quiet",
    ]  # fmt: skip
    assert main(args) == 0, capsys.readouterr().err
    sel = json.loads(result.read_text())["selection"]
    scores = {c["name"]: c["score"] for c in sel["candidates"]}
    assert sel["chosen"].startswith("geometry, prior") and scores["geometry"] is None
    assert scores[sel["chosen"]] < 0.5 * scores["offsets"]
    result.unlink()
    code = main([*args, "--model", "geometry"])
    err = capsys.readouterr().err
    assert code == 4 and not result.exists()
    assert "d6 moved by 0.13" in err and "(0 -> -0.13" in err
    assert re.search(r"with a standard deviation of 0\.0\d+ m\. The data hardly determine it", err)
    assert "--prior 0.002,0.002" in err
    assert "times too large" not in err and "times too small" not in err  # not a unit slip

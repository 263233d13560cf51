"""The dataset database: dataset.json format, ``kalibrot-pin datasets``, ``calibrate --dataset``."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import FIGAROH as FIG
from conftest import KALIBROT as KAL

from kalibrot_pin.cli import main
from kalibrot_pin.data.datasets import (
    DATASET_FORMAT,
    dataset_from_dict,
    exclude_rows,
    find_datasets,
    generate_paper_datasets,
    load_dataset,
    read_dataset,
)
from kalibrot_pin.data.model_file import read_dh_model
from kalibrot_pin.exceptions import DatasetError, OutputError


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def paper(tmp_path_factory: pytest.TempPathFactory) -> Path:
    top = tmp_path_factory.mktemp("paper sets")
    generate_paper_datasets(top, ("3r", "stanford"))
    return top


# --------------------------------------------------------------------------- generation
def test_generate_writes_valid_datasets(paper: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert [p.name for p in find_datasets(paper)] == ["paper-3r", "paper-stanford"]
    code, out, _ = run(capsys, "datasets", paper)
    assert code == 0
    assert out.count("ok ") == 2 and "357 samples" in out and "3213 samples" in out
    info = read_dataset(paper / "paper-3r")
    assert info.components == ("x", "y", "qz", "qw") and info.measurement_frame == "identity"
    ds = load_dataset(info)
    assert ds.train.has_orientation and ds.train.n_markers == 1


def test_generated_3r_is_recovered(
    paper: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    res, out = tmp_path / "r.json", tmp_path / "cal.json"
    code, _, _ = run(
        capsys,
        "calibrate",
        "--dataset",
        paper / "paper-3r",
        "--result",
        res,
        "--out",
        out,
        "--quiet",
    )
    assert code == 0
    payload = json.loads(res.read_text(encoding="utf-8"))
    assert payload["solver"] == "qp"  # from dataset.json
    true = read_dh_model(paper / "paper-3r" / "true.json").model
    cal = read_dh_model(out).model
    np.testing.assert_allclose(cal.params[:, 1:3], true.params[:, 1:3], atol=1e-6)
    np.testing.assert_allclose(cal.params[:, [0, 3]], 0.0, atol=0.0)  # not estimated


def test_generate_cli_refuses_existing(paper: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = (paper / "paper-3r" / "measurements.csv").read_bytes()
    code, _, err = run(capsys, "datasets", "--generate", "paper-3r", paper)
    assert code == 2 and "--force" in err and "Traceback" not in err
    assert (paper / "paper-3r" / "measurements.csv").read_bytes() == before
    code, _, err = run(capsys, "datasets", "--generate", "paper-3r", paper, "--force")
    assert code == 0, err  # the same files again (same seed), all four replaced
    assert (paper / "paper-3r" / "measurements.csv").read_bytes() == before
    assert not [p.name for p in (paper / "paper-3r").iterdir() if p.name.startswith(".")]
    code, _, err = run(capsys, "datasets", "--generate", "paper-9r", paper)
    assert code == 2 and "paper-9r" in err


def test_generate_kuka_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "datasets", "--generate", "paper-kuka", tmp_path / "new")
    assert code == 0 and "paper-kuka" in out
    ds = load_dataset(tmp_path / "new" / "paper-kuka")
    assert ds.train.n_samples == 51 * 127 and ds.model.n_joints == 7
    with pytest.raises(OutputError, match="does not exist"):
        generate_paper_datasets(tmp_path / "a" / "b", ("3r",))


@pytest.mark.kalibrot_data("the paper simulator against Kalibrot's files")
def test_paper_sets_match_the_kalibrot_files(paper: Path) -> None:
    """Our simulator + the paper's trajectories give the Kalibrot noise-free 3R file."""
    from kalibrot_pin.data.csv import read_kalibrot_pair

    ref = read_kalibrot_pair(KAL / "Q_3r_2.csv", KAL / "P_m_3r_2.csv")
    ours = load_dataset(paper / "paper-3r").train
    np.testing.assert_allclose(ours.q, ref.q, atol=1e-9)
    np.testing.assert_allclose(ours.points, ref.points, atol=1e-9)


# --------------------------------------------------------------------------- format errors
def _minimal(folder: Path) -> dict:
    (folder / "m.csv").write_text("q1,x,y,z\n0,1,0,0\n1,0.5,0.8,0\n0.5,0.9,0.5,0\n", "utf-8")
    (folder / "model.json").write_text(
        json.dumps(
            {
                "format": "kalibrot-pin/dh-model@1",
                "joints": [
                    {"name": "q1", "type": "revolute", "d": 0, "theta": 0, "a": 1, "alpha": 0}
                ],
            }
        ),
        "utf-8",
    )
    return {
        "format": DATASET_FORMAT,
        "robot": {"dh": "model.json"},
        "measurements": {"train": "m.csv"},
    }


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda d: d.update(format="other@1"), "format"),
        (lambda d: d.update(colour="red"), "colour"),
        (lambda d: d["robot"].update(urdf="r.urdf"), "exactly one"),
        (lambda d: d["measurements"].update(train="/etc/passwd"), "relative"),
        (lambda d: d["measurements"].update(train="../m.csv"), "relative"),
        (lambda d: d["measurements"].update(train="none.csv"), "none.csv"),
        (lambda d: d["measurements"].update(length_unit="inch"), "length_unit"),
        (lambda d: d["measurements"].update(markers=[0]), "markers"),
        (lambda d: d["measurements"].update(exclude_rows=[2, 2]), "repeated"),
        (lambda d: d.update(calibration={"solver": "lm"}), "solver"),
        (lambda d: d["measurements"].pop("train"), "train"),
        (lambda d: d.update(description=3), "'description' must be a string"),
        (
            lambda d: d.update(robot={"urdf": "model.json"}),
            r"'robot.tip' \(the tip frame\) is required",
        ),
        (lambda d: d["robot"].update(package_dirs="meshes"), "'robot.package_dirs' must be a list"),
        (
            lambda d: d["robot"].update(package_dirs=["../meshes"]),
            r"'robot.package_dirs\[0\]'.*relative",
        ),
        (lambda d: d["robot"].update(tip=""), "'robot.tip' must be a non-empty string"),
        (
            lambda d: d["measurements"].update(markers=[]),
            "'measurements.markers' must not be empty",
        ),
        (
            lambda d: d["measurements"].update(quaternion_tolerance=1),
            r"quaternion_tolerance' must be in \(0, 1\)",
        ),
        (
            lambda d: d["measurements"].update(quaternion_tolerance=True),
            r"quaternion_tolerance' must be in \(0, 1\)",
        ),
        (
            lambda d: d["measurements"].update(train={"joints": "m.csv"}),
            "needs 'joints' and 'poses'",
        ),
        (
            lambda d: d.update(calibration={"components": []}),
            "'calibration.components' must be a list of names",
        ),
        (
            lambda d: d.update(calibration={"markers": "glued"}),
            "'calibration.markers' must be one of",
        ),
        (lambda d: d.update(calibration=[]), "'calibration' must be a JSON object, got list"),
    ],
)
def test_bad_dataset_json(tmp_path: Path, change, match: str) -> None:
    d = _minimal(tmp_path)
    change(d)
    with pytest.raises(DatasetError, match=match):
        dataset_from_dict(d, tmp_path)


def test_every_entry_is_read_and_the_rest_kept_as_metadata(tmp_path: Path) -> None:
    d = _minimal(tmp_path)
    (tmp_path / "P.csv").write_text("x,y,z,qx,qy,qz,qw\n", "utf-8")
    d.update(description="three rows", licence="CC0-1.0", notes="n", sensor={"kind": "laser"})
    d["robot"] = {"example_robot_data": "ur5", "tip": "tool0", "base": "base_link"}
    d["measurements"].update(
        train={"joints": "m.csv", "poses": "P.csv"},
        test="m.csv",
        angle_unit="deg",
        orientation="ignore",
        markers=[2, 1],
        exclude_rows=[3],
        quaternion_tolerance=0.25,
    )
    d["calibration"] = {"components": ["x", "y"], "solver": "qp", "markers": "tool"}
    info = dataset_from_dict(d, tmp_path)
    assert (info.robot, info.urdf, info.dh, info.tip, info.base) == (
        "ur5",
        None,
        None,
        "tool0",
        "base_link",
    )
    assert info.train.files == (tmp_path / "m.csv", tmp_path / "P.csv")
    assert info.test.files == (tmp_path / "m.csv",)
    assert (info.angle_unit, info.orientation, info.markers, info.exclude_rows) == (
        "deg",
        "ignore",
        (2, 1),
        (3,),
    )
    assert info.quaternion_tolerance == 0.25 and info.name == tmp_path.name
    assert (info.components, info.solver, info.marker_mode, info.orientation_residual) == (
        ("x", "y"),
        "qp",
        "tool",
        "log",
    )
    assert info.metadata == {"licence": "CC0-1.0", "notes": "n", "sensor": {"kind": "laser"}}
    assert info.licence == "CC0-1.0" and info.description == "three rows"


def test_excluding_every_row_is_an_error(tmp_path: Path) -> None:
    data = load_dataset(dataset_from_dict(_minimal(tmp_path), tmp_path)).train
    assert exclude_rows(data, [3], "m.csv").rows.tolist() == [2, 4]
    with pytest.raises(DatasetError, match="m.csv: every configuration is excluded"):
        exclude_rows(data, data.rows.tolist(), "m.csv")
    with pytest.raises(DatasetError, match=r"m.csv: line\(s\) \[9\] hold no configuration"):
        exclude_rows(data, [9], "m.csv")


def test_bad_files_and_cli_listing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good, bad = tmp_path / "good", tmp_path / "bad"
    good.mkdir(), bad.mkdir()
    (good / "dataset.json").write_text(json.dumps(_minimal(good)), "utf-8")
    d = _minimal(bad)
    d["measurements"]["exclude_rows"] = [99]
    (bad / "dataset.json").write_text(json.dumps(d), "utf-8")
    code, out, err = run(capsys, "datasets", tmp_path)
    assert code == 2
    assert "ok good" in out and "INVALID" in out and "99" in out
    assert "1 of 2 dataset(s) are invalid" in err
    (bad / "dataset.json").write_text("{\n  oops", "utf-8")
    with pytest.raises(DatasetError, match="line 2"):
        read_dataset(bad)
    with pytest.raises(DatasetError, match="no dataset.json"):
        read_dataset(tmp_path)
    code, _, err = run(capsys, "datasets", tmp_path / "missing")
    assert code == 2 and "missing" in err


def test_calibrate_dataset_conflicts(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "dataset.json").write_text(json.dumps(_minimal(tmp_path)), "utf-8")
    res = tmp_path / "r.json"
    code, _, err = run(
        capsys, "calibrate", "--dataset", tmp_path, "--robot", "ur5", "--result", res
    )
    assert code == 2 and "--robot" in err and not res.exists()
    code, _, err = run(
        capsys, "calibrate", "--dataset", tmp_path, "--length-unit", "mm", "--result", res
    )
    assert code == 2 and "--length-unit" in err and not res.exists()
    code, _, err = run(capsys, "calibrate", "--dataset", tmp_path, "--result", tmp_path / "m.csv")
    assert code == 2 and "input" in err


# --------------------------------------------------------------------------- the real datasets
def _link(folder: Path, *names: str) -> None:
    # copies: a symbolic link to a file outside the dataset folder is refused
    folder.mkdir()
    for n in names:
        shutil.copyfile(FIG / n, folder / n)


@pytest.fixture
def figaroh(tmp_path: Path) -> Path:
    """The FIGAROH-plus files described as datasets (copies of tests/data: a link out of the
    dataset folder is refused)."""
    common = {
        "format": DATASET_FORMAT,
        "licence": "Apache-2.0",
        "source": {
            "url": "https://github.com/thanhndv212/figaroh-plus",
            "commit": "c3b5172849b744984b7181fd9d517c83fb4242e1",
        },
    }
    _link(tmp_path / "ur10e", "calibration.csv", "robot.urdf")
    ur10 = {
        **common,
        "name": "figaroh-ur10e-camera",
        "robot": {"urdf": "robot.urdf", "tip": "wrist_3_link"},
        "measurements": {"train": "calibration.csv"},
        "sensor": {"type": "wrist camera + checkerboard", "measures": "6-D pose"},
        "frames": {
            "measurement_frame": "board-derived world, within 8 cm / 1.8 deg of the URDF world",
            "tracked_frame": "camera_color_optical_frame (x1..phiz1, Pinocchio rpy)",
        },
        "initial_guess": {
            "markers": [{"xyz": [0.0, -0.118, -0.011], "rpy": [-0.5668, -0.0005, 0.0084]}]
        },
    }
    _link(tmp_path / "tiago", "qualysis_base_hand_calibration.csv")
    tiago = {
        **common,
        "name": "figaroh-tiago-mocap",
        "robot": {"example_robot_data": "tiago", "tip": "wrist_ft_tool_link"},
        "measurements": {"train": "qualysis_base_hand_calibration.csv", "markers": [1]},
        "sensor": {"type": "Qualisys motion capture", "measures": "marker positions"},
        "notes": "x4..z4 repeat marker 3; line 11 (row index 9) is a 66 mm outlier",
    }
    _link(tmp_path / "talos", "talos_left_arm_02_10_contact.csv")
    talos = {
        **common,
        "name": "figaroh-talos-left-arm",
        "robot": {
            "example_robot_data": "talos",
            "tip": "gripper_left_base_link",
            "base": "base_link",
        },
        "measurements": {"train": "talos_left_arm_02_10_contact.csv"},
        "calibration": {"solver": "qp"},
    }
    for name, meta in (("ur10e", ur10), ("tiago", tiago), ("talos", talos)):
        (tmp_path / name / "dataset.json").write_text(json.dumps(meta, indent=1), "utf-8")
    return tmp_path


def test_real_datasets_are_listed(figaroh: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "datasets", figaroh, "--json")
    assert code == 0
    listing = {r["name"]: r for r in json.loads(out)}
    assert listing["figaroh-ur10e-camera"]["train"]["orientation"] is True
    assert listing["figaroh-tiago-mocap"]["train"]["markers"] == 1
    assert listing["figaroh-talos-left-arm"]["train"]["samples"] == 61
    assert listing["figaroh-talos-left-arm"]["base"] == "base_link"
    assert any("'t'" in w for w in listing["figaroh-talos-left-arm"]["warnings"])
    assert all(r["licence"] == "Apache-2.0" for r in listing.values())


def test_real_dataset_calibrates(
    figaroh: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    res = tmp_path / "tiago.json"
    code, _, _ = run(
        capsys,
        "calibrate",
        "--dataset",
        figaroh / "tiago",
        "--estimate",
        "frame,markers",
        "--result",
        res,
        "--quiet",
    )
    assert code == 0
    payload = json.loads(res.read_text(encoding="utf-8"))
    assert payload["outliers"][0]["row"] == 11
    code, _, _ = run(
        capsys,
        "calibrate",
        "--dataset",
        figaroh / "tiago",
        "--estimate",
        "frame,markers",
        "--exclude-rows",
        "11",
        "--result",
        res,
        "--force",
        "--quiet",
    )
    assert code == 0
    payload = json.loads(res.read_text(encoding="utf-8"))
    assert payload["train"]["n_samples"] == 34
    assert payload["train"]["position_rms"] == pytest.approx(4.09e-3, abs=0.05e-3)


# --------------------------------------------------------------------------- issue 12
SECRET = "root:x:0:0:secret-first-line\n"


@pytest.mark.parametrize("key", ["train", "dh"])
def test_a_symlink_out_of_the_folder_is_refused_unread(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], key: str
) -> None:
    folder, outside = tmp_path / "ds", tmp_path / "private"
    folder.mkdir(), outside.mkdir()
    d = _minimal(folder)
    (outside / "secret.txt").write_text(SECRET, "utf-8")
    name = "m.csv" if key == "train" else "model.json"
    (folder / name).unlink()
    (folder / name).symlink_to(outside / "secret.txt")
    (folder / "dataset.json").write_text(json.dumps(d), "utf-8")
    label = "measurements.train" if key == "train" else "robot.dh"
    with pytest.raises(DatasetError) as info:
        read_dataset(folder)
    msg = str(info.value)
    assert f"'{label}': {folder / name} resolves to {outside.resolve() / 'secret.txt'}" in msg
    assert f"outside the dataset folder {folder.resolve()}" in msg
    assert "root:x" not in msg and "secret-first-line" not in msg  # the file was not read
    res = tmp_path / "r.json"
    code, out, err = run(capsys, "calibrate", "--dataset", folder, "--result", res)
    assert code == 2 and "outside the dataset folder" in err and not res.exists()
    assert len(err.strip().splitlines()) == 1 and "root:x" not in out + err
    code, out, err = run(capsys, "datasets", folder)
    assert code == 2 and "outside the dataset folder" in out and "root:x" not in out + err


def test_a_symlink_inside_the_folder_is_followed(tmp_path: Path) -> None:
    d = _minimal(tmp_path)
    (tmp_path / "data").mkdir()
    (tmp_path / "m.csv").rename(tmp_path / "data" / "real.csv")
    (tmp_path / "m.csv").symlink_to(tmp_path / "data" / "real.csv")
    assert load_dataset(dataset_from_dict(d, tmp_path)).train.n_samples == 3


def test_a_hand_built_info_cannot_point_outside(tmp_path: Path) -> None:
    import dataclasses

    from kalibrot_pin.data.datasets import MeasurementFile

    folder = tmp_path / "ds"
    folder.mkdir()
    info = dataset_from_dict(_minimal(folder), folder)
    (tmp_path / "other.csv").write_text(SECRET, "utf-8")
    bad = dataclasses.replace(info, train=MeasurementFile(tmp_path / "other.csv"))
    with pytest.raises(DatasetError, match=r"'measurements.train': .* outside the dataset folder"):
        load_dataset(bad)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('{"format": "x", "format": "y"}', r"duplicate key 'format' in one JSON object"),
        ("[" * 100_000 + "]" * 100_000, r"JSON nested more than 64 levels deep at line 1, col"),
        ('{"format": ' + "9" * 5000 + "}", r"integer literal 9+\.\.\. has 5000 digits"),
        ('{"format": NaN}', r"line 1, column 12: NaN is not valid JSON"),
    ],
    ids=["duplicate", "deep", "huge-int", "nan"],
)
def test_hostile_dataset_json_is_one_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, match: str
) -> None:
    _minimal(tmp_path)
    (tmp_path / "dataset.json").write_text(text, "utf-8")
    with pytest.raises(DatasetError, match=rf"^{re.escape(str(tmp_path))}/dataset.json: .*{match}"):
        read_dataset(tmp_path)
    res = tmp_path / "r.json"
    code, _, err = run(capsys, "calibrate", "--dataset", tmp_path, "--result", res)
    assert code == 2 and not res.exists() and "Traceback" not in err
    assert err.startswith(f"kalibrot-pin: error: {tmp_path / 'dataset.json'}: ")
    assert len(err.strip().splitlines()) == 1

"""The ``kalibrot-pin`` command line through ``main([...])``: success paths and bad input.

Every bad input must give exit code 2, ONE line ``kalibrot-pin: error: ...`` on stderr, no
traceback, and no output file.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from planning_oracle import predicted_errors, working_volume

from kalibrot_pin.analysis import DEFAULT_MARKER
from kalibrot_pin.cli import main
from kalibrot_pin.data import (
    MeasurementSet,
    perturb_model,
    random_configurations,
    simulate_measurements,
)
from kalibrot_pin.data.csv import read_measurements, write_measurements
from kalibrot_pin.solvers import CheckOptions
from kalibrot_pin.urdf import load_robot_chain

REPO = Path(__file__).resolve().parents[1]
PLANAR = REPO / "urdf" / "planar_3r.urdf"
COMMANDS = ("calibrate", "evaluate", "dh", "simulate", "plan", "view", "datasets", "demo")


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_error(result: tuple[int, str, str], *fragments: str) -> None:
    code, _, err = result
    assert code == 2
    assert "Traceback" not in err
    lines = [s for s in err.splitlines() if s.startswith("kalibrot-pin: error:")]
    assert len(lines) == 1, err
    for f in fragments:
        assert f in lines[0], lines[0]


@pytest.fixture(scope="module")
def ur5_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("ur5 data ü")  # a space and a non-ASCII character
    rng = np.random.default_rng(0)
    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, rng=rng)
    data = simulate_measurements(
        true,
        random_configurations(chain.model, 80, rng),
        markers=[np.array([0.0, 0.01, 0.1])],
        noise_position=5e-5,
        rng=rng,
    )
    return write_measurements(folder / "train données.csv", data)


# --------------------------------------------------------------------------- success paths
@pytest.mark.parametrize("command", COMMANDS)
def test_help_everywhere(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, command, "--help")
    assert code == 0
    assert f"kalibrot-pin {command}" in out


def test_no_command_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys)
    assert code == 0 and "calibrate" in out and "datasets" in out


def test_calibrate_evaluate_with_spaces_and_unicode(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "sortie ñ é"
    folder.mkdir()
    out, res = folder / "calibré.urdf", folder / "résultat.json"
    code, stdout, _ = run(
        capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, "--out", out, "--result", res
    )
    assert code == 0 and out.is_file() and res.is_file()
    assert "wrote" in stdout
    payload = json.loads(res.read_text(encoding="utf-8"))
    train_rms = payload["train"]["position_rms"]
    assert train_rms < 1.3 * np.sqrt(3) * 5e-5
    code, stdout, _ = run(
        capsys,
        "evaluate",
        "--urdf",
        out,
        "--tip",
        "tool0",
        "--base",
        "base_link",
        "--result",
        res,
        "--data",
        ur5_csv,
        "--json",
    )
    assert code == 0
    assert json.loads(stdout)["calibrated"]["position_rms"] == pytest.approx(train_rms, rel=1e-6)


def test_dh_json_round_trip(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "dh", "--urdf", PLANAR, "--tip", "tool", "--json")
    assert code == 0
    model_file = tmp_path / "m.json"
    model_file.write_text(out, encoding="utf-8")
    code, table, _ = run(capsys, "dh", "--dh", model_file)
    assert code == 0 and "3 joints" in table


def test_simulate_then_calibrate_dh_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run(capsys, "dh", "--urdf", PLANAR, "--tip", "tool", "--json")
    model_file = tmp_path / "planar.json"
    model_file.write_text(out, encoding="utf-8")
    csv = tmp_path / "sim.csv"
    code, _, _ = run(
        capsys, "simulate", "--dh", model_file, "--out", csv, "--perturb", "--samples", 60
    )
    assert code == 0 and csv.is_file()
    out_model, res = tmp_path / "cal.json", tmp_path / "res.json"
    code, _, _ = run(
        capsys,
        "calibrate",
        "--dh",
        model_file,
        "--data",
        csv,
        "--components",
        "x,y",
        "--measurement-frame",
        "identity",
        "--markers",
        "tool",
        "--out",
        out_model,
        "--result",
        res,
        "--quiet",
    )
    assert code == 0
    payload = json.loads(res.read_text(encoding="utf-8"))
    mse = payload["train"]["mse"]  # noise 5e-5 m per axis; z is not in the cost
    assert mse["x"] < (1.5 * 5e-5) ** 2 and mse["y"] < (1.5 * 5e-5) ** 2
    assert mse["z"] > 10 * mse["x"]
    assert json.loads(out_model.read_text(encoding="utf-8"))["format"].startswith("kalibrot-pin/dh")


def test_kfold_and_marker_selection(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    res = tmp_path / "r.json"
    code, out, _ = run(
        capsys,
        "calibrate",
        "--robot",
        "ur5",
        "--data",
        ur5_csv,
        "--use-markers",
        "1",
        "--exclude-rows",
        "2,3",
        "--kfold",
        "4",
        "--result",
        res,
    )
    assert code == 0 and "4-fold held-out" in out
    payload = json.loads(res.read_text(encoding="utf-8"))
    cv = payload["kfold"]
    assert cv["k"] == 4 and len(cv["folds"]) == 4
    held = sorted(r for f in cv["folds"] for r in f["test_rows"])
    assert held == list(range(4, 82))  # lines 2, 3 excluded; every other row held out once
    assert payload["train"]["n_samples"] == 78
    assert cv["position_rms"] > payload["train"]["position_rms"]


def test_duplicate_markers_warn(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(1)
    chain = load_robot_chain("ur5")
    m = np.array([0.0, 0.0, 0.1])
    data = simulate_measurements(
        chain.model, random_configurations(chain.model, 30, rng), markers=[m, m + 0.05, m + 0.05]
    )
    csv = write_measurements(tmp_path / "dup.csv", data)
    code, _, err = run(
        capsys, "calibrate", "--robot", "ur5", "--data", csv, "--result", tmp_path / "r.json"
    )
    assert code == 0
    assert "kalibrot-pin: warning:" in err and "markers 2 = 3" in err


def test_broken_pipe_is_quiet() -> None:
    cmd = f"'{sys.executable}' -m kalibrot_pin dh --robot panda | head -n 1"
    proc = subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=60)
    assert proc.stdout.count("\n") == 1
    assert proc.stderr == ""


# --------------------------------------------------------------------------- bad input
def test_missing_files(ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o.urdf"
    assert_error(
        run(
            capsys,
            "calibrate",
            "--urdf",
            tmp_path / "nope.urdf",
            "--tip",
            "t",
            "--data",
            ur5_csv,
            "--out",
            out,
        ),
        "nope.urdf",
    )
    assert_error(
        run(capsys, "calibrate", "--robot", "ur5", "--data", tmp_path / "none.csv", "--out", out),
        "none.csv",
    )
    assert_error(run(capsys, "dh", "--dh", tmp_path / "m.json"), "m.json")
    assert not out.exists()


def test_unknown_names(ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, res = tmp_path / "o.urdf", tmp_path / "r.json"
    base = ["--data", ur5_csv, "--out", out, "--result", res]
    assert_error(run(capsys, "calibrate", "--robot", "ur5", "--tip", "nose", *base), "nose")
    assert_error(run(capsys, "calibrate", "--robot", "ur55", *base), "ur55")
    assert_error(
        run(capsys, "calibrate", "--robot", "ur5", "--estimate", "d1,zeta9", *base), "zeta9"
    )
    assert_error(run(capsys, "calibrate", "--robot", "ur5", "--fix", "bogus", *base), "bogus")
    assert_error(run(capsys, "dh", "--urdf", PLANAR, "--tip", "tool", "--base", "moon"), "moon")
    assert not out.exists() and not res.exists()


def test_tip_not_below_base(capsys: pytest.CaptureFixture[str]) -> None:
    assert_error(
        run(capsys, "dh", "--robot", "ur5", "--tip", "base_link", "--base", "wrist_3_link"),
        "wrist_3_link",
    )


def test_non_serial_chain(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = PLANAR.read_text(encoding="utf-8")
    # link_2 gets a second parent: not a tree
    extra = (
        '<joint name="loop" type="fixed"><parent link="link_1"/><child link="link_2"/>'
        "</joint></robot>"
    )
    bad = tmp_path / "loop.urdf"
    bad.write_text(text.replace("</robot>", extra), encoding="utf-8")
    assert_error(run(capsys, "dh", "--urdf", bad, "--tip", "tool"), "link_2")
    mimic = tmp_path / "mimic.urdf"
    mimic.write_text(
        text.replace(
            '<joint name="joint_3" type="revolute">',
            '<joint name="joint_3" type="revolute"><mimic joint="joint_2"/>',
        ),
        encoding="utf-8",
    )
    assert_error(run(capsys, "dh", "--urdf", mimic, "--tip", "tool"), "mimic")


def test_csv_joints_do_not_match(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    res = tmp_path / "r.json"
    assert_error(
        run(capsys, "calibrate", "--robot", "panda", "--data", ur5_csv, "--result", res),
        "panda_joint1",
    )
    assert not res.exists()


def test_output_is_an_input(ur5_csv: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = ur5_csv.read_bytes()
    for option in ("--out", "--result"):
        assert_error(
            run(
                capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, option, ur5_csv, "--force"
            ),
            "input",
        )
    assert ur5_csv.read_bytes() == before


def test_existing_output_needs_force(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, res = tmp_path / "o.urdf", tmp_path / "r.json"
    out.write_text("keep", encoding="utf-8")
    assert_error(
        run(
            capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, "--out", out, "--result", res
        ),
        "--force",
    )
    assert out.read_text(encoding="utf-8") == "keep" and not res.exists()
    assert_error(
        run(
            capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, "--out", res, "--result", res
        ),
        "different",
    )


def test_bad_output_directory(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "no such dir" / "r.json"
    assert_error(
        run(capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, "--result", missing),
        "does not exist",
    )
    assert not missing.parent.exists()
    if os.geteuid() == 0:
        return  # root can write anywhere
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        code, _, err = run(
            capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, "--result", locked / "r.json"
        )
        assert_error((code, "", err))
        assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o755)


@pytest.mark.parametrize(
    ("option", "value", "fragment"),
    [
        ("--damping", "abc", "--damping"),
        ("--damping", "nan", "--damping"),
        ("--max-iter", "0", "--max-iter"),
        ("--max-iter", "1.5", "--max-iter"),
        ("--kfold", "1", "--kfold"),
        ("--kfold", "500", "--kfold"),
        ("--test-fraction", "1.5", "--test-fraction"),
        ("--loss-scale", "-1", "--loss-scale"),
        ("--use-markers", "0", "--use-markers"),
        ("--use-markers", "2", "marker"),
        ("--exclude-rows", "x", "--exclude-rows"),
        ("--exclude-rows", "1", "line"),
        ("--solver", "magic", "--solver"),
        ("--weights", "x=1,y", "--weights: expected component=weight"),
        ("--weights", "x=-1", "--weights: expected component=weight"),
        ("--weights", "x=1,x=2", "given twice"),
        ("--weights", "x=1,w=1", "unknown component"),
    ],
)
def test_bad_numbers_and_choices(
    option: str,
    value: str,
    fragment: str,
    ur5_csv: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    res = tmp_path / "r.json"
    assert_error(
        run(
            capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, "--result", res, option, value
        ),
        fragment,
    )
    assert not res.exists()


@pytest.mark.parametrize(
    ("option", "value"), [("--frame", "1,2,3"), ("--marker", "a,b,c"), ("--samples", "many")]
)
def test_simulate_bad_options(
    option: str, value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s.csv"
    assert_error(run(capsys, "simulate", "--robot", "ur5", "--out", out, option, value), option)
    assert not out.exists()


def test_nothing_to_write_and_no_robot(ur5_csv: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert_error(run(capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv), "nothing to write")
    assert_error(run(capsys, "calibrate", "--data", ur5_csv, "--result", "x.json"), "--urdf")
    assert not Path("x.json").exists()


def test_evaluate_bad_result_file(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json", encoding="utf-8")
    assert_error(
        run(capsys, "evaluate", "--robot", "ur5", "--result", bad, "--data", ur5_csv), "bad.json"
    )
    bad.write_text(json.dumps({"format": "other"}), encoding="utf-8")
    assert_error(
        run(capsys, "evaluate", "--robot", "ur5", "--result", bad, "--data", ur5_csv), "result@1"
    )


# ---------------------------------------------- evaluate trusts nothing (issue 12, item 2)
@pytest.fixture(scope="module")
def ur5_result(ur5_csv: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A UR5 calibration through the CLI: metres, and the same data in millimetres."""
    folder = tmp_path_factory.mktemp("ur5 result")
    data = read_measurements(ur5_csv)
    mm_csv = write_measurements(folder / "train_mm.csv", data, length_unit="mm")
    rng = np.random.default_rng(3)
    with_rot = simulate_measurements(
        load_robot_chain("ur5").model,
        random_configurations(load_robot_chain("ur5").model, 30, rng),
        orientation=True,
    )
    ori_csv = write_measurements(folder / "orientations.csv", with_rot)
    paths = {"csv": ur5_csv, "mm_csv": mm_csv, "ori_csv": ori_csv}
    for tag, csv, unit in (("", ur5_csv, "m"), ("_mm", mm_csv, "mm")):
        out, res = folder / f"cal{tag}.urdf", folder / f"R{tag}.json"
        args = ["calibrate", "--robot", "ur5", "--data", csv, "--length-unit", unit]
        assert main([str(a) for a in [*args, "--out", out, "--result", res, "--quiet"]]) == 0
        paths[f"urdf{tag}"], paths[f"result{tag}"] = out, res
    return paths


def _rms(capsys: pytest.CaptureFixture[str], *args: object) -> float:
    code, out, err = run(capsys, "evaluate", *args, "--json")
    assert code == 0, err
    return float(json.loads(out)["calibrated"]["position_rms"])


def test_evaluate_takes_tip_units_and_robot_from_result(
    ur5_result: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """Millimetres without --length-unit (1408978 mm before), no --tip, no robot option."""
    r = ur5_result
    train = json.loads(r["result_mm"].read_text(encoding="utf-8"))["train"]["position_rms"]
    assert train < 1.3 * np.sqrt(3) * 5e-5
    assert _rms(capsys, "--result", r["result_mm"], "--data", r["mm_csv"]) == pytest.approx(
        train, rel=1e-9
    )
    assert _rms(capsys, "--urdf", r["urdf_mm"], "--result", r["result_mm"], "--data",
                r["mm_csv"]) == pytest.approx(train, rel=1e-9)  # fmt: skip
    # --robot ur5 is the robot RESULT.json was calibrated from: it names the nominal model,
    # the calibrated figure stays RESULT.json's (tests/test_evaluate_compare.py: the nominal's)
    assert _rms(capsys, "--robot", "ur5", "--result", r["result_mm"], "--data",
                r["mm_csv"]) == pytest.approx(train, rel=1e-9)  # fmt: skip
    payload = json.loads(r["result_mm"].read_text(encoding="utf-8"))
    assert payload["units"]["input_length_unit"] == "mm"
    assert payload["units"]["input_angle_unit"] == "rad"


@pytest.mark.parametrize(
    "args, fragments",
    [
        (  # millimetres read as metres (the data checks of calibrate)
            ["--result", "{result}", "--data", "{mm_csv}"],
            ["train_mm.csv: positions look like millimetres read as metres"],
        ),
        (  # w-first quaternions (144.7 deg before)
            ["--result", "{result}", "--data", "{wfirst}"],
            ["look like (w, x, y, z) given as (x, y, z, w)"],
        ),
        (  # a wrong --tip (106 mm before)
            [
                "--urdf",
                "{urdf}",
                "--tip",
                "wrist_3_link",
                "--result",
                "{result}",
                "--data",
                "{csv}",
            ],
            ["--tip wrist_3_link disagrees with", "robot.tip is 'tool0'", "mm and 90 deg off"],
        ),
        (
            ["--result", "{result_mm}", "--data", "{mm_csv}", "--length-unit", "m"],
            ["--length-unit m disagrees with", "units.input_length_unit is 'mm'"],
        ),
        (
            ["--robot", "panda", "--result", "{result}", "--data", "{csv}"],
            ["--robot panda disagrees with", "robot.source is 'robot:ur5'"],
        ),
        (  # the true robot's URDF: neither RESULT.json's nominal robot nor its calibrated one
            ["--urdf", "{true}", "--result", "{result}", "--data", "{csv}"],
            [
                "is neither the calibrated model of",
                "nor its nominal robot (robot.source 'robot:ur5')",
                "from the nominal model's",
            ],
        ),
        (
            [
                "--urdf",
                "{urdf}",
                "--convention",
                "modified",
                "--result",
                "{result}",
                "--data",
                "{csv}",
            ],  # fmt: skip
            ["--convention modified disagrees with", "model.convention is 'standard'"],
        ),
        (
            ["--result", "{result}", "--data", "{csv}", "--base", "shoulder_link"],
            ["--base shoulder_link disagrees with", "robot.base_link is 'base_link'"],
        ),
    ],
    ids=["mm", "w-first", "tip", "unit", "robot", "other-urdf", "convention", "base"],
)
def test_evaluate_refuses_wrong_data_and_disagreeing_options(
    args: list[str],
    fragments: list[str],
    ur5_result: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    text = ur5_result["ori_csv"].read_text(encoding="utf-8").splitlines()
    header = text[0].split(",")
    order = [header.index(c) for c in ("qw", "qx", "qy", "qz")]
    cols = [header.index(c) for c in ("qx", "qy", "qz", "qw")]
    rows = []
    for line in text[1:]:
        cells = line.split(",")
        values = [cells[i] for i in order]
        for i, v in zip(cols, values, strict=True):
            cells[i] = v
        rows.append(",".join(cells))
    wfirst = tmp_path / "wfirst.csv"
    wfirst.write_text("\n".join([text[0], *rows]) + "\n", encoding="utf-8")
    true = tmp_path / "true.urdf"  # the nominal UR5 with the elbow's origin 5 mm off
    text = load_robot_chain("ur5").urdf_path.read_text(encoding="utf-8")
    elbow = '<origin rpy="0.0 0.0 0.0" xyz="0.0 -0.1197 0.425"/>'
    assert text.count(elbow) == 1
    true.write_text(text.replace(elbow, elbow.replace("0.425", "0.430")), encoding="utf-8")
    names = {k: str(v) for k, v in ur5_result.items()}
    argv = [a.format(wfirst=wfirst, true=true, **names) for a in args]
    assert_error(run(capsys, "evaluate", *argv), *fragments)


def _edit(payload: dict, key: str, value: object) -> None:
    """Set ``payload[key]`` for a dotted key with [i] indices (value None: delete)."""
    import re

    parts = [int(p) if p.isdigit() else p for p in re.findall(r"[^.\[\]]+", key)]
    obj = payload
    for p in parts[:-1]:
        obj = obj[p]
    if value is None:
        del obj[parts[-1]]
    else:
        obj[parts[-1]] = value


RESULT_EDITS = [
    ("measurement_frame.xyz", [True, False, True],
     "measurement_frame.xyz[0]: expected a number, got true"),
    ("measurement_frame.xyz.0", 1e300,
     "measurement_frame.xyz[0]: 1e+300 m is out of range (at most 1e+06 m)"),
    ("measurement_frame.xyz.1", "HUGE",  # refused by the strict JSON reader (data.read_json)
     "invalid JSON at line 1, column"),
    ("markers.0.quat_xyzw", [0.5, 0.5, 0.5, 1.2],
     "markers[0].quat_xyzw: not a unit quaternion (norm 1.47986)"),
    ("measurement_frame.quat_xyzw", "0 0 0 1",
     "measurement_frame.quat_xyzw: expected a list of 4 numbers, got '0 0 0 1'"),
    ("measurement_frame", None, "measurement_frame: missing"),
    ("markers", [], "markers: expected a non-empty list of poses, got a list of 0"),
    ("model.base", [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
     "model.base: not a rigid transform"),
    ("model.params.0.2", "NAN", "invalid JSON at line 1, column"),  # the strict reader
    ("model.hayati.0", 1, "model.hayati[0]: expected true or false, got 1"),
    ("model.joint_types.0", "hinge",
     "model.joint_types[0]: expected one of revolute, prismatic, got 'hinge'"),
    ("model.params.1", [0, 0, 0], "model.params[1]: expected [d or beta, theta, a, alpha]"),
    ("units.input_length_unit", "inch",
     "units.input_length_unit: expected one of m, cm, mm, got 'inch'"),
    ("robot.joint_names.0", "q1", "robot.joint_names: ['q1', "),
    ("robot.tip", 3, "robot.tip: expected a non-empty string, got 3"),
]  # fmt: skip


@pytest.mark.parametrize(
    "key, value, message", RESULT_EDITS, ids=[f"{k}={v}"[:40] for k, v, _ in RESULT_EDITS]
)
def test_evaluate_validates_every_result_field(
    key: str,
    value: object,
    message: str,
    ur5_result: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Booleans in the xyz (1411 mm before), 1e300 (inf mm), NaN, huge integers, ..."""
    payload = json.loads(ur5_result["result"].read_text(encoding="utf-8"))
    _edit(payload, key, value)
    text = json.dumps(payload)
    text = text.replace('"HUGE"', "1" + "0" * 400).replace('"NAN"', "NaN")
    bad = tmp_path / "R.json"
    bad.write_text(text, encoding="utf-8")
    args = ["--result", bad, "--data", ur5_result["csv"]]
    assert_error(run(capsys, "evaluate", *args), f"{bad}: {message}")
    assert_error(run(capsys, "evaluate", "--urdf", ur5_result["urdf"], *args), f"{bad}: {message}")


def test_evaluate_marker_count_and_moved_sensor(
    ur5_result: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    payload = json.loads(ur5_result["result"].read_text(encoding="utf-8"))
    two = dict(payload, markers=payload["markers"] * 2)
    two["nominal"] = dict(payload["nominal"], markers=payload["nominal"]["markers"] * 2)
    bad = tmp_path / "two.json"
    bad.write_text(json.dumps(two), encoding="utf-8")
    assert_error(
        run(capsys, "evaluate", "--result", bad, "--data", ur5_result["csv"]),
        "has 1 markers but --result",
        "has 2",
    )
    # a sensor that moved 0.3 m since the calibration: the errors are reported, with a warning
    # and exit 4 (far beyond any sensor noise: not a model of these data)
    moved = json.loads(json.dumps(payload))
    moved["measurement_frame"]["xyz"][0] += 0.3
    path = tmp_path / "moved.json"
    path.write_text(json.dumps(moved), encoding="utf-8")
    code, out, err = run(capsys, "evaluate", "--result", path, "--data", ur5_result["csv"])
    assert code == 4 and _calibrated_cell(out, "position RMS [mm]") == pytest.approx(300, abs=1)
    assert "kalibrot-pin: warning:" in err and "registered afresh on these data" in err
    assert "far beyond any plausible sensor noise" in err


def _calibrated_cell(text: str, label: str) -> float:
    """The calibrated model's value (the last column) of a row of evaluate's table."""
    (line,) = [x for x in text.splitlines() if x.strip().startswith(label)]
    return float(line.split()[-1])


def test_evaluate_library_file_checks_a_robot_option_against_its_model(
    ur5_result: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A to_dict() file names no robot: a robot option must reproduce its model."""
    payload = json.loads(ur5_result["result"].read_text(encoding="utf-8"))
    for key in ("robot", "units", "root_link", "measurement_frame_base_link", "nominal"):
        del payload[key]
    lib = tmp_path / "library.json"
    lib.write_text(json.dumps(payload), encoding="utf-8")
    csv = ur5_result["csv"]
    rms = _rms(capsys, "--result", lib, "--data", csv)
    assert _rms(capsys, "--urdf", ur5_result["urdf"], "--tip", "tool0", "--result", lib,
                "--data", csv) == pytest.approx(rms, rel=1e-9)  # fmt: skip
    assert_error(
        run(capsys, "evaluate", "--robot", "ur5", "--result", lib, "--data", csv),
        "--robot ur5 (chain 'base_link' -> 'tool0') is not the calibrated model of",
        "their tip poses differ by up to",
    )
    assert_error(
        run(capsys, "evaluate", "--tip", "tool0", "--result", lib, "--data", csv),
        "names no robot.tip",
    )


def test_evaluate_orientations_only(
    ur5_result: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A CSV with orientations and no point: the first marker pose carries the rotation."""
    full = read_measurements(ur5_result["ori_csv"])
    M = full.n_samples
    data = MeasurementSet(full.q, full.joint_names, np.zeros((M, 0, 3)), rotations=full.rotations)
    assert data.n_markers == 0
    csv = write_measurements(tmp_path / "rotations.csv", data)
    code, out, err = run(capsys, "evaluate", "--result", ur5_result["result"], "--data", csv)
    assert code == 0, err
    assert "rotation RMS" in out and "position RMS" not in out


def test_dh_prints_the_world_frame(capsys: pytest.CaptureFixture[str]) -> None:
    """``dh --robot kinova``: the world is the root 'base'; base = T_root_DH0."""
    code, out, _ = run(capsys, "dh", "--robot", "kinova")
    assert code == 0
    assert (
        "world frame: the URDF root link 'base'; the chain's base link 'j2s6s200_link_base'" in out
    )
    block = out.split("base (T_world_0):\n")[1].split("tool")[0]
    rows = [line.strip(" []").split() for line in block.strip().splitlines()]
    printed = np.array([[float(v) for v in r] for r in rows])
    np.testing.assert_allclose(printed, load_robot_chain("kinova").model.base, atol=1e-6)
    code, out, _ = run(capsys, "dh", "--robot", "panda")
    assert "world frame: the URDF root link 'panda_link0' (the chain's base link)" in out


def test_data_rows_are_read_back(ur5_csv: Path) -> None:
    """The fixture CSV (non-ASCII path) reads back with file line numbers 2..81."""
    data = read_measurements(ur5_csv)
    assert data.rows is not None and list(data.rows[:2]) == [2, 3] and data.n_samples == 80


def test_weights_and_auto_weights(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # a UR5 seen by a tracker with 0.05 mm points and 2 deg orientations: unit weights let
    # the orientation rows spoil the points; --auto-weights finds the noise ratio and the
    # weights it used are in RESULT.json; --weights sets them by hand
    rng = np.random.default_rng(11)
    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, rng=rng)
    kw = dict(
        markers=[np.array([0.0, 0.01, 0.1])], orientation=True, noise_position=5e-5,
        noise_orientation=np.radians(2.0), rng=rng,
    )  # fmt: skip
    train = write_measurements(
        tmp_path / "train.csv",
        simulate_measurements(true, random_configurations(chain.model, 150, rng), **kw),
    )
    test = write_measurements(
        tmp_path / "test.csv",
        simulate_measurements(true, random_configurations(chain.model, 100, rng), **kw),
    )
    out = {}
    for tag, extra in (
        ("unit", ["--unit-weights"]),
        ("auto", ["--auto-weights"]),
        ("hand", ["--weights", f"x=1,y=1,z=1,rx={(5e-5 / np.radians(2.0)) ** 2}"]),
    ):
        res = tmp_path / f"{tag}.json"
        args = ["calibrate", "--robot", "ur5", "--data", train, "--test", test, "--result", res]
        code, _, _ = run(capsys, *args, *extra, "--quiet")
        assert code == 0, tag
        out[tag] = json.loads(res.read_text(encoding="utf-8"))
    floor = np.sqrt(3) * 5e-5
    assert out["unit"]["test"]["position_rms"] > 3 * floor
    assert out["auto"]["test"]["position_rms"] < 1.15 * floor
    vc = out["auto"]["variance_components"]
    assert vc["groups"] == ["position", "orientation"] and vc["converged"]
    assert vc["sigma"][0] == pytest.approx(5e-5, rel=0.1)
    assert vc["sigma"][1] == pytest.approx(np.radians(2.0), rel=0.1)
    ratio = (vc["sigma"][0] / vc["sigma"][1]) ** 2  # the weights settled within 1 %
    assert out["auto"]["weights"][3:] == pytest.approx([ratio] * 3, rel=0.02)
    assert out["unit"]["variance_components"] is None
    # by hand: only rx among the orientation rows, the rest 0
    assert out["hand"]["weights"][:4] == pytest.approx([1, 1, 1, (5e-5 / np.radians(2.0)) ** 2])
    assert out["hand"]["weights"][4:] == [0.0, 0.0]


def test_weights_and_components_exclude_each_other(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    res = tmp_path / "r.json"
    args = ["calibrate", "--robot", "ur5", "--data", ur5_csv, "--result", res]
    assert_error(run(capsys, *args, "--weights", "x=1", "--components", "x,y"), "give one of them")
    assert_error(run(capsys, *args, "--auto-weights", "--loss", "huber"), "needs loss='linear'")
    assert not res.exists()


def test_kfold_compares_with_the_nominal_model(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # 80 configurations, 0.05 mm noise, a perturbed UR5: calibration helps on held-out poses
    res = tmp_path / "good.json"
    code, out, err = run(
        capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, "--kfold", 4, "--result", res
    )
    assert code == 0 and "predicts held-out configurations worse" not in err
    cv = json.loads(res.read_text(encoding="utf-8"))["kfold"]
    assert cv["reference"]["estimated"] == "frame and markers fitted"
    assert cv["position_rms"] < cv["reference"]["position_rms"] / 5
    assert "nominal model (frame and markers fitted)" in out
    # the nominal model is the true one and 14 noisy configurations: a full fit only fits noise
    rng = np.random.default_rng(5)
    chain = load_robot_chain("ur5")
    data = simulate_measurements(
        chain.model, random_configurations(chain.model, 14, rng),
        markers=[np.array([0.0, 0.01, 0.1])], noise_position=1e-3, rng=rng,
    )  # fmt: skip
    csv = write_measurements(tmp_path / "few.csv", data)
    res = tmp_path / "few.json"
    # the model chosen by cross-validation (by default from 20 configurations): even the
    # best one predicts worse than the nominal robot: exit 5, nothing written
    code, out, err = run(
        capsys, "calibrate", "--robot", "ur5", "--data", csv, "--kfold", 7, "--result", res,
        "--select", "cv",
    )  # fmt: skip
    assert code == 5 and not res.exists()
    assert "even the best model" in err and "Nothing written" in err
    assert "model selection (5-fold by rows, held-out position rms)" in out
    # without selection (14 configurations: none by default): written, with the k-fold's
    # overfit warning
    code, _, err = run(
        capsys, "calibrate", "--robot", "ur5", "--data", csv, "--kfold", 7, "--result", res
    )
    assert code in (0, 1)
    cv = json.loads(res.read_text(encoding="utf-8"))["kfold"]
    assert cv["position_rms"] > cv["reference"]["position_rms"]
    warning = [s for s in err.splitlines() if "predicts held-out configurations worse" in s]
    # 14 x 3 = 42 equations for 27 parameters and a clean fit (1 mm noise): the sample size
    # is the likely cause, not the data (the warning named only the sample size before)
    assert len(warning) == 1 and "(1) too few configurations: 1.56 equations per" in warning[0]
    assert "corrupt" not in warning[0] and "(2) overfitting" in warning[0]
    # a fit of the frame and markers alone is its own reference
    res = tmp_path / "pose.json"
    run(capsys, "calibrate", "--robot", "ur5", "--data", csv, "--kfold", 7, "--result", res,
        "--estimate", "frame,markers")  # fmt: skip
    assert "reference" not in json.loads(res.read_text(encoding="utf-8"))["kfold"]


def test_estimate_joint_offsets_only(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    res = tmp_path / "offsets.json"
    code, _, _ = run(
        capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, "--result", res,
        "--estimate", "offsets,frame,markers", "--quiet",
    )  # fmt: skip
    assert code == 0
    payload = json.loads(res.read_text(encoding="utf-8"))
    offsets = set(load_robot_chain("ur5").model.joint_offset_names)
    assert offsets == {f"theta{i}" for i in range(1, 7)}
    dh = set(load_robot_chain("ur5").model.parameter_names)
    moved = {p["name"] for p in payload["parameters"] if p["estimated"] and p["name"] in dh}
    # theta1 trades with the sensor frame's rotation about z, theta6 with the marker's
    # position about the last axis; the other offsets are estimated
    assert moved == offsets - {"theta1", "theta6"}
    assert set(payload["unidentifiable"]) == {"theta1", "theta6"}


# --------------------------------------------------------------------------- several data files
TRACKERS = {
    "A": np.array([1.0, 0.2, -0.3, 0.1, -0.2, 0.3]),
    "B": np.array([-0.5, 1.1, 0.2, 0.4, 0.3, -1.2]),
}
NOISE = 5e-5  # per coordinate: a 3-D RMS of sqrt(3) * 5e-5 = 0.087 mm


@pytest.fixture(scope="module")
def two_trackers(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """One simulated UR5, measured by a tracker in two poses: A.csv, B.csv and test files."""
    from kalibrot_pin.geometry import exp6

    folder = tmp_path_factory.mktemp("two trackers")
    rng = np.random.default_rng(3)
    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, rng=rng)
    files: dict[str, object] = {"folder": folder, "true": true}
    for name, xi in TRACKERS.items():
        files[f"T_{name}"] = exp6(xi)
        for tag, n in (("", 60), ("_test", 30)):
            data = simulate_measurements(
                true, random_configurations(chain.model, n, rng), measurement_frame=exp6(xi),
                markers=[np.array([0.0, 0.01, 0.1])], noise_position=NOISE, rng=rng,
            )  # fmt: skip
            files[name + tag] = write_measurements(folder / f"{name}{tag}.csv", data)
    return files


def test_several_files_in_one_frame_are_pooled_and_rows_named_by_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = np.random.default_rng(5)
    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, rng=rng)
    paths = []
    for name, n in (("A", 40), ("B", 30)):
        data = simulate_measurements(
            true, random_configurations(chain.model, n, rng),
            markers=[np.array([0.0, 0.01, 0.1])], noise_position=NOISE, rng=rng,
        )  # fmt: skip
        if name == "B":  # line 17 of B.csv is 30 mm off
            pts = data.points.copy()
            pts[15, 0] += [0.03, 0.0, 0.0]
            data = MeasurementSet(data.q, data.joint_names, pts)
        paths.append(write_measurements(tmp_path / f"{name}.csv", data))
    res = tmp_path / "r.json"
    code, out, _ = run(capsys, "calibrate", "--robot", "ur5", "--data", *paths, "--result", res)
    assert code == 0
    assert "outliers (> " in out and ") at lines B.csv:17\n" in out  # as --exclude-rows takes it
    payload = json.loads(res.read_text(encoding="utf-8"))
    assert payload["train"]["n_samples"] == 70
    assert [o["where"] for o in payload["outliers"]] == ["B.csv:17"]
    assert payload["outliers"][0]["row"] == 41 + 17  # lines numbered as in `cat A.csv B.csv`
    # the rows are left out by file and line, not by an ambiguous line number
    res2 = tmp_path / "r2.json"
    code, out, _ = run(capsys, "calibrate", "--robot", "ur5", "--data", *paths, "--result", res2,
                       "--exclude-rows", "B.csv:17")  # fmt: skip
    assert code == 0 and "outlier" not in out
    again = json.loads(res2.read_text(encoding="utf-8"))
    assert again["train"]["n_samples"] == 69
    assert again["train"]["position_rms"] < 1.5e-4
    for rows, fragment in (
        ("17", "'17': the data come from several files; name each row FILE:LINE (e.g. A.csv:2)"),
        ("C.csv:3", "'C.csv:3': no data file named 'C.csv'; the files are A.csv, B.csv"),
        ("B.csv:40", "B.csv:40 holds no configuration (data lines of B.csv: 2..31)"),
    ):
        assert_error(
            run(capsys, "calibrate", "--robot", "ur5", "--data", *paths, "--result",
                tmp_path / "x.json", "--exclude-rows", rows),
            "--exclude-rows: " + fragment,
        )  # fmt: skip
    assert not (tmp_path / "x.json").exists()


def test_several_files_must_have_the_same_columns(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = read_measurements(ur5_csv)
    two = MeasurementSet(data.q, data.joint_names, np.concatenate([data.points] * 2, axis=1))
    other = write_measurements(tmp_path / "two.csv", two)
    assert_error(
        run(capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, other, "--result",
            tmp_path / "r.json"),
        "two.csv: 2 markers (x1,y1,z1 ... x2,y2,z2) differ from those of train données.csv "
        "(1 marker (x,y,z)); expected the same marker columns in every file",
    )  # fmt: skip
    assert_error(
        run(capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, ur5_csv, "--result",
            tmp_path / "r.json"),
        "--data: ", "is given twice",
    )  # fmt: skip
    assert not (tmp_path / "r.json").exists()


def test_sensor_per_file_gives_each_file_its_frame(
    two_trackers: dict[str, object], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 12 item 20: --data A.csv B.csv, a tracker moved between the two sessions."""
    from kalibrot_pin.geometry import xyz_quat_from_pose

    f = two_trackers
    data = [f["A"], f["B"]]
    test = [f["A_test"], f["B_test"]]
    pooled = tmp_path / "pooled.json"
    # pooled into one frame: the data checks see two frames and say what to do
    assert_error(
        run(capsys, "calibrate", "--robot", "ur5", "--data", *data, "--test", *test,
            "--result", pooled),
        "the files fit the nominal model each in its own frame (registration residual A.csv",
        "their points are in different sensor frames", "--sensor-per-file",
    )  # fmt: skip
    assert not pooled.exists()
    # without the data checks, one frame for both files is a hopeless fit
    from kalibrot_pin.solvers import calibrate

    chain = load_robot_chain("ur5")
    sets = [read_measurements(p, joint_names=chain.model.joint_names) for p in data]
    tests = [read_measurements(p, joint_names=chain.model.joint_names) for p in test]
    bad = calibrate(chain.model, MeasurementSet.concatenate(sets), checks=CheckOptions(check_data=False), test=MeasurementSet.concatenate(tests))  # fmt: skip
    assert bad.test_errors.position_rms > 0.1  # metres
    res = tmp_path / "per_file.json"
    code, out, _ = run(capsys, "calibrate", "--robot", "ur5", "--data", *data, "--test", *test,
                       "--sensor-per-file", "--result", res)  # fmt: skip
    assert code == 0
    payload = json.loads(res.read_text(encoding="utf-8"))
    assert payload["test"]["n_samples"] == 60
    assert payload["test"]["position_rms"] < 1.5 * np.sqrt(3) * NOISE  # the noise floor
    frames = payload["measurement_frames"]
    assert set(frames) == {"A", "B"}
    for name in ("A", "B"):
        xyz, quat = xyz_quat_from_pose(f[f"T_{name}"])
        np.testing.assert_allclose(frames[name]["xyz"], xyz, atol=2e-3)
        assert abs(abs(float(np.dot(frames[name]["quat_xyzw"], quat))) - 1.0) < 1e-5
    assert payload["measurement_frame"] == frames["A"]  # the default sensor's
    names = {p["name"] for p in payload["parameters"]}
    assert {"frame_A_x", "frame_B_rz"} <= names and "frame_x" not in names
    assert "frame_A_x" in out


def test_sensor_per_file_bad_uses(
    two_trackers: dict[str, object], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = two_trackers
    res = tmp_path / "r.json"
    base = ["calibrate", "--robot", "ur5", "--result", res, "--sensor-per-file"]
    assert_error(
        run(capsys, *base, "--data", f["A"]),
        "--sensor-per-file needs several --data files (one sensor frame each)",
    )
    assert_error(
        run(capsys, *base, "--data", f["A"], f["B"], "--test", f["A_test"]),
        "--sensor-per-file: 1 --test file(s) for 2 --data files; expected one test file per "
        "data file, in the same order (the same sensor)",
    )
    assert_error(
        run(capsys, *base, "--data", f["A"], f["B"], "--measurement-frame", "identity"),
        "--sensor-per-file estimates one sensor frame per file",
    )
    other = tmp_path / "sub"
    other.mkdir()
    same = other / "A.csv"
    same.write_bytes(Path(str(f["A"])).read_bytes())
    assert_error(
        run(capsys, *base, "--data", f["A"], same),
        "have the same name 'A'; the files name the sensors, so their names must differ",
    )
    assert not res.exists()


def test_concatenate_keeps_rows_unique_and_named() -> None:
    """The library side of several files: rows stay unique, messages name file and line."""
    from kalibrot_pin.exceptions import DatasetError

    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (5, 2))
    a = MeasurementSet(q, ("q1", "q2"), rng.normal(size=(5, 3)), source="/x/A.csv")
    b = MeasurementSet(q[:3, ::-1], ("q2", "q1"), rng.normal(size=(3, 3)), source="/y/B.csv",
                       rows=[4, 7, 9])  # fmt: skip
    ab = MeasurementSet.concatenate([a, b], sensors=["A", "B"])
    assert ab.rows.tolist() == [2, 3, 4, 5, 6, 10, 13, 15]  # B's lines after A's 6 lines
    assert ab.row_names(ab.rows) == ["A.csv:2", "A.csv:3", "A.csv:4", "A.csv:5", "A.csv:6",
                                     "B.csv:4", "B.csv:7", "B.csv:9"]  # fmt: skip
    np.testing.assert_array_equal(ab.q[5:], q[:3])  # B's joints reordered to A's
    assert ab.labels == {"sensor": ("A",) * 5 + ("B",) * 3}
    assert ab.source == "/x/A.csv + /y/B.csv"
    sub = ab.subset([0, 6])  # subsets and nested pools keep the names
    assert sub.row_names(sub.rows) == ["A.csv:2", "B.csv:7"]
    aba = MeasurementSet.concatenate([ab, a])
    assert aba.row_names(aba.rows[-2:]) == ["A.csv:5", "A.csv:6"]
    assert aba.label("sensor").tolist()[-1] == ""  # the third set: the default sensor
    same_name = MeasurementSet(q, ("q1", "q2"), np.zeros((5, 3)), source="/z/A.csv")
    assert MeasurementSet.concatenate([a, same_name]).row_name(8) == "/z/A.csv:2"
    with pytest.raises(DatasetError, match=r"B.csv: joint columns \['q1', 'q3'\] differ"):
        MeasurementSet.concatenate([a, MeasurementSet(q, ("q1", "q3"), np.zeros((5, 3)),
                                                      source="B.csv")])  # fmt: skip
    with_rot = MeasurementSet(q, ("q1", "q2"), np.zeros((5, 3)), rotations=np.tile(np.eye(3),
                              (5, 1, 1)), source="C.csv")  # fmt: skip
    with pytest.raises(DatasetError, match="A.csv: no orientation columns .* but C.csv has"):
        MeasurementSet.concatenate([a, with_rot])
    with pytest.raises(DatasetError, match="at least one"):
        MeasurementSet.concatenate([])


# --------------------------------------------------------------------------- verdicts (issue 12)
SLIPS = [  # (unit the file is written in, unit given on the command line, unit to pass)
    ("m", "mm", "m"),  # x0.001
    ("m", "cm", "m"),  # x0.01
    ("cm", "mm", "cm"),  # x0.1
    ("mm", "cm", "mm"),  # x10
    ("cm", "m", "cm"),  # x100
    ("mm", "m", "mm"),  # x1000
]


def _no_outputs(folder: Path, *names: str) -> None:
    assert not [n for n in names if (folder / n).exists()]


@pytest.mark.parametrize(("written", "given", "expected"), SLIPS)
def test_calibrate_every_unit_slip_exits_2_writing_nothing(
    ur5_csv: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    written: str,
    given: str,
    expected: str,
) -> None:
    # x10 and x100 used to exit 0, "success", with links shrunk or grown tenfold
    chain = load_robot_chain("ur5")
    data = read_measurements(ur5_csv, joint_names=chain.model.joint_names)
    csv = write_measurements(tmp_path / f"in {written}.csv", data, length_unit=written)
    result = run(
        capsys, "calibrate", "--robot", "ur5", "--data", csv, "--length-unit", given,
        "--out", tmp_path / "cal.urdf", "--result", tmp_path / "r.json",
        "--report", tmp_path / "rep",
    )  # fmt: skip
    assert_error(result, "positions look like", f"--length-unit {expected}", "the points span")
    _no_outputs(tmp_path, "cal.urdf", "r.json", "rep")


@pytest.mark.parametrize(("written", "given", "expected"), SLIPS)
def test_evaluate_every_unit_slip_exits_2(
    ur5_csv: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    written: str,
    given: str,
    expected: str,
) -> None:
    # calibrated on a file in `given`; evaluated on a file in `written`, read in RESULT.json's
    # unit (`given`) as evaluate does: a slip the data checks must catch
    out, res = tmp_path / "cal.urdf", tmp_path / "r.json"
    chain = load_robot_chain("ur5")
    data = read_measurements(ur5_csv, joint_names=chain.model.joint_names)
    train = write_measurements(tmp_path / f"train {given}.csv", data, length_unit=given)
    code, _, _ = run(capsys, "calibrate", "--robot", "ur5", "--data", train, "--length-unit",
                     given, "--out", out, "--result", res, "--quiet")  # fmt: skip
    assert code == 0
    csv = write_measurements(tmp_path / f"in {written}.csv", data, length_unit=written)
    result = run(capsys, "evaluate", "--result", res, "--data", csv)
    assert_error(result, "positions look like", f"the file looks like {expected}: convert it")
    # an explicit unit that disagrees with RESULT.json is refused too
    result = run(capsys, "evaluate", "--result", res, "--data", csv, "--length-unit", expected)
    assert_error(result, f"--length-unit {expected} disagrees with")


def test_calibrating_another_robot_exits_4_writing_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a UR10 measured and calibrated as a UR5: it fits (a2 0.425 -> 0.612 m), but that is not
    # a calibration of the UR5
    rng = np.random.default_rng(3)
    ur10 = load_robot_chain("ur10").model
    data = simulate_measurements(
        ur10, random_configurations(ur10, 80, rng), markers=[np.array([0.0, 0.01, 0.1])],
        noise_position=5e-5, rng=rng,
    )  # fmt: skip
    csv = write_measurements(tmp_path / "ur10.csv", data)
    code, out, err = run(
        capsys, "calibrate", "--robot", "ur5", "--data", csv, "--out", tmp_path / "cal.urdf",
        "--result", tmp_path / "r.json",
    )  # fmt: skip
    assert code == 4
    (line,) = [s for s in err.splitlines() if s.startswith("kalibrot-pin: error:")]
    assert line.startswith("kalibrot-pin: error: Implausible: DH lengths changed")
    assert "a2 moved by 0.187 m (0.425 -> 0.612 m" in line
    assert "changed together by a factor 1.4" in line and line.endswith("Nothing written.")
    assert "FAILED" in out
    _no_outputs(tmp_path, "cal.urdf", "r.json")


def test_nothing_identified_exits_3_writing_nothing(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # three rows: 9 equations for 33 parameters; the "calibrated" URDF was the nominal one
    three = tmp_path / "three.csv"
    three.write_text("\n".join(ur5_csv.read_text(encoding="utf-8").splitlines()[:4]) + "\n")
    outs = ("--out", tmp_path / "cal.urdf", "--result", tmp_path / "r.json")
    for data, extra, fragment in (
        (three, (), "None of the 22 requested robot parameters is identifiable"),
        (ur5_csv, ("--estimate", ""), "No parameter was requested"),
    ):
        code, out, err = run(capsys, "calibrate", "--robot", "ur5", "--data", data, *outs, *extra)
        assert code == 3, err
        (line,) = [s for s in err.splitlines() if s.startswith("kalibrot-pin: error:")]
        assert line.startswith("kalibrot-pin: error: Nothing identified:") and fragment in line
        assert "Traceback" not in err and "FAILED" in out
        _no_outputs(tmp_path, "cal.urdf", "r.json")


def test_a_fit_beyond_sensor_noise_exits_4_unless_the_limit_is_raised(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the marker is 0.1 m off the tip; held at the tip (--markers tool) nothing can absorb it
    args = ("calibrate", "--robot", "ur5", "--data", ur5_csv, "--markers", "tool",
            "--estimate", "offsets,frame", "--result", tmp_path / "r.json")  # fmt: skip
    code, _, err = run(capsys, *args)
    assert code == 4
    (line,) = [s for s in err.splitlines() if s.startswith("kalibrot-pin: error:")]
    assert line.startswith("kalibrot-pin: error: Not a calibration: the training (or held-out)")
    assert "training position RMS" in line
    assert "mm > 20 mm" in line and "--max-residual M" in line
    _no_outputs(tmp_path, "r.json")
    code, _, err = run(capsys, *args, "--max-residual", "inf", "--quiet")
    assert code == 0 and (tmp_path / "r.json").is_file(), err
    assert_error(run(capsys, *args, "--max-residual", "0"), "--max-residual: expected a number > 0")


def test_a_held_out_set_far_beyond_sensor_noise_is_not_a_success(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The training file fits, the test file was measured after the tracker moved by 0.3 m:
    calibrate exits 4 writing nothing (it said "success" at 300 mm held-out), and evaluate of
    a good result on that file exits 4 too (issue 12, item 18)."""
    from kalibrot_pin.data import MeasurementSet
    from kalibrot_pin.data.csv import read_measurements

    chain = load_robot_chain("ur5")
    data = read_measurements(ur5_csv, joint_names=chain.model.joint_names)
    moved = tmp_path / "moved.csv"
    write_measurements(moved, MeasurementSet(data.q, data.joint_names, data.points + [0.3, 0, 0]))
    out = tmp_path / "cal.urdf"
    args = ("calibrate", "--robot", "ur5", "--data", ur5_csv, "--result", tmp_path / "r.json")
    code, stdout, err = run(capsys, *args, "--test", moved, "--out", out)
    assert code == 4
    (line,) = [s for s in err.splitlines() if s.startswith("kalibrot-pin: error:")]
    assert re.search(r"held-out position RMS 300(\.\d+)? mm > 20 mm", line), line
    assert "(training fits: position RMS 0.0" in line and "another sensor frame" in line
    assert "FAILED" in stdout
    _no_outputs(tmp_path, "r.json", "cal.urdf")
    code, _, err = run(capsys, *args, "--quiet")
    assert code == 0, err
    assert run(capsys, "evaluate", "--result", tmp_path / "r.json", "--data", ur5_csv)[0] == 0
    code, stdout, err = run(capsys, "evaluate", "--result", tmp_path / "r.json", "--data", moved)
    # the figures are still printed
    assert code == 4 and _calibrated_cell(stdout, "position RMS [mm]") == pytest.approx(300, abs=1)
    assert re.search(r"error: .*moved.csv: position RMS 300(\.\d+)? mm > 20 mm, far beyond", err)


def _swapped_marker_sets(tmp_path: Path) -> tuple[Path, Path]:
    """21 mocap poses of a perturbed UR5 (1 mm noise); in 8 rows the marker label was swapped
    with a neighbour 60 mm away (the situation of issue 12, items 16 and 19)."""
    rng = np.random.default_rng(0)
    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, length_std=3e-3, angle_std=3e-3, rng=rng)
    q = random_configurations(chain.model, 21, rng)
    clean = simulate_measurements(true, q, markers=[np.array([0.0, 0.05, 0.1])],
                                  noise_position=1e-3, rng=rng)  # fmt: skip
    other = simulate_measurements(true, q, markers=[np.array([0.06, 0.05, 0.1])],
                                  noise_position=1e-3, rng=rng)  # fmt: skip
    bad = rng.choice(21, 8, replace=False)
    pts = clean.points.copy()
    pts[bad] = other.points[bad]
    from kalibrot_pin.data import MeasurementSet

    corrupt = MeasurementSet(clean.q, clean.joint_names, pts)
    return (
        write_measurements(tmp_path / "clean.csv", clean),
        write_measurements(tmp_path / "swapped.csv", corrupt),
    )


def test_kfold_warning_puts_corrupt_data_before_the_sample_size(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    clean, swapped = _swapped_marker_sets(tmp_path)
    args = ("calibrate", "--robot", "ur5", "--kfold", 5, "--max-residual", "inf", "--quiet")
    code, _, err = run(capsys, *args, "--data", clean, "--result", tmp_path / "clean.json")
    assert code == 0 and "predicts held-out configurations worse" not in err  # same poses: fine
    cv = json.loads((tmp_path / "clean.json").read_text(encoding="utf-8"))["kfold"]
    assert cv["position_rms"] < cv["reference"]["position_rms"] / 2
    # by default the model is chosen by cross-validation: the full geometry predicts the
    # swapped markers worse than the joint offsets, which are no worse than the nominal robot
    code, _, err = run(capsys, *args, "--data", swapped, "--result", tmp_path / "bad.json")
    sel = json.loads((tmp_path / "bad.json").read_text(encoding="utf-8"))["selection"]
    scores = {c["name"]: c["score"] for c in sel["candidates"]}
    assert code == 0 and sel["chosen"] == "offsets" and not sel["worse_than_nominal"]
    assert scores["offsets"] <= sel["nominal"] < scores["geometry"]
    # the geometry forced: the k-fold's warning says why
    code, _, err = run(capsys, *args, "--data", swapped, "--result", tmp_path / "bad.json",
                       "--model", "geometry", "--force")  # fmt: skip
    (warning,) = [s for s in err.splitlines() if "predicts held-out configurations worse" in s]
    cv = json.loads((tmp_path / "bad.json").read_text(encoding="utf-8"))["kfold"]
    known = (
        f"({cv['position_rms'] * 1e3:.4g} mm vs {cv['reference']['position_rms'] * 1e3:.4g} mm RMS"
    )
    assert known in warning and "21 configurations (63 equations)" in warning
    first = warning.index("(1) corrupt or mislabelled data: the training residual")
    assert first < warning.index("(2) too few configurations") < warning.index("(3) overfitting")
    assert "too few for the" not in warning  # the old message blamed the sample size only


# --------------------------------------------------------------------------- plan
def test_plan_writes_the_poses_and_the_prediction(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, res = tmp_path / "poses.csv", tmp_path / "plan.json"
    code, stdout, err = run(
        capsys, "plan", "--robot", "ur5", "--count", 14, "--pool", 600, "--out", out,
        "--result", res,
    )  # fmt: skip
    assert code == 0, err
    chain = load_robot_chain("ur5")
    lines = out.read_text(encoding="utf-8").splitlines()
    assert lines[0] == ",".join(chain.joint_names)
    q = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    assert q.shape == (14, 6)
    lim = np.asarray(chain.model.joint_limits)
    assert np.all((q >= lim[:, 0]) & (q <= lim[:, 1]))
    payload = json.loads(res.read_text(encoding="utf-8"))
    assert payload["format"] == "kalibrot-pin/plan@1"
    assert np.array_equal(np.array(payload["configurations"]), q)  # same order, full precision
    predicted = payload["predicted_rms"]
    # what it should be: the noise floor 3 sigma^2 plus the model's error computed anew
    # (finite differences, a working volume drawn anew; planning_oracle), within 4 standard
    # errors of the plan's mean over its pool of 600 configurations
    oracle = predicted_errors(
        chain.model, q, working_volume(chain, 3000, 9), payload["identifiable"],
        DEFAULT_MARKER, payload["noise"],
    )  # fmt: skip
    assert payload["noise"] == 5e-5
    oracle.assert_agrees(
        3 * 5e-5**2 + oracle.position, predicted**2, 600, "predicted held-out RMS^2"
    )
    assert f"predicted held-out position RMS: {predicted * 1e3:.4g} mm" in stdout
    assert "unidentifiable with this design (held at nominal): " in stdout
    for name in payload["unidentifiable"]:
        assert name in stdout
    # the same seed, the same plan; --force replaces it
    code, _, _ = run(
        capsys, "plan", "--robot", "ur5", "--count", 14, "--pool", 600, "--out", out, "--force",
        "--quiet",
    )  # fmt: skip
    assert code == 0 and out.read_text(encoding="utf-8").splitlines() == lines


def test_plan_fixed_points_marks_each_socket(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "poses.csv"
    code, stdout, err = run(
        capsys, "plan", "--robot", "ur5", "--count", 16, "--pool", 600, "--measure",
        "fixed-points", "--socket-positions", "0.45,-0.1,0.2;0.45,0.15,0.2", "--out", out,
    )  # fmt: skip
    assert code == 0, err
    chain = load_robot_chain("ur5")
    assert out.read_text(encoding="utf-8").splitlines()[0] == ",".join(chain.joint_names) + ",point"
    assert "after the rigid motion the measurements cannot fix" in stdout
    assert "--distance P1:P2=0.25" in stdout
    # the template is the measurement CSV of a ball-in-socket campaign: calibrate reads it
    data = read_measurements(out, joint_names=chain.model.joint_names)
    assert data.label("point") is not None and set(data.label("point")) == {"P1", "P2"}
    T = chain.pinocchio_tip_poses(data.q)
    p = T[:, :3, :3] @ np.array([0.05, 0.0, 0.1]) + T[:, :3, 3]
    target = np.where(
        np.array(data.label("point"))[:, None] == "P1", [0.45, -0.1, 0.2], [0.45, 0.15, 0.2]
    )
    assert np.abs(p - target).max() < 1e-7


@pytest.mark.parametrize(
    "extra, fragment",
    [
        (["--count", "0"], "--count: expected an integer >= 1"),
        (["--count", "4"], "plan at least 9 configurations"),
        (["--count", "10", "--noise", "-1"], "--noise: expected a number > 0"),
        (["--count", "10", "--margin", "0.6"], "--margin: expected a fraction"),
        (["--count", "10", "--box", "1,2,3"], "--box: expected 6 comma-separated numbers"),
        (["--count", "10", "--box", "1,0,0,0,1,1"], "lower corner"),
        (["--count", "10", "--cone", "2,0,0,-1,0,0,100"], "half angle"),
        (
            ["--count", "10", "--socket-positions", "0.4,0,0.3"],
            "--socket-positions applies to --measure",
        ),
        (["--count", "10", "--start", "0,0"], "--start: expected 6 comma-separated numbers"),
        (["--target-rms", "5e-5"], "noise floor"),
        (["--count", "10", "--box", "5,5,5,6,6,6"], "no candidate configuration found"),
        (["--count", "10", "--srdf", "missing.srdf"], "--srdf: file not found"),
    ],
)
def test_plan_bad_input(
    extra: list[str], fragment: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "poses.csv"
    result = run(capsys, "plan", "--robot", "ur5", "--pool", 300, "--out", out, *extra)
    assert_error(result, fragment)
    assert not out.exists()


def test_plan_refuses_an_existing_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "poses.csv"
    out.write_text("keep", encoding="utf-8")
    assert_error(run(capsys, "plan", "--robot", "ur5", "--count", 10, "--out", out), "pass --force")
    assert out.read_text(encoding="utf-8") == "keep"
    assert_error(run(capsys, "plan", "--robot", "ur5", "--out", out), "--count")


def test_verbose_prints_the_solver_table_on_stdout(
    ur5_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run(capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv,
                       "--result", tmp_path / "r.json", "--verbose", "2")  # fmt: skip
    assert code == 0
    lines = out.splitlines()
    assert lines[0].split() == ["iter", "cost", "trial", "cost", "lambda", "|step|", "ok"]
    assert lines[1].split()[0] == "0"
    code, out, _ = run(capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, "--result",
                       tmp_path / "r.json", "--force")  # fmt: skip
    assert code == 0 and "trial cost" not in out  # the handler is gone after the run

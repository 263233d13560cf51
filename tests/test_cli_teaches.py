"""A command line that teaches (issue 23, items 3 and 4).

A misspelt joint column gets "did you mean"; a tip behind a gripper joint names it and the
links before it; ``diff`` takes ``--urdf`` / ``--robot`` and ``--calibrated`` (the older
positional form gives the same output); ``datasets check`` / ``datasets generate`` (the older
forms give the same output); the reason a fit is not a calibration is printed once; the
noise estimate in mm and deg ("1 round"); outliers named by CSV line, the line
``--exclude-rows`` takes.
"""

from __future__ import annotations

import csv
import difflib
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from test_urdf import serial_xml

from kalibrot_pin.cli import main
from kalibrot_pin.cli._datasets import older_form
from kalibrot_pin.data import (
    MeasurementSet,
    perturb_model,
    random_configurations,
    simulate_measurements,
)
from kalibrot_pin.data.csv import write_measurements
from kalibrot_pin.exceptions import URDFError
from kalibrot_pin.urdf import (
    calibration_origin_changes,
    dh_from_urdf,
    format_origin_changes,
    load_robot_chain,
    load_robot_description,
    write_calibrated_urdf,
)

NOISE = 5e-5


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def error_line(err: str) -> str:
    (line,) = [s for s in err.splitlines() if s.startswith("kalibrot-pin: error: ")]
    return line


def simulated(robot: str, n: int, seed: int, tip: str | None = None, **kw: object):
    rng = np.random.default_rng(seed)
    chain = load_robot_chain(robot, tip)
    true = perturb_model(chain.model, rng=rng)
    data = simulate_measurements(
        true,
        random_configurations(chain.model, n, rng),
        markers=[np.array([0.01, -0.02, 0.1])],
        noise_position=NOISE,
        rng=rng,
        **kw,
    )
    return chain, true, data


@pytest.fixture(scope="module")
def ur5_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    _, _, data = simulated("ur5", 120, 1)
    return write_measurements(tmp_path_factory.mktemp("ur5") / "ur5.csv", data)


# ------------------------------------------------------------------ misspelt joint column
def test_a_misspelt_joint_column_gets_did_you_mean(ur5_csv, tmp_path, capsys):
    lines = ur5_csv.read_text(encoding="utf-8").splitlines()
    header = lines[0].split(",")
    typos = {"elbow_joint": "elbow_jiont", "wrist_2_joint": "wrist2_joint"}
    bad = tmp_path / "typo.csv"
    bad.write_text(
        "\n".join([",".join(typos.get(h, h) for h in header), *lines[1:]]) + "\n", "utf-8"
    )
    code, _, err = run(capsys, "calibrate", "--robot", "ur5", "--data", bad, "--out",
                       tmp_path / "c.urdf")  # fmt: skip
    assert code == 2 and "Traceback" not in err
    line = error_line(err)
    assert "joint column(s) ['elbow_joint', 'wrist_2_joint'] missing" in line
    for right, wrong in typos.items():
        # difflib, the oracle: the misspelt column is the closest to the joint's name
        assert difflib.get_close_matches(right, [wrong, "x", "y", "z"], n=1) == [wrong]
        assert f"column {wrong!r}: did you mean {right}?" in line
    assert not (tmp_path / "c.urdf").exists()
    # a column nothing like a joint's name gets no guess
    far = tmp_path / "far.csv"
    far.write_text(
        "\n".join([",".join("q3" if h == "elbow_joint" else h for h in header), *lines[1:]]),
        "utf-8",
    )
    code, _, err = run(capsys, "calibrate", "--robot", "ur5", "--data", far, "--out",
                       tmp_path / "c.urdf")  # fmt: skip
    assert code == 2
    line = error_line(err)
    assert "joint column(s) ['elbow_joint'] missing" in line and "did you mean" not in line


# --------------------------------------------------------------------- tip behind a gripper
def test_a_tip_behind_the_gripper_names_the_joint_and_the_links_before_it(tmp_path, capsys):
    _, _, data = simulated("panda", 40, 2, tip="panda_hand")
    csv_path = write_measurements(tmp_path / "panda.csv", data)
    for tip, joint, why in (
        ("panda_leftfinger", "panda_finger_joint1", "joint 'panda_finger_joint2' mimics it"),
        ("panda_rightfinger", "panda_finger_joint2", "a finger joint"),
        ("panda_finger_joint1", "panda_finger_joint1", "mimics it"),  # the tip as a joint
    ):
        code, _, err = run(capsys, "calibrate", "--robot", "panda", "--tip", tip, "--data",
                           csv_path, "--out", tmp_path / "c.urdf")  # fmt: skip
        assert code == 2 and "Traceback" not in err
        line = error_line(err)
        assert f"tip {tip!r} is behind the gripper joint {joint!r}" in line and why in line
        assert line.endswith("choose a tip before it: panda_hand or panda_hand_tcp")
    # the links suggested are tips a calibration takes: the arm's 7 joints, no finger
    urdf = load_robot_description("panda").urdf_path
    for tip in ("panda_hand", "panda_hand_tcp"):
        chain = dh_from_urdf(urdf, tip)
        assert chain.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    code, _, err = run(capsys, "calibrate", "--robot", "panda", "--tip", "panda_hand_tcp",
                       "--data", csv_path, "--result", tmp_path / "r.json", "--quiet")  # fmt: skip
    assert code == 0, err


def test_the_gripper_rule_in_the_library():
    from test_urdf import joint_xml

    specs = [("revolute", (0, 0, 0.1), (0, 0, 0), (0, 0, 1))] * 2
    fingers = [
        joint_xml("f1", "prismatic", "l2", "finger1", (0, 0.02, 0.1), axis=(0, 1, 0)),
        joint_xml("f2", "prismatic", "l2", "finger2", (0, -0.02, 0.1), axis=(0, -1, 0),
                  extra='<mimic joint="f1"/>'),
    ]  # fmt: skip
    xml = serial_xml(specs, extra_joints=fingers, extra_links=["finger1", "finger2"])
    with pytest.raises(URDFError, match=r"behind the gripper joint 'f1' \(a finger: joint 'f2' "
                       r"mimics it\).*choose a tip before it: l2 or tip$"):  # fmt: skip
        dh_from_urdf(xml, "finger1")
    assert dh_from_urdf(xml, "tip").joint_names == ("j1", "j2")
    # a joint mimicked by a joint that is not its sibling is no gripper (a coupled joint)
    coupled = [joint_xml("c", "revolute", "l2", "c2", axis=(0, 0, 1), extra='<mimic joint="j2"/>')]
    xml = serial_xml(specs, extra_joints=coupled, extra_links=["c2"])
    assert dh_from_urdf(xml, "tip").joint_names == ("j1", "j2")


# ---------------------------------------------------------------------------------- diff
@pytest.fixture(scope="module")
def calibrated_ur5(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("diff")
    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, rng=3)
    cal = write_calibrated_urdf(chain, true, folder / "cal.urdf", markers=[(0, 0, 0.1)])
    return Path(chain.urdf_path), cal


def test_diff_takes_urdf_or_robot_and_calibrated_like_the_positional_form(calibrated_ur5, capsys):
    nominal, cal = calibrated_ur5
    forms = [
        ["--robot", "ur5", "--calibrated", cal],
        ["--urdf", nominal, "--calibrated", cal],
        ["--urdf", nominal, cal],
        ["--robot", "ur5", cal],  # the older forms
        [nominal, cal],
        ["--calibrated", cal, nominal],
    ]
    for extra in ([], ["--json"], ["--tip", "wrist_2_link"]):
        outputs = []
        for form in forms:
            code, out, err = run(capsys, "diff", *form, *extra)
            assert code == 0, (form, err)
            outputs.append(out)
        assert all(o == outputs[0] for o in outputs), extra
    code, out, _ = run(capsys, "diff", "--robot", "ur5", "--calibrated", cal)
    head = out.splitlines()[1]
    assert head.split()[:2] == ["joint", "type"]
    for unit in ("dx [mm]", "dy [mm]", "dz [mm]", "rotation [deg]", "zero offset [deg]"):
        assert unit in head
    assert not any(row.rstrip().endswith(" deg") for row in out.splitlines()[2:-1])


def test_diff_units_with_revolute_and_prismatic_joints():
    xml = serial_xml([("revolute", (0, 0, 0.1), (0, 0, 0), (0, 0, 1)),
                      ("prismatic", (0.3, 0, 0), (0, 0, 0), (0, 0, 1))])  # fmt: skip
    chain = dh_from_urdf(xml, "tip")
    x = chain.model.vector.copy()
    names = chain.model.parameter_names
    x[names.index("theta1")] += math.radians(0.3)
    x[names.index("d2")] += 1.5e-3
    lines = format_origin_changes(calibration_origin_changes(chain, chain.model.with_vector(x)))
    head, j1, j2 = lines.splitlines()
    assert head.endswith("zero offset [deg, mm]")  # both units: each cell says its own
    assert j1.endswith(" 0.300 deg") and j2.endswith(" 1.500 mm")
    assert len(j1) == len(head) and len(j2) == len(head)  # the columns line up


# ------------------------------------------------------------------------------ datasets
def test_datasets_has_two_subcommands_and_the_older_forms_still_work(tmp_path, capsys):
    code, out, _ = run(capsys, "datasets", "--help")
    assert code == 0 and "check" in out and "generate" in out
    code, out, _ = run(capsys, "datasets", "generate", "paper-3r", tmp_path / "new")
    assert code == 0 and out.startswith(f"wrote {tmp_path / 'new'}/paper-3r/")
    code, old, _ = run(capsys, "datasets", "--generate", "paper-3r", tmp_path / "old")
    assert code == 0 and old == out.replace(str(tmp_path / "new"), str(tmp_path / "old"))
    for a, b in (("new", "old"), ("new", "old")):
        assert (tmp_path / a / "paper-3r" / "measurements.csv").read_bytes() == (
            tmp_path / b / "paper-3r" / "measurements.csv"
        ).read_bytes()
    listings = []
    for argv in (["check", tmp_path / "new"], [tmp_path / "new"], ["check", tmp_path / "new",
                 "--json"], [tmp_path / "new", "--json"]):  # fmt: skip
        code, out, err = run(capsys, "datasets", *argv)
        assert code == 0, err
        listings.append(out)
    assert listings[0] == listings[1] and listings[0].startswith("ok paper-3r: ")
    assert listings[2] == listings[3] and json.loads(listings[2])[0]["valid"] is True
    # a generated set is refused without --force, in either form
    for argv in (["generate", "paper-3r", tmp_path / "new"], ["--generate", "paper-3r",
                 tmp_path / "new"]):  # fmt: skip
        code, _, err = run(capsys, "datasets", *argv)
        assert code == 2 and "--force" in error_line(err)


def test_the_older_datasets_forms_are_spelt_as_the_subcommands():
    assert older_form(["datasets"]) == ["datasets"]
    assert older_form(["datasets", "D"]) == ["datasets", "check", "D"]
    assert older_form(["datasets", "--json", "D"]) == ["datasets", "check", "--json", "D"]
    assert older_form(["datasets", "--generate", "paper", "D", "--seed", "2"]) == [
        "datasets", "generate", "paper", "D", "--seed", "2"
    ]  # fmt: skip
    assert older_form(["datasets", "--noise", "1e-4", "--generate=paper", "D"]) == [
        "datasets", "generate", "paper", "--noise", "1e-4", "D"
    ]  # fmt: skip
    for same in (["datasets", "check", "D"], ["datasets", "-h"], ["calibrate", "--data", "D"]):
        assert older_form(same) == same


# ------------------------------------------------------------------- not a calibration
def test_the_reason_a_fit_is_not_a_calibration_is_printed_once(ur5_csv, tmp_path, capsys):
    # the marker is 0.1 m off the tip; held at the tip nothing can absorb it (exit 4)
    code, out, err = run(capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, "--markers",
                         "tool", "--estimate", "offsets,frame", "--result", tmp_path / "r.json")  # fmt: skip
    assert code == 4
    assert (out + err).count("Not a calibration") == 1
    assert error_line(err).startswith("kalibrot-pin: error: Not a calibration: the training")
    assert out.startswith("kalibrot-pin calibration (pinv): FAILED\n")
    assert "train: 120 samples, position RMS" in out  # the rest of the summary is kept
    # nothing identified (exit 3): its reason once too
    three = tmp_path / "three.csv"
    three.write_text("\n".join(ur5_csv.read_text(encoding="utf-8").splitlines()[:4]) + "\n")
    code, out, err = run(capsys, "calibrate", "--robot", "ur5", "--data", three, "--result",
                         tmp_path / "r.json")  # fmt: skip
    assert code == 3
    assert (out + err).count("Nothing identified") == 1 and "FAILED" in out
    assert not (tmp_path / "r.json").exists()


# ----------------------------------------------------------------------------- the noise
NOISE_LINE = re.compile(r"  noise estimated from the residuals: (.*) \((\d+) (rounds?)\)\n")


def test_the_noise_estimate_in_mm_and_deg_and_its_rounds(ur5_csv, tmp_path, capsys):
    code, out, err = run(capsys, "calibrate", "--robot", "ur5", "--data", ur5_csv, "--result",
                         tmp_path / "r.json")  # fmt: skip
    assert code == 0, err
    (found,) = NOISE_LINE.findall(out)
    vc = json.loads((tmp_path / "r.json").read_text(encoding="utf-8"))["variance_components"]
    assert found[0] == f"position {vc['sigma'][0] * 1e3:.3g} mm"
    assert float(found[0].split()[1]) == pytest.approx(NOISE * 1e3, rel=0.2)  # the simulated
    assert int(found[1]) == vc["rounds"] and found[2] == (
        "round" if vc["rounds"] == 1 else "rounds"
    )
    # with orientations: deg; the rounds in the plural when there are several
    _, _, data = simulated(
        "panda", 120, 4, tip="panda_hand", orientation=True, noise_orientation=2e-3
    )
    pose = write_measurements(tmp_path / "pose.csv", data)
    code, out, err = run(capsys, "calibrate", "--robot", "panda", "--tip", "panda_hand",
                         "--data", pose, "--result", tmp_path / "p.json")  # fmt: skip
    assert code == 0, err
    (found,) = NOISE_LINE.findall(out)
    vc = json.loads((tmp_path / "p.json").read_text(encoding="utf-8"))["variance_components"]
    sigma = dict(zip(vc["groups"], vc["sigma"], strict=True))
    assert found[0] == (
        f"position {sigma['position'] * 1e3:.3g} mm, "
        f"orientation {math.degrees(sigma['orientation']):.3g} deg"
    )
    assert float(found[0].split()[-2]) == pytest.approx(math.degrees(2e-3), rel=0.25)
    assert int(found[1]) == vc["rounds"] and found[2] == (
        "round" if vc["rounds"] == 1 else "rounds"
    )


# -------------------------------------------------------------------------------- outliers
OUTLIER_LINE = re.compile(r"  outliers \(> ([0-9.]+) mm\) at lines ([0-9, ]+)\n")


def test_outliers_are_named_by_csv_line_as_exclude_rows_takes_them(tmp_path, capsys):
    chain, _, data = simulated("ur5", 80, 5)
    pts = data.points.copy()
    pts[36, 0] += [0.004, 0.0, 0.0]  # the 37th configuration, 4 mm off: line 38 of the CSV
    path = write_measurements(tmp_path / "m.csv", MeasurementSet(data.q, data.joint_names, pts))
    with path.open(encoding="utf-8") as f:
        rows = list(csv.reader(f))
    off = float(rows[37][rows[0].index("x")])  # line 38 (the header is line 1)
    assert off == pytest.approx(pts[36, 0, 0])
    code, out, err = run(capsys, "calibrate", "--robot", "ur5", "--data", path, "--result",
                         tmp_path / "r.json")  # fmt: skip
    assert code == 0, err
    (found,) = OUTLIER_LINE.findall(out)
    assert found[1] == "38"
    payload = json.loads((tmp_path / "r.json").read_text(encoding="utf-8"))
    assert [o["row"] for o in payload["outliers"]] == [38]
    assert float(found[0]) == pytest.approx(payload["outlier_threshold"] * 1e3, rel=1e-2)
    # excluding the reported line removes exactly that configuration, and the outlier
    code, out, err = run(capsys, "calibrate", "--robot", "ur5", "--data", path, "--result",
                         tmp_path / "r2.json", "--exclude-rows", found[1])  # fmt: skip
    assert code == 0, err
    assert not OUTLIER_LINE.findall(out)
    again = json.loads((tmp_path / "r2.json").read_text(encoding="utf-8"))
    assert again["outliers"] == [] and again["train"]["n_samples"] == 79
    assert again["train"]["position_rms"] < payload["train"]["position_rms"]

"""The newer measurement surfaces, tried as a hostile user would (issue 21).

Ball in sockets, known distances, plane contacts, a sensor on the robot, a prior: each bad
input of the issue's list, and the others of its kind, ends in one clear line and the
documented exit code with nothing written, or in a result whose figures are right. The
checks come from the measurement models' contract (their own validation, what they fix,
their records), not from the command line.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from kalibrot_pin.cli import main
from kalibrot_pin.data import (
    MeasurementSet,
    perturb_model,
    simulate_fixed_points,
    simulate_measurements,
    simulate_plane_contacts,
)
from kalibrot_pin.data.csv import write_measurements
from kalibrot_pin.exceptions import InsufficientData
from kalibrot_pin.geometry import exp6
from kalibrot_pin.problem import rigid_parameters
from kalibrot_pin.solvers import calibrate
from kalibrot_pin.urdf import load_robot_chain

ROOT = Path(__file__).resolve().parents[1]
MUKCA = ROOT / "tests" / "data" / "mukca"
FIGAROH = ROOT / "tests" / "data" / "figaroh-plus"
PANDA = ["--urdf", MUKCA / "panda.urdf", "--tip", "ball_link"]


def run(*argv):
    """(exit code, stdout, stderr) of ``kalibrot-pin argv``."""
    out, err = io.StringIO(), io.StringIO()
    with (
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore")
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def refused(code, err, exit_code, *needles):
    """One ``kalibrot-pin: error:`` line with every needle, and the exit code."""
    lines = [ln for ln in err.splitlines() if ln.startswith("kalibrot-pin: error: ")]
    assert code == exit_code and len(lines) == 1 and "Traceback" not in err, (code, err)
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def nothing_in(folder, *names):
    left = [n for n in names if (folder / n).exists()]
    assert not left, left


def _sockets(tmp_path, rows):
    """One placement of the real panda_2 front_center sockets: ``rows`` per socket file."""
    folder = tmp_path / "one"
    folder.mkdir()
    for hole in ("hole_0", "hole_1"):
        lines = (MUKCA / "panda_2" / "front_center" / f"{hole}.csv").read_text().splitlines()
        (folder / f"{hole}.csv").write_text("\n".join(rows(lines)) + "\n")
    return folder


# ------------------------------------------------------------------- a fit the prior made
@pytest.mark.parametrize(
    "rows", [lambda ls: ls[:1], lambda ls: ls[:1] * 30], ids=["one seating", "30 identical"]
)
def test_seatings_that_place_the_points_only_are_nothing_identified(tmp_path, rows):
    folder = _sockets(tmp_path, rows)
    outs = ["--out", tmp_path / "cal.urdf", "--result", tmp_path / "r.json"]
    code, out, err = run(
        "calibrate", *PANDA, "--sockets", folder, "--distance", "hole_0:hole_1=0.050",
        "--prior", "0.002,0.002", *outs,
    )  # fmt: skip
    refused(code, err, 3, "Nothing identified", "fixed point 'one/hole_0'", "Nothing written.")
    nothing_in(tmp_path, "cal.urdf", "r.json")


def test_a_parameter_only_the_prior_determines_reports_the_prior(tmp_path):
    out = tmp_path / "r.json"
    code, _, err = run(
        "calibrate", *PANDA, "--sockets", MUKCA / "panda_2" / "front_center", "--distance",
        "hole_0:hole_1=0.050", "--prior", "0.002,0.002", "--result", out,
    )  # fmt: skip
    assert code == 0, err
    payload = json.loads(out.read_text(encoding="utf-8"))
    prior_only = payload["prior_determined"]
    assert prior_only == ["d7", "theta7", "a7", "alpha7"]  # the data leave 4 combinations free
    std = {p["name"]: p["std"] for p in payload["parameters"]}
    for name in prior_only:
        assert std[name] == pytest.approx(0.002, rel=0.02)  # the prior's own tolerance
    # the rank is the data's: 35 estimated, 31 determined by the seatings
    assert payload["rank"] == len([p for p in payload["parameters"] if p["estimated"]]) - 4


# ------------------------------------------------------------------- held by the set-up
def test_a_tracker_with_sockets_holds_what_no_measurement_fixes():
    # a tracker of unknown pose and free sockets: nothing ties the robot's base to a
    # world; theta1 used to be estimated (0.7 mrad, std 0.107 rad, rank 34 for 33)
    nominal = load_robot_chain("ur5").model
    true = perturb_model(nominal, rng=31)
    q = np.random.default_rng(33).uniform(-2, 2, (60, 6))
    tracked = simulate_measurements(
        true, q, measurement_frame=exp6(np.array([1.5, -0.4, 0.3, 0.1, -0.2, 2.0])),
        markers=[[0.0, 0.0, 0.08]], noise_position=5e-5, rng=1,
    )  # fmt: skip
    sockets = simulate_fixed_points(
        true, 2, 20, marker=[0, 0, 0.08], labels=("A", "B"), seating_noise=5e-5, rng=2
    )
    K = 1
    pts = np.vstack([tracked.points, np.full((sockets.n_samples, K, 3), np.nan)])
    data = MeasurementSet(
        np.vstack([tracked.q, sockets.q]), nominal.joint_names, pts,
        labels={"point": ("",) * tracked.n_samples + tuple(sockets.label("point"))},
        distances=sockets.distances,
    )  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(nominal, data)
    held = set(rigid_parameters(nominal))
    assert set(res.problem.gauge) == held == {"d1", "theta1"}
    assert not held & set(res.estimated_names)
    assert all(res.model.vector[nominal.parameter_names.index(n)] == nominal.vector[
        nominal.parameter_names.index(n)] for n in held)  # fmt: skip
    assert "held by the set-up: d1, theta1" in res.summary()


# ------------------------------------------------------------------- known distances
@pytest.mark.parametrize(
    ("distances", "needle"),
    [
        (["hole_0:hole_1=0.05", "hole_1:hole_0=0.06"], "different values"),
        (["hole_0:hole_1=0.05", "hole_1:hole_0=0.05"], "the same value"),
        (["hole_0:hole_1=0.05", "hole_0:hole_1=0.05"], "the same value"),
    ],
    ids=["reversed, another value", "reversed, same value", "same order"],
)
def test_a_distance_given_twice_is_refused_naming_the_option(tmp_path, distances, needle):
    args = [a for d in distances for a in ("--distance", d)]
    code, _, err = run(
        "calibrate", *PANDA, "--sockets", MUKCA / "panda_2" / "front_center", *args,
        "--result", tmp_path / "r.json",
    )  # fmt: skip
    refused(code, err, 2, "(--distance / distances)", "is given twice", needle)
    nothing_in(tmp_path, "r.json")


@pytest.mark.parametrize(
    ("distance", "exit_code", "needles"),
    [
        ("50", 3, ("Nothing identified", "no two points this robot reaches", "mm given as metres")),
        ("20", 3, ("Nothing identified", "no two points this robot reaches", "m apart")),
        ("0.3", 2, ("the nominal model puts the two points 0.05", "corrects millimetres")),
    ],
    ids=["mm as m", "beyond any robot", "far from the nominal"],
)
def test_a_distance_no_calibration_reaches_is_refused_before_the_fit(
    tmp_path, distance, exit_code, needles
):
    """A distance no two points of the robot's reach can span is "Nothing identified" (exit
    3, with the unit hint when it is one); one within reach but far from the nominal sockets
    is bad input (exit 2). `--distance hole_0:hole_1=50` (mm without --length-unit) used to
    end "diverged", exit 1, with a URDF whose joint 6 was at -23 m."""
    outs = ["--out", tmp_path / "cal.urdf", "--result", tmp_path / "r.json"]
    code, _, err = run(
        "calibrate", *PANDA, "--sockets", MUKCA / "panda_2" / "front_center",
        "--distance", f"hole_0:hole_1={distance}", *outs,
    )  # fmt: skip
    refused(
        code,
        err,
        exit_code,
        "known distance (--distance / distances)",
        "hole_0:front_center/hole_1",
        *needles,
    )
    nothing_in(tmp_path, "cal.urdf", "r.json")


def test_a_diverged_fit_writes_nothing(tmp_path, monkeypatch):
    """Status -4 (and the other failures) is not a calibration: nothing is written, exit 4."""
    import dataclasses

    import kalibrot_pin.solvers as solvers

    real = solvers.calibrate

    def diverging(*args, **kwargs):
        res = real(*args, **kwargs)
        return dataclasses.replace(res, success=False, status=-4, message="Diverged: a1 ...")

    monkeypatch.setattr(solvers, "calibrate", diverging)
    csv = tmp_path / "d.csv"
    nominal = load_robot_chain("ur5").model
    q = np.random.default_rng(0).uniform(-2, 2, (40, 6))
    write_measurements(csv, simulate_measurements(nominal, q, markers=[[0, 0, 0.1]]))
    outs = ["--out", tmp_path / "cal.urdf", "--result", tmp_path / "r.json"]
    code, _, err = run("calibrate", "--robot", "ur5", "--data", csv, *outs)
    refused(code, err, 4, "Diverged", "Nothing written.")
    nothing_in(tmp_path, "cal.urdf", "r.json")


# ------------------------------------------------------------------- too few contacts
def _plane_set(contacts):
    nominal = load_robot_chain("ur5").model
    data = simulate_plane_contacts(nominal, (0.0, 0.0, 1.0, 0.05), 12, rng=3)
    return nominal, data.subset(np.arange(contacts))


def test_a_plane_touched_twice_is_nothing_identified():
    nominal, data = _plane_set(2)
    with pytest.raises(InsufficientData, match=r"plane 'table' has 2 distinct configuration"):
        calibrate(nominal, data)


def test_collinear_contacts_are_refused():
    # a prismatic axis moves the probe along one line: the plane's tilt about it is free
    from kalibrot_pin.model import DHModel

    slider = DHModel([[0.0, 0.0, 0.1, 0.0], [0.3, 0.0, 0.2, 0.0]], "pr", joint_names=("z", "q"))
    q = np.c_[np.linspace(0.0, 0.2, 6), np.full(6, 0.4)]
    data = MeasurementSet(q, slider.joint_names, np.zeros((6, 0, 3)),
                          labels={"plane": ("table",) * 6})  # fmt: skip
    with pytest.raises(InsufficientData, match=r"plane 'table': its 6 contacts .* lie on one line"):
        calibrate(slider, data)


def test_a_socket_of_one_row_is_refused_not_counted_as_zero(tmp_path):
    # a `point` label on one row used to count 0 in the consistency and improve it
    folder = _sockets(tmp_path, lambda ls: ls)
    (folder / "hole_2.csv").write_text(
        (MUKCA / "panda_2" / "front_center" / "hole_0.csv").read_text().splitlines()[0] + "\n"
    )
    code, _, err = run(
        "calibrate", *PANDA, "--sockets", folder, "--distance", "hole_0:hole_1=0.050",
        "--result", tmp_path / "r.json",
    )  # fmt: skip
    refused(code, err, 3, "fixed point 'one/hole_2' has 1 distinct configuration")
    code, _, err = run(  # held out, too
        "calibrate", *PANDA, "--sockets", MUKCA / "panda_2" / "front_center", "--test-sockets",
        folder, "--distance", "hole_0:hole_1=0.050", "--result", tmp_path / "r.json",
    )  # fmt: skip
    refused(code, err, 3, "fixed point 'one/hole_2'")
    nothing_in(tmp_path, "r.json")


# ------------------------------------------------------------------- evaluate and view
@pytest.fixture(scope="module")
def head_camera(tmp_path_factory):
    """A TIAGo head-camera calibration written by the CLI (--out and --result)."""
    folder = tmp_path_factory.mktemp("tiago")
    code, _, err = run(
        "calibrate", "--urdf", FIGAROH / "tiago_hey5.urdf", "--tip", "hand_tool_link",
        "--sensor", "xtion_rgb_optical_frame", "--data",
        FIGAROH / "tiago_eye_hand_palhey5_401.csv", "--out", folder / "cal.urdf",
        "--result", folder / "r.json",
    )  # fmt: skip
    assert code == 0, err
    return folder


def test_evaluate_takes_the_calibrated_urdf_of_a_head_camera(head_camera):
    data = FIGAROH / "tiago_eye_hand_palhey5_401.csv"
    r = head_camera / "r.json"
    code, out, err = run("evaluate", "--urdf", head_camera / "cal.urdf", "--result", r,
                         "--data", data, "--json")  # fmt: skip
    assert code == 0, err
    via_urdf = json.loads(out)["calibrated"]
    code, out, _ = run("evaluate", "--result", r, "--data", data, "--json")
    assert code == 0 and json.loads(out)["calibrated"]["position_rms"] == via_urdf["position_rms"]
    saved = json.loads(r.read_text(encoding="utf-8"))
    assert via_urdf["position_rms"] == pytest.approx(saved["train"]["position_rms"], rel=1e-9)
    code, _, err = run("evaluate", "--urdf", head_camera / "cal.urdf", "--result", r,
                       "--sensor", "head_2_link", "--data", data)  # fmt: skip
    refused(code, err, 2, "--sensor head_2_link disagrees with", "robot.sensor.link")


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda p: p.pop("chains"), "chains.sensor: missing"),
        (lambda p: p["robot"]["sensor"]["joint_names"].reverse(), "disagree with robot.sensor"),
        (lambda p: p["robot"].pop("sensor"), "names neither as its sensor nor as a branch"),
        (lambda p: p["measurements"][0].update(sensor_chains=["head"]), "chain 'head'"),
        (lambda p: p["measurements"][0].update(kind="laser"), "unknown measurement kind"),
    ],
    ids=["chains missing", "sensor joints altered", "robot.sensor missing",
         "model's chain altered", "unknown kind"],
)  # fmt: skip
def test_view_and_evaluate_refuse_an_altered_tree_result(head_camera, tmp_path, edit, needle):
    payload = json.loads((head_camera / "r.json").read_text(encoding="utf-8"))
    edit(payload)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(payload), encoding="utf-8")
    data = FIGAROH / "tiago_eye_hand_palhey5_401.csv"
    code, _, err = run("view", "--urdf", FIGAROH / "tiago_hey5.urdf", "--result", bad,
                       "--data", data, "--html", tmp_path / "s.html")  # fmt: skip
    refused(code, err, 2, needle)
    nothing_in(tmp_path, "s.html")
    code, _, err = run("evaluate", "--result", bad, "--data", data)
    refused(code, err, 2, needle)


@pytest.fixture(scope="module")
def sockets_result(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sockets")
    code, _, err = run(
        "calibrate", *PANDA, "--sockets", MUKCA / "panda_2" / "front_center", "--distance",
        "hole_0:hole_1=0.050", "--result", folder / "r.json",
    )  # fmt: skip
    assert code == 0, err
    return folder / "r.json"


def test_evaluate_judges_the_sockets_figures_by_the_noise_limit(sockets_result, tmp_path):
    # joint values in degrees gave a consistency of 514 mm, exit 0
    deg = tmp_path / "deg"
    deg.mkdir()
    for hole in ("hole_0", "hole_1"):
        q = np.loadtxt(MUKCA / "panda_2" / "front_left" / f"{hole}.csv", delimiter=",")
        np.savetxt(deg / f"{hole}.csv", np.degrees(q), delimiter=",")
    code, out, err = run("evaluate", "--result", sockets_result, "--sockets", deg)
    refused(code, err, 4, "consistency", "far beyond any plausible sensor noise")
    code, _, err = run(
        "evaluate", "--result", sockets_result, "--sockets", MUKCA / "panda_2" / "front_left",
        "--distance", "hole_0:hole_1=0.050", "--distance", "hole_1:hole_0=0.060",
    )  # fmt: skip
    refused(code, err, 2, "is given twice")


def test_view_refuses_a_non_unit_plane_normal(tmp_path):
    nominal = load_robot_chain("ur5").model
    data = simulate_plane_contacts(nominal, (0.0, 0.0, 1.0, 0.05), 30, rng=4)
    csv = tmp_path / "p.csv"
    write_measurements(csv, data)
    r = tmp_path / "r.json"
    code, _, err = run("calibrate", "--robot", "ur5", "--data", csv, "--result", r)
    assert code in (0, 4), err
    if not r.exists():
        pytest.skip("the plane calibration was refused; nothing to edit")
    payload = json.loads(r.read_text(encoding="utf-8"))
    label = next(iter(payload["planes"]))
    payload["planes"][label]["normal"] = [0.0, 0.0, 2.0]
    r.write_text(json.dumps(payload), encoding="utf-8")
    code, _, err = run("view", "--robot", "ur5", "--result", r, "--html", tmp_path / "s.html")
    refused(code, err, 2, f"planes.{label}.normal: not a unit normal")


def test_plan_refuses_a_socket_twice_and_a_non_unit_plane(tmp_path):
    code, _, err = run(
        "plan",
        "--robot",
        "panda",
        "--count",
        "20",
        "--measure",
        "fixed-points",
        "--socket-positions",
        "0.5,0,0.3;0.5,0,0.3",
        "--out",
        tmp_path / "p.csv",
    )
    refused(code, err, 2, "--socket-positions: sockets 1 and 2 are the same place")
    code, _, err = run(
        "plan",
        "--robot",
        "panda",
        "--count",
        "20",
        "--measure",
        "plane",
        "--plane",
        "0,0,2,0.1",
        "--out",
        tmp_path / "p.csv",
    )
    refused(code, err, 2, "--plane: the normal (0, 0, 2) has length 2")
    nothing_in(tmp_path, "p.csv")


def test_the_published_folder_is_read_as_published(tmp_path):
    """panda_3 as its authors publish it: the flange-pose files are not sockets."""
    shutil.copytree(MUKCA / "panda_3" / "frontcenter", tmp_path / "frontcenter")
    code, out, err = run(
        "calibrate",
        *PANDA,
        "--sockets",
        tmp_path / "frontcenter",
        "--distance",
        "hole_0:hole_1=0.050",
        "--result",
        tmp_path / "r.json",
    )
    assert code == 0, err
    assert json.loads((tmp_path / "r.json").read_text())["train"]["n_samples"] == 68

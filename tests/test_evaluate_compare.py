"""``evaluate`` answers "did calibration help?": the nominal and the calibrated model side by side.

Oracles (issue 23, must-show 2), on a simulated UR5 (the demo), the shared TIAGo head-camera
data and the MUKCa sockets:

* the calibrated figure is Pinocchio's prediction from the URDF ``calibrate --out`` wrote
  and RESULT.json's sensor frame and markers (and ``q + c tau`` with its joint compliance,
  ``tau`` Pinocchio's gravity torques of the inertial model), to 1e-6 relative;
* the nominal figure is an independent fit of the sensor frame (or the camera mount, or the
  fixed points) and the markers on the nominal Pinocchio model by
  ``scipy.optimize.least_squares`` on the training data, predicting the new data, to 1e-6
  relative.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import FIGAROH, MUKCA
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from kalibrot_pin.cli import main
from kalibrot_pin.data.csv import read_measurements
from kalibrot_pin.urdf import load_robot_chain

REL = 1e-6
UR5_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
              "wrist_2_joint", "wrist_3_joint"]  # fmt: skip
TIAGO_URDF = FIGAROH / "tiago_hey5.urdf"
TIAGO_CSV = FIGAROH / "tiago_eye_hand_palhey5_401.csv"
TIAGO_JOINTS = [f"arm_{i}_joint" for i in range(1, 8)] + ["head_1_joint", "head_2_joint"]
CAMERA, HAND = "xtion_rgb_optical_frame", "hand_tool_link"
PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def evaluate_json(capsys: pytest.CaptureFixture[str], *args: object) -> dict:
    code, out, err = run(capsys, "evaluate", *args, "--json")
    assert code == 0, err
    return json.loads(out)


# ----------------------------------------------------------------------- the oracle
def frame_poses(urdf: Path | str, frame: str, joints: list[str], q: np.ndarray) -> np.ndarray:
    """``oMf[frame]`` (M, 4, 4) by Pinocchio, the joints not in ``joints`` at zero."""
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    fid = model.getFrameId(frame)
    assert fid < model.nframes, frame
    idx = [model.joints[model.getJointId(j)].idx_q for j in joints]
    out = np.empty((q.shape[0], 4, 4))
    for m in range(q.shape[0]):  # the oracle, one configuration at a time
        x = pin.neutral(model)
        x[idx] = q[m]
        pin.framesForwardKinematics(model, data, x)
        out[m] = data.oMf[fid].homogeneous
    return out


def pose(value: dict) -> np.ndarray:
    """RESULT.json ``{"xyz", "quat_xyzw"}`` -> (4, 4)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(value["quat_xyzw"]).as_matrix()
    T[:3, 3] = value["xyz"]
    return T


def rigid(x: np.ndarray) -> np.ndarray:
    """(4, 4) of a rotation vector x[:3] and a translation x[3:6]."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix()
    T[:3, 3] = x[3:6]
    return T


def points_of(T: np.ndarray, marker: np.ndarray) -> np.ndarray:
    """Points (M, 3) of ``marker`` (3,) in the frames ``T`` (M, 4, 4)."""
    return T[:, :3, :3] @ marker + T[:, :3, 3]


def kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rigid (4, 4) that maps points ``a`` (M, 3) onto ``b`` (M, 3) best."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return np.vstack([np.hstack([R, (cb - R @ ca)[:, None]]), [0, 0, 0, 1]])


def rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def fit_frame_and_marker(tips: np.ndarray, measured: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sensor frame (4, 4) and marker (3,) fitted by least squares: p = T tips m."""
    start = kabsch(tips[:, :3, 3], measured)
    x0 = np.concatenate([Rotation.from_matrix(start[:3, :3]).as_rotvec(), start[:3, 3], [0, 0, 0]])

    def residuals(x: np.ndarray) -> np.ndarray:
        return (points_of(rigid(x) @ tips, x[6:]) - measured).ravel()

    fit = least_squares(residuals, x0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return rigid(fit.x), fit.x[6:]


# ------------------------------------------------------------------------ UR5 (demo)
@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("demo") / "kalibrot-demo"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["demo", "--out", str(folder), "--no-report"]) == 0
    return folder


def test_ur5_before_and_after_against_pinocchio_and_an_independent_fit(demo, capsys):
    result = demo / "result.json"
    out = evaluate_json(capsys, "--result", result, "--data", demo / "test.csv")
    payload = json.loads(result.read_text(encoding="utf-8"))
    train = read_measurements(demo / "train.csv", joint_names=UR5_JOINTS)
    test = read_measurements(demo / "test.csv", joint_names=UR5_JOINTS)
    # the calibrated model: the exported URDF and RESULT.json's frame and marker
    T = pose(payload["measurement_frame"]) @ frame_poses(
        demo / "ur5_calibrated.urdf", "tool0", UR5_JOINTS, test.q
    )
    marker = np.array(payload["markers"][0]["xyz"])
    cal = out["calibrated"]
    assert cal["position_rms"] == pytest.approx(
        rms(points_of(T, marker) - test.points[:, 0]), rel=REL
    )
    assert "calibrated model of" in cal["model"] and str(result) in cal["model"]
    # the nominal model: scipy fits frame and marker on the nominal URDF and the training data
    nominal_urdf = load_robot_chain("ur5").urdf_path
    tips = frame_poses(nominal_urdf, "tool0", UR5_JOINTS, train.q)
    frame, m = fit_frame_and_marker(tips, train.points[:, 0])
    before = rms(points_of(frame @ tips, m) - train.points[:, 0])
    assert payload["nominal"]["train"]["position_rms"] == pytest.approx(before, rel=REL)
    T0 = frame @ frame_poses(nominal_urdf, "tool0", UR5_JOINTS, test.q)
    e0 = points_of(T0, m) - test.points[:, 0]
    nom = out["nominal"]
    assert nom["position_rms"] == pytest.approx(rms(e0), rel=REL)
    assert nom["max_position_error"] == pytest.approx(np.linalg.norm(e0, axis=1).max(), rel=REL)
    for k, axis in enumerate("xyz"):
        assert nom["rms"][axis] == pytest.approx(np.sqrt(np.mean(e0[:, k] ** 2)), rel=REL)
    assert "robot:ur5" in nom["model"] and "nominal robot" in nom["model"]
    assert "sensor frame and marker 1 fitted" in nom["setup"]
    # against the noise level the fit estimated: RMS / (sqrt(3) sigma)
    sigma = payload["variance_components"]["sigma"][0]
    assert cal["noise_ratio"]["position"] == pytest.approx(
        cal["position_rms"] / (math.sqrt(3) * sigma), rel=1e-12
    )
    assert nom["noise_ratio"]["position"] > 20 * cal["noise_ratio"]["position"]
    assert out["verdict"] == "better" and out["verdict_rows"] == test.n_samples


def test_ur5_text_names_both_models_in_mm(demo, capsys):
    code, text, err = run(capsys, "evaluate", "--result", demo / "result.json", "--data",
                          demo / "test.csv")  # fmt: skip
    assert code == 0, err
    out = evaluate_json(capsys, "--result", demo / "result.json", "--data", demo / "test.csv")
    line = next(x for x in text.splitlines() if x.strip().startswith("position RMS [mm]"))
    nom, cal = (float(v) for v in line.split()[-2:])
    assert nom == pytest.approx(out["nominal"]["position_rms"] * 1e3, abs=1e-4)
    assert cal == pytest.approx(out["calibrated"]["position_rms"] * 1e3, abs=1e-4)
    x_line = next(x for x in text.splitlines() if x.strip().startswith("x RMS [mm]"))
    assert float(x_line.split()[-1]) == pytest.approx(out["calibrated"]["rms"]["x"] * 1e3, abs=1e-4)
    assert "MSE" not in text and "mm^2 on average" in text
    assert "verdict: better:" in text and "noise level estimated by the fit: position" in text


@pytest.mark.parametrize("option", ["nominal-urdf", "robot", "calibrated-urdf"])
def test_ur5_a_robot_option_is_recognised_and_named(demo, capsys, option):
    base = ["--result", demo / "result.json", "--data", demo / "test.csv"]
    plain = evaluate_json(capsys, *base)
    given = {
        "nominal-urdf": ["--urdf", load_robot_chain("ur5").urdf_path],
        "robot": ["--robot", "ur5"],
        "calibrated-urdf": ["--urdf", demo / "ur5_calibrated.urdf"],
    }[option]
    out = evaluate_json(capsys, *given, *base)
    which = "calibrated" if option == "calibrated-urdf" else "nominal"
    assert str(given[1]) in out[which]["model"] and f"the {which}" in out[which]["model"]
    other = "nominal" if which == "calibrated" else "calibrated"
    assert str(given[1]) not in out[other]["model"]
    for key in ("nominal", "calibrated"):  # evaluated as what it is: the same figures
        assert out[key]["position_rms"] == pytest.approx(plain[key]["position_rms"], rel=1e-12)


def test_ur5_another_robot_is_refused_saying_what_it_is(demo, capsys):
    code, _, err = run(capsys, "evaluate", "--urdf", demo / "ur5_true.urdf", "--result",
                       demo / "result.json", "--data", demo / "test.csv")  # fmt: skip
    assert code == 2 and "Traceback" not in err
    assert "is neither the calibrated model of" in err and "nor its nominal robot" in err
    assert "from the calibrated model's" in err and "from the nominal model's" in err
    assert "robot.source 'robot:ur5'" in err


def test_ur5_joints_missing_is_one_clear_error(demo, capsys, tmp_path):
    lines = (demo / "test.csv").read_text(encoding="utf-8").splitlines()
    k = lines[0].split(",").index("elbow_joint")
    cut = [",".join(c for i, c in enumerate(line.split(",")) if i != k) for line in lines]
    bad = tmp_path / "no_elbow.csv"
    bad.write_text("\n".join(cut) + "\n", encoding="utf-8")
    code, out, err = run(capsys, "evaluate", "--result", demo / "result.json", "--data", bad)
    assert code == 2 and "Traceback" not in err and out == ""
    assert "no_elbow.csv" in err and "elbow_joint" in err


def test_an_old_result_says_the_nominal_is_not_recorded(demo, capsys, tmp_path):
    payload = json.loads((demo / "result.json").read_text(encoding="utf-8"))
    del payload["nominal"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(payload), encoding="utf-8")
    code, text, err = run(capsys, "evaluate", "--result", old, "--data", demo / "test.csv")
    assert code == 0, err
    assert "nominal: not recorded in this RESULT.json (written by an older version" in text
    assert "verdict: none" in text
    out = evaluate_json(capsys, "--result", old, "--data", demo / "test.csv")
    assert out["nominal"]["position_rms"] is None and out["verdict"] is None
    assert "robot:ur5" in out["nominal"]["model"]
    assert out["calibrated"]["position_rms"] > 0
    # the nominal URDF is still recognised (by robot.source) and named, not evaluated
    out = evaluate_json(capsys, "--robot", "ur5", "--result", old, "--data", demo / "test.csv")
    assert "--robot" in out["nominal"]["model"] and out["nominal"]["position_rms"] is None


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda n: n["markers"].pop(), "nominal.markers: expected 1 poses"),
        (lambda n: n["model"]["joint_names"].reverse(), "nominal.model.joint_names"),
        (lambda n: n["measurement_frame"].update(quat_xyzw=[0, 0, 0, 2]), "not a unit quaternion"),
        (lambda n: n.update(chains={"sensor": {}}), "nominal.chains: expected the chains []"),
    ],
    ids=["markers", "joints", "frame", "chains"],
)
def test_a_broken_nominal_entry_is_one_clear_error(demo, capsys, tmp_path, edit, needle):
    payload = json.loads((demo / "result.json").read_text(encoding="utf-8"))
    edit(payload["nominal"])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(payload), encoding="utf-8")
    code, out, err = run(capsys, "evaluate", "--result", bad, "--data", demo / "test.csv")
    assert code == 2 and "Traceback" not in err and out == ""
    assert f"{bad}: " in err and needle in err


def test_the_verdict_follows_its_rule(demo, capsys, tmp_path):
    """Nominal and calibrated swapped: worse; the calibrated model as its own nominal: no
    better (the rows' paired differences are all zero)."""
    payload = json.loads((demo / "result.json").read_text(encoding="utf-8"))
    swapped = json.loads(json.dumps(payload))
    nominal = payload["nominal"]
    for key in ("model", "measurement_frame", "markers"):
        swapped[key], swapped["nominal"][key] = nominal[key], payload[key]
    path = tmp_path / "swapped.json"
    path.write_text(json.dumps(swapped), encoding="utf-8")
    out = evaluate_json(capsys, "--result", path, "--data", demo / "test.csv")
    assert out["verdict"] == "worse"
    assert out["verdict_difference"] < -2 * out["verdict_standard_error"]
    same = json.loads(json.dumps(payload))
    for key in ("model", "measurement_frame", "markers"):
        same["nominal"][key] = payload[key]
    path = tmp_path / "same.json"
    path.write_text(json.dumps(same), encoding="utf-8")
    out = evaluate_json(capsys, "--result", path, "--data", demo / "test.csv")
    assert out["verdict"] == "no better" and out["verdict_difference"] == 0.0
    assert "2 standard errors" in out["verdict_rule"]


# ----------------------------------------------------------------- TIAGo (FIGAROH data)
@pytest.fixture(scope="module")
def tiago(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("tiago")
    lines = TIAGO_CSV.read_text(encoding="utf-8").splitlines()
    (folder / "train.csv").write_text("\n".join(lines[:301]) + "\n", encoding="utf-8")
    (folder / "test.csv").write_text("\n".join([lines[0], *lines[301:]]) + "\n", encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(["calibrate", "--urdf", str(TIAGO_URDF), "--tip", HAND, "--sensor", CAMERA,
                     "--data", str(folder / "train.csv"), "--out", str(folder / "cal.urdf"),
                     "--result", str(folder / "r.json"), "--quiet"])  # fmt: skip
    assert code == 0
    return folder


def _tiago_data(path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_measurements(path, joint_names=TIAGO_JOINTS)


def test_tiago_before_and_after_against_pinocchio_and_an_independent_fit(tiago, capsys):
    result = tiago / "r.json"
    out = evaluate_json(capsys, "--result", result, "--data", tiago / "test.csv")
    payload = json.loads(result.read_text(encoding="utf-8"))
    train, test = _tiago_data(tiago / "train.csv"), _tiago_data(tiago / "test.csv")

    def seen(urdf: Path, q: np.ndarray, mount: np.ndarray) -> np.ndarray:
        """The hand in the camera frame: inv(oMf[camera] mount) oMf[hand]."""
        cam = frame_poses(urdf, CAMERA, TIAGO_JOINTS, q) @ mount
        return np.linalg.inv(cam) @ frame_poses(urdf, HAND, TIAGO_JOINTS, q)

    # the calibrated model: its URDF (the camera mount patched in), RESULT.json's marker
    marker = np.array(payload["markers"][0]["xyz"])
    e = points_of(seen(tiago / "cal.urdf", test.q, np.eye(4)), marker) - test.points[:, 0]
    assert out["calibrated"]["position_rms"] == pytest.approx(rms(e), rel=REL)
    # the nominal model: scipy fits the camera mount (6) and the marker (3) on the nominal URDF
    cam = frame_poses(TIAGO_URDF, CAMERA, TIAGO_JOINTS, train.q)
    hand = frame_poses(TIAGO_URDF, HAND, TIAGO_JOINTS, train.q)

    def residuals(x: np.ndarray) -> np.ndarray:
        T = np.linalg.inv(cam @ rigid(x)) @ hand
        return (points_of(T, x[6:]) - train.points[:, 0]).ravel()

    fit = least_squares(residuals, np.zeros(9), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    before = float(np.sqrt(np.mean(fit.fun.reshape(-1, 3) ** 2) * 3))
    assert payload["nominal"]["train"]["position_rms"] == pytest.approx(before, rel=REL)
    e0 = points_of(seen(TIAGO_URDF, test.q, rigid(fit.x)), fit.x[6:]) - test.points[:, 0]
    assert out["nominal"]["position_rms"] == pytest.approx(rms(e0), rel=REL)
    assert out["nominal"]["position_rms"] > 0.02  # the nominal robot: about 25 mm
    assert out["calibrated"]["position_rms"] < 0.5 * out["nominal"]["position_rms"]
    assert out["verdict"] == "better"
    assert "sensor mount and marker 1 fitted" in out["nominal"]["setup"]
    # positions only were fitted: the rotations are not compared, and it says so
    assert (
        out["calibrated"]["orientation_rms"] is None and out["nominal"]["orientation_rms"] is None
    )
    assert any("rotations not compared" in n for n in out["notes"])


def test_tiago_the_original_urdf_is_the_nominal_robot(tiago, capsys):
    base = ["--result", tiago / "r.json", "--data", tiago / "test.csv"]
    plain = evaluate_json(capsys, *base)
    out = evaluate_json(capsys, "--urdf", TIAGO_URDF, "--tip", HAND, *base)
    assert str(TIAGO_URDF) in out["nominal"]["model"] and "robot.source" in out["nominal"]["model"]
    assert out["nominal"]["position_rms"] == pytest.approx(plain["nominal"]["position_rms"])
    out = evaluate_json(capsys, "--urdf", tiago / "cal.urdf", *base)
    assert str(tiago / "cal.urdf") in out["calibrated"]["model"]


# ------------------------------------------------------------------------ MUKCa sockets
@pytest.fixture(scope="module")
def mukca(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """panda_1 trained on `front` with the defaults, and with joint compliance."""
    folder = tmp_path_factory.mktemp("mukca")
    for tag, extra in (("", []), ("_c", ["--model", "compliance"])):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            code = main(["calibrate", "--urdf", str(MUKCA / "panda.urdf"), "--tip", "ball_link",
                         "--sockets", str(MUKCA / "panda_1" / "front"), "--distance",
                         "hole_0:hole_1=0.050", "--inertias", "panda", *extra,
                         "--out", str(folder / f"cal{tag}.urdf"),
                         "--result", str(folder / f"r{tag}.json"), "--quiet"])  # fmt: skip
        assert code == 0
    return folder


def _holes(placement: str) -> list[np.ndarray]:
    return [np.loadtxt(MUKCA / "panda_1" / placement / f"hole_{k}.csv", delimiter=",")
            for k in (0, 1)]  # fmt: skip


def _socket_figures(points: list[np.ndarray]) -> tuple[float, float]:
    """(consistency, |distance error|) [m] of the predicted points of two sockets."""
    cons = np.mean([np.mean(np.linalg.norm(p - p.mean(axis=0), axis=1)) for p in points])
    dist = np.linalg.norm(points[0].mean(axis=0) - points[1].mean(axis=0)) - 0.050
    return float(cons), abs(float(dist))


def _gravity(q: np.ndarray) -> np.ndarray:
    """Pinocchio's gravity torques (M, 7) of example-robot-data's Panda (robot:panda)."""
    model = pin.buildModelFromUrdf(str(load_robot_chain("panda").urdf_path))
    data = model.createData()
    idx = [model.joints[model.getJointId(j)].idx_v for j in PANDA_JOINTS]
    iq = [model.joints[model.getJointId(j)].idx_q for j in PANDA_JOINTS]
    out = np.empty_like(q)
    for m in range(q.shape[0]):
        x = pin.neutral(model)
        x[iq] = q[m]
        out[m] = pin.computeGeneralizedGravity(model, data, x)[idx]
    return out


@pytest.mark.parametrize("tag", ["", "_c"], ids=["defaults", "compliance"])
def test_mukca_before_and_after_against_pinocchio_and_an_independent_fit(mukca, capsys, tag):
    result = mukca / f"r{tag}.json"
    out = evaluate_json(capsys, "--result", result, "--sockets", MUKCA / "panda_1" / "right",
                        "--distance", "hole_0:hole_1=0.050")  # fmt: skip
    payload = json.loads(result.read_text(encoding="utf-8"))
    marker = np.array(payload["markers"][0]["xyz"])
    c = payload.get("compliance", {}).get("joints")
    assert (c is not None) == (tag == "_c")
    # the calibrated model: its URDF, RESULT.json's marker, q + c tau
    pred = []
    for q in _holes("right"):
        if c is not None:
            q = q + _gravity(q) * np.array([c[j] for j in PANDA_JOINTS])
        T = frame_poses(mukca / f"cal{tag}.urdf", "ball_link", PANDA_JOINTS, q)
        pred.append(points_of(T, marker))
    cons, dist = _socket_figures(pred)
    cal = out["calibrated"]["metrics"]
    assert cal["consistency"] == pytest.approx(cons, rel=REL)
    assert cal["distance_error"] == pytest.approx(dist, rel=REL)
    # the nominal model: scipy fits the marker and both sockets on the training placement,
    # the cost of the calibration: its weights, the distance row divided by its accuracy
    w = dict(zip(payload["weight_components"], payload["weights"], strict=True))
    std = next(m["std"] for m in payload["measurements"] if m["kind"] == "distance")
    tips = [
        frame_poses(MUKCA / "panda.urdf", "ball_link", PANDA_JOINTS, q) for q in _holes("front")
    ]

    def residuals(x: np.ndarray) -> np.ndarray:
        p = [points_of(T, x[:3]) - x[3 + 3 * k : 6 + 3 * k] for k, T in enumerate(tips)]
        d = np.linalg.norm(x[3:6] - x[6:9]) - 0.050
        return np.concatenate([np.sqrt(w["fixed_point"]) * np.concatenate(p).ravel(),
                               [np.sqrt(w["distance"]) * d / std]])  # fmt: skip

    start = np.concatenate([np.zeros(3), *[T[:, :3, 3].mean(axis=0) for T in tips]])
    fit = least_squares(residuals, start, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    train_cons, _ = _socket_figures([points_of(T, fit.x[:3]) for T in tips])
    assert payload["nominal"]["train"]["metrics"]["consistency"] == pytest.approx(
        train_cons, rel=REL
    )
    nominal = [
        points_of(frame_poses(MUKCA / "panda.urdf", "ball_link", PANDA_JOINTS, q), fit.x[:3])
        for q in _holes("right")
    ]
    cons0, dist0 = _socket_figures(nominal)
    nom = out["nominal"]["metrics"]
    assert nom["consistency"] == pytest.approx(cons0, rel=REL)
    assert nom["distance_error"] == pytest.approx(dist0, rel=REL)
    assert "marker 1 and fixed points fitted" in out["nominal"]["setup"]
    assert out["verdict"] == "better" and out["verdict_figure"] == "consistency"
    sigma = dict(zip(payload["variance_components"]["groups"],
                     payload["variance_components"]["sigma"], strict=True))["fixed_point"]  # fmt: skip
    assert out["calibrated"]["noise_ratio"]["fixed_point"] == pytest.approx(
        cal["consistency"] / (math.sqrt(8 / math.pi) * sigma), rel=1e-12
    )


def test_mukca_text_shows_both_models_consistency_and_distance(mukca, capsys):
    code, text, err = run(capsys, "evaluate", "--result", mukca / "r.json", "--sockets",
                          MUKCA / "panda_1" / "right", "--distance", "hole_0:hole_1=0.050")  # fmt: skip
    assert code == 0, err
    rows = {line.split("[mm]")[0].strip(): line.split("[mm]")[1].split()
            for line in text.splitlines() if "[mm]" in line}  # fmt: skip
    assert len(rows["consistency"]) == 2 and len(rows["distance error (mean |error|)"]) == 2
    assert float(rows["consistency"][0]) > 10 * float(rows["consistency"][1])
    assert "consistency right/hole_0" in rows

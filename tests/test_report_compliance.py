"""The report and the viewer of a calibration that chose its model and fitted joint compliance.

* The report's first screen shows the model selection (issue 22 item 3): every candidate
  with its k-fold held-out figure, its standard error over the folds, its difference from
  the best with the paired standard error, the chosen one and why; the numbers are
  RESULT.json's. When even the chosen model predicts worse than the nominal robot (written
  with ``--keep-worse``), the verdict says so.
* It shows the joint compliances (issue 22 item 1): per joint ``c ± 1σ`` as RESULT.json has
  it, the stiffness ``-1/c`` when ``|c| > 2σ``, the joints the data cannot tell held, the
  inertial model and the payload, and that the URDF stays geometric.
* ``view`` and the library's scene draw the calibrated robot at ``q + c·τ(q)`` (``τ`` from
  Pinocchio's ``computeGeneralizedGravity`` on the inertial model, here the oracle), and its
  predictions there.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")
pytest.importorskip("meshcat")
umsgpack = pytest.importorskip("umsgpack")

from kalibrot_pin.cli import main  # noqa: E402
from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements  # noqa: E402
from kalibrot_pin.data.csv import write_measurements  # noqa: E402
from kalibrot_pin.model import forward_kinematics  # noqa: E402
from kalibrot_pin.report import write_report  # noqa: E402
from kalibrot_pin.urdf import gravity_model, load_robot_chain, load_robot_description  # noqa: E402

ROOT = Path(__file__).resolve().parent
MUKCA = ROOT / "data" / "mukca"


def _quiet_main(args: list[object]) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return main([str(a) for a in args])


def _cells(text: str, table_class: str) -> list[list[str]]:
    m = re.search(rf'<table class="{table_class}">(.*?)</table>', text, re.S)
    assert m, f"no table {table_class}"
    rows = re.findall(r"<tr[^>]*>(.*?)</tr>", m.group(1), re.S)
    return [re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", r, re.S) for r in rows]


def _numbers(cell: str) -> list[float]:
    return [float(v) for v in re.findall(r"[-+]?\d+(?:\.\d+)?", cell.replace("−", "-"))]


# --------------------------------------------------------------------------- MUKCa
@pytest.fixture(scope="module")
def mukca(tmp_path_factory):
    """MUKCa's panda_2 with the defaults (sockets, the 50 mm distance, --inertias panda):
    the selection runs and keeps the geometry and the compliances."""
    out = tmp_path_factory.mktemp("mukca")
    robot = MUKCA / "panda_2"
    code = _quiet_main([
        "calibrate", "--urdf", MUKCA / "panda.urdf", "--tip", "ball_link",
        "--sockets", robot / "front_center", "--test-sockets", robot / "front_left",
        robot / "high", "--distance", "hole_0:hole_1=0.050", "--inertias", "panda",
        "--result", out / "r.json", "--report", out / "report", "--quiet",
    ])  # fmt: skip
    assert code == 0
    payload = json.loads((out / "r.json").read_text(encoding="utf-8"))
    return payload, (out / "report" / "index.html").read_text(encoding="utf-8"), out


def test_the_selection_table_is_result_jsons(mukca):
    payload, text, _ = mukca
    sel = payload["selection"]
    assert sel["chosen"] == "geometry + compliance"
    rows = _cells(text, "selection")
    header, body = rows[0], rows[1:]
    assert header[2] == f"{sel['k']}-fold held-out fixed-point consistency [mm]"
    assert len(body) == len(sel["candidates"]) + 1  # and the nominal robot
    folds = {c["name"]: np.array(c["folds"]) for c in sel["candidates"]}
    means = {k: float(v.mean()) for k, v in folds.items()}
    best = min(means, key=means.__getitem__)
    for row, c in zip(body, sel["candidates"], strict=False):
        assert row[0] == c["name"] and row[1] == c["description"].replace("'", "&#x27;")
        assert float(row[2]) == pytest.approx(c["score"] * 1e3, rel=5e-4)
        se = np.std(folds[c["name"]], ddof=1) / np.sqrt(sel["k"])  # over the folds
        assert float(row[3]) == pytest.approx(se * 1e3, rel=0.05)
        assert ("chosen" in row[5]) == c["chosen"]
        if c["name"] == best:
            assert row[4] == "best"
        else:  # the paired difference the one-standard-error rule compares
            d = folds[c["name"]] - folds[best]
            diff, paired = _numbers(row[4])
            assert diff == pytest.approx(d.mean() * 1e3, rel=0.02)
            assert paired == pytest.approx(np.std(d, ddof=1) / np.sqrt(sel["k"]) * 1e3, rel=0.06)
    nominal = body[-1]
    assert nominal[0] == "nominal robot"
    assert float(nominal[2]) == pytest.approx(sel["nominal"] * 1e3, rel=5e-4)
    # in plain words, on the first screen next to the verdict, with the rule's reason
    assert (
        "Chosen by 5-fold cross-validation over configurations (each fold holds out rows): "
        "<strong>geometry + compliance</strong>" in text
    )
    assert text.index('id="verdict"') < text.index('id="selection"') < text.index('id="errors"')
    assert "one-standard-error rule" in text and sel["reason"] in text.replace("&#x27;", "'")


def test_the_compliance_table_is_result_jsons(mukca):
    payload, text, _ = mukca
    params = {p["name"]: p for p in payload["parameters"] if p["name"].startswith("compliance_")}
    body = _cells(text, "compliance")[1:]
    assert [r[0] for r in body] == list(payload["compliance"]["joints"])
    weak, shown = set(payload["weak"]), 0
    assert weak  # joint 1 (vertical axis) and joint 7 carry (almost) no torque
    for joint, c_cell, k_cell in body:
        p = params[f"compliance_{joint}"]
        assert p["joint"] == joint
        if p["name"] in weak:
            assert c_cell == "held (the data cannot tell)" and not p["estimated"]
            continue
        c, std = p["final"], p["std"]
        assert c == pytest.approx(payload["compliance"]["joints"][joint])
        value, s = _numbers(c_cell)[:2]  # in µrad/(N·m)
        assert value == pytest.approx(c * 1e6, abs=0.06 * std * 1e6)  # two digits of the std
        assert s == pytest.approx(std * 1e6, rel=0.06)
        if abs(c) > 2 * std:  # the stiffness -1/c [kN·m/rad] and its first-order std
            k, k_std = _numbers(k_cell)[:2]
            assert k == pytest.approx(-1.0 / c / 1e3, abs=0.06 * std / c**2 / 1e3)
            assert k_std == pytest.approx(std / c**2 / 1e3, rel=0.06)
            shown += 1
        else:
            assert k_cell.startswith("not significant")
    assert shown >= 2  # joints 3 and 4 sag significantly on this Panda (issue 22)
    reason = next(iter(payload["weak"].values()))
    assert f"Held: {reason}." in text.replace("&#x27;", "'")
    assert "<code>robot:panda</code>" in text and "Payload: none." in text
    assert "The calibrated URDF stays geometric: no URDF tag holds a compliance." in text
    assert text.index('id="urdf"') < text.index('id="compliance"') < text.index("<h2>Figures")


def test_a_payload_is_named_with_its_mass_and_centre(mukca):
    payload, _, out = mukca
    record = dict(payload)
    inertias = {**payload["compliance"]["inertias"],
                "payload": {"mass": 2.0, "com": [0.0, 0.01, 0.05], "link": "ball_link"}}  # fmt: skip
    record["compliance"] = {**payload["compliance"], "inertias": inertias}
    record["payload"] = {"mass": 2.0, "com": [0.0, 0.01, 0.05]}
    files = write_report(out / "with-payload", record, scene=False)
    text = files.index.read_text(encoding="utf-8")
    assert "Payload: 2.00 kg, centre of mass (0, 10.0, 50.0) mm in <code>ball_link</code>." in text


def test_a_calibration_worse_than_nominal_says_so(tmp_path):
    """The true robot is the nominal one: even the chosen model predicts held-out data
    worse; written with --keep-worse, the report's verdict and the table say so."""
    nominal = load_robot_chain("ur5").model
    data = simulate_measurements(nominal, random_configurations(nominal, 24, rng=1),
                                 markers=[[0, 0, 0.1]], noise_position=1e-3, rng=11)  # fmt: skip
    csv = write_measurements(tmp_path / "d.csv", data)
    code = _quiet_main(["calibrate", "--robot", "ur5", "--data", csv, "--result",
                        tmp_path / "r.json", "--report", tmp_path / "rep", "--keep-worse",
                        "--quiet"])  # fmt: skip
    assert code == 0
    sel = json.loads((tmp_path / "r.json").read_text(encoding="utf-8"))["selection"]
    assert sel["worse_than_nominal"]
    text = (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")
    assert 'class="verdict poor"' in text
    chosen = next(c for c in sel["candidates"] if c["chosen"])
    warning = re.search(r'<ul id="warnings"[^>]*><li>(Worse than nominal[^<]*)</li>', text)
    assert warning and chosen["name"] in warning.group(1)
    figures = _numbers(warning.group(1).split("(")[-1])
    assert figures[0] == pytest.approx(chosen["score"] * 1e3, rel=5e-4)
    assert figures[1] == pytest.approx(sel["nominal"] * 1e3, rel=5e-4)
    assert figures[0] > figures[1]
    assert '<p class="worse">' in text and "--keep-worse" in text


# --------------------------------------------------------------------------- the viewer
def _oracle_torques(q: np.ndarray, joints: tuple[str, ...]) -> np.ndarray:
    """Gravity torques (M, n) of example-robot-data's Panda: Pinocchio on the URDF itself."""
    import pinocchio as pin

    pm = pin.buildModelFromUrdf(str(load_robot_description("panda").urdf_path))
    data = pm.createData()
    ids = [pm.joints[pm.getJointId(j)] for j in joints]
    out = np.empty_like(q)
    for m in range(q.shape[0]):
        full = pin.neutral(pm)
        for c, joint in enumerate(ids):
            full[joint.idx_q] = q[m, c]
        tau = pin.computeGeneralizedGravity(pm, data, full)
        out[m] = [tau[joint.idx_v] for joint in ids]
    return out


@pytest.fixture(scope="module")
def compliant_panda(tmp_path_factory):
    """A simulated Panda that sags (stiffness 20-100 kN·m/rad), calibrated with
    --model compliance; 20 held-out configurations to view."""
    out = tmp_path_factory.mktemp("panda")
    chain = load_robot_chain("panda")
    gravity = gravity_model(chain)
    rng = np.random.default_rng(3)
    truth = perturb_model(chain.model, rng=3)
    c_true = -1.0 / rng.uniform(20e3, 100e3, chain.model.n_joints)
    sets = {}
    for name, m, seed in (("train", 150, 4), ("test", 20, 5)):
        q = random_configurations(chain.model, m, rng=seed)
        seen = q + c_true * gravity.torques(q)  # what the geometry sees
        data = simulate_measurements(truth, seen, markers=[[0.0, 0.02, 0.1]],
                                     noise_position=5e-5, rng=seed)  # fmt: skip
        sets[name] = dataclasses.replace(data, q=q)
        write_measurements(out / f"{name}.csv", sets[name])
    code = _quiet_main(["calibrate", "--robot", "panda", "--data", out / "train.csv",
                        "--model", "compliance", "--result", out / "r.json", "--quiet"])  # fmt: skip
    assert code == 0
    return chain, sets, out


def _commands(page: Path) -> list[dict]:
    text = page.read_text(encoding="utf-8")
    start = text.index("var kalibrotCommands = [")
    block = text[start : text.index("];", start)]
    return [
        umsgpack.unpackb(base64.b64decode(b)) for b in re.findall(r'"([A-Za-z0-9+/=]+)"', block)
    ]


def _track(cmds: list[dict], path: str) -> np.ndarray:
    """The animated transforms (F, 4, 4) of a node (position, rotation and scale)."""
    from kalibrot_pin.geometry import se3

    anim = next(d for d in cmds if d["type"] == "set_animation")
    clip = {a["path"]: a["clip"] for a in anim["animations"]}[path]
    keys = {t["name"]: [k["value"] for k in t["keys"]] for t in clip["tracks"]}
    T = np.tile(np.eye(4), (len(keys[".position"]), 1, 1))
    T[:, :3, :3] = se3.matrix_from_quat(np.array(keys[".quaternion"]))
    T[:, :3, :3] *= np.array(keys[".scale"])[:, None, :]
    T[:, :3, 3] = keys[".position"]
    return T


def _sphere_centres(cmds: list[dict], name: str, n: int) -> np.ndarray:
    obj = next(
        d
        for d in cmds
        if d["type"] == "set_object" and d["path"] == f"/meshcat/measurements/{name}"
    )
    pos = obj["object"]["geometries"][0]["data"]["attributes"]["position"]["array"]
    verts = np.frombuffer(getattr(pos, "data", pos), dtype=np.float32).reshape(n, -1, 3)
    return verts.astype(float).mean(axis=1)


def test_view_draws_the_calibrated_robot_at_the_deflected_joint_values(compliant_panda, capsys):
    chain, sets, out = compliant_panda
    from kalibrot_pin.results import read_result

    page = out / "view.html"
    code = _quiet_main(["view", "--robot", "panda", "--result", out / "r.json", "--data",
                        out / "test.csv", "--cylinders", "--html", page])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    saved = read_result(out / "r.json")
    c = np.array([saved.compliance[j] for j in saved.model.joint_names])
    q = sets["test"].q
    tau = _oracle_torques(q, saved.model.joint_names)
    assert np.abs(c * tau).max() > 1e-4  # a deflection the test can see [rad]
    cmds = _commands(page)
    # the calibrated robot's tool (a DH cylinder's top end) is FK at q + c tau(q)
    tool = _track(cmds, "/meshcat/calibrated/links/tool")
    top = (tool @ [0.0, 0.5, 0.0, 1.0])[:, :3]
    deflected = forward_kinematics(saved.model, q + c * tau).positions
    rigid = forward_kinematics(saved.model, q).positions
    np.testing.assert_allclose(top, deflected, atol=1e-6)
    assert np.linalg.norm(top - rigid, axis=1).max() > 1e-4  # not drawn at q
    # the nominal robot stays at the measured q
    nominal = _track(cmds, "/meshcat/nominal/links/tool")
    np.testing.assert_allclose((nominal @ [0.0, 0.5, 0.0, 1.0])[:, :3],
                               forward_kinematics(chain.model, q).positions, atol=1e-6)  # fmt: skip
    # the predicted markers are the library's predictions (problem_for: compliance applied)
    problem = saved.problem_for(sets["test"])
    obs = problem.observations(sets["test"])
    pred_sensor, _ = problem.predict_rows(problem.initial_state(obs), obs)
    T_root_sensor = np.linalg.inv(saved.frame)
    expected = pred_sensor[:, 0] @ T_root_sensor[:3, :3].T + T_root_sensor[:3, 3]
    np.testing.assert_allclose(_sphere_centres(cmds, "predicted", q.shape[0]), expected, atol=1e-6)
    assert "calibrated, at q + c·τ(q)" in page.read_text(encoding="utf-8")  # the legend


def test_the_scene_of_a_result_records_the_deflected_configurations(compliant_panda):
    chain, sets, out = compliant_panda
    from kalibrot_pin.problem import ProblemOptions
    from kalibrot_pin.solvers import calibrate
    from kalibrot_pin.viewer import calibration_scene

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(chain.model, sets["train"],
                           problem=ProblemOptions(compliance=True, gravity=gravity_model(chain)))  # fmt: skip
    from kalibrot_pin.problem import COMPLIANCE_BLOCK

    c = np.asarray(result.state.values[COMPLIANCE_BLOCK])
    scene = calibration_scene(chain.model, None, result, sets["test"])
    q = sets["test"].q  # 20 configurations: every one is a frame
    drawn = scene.configurations["calibrated"]
    np.testing.assert_allclose(
        drawn - q, c * _oracle_torques(q, chain.model.joint_names), atol=1e-9
    )
    np.testing.assert_array_equal(scene.configurations["nominal"], q)
    legend = " ".join(scene.legend)
    assert "calibrated, at q + c·τ(q)" in legend and "predicted points (at q + c·τ(q))" in legend

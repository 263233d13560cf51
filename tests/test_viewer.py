"""Tests of the meshcat scene: structure of the recorded commands, files, server, browser."""

from __future__ import annotations

import site
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("meshcat")
umsgpack = pytest.importorskip("umsgpack")

import browser  # noqa: E402  (tests/ is on sys.path through conftest)

from kalibrot_pin.data import MeasurementSet  # noqa: E402
from kalibrot_pin.exceptions import DatasetError, ModelError, OutputError  # noqa: E402
from kalibrot_pin.model import DHModel, forward_kinematics  # noqa: E402
from kalibrot_pin.viewer import (  # noqa: E402
    CALIBRATED_COLOR,
    show_calibration,
    start_viewer,
    static_html,
    write_static_html,
)


def _decoded(scene):
    return [umsgpack.unpackb(c.data) for c in scene.commands]


def _objects(scene):
    return {d["path"]: d for d in _decoded(scene) if d["type"] == "set_object"}


def _transforms(scene):
    return {
        d["path"]: np.array(d["matrix"]).reshape(4, 4).T
        for d in _decoded(scene)
        if d["type"] == "set_transform"
    }


def _material_color(obj_cmd):
    return obj_cmd["object"]["materials"][0]["color"]


@pytest.fixture
def ur_like() -> DHModel:
    p = np.pi / 2
    return DHModel(
        [
            [0.089, 0, 0, p],
            [0, 0, -0.425, 0],
            [0, 0, -0.392, 0],
            [0.109, 0, 0, p],
            [0.095, 0, 0, -p],
            [0.082, 0, 0, 0],
        ],
        "rrrrrr",
        name="ur_like",
    )


def _perturbed(model: DHModel, seed: int = 0) -> DHModel:
    rng = np.random.default_rng(seed)
    return model.with_vector(model.vector + rng.normal(0.0, 0.01, model.n_params))


def test_dh_scene_has_both_robots_with_their_colours(ur_like):
    scene = show_calibration(ur_like, _perturbed(ur_like), q=np.zeros(6))
    objs = _objects(scene)
    for root in ("nominal", "calibrated"):
        links = [p for p in objs if p.startswith(f"/meshcat/{root}/links/")]
        joints = [p for p in objs if p.startswith(f"/meshcat/{root}/joints/")]
        assert len(links) == ur_like.n_joints + 1  # one per link and one to the tool
        assert len(joints) == ur_like.n_joints
    nominal = objs["/meshcat/nominal/links/link2"]
    calibrated = objs["/meshcat/calibrated/links/link2"]
    orange = (255 << 16) | (128 << 8) | 13
    assert _material_color(calibrated) == orange
    assert _material_color(calibrated) != _material_color(nominal)
    assert nominal["object"]["materials"][0]["transparent"] is True
    assert calibrated["object"]["materials"][0]["transparent"] is False
    assert CALIBRATED_COLOR[3] == 1.0


def test_link_segments_join_the_dh_frame_origins(ur_like):
    rng = np.random.default_rng(1)
    q = rng.uniform(-2, 2, 6)
    tool = np.eye(4)
    tool[:3, 3] = [0.01, 0.02, 0.1]
    ur_like = ur_like.replace(tool=tool)
    scene = show_calibration(ur_like, q=q)
    T = _transforms(scene)
    fk = forward_kinematics(ur_like, q, frames=True)
    origins = fk.frames[0, :, :3, 3]
    for k in range(ur_like.n_joints):
        M = T[f"/meshcat/nominal/links/link{k + 1}"]
        # the unit cylinder spans y in [-0.5, 0.5]
        bottom = (M @ [0, -0.5, 0, 1])[:3]
        top = (M @ [0, 0.5, 0, 1])[:3]
        if np.linalg.norm(origins[k + 1] - origins[k]) > 1e-9:
            np.testing.assert_allclose(bottom, origins[k], atol=1e-9)
            np.testing.assert_allclose(top, origins[k + 1], atol=1e-9)
    tool = T["/meshcat/nominal/links/tool"]
    np.testing.assert_allclose((tool @ [0, 0.5, 0, 1])[:3], fk.positions[0], atol=1e-9)


def test_revolute_joint_cylinder_lies_on_the_joint_axis(ur_like):
    q = np.full(6, 0.3)
    scene = show_calibration(ur_like, q=q)
    T = _transforms(scene)
    frames = forward_kinematics(ur_like, q, frames=True).frames[0]
    for i, name in enumerate(ur_like.joint_names):
        M = T[f"/meshcat/nominal/joints/{name}"]
        # standard DH: joint i turns about z of frame i-1; the cylinder axis is its local y
        np.testing.assert_allclose(M[:3, 1], frames[i, :3, 2], atol=1e-12)
        np.testing.assert_allclose(M[:3, 3], frames[i, :3, 3], atol=1e-12)


def test_animation_over_configurations_is_subsampled(ur_like):
    rng = np.random.default_rng(2)
    q = rng.uniform(-1, 1, (25, 6))
    scene = show_calibration(ur_like, _perturbed(ur_like), q=q, max_frames=10)
    anims = [d for d in _decoded(scene) if d["type"] == "set_animation"]
    assert len(anims) == 1 and scene.n_frames == 10
    clips = {a["path"]: a["clip"] for a in anims[0]["animations"]}
    clip = clips["/meshcat/calibrated/links/link3"]
    keys = {t["name"]: t["keys"] for t in clip["tracks"]}
    assert set(keys) == {".position", ".quaternion", ".scale"}
    assert len(keys[".position"]) == 10
    # the last frame is the last configuration
    fk = forward_kinematics(_perturbed(ur_like), q[-1], frames=True).frames[0]
    mid = 0.5 * (fk[2, :3, 3] + fk[3, :3, 3])
    np.testing.assert_allclose(keys[".position"][-1]["value"], mid, atol=1e-9)
    assert anims[0]["options"]["play"] is False


def test_single_configuration_has_no_animation(ur_like):
    scene = show_calibration(ur_like, _perturbed(ur_like), q=np.zeros(6))
    assert not [d for d in _decoded(scene) if d["type"] == "set_animation"]


def test_measured_and_predicted_points_and_error_segments(ur_like):
    rng = np.random.default_rng(3)
    q = rng.uniform(-1, 1, (8, 6))
    meas = rng.normal(0.0, 0.3, (8, 2, 3))
    pred = meas + rng.normal(0.0, 0.01, meas.shape)
    Tm = np.eye(4)
    Tm[:3, 3] = [1.0, -2.0, 0.5]
    scene = show_calibration(
        ur_like, _perturbed(ur_like), q=q, measured=meas, predicted=pred, measurement_frame=Tm
    )
    objs = _objects(scene)
    seg = objs["/meshcat/measurements/errors"]
    geom = seg["object"]["geometries"][0]["data"]["attributes"]["position"]
    pts = np.frombuffer(getattr(geom["array"], "data", geom["array"]), dtype=np.float32).reshape(
        -1, 3
    )
    assert pts.shape == (2 * 16, 3)
    np.testing.assert_allclose(pts[0::2], meas.reshape(-1, 3) + Tm[:3, 3], atol=1e-6)
    np.testing.assert_allclose(pts[1::2], pred.reshape(-1, 3) + Tm[:3, 3], atol=1e-6)
    assert "/meshcat/measurements/measured" in objs and "/meshcat/measurements/predicted" in objs
    np.testing.assert_allclose(_transforms(scene)["/meshcat/measurements/frame"], Tm)
    assert set(scene.legend) >= {"measured points", "predicted points", "error segments"}


def test_measurement_set_gives_q_and_points(ur_like):
    rng = np.random.default_rng(4)
    q = rng.uniform(-1, 1, (5, 6))
    data = MeasurementSet(q, ur_like.joint_names, forward_kinematics(ur_like, q).positions)
    scene = show_calibration(ur_like, measured=data, max_frames=100)
    assert scene.n_frames == 5
    assert "/meshcat/measurements/measured" in _objects(scene)


def test_static_html_is_self_contained(ur_like, tmp_path):
    text = static_html(ur_like, _perturbed(ur_like), q=np.zeros(6))
    assert "<script src" not in text and "http://" not in text.split("<script>")[0]
    assert "MeshCat.Viewer" in text and "kalibrotCommands" in text
    out = write_static_html(tmp_path / "scene.html", ur_like, q=np.zeros(6))
    assert out.read_text().startswith("<!DOCTYPE html>")
    with pytest.raises(OutputError, match="exists"):
        write_static_html(out, ur_like)
    write_static_html(out, ur_like, _perturbed(ur_like), force=True)
    assert "calibrated" in out.read_text()
    assert [p.name for p in tmp_path.iterdir()] == ["scene.html"]  # no temporary left


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"q": np.zeros((3, 5))}, DatasetError, "6-joint"),
        ({"q": np.zeros((2, 6)), "measured": np.zeros((3, 3))}, DatasetError, "3 samples"),
        (
            {"q": np.zeros((2, 6)), "measured": np.zeros((2, 3)), "predicted": np.zeros((2, 2, 3))},
            DatasetError,
            "predicted",
        ),
        ({"measured": np.zeros((2, 4))}, DatasetError, r"\(M, K, 3\)"),
        ({"measured": [[0.0, np.nan, 0.0]]}, DatasetError, "not finite"),
        ({"measurement_frame": np.ones((4, 4))}, ModelError, "rigid"),
        ({"nominal_color": (2.0, 0.0, 0.0)}, ModelError, "nominal_color"),
        ({"max_frames": 0}, ModelError, "max_frames"),
    ],
)
def test_bad_input_is_reported(ur_like, kwargs, error, match):
    with pytest.raises(error, match=match):
        show_calibration(ur_like, **kwargs)


def test_unknown_robot_kind_is_reported():
    with pytest.raises(ModelError, match="DHModel"):
        show_calibration("panda.urdf")


def test_live_server_starts_and_stops(ur_like, capsys):
    viewer = start_viewer(ur_like, _perturbed(ur_like), q=np.zeros(6))
    proc = viewer.visualizer.window.server_proc
    try:
        assert viewer.url.startswith("http://127.0.0.1:")
        assert proc.poll() is None
    finally:
        viewer.close()
    assert proc.poll() is not None  # no leaked server
    assert capsys.readouterr().out == ""  # the library never prints


# --------------------------------------------------------------------------- Panda + browser
def _panda_dirs() -> tuple[Path, Path] | None:
    for sp in site.getsitepackages():
        share = Path(sp) / "cmeel.prefix" / "share"
        urdf = share / "example-robot-data/robots/panda_description/urdf/panda.urdf"
        if urdf.exists():
            return urdf, share
    return None


@pytest.fixture(scope="module")
def panda_pair():
    pin = pytest.importorskip("pinocchio")
    dirs = _panda_dirs()
    if dirs is None:
        pytest.skip("example-robot-data's Panda is not installed")
    urdf, share = dirs
    model, visual = pin.buildModelsFromUrdf(
        str(urdf), package_dirs=[str(share)], geometry_types=pin.GeometryType.VISUAL
    )
    calibrated = model.copy()  # a perturbed copy stands for the calibrated robot
    for j, (dx, da) in zip((2, 4, 6), ((0.03, 0.06), (-0.02, -0.05), (0.025, 0.08)), strict=True):
        delta = pin.SE3(pin.rpy.rpyToMatrix(da, -da, 0.5 * da), np.array([dx, -dx, 0.5 * dx]))
        calibrated.jointPlacements[j] = calibrated.jointPlacements[j] * delta
    return model, calibrated, visual


def test_panda_meshes_are_placed_like_pinocchio(panda_pair):
    pin = pytest.importorskip("pinocchio")
    model, calibrated, visual = panda_pair
    q = np.array([0.3, -0.4, 0.2, -1.8, 0.1, 1.5, 0.7])
    scene = show_calibration((model, visual), (calibrated, visual), q=q)
    T = _transforms(scene)
    data, gdata = calibrated.createData(), pin.GeometryData(visual)
    pin.forwardKinematics(calibrated, data, np.concatenate([q, [0.0, 0.0]]))
    pin.updateGeometryPlacements(calibrated, data, visual, gdata)
    for j, obj in enumerate(visual.geometryObjects):
        np.testing.assert_allclose(
            T[f"/meshcat/calibrated/visuals/{obj.name}"], gdata.oMg[j].homogeneous, atol=1e-12
        )
    objs = _objects(scene)
    link3 = objs["/meshcat/calibrated/visuals/panda_link3_0"]["object"]["geometries"][0]
    assert {"position", "normal"} <= set(link3["data"]["attributes"])


def _colour_masks(png: Path):
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    orange = (r > 150) & (r - b > 110) & (g > 0.25 * r) & (g < 0.8 * r)
    blue = (b > 140) & (b - r > 45) & (b - g > 20)
    return img, orange, blue


@pytest.mark.slow
def test_browser_draws_both_panda_robots(panda_pair, tmp_path):
    if browser.find_chromium() is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    model, calibrated, visual = panda_pair
    q = np.array([[0.3, -0.4, 0.2, -1.8, 0.1, 1.5, 0.7], [0.0, 0.2, 0.0, -1.5, 0.0, 1.7, 0.0]])
    t0 = time.perf_counter()
    # bluish nominal: default grey cannot be told from the grid by pixel colour
    page = write_static_html(
        tmp_path / "panda.html",
        (model, visual),
        (calibrated, visual),
        q=q,
        nominal_color=(0.2, 0.4, 0.95, 0.5),
    )
    built = time.perf_counter() - t0
    assert built < 10.0
    shot = browser.screenshot(page, tmp_path / "panda.png", width=960, height=720)
    img, orange, blue = _colour_masks(shot)
    assert img.std() > 10  # not a blank canvas
    assert orange.sum() > 3000, f"calibrated (orange) robot not drawn: {orange.sum()} px"
    assert blue.sum() > 1000, f"nominal (blue) robot not drawn: {blue.sum()} px"
    # nominal alone: no orange pixels at all (the colour test can fail)
    page2 = write_static_html(
        tmp_path / "nominal.html", (model, visual), q=q, nominal_color=(0.2, 0.4, 0.95, 0.5)
    )
    _, orange2, blue2 = _colour_masks(
        browser.screenshot(page2, tmp_path / "n.png", width=960, height=720)
    )
    assert orange2.sum() < orange.sum() / 20 and blue2.sum() > 3 * blue.sum()

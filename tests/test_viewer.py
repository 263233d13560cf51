"""Tests of the meshcat scene: structure of the recorded commands, files, server, browser."""

from __future__ import annotations

import signal
import site
import subprocess
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("meshcat")
umsgpack = pytest.importorskip("umsgpack")

import browser  # noqa: E402  (tests/ is on sys.path through conftest)
import processes  # noqa: E402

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


def _server_pid(viewer) -> int:
    """PID of the server child of a LiveViewer (before the fix: meshcat's own server)."""
    server = getattr(viewer, "server", None)
    return server.process.pid if server is not None else viewer.visualizer.window.server_proc.pid


def test_live_server_starts_and_stops(ur_like, capsys):
    viewer = start_viewer(ur_like, _perturbed(ur_like), q=np.zeros(6))
    pid = _server_pid(viewer)
    try:
        assert viewer.url.startswith("http://127.0.0.1:")
        assert processes.alive(pid)
    finally:
        viewer.close()
    assert processes.wait_gone(pid, timeout=10)  # no leaked server
    assert capsys.readouterr().out == ""  # the library never prints


@pytest.mark.skipif(not processes.HAS_PROC, reason="needs Linux /proc")
def test_live_server_listens_on_loopback_only(ur_like):
    viewer = start_viewer(ur_like, q=np.zeros(6))
    pid = _server_pid(viewer)
    try:
        port = int(viewer.url.rsplit(":", 1)[1].split("/")[0])
        with urllib.request.urlopen(viewer.url, timeout=20) as resp:
            assert resp.status == 200
        addresses = processes.listening(pid)
        assert ("127.0.0.1", port) in addresses
        # the web page and the zmq socket: nothing on 0.0.0.0 or [::] (meshcat's default)
        assert {a for a, _ in addresses} == {"127.0.0.1"}, addresses
    finally:
        viewer.close()


@pytest.mark.skipif(not processes.HAS_PROC, reason="needs Linux /proc")
def test_live_server_host_option_opens_the_page_to_every_interface(ur_like):
    viewer = start_viewer(ur_like, q=np.zeros(6), host="0.0.0.0")
    pid = _server_pid(viewer)
    try:
        port = int(viewer.url.rsplit(":", 1)[1].split("/")[0])
        addresses = processes.listening(pid)
        assert ("0.0.0.0", port) in addresses
        # the zmq control socket stays on loopback whatever the web host
        assert {a for a, p in addresses if p != port} == {"127.0.0.1"}
    finally:
        viewer.close()


def test_live_server_on_a_foreign_address_is_one_clear_error(ur_like):
    with pytest.raises(OSError, match=r"cannot listen on '192\.0\.2\.1'"):
        start_viewer(ur_like, q=np.zeros(6), host="192.0.2.1")  # TEST-NET-1: not ours


_PARENT = """
import sys, time
from kalibrot_pin.model import DHModel
from kalibrot_pin.viewer import start_viewer
viewer = start_viewer(DHModel([[0.3, 0.0, 0.2, 0.0]], "r"))
server = getattr(viewer, "server", None)
pid = server.process.pid if server is not None else viewer.visualizer.window.server_proc.pid
print(pid, viewer.url.rsplit(":", 1)[1].split("/")[0], flush=True)
time.sleep(600)
"""


@pytest.mark.slow
@pytest.mark.skipif(not processes.HAS_PROC, reason="needs Linux /proc")
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGHUP])
def test_live_server_dies_with_its_parent(signum):
    parent = subprocess.Popen(
        [sys.executable, "-c", _PARENT], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    pid = 0
    try:
        line = parent.stdout.readline()
        assert line, parent.stderr.read()
        pid, port = (int(v) for v in line.split())
        assert processes.alive(pid) and processes.port_open(port)
        parent.send_signal(signum)  # no clean-up runs in the parent
        parent.wait(timeout=20)
        assert processes.wait_gone(pid), "the server outlived its parent"
        assert processes.wait_closed(port)
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        if pid:
            processes.kill(pid)
        parent.stdout.close()
        parent.stderr.close()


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
    # bluish nominal: default grey cannot be told from the grid by pixel colour
    page = write_static_html(
        tmp_path / "panda.html",
        (model, visual),
        (calibrated, visual),
        q=q,
        nominal_color=(0.2, 0.4, 0.95, 0.5),
    )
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


# ----------------------------------------------------------------- a calibration's scene
def _sphere_centres(scene, name: str, n: int) -> np.ndarray:
    """Centres (n, 3) of the n spheres of one triangle soup (scene coordinates)."""
    attrs = _objects(scene)[f"/meshcat/measurements/{name}"]["object"]["geometries"][0]
    pos = attrs["data"]["attributes"]["position"]["array"]
    verts = np.frombuffer(getattr(pos, "data", pos), dtype=np.float32).reshape(-1, 3)
    assert verts.shape[0] % n == 0
    return verts.reshape(n, -1, 3).astype(float).mean(axis=1)


def _segments(scene) -> np.ndarray:
    attrs = _objects(scene)["/meshcat/measurements/errors"]["object"]["geometries"][0]
    pos = attrs["data"]["attributes"]["position"]["array"]
    return np.frombuffer(getattr(pos, "data", pos), dtype=np.float32).reshape(-1, 2, 3)


def _track(scene, path: str) -> np.ndarray:
    """The animated transforms (F, 4, 4) of a node (position, rotation and scale)."""
    anim = [d for d in _decoded(scene) if d["type"] == "set_animation"][0]
    clip = {a["path"]: a["clip"] for a in anim["animations"]}[path]
    keys = {t["name"]: [k["value"] for k in t["keys"]] for t in clip["tracks"]}
    from kalibrot_pin.geometry import se3

    T = np.tile(np.eye(4), (len(keys[".position"]), 1, 1))
    T[:, :3, :3] = se3.matrix_from_quat(np.array(keys[".quaternion"]))
    T[:, :3, :3] *= np.array(keys[".scale"])[:, None, :]
    T[:, :3, 3] = keys[".position"]
    return T


def _drawn_tips(scene, robot, root: str, tip_link: str) -> np.ndarray:
    """T_scene_tip (F, 4, 4) of a drawn SceneRobot, from a mesh that moves with the tip."""
    pin = pytest.importorskip("pinocchio")
    pm = robot.model
    tip = pm.frames[pm.getFrameId(tip_link, pin.FrameType.BODY)]
    obj = next(o for o in robot.visual_model.geometryObjects if o.parentJoint == tip.parentJoint)
    T_mesh = _track(scene, f"/meshcat/{root}/visuals/{obj.name}")
    return T_mesh @ np.linalg.inv(obj.placement.homogeneous) @ tip.placement.homogeneous


@pytest.fixture(scope="module")
def ur5_calibration():
    """A UR5 calibrated on simulated tracker data (sensor 1 m away), and held-out data."""
    import warnings

    from kalibrot_pin import calibrate
    from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
    from kalibrot_pin.geometry import se3
    from kalibrot_pin.urdf import load_robot_chain

    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, rng=7)
    frame = se3.transform(se3.matrix_from_rpy(np.array([0.1, -0.2, 2.0])), [1.2, -0.4, 0.3])
    marker = [[0.01, 0.02, 0.08]]

    def measure(m, seed):
        q = random_configurations(chain.model, m, rng=seed)
        return simulate_measurements(
            true, q, measurement_frame=frame, markers=marker, noise_position=5e-5, rng=seed
        )

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(chain.model, measure(150, 1))
    return chain, result, measure(25, 2)


def test_calibration_scene_puts_the_measured_points_on_the_calibrated_robot(ur5_calibration):
    chain, result, test = ur5_calibration
    from kalibrot_pin.viewer import SceneRobot, calibration_scene, urdf_scene_robots

    nominal, calibrated = urdf_scene_robots(chain, result.model)
    assert isinstance(calibrated, SceneRobot)  # the URDF's meshes
    scene = calibration_scene(nominal, calibrated, result, test)
    M = test.n_samples
    measured = _sphere_centres(scene, "measured", M)
    marker = result.markers[0][:, 3]
    tips = {r: _drawn_tips(scene, rob, r, chain.tip_link) for r, rob in
            (("calibrated", calibrated), ("nominal", nominal))}  # fmt: skip
    assert tips["calibrated"].shape[0] == M  # every configuration is a frame
    err = {r: np.linalg.norm(measured - (T @ marker)[:, :3], axis=1) for r, T in tips.items()}
    sigma = 5e-5 * np.sqrt(3)  # the noise of a measured point [m]
    rms = float(np.sqrt(np.mean(err["calibrated"] ** 2)))
    assert rms < 1.5 * sigma and err["calibrated"].max() < 5 * sigma, err["calibrated"]
    assert np.sqrt(np.mean(err["nominal"] ** 2)) > 5 * rms  # the test can tell them apart
    # the marked "current" point and the error segments agree with the spheres
    current = _track(scene, "/meshcat/measurements/current")[:, :3, 3]
    np.testing.assert_allclose(current, measured, atol=1e-6)
    seg = _segments(scene)
    np.testing.assert_allclose(seg[:, 0], measured, atol=1e-6)
    np.testing.assert_allclose(seg[:, 1], _sphere_centres(scene, "predicted", M), atol=1e-6)
    np.testing.assert_allclose(seg[:, 1], (tips["calibrated"] @ marker)[:, :3], atol=1e-6)


def test_calibration_scene_draws_the_sensor_frame_where_the_result_puts_it(ur5_calibration):
    chain, result, test = ur5_calibration
    from kalibrot_pin.geometry import se3
    from kalibrot_pin.viewer import CalibratedSetup, calibration_scene

    setup = CalibratedSetup.from_result(result)
    scene = calibration_scene(chain.model, None, setup, test, center_view=False)
    np.testing.assert_allclose(
        _transforms(scene)["/meshcat/measurements/frame"],
        se3.inverse(result.measurement_frame),
        atol=1e-12,
    )
    # the DH robots (cylinders) tip: the calibrated tool link ends at FK(q) of the model
    tool = _track(scene, "/meshcat/calibrated/links/tool")
    top = (tool @ [0.0, 0.5, 0.0, 1.0])[:, :3]
    # (a zero-length last link is drawn 1 um long)
    np.testing.assert_allclose(top, forward_kinematics(result.model, test.q).positions, atol=1e-6)


SEATING = 2e-5  # the simulated seating / contact noise [m]


@pytest.fixture(scope="module")
def ur5_contacts():
    """A UR5 ("true" model) with three sockets and a table: the set-ups and their data."""
    from kalibrot_pin.data import perturb_model, simulate_fixed_points, simulate_plane_contacts
    from kalibrot_pin.urdf import load_robot_chain
    from kalibrot_pin.viewer import CalibratedSetup

    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, rng=21)
    ball = np.array([0.0, 0.0, 0.05])
    marker = np.eye(4)
    marker[:3, 3] = ball
    q0 = np.array([[0.3, -1.2, 1.4, -1.0, -1.5, 0.2], [-0.4, -1.5, 1.6, -1.2, -1.4, 0.0],
                   [0.8, -1.0, 1.0, -0.8, -1.6, 0.5]])  # fmt: skip
    centres = (forward_kinematics(true, q0).transforms() @ np.r_[ball, 1.0])[:, :3]
    sockets = simulate_fixed_points(
        true, 3, 25, marker=ball, seating_noise=SEATING, points=centres, rng=3
    )
    c = forward_kinematics(true, np.zeros(6)).positions[0] * 0.8
    normal = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    offset = float(normal @ c)
    table = simulate_plane_contacts(
        true, np.r_[normal, offset], 80, marker=ball, radius=0.2, contact_noise=SEATING, rng=4
    )
    fixed = CalibratedSetup(
        model=true, markers=(marker,), points=dict(zip(("P1", "P2", "P3"), centres, strict=True))
    )
    plane = CalibratedSetup(model=true, markers=(marker,), planes={"table": (normal, offset)})
    return chain, (fixed, sockets), (plane, table)


def test_calibration_scene_of_fixed_points(ur5_contacts):
    from kalibrot_pin.viewer import calibration_scene

    chain, (setup, data), _ = ur5_contacts
    scene = calibration_scene(chain.model, None, setup, data, max_frames=100)
    objs = _objects(scene)
    assert "/meshcat/measurements/measured" not in objs  # nothing was measured by a sensor
    assert "/meshcat/measurements/frame" not in objs  # and there is no sensor
    points = _sphere_centres(scene, "fixed_points", 3)
    np.testing.assert_allclose(points, [setup.points[k] for k in ("P1", "P2", "P3")], atol=1e-6)
    centres = _sphere_centres(scene, "predicted", data.n_samples)
    tips = forward_kinematics(setup.model, data.q).transforms()
    np.testing.assert_allclose(centres, (tips @ setup.markers[0][:, 3])[:, :3], atol=1e-6)
    # each predicted ball centre is within the seating noise of its point
    target = np.array([setup.points[k] for k in data.label("point")])
    assert np.linalg.norm(centres - target, axis=1).max() < 5 * SEATING * np.sqrt(3)
    seg = _segments(scene)
    np.testing.assert_allclose(seg[:, 0], centres, atol=1e-6)
    np.testing.assert_allclose(seg[:, 1], target, atol=1e-6)
    # the marked point of each configuration is its ball centre
    current = _track(scene, "/meshcat/measurements/current")[:, :3, 3]
    np.testing.assert_allclose(current, centres, atol=1e-6)
    assert "estimated fixed points" in scene.legend and "predicted ball centres" in scene.legend


def test_calibration_scene_of_plane_contacts(ur5_contacts):
    from kalibrot_pin.viewer import calibration_scene

    chain, _, (setup, data) = ur5_contacts
    (label,) = setup.planes
    n, d = setup.planes[label]
    scene = calibration_scene(chain.model, None, setup, data)
    contacts = _sphere_centres(scene, "predicted", data.n_samples)
    assert np.abs(contacts @ n - d).max() < 5 * SEATING  # on the plane, to the contact noise
    patch = _objects(scene)["/meshcat/measurements/planes"]["object"]["geometries"][0]
    pos = patch["data"]["attributes"]["position"]["array"]
    corners = np.frombuffer(getattr(pos, "data", pos), dtype=np.float32).reshape(-1, 3)
    np.testing.assert_allclose(corners @ n, d, atol=1e-6)  # the patch lies in the plane
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    assert np.all(contacts >= lo - 1e-4) and np.all(contacts <= hi + 1e-4)  # and covers them
    seg = _segments(scene)
    np.testing.assert_allclose(seg[:, 0], contacts, atol=1e-6)
    np.testing.assert_allclose(seg[:, 1] @ n, d, atol=1e-6)  # the feet are on the plane
    np.testing.assert_allclose(  # and straight below the contacts
        np.cross(seg[:, 0] - seg[:, 1], n), 0.0, atol=1e-6
    )


def test_calibrated_setup_of_a_result_takes_its_points_and_planes():
    from types import SimpleNamespace

    from kalibrot_pin.viewer import CalibratedSetup

    frame = np.eye(4)
    frame[:3, 3] = [1.0, 2.0, 3.0]
    result = SimpleNamespace(
        model=DHModel([[0.3, 0.0, 0.2, 0.0]], "r"),
        measurement_frame=frame,
        markers=(np.eye(4),),
        to_dict=lambda: {
            "points": {"A": {"xyz": [0.1, 0.2, 0.3]}},
            "planes": {"table": {"normal": [0.0, 0.0, 2.0], "offset": 1.0}},
        },
    )
    setup = CalibratedSetup.from_result(result)
    np.testing.assert_array_equal(setup.measurement_frame, frame)
    np.testing.assert_array_equal(setup.points["A"], [0.1, 0.2, 0.3])
    n, d = setup.planes["table"]
    np.testing.assert_allclose(n, [0.0, 0.0, 1.0])
    assert d == pytest.approx(0.5)  # the same plane with a unit normal
    with pytest.raises(ModelError, match="CalibrationResult or a CalibratedSetup"):
        CalibratedSetup.from_result(object())
    with pytest.raises(ModelError, match=r"planes\['t'\]"):
        CalibratedSetup(result.model, planes={"t": ([0.0, 0.0, 0.0], 1.0)})


def test_kinova_scene_robot_sits_where_the_dh_model_puts_it():
    """Continuous joints (nq = 2) and a chain below the URDF root: meshes follow the DH FK."""
    from kalibrot_pin.data import perturb_model, random_configurations
    from kalibrot_pin.urdf import load_robot_chain
    from kalibrot_pin.viewer import urdf_scene_robots

    chain = load_robot_chain("kinova")
    calibrated = perturb_model(chain.model, rng=5)
    nominal_robot, cal_robot = urdf_scene_robots(chain, calibrated)
    q = random_configurations(chain.model, 4, rng=6)
    scene = show_calibration(nominal_robot, cal_robot, q=q)
    for root, robot, model in (
        ("nominal", nominal_robot, chain.model),
        ("calibrated", cal_robot, calibrated),
    ):
        pair = (robot.model, robot.visual_model) if hasattr(robot, "model") else robot
        from types import SimpleNamespace

        tips = _drawn_tips(scene, SimpleNamespace(model=pair[0], visual_model=pair[1]),
                           root, chain.tip_link)  # fmt: skip
        np.testing.assert_allclose(tips, forward_kinematics(model, q).transforms(), atol=1e-9)
    # a bare Pinocchio pair takes the joints' names from a MeasurementSet
    pair = (cal_robot.model, cal_robot.visual_model)
    data = MeasurementSet(q, chain.joint_names, forward_kinematics(calibrated, q).positions)
    scene = show_calibration(pair, measured=data)
    from types import SimpleNamespace

    tips = _drawn_tips(scene, SimpleNamespace(model=pair[0], visual_model=pair[1]),
                       "nominal", chain.tip_link)  # fmt: skip
    np.testing.assert_allclose(tips, forward_kinematics(calibrated, q).transforms(), atol=1e-9)


def test_urdf_without_meshes_falls_back_to_cylinders_and_says_so():
    import dataclasses

    from kalibrot_pin.exceptions import KalibrotWarning
    from kalibrot_pin.urdf import load_robot_chain
    from kalibrot_pin.viewer import urdf_scene_robots

    chain = load_robot_chain("ur5")
    lost = dataclasses.replace(chain, package_dirs=(), urdf_path=None)  # meshes not found
    with pytest.warns(KalibrotWarning, match="meshes unavailable, drawing the robots as cyl"):
        nominal, calibrated = urdf_scene_robots(lost, _perturbed(chain.model))
    assert isinstance(nominal, DHModel) and isinstance(calibrated, DHModel)

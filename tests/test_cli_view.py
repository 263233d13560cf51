"""`kalibrot-pin view`: the calibration's scene (meshes, points on the robot) and a safe server.

The live server: it prints its URL, serves the page, listens on loopback only unless
``--host`` says otherwise, and never outlives the command (SIGTERM, SIGHUP, SIGKILL). Only
the server a test started is looked at (its PID and port), never the machine's others.
"""

from __future__ import annotations

import base64
import json
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("meshcat")
umsgpack = pytest.importorskip("umsgpack")

import processes  # noqa: E402  (tests/ is on sys.path through conftest)

from kalibrot_pin.cli import main  # noqa: E402
from kalibrot_pin.geometry import se3  # noqa: E402
from kalibrot_pin.urdf import load_robot_description  # noqa: E402


def run(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_error(result: tuple[int, str, str], *fragments: str) -> str:
    code, _, err = result
    assert code == 2, err
    assert "Traceback" not in err
    lines = [s for s in err.splitlines() if s.startswith("kalibrot-pin: error:")]
    assert len(lines) == 1, err
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------------ the HTML scene
def _commands(page: Path) -> list[dict]:
    """The meshcat commands a `view --html` page replays (decoded)."""
    text = page.read_text(encoding="utf-8")
    block = text[
        text.index("var kalibrotCommands = [") : text.index("];", text.index("kalibrotCommands"))
    ]
    return [
        umsgpack.unpackb(base64.b64decode(b)) for b in re.findall(r'"([A-Za-z0-9+/=]+)"', block)
    ]


def _objects(cmds: list[dict]) -> dict[str, dict]:
    return {d["path"]: d for d in cmds if d["type"] == "set_object"}


def _array(obj: dict, n: int | None = None) -> np.ndarray:
    pos = obj["object"]["geometries"][0]["data"]["attributes"]["position"]["array"]
    return np.frombuffer(getattr(pos, "data", pos), dtype=np.float32).reshape(-1, 3).astype(float)


def _centres(cmds: list[dict], name: str, n: int) -> np.ndarray:
    """Centres (n, 3) of the n spheres drawn at /meshcat/measurements/<name>."""
    verts = _array(_objects(cmds)[f"/meshcat/measurements/{name}"])
    return verts.reshape(n, -1, 3).mean(axis=1)


def _track(cmds: list[dict], path: str) -> np.ndarray:
    """The animated poses (F, 4, 4) of a node (meshes have unit scale here)."""
    anim = next(d for d in cmds if d["type"] == "set_animation")
    clip = {a["path"]: a["clip"] for a in anim["animations"]}[path]
    keys = {t["name"]: [k["value"] for k in t["keys"]] for t in clip["tracks"]}
    T = np.tile(np.eye(4), (len(keys[".position"]), 1, 1))
    T[:, :3, :3] = se3.matrix_from_quat(np.array(keys[".quaternion"]))
    T[:, :3, 3] = keys[".position"]
    return T


def _drawn_tips(cmds: list[dict], root: str, urdf: Path, tip: str) -> np.ndarray:
    """T_scene_tip (F, 4, 4) of a drawn robot: a mesh moving with the tip, and the URDF."""
    pin = pytest.importorskip("pinocchio")
    desc = load_robot_description("panda")
    pm, visual = pin.buildModelsFromUrdf(
        str(urdf), package_dirs=list(desc.package_dirs), geometry_types=pin.GeometryType.VISUAL
    )
    frame = pm.frames[pm.getFrameId(tip, pin.FrameType.BODY)]
    obj = next(o for o in visual.geometryObjects if o.parentJoint == frame.parentJoint)
    T_mesh = _track(cmds, f"/meshcat/{root}/visuals/{obj.name}")
    return T_mesh @ np.linalg.inv(obj.placement.homogeneous) @ frame.placement.homogeneous


NOISE = 5e-5  # the simulator's default position noise [m]


@pytest.fixture(scope="module")
def panda_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A Panda calibrated on simulated data (sensor 1 m away), and held-out data."""
    d = tmp_path_factory.mktemp("panda view")
    frame = "1.0,0.2,0.1,0.1,0.2,0.3"
    steps = [
        ["simulate", "--robot", "panda", "--out", d / "train.csv", "--samples", 200,
         "--perturb", "--frame", frame, "--seed", 1, "--true-out", d / "true.urdf"],
        ["simulate", "--urdf", d / "true.urdf", "--tip", "panda_hand_tcp", "--out",
         d / "test.csv", "--samples", 30, "--frame", frame, "--seed", 2],
        ["calibrate", "--robot", "panda", "--data", d / "train.csv", "--out", d / "cal.urdf",
         "--result", d / "r.json", "--quiet"],
    ]  # fmt: skip
    for step in steps:
        assert main([str(a) for a in step]) == 0, step
    return {k: d / f for k, f in
            (("dir", ""), ("test", "test.csv"), ("cal", "cal.urdf"), ("result", "r.json"))}  # fmt: skip


@pytest.mark.slow
def test_view_result_puts_the_measured_points_on_the_calibrated_robot(panda_run, capsys):
    d = panda_run
    page = d["dir"] / "view.html"
    code, out, err = run(
        capsys, "view", "--robot", "panda", "--calibrated", d["cal"], "--result", d["result"],
        "--data", d["test"], "--html", page,
    )  # fmt: skip
    assert code == 0, err
    assert "cylinders" not in err and out.strip() == f"wrote {page}"
    cmds = _commands(page)
    objs = _objects(cmds)
    # the URDF's meshes, not cylinders
    assert any(p.startswith("/meshcat/calibrated/visuals/panda_link") for p in objs)
    assert not any(p.startswith("/meshcat/calibrated/links/") for p in objs)
    result = json.loads(d["result"].read_text())
    marker = np.r_[result["markers"][0]["xyz"], 1.0]
    M = 30
    measured = _centres(cmds, "measured", M)
    tips = {
        "calibrated": _drawn_tips(cmds, "calibrated", d["cal"], "panda_hand_tcp"),
        "nominal": _drawn_tips(cmds, "nominal", load_robot_description("panda").urdf_path,
                               "panda_hand_tcp"),
    }  # fmt: skip
    assert tips["calibrated"].shape[0] == M
    err_m = {k: np.linalg.norm(measured - (T @ marker)[:, :3], axis=1) for k, T in tips.items()}
    sigma = NOISE * np.sqrt(3)  # noise of a measured point [m]
    rms = float(np.sqrt(np.mean(err_m["calibrated"] ** 2)))
    # in the scene's coordinates, every measured point is within the noise of the point
    # the drawn calibrated robot predicts (before: about 1 m away, in the sensor's frame)
    assert rms < 1.5 * sigma and err_m["calibrated"].max() < 5 * sigma, err_m["calibrated"]
    assert np.sqrt(np.mean(err_m["nominal"] ** 2)) > 5 * rms
    predicted = _centres(cmds, "predicted", M)
    np.testing.assert_allclose(predicted, (tips["calibrated"] @ marker)[:, :3], atol=1e-6)
    seg = _array(objs["/meshcat/measurements/errors"]).reshape(-1, 2, 3)
    np.testing.assert_allclose(seg[:, 0], measured, atol=1e-6)
    np.testing.assert_allclose(seg[:, 1], predicted, atol=1e-6)

    # without --calibrated: RESULT.json's model, drawn with the same meshes at the same place
    page2 = d["dir"] / "view2.html"
    code, _, err = run(
        capsys, "view", "--robot", "panda", "--result", d["result"], "--data", d["test"],
        "--html", page2,
    )  # fmt: skip
    assert code == 0, err
    cmds2 = _commands(page2)
    tips2 = _drawn_tips(cmds2, "calibrated", d["cal"], "panda_hand_tcp")
    np.testing.assert_allclose(tips2, tips["calibrated"], atol=1e-6)


@pytest.mark.slow
def test_view_calibrated_urdf_that_is_not_the_results_model_is_refused(panda_run, capsys):
    d = panda_run
    nominal = load_robot_description("panda").urdf_path
    msg = assert_error(
        run(capsys, "view", "--robot", "panda", "--calibrated", nominal, "--result",
            d["result"], "--data", d["test"], "--html", d["dir"] / "x.html"),
        f"--calibrated {nominal} is not the calibrated model of {d['result']}",
    )  # fmt: skip
    assert "mm and" in msg
    assert not (d["dir"] / "x.html").exists()


@pytest.mark.slow
def test_view_result_fields_are_checked(panda_run, capsys, tmp_path):
    payload = json.loads(panda_run["result"].read_text())
    payload["planes"] = {"table": {"normal": [0.0, 0.0, 0.0], "offset": 0.1}}
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(payload))
    assert_error(
        run(capsys, "view", "--robot", "panda", "--result", bad, "--html", tmp_path / "v.html"),
        f"{bad}: planes.table.normal: not a unit normal",
    )
    payload["planes"] = {}
    payload["points"] = {"P1": {"xyz": [0.1, "x", 0.2]}}
    bad.write_text(json.dumps(payload))
    assert_error(
        run(capsys, "view", "--robot", "panda", "--result", bad, "--html", tmp_path / "v.html"),
        f"{bad}: points.P1.xyz[1]: expected a number",
    )
    assert not (tmp_path / "v.html").exists()


def test_view_without_meshes_draws_cylinders_and_says_so(tmp_path, capsys):
    desc = load_robot_description("ur5")
    urdf = tmp_path / "ur5.urdf"  # away from its meshes: package:// paths do not resolve
    shutil.copy(desc.urdf_path, urdf)
    page = tmp_path / "v.html"
    code, _, err = run(capsys, "view", "--urdf", urdf, "--tip", "tool0", "--html", page)
    assert code == 0, err
    warn = [s for s in err.splitlines() if s.startswith("kalibrot-pin: warning:")]
    assert len(warn) == 1 and "meshes unavailable, drawing the robots as cylinders" in warn[0]
    objs = _objects(_commands(page))
    assert any(p.startswith("/meshcat/nominal/links/") for p in objs)
    # with the meshes found, no warning and meshes; --cylinders asks for cylinders
    code, _, err = run(capsys, "view", "--robot", "ur5", "--html", page, "--force")
    assert code == 0 and "warning" not in err
    assert any(p.startswith("/meshcat/nominal/visuals/") for p in _objects(_commands(page)))
    code, _, err = run(capsys, "view", "--robot", "ur5", "--cylinders", "--html", page, "--force")
    assert code == 0 and "warning" not in err
    objs = _objects(_commands(page))
    assert not any("/visuals/" in p for p in objs) and "/meshcat/nominal/links/tool" in objs


# ------------------------------------------------------------------------ the live server
def _start(*extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "kalibrot_pin", "view", "--robot", "ur5", "--cylinders", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _url_and_server(proc: subprocess.Popen[str]) -> tuple[str, int, int]:
    """The printed URL, its port, and the server child this command started."""
    line = proc.stdout.readline()  # blocks until the URL is printed
    m = re.search(r"(http://127\.0\.0\.1:(\d+)/static/)", line)
    assert m, line + proc.stderr.read()
    servers = processes.children(proc.pid)
    assert len(servers) == 1, servers
    return m.group(1), int(m.group(2)), servers[0]


def _get(url: str) -> bytes:
    deadline = time.monotonic() + 30
    while True:
        try:
            with urllib.request.urlopen(url, timeout=5) as resp:
                assert resp.status == 200
                return resp.read(2000)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def _cleanup(proc: subprocess.Popen[str], server: int) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    if server:
        processes.kill(server)  # never leave the server behind, even on failure
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()


@pytest.mark.slow
@pytest.mark.skipif(not processes.HAS_PROC, reason="needs Linux /proc")
def test_live_view_serves_on_loopback_only_and_stops_on_sigterm():
    proc = _start()
    server = 0
    try:
        url, port, server = _url_and_server(proc)
        assert b"<html" in _get(url).lower()
        addresses = processes.listening(server)
        assert ("127.0.0.1", port) in addresses
        # before: the page listened on 0.0.0.0:7000 and [::]:7000 too
        assert {a for a, _ in addresses} == {"127.0.0.1"}, addresses
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
        assert proc.stderr.read() == ""  # no traceback, no warning (e.g. an unclosed socket)
        assert processes.wait_gone(server) and processes.wait_closed(port)
    finally:
        _cleanup(proc, server)


@pytest.mark.slow
@pytest.mark.skipif(not processes.HAS_PROC, reason="needs Linux /proc")
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGHUP])
def test_live_view_server_does_not_outlive_the_command(signum):
    proc = _start()
    server = 0
    try:
        url, port, server = _url_and_server(proc)
        _get(url)
        proc.send_signal(signum)
        proc.wait(timeout=30)
        # before: meshcat's server ran in a session of its own and kept listening
        assert processes.wait_gone(server), "the server outlived the command"
        assert processes.wait_closed(port)
    finally:
        _cleanup(proc, server)


@pytest.mark.slow
@pytest.mark.skipif(not processes.HAS_PROC, reason="needs Linux /proc")
def test_live_view_host_opts_out_of_loopback_with_a_warning():
    proc = _start("--host", "0.0.0.0")
    server = 0
    try:
        _, port, server = _url_and_server(proc)
        assert ("0.0.0.0", port) in processes.listening(server)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
        err = proc.stderr.read().splitlines()
        assert len(err) == 1, err
        assert err[0].startswith(
            "kalibrot-pin: warning: --host 0.0.0.0: the viewer listens on every interface"
        )
    finally:
        _cleanup(proc, server)


def test_live_view_on_an_address_not_of_this_machine_is_an_error(capsys):
    assert_error(
        run(capsys, "view", "--robot", "ur5", "--cylinders", "--host", "192.0.2.1"),
        "the meshcat server did not start: cannot listen on '192.0.2.1'",
    )

"""`view` of what `plan` writes: the configurations with the marker, sockets and notes assumed."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from kalibrot_pin.cli import main
from kalibrot_pin.urdf import load_robot_chain


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plan")
    args = ["plan", "--robot", "ur5", "--count", "10", "--pool", "300", "--marker", "0.02,0.01,0.12",
            "--out", str(folder / "poses.csv"), "--result", str(folder / "plan.json"), "--quiet"]  # fmt: skip
    assert main(args) == 0
    return folder


def _view(folder, capsys, *extra):
    out = folder / "scene.html"
    code = main(["view", "--robot", "ur5", "--cylinders", "--html", str(out), "--force", *extra])
    return code, out, capsys.readouterr()


def test_the_file_plan_wrote_is_shown_with_its_assumptions(planned, capsys):
    code, out, _ = _view(planned, capsys, "--data", str(planned / "poses.csv"), "--plan",
                         str(planned / "plan.json"))  # fmt: skip
    assert code == 0
    page = out.read_text(encoding="utf-8")
    assert "the marker at each planned configuration" in page
    assert "assumed: the marker at 0.02, 0.01, 0.12 m in the tip frame" in page


def test_without_the_plan_the_default_marker_is_said(planned, capsys):
    code, out, _ = _view(planned, capsys, "--data", str(planned / "poses.csv"))
    assert code == 0  # was refused: "no measurement columns"
    assert "no --plan: the default marker" in out.read_text(encoding="utf-8")


def test_a_plan_of_another_robot_is_refused(planned, capsys, tmp_path):
    record = json.loads((planned / "plan.json").read_text())
    record["joint_names"] = [f"j{i}" for i in range(6)]
    other = tmp_path / "other.json"
    other.write_text(json.dumps(record))
    code, out, io = _view(tmp_path, capsys, "--plan", str(other))
    assert code == 2 and not out.exists()
    assert "planned for the joints ['j0'" in io.err and "Traceback" not in io.err
    (tmp_path / "bad.json").write_text("{not json")
    code, _, io = _view(tmp_path, capsys, "--plan", str(tmp_path / "bad.json"))
    assert code == 2 and "cannot read it as JSON" in io.err


def test_the_marker_drawn_is_where_the_urdf_puts_it(planned):
    """Oracle: Pinocchio's tip frame of the URDF at the planned configurations, times the marker."""
    from kalibrot_pin.viewer._plan import marker_positions

    chain = load_robot_chain("ur5")
    record = json.loads((planned / "plan.json").read_text())
    q = np.asarray(record["configurations"])
    marker = np.asarray(record["marker"])
    got = marker_positions(chain.model, q, marker)
    pm = pin.buildModelFromUrdf(str(chain.urdf_path))
    data = pm.createData()
    fid = pm.getFrameId(chain.tip_link)
    for m in range(q.shape[0]):
        pin.framesForwardKinematics(pm, data, q[m])
        np.testing.assert_allclose(got[m], data.oMf[fid].act(marker), atol=1e-9)


def test_a_socket_plan_draws_its_sockets(tmp_path, capsys):
    args = ["plan", "--robot", "ur5", "--measure", "fixed-points", "--count", "12", "--pool", "300",
            "--out", str(tmp_path / "fp.csv"), "--result", str(tmp_path / "fp.json"), "--quiet"]  # fmt: skip
    assert main(args) == 0
    code, out, _ = _view(tmp_path, capsys, "--data", str(tmp_path / "fp.csv"), "--plan",
                         str(tmp_path / "fp.json"))  # fmt: skip
    assert code == 0
    page = out.read_text(encoding="utf-8")
    assert "sockets the plan assumed" in page and "assumed: the ball centre" in page

"""`plan`'s summary names what it assumed, and its tour length is the joint travel of its file."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from kalibrot_pin.cli import main


def _plan(tmp_path, capsys, *extra: str) -> tuple[str, np.ndarray, dict]:
    out, res = tmp_path / "poses.csv", tmp_path / "plan.json"
    args = ["plan", "--robot", "ur5", "--count", "12", "--pool", "400", "--out", str(out)]
    assert main([*args, "--result", str(res), "--force", *extra]) == 0
    text = capsys.readouterr().out
    q = np.loadtxt(out, delimiter=",", skiprows=1, usecols=range(6))
    return text, q, json.loads(res.read_text())


def test_the_default_marker_and_the_unchecked_line_of_sight_are_stated(tmp_path, capsys):
    text, _, record = _plan(tmp_path, capsys)
    assert "assumed: the marker at 0.05, 0, 0.1 m in the tip frame" in text
    assert "line of sight to the sensor not checked" in text
    assert record["marker"] == [0.05, 0.0, 0.1]


def test_a_given_marker_and_a_cone_are_stated(tmp_path, capsys):
    text, _, record = _plan(
        tmp_path, capsys, "--marker", "0.02,0.01,0.15", "--cone", "2,0,0.5,-1,0,0,40"
    )
    assert "assumed: the marker at 0.02, 0.01, 0.15 m in the tip frame" in text
    assert "line of sight: the marker inside the sensor's cone" in text
    assert "not checked (--cone" not in text
    assert record["marker"] == pytest.approx([0.02, 0.01, 0.15])


def test_fixed_points_name_the_ball_and_no_sensor(tmp_path, capsys):
    text, _, _ = _plan(tmp_path, capsys, "--measure", "fixed-points")
    assert "assumed: the ball centre at 0.05, 0, 0.1 m in the tip frame" in text
    assert "sensor" not in text.split("assumed:")[1].splitlines()[0]


def test_the_tour_length_is_the_joint_travel_of_the_written_file(tmp_path, capsys):
    text, q, record = _plan(tmp_path, capsys)
    m = re.search(
        r"tour: ([\d.]+) rad of joint travel .* in the order of poses.csv; ([\d.]+) rad", text
    )
    assert m is not None, text
    start = np.asarray(record["start"])
    path = np.vstack([start, q])
    travel = float(np.abs(np.diff(path, axis=0)).sum())  # independent of the package
    assert float(m.group(1)) == pytest.approx(travel, rel=1e-3)
    assert record["travel"] == pytest.approx(travel, rel=1e-9)
    assert float(m.group(2)) >= float(m.group(1)) * (1 - 1e-3)  # the order found is no longer

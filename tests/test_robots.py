"""example-robot-data robots by name."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from kalibrot_pin.exceptions import FrameNotFound
from kalibrot_pin.urdf import (
    available_robots,
    load_robot_chain,
    load_robot_description,
    parse_urdf,
    robots_directory,
)

ROBOTS = available_robots()


def test_robots_directory_is_the_installed_share_folder():
    root = robots_directory()
    assert root.parts[-4:] == ("cmeel.prefix", "share", "example-robot-data", "robots")
    assert (root / "ur_description").is_dir()


def test_available_robots_cover_the_arms_of_the_brief():
    for name in ("ur5", "ur10", "panda", "kinova", "xarm7", "z1", "talos_arm", "tiago", "talos"):
        assert name in ROBOTS
    assert list(ROBOTS) == sorted(ROBOTS)


@pytest.mark.parametrize("robot", ROBOTS)
def test_descriptions_point_to_existing_files_and_frames(robot):
    desc = load_robot_description(robot)
    urdf_path, package_dirs, tip, base = desc  # a tuple too
    assert urdf_path.is_file() and urdf_path.suffix == ".urdf"
    tree = parse_urdf(urdf_path.read_text(), str(urdf_path))
    assert tip in tree.links or tip in tree.joints
    assert base is None or base in tree.links
    # every package:// mesh resolves under the package dirs
    meshes = re.findall(r'filename="package://([^"]+)"', urdf_path.read_text())
    for rel in sorted(set(meshes))[:5]:
        assert any((Path(d) / rel).is_file() for d in package_dirs), rel


def test_default_chains():
    assert load_robot_description("panda").default_tip == "panda_hand_tcp"
    assert load_robot_chain("panda").n_joints == 7
    assert load_robot_chain("ur5").joint_names[0] == "shoulder_pan_joint"
    tiago = load_robot_chain("tiago")
    assert tiago.joint_names[0] == "torso_lift_joint"
    assert tiago.model.joint_types[0] == "prismatic"
    # overrides and DH options pass through
    sub = load_robot_chain("panda", tip="panda_link8", base="panda_link0", convention="modified")
    assert sub.tip_link == "panda_link8" and sub.model.convention == "modified"


def test_unknown_robot_lists_the_available_names():
    with pytest.raises(FrameNotFound, match=r"unknown robot 'ur42'; available: baxter, .*ur5"):
        load_robot_description("ur42")
    if "iiwa" not in ROBOTS:  # example-robot-data 6.0 does not ship it
        with pytest.raises(FrameNotFound, match=r"unknown robot 'iiwa'"):
            load_robot_description("iiwa")


def test_names_are_case_insensitive():
    assert load_robot_description("UR5") == load_robot_description("ur5")

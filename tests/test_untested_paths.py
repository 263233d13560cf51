"""Paths of urdf/, model/ and plots/ that no other test reached: bad input and rare branches.

Found by tracing the lines the other tests of these subpackages run. Each error test checks
the exception class and that the message names what was wrong and what was expected; each
branch test checks the result against an independent answer (Pinocchio, or the exported
URDF as Pinocchio reads it).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from kalibrot_pin.exceptions import DatasetError, ModelError, URDFError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel, KinematicTree, forward_kinematics
from kalibrot_pin.plots import (
    plot_identification_matrix,
    plot_parameter_changes,
    plot_parameters,
    plot_residuals,
)
from kalibrot_pin.urdf import (
    calibrated_urdf_text,
    calibration_origin_changes,
    dh_from_urdf,
    format_origin_changes,
    parse_urdf,
    urdf_from_dh,
    urdf_origin_changes,
)
from kalibrot_pin.urdf.chain import common_ancestor, dh_tree_from_urdf


def _joint(name, jtype, parent, child, xyz="0 0 0", rpy="0 0 0", axis="0 0 1") -> str:
    limit = (
        '<limit lower="-2" upper="2" effort="1" velocity="1"/>'
        if jtype in ("revolute", "prismatic")
        else ""
    )
    return (
        f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{limit}</joint>\n'
    )


def _robot(links, joints) -> str:
    body = "".join(f'<link name="{lk}"/>\n' for lk in links)
    return f'<robot name="r">\n{body}{"".join(joints)}</robot>\n'


ARM = _robot(
    ["base", "l1", "l2", "tip"],
    [
        _joint("j1", "revolute", "base", "l1", "0 0 0.3"),
        _joint("j2", "prismatic", "l1", "l2", "0.2 0 0.1", "0.3 0 0", "1 0 0"),
        _joint("tip_joint", "fixed", "l2", "tip", "0.05 0 0.1", "0 0.2 0"),
    ],
)


# ----------------------------------------------------------------------------- model
@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"base": [["a"] * 4] * 4}, r"`base` must be numeric, got"),
        ({"base": np.full((4, 4), np.nan)}, r"`base` has non-finite entries"),
        ({"tool": np.ones((4, 4))}, r"`tool` last row must be \[0, 0, 0, 1\], got \[1\.0"),
        ({"joint_names": ("a", "b", "c")}, r"`joint_names` has 3 entries but the model has 2"),
        ({"joint_limits": [[0.0, np.nan], [0.0, 1.0]]}, r"`joint_limits` contains NaN"),
    ],
)
def test_dh_model_refuses_bad_fields_by_name(changes, message):
    with pytest.raises(ModelError, match=message):
        DHModel([[0.1, 0, 0.2, 0], [0, 0, 0.3, 0]], "rr", **changes)


@pytest.mark.parametrize("name", ["", "a:b", "sensor", 3])
def test_kinematic_tree_refuses_bad_branch_names(name):
    arm = DHModel([[0.1, 0, 0.2, 0]], "r")
    with pytest.raises(ModelError, match=r"`branches`: names must be non-empty strings without"):
        KinematicTree(arm, branches={name: arm})


def test_kinematic_tree_refuses_what_is_not_a_model():
    arm = DHModel([[0.1, 0, 0.2, 0]], "r")
    with pytest.raises(ModelError, match=r"`main` must be a DHModel, got str"):
        KinematicTree("arm")  # type: ignore[arg-type]
    with pytest.raises(ModelError, match=r"`branches\['hand'\]` must be a DHModel, got int"):
        KinematicTree(arm, branches={"hand": 1})  # type: ignore[dict-item]
    with pytest.raises(ModelError, match=r"expected a DHModel or a KinematicTree, got list"):
        KinematicTree.of([arm])  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- URDF reading
@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('<robot name="r"><link/></robot>', r"<string>: a <link> has no name"),
        (
            '<robot name="r"><link name="a"/><joint type="fixed"/></robot>',
            r"<string>: a <joint> has no name",
        ),
        ('<robot name="r"></robot>', r"<string>: no <link> element"),
    ],
)
def test_parse_urdf_names_what_is_missing(text, message):
    with pytest.raises(URDFError, match=message):
        parse_urdf(text)


def test_parse_urdf_refuses_what_is_not_text():
    with pytest.raises(URDFError, match=r"arm\.urdf: expected the URDF XML text, got bytes"):
        parse_urdf(b"<robot/>", "arm.urdf")  # type: ignore[arg-type]


def test_dh_from_urdf_refuses_an_unknown_world():
    with pytest.raises(URDFError, match=r"`world` must be 'root' or 'base', got 'tool'"):
        dh_from_urdf(ARM, "tip", world="tool")


def test_links_of_two_trees_have_no_common_ancestor():
    text = _robot(
        ["a", "b", "c", "d"],
        [_joint("j1", "revolute", "a", "b"), _joint("j2", "revolute", "c", "d")],
    )
    with pytest.raises(URDFError, match=r"links 'b' and 'd' are in different trees"):
        common_ancestor(parse_urdf(text), "b", "d")


def test_a_tree_of_tips_needs_each_tip_on_its_own_branch():
    with pytest.raises(URDFError, match=r"tip 'l1' is above the other tips; expected one branch"):
        dh_tree_from_urdf(ARM, ["tip", "l1"])


def test_tips_forking_below_no_moving_joint_are_calibrated_each_on_its_own():
    text = _robot(
        ["base", "torso", "a1", "b1"],
        [
            _joint("torso_joint", "fixed", "base", "torso", "0 0 0.5"),
            _joint("ja", "revolute", "torso", "a1", "0 0.2 0"),
            _joint("jb", "revolute", "torso", "b1", "0 -0.2 0"),
        ],
    )
    with pytest.raises(URDFError, match=r"fork at 'torso' with no moving joint above it"):
        dh_tree_from_urdf(text, ["a1", "b1"])


def test_modified_fit_of_nearly_parallel_offset_axes_matches_pinocchio():
    """Axes 0.03 rad apart and 5 mm apart: a Hayati link whose x runs along the normal."""
    text = _robot(
        ["base", "l1", "l2", "l3", "tip"],
        [
            _joint("j1", "revolute", "base", "l1", "0 0 0.3"),
            _joint("j2", "revolute", "l1", "l2", "0.005 0 0.2", "0.03 0 0"),
            _joint("j3", "revolute", "l2", "l3", "0 0.1 0.2", "1.2 0 0"),
            _joint("tip_joint", "fixed", "l3", "tip", "0.05 0 0.1"),
        ],
    )
    chain = dh_from_urdf(text, "tip", convention="modified")
    assert chain.hayati_links == (2,)
    q = np.random.default_rng(3).uniform(-2, 2, (20, 3))
    np.testing.assert_allclose(
        forward_kinematics(chain.model, q).transforms(), chain.pinocchio_tip_poses(q), atol=1e-12
    )


# ----------------------------------------------------------------------------- URDF writing
def test_measurement_frame_needs_a_single_root():
    text = ARM.replace("</robot>", '<link name="stray"/></robot>')
    chain = dh_from_urdf(text, "tip", "base")
    with pytest.raises(URDFError, match=r"2 root links \['base', 'stray'\]; cannot add a parent"):
        calibrated_urdf_text(chain, chain.model, measurement_frame=np.eye(4))


def test_new_links_must_not_take_existing_names():
    text = _robot(
        ["base", "l1", "l1_calibrated"],
        [_joint("j1", "revolute", "base", "l1", "0 0 0.3")],
    )
    chain = dh_from_urdf(text, "l1", "base")
    moved = chain.model.replace(tool=se3.transform(None, [0.0, 0.0, 0.01]))
    with pytest.raises(URDFError, match=r"a link named 'l1_calibrated' already exists"):
        calibrated_urdf_text(chain, moved)


def test_markers_must_be_numbers():
    chain = dh_from_urdf(ARM, "tip")
    with pytest.raises(URDFError, match=r"`markers\[0\]` must be a numeric \(4, 4\) transform"):
        calibrated_urdf_text(chain, chain.model, markers=[["x", "y", "z"]])


def test_generated_urdf_makes_unlimited_revolute_joints_continuous():
    limits = [[-np.inf, np.inf], [-1.0, 1.0]]
    model = DHModel([[0.3, 0, 0.2, 0.5], [0, 0.1, 0.3, 0]], "rr", joint_limits=limits)
    tree = parse_urdf(urdf_from_dh(model))
    assert [tree.joints[n].type for n in model.joint_names] == ["continuous", "revolute"]
    assert tree.joints["q1"].limits == (-math.inf, math.inf)
    assert tree.joints["q2"].limits == (-1.0, 1.0)
    chain = dh_from_urdf(urdf_from_dh(model), "tool", "base_link")
    q = np.random.default_rng(4).uniform(-3, 3, (10, 2))
    np.testing.assert_allclose(
        chain.pinocchio_tip_poses(q), forward_kinematics(model, q).transforms(), atol=1e-12
    )


# ----------------------------------------------------------------------------- URDF diff
def test_prismatic_zero_offset_is_the_shift_along_its_axis():
    shifted = ARM.replace('xyz="0.2 0 0.1" rpy="0.3 0 0"', 'xyz="0.202 0 0.1" rpy="0.3 0 0"')
    (change,) = urdf_origin_changes(ARM, shifted)
    assert change.joint == "j2" and change.zero_offset_unit == "m"
    # the axis is x of the joint frame, whose rotation about x leaves x where it was
    assert change.zero_offset == pytest.approx(0.002, abs=1e-15)
    head, row = format_origin_changes([change]).splitlines()
    assert head.endswith("zero offset [mm]") and row.endswith(" 2.000")  # the unit in the header


def test_removed_joints_are_listed_with_their_origin():
    fewer = ARM.replace(_joint("tip_joint", "fixed", "l2", "tip", "0.05 0 0.1", "0 0.2 0"), "")
    (change,) = urdf_origin_changes(ARM, fewer)
    assert change.status == "removed" and change.zero_offset_unit == ""
    np.testing.assert_array_equal(change.old, parse_urdf(ARM).joints["tip_joint"].origin)
    line = format_origin_changes([change]).splitlines()[-1]
    assert line.startswith("removed: tip_joint (fixed, l2 -> tip): xyz 50.000 0.000 100.000 mm")


def test_a_tool_change_off_the_last_joint_is_the_origin_of_the_new_tool_link():
    """calibration_origin_changes reports what the exported URDF writes (read back)."""
    chain = dh_from_urdf(ARM, "l2")
    moved = chain.model.replace(
        tool=se3.transform(se3.exp3([0.0, 0.01, 0.0]), [0.001, 0.0, 0.002]) @ chain.model.tool
    )
    changes = calibration_origin_changes(chain, moved)
    assert [c.joint for c in changes] == ["l2_calibrated_joint"]
    written = parse_urdf(calibrated_urdf_text(chain, moved)).joints["l2_calibrated_joint"]
    np.testing.assert_allclose(changes[0].new, written.origin, atol=1e-15)
    np.testing.assert_allclose(changes[0].translation, written.origin[:3, 3], atol=1e-15)


# ----------------------------------------------------------------------------- plots
NAMES = ["d1", "theta1", "a1"]


def test_plots_name_the_argument_that_is_wrong():
    with pytest.raises(DatasetError, match=r"`initial` must be a numeric vector"):
        plot_parameters(NAMES, ["a", "b", "c"], [0.0, 0.0, 0.0])
    with pytest.raises(DatasetError, match=r"`groups` has 1 entries for 3 parameters"):
        plot_parameters(NAMES, [0.0] * 3, [0.0] * 3, groups=["1"])
    with pytest.raises(DatasetError, match=r"`groups` has 2 entries for 3 parameters"):
        plot_parameter_changes(NAMES, [0.0] * 3, None, ["mm"] * 3, groups=["1", "1"])
    with pytest.raises(DatasetError, match=r"`K` must be a numeric matrix"):
        plot_identification_matrix([["x"] * 3], NAMES)
    with pytest.raises(DatasetError, match=r"`K` has 2 rows but there are 1 row names"):
        plot_identification_matrix(np.eye(3)[:2], NAMES, row_names=["r1"])
    with pytest.raises(DatasetError, match=r"`held_out` must have shape \(M, 3\), got \(5,\)"):
        plot_residuals(np.zeros((5, 3)), np.zeros((5, 3)), "xyz", held_out=np.zeros(5))

"""URDF -> DH: exact forward kinematics against Pinocchio, Hayati choice, bad input."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kalibrot_pin.exceptions import FrameNotFound, URDFError
from kalibrot_pin.geometry import exp3, matrix_from_rpy, transform
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.urdf import (
    URDFChain,
    available_robots,
    dh_frames,
    dh_from_urdf,
    joint_frames,
    load_robot_chain,
    parse_urdf,
)

REQUIRED_ROBOTS = ("ur5", "ur10", "panda", "kinova", "xarm7", "z1", "talos_arm")
ROBOTS = available_robots()
FK_TOL = 1e-12  # measured: <= 3e-15 on every robot


# ----------------------------------------------------------------------------- helpers
def fmt(v) -> str:
    return " ".join(repr(float(x)) for x in np.ravel(v))


def joint_xml(name, jtype, parent, child, xyz=(0, 0, 0), rpy=(0, 0, 0), axis=None, extra=""):
    ax = f'<axis xyz="{fmt(axis)}"/>' if axis is not None else ""
    lim = (
        '<limit lower="-2" upper="2" effort="1" velocity="1"/>'
        if jtype
        in (
            "revolute",
            "prismatic",
        )
        else ""
    )
    return (
        f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/>{ax}{lim}{extra}</joint>\n'
    )


def robot_xml(links, joints, name="synthetic") -> str:
    body = "".join(f'<link name="{lk}"/>\n' for lk in links)
    return f'<?xml version="1.0"?>\n<robot name="{name}">\n{body}{"".join(joints)}</robot>\n'


def serial_xml(specs, tip_fixed=True, extra_joints=(), extra_links=()) -> str:
    """A serial chain: specs = [(type, xyz, rpy, axis), ...]; links l0..ln (+ tip)."""
    links = ["l0"]
    joints = []
    for i, (jt, xyz, rpy, axis) in enumerate(specs):
        links.append(f"l{i + 1}")
        joints.append(joint_xml(f"j{i + 1}", jt, f"l{i}", f"l{i + 1}", xyz, rpy, axis))
    if tip_fixed:
        links.append("tip")
        joints.append(
            joint_xml("tip_joint", "fixed", links[-2], "tip", (0.05, 0.01, 0.1), (0.3, -0.2, 0.1))
        )
    return robot_xml(links + list(extra_links), joints + list(extra_joints))


def assert_fk_matches(chain: URDFChain, q: np.ndarray, tol: float = FK_TOL) -> float:
    T_dh = forward_kinematics(chain.model, q).transforms()
    T_pin = chain.pinocchio_tip_poses(q)
    err = float(np.abs(T_dh - T_pin).max())
    assert err < tol, f"{chain}: FK differs from Pinocchio by {err:.2e}"
    return err


def random_q(chain: URDFChain, m: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (m, chain.n_joints))
    pris = chain.model.is_prismatic
    q[:, pris] = rng.uniform(-0.5, 0.5, (m, int(pris.sum())))
    return q


# ----------------------------------------------------------------------------- robots
def test_required_robots_are_installed():
    missing = [r for r in REQUIRED_ROBOTS if r not in ROBOTS]
    assert not missing, f"example-robot-data lacks {missing}"


@pytest.mark.parametrize("convention", ["standard", "modified"])
@pytest.mark.parametrize("robot", ROBOTS)
def test_robot_fk_equals_pinocchio(robot, convention):
    chain = load_robot_chain(robot, convention=convention)
    assert chain.model.convention == convention
    assert chain.model.joint_names == chain.joint_names
    assert_fk_matches(chain, random_q(chain, 25, seed=len(robot)))
    # limits come from the URDF
    pm = chain.pinocchio_model()
    for i, name in enumerate(chain.joint_names):
        j = pm.joints[pm.getJointId(name)]
        if j.nq == 1:
            assert chain.model.joint_limits[i, 0] == pytest.approx(pm.lowerPositionLimit[j.idx_q])
            assert chain.model.joint_limits[i, 1] == pytest.approx(pm.upperPositionLimit[j.idx_q])
        else:  # continuous
            assert np.isinf(chain.model.joint_limits[i]).all()


@pytest.mark.parametrize("robot", ["panda", "kinova", "tiago", "ur5"])
def test_link_offsets_move_with_their_dh_frames(robot):
    import pinocchio as pin

    chain = load_robot_chain(robot)
    pm = chain.pinocchio_model()
    data = pm.createData()
    q = random_q(chain, 5, seed=3)
    Q = chain.pinocchio_configuration(q)
    tree = parse_urdf(chain.urdf_text)
    links = [chain.base_link] + [tree.joints[j].child for j in chain.joint_names]
    for m in range(q.shape[0]):
        pin.framesForwardKinematics(pm, data, Q[m])
        F = dh_frames(chain.model, q[m])  # in the URDF root frame, as Pinocchio's oMf
        for k, link in enumerate(links):
            T_link = data.oMf[pm.getFrameId(link, pin.FrameType.BODY)].homogeneous
            np.testing.assert_allclose(F[k] @ chain.link_offsets[k], T_link, atol=1e-12)


def test_ur5_gets_hayati_on_parallel_axes_and_small_parameters():
    std = load_robot_chain("ur5")
    assert std.hayati_links == (2, 3)  # axes 2-3-4 are parallel
    assert std.model.hayati == (False, True, True, False, False, False)
    mod = load_robot_chain("ur5", convention="modified")
    assert mod.hayati_links == (3, 4)
    for chain in (std, mod):
        lengths = chain.model.params[~np.array(chain.model.hayati), 0]
        assert np.abs(lengths).max() < 0.2  # d values: no huge offsets
        assert np.abs(chain.model.params[:, 2]).max() < 0.5  # a values (UR5: 0.425, 0.392)
        betas = chain.model.params[np.array(chain.model.hayati), 0]
        np.testing.assert_allclose(betas, 0.0, atol=1e-12)
    # the textbook UR5 numbers appear: d1 = 0.089159, a2 = -0.425 / a3 = -0.39225 (in magnitude)
    assert std.model.params[0, 0] == pytest.approx(0.089159)
    np.testing.assert_allclose(np.sort(np.abs(std.model.params[:, 2]))[-2:], [0.39225, 0.425])
    assert load_robot_chain("kinova").hayati_links == (2,)


def test_hayati_can_be_disabled():
    chain = load_robot_chain("ur5", hayati=False)
    assert chain.hayati_links == ()
    assert_fk_matches(chain, random_q(chain, 10, seed=1))


def tilted_xml(angle: float) -> str:
    """3R arm whose axes 2 and 3 are parallel up to ``angle`` [rad], 0.4 m apart."""
    return serial_xml(
        [
            ("revolute", (0, 0, 0.1), (0, 0, 0), (0, 0, 1)),
            ("revolute", (0, 0, 0.2), (math.pi / 2, 0, 0), (0, 0, 1)),
            ("revolute", (0.4, 0, 0.0), (0, angle, 0), (0, 0, 1)),
        ]
    )


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_nearly_parallel_axes_are_well_conditioned_with_hayati(convention, caplog):
    chain = dh_from_urdf(tilted_xml(1e-6), "tip", convention=convention)
    link = 2 if convention == "standard" else 3
    assert chain.hayati_links == (link,)
    assert abs(chain.model.params[link - 1, 0]) == pytest.approx(1e-6, rel=1e-6)  # beta
    assert np.abs(chain.model.params[:, [0, 2]]).max() < 1.0
    assert_fk_matches(chain, random_q(chain, 20, seed=2))
    # classic DH on the same axes: the common normal lands ~0.4 m / 1e-6 rad away
    with caplog.at_level(logging.WARNING, logger="kalibrot_pin.urdf"):
        classic = dh_from_urdf(tilted_xml(1e-6), "tip", convention=convention, hayati=False)
    assert "nearly parallel" in caplog.text
    assert np.abs(classic.model.params[:, 0]).max() > 1e4
    assert_fk_matches(classic, random_q(classic, 20, seed=2), tol=1e-7)


def test_parallel_tolerance_controls_hayati():
    assert dh_from_urdf(tilted_xml(0.01), "tip").hayati_links == (2,)
    assert dh_from_urdf(tilted_xml(0.01), "tip", parallel_tolerance=1e-3).hayati_links == ()
    with pytest.raises(URDFError, match="parallel_tolerance"):
        dh_from_urdf(tilted_xml(0.01), "tip", parallel_tolerance=-1)


def test_negative_and_unaligned_axes_keep_q_equal_to_urdf_value():
    xml = serial_xml(
        [
            ("revolute", (0, 0, 0.1), (0, 0, 0), (0, 0, -1)),
            ("continuous", (0.1, 0.2, 0.3), (0.3, 0.2, 0.1), (0, -2, 0)),
            ("prismatic", (0.1, 0, 0), (0, 0.5, 0), (-1, 1, 0.5)),
            ("revolute", (0, 0.1, 0), (1.0, 0, 0), (1, 2, 3)),
        ]
    )
    chain = dh_from_urdf(xml, "tip")
    assert chain.urdf_joint_types == ("revolute", "continuous", "prismatic", "revolute")
    assert chain.model.joint_types == ("revolute", "revolute", "prismatic", "revolute")
    q = random_q(chain, 30, seed=4)
    np.testing.assert_array_equal(chain.to_dh_q(q), q)
    assert_fk_matches(chain, q)
    # DH z axes are the signed URDF axes
    tree = parse_urdf(xml)
    J = joint_frames(chain.model)
    for i, name in enumerate(chain.joint_names):
        j = tree.joints[name]
        k = chain.path_links.index(j.child)
        np.testing.assert_allclose(J[i][:3, 2], chain.link_poses[k][:3, :3] @ j.axis, atol=1e-15)
    # continuous joint: Pinocchio nq = 2
    assert chain.pinocchio_configuration(q).shape == (30, 5)


def test_tip_as_joint_name_and_base_below_root():
    full = load_robot_chain("panda")
    sub = dh_from_urdf(full.urdf_path, "panda_hand_tcp_joint", "panda_link2")
    assert sub.tip_link == "panda_hand_tcp"
    assert sub.joint_names == full.joint_names[2:]
    assert "panda_finger_joint1" not in sub.joint_names  # branch ignored
    assert sub.fixed_joint_names == ("panda_joint8", "panda_hand_joint", "panda_hand_tcp_joint")
    assert_fk_matches(sub, random_q(sub, 10, seed=5))


def test_z1_link_and_fixed_joint_with_the_same_name():
    chain = load_robot_chain("z1")  # tip "gripperStator" is a link and a joint
    assert chain.tip_link == "gripperStator"
    assert_fk_matches(chain, random_q(chain, 10, seed=6))


def test_chain_fields_and_repr(tmp_path):
    chain = load_robot_chain("ur5")
    assert chain.base_link == "base_link" and chain.tip == "tool0"
    assert len(chain.path_links) == len(chain.path_joint_names) + 1
    assert chain.path_bodies[0] == 0 and chain.path_bodies[-1] == 6
    assert chain.link_offsets.shape == (7, 4, 4)
    assert chain.urdf_text == Path(chain.urdf_path).read_text()
    assert chain.package_dirs and Path(chain.package_dirs[0]).is_dir()
    assert "ur5_robot.urdf" in repr(chain) and "hayati links [2, 3]" in repr(chain)
    pm = chain.pinocchio_model()
    assert pm.frames[chain.tip_frame_id].name == "tool0"
    # a string gives the same model as the file
    same = dh_from_urdf(chain.urdf_text, "tool0", "base_link")
    assert same.urdf_path is None and same.model.allclose(chain.model, atol=0.0)


def test_pinocchio_geometry_resolves_package_meshes():
    chain = load_robot_chain("panda")
    geom = chain.pinocchio_geometry()
    paths = [g.meshPath for g in geom.geometryObjects]
    assert len(paths) == 11 and all(Path(p).is_file() for p in paths)
    assert chain.pinocchio_geometry(kind="collision").ngeoms > 0
    with pytest.raises(URDFError, match=r"unknown geometry kind 'mesh'"):
        chain.pinocchio_geometry(kind="mesh")


def test_mimic_joint_outside_the_chain_is_ignored():
    specs = [("revolute", (0, 0, 0.1), (0, 0, 0), (0, 0, 1))] * 2
    fingers = [
        joint_xml("f1", "prismatic", "l2", "finger1", (0, 0.02, 0.1), axis=(0, 1, 0)),
        joint_xml("f2", "prismatic", "l2", "finger2", (0, -0.02, 0.1), axis=(0, -1, 0),
                  extra='<mimic joint="f1"/>'),
    ]  # fmt: skip
    xml = serial_xml(specs, extra_joints=fingers, extra_links=["finger1", "finger2"])
    chain = dh_from_urdf(xml, "tip")
    assert chain.joint_names == ("j1", "j2")
    assert_fk_matches(chain, random_q(chain, 5, seed=7))


# ----------------------------------------------------------------------------- bad input
GOOD = serial_xml([("revolute", (0, 0, 0.1), (0, 0, 0), (0, 0, 1))] * 2)


def test_missing_file(tmp_path):
    with pytest.raises(URDFError, match=r"URDF file not found: .*nope\.urdf"):
        dh_from_urdf(tmp_path / "nope.urdf", "tip")


def test_malformed_xml(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(URDFError, match=r"bad\.urdf: malformed XML: mismatched tag: line 1"):
        dh_from_urdf(path, "a")
    with pytest.raises(URDFError, match=r"<string>: root element is <model>, expected <robot>"):
        dh_from_urdf("<model/>", "a")


def test_unknown_tip_and_base_list_names():
    with pytest.raises(FrameNotFound, match=r"<string>: unknown tip link or joint 'nope'; "
                       r"available: l0, l1, l2, tip, j1"):  # fmt: skip
        dh_from_urdf(GOOD, "nope")
    with pytest.raises(FrameNotFound, match=r"unknown base link 'world'; available: l0, l1"):
        dh_from_urdf(GOOD, "tip", "world")
    with pytest.raises(KeyError):  # FrameNotFound is a KeyError too
        dh_from_urdf(GOOD, "nope")


def test_tip_not_below_base():
    with pytest.raises(URDFError, match=r"tip 'l1' \(link 'l1'\) is not below base link 'l2'"):
        dh_from_urdf(GOOD, "l1", "l2")
    with pytest.raises(URDFError, match=r"tip 'l0' is the base link 'l0'"):
        dh_from_urdf(GOOD, "l0")


def test_loop_is_rejected():
    xml = GOOD.replace("</robot>", joint_xml("loop", "fixed", "l0", "l2") + "</robot>")
    with pytest.raises(URDFError, match=r"joint 'loop': link 'l2' is already the child of joint "
                       r"'j2' \(a kinematic loop"):  # fmt: skip
        dh_from_urdf(xml, "tip")


def test_mimic_inside_the_chain_is_rejected():
    xml = GOOD.replace('<limit lower="-2" upper="2" effort="1" velocity="1"/></joint>\n<joint '
                       'name="tip_joint"', '<limit lower="-2" upper="2" effort="1" velocity="1"/>'
                       '<mimic joint="j1"/></joint>\n<joint name="tip_joint"')  # fmt: skip
    assert "<mimic" in xml
    with pytest.raises(URDFError, match=r"joint 'j2' mimics joint 'j1' inside the chain"):
        dh_from_urdf(xml, "tip")


@pytest.mark.parametrize("jtype", ["floating", "planar"])
def test_unsupported_joint_type_in_chain(jtype):
    xml = GOOD.replace('name="j2" type="revolute"', f'name="j2" type="{jtype}"')
    with pytest.raises(URDFError, match=rf"joint 'j2' of type '{jtype}' is inside the chain"):
        dh_from_urdf(xml, "tip")
    # outside the chain it is fine
    assert dh_from_urdf(xml, "l1").joint_names == ("j1",)


def test_unknown_joint_type_and_zero_axis_and_bad_numbers():
    with pytest.raises(URDFError, match=r"joint 'j2': unknown type 'hinge'"):
        dh_from_urdf(GOOD.replace('name="j2" type="revolute"', 'name="j2" type="hinge"'), "tip")
    zero = GOOD.replace('<axis xyz="0.0 0.0 1.0"/>', '<axis xyz="0 0 0"/>', 1)
    with pytest.raises(URDFError, match=r"joint 'j1': zero-length <axis xyz='0 0 0'>"):
        dh_from_urdf(zero, "tip")
    bad = GOOD.replace('xyz="0.0 0.0 0.1"', 'xyz="0 zero 0.1"', 1)
    with pytest.raises(URDFError, match=r"joint 'j1' <origin xyz>: expected 3 finite numbers, "
                       r"got '0 zero 0.1'"):  # fmt: skip
        dh_from_urdf(bad, "tip")
    nan = GOOD.replace('rpy="0.0 0.0 0.0"', 'rpy="0 nan 0"', 1)
    with pytest.raises(URDFError, match=r"<origin rpy>: expected 3 finite numbers"):
        dh_from_urdf(nan, "tip")


def test_undefined_link_and_roots_and_no_moving_joint():
    with pytest.raises(URDFError, match=r"joint 'j1': parent link 'l0' is not defined"):
        dh_from_urdf(GOOD.replace('<link name="l0"/>', ""), "tip")
    two_roots = GOOD.replace('<link name="tip"/>', '<link name="tip"/><link name="lonely"/>')
    with pytest.raises(URDFError, match=r"2 root links \['l0', 'lonely'\]; pass `base`"):
        dh_from_urdf(two_roots, "tip")
    assert dh_from_urdf(two_roots, "tip", "l0").n_joints == 2
    with pytest.raises(URDFError, match=r"no moving joint between 'l2' and 'tip'"):
        dh_from_urdf(GOOD, "tip", "l2")


def test_unknown_convention():
    with pytest.raises(ValueError, match=r"unknown DH convention 'craig'"):
        dh_from_urdf(GOOD, "tip", convention="craig")


# ----------------------------------------------------------------------------- hypothesis
AXES = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (-1, 0, 0), (0, -1, 0), (0, 0, -1)]


@st.composite
def synthetic_urdfs(draw, max_joints: int = 6) -> tuple[str, str]:
    """Random URDF text with a serial chain l0 -> ... -> tip, and the tip name.

    Joints: revolute / continuous / prismatic with signed, unaligned or non-unit axes, fixed
    joints in between, degenerate placements (parallel, intersecting, coincident axes),
    and side branches (fixed links and mimic fingers).
    """
    n = draw(st.integers(1, max_joints))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    links = ["l0"]
    joints = []
    prev = "l0"
    k = 0
    for i in range(n):
        for _ in range(draw(st.integers(0, 2))):  # fixed joints before the moving one
            k += 1
            name = f"fx{k}"
            links.append(name)
            joints.append(joint_xml(f"{name}_joint", "fixed", prev, name,
                                    rng.uniform(-0.3, 0.3, 3), rng.uniform(-3, 3, 3)))  # fmt: skip
            prev = name
        jt = draw(st.sampled_from(["revolute", "revolute", "continuous", "prismatic"]))
        kind = draw(st.sampled_from(["signed", "signed", "random", "scaled"]))
        if kind == "signed":
            axis = np.array(draw(st.sampled_from(AXES)), dtype=float)
        else:
            axis = rng.normal(size=3)
            if kind == "scaled":
                axis *= rng.uniform(0.1, 5.0)
        place = draw(st.sampled_from(["random", "parallel", "intersecting", "coincident"]))
        xyz = rng.uniform(-0.4, 0.4, 3)
        rpy = rng.uniform(-math.pi, math.pi, 3)
        if place in ("parallel", "coincident"):
            rpy = np.zeros(3)  # same axis direction as the previous joint (if any)
        if place in ("intersecting", "coincident"):
            xyz = np.zeros(3)
        child = f"l{i + 1}"
        links.append(child)
        joints.append(joint_xml(f"j{i + 1}", jt, prev, child, xyz, rpy, axis))
        if draw(st.booleans()):  # a branch: a sensor link and a mimic finger
            links += [f"s{i + 1}", f"g{i + 1}"]
            joints.append(joint_xml(f"s{i + 1}_joint", "fixed", child, f"s{i + 1}", (0.1, 0, 0)))
            joints.append(joint_xml(f"g{i + 1}_joint", "revolute", child, f"g{i + 1}",
                                    axis=(0, 1, 0), extra=f'<mimic joint="j{i + 1}"/>'))  # fmt: skip
        prev = child
    tip = prev
    if draw(st.booleans()):
        links.append("tip")
        joints.append(joint_xml("tip_joint", "fixed", prev, "tip",
                                rng.uniform(-0.2, 0.2, 3), rng.uniform(-3, 3, 3)))  # fmt: skip
        tip = draw(st.sampled_from(["tip", "tip_joint"]))
    return robot_xml(links, joints), tip


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(synthetic_urdfs(), st.sampled_from(["standard", "modified"]), st.integers(0, 1000))
def test_random_urdf_chains_match_pinocchio(case, convention, seed):
    xml, tip = case
    chain = dh_from_urdf(xml, tip, convention=convention)
    assert_fk_matches(chain, random_q(chain, 8, seed), tol=1e-11)
    # offsets: each child link frame = DH frame k · offset k, at any configuration
    q = random_q(chain, 1, seed + 1)[0]
    F = dh_frames(chain.model, q)
    tree = parse_urdf(xml)
    T = np.eye(4)
    poses = {chain.base_link: T}
    for jn in chain.path_joint_names:
        j = tree.joints[jn]
        value = q[chain.joint_names.index(jn)] if jn in chain.joint_names else 0.0
        T = T @ j.origin @ j.motion(value)
        poses[j.child] = T
    for k, jn in enumerate(chain.joint_names):
        np.testing.assert_allclose(
            F[k + 1] @ chain.link_offsets[k + 1], poses[tree.joints[jn].child], atol=1e-11
        )


def test_parse_helpers_are_consistent():
    tree = parse_urdf(GOOD)
    assert tree.roots == ("l0",)
    assert tree.path_to("tip") == ["j1", "j2", "tip_joint"]
    j = tree.joints["j1"]
    np.testing.assert_allclose(j.motion(0.3)[:3, :3], exp3(np.array([0, 0, 0.3])))
    np.testing.assert_allclose(
        tree.joints["tip_joint"].origin,
        transform(matrix_from_rpy(np.array([0.3, -0.2, 0.1])), np.array([0.05, 0.01, 0.1])),
    )


# ----------------------------------------------------------------------------- issue 12
ENTITY_ORIGIN = (
    '<?xml version="1.0"?>\n<!DOCTYPE robot [\n  <!ENTITY off "0.5 0 0">\n]>\n'
    + GOOD.replace('xyz="0.0 0.0 0.1"', 'xyz="&off;"', 1)
)


def test_an_entity_declaration_is_refused_with_its_line(tmp_path):
    # Python's XML parser expands &off; and Pinocchio's does not: two different robots
    path = tmp_path / "ent.urdf"
    path.write_text(ENTITY_ORIGIN)
    with pytest.raises(URDFError, match=r"ent\.urdf, line 2: entity declarations .* are not "
                       r"supported \(Pinocchio's URDF parser does not expand them\)"):  # fmt: skip
        dh_from_urdf(path, "tip")
    named = ENTITY_ORIGIN.replace('name="j1"', 'name="&off;"').replace('xyz="&off;"', 'xyz="0 0 1"')
    with pytest.raises(URDFError, match=r"line 2: entity declarations"):
        parse_urdf(named)


def test_an_entity_reference_is_refused_with_its_line():
    ref = GOOD.replace('name="j2"', 'name="&joint2;"')
    line = ref[: ref.index("&joint2;")].count("\n") + 1
    with pytest.raises(URDFError, match=rf"<string>, line {line}: entity reference '&joint2;' is "
                       r"not supported"):  # fmt: skip
        parse_urdf(ref)


def test_predefined_entities_and_character_references_read_as_pinocchio_reads_them():
    import pinocchio as pin

    xml = GOOD.replace('name="j2"', 'name="j&#50;&amp;&lt;"').replace(
        'xyz="0.0 0.0 0.1"', 'xyz="&#48;.25 0 0.1"', 1
    )
    xml = xml.replace("<robot", "<!-- &nope; <!ENTITY x 'y'> -->\n<robot", 1)
    xml = xml.replace('<link name="l1"/>', '<link name="l1"><![CDATA[&nope;]]></link>', 1)
    assert "CDATA" in xml
    xml = '<?xml version="1.0"?>\n<!DOCTYPE robot>\n' + xml.split("\n", 1)[1]
    tree = parse_urdf(xml)
    assert "j2&<" in tree.joints
    pm = pin.buildModelFromXML(xml)
    assert list(pm.names)[1:] == ["j1", "j2&<"]
    np.testing.assert_allclose(
        pm.jointPlacements[1].translation, tree.joints["j1"].origin[:3, 3], atol=1e-15
    )
    assert tree.joints["j1"].origin[0, 3] == 0.25


@pytest.mark.parametrize("text", ["1_0 0 0", "\uff11 0 0", "0x1 0 0", "1 0 \u0663", "inf 0 0"])
def test_urdf_numbers_are_plain_ascii_decimals(text):
    bad = GOOD.replace('xyz="0.0 0.0 0.1"', f'xyz="{text}"', 1)
    with pytest.raises(URDFError, match=r"joint 'j1' <origin xyz>: expected 3 finite numbers"):
        parse_urdf(bad)


@settings(max_examples=200, deadline=None)
@given(st.text(alphabet="0123456789+-.eE_ni\uff11\u0663x", min_size=1, max_size=8))
def test_urdf_number_grammar_against_float(token):
    """Accepted iff Python's float() reads it as a finite number AND it is ASCII without '_'."""
    try:
        value = float(token)
        expected = math.isfinite(value) and token.isascii() and "_" not in token
    except ValueError:
        expected = False
    xml = GOOD.replace('<limit lower="-2" upper="2"', f'<limit lower="{token}" upper="1.79e308"', 1)
    try:
        lo = parse_urdf(xml).joints["j1"].limits[0]
    except URDFError as err:
        assert not expected, err
        assert "<limit lower>: expected 1 finite numbers" in str(err)
    else:
        assert expected and lo == value


class _CountingStr(str):
    """A name that counts its equality comparisons (a dict or set lookup compares once)."""

    comparisons = 0

    def __eq__(self, other):
        _CountingStr.comparisons += 1
        return str.__eq__(self, other)

    __hash__ = str.__hash__


def _comparisons_to_parse(n_links: int, monkeypatch) -> int:
    import xml.etree.ElementTree as ET

    import kalibrot_pin.urdf.tree as tree_module

    real = ET.fromstring

    def counting_fromstring(text):
        root = real(text)
        for el in root.iter():
            for key, value in el.attrib.items():
                el.set(key, _CountingStr(value))
        return root

    monkeypatch.setattr(tree_module.ET, "fromstring", counting_fromstring)
    xml = serial_xml([("revolute", (0, 0, 0.1), (0, 0, 0), (0, 0, 1))] * 2)
    extra = "".join(
        f'<link name="x{i}"/>' + joint_xml(f"xj{i}", "fixed", f"x{i - 1}" if i else "l0", f"x{i}")
        for i in range(n_links)
    )
    xml = xml.replace("</robot>", extra + "</robot>")
    _CountingStr.comparisons = 0
    tree = parse_urdf(xml)
    assert len(tree.links) == n_links + 4
    return _CountingStr.comparisons


def test_parsing_is_linear_in_the_number_of_links(monkeypatch):
    """Name comparisons grow 10x for 10x links (the duplicate-link check was quadratic)."""
    small = _comparisons_to_parse(300, monkeypatch)
    large = _comparisons_to_parse(3000, monkeypatch)
    assert large <= 12 * small, (small, large)


def test_a_chain_keeps_its_parsed_tree():
    chain = dh_from_urdf(GOOD, "tip")
    assert chain.tree is chain.tree and set(chain.tree.joints) == {"j1", "j2", "tip_joint"}
    import dataclasses

    other = dataclasses.replace(chain, urdf_text=GOOD.replace('name="j2"', 'name="k2"'))
    assert "k2" in other.tree.joints  # a new text is parsed again, never a stale tree

"""DH -> URDF: patched calibrated URDFs keep everything else verbatim and have the DH FK."""

from __future__ import annotations

import importlib.util
import os
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import configurations, dh_models
from test_urdf import GOOD, ROBOTS, random_q, synthetic_urdfs

from kalibrot_pin.exceptions import OutputError, URDFError
from kalibrot_pin.geometry import exp6, inverse
from kalibrot_pin.model import DHModel, forward_kinematics
from kalibrot_pin.urdf import (
    URDFChain,
    calibrated_link_poses,
    calibrated_urdf_text,
    dh_from_urdf,
    load_robot_chain,
    parse_urdf,
    urdf_from_dh,
    write_calibrated_urdf,
)
from kalibrot_pin.urdf._text import origin_attributes

URDF_DIR = Path(__file__).resolve().parents[1] / "urdf"


def perturbed(model: DHModel, seed: int, scale: float = 1e-2) -> DHModel:
    rng = np.random.default_rng(seed)
    x = model.vector + rng.normal(0.0, scale, model.n_params)
    return model.with_vector(x).replace(
        base=model.base @ exp6(rng.normal(0.0, scale, 6)),
        tool=model.tool @ exp6(rng.normal(0.0, scale, 6)),
    )


def pin_tip_poses(text: str, chain: URDFChain, q: np.ndarray, tip: str | None = None) -> np.ndarray:
    """Pinocchio T_root_tip (oMf[tip]) of a URDF text, through a fresh chain on that text."""
    other = dh_from_urdf(text, tip or chain.tip_link, chain.base_link)
    return other.pinocchio_tip_poses(q)


def element_signature(text: str, skip_origins_of: set[str]) -> Counter:
    """Multiset of (path, tag, attributes) of every element, except patched joint origins."""
    out: Counter = Counter()

    def walk(el: ET.Element, path: str, joint: str | None) -> None:
        for child in el:
            jn = child.get("name") if child.tag == "joint" and el.tag == "robot" else joint
            attrs = dict(child.attrib)
            if child.tag == "origin" and el.tag == "joint" and joint in skip_origins_of:
                attrs = {}
            out[(path, child.tag, tuple(sorted(attrs.items())), (child.text or "").strip())] += 1
            walk(child, f"{path}/{child.tag}", jn)

    walk(ET.fromstring(text), "robot", None)
    return out


# ----------------------------------------------------------------------------- robots
@pytest.mark.parametrize("robot", ROBOTS)
def test_unchanged_parameters_reproduce_the_original(robot):
    chain = load_robot_chain(robot)
    text = calibrated_urdf_text(chain, chain.model)
    assert text == chain.urdf_text  # nothing to patch: byte-identical
    # the placements computed for an unchanged model are the original joint origins
    tree = parse_urdf(chain.urdf_text)
    for conv in ("standard", "modified"):
        ch = load_robot_chain(robot, convention=conv)
        poses, residual = calibrated_link_poses(ch, ch.model)
        np.testing.assert_allclose(residual, np.eye(4), atol=1e-12)
        for k, jn in enumerate(ch.path_joint_names):
            new = inverse(poses[k]) @ poses[k + 1]
            np.testing.assert_allclose(new, tree.joints[jn].origin, atol=1e-12)


@pytest.mark.parametrize("robot", ROBOTS)
def test_perturbed_export_loads_and_matches_the_calibrated_model(robot, tmp_path):
    import pinocchio as pin
    import yourdfpy

    chain = load_robot_chain(robot)
    cal = perturbed(chain.model, seed=len(robot))
    out = write_calibrated_urdf(chain, cal, tmp_path / f"{robot}_calibrated.urdf")
    text = out.read_text()
    # both loaders accept it
    pin.buildModelFromUrdf(str(out))
    yourdfpy.URDF.load(str(out), build_scene_graph=False, load_meshes=False)
    # tip FK equals the calibrated DH model (the z1 tip is the child of a moving joint)
    tip = chain.tip_link if "_calibrated" not in text else f"{chain.tip_link}_calibrated"
    q = random_q(chain, 15, seed=11)
    err = np.abs(pin_tip_poses(text, chain, q, tip) - forward_kinematics(cal, q).transforms())
    assert err.max() < 1e-9
    # only joint origins of the chain changed; meshes, mimic, transmission... kept verbatim
    before = element_signature(chain.urdf_text, set(chain.path_joint_names))
    after = element_signature(text, set(chain.path_joint_names))
    added = after - before
    assert before - after == Counter()
    assert all(k[1] in ("link", "joint", "parent", "child", "origin") for k in added)
    assert len(added) <= 5  # at most one extra tool link + joint
    for tag in ("<mimic", "<transmission", "<gazebo", "package://", "<!--"):
        assert text.count(tag) == chain.urdf_text.count(tag)
    meshes = [m.get("filename") for m in ET.fromstring(text).iter("mesh")]
    assert meshes == [m.get("filename") for m in ET.fromstring(chain.urdf_text).iter("mesh")]
    # lines outside the chain's joint origins are untouched
    changed = set(text.splitlines()) - set(chain.urdf_text.splitlines())
    assert all("<origin" in ln or "_calibrated" in ln or "<link" in ln or "</joint" in ln
               or "<parent" in ln or "<child" in ln or "<joint" in ln for ln in changed)  # fmt: skip


def test_modified_and_hayati_calibrations_export_exactly():
    chain = load_robot_chain("ur5", convention="modified")
    cal = perturbed(chain.model, seed=3)
    text = calibrated_urdf_text(chain, cal)
    q = random_q(chain, 10, seed=4)
    np.testing.assert_allclose(
        pin_tip_poses(text, chain, q), forward_kinematics(cal, q).transforms(), atol=1e-12
    )
    # a calibrated model in another parametrisation is refused (link frames would be ambiguous)
    std = load_robot_chain("ur5")
    with pytest.raises(URDFError, match=r"calibrated model is standard DH with Hayati links "
                       r"\[2, 3\] but the chain of .*ur5_robot.urdf is modified with Hayati "
                       r"links \[3, 4\]"):  # fmt: skip
        calibrated_urdf_text(chain, std.model)


def test_joint_offsets_are_folded_into_origins_not_calibration_tags():
    chain = load_robot_chain("panda")
    params = np.array(chain.model.params)
    params[:, 1] += 0.01  # joint zero offsets
    cal = chain.model.replace(params=params)
    text = calibrated_urdf_text(chain, cal)
    assert "<calibration" not in text
    q = np.zeros((1, 7))
    np.testing.assert_allclose(
        pin_tip_poses(text, chain, q), forward_kinematics(cal, q).transforms(), atol=1e-12
    )
    # the URDF axes never change
    ax0 = [a.get("xyz") for a in ET.fromstring(chain.urdf_text).iter("axis")]
    assert [a.get("xyz") for a in ET.fromstring(text).iter("axis")] == ax0


def test_measurement_frame_and_markers():
    import pinocchio as pin

    chain = load_robot_chain("ur5")
    cal = perturbed(chain.model, seed=8)
    rng = np.random.default_rng(9)
    T_meas_base = exp6(rng.normal(0, 0.5, 6))
    markers = [exp6(rng.normal(0, 0.1, 6)), np.array([0.0, 0.02, 0.05])]
    text = calibrated_urdf_text(cal_chain := chain, cal, measurement_frame=T_meas_base,
                                markers=markers)  # fmt: skip
    pm = pin.buildModelFromXML(text)
    assert pm.frames[pm.getFrameId("measurement_frame", pin.FrameType.BODY)].parentJoint == 0
    data = pm.createData()
    q = random_q(cal_chain, 4, seed=10)
    Q = dh_from_urdf(text, "tool0", "base_link").pinocchio_configuration(q)
    T_tool = forward_kinematics(cal, q).transforms()
    for m in range(q.shape[0]):
        pin.framesForwardKinematics(pm, data, Q[m])
        T_meas = data.oMf[pm.getFrameId("measurement_frame", pin.FrameType.BODY)].homogeneous
        for k, mk in enumerate(markers):
            T_mk = np.eye(4)
            if mk.shape == (4, 4):
                T_mk = mk
            else:
                T_mk[:3, 3] = mk
            T = inverse(T_meas) @ data.oMf[pm.getFrameId(f"marker_{k + 1}")].homogeneous
            np.testing.assert_allclose(T, T_meas_base @ T_tool[m] @ T_mk, atol=1e-12)
    with pytest.raises(URDFError, match=r"`measurement_frame` is not a rigid transform"):
        calibrated_urdf_text(chain, cal, measurement_frame=np.diag([2.0, 1, 1, 1]))
    with pytest.raises(URDFError, match=r"`markers\[0\]` must be a finite \(4, 4\) transform"):
        calibrated_urdf_text(chain, cal, markers=[np.zeros(2)])
    with pytest.raises(URDFError, match=r"a link named 'measurement_frame' already exists"):
        chain2 = dh_from_urdf(text, "tool0", "base_link")
        calibrated_urdf_text(chain2, cal, measurement_frame=np.eye(4))


def test_tip_that_is_the_child_of_a_moving_joint_gets_a_tool_link(caplog):
    chain = dh_from_urdf(GOOD, "l2")
    cal = perturbed(chain.model, seed=1)
    text = calibrated_urdf_text(chain, cal)
    assert "l2_calibrated" in text and "new fixed link" in caplog.text
    q = random_q(chain, 6, seed=2)
    np.testing.assert_allclose(
        pin_tip_poses(text, chain, q, "l2_calibrated"),
        forward_kinematics(cal, q).transforms(),
        atol=1e-12,
    )


def test_joint_without_origin_gets_one_inserted():
    xml = GOOD.replace('<origin xyz="0.0 0.0 0.1" rpy="0.0 0.0 0.0"/>', "", 1)
    chain = dh_from_urdf(xml, "tip")
    cal = perturbed(chain.model, seed=2)
    text = calibrated_urdf_text(chain, cal)
    q = random_q(chain, 5, seed=3)
    np.testing.assert_allclose(
        pin_tip_poses(text, chain, q), forward_kinematics(cal, q).transforms(), atol=1e-12
    )


def test_comments_and_nested_joint_elements_are_not_patched():
    xml = GOOD.replace(
        "</robot>",
        '<!-- <joint name="j1" type="fixed"><origin xyz="9 9 9"/></joint> -->\n'
        '<transmission name="t"><joint name="j1"><origin xyz="8 8 8"/></joint></transmission>\n'
        "</robot>",
    )
    chain = dh_from_urdf(xml, "tip")
    text = calibrated_urdf_text(chain, perturbed(chain.model, seed=4))
    assert '<origin xyz="9 9 9"/>' in text and '<origin xyz="8 8 8"/>' in text


def test_incompatible_model_is_rejected():
    chain = dh_from_urdf(GOOD, "tip")
    with pytest.raises(URDFError, match=r"calibrated model has joints \('revolute',\) but the "
                       r"chain 'l0' -> 'tip' of <string> has \('revolute', 'revolute'\)"):  # fmt: skip
        calibrated_urdf_text(chain, DHModel([[0, 0, 1, 0]], "r"))
    with pytest.raises(URDFError, match=r"`calibrated` must be a DHModel, got ndarray"):
        calibrated_urdf_text(chain, np.zeros((2, 4)))  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- writing
def test_write_refuses_input_and_existing_files(tmp_path):
    src = tmp_path / "robot.urdf"
    src.write_text(GOOD)
    chain = dh_from_urdf(src, "tip")
    cal = perturbed(chain.model, seed=5)
    with pytest.raises(OutputError, match=r"output file .*robot\.urdf is also an input file"):
        write_calibrated_urdf(chain, cal, src, force=True)
    out = tmp_path / "out.urdf"
    write_calibrated_urdf(chain, cal, out)
    first = out.read_text()
    with pytest.raises(OutputError, match=r"output file .*out\.urdf exists; pass force=True"):
        write_calibrated_urdf(chain, chain.model, out)
    assert out.read_text() == first
    write_calibrated_urdf(chain, chain.model, out, force=True)
    assert out.read_text() == GOOD
    with pytest.raises(OutputError, match=r"directory .*missing does not exist"):
        write_calibrated_urdf(chain, cal, tmp_path / "missing" / "x.urdf")
    assert sorted(os.listdir(tmp_path)) == ["out.urdf", "robot.urdf"]  # no temp files left
    assert src.read_text() == GOOD


def test_origin_attributes_round_trip_near_gimbal_lock():
    from kalibrot_pin.geometry import matrix_from_rpy

    rng = np.random.default_rng(0)
    for pitch in (np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-9, 0.3):
        R = matrix_from_rpy(np.array([rng.uniform(-3, 3), pitch, rng.uniform(-3, 3)]))
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = rng.normal(size=3)
        xyz, rpy = origin_attributes(T)
        back = np.eye(4)
        back[:3, :3] = matrix_from_rpy(np.array([float(v) for v in rpy.split()]))
        back[:3, 3] = [float(v) for v in xyz.split()]
        np.testing.assert_allclose(back, T, atol=1e-15)


# ----------------------------------------------------------------------------- generation
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(dh_models(), st.integers(0, 1000))
def test_urdf_from_dh_has_the_model_fk(model, seed):
    import pinocchio as pin

    from kalibrot_pin.model import pinocchio_tool_poses

    text = urdf_from_dh(model)
    pm = pin.buildModelFromXML(text)
    assert pm.nq == model.n_joints
    q = configurations(model, 6, seed)
    T_pin = pinocchio_tool_poses(pm, q, frame="tool")
    np.testing.assert_allclose(T_pin, forward_kinematics(model, q).transforms(), atol=1e-12)
    # and back: URDF -> DH gives the same FK
    chain = dh_from_urdf(text, "tool")
    np.testing.assert_allclose(
        forward_kinematics(chain.model, q).transforms(),
        forward_kinematics(model, q).transforms(),
        atol=1e-11,
    )


def _generator():
    spec = importlib.util.spec_from_file_location(
        "kalibrot_urdf_generate", URDF_DIR / "generate.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_shipped_urdfs_are_what_generate_py_writes():
    gen = _generator()
    texts = gen.generated_texts()
    assert sorted(texts) == ["kuka_iiwa14.urdf", "planar_3r.urdf", "stanford_arm.urdf"]
    for fname, text in texts.items():
        assert (URDF_DIR / fname).read_text() == text, f"{fname} is stale: run urdf/generate.py"


@pytest.mark.parametrize("fname", ["planar_3r.urdf", "stanford_arm.urdf", "kuka_iiwa14.urdf"])
def test_shipped_urdfs_have_the_paper_fk(fname):
    model = _generator().paper_models()[fname]
    chain = dh_from_urdf(URDF_DIR / fname, "tool")
    assert chain.model.joint_types == model.joint_types
    assert chain.joint_names == model.joint_names
    np.testing.assert_allclose(chain.model.joint_limits, model.joint_limits)
    q = configurations(model, 20, seed=1)
    expected = forward_kinematics(model, q).transforms()
    np.testing.assert_allclose(
        forward_kinematics(chain.model, q).transforms(), expected, atol=1e-12
    )
    np.testing.assert_allclose(chain.pinocchio_tip_poses(q), expected, atol=1e-12)
    if fname == "stanford_arm.urdf":
        assert chain.urdf_joint_types[2] == "prismatic"


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(synthetic_urdfs(max_joints=5), st.sampled_from(["standard", "modified"]), st.integers(0, 99))
def test_random_chains_export_round_trip(case, convention, seed):
    xml, tip = case
    chain = dh_from_urdf(xml, tip, convention=convention)
    assert calibrated_urdf_text(chain, chain.model) == xml
    cal = perturbed(chain.model, seed, scale=1e-3)
    text = calibrated_urdf_text(chain, cal)
    tip_link = chain.tip_link if "_calibrated" not in text else f"{chain.tip_link}_calibrated"
    q = random_q(chain, 5, seed)
    np.testing.assert_allclose(
        pin_tip_poses(text, chain, q, tip_link), forward_kinematics(cal, q).transforms(), atol=1e-9
    )

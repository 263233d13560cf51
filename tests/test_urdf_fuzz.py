"""URDF loader fuzzing: every malformed URDF ends in a KalibrotError naming the problem."""

from __future__ import annotations

import re
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kalibrot_pin.exceptions import KalibrotError
from kalibrot_pin.urdf import URDFChain, dh_from_urdf

URDF = Path(__file__).resolve().parents[1] / "urdf" / "planar_3r.urdf"
TEXT = URDF.read_text(encoding="utf-8")
TIP = "tool"
FUZZ_COUNT: Counter[str] = Counter()
_TMP = Path(tempfile.mkdtemp(prefix="kalibrot urdf fuzz é "))

JOINTS = re.findall(r'<joint name="([^"]+)"', TEXT)
LINKS = re.findall(r'<link name="([^"]+)"', TEXT)
NUMBER_SPOTS = [m.start() for m in re.finditer(r'(?<=xyz=")[^"]*', TEXT)]


@st.composite
def _mutated(draw):
    """(bytes of a URDF file, tip name): one or two hostile edits of a valid URDF."""
    text = TEXT
    tip = TIP
    for _ in range(draw(st.integers(1, 2))):
        op = draw(st.integers(0, 15))
        if op == 0:  # truncated file
            text = text[: draw(st.integers(0, max(len(text) - 1, 0)))]
        elif op == 1:  # a link removed (dangling joint reference)
            name = draw(st.sampled_from(LINKS))
            text = re.sub(rf'<link name="{name}"\s*/>|<link name="{name}">.*?</link>', "", text,
                          count=1, flags=re.S)  # fmt: skip
        elif op == 2:  # a loop: a joint's child is an earlier link
            j = draw(st.sampled_from(JOINTS[1:]))
            text = re.sub(
                rf'(<joint name="{j}".*?<child link=")[^"]+', r"\g<1>base_link", text, flags=re.S
            )
        elif op == 3:  # zero-length or non-numeric axis
            text = text.replace(
                'axis xyz="0 0 1"',
                f'axis xyz="{draw(st.sampled_from(["0 0 0", "a b c", "1"]))}"',
                1,
            )
        elif op == 4:  # unknown joint type
            text = text.replace(
                'type="revolute"', f'type="{draw(st.sampled_from(["twist", ""]))}"', 1
            )
        elif op == 5:  # NaN, inf, huge or text in an origin
            bad = draw(
                st.sampled_from(["nan 0 0", "inf 0 0", "1e400 0 0", "x y z", "0 0", "1e308 0 0"])
            )
            text = text.replace('xyz="1 0 0"', f'xyz="{bad}"', 1)
        elif op == 6:  # duplicated joint or link
            m = re.search(r"<joint .*?</joint>", text, flags=re.S)
            if m:
                text = text[: m.end()] + m.group(0) + text[m.end() :]
        elif op == 7:  # missing parent or child element
            text = text.replace('<parent link="frame_1"/>', "", 1)
        elif op == 8:  # a tip that does not exist, or the base itself
            tip = draw(st.sampled_from(["toool", "base_link", "", "joint_9"]))
        elif op == 9:  # CRLF and a BOM (valid) or a second root element (invalid)
            text = draw(st.sampled_from(["\ufeff" + text, text.replace("\n", "\r\n"),
                                         text + "<robot name='x'/>"]))  # fmt: skip
        elif op == 10:  # not UTF-8
            return text.encode("utf-16"), tip
        elif op == 11:  # wrong root / no robot
            text = text.replace("<robot", "<rob0t", 1).replace("</robot>", "</rob0t>")
        elif op == 12:  # lower limit above upper
            text = text.replace('lower="-3.141592653589793"', 'lower="4"', 1)
        elif op == 13:  # two roots (a floating link)
            text = text.replace("</robot>", '<link name="floating"/></robot>')
        elif op == 14:  # a joint of type floating / planar inside the chain
            text = text.replace(
                'type="revolute"', f'type="{draw(st.sampled_from(["floating", "planar"]))}"', 1
            )
        else:  # random bytes spliced in
            pos = draw(st.integers(0, len(text)))
            junk = draw(st.sampled_from(["<", "&", "\x00", '"', "]]>", "<!--"]))
            text = text[:pos] + junk + text[pos:]
    return text.encode("utf-8"), tip


@settings(max_examples=250, deadline=None)
@given(case=_mutated(), as_text=st.booleans())
def test_fuzz_urdf_only_chains_or_kalibrot_errors(case, as_text):
    raw, tip = case
    FUZZ_COUNT["urdf"] += 1
    path = _TMP / f"robot {FUZZ_COUNT['urdf']}.urdf"
    path.write_bytes(raw)
    try:
        source = raw.decode("utf-8") if as_text else path
    except UnicodeDecodeError:
        source = path
    try:
        chain = dh_from_urdf(source, tip)
    except KalibrotError as err:
        msg = str(err)
        assert msg and "\n" not in msg.strip() or "malformed XML" in msg
        assert "Traceback" not in msg
        FUZZ_COUNT["error"] += 1
        return
    assert isinstance(chain, URDFChain)
    FUZZ_COUNT["valid"] += 1
    assert np.all(np.isfinite(chain.model.params))
    assert 1 <= chain.model.n_joints <= 3


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda t: t.replace('axis xyz="0 0 1"', 'axis xyz="0 0 0"', 1), "zero-length <axis"),
        (lambda t: t.replace('type="revolute"', 'type="twist"', 1), "unknown type 'twist'"),
        (
            lambda t: re.sub(r'<link name="frame_1"/>', "", t, count=1),
            "link 'frame_1' is not defined",
        ),
        (
            lambda t: re.sub(
                r'(<joint name="joint_3".*?<child link=")[^"]+', r"\g<1>frame_0", t, flags=re.S
            ),
            "loop|twice|parent",
        ),
        (lambda t: t.replace('xyz="1 0 0"', 'xyz="nan 0 0"', 1), "finite numbers"),
        (lambda t: t[: len(t) // 2], "malformed XML"),
    ],
)
def test_each_urdf_defect_is_named(edit, match):
    with pytest.raises(KalibrotError, match=match):
        dh_from_urdf(edit(TEXT), TIP)


def test_urdf_tip_not_found_lists_the_links():
    with pytest.raises(KalibrotError, match="unknown tip link or joint 'toool'.*tool"):
        dh_from_urdf(URDF, "toool")


def test_urdf_fuzz_count_recorded():
    """Runs after the fuzz test (file order): record how many inputs were tried."""
    if FUZZ_COUNT["urdf"] == 0:
        pytest.skip("fuzz test not run in this session")
    n = FUZZ_COUNT["urdf"]
    print(
        f"\nURDF fuzz inputs tried: {n} ({FUZZ_COUNT['valid']} loaded, {FUZZ_COUNT['error']} errors)"
    )
    assert n >= 100 and FUZZ_COUNT["error"] > 0 and FUZZ_COUNT["valid"] > 0


@pytest.mark.parametrize("crlf", [False, True])
def test_a_bom_and_crlf_are_accepted_as_text_and_as_file(tmp_path, crlf):
    text = "\ufeff" + (TEXT.replace("\n", "\r\n") if crlf else TEXT)
    path = tmp_path / "bom robot é.urdf"
    path.write_bytes(text.encode("utf-8"))
    reference = dh_from_urdf(URDF, TIP).model
    for source in (text, path):
        model = dh_from_urdf(source, TIP).model
        np.testing.assert_allclose(model.params, reference.params, atol=1e-12)

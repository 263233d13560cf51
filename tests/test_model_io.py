"""Tests of the DH model JSON format (kalibrot_pin.data.model_file)."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kalibrot_pin.data.model_file import (
    FORMAT,
    DHModelSpec,
    dh_model_from_dict,
    dh_model_to_dict,
    loads_dh_model,
    read_dh_model,
    write_dh_model,
)
from kalibrot_pin.data.paper import paper_kuka, paper_stanford
from kalibrot_pin.exceptions import DatasetError, ModelError, OutputError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel, forward_kinematics

FUZZ_COUNT = {"json": 0, "valid": 0}


def _example() -> dict:
    return {
        "format": FORMAT,
        "name": "demo",
        "convention": "standard",
        "units": {"length": "m", "angle": "rad"},
        "base": {"xyz": [0.1, 0.2, 0.3], "rpy": [0.0, 0.1, 0.2]},
        "tool": {"xyz": [0, 0, 0.05], "quat_xyzw": [0, 0, 0, 1]},
        "joints": [
            {"name": "shoulder", "type": "revolute", "d": 0.3, "theta": 0.0, "a": 0.0,
             "alpha": 1.5707963267948966, "limits": [-3, 3], "bounds": {"d": [0.2, 0.4]},
             "estimate": ["d", "theta"]},
            {"name": "elbow", "type": "revolute", "hayati": True, "beta": 0.0, "theta": 0.1,
             "a": 0.4, "alpha": 0.0},
            {"name": "slide", "type": "prismatic", "d": 0.0, "theta": 0.0, "a": 0.0,
             "alpha": 0.0, "limits": [0, 0.5], "estimate": False},
        ],
    }  # fmt: skip


def _random_model(rng: np.random.Generator) -> DHModel:
    n = int(rng.integers(1, 7))
    types = "".join(rng.choice(["r", "p"], n))
    hayati = [t == "r" and bool(rng.integers(2)) for t in types]
    base = se3.transform(se3.exp3(rng.normal(size=3)), rng.normal(size=3))
    tool = se3.transform(se3.exp3(rng.normal(size=3)), rng.normal(size=3))
    lim = np.sort(rng.uniform(-3, 3, (n, 2)), axis=1) if rng.integers(2) else None
    return DHModel(
        rng.normal(size=(n, 4)),
        types,
        convention=str(rng.choice(["standard", "modified"])),
        hayati=hayati,
        base=base,
        tool=tool,
        joint_names=[f"j{i}" for i in range(n)],
        joint_limits=lim,
        name="rand",
    )


# --------------------------------------------------------------------------- reading
def test_read_example(tmp_path):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(_example()))
    spec = read_dh_model(path)
    m = spec.model
    assert m.joint_names == ("shoulder", "elbow", "slide") and m.hayati == (False, True, False)
    assert m.parameter_names[4] == "beta2" and m.joint_types[2] == "prismatic"
    np.testing.assert_allclose(m.base[:3, 3], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(m.base[:3, :3], se3.matrix_from_rpy(np.array([0.0, 0.1, 0.2])))
    np.testing.assert_allclose(m.tool[:3, 3], [0, 0, 0.05])
    assert spec.estimate == (True, True, False, False) + (True,) * 4 + (False,) * 4
    assert spec.lower[0] == 0.2 and spec.upper[0] == 0.4 and np.isinf(spec.lower[1:]).all()
    np.testing.assert_array_equal(m.joint_limits, [[-3, 3], [-np.inf, np.inf], [0, 0.5]])
    assert spec.source == str(path)


def test_units_mm_deg_converted():
    d = _example()
    d["units"] = {"length": "mm", "angle": "deg"}
    d["joints"][0].update(d=300.0, alpha=90.0, bounds={"d": [200, 400], "alpha": [80, None]})
    d["joints"][2]["limits"] = [0, 500]
    d["base"] = {"xyz": [100, 0, 0], "rpy": [0, 0, 90]}
    m = dh_model_from_dict(d)
    assert m.model.params[0, 0] == pytest.approx(0.3) and m.model.params[0, 3] == pytest.approx(
        math.pi / 2
    )
    assert m.lower[0] == pytest.approx(0.2) and m.lower[3] == pytest.approx(math.radians(80))
    assert m.upper[3] == math.inf
    np.testing.assert_allclose(m.model.joint_limits[2], [0, 0.5])
    np.testing.assert_allclose(m.model.joint_limits[0], [math.radians(-3), math.radians(3)])
    np.testing.assert_allclose(m.model.base[:3, 3], [0.1, 0, 0])
    np.testing.assert_allclose(m.model.base[:3, :3], se3.rot_z(math.pi / 2), atol=1e-15)


# --------------------------------------------------------------------------- round trip
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), bounds=st.booleans(), mask=st.booleans())
def test_round_trip(seed, bounds, mask):
    rng = np.random.default_rng(seed)
    m = _random_model(rng)
    N = m.n_params
    lo = hi = est = None
    if bounds:
        lo = np.where(rng.random(N) < 0.3, -np.inf, m.vector - rng.random(N))
        hi = np.where(rng.random(N) < 0.3, np.inf, m.vector + rng.random(N))
    if mask:
        est = rng.random(N) < 0.5
    text = json.dumps(dh_model_to_dict(m, lo, hi, est), allow_nan=False)
    spec = loads_dh_model(text)
    b = spec.model
    np.testing.assert_array_equal(b.params, m.params)
    assert (b.joint_types, b.hayati, b.convention, b.joint_names, b.name) == (
        m.joint_types, m.hayati, m.convention, m.joint_names, m.name,
    )  # fmt: skip
    np.testing.assert_allclose(b.base, m.base, atol=1e-14, rtol=0)
    np.testing.assert_allclose(b.tool, m.tool, atol=1e-14, rtol=0)
    if m.joint_limits is None:
        assert b.joint_limits is None
    else:
        np.testing.assert_array_equal(b.joint_limits, m.joint_limits)
    if bounds:
        np.testing.assert_array_equal(spec.lower, lo)
        np.testing.assert_array_equal(spec.upper, hi)
    else:
        assert spec.lower is None and spec.upper is None
    assert spec.estimate == (None if est is None else tuple(bool(e) for e in est))


def test_write_read_file_and_fk_equal(tmp_path):
    case = paper_stanford()
    path = tmp_path / "stanford.json"
    write_dh_model(path, case.true, case.lower, case.upper, case.estimate)
    spec = read_dh_model(path)
    q = case.configurations()[::50]
    np.testing.assert_array_equal(
        forward_kinematics(spec.model, q).positions, forward_kinematics(case.true, q).positions
    )
    with pytest.raises(OutputError, match="exists"):
        write_dh_model(path, case.true)
    with pytest.raises(OutputError, match="input"):
        write_dh_model(path, spec, force=True)
    write_dh_model(path, paper_kuka().true, force=True)
    assert read_dh_model(path).model.n_joints == 7
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stanford.json"]


def test_gimbal_lock_frame_written_as_quaternion():
    tool = se3.transform(se3.rot_y(math.pi / 2) @ se3.rot_x(0.3), [0, 0, 0.1])
    m = DHModel(np.zeros((1, 4)), "r", tool=tool)
    d = dh_model_to_dict(m)
    assert "quat_xyzw" in d["tool"]
    np.testing.assert_allclose(dh_model_from_dict(d).model.tool, tool, atol=1e-15)


# --------------------------------------------------------------------------- errors
def _mut(path: list, value=None, delete: bool = False) -> dict:
    d = copy.deepcopy(_example())
    obj = d
    for key in path[:-1]:
        obj = obj[key]
    if delete:
        del obj[path[-1]]
    else:
        obj[path[-1]] = value
    return d


ERRORS = [
    (_mut(["joints", 1, "alpha"], "x"), r"m\.json: joints\[1\] \('elbow'\): 'alpha' must be a number, got 'x'"),
    (_mut(["joints", 0, "d"], True), r"joints\[0\] \('shoulder'\): 'd' must be a number, got True"),
    (_mut(["joints", 0, "alpah"], 0.0), r"joints\[0\] \('shoulder'\): unknown key\(s\) 'alpah' \(did you mean 'alpha'\?\)"),
    (_mut(["joints", 2, "theta"], delete=True), r"joints\[2\] \('slide'\): missing key 'theta'"),
    (_mut(["joints", 1, "d"], 0.0), r"joints\[1\] \('elbow'\): unexpected key 'd'"),
    (_mut(["joints", 0, "beta"], 0.0), r"joints\[0\] \('shoulder'\): unexpected key 'beta'"),
    (_mut(["joints", 2, "hayati"], True), r"joints\[2\] \('slide'\): 'hayati': true needs a revolute"),
    (_mut(["joints", 2, "type"], "spherical"), r"joints\[2\] \('slide'\): 'type' must be"),
    (_mut(["joints", 2, "name"], "shoulder"), r"joints\[2\] \('shoulder'\): 'name' 'shoulder' is already used"),
    (_mut(["joints", 0, "limits"], [1, 0]), r"joints\[0\] \('shoulder'\): 'limits' lower 1(\.0)? is above upper 0(\.0)?"),
    (_mut(["joints", 0, "limits"], [1]), r"'limits' must be a list of 2 numbers"),
    (_mut(["joints", 0, "bounds"], {"alpha": [2, 1]}), r"'bounds.alpha' lower 2(\.0)? is above upper 1"),
    (_mut(["joints", 0, "bounds"], {"beta": [0, 1]}), r"'bounds': unknown key\(s\) 'beta'"),
    (_mut(["joints", 0, "estimate"], ["d", "dd"]), r"'estimate': unknown key\(s\) 'dd'"),
    (_mut(["joints", 0, "estimate"], 3), r"'estimate' must be true, false or a list"),
    (_mut(["joints"], []), r"m\.json: joints: must be a non-empty list"),
    (_mut(["joints", 0], 5), r"joints\[0\]: must be an object, got 5"),
    (_mut(["format"], "kalibrot-pin/dh-model@7"), r"format: unsupported version"),
    (_mut(["format"], delete=True), r"format: expected 'kalibrot-pin/dh-model@1', got None"),
    (_mut(["convention"], "craig"), r"convention: must be 'standard' or 'modified'"),
    (_mut(["units"], {"length": "inch"}), r"units: 'length' must be one of"),
    (_mut(["base"], {"xyz": [0, 0], "rpy": [0, 0, 0]}), r"base: 'xyz' must be a list of 3 numbers"),
    (_mut(["base"], {"rpy": [0, 0, 0], "quat_xyzw": [0, 0, 0, 1]}), r"base: give either 'rpy' or 'quat_xyzw'"),
    (_mut(["tool"], {"quat_xyzw": [0, 0, 0, 2]}), r"tool: 'quat_xyzw' must be a unit quaternion"),
    (_mut(["tool", "scale"], 1), r"tool: unknown key\(s\) 'scale'"),
    (_mut(["robot"], "x"), r"m\.json: unknown key\(s\) 'robot'"),
    (_mut(["joints", 0, "a"], math.inf), r"joints\[0\] \('shoulder'\): 'a' must be finite, got inf"),
    (_mut(["joints", 0, "name"], 3), r"m\.json: joints\[0\]: 'name' must be a non-empty string, got 3"),
    (_mut(["joints", 0, "hayati"], 1), r"joints\[0\] \('shoulder'\): 'hayati' must be true or false, got 1"),
    (_mut(["joints", 0, "bounds"], [0, 1]), r"joints\[0\] \('shoulder'\): 'bounds' must be an object like"),
    (_mut(["joints", 0, "estimate"], ["d", "d"]), r"joints\[0\] \('shoulder'\): 'estimate' repeats a name: \['d', 'd'\]"),
    (_mut(["name"], ""), r"m\.json: name: must be a non-empty string, got ''"),
    (_mut(["description"], 3), r"m\.json: description: must be a string, got 3"),
]  # fmt: skip


@pytest.mark.parametrize("data,match", ERRORS)
def test_errors_name_file_joint_and_key(data, match):
    with pytest.raises(ModelError, match=match):
        dh_model_from_dict(data, source="m.json")


def test_bounds_limits_and_mask_are_none_unless_a_joint_gives_them():
    d = _example()
    for joint in d["joints"]:
        for key in ("limits", "bounds", "estimate"):
            joint.pop(key, None)
    d["joints"][0]["bounds"] = {}  # an empty object bounds nothing
    d["joints"][1]["limits"] = None
    spec = dh_model_from_dict(d)
    assert spec.lower is None and spec.upper is None and spec.estimate is None
    assert spec.model.joint_limits is None
    d["joints"][2]["estimate"] = ["a"]  # the other joints: every parameter estimated
    assert dh_model_from_dict(d).estimate == (True,) * 8 + (False, False, True, False)


@pytest.mark.parametrize(
    "text,match",
    [
        ("", "empty"),
        ("{", r"invalid JSON at line 1, column 2"),
        (
            '{"format": "kalibrot-pin/dh-model@1",\n "joints": [{"d": NaN}]}',
            r"line 2, column \d+: NaN",
        ),
        ("[1, 2]", "top level"),
        ('{"a": 1e999}', r"line 1, column 7: number 1e999 is too large for a float"),
    ],
)
def test_json_text_errors(text, match):
    with pytest.raises(ModelError, match=match):
        loads_dh_model(text, source="m.json")


def test_file_errors(tmp_path):
    with pytest.raises(ModelError, match="file not found"):
        read_dh_model(tmp_path / "none.json")
    (tmp_path / "bad.json").write_bytes(b'{"format": "\xff"}')
    with pytest.raises(ModelError, match="not valid UTF-8"):
        read_dh_model(tmp_path / "bad.json")
    (tmp_path / "bom.json").write_bytes(b"\xef\xbb\xbf" + json.dumps(_example()).encode())
    assert read_dh_model(tmp_path / "bom.json").model.n_joints == 3


def test_spec_validation():
    m = DHModel(np.zeros((1, 4)), "r")
    with pytest.raises(ModelError, match="shape"):
        DHModelSpec(m, lower=np.zeros(3))
    with pytest.raises(ModelError, match="lower 1.0 is above upper 0.0"):
        DHModelSpec(m, lower=np.ones(4), upper=np.zeros(4))
    with pytest.raises(ModelError, match="4 entries"):
        DHModelSpec(m, estimate=(True,))


# --------------------------------------------------------------------------- fuzz
_VALUES = (None, True, False, 0, -1, 1.5, 1e308, "x", "", [], [0], [0, 1], [0, 1, 2], {}, {"d": 1},
           "revolute", "prismatic", "p", ["theta"], FORMAT, [None, None])  # fmt: skip


@st.composite
def _mutated_model(draw):
    d = _example()
    for _ in range(draw(st.integers(1, 4))):
        # walk to a random container and change, add or delete a key / item
        obj = d
        for _ in range(draw(st.integers(0, 3))):
            keys = list(obj.keys()) if isinstance(obj, dict) else list(range(len(obj)))
            if not keys:
                break
            nxt = obj[draw(st.sampled_from(keys))]
            if not isinstance(nxt, dict | list):
                break
            obj = nxt
        if isinstance(obj, dict):
            keys = list(obj.keys())
            op = draw(st.integers(0, 2))
            if op == 0 and keys:
                del obj[draw(st.sampled_from(keys))]
            elif op == 1 and keys:
                obj[draw(st.sampled_from(keys))] = copy.deepcopy(draw(st.sampled_from(_VALUES)))
            else:
                key = draw(st.sampled_from(["d", "beta", "xx", "name", "limits", "rpy"]))
                obj[key] = copy.deepcopy(draw(st.sampled_from(_VALUES)))
        elif isinstance(obj, list) and obj:
            i = draw(st.integers(0, len(obj) - 1))
            if draw(st.booleans()):
                obj[i] = copy.deepcopy(draw(st.sampled_from(_VALUES)))
            else:
                del obj[i]
    text = json.dumps(d)
    tweak = draw(st.integers(0, 4))
    if tweak == 1:  # break the JSON text
        pos = draw(st.integers(0, len(text)))
        text = (
            text[:pos]
            + draw(st.sampled_from(["", "}", ",", "NaN", "Infinity", '"', "x"]))
            + text[pos + 1 :]
        )
    elif tweak == 2:
        text = text[: draw(st.integers(0, len(text)))]
    elif tweak == 3:
        text = text.replace("0.0", draw(st.sampled_from(["NaN", "-Infinity", "1e999", '"0"'])), 1)
    return text


@settings(max_examples=500, deadline=None)
@given(text=_mutated_model())
def test_fuzz_only_model_or_dataset_errors(text):
    FUZZ_COUNT["json"] += 1
    try:
        spec = loads_dh_model(text, source="f.json")
    except (ModelError, DatasetError) as err:
        assert str(err).startswith("f.json")
        return
    FUZZ_COUNT["valid"] += 1
    assert np.all(np.isfinite(spec.model.params))


def test_fuzz_count_recorded():
    """Runs after the fuzz test (file order): record how many inputs were tried."""
    if FUZZ_COUNT["json"] == 0:
        pytest.skip("fuzz test not run in this session")
    n, ok = FUZZ_COUNT["json"], FUZZ_COUNT["valid"]
    print(f"\nJSON fuzz inputs tried: {n} ({ok} valid, {n - ok} errors)")
    assert n >= 100 and 0 < ok < n


# --------------------------------------------------------------------------- issue 12: strict JSON
def test_a_duplicate_key_is_refused_not_last_wins(tmp_path):
    text = json.dumps(_example()).replace('"d": 0.3,', '"d": 0.3, "d": 5.0,', 1)
    assert json.loads(text)["joints"][0]["d"] == 5.0  # what Python alone would silently read
    path = tmp_path / "dup.json"
    path.write_text(text)
    with pytest.raises(ModelError, match=r"dup\.json: invalid JSON: duplicate key 'd' in one "
                       r"JSON object; expected each key once"):  # fmt: skip
        read_dh_model(path)


@pytest.mark.parametrize("digits", [400, 5000])
def test_a_huge_integer_is_refused_not_an_overflow(digits):
    text = json.dumps(_example()).replace('"a": 0.4', '"a": ' + "7" * digits, 1)
    with pytest.raises(ModelError, match=rf"m\.json: invalid JSON at line 1, column \d+: integer "
                       rf"literal 7+\.\.\. has {digits} digits; expected at most 25"):  # fmt: skip
        loads_dh_model(text, source="m.json")


def test_deep_nesting_is_refused_before_python_recurses():
    from kalibrot_pin.data import JSON_MAX_DEPTH, loads_json

    ok = "[" * JSON_MAX_DEPTH + "]" * JSON_MAX_DEPTH
    assert loads_json(ok, "x.json") == json.loads(ok)
    deep = '{"s": "[[[[[[[[", "a":\n' + "[" * 200_000 + "]" * 200_000 + "}"
    with pytest.raises(ModelError, match=r"m\.json: JSON nested more than 64 levels deep at line "
                       r"2, column 64; expected"):  # fmt: skip
        loads_dh_model(deep, source="m.json")


def test_not_utf8_names_line_and_byte(tmp_path):
    from kalibrot_pin.data import read_json

    (tmp_path / "b.json").write_bytes(b'{"a":\n "\xff"}')
    with pytest.raises(DatasetError, match=r"b\.json, line 2, column 3: byte 0xff is not "
                       r"valid UTF-8"):  # fmt: skip
        read_json(tmp_path / "b.json")
    with pytest.raises(DatasetError, match=r"^--result .*none\.json: file not found$"):
        read_json(tmp_path / "none.json", "--result")


_JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**20), 10**20)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=6),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=4)
    ),
    max_leaves=20,
)


@settings(max_examples=200, deadline=None)
@given(_JSON, st.integers(0, 3))
def test_strict_reader_equals_json_loads_on_valid_json(value, indent):
    """Oracle: the standard json module, on any JSON without duplicate keys, NaN or depth > 64."""
    from kalibrot_pin.data import loads_json

    text = json.dumps(value, indent=indent or None, ensure_ascii=bool(indent % 2))
    assert loads_json(text, "x.json") == json.loads(text)

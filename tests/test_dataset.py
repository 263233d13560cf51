"""Tests of the measurement CSV format (kalibrot_pin.data.csv)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from conftest import FIGAROH, KALIBROT
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.data.csv import (
    parse_measurements,
    read_kalibrot_pair,
    read_measurements,
    write_measurements,
)
from kalibrot_pin.exceptions import DatasetError, DataWarning, OutputError
from kalibrot_pin.geometry import se3

FUZZ_COUNT = {"csv": 0, "valid": 0}


def _random_set(rng: np.random.Generator, m: int, n: int, k: int, ori: bool) -> MeasurementSet:
    quat = rng.normal(size=(m, 4))
    return MeasurementSet(
        q=rng.uniform(-3, 3, (m, n)),
        joint_names=[f"q{i + 1}" for i in range(n)],
        points=rng.normal(size=(m, k, 3)),
        rotations=se3.matrix_from_quat(quat) if ori else None,
    )


def _csv(header: str, *rows: str) -> str:
    return "\n".join([header, *rows]) + "\n"


# --------------------------------------------------------------------------- round trip
@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    seed=st.integers(0, 2**32 - 1),
    m=st.integers(1, 12),
    n=st.integers(1, 7),
    k=st.integers(0, 4),
    fmt=st.sampled_from(["none", "quat", "rpy"]),
)
def test_round_trip_exact(tmp_path_factory, seed, m, n, k, fmt):
    if k == 0 and fmt == "none":
        k = 1
    rng = np.random.default_rng(seed)
    d = _random_set(rng, m, n, k, fmt != "none")
    path = tmp_path_factory.mktemp("rt") / "data.csv"
    write_measurements(path, d, orientation_format="rpy" if fmt == "rpy" else "quat")
    e = read_measurements(path)
    assert e.joint_names == d.joint_names
    np.testing.assert_array_equal(e.q, d.q)
    np.testing.assert_array_equal(e.points, d.points)
    np.testing.assert_array_equal(e.rows, np.arange(2, m + 2))
    if fmt == "none":
        assert e.rotations is None
    else:
        np.testing.assert_allclose(e.rotations, d.rotations, atol=1e-14, rtol=0)


@pytest.mark.parametrize("unit,scale", [("mm", 1e3), ("cm", 1e2)])
def test_units_scale_points_and_prismatic_joints(tmp_path, unit, scale):
    rng = np.random.default_rng(1)
    d = _random_set(rng, 5, 3, 2, True)
    path = tmp_path / "mm.csv"
    write_measurements(path, d, length_unit=unit, prismatic_joints={"q2"})
    raw = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_allclose(raw[:, 3:9], d.points.reshape(5, 6) * scale, rtol=1e-15)
    np.testing.assert_allclose(raw[:, 1], d.q[:, 1] * scale, rtol=1e-15)
    np.testing.assert_array_equal(raw[:, [0, 2]], d.q[:, [0, 2]])  # revolute: untouched
    e = read_measurements(path, length_unit=unit, prismatic_joints={"q2"})
    np.testing.assert_allclose(e.points, d.points, rtol=1e-15, atol=1e-17)
    np.testing.assert_allclose(e.q, d.q, rtol=1e-15)


def test_degrees_scale_rpy_and_revolute_joints():
    text = _csv("q1,d2,x,y,z,phix,phiy,phiz", "90,0.5,1,2,3,0,0,180")
    d = parse_measurements(text, angle_unit="deg", prismatic_joints=["d2"])
    np.testing.assert_allclose(d.q, [[math.pi / 2, 0.5]])
    np.testing.assert_allclose(d.rotations[0], se3.rot_z(math.pi), atol=1e-15)


def test_rpy_convention_is_rz_ry_rx():
    r, p, y = 0.3, -0.4, 1.2
    d = parse_measurements(_csv("q1,x1,y1,z1,phix1,phiy1,phiz1", f"0,1,2,3,{r},{p},{y}"))
    expected = se3.rot_z(y) @ se3.rot_y(p) @ se3.rot_x(r)
    np.testing.assert_allclose(d.rotations[0], expected, atol=1e-15)


def test_quaternion_order_is_xyzw_and_small_errors_renormalised():
    s = math.sqrt(0.5)
    d = parse_measurements(_csv("q1,x,y,z,qx,qy,qz,qw", f"0,0,0,0,0,0,{s * 1.0005},{s}"))
    np.testing.assert_allclose(d.rotations[0], se3.rot_z(math.pi / 2), atol=1e-3)
    assert abs(np.linalg.det(d.rotations[0]) - 1) < 1e-12


def test_orientation_only_and_modes():
    text = _csv("q1,qx,qy,qz,qw", "0.1,0,0,0,1")
    d = parse_measurements(text)
    assert d.n_markers == 0 and d.has_orientation
    with pytest.raises(DatasetError, match="no measurement columns"):
        parse_measurements(text, orientation="ignore")
    text2 = _csv("q1,x,y,z,qx,qy,qz,qw", "0.1,1,2,3,0,0,0,1")
    with pytest.warns(DataWarning, match="qx"):
        assert parse_measurements(text2, orientation="ignore").rotations is None
    with pytest.raises(DatasetError, match="orientation was required"):
        parse_measurements(_csv("q1,x,y,z", "0,1,2,3"), orientation="require")


def test_bom_crlf_comments_blank_lines_accepted():
    text = "\ufeff# a comment\r\nq1,x,y,z\r\n\r\n1,2,3,4\r\n# mid\r\n  \r\n5,6,7,8\r\n\r\n\r\n"
    d = parse_measurements(text)
    np.testing.assert_array_equal(d.q, [[1], [5]])
    np.testing.assert_array_equal(d.rows, [4, 7])  # line numbers in the file
    d2 = parse_measurements(text.encode("utf-8"))
    np.testing.assert_array_equal(d2.points, d.points)


def test_joint_names_select_and_reorder_with_one_warning():
    text = _csv("t,b,x,y,z,a,c", "0.5,2,10,11,12,1,3", "0.6,5,13,14,15,4,6")
    with pytest.warns(DataWarning) as rec:
        d = parse_measurements(text, joint_names=["a", "b"])
    assert len(rec) == 1 and "'t'" in str(rec[0].message) and "'c'" in str(rec[0].message)
    assert d.joint_names == ("a", "b")
    np.testing.assert_array_equal(d.q, [[1, 2], [4, 5]])
    with pytest.raises(DatasetError, match=r"file\.csv: joint column\(s\) \['zz'\] missing"):
        parse_measurements(text, joint_names=["a", "zz"], source="file.csv")


def test_time_column_ignored_without_joint_names():
    with pytest.warns(DataWarning, match="'time'"):
        d = parse_measurements(_csv("time,j1,j2,x,y,z", "0,1,2,3,4,5"))
    assert d.joint_names == ("j1", "j2")


# --------------------------------------------------------------------------- error cases
ERRORS = [
    ("", r"f\.csv: the file is empty"),
    ("\n\n  \n", r"f\.csv: the file is empty"),
    ("# only\n# comments\n", r"f\.csv: no header row"),
    ("q1,x,y,z\n", r"no data rows"),
    ("q1,q1,x,y,z\n1,2,3,4,5\n", r"row 1: column name 'q1' appears twice"),
    ("q1,,y,z\n1,2,3,4\n", r"row 1, column 2: empty column name"),
    ("1,2,3,4\n5,6,7,8\n", r"row 1, column 1: header cell '1' is a number"),
    ("q1,x,y,z\n1,2,3\n", r"row 2: 3 field\(s\) but the header has 4 columns"),
    ("q1,x,y,z\n1,2,3,4\n1,2,3,4,5\n", r"row 3: 5 field\(s\)"),
    ("q1,x,y,z\n1,2,abc,4\n", r"row 2, column 'y': expected a number, got 'abc'"),
    ("q1,x,y,z\n1,2,,4\n", r"row 2, column 'y': empty cell"),
    ("q1,x,y,z\n1,2,3,4\n1,nan,3,4\n", r"row 3, column 'x': value nan is not finite"),
    ("q1,x,y,z\n1,2,3,inf\n", r"row 2, column 'z': value inf is not finite"),
    ("q1,x,y,z\n1,2,3,-1e300\n", r"row 2, column 'z': value -1e\+300 is too large"),
    ("q1,x,y,z\n# c\n1,2,3,4e6\n", r"row 3, column 'z': .*too large"),
    ("q1,x,y,z,qx,qy,qz,qw\n0,1,2,3,0,0,0,2\n", r"row 2, columns qx,qy,qz,qw: quaternion norm 2"),
    ("q1,x,y,z,qx,qy,qz\n0,1,2,3,0,0,0\n", r"\['qx', 'qy', 'qz'\] without \['qw'\]"),
    ("q1,x1,y1\n0,1,2\n", r"point columns \['x1', 'y1'\] without \['z1'\]"),
    ("q1,x1,y1,z1,x3,y3,z3\n0,1,2,3,4,5,6\n", r"numbered \[1, 3\]; expected consecutive"),
    ("q1,x,y,z,x1,y1,z1\n0,1,2,3,4,5,6\n", r"both unnumbered x,y,z and numbered"),
    ("q1,q2\n0,1\n", r"no measurement columns"),
    ("x,y,z\n0,1,2\n", r"no joint columns"),
    ("q1,x,y,z,qx,qy,qz,qw,phix,phiy,phiz\n" + "0," * 10 + "0\n", r"both quaternion and roll"),
    ("q1;x;y;z\n1;2;3;4\n", r"row 1: .*';'; expected comma-separated values"),
    ("q1\tx\ty\tz\n1\t2\t3\t4\n", r"row 1: .*a tab; expected comma-separated values"),
    ("q1,x,y,z\n1;2;3;4\n", r"row 2: 1 field\(s\).*expected comma-separated values"),
    ("q1,x,y,z\r1,2,3,4\r", r"row 1: carriage return without line feed"),
    ("q1,x,y,z,qx2,qy2,qz2,qw2\n" + "0," * 7 + "1\n", r"orientation columns for marker 2"),
    ("q1,x,y,z,x2,y2,z2\n0,1,2,3,4,5,6\n", r"mixes unnumbered x,y,z with numbered markers \[2\]"),
    ("q1,x,y,z,qx,qy,qz,qw,qx1,qy1,qz1,qw1\n" + "0," * 11 + "1\n", r"has two sets of orientation"),
    (
        "q1,x,y,z,phix,phiy\n0,1,2,3,4,5\n",
        r"\['phix', 'phiy'\] without \['phiz'\]; expected all of phix,phiy,phiz",
    ),
    # tables with label columns are read row by row: the same messages
    ("q1,x,y,z,point\n0,1,2,3,P\n0,1,2\n", r"row 3: 3 field\(s\) but the header has 5 columns"),
    ("q1,x,y,z,point\n0,,,,'P'\n", r"row 2, column 'point': quotes in a label"),
    ("q1,x,y,z,sensor\n0,1,x,3,s\n", r"row 2, column 'y': expected a number, got 'x'"),
    ("q1,x,y,z,sensor\n0,1,,3,s\n", r"row 2, column 'y': empty cell; expected a number"),
    ("q1,x,y,z,point\n0,1,2,3,\n0,1,nan,3,P\n", r"row 3, column 'y': value nan is not finite"),
    ("q1,x,y,z,plane\n0,1,2e6,3,T\n", r"row 2, column 'y': value 2e\+06 is too large"),
]


@pytest.mark.parametrize("text,match", ERRORS)
def test_errors_name_file_row_and_column(text, match):
    with pytest.raises(DatasetError, match=match) as info:
        parse_measurements(text, source="f.csv")
    assert str(info.value).startswith("f.csv")


def test_contact_rows_may_leave_their_measurements_empty():
    d = parse_measurements(_csv("q1,x,y,z,point,sensor", "0.5,,,,P,", "0.25,1,2,3,,s"))
    assert np.isnan(d.points[0]).all() and np.array_equal(d.points[1, 0], [1.0, 2.0, 3.0])
    assert d.labels == {"point": ("P", ""), "sensor": ("", "s")}
    assert d.q[:, 0].tolist() == [0.5, 0.25]


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"joint_names": ["q1", "q1"]}, r"`joint_names` must be unique; repeated: \['q1'\]"),
        ({"joint_names": ["q1", "q9"]}, r"f\.csv: joint column\(s\) \['q9'\] missing"),
        ({"orientation": "maybe"}, r"`orientation` must be None or one of"),
        ({"orientation": True}, r"f\.csv: orientation was required"),
        ({"prismatic_joints": ["q9"]}, r"names \['q9'\], which are not joint columns of f\.csv"),
        ({"length_unit": "km"}, r"`length_unit` must be one of"),
    ],
)
def test_bad_read_options(options, match):
    with pytest.raises(DatasetError, match=match):
        parse_measurements(_csv("q1,x,y,z", "0,1,2,3"), source="f.csv", **options)


def test_orientation_false_ignores_the_columns_with_a_warning():
    text = _csv("q1,x,y,z,qx,qy,qz,qw", "0,1,2,3,0,0,0,1")
    with pytest.warns(DataWarning, match=r"ignoring column\(s\) \['qx', 'qy', 'qz', 'qw'\]"):
        d = parse_measurements(text, orientation=False)
    assert d.rotations is None and d.n_markers == 1
    assert parse_measurements(text, orientation=True).rotations.shape == (1, 3, 3)


def test_write_refuses_bad_options_and_values(tmp_path):
    d = _random_set(np.random.default_rng(0), 3, 2, 1, False)
    out = tmp_path / "o.csv"
    with pytest.raises(DatasetError, match="`data` must be a MeasurementSet, got dict"):
        write_measurements(out, {"q": d.q})
    with pytest.raises(DatasetError, match="`orientation_format` must be 'quat' or 'rpy'"):
        write_measurements(out, d, orientation_format="euler")
    with pytest.raises(DatasetError, match=r"`prismatic_joints` names \['q9'\], not joints"):
        write_measurements(out, d, prismatic_joints=["q9"])
    huge = MeasurementSet(d.q, d.joint_names, np.full((3, 1, 3), 1e306))
    with (
        np.errstate(over="ignore"),  # numpy's own overflow warning comes first
        pytest.raises(DatasetError, match="non-finite values after unit conversion"),
    ):
        write_measurements(out, huge, length_unit="mm")  # 1e306 m is 1e309 mm
    bad = MeasurementSet(d.q, d.joint_names, d.points, labels={"sensor": ("a", "b,c", "d")})
    with pytest.raises(DatasetError, match=r"`labels`\['sensor'\]: 'b,c' cannot be a CSV label"):
        write_measurements(out, bad)
    assert not out.exists()


def test_non_utf8_names_row():
    data = b"q1,x,y,z\n1,2,3,4\n1,2,\xe9,4\n"
    with pytest.raises(DatasetError, match=r"f\.csv, row 3: byte 0xe9 .* not valid UTF-8"):
        parse_measurements(data, source="f.csv")


def test_error_on_last_of_many_rows_is_located():
    rng = np.random.default_rng(3)
    body = [",".join(map(repr, r)) for r in rng.normal(size=(3000, 4)).tolist()]
    body[-1] = body[-1] + "x"
    with pytest.raises(DatasetError, match=r"row 3001, column 'z'"):
        parse_measurements(_csv("q1,x,y,z", *body))


def test_file_errors(tmp_path):
    with pytest.raises(DatasetError, match="file not found"):
        read_measurements(tmp_path / "missing.csv")
    with pytest.raises(DatasetError, match="is a directory"):
        read_measurements(tmp_path)
    with pytest.raises(DatasetError, match="length_unit"):
        parse_measurements(_csv("q1,x,y,z", "0,1,2,3"), length_unit="inch")


# --------------------------------------------------------------------------- writing
def test_write_refuses_overwrite_and_inputs(tmp_path):
    d = _random_set(np.random.default_rng(2), 3, 2, 1, False)
    path = tmp_path / "out.csv"
    write_measurements(path, d)
    with pytest.raises(OutputError, match="exists"):
        write_measurements(path, d)
    write_measurements(path, d, force=True)
    e = read_measurements(path)
    with pytest.raises(OutputError, match="input"):
        write_measurements(path, e, force=True)  # e.source is this file
    with pytest.raises(OutputError, match="input"):
        write_measurements(tmp_path / "x.csv", d, inputs=[tmp_path / "x.csv"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]  # no temp file left


def test_write_header_layout(tmp_path):
    d = _random_set(np.random.default_rng(4), 2, 2, 3, True)
    write_measurements(tmp_path / "a.csv", d, orientation_format="rpy")
    header = (tmp_path / "a.csv").read_text().splitlines()[0]
    assert header == "q1,q2,x1,y1,z1,x2,y2,z2,x3,y3,z3,phix1,phiy1,phiz1"
    d1 = _random_set(np.random.default_rng(4), 2, 1, 1, True)
    write_measurements(tmp_path / "b.csv", d1)
    assert (tmp_path / "b.csv").read_text().splitlines()[0] == "q1,x,y,z,qx,qy,qz,qw"
    bad = MeasurementSet(q=np.zeros((1, 1)), joint_names=["x"], points=np.zeros((1, 1, 3)))
    with pytest.raises(DatasetError, match="cannot be a CSV column"):
        write_measurements(tmp_path / "c.csv", bad)


# --------------------------------------------------------------------------- real files
@pytest.fixture
def figaroh():
    return FIGAROH  # tests/data/figaroh-plus (Apache-2.0, shipped)


def test_figaroh_ur10_rpy(figaroh):
    path = figaroh / "calibration.csv"
    d = read_measurements(path)
    raw = np.loadtxt(path, delimiter=",", skiprows=1)
    assert d.n_samples == 23 and d.joint_names[0] == "shoulder_pan_joint"
    np.testing.assert_array_equal(d.q, raw[:, 6:])
    np.testing.assert_array_equal(d.points[:, 0], raw[:, :3])
    np.testing.assert_allclose(d.rotations, se3.matrix_from_rpy(raw[:, 3:6]), atol=0)


def test_figaroh_tiago_four_markers(figaroh):
    d = read_measurements(figaroh / "qualysis_base_hand_calibration.csv")
    assert d.n_markers == 4 and d.q.shape == (35, 8) and d.rotations is None
    np.testing.assert_array_equal(d.points[:, 2], d.points[:, 3])  # marker 4 copies marker 3


def test_figaroh_talos_time_column_warning(figaroh):
    path = figaroh / "talos_left_arm_02_10_contact.csv"
    with pytest.warns(DataWarning, match="'t'"):
        d = read_measurements(path)
    assert d.q.shape == (61, 9) and "t" not in d.joint_names
    names = [f"arm_left_{i}_joint" for i in range(1, 8)]
    with pytest.warns(DataWarning, match="torso_1_joint"):
        d2 = read_measurements(path, joint_names=names[::-1])
    np.testing.assert_array_equal(d2.q, d.q[:, 2:][:, ::-1])


@pytest.mark.kalibrot_data("reading Kalibrot's file pairs")
@pytest.mark.parametrize("stem", ["3r_2", "stanford_2", "Kuka"])
def test_kalibrot_pair(stem):
    qf, pf = KALIBROT / f"Q_{stem}.csv", KALIBROT / f"P_m_{stem}.csv"
    d = read_kalibrot_pair(qf, pf)
    Q = np.loadtxt(qf, delimiter=",", skiprows=1)
    P = np.loadtxt(pf, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(d.q, Q)
    np.testing.assert_array_equal(d.points[:, 0], P[:, :3])
    dots = np.abs(np.sum(se3.quat_from_matrix(d.rotations) * P[:, 3:], axis=1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-14)


@pytest.mark.kalibrot_data("reading Kalibrot's file pairs")
def test_kalibrot_noisy_pair_needs_tolerance():
    qf, pf = KALIBROT / "Q_3r_3.csv", KALIBROT / "P_m_3r_3.csv"
    with pytest.raises(DatasetError, match=r"P_m_3r_3\.csv, row \d+, columns qx,qy,qz,qw"):
        read_kalibrot_pair(qf, pf)
    assert read_kalibrot_pair(qf, pf, quaternion_tolerance=0.3).n_samples == 357


def test_kalibrot_pair_row_mismatch(tmp_path):
    (tmp_path / "q.csv").write_text("q1\n0\n1\n")
    (tmp_path / "p.csv").write_text("x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,1\n")
    with pytest.raises(DatasetError, match="2 data rows but .*p.csv has 1"):
        read_kalibrot_pair(tmp_path / "q.csv", tmp_path / "p.csv")


# --------------------------------------------------------------------------- fuzz
def _valid_text(rng: np.random.Generator) -> tuple[str, tuple[str, ...]]:
    n, k = int(rng.integers(1, 5)), int(rng.integers(1, 3))
    fmt = ["quat", "rpy", "none"][int(rng.integers(3))]
    d = _random_set(rng, int(rng.integers(1, 6)), n, k, fmt != "none")
    header = list(d.joint_names) + (
        ["x", "y", "z"] if k == 1 else [f"{a}{i + 1}" for i in range(k) for a in "xyz"]
    )
    blocks = [d.q, d.points.reshape(d.n_samples, -1)]
    if fmt == "quat":
        header += ["qx", "qy", "qz", "qw"]
        blocks.append(se3.quat_from_matrix(d.rotations))
    elif fmt == "rpy":
        header += ["phix", "phiy", "phiz"]
        blocks.append(se3.rpy_from_matrix(d.rotations))
    rows = [",".join(map(repr, r)) for r in np.hstack(blocks).tolist()]
    return _csv(",".join(header), *rows), d.joint_names


_JUNK = ["abc", "", " ", ",", ";", "\t", "nan", "inf", "-inf", "1e400", "1e7", "#", "\n", "\r\n",
         "\ufeff", '"', "0x1F", "1,2", "--1", "1e", ".", "∞", "١", "\x00", "é"]  # fmt: skip


@st.composite
def _mutated(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    text, joints = _valid_text(rng)
    ops = draw(st.lists(st.integers(0, 13), min_size=1, max_size=3))
    data: str | bytes = text
    joint_names = None
    for op in ops:
        s = data if isinstance(data, str) else data.decode("utf-8", "replace")
        pos = draw(st.integers(0, max(len(s) - 1, 0)))
        if op == 0:  # truncate
            data = s[:pos]
        elif op == 1:  # insert junk
            data = s[:pos] + draw(st.sampled_from(_JUNK)) + s[pos:]
        elif op == 2:  # replace a field by junk
            lines = s.split("\n")
            li = draw(st.integers(0, len(lines) - 1))
            cells = lines[li].split(",")
            cells[draw(st.integers(0, len(cells) - 1))] = draw(st.sampled_from(_JUNK))
            lines[li] = ",".join(cells)
            data = "\n".join(lines)
        elif op == 3:  # duplicate a header name
            lines = s.split("\n")
            cells = lines[0].split(",")
            if len(cells) > 1:
                cells[1] = cells[0]
            lines[0] = ",".join(cells)
            data = "\n".join(lines)
        elif op == 4:  # shift the header
            lines = s.split("\n")
            lines[0] = ",".join(lines[0].split(",")[1:])
            data = "\n".join(lines)
        elif op == 5:
            data = "\ufeff" + s
        elif op == 6:
            data = s.replace("\n", "\r\n")
        elif op == 7:
            data = ""
        elif op == 8:  # wrong separator
            data = s.replace(",", draw(st.sampled_from([";", "\t", " "])))
        elif op == 9:  # random bytes
            raw = s.encode("utf-8")
            junk = draw(st.binary(min_size=1, max_size=6))
            data = raw[:pos] + junk + raw[pos:]
        elif op == 10:  # missing or extra joints requested
            joint_names = list(joints) + draw(st.sampled_from([[], ["extra"], ["x"]]))
            if draw(st.booleans()) and len(joint_names) > 1:
                joint_names = joint_names[1:]
        elif op == 11:  # comment and blank lines
            lines = s.split("\n")
            li = draw(st.integers(0, len(lines)))
            lines.insert(li, draw(st.sampled_from(["# c", "", "  ", "#x,y"])))
            data = "\n".join(lines)
        elif op == 12:  # huge or tiny numbers
            data = s.replace("0.", draw(st.sampled_from(["9e5", "1e300", "-0.", "1e-320"])), 1)
        elif op == 13:  # drop a column from every row
            lines = s.split("\n")
            j = draw(st.integers(0, 3))
            lines = [",".join(c for i, c in enumerate(ln.split(",")) if i != j) for ln in lines]
            data = "\n".join(lines)
    return data, joint_names


@settings(max_examples=800, deadline=None)
@given(case=_mutated())
def test_fuzz_only_measurement_sets_or_dataset_errors(case):
    data, joint_names = case
    FUZZ_COUNT["csv"] += 1
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DataWarning)
            d = parse_measurements(data, source="fuzz.csv", joint_names=joint_names)
    except DatasetError as err:
        assert str(err).startswith(("fuzz.csv", "`joint_names`"))
        return
    assert isinstance(d, MeasurementSet)
    FUZZ_COUNT["valid"] += 1
    assert np.all(np.isfinite(d.q)) and np.all(np.isfinite(d.points))
    assert np.all(np.abs(d.points) <= 1e6)
    if d.rotations is not None:
        assert np.all(np.isfinite(d.rotations))
        RRt = d.rotations @ np.swapaxes(d.rotations, 1, 2)
        np.testing.assert_allclose(RRt, np.broadcast_to(np.eye(3), RRt.shape), atol=1e-9)


def test_fuzz_count_recorded():
    """Runs after the fuzz test (file order): record how many inputs were tried."""
    if FUZZ_COUNT["csv"] == 0:
        pytest.skip("fuzz test not run in this session")
    n, ok = FUZZ_COUNT["csv"], FUZZ_COUNT["valid"]
    print(f"\nCSV fuzz inputs tried: {n} ({ok} parsed, {n - ok} DatasetError)")
    assert n >= 100
    assert 0 < ok < n  # the mutations reach both outcomes


# --------------------------------------------------------------------------- issue 12
@pytest.mark.parametrize("cell", ["1_0.5", "\uff11\uff12", "\u0663", "0x10", "1e5_0", "\uff11.5"])
def test_only_plain_ascii_decimals_are_numbers(cell):
    # Python's float() reads "1_0.5" as 10.5 and full-width "１２" as 12; numpy.loadtxt does not
    text = _csv("q1,x,y,z", "0.1,0.2,0.3,0.4", f"0.1,{cell},0.3,0.4")
    with pytest.raises(DatasetError, match=rf"f\.csv, row 3, column 'x': expected a number, got "
                       rf"'{cell}' \(plain ASCII decimal notation"):  # fmt: skip
        parse_measurements(text, source="f.csv")


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet="0123456789+-.eE_nai\uff11\u0663x", min_size=1, max_size=8))
def test_csv_number_grammar_against_float(cell):
    """A cell is read iff float() reads it as a finite number |v| <= 1e6 AND it is ASCII
    without '_' (the oracle), whether the fast or the row-by-row path reads it."""
    try:
        value = float(cell)
        number = cell.isascii() and "_" not in cell
    except ValueError:
        value, number = math.nan, False
    expected = number and math.isfinite(value) and abs(value) <= 1e6
    for other in ("0.5", "bad"):  # "bad" in another row forces the row-by-row scan
        text = _csv("q1,x,y,z", f"0.1,{cell},0.3,0.4", f"0.2,0.1,0.3,{other}")
        try:
            d = parse_measurements(text, source="f.csv")
        except DatasetError as err:
            if other == "bad" and "row 3" in str(err):
                assert number, err  # the scan read row 2's cell as a number
                continue
            assert not expected, err
            assert "row 2, column 'x'" in str(err)
        else:
            assert expected and d.points[0, 0, 0] == value


def test_a_trailing_comma_on_every_line_is_accepted_with_a_warning():
    plain = _csv("q1,q2,x,y,z", "0.1,0.2,1,2,3", "# note", "0.3,0.4,4,5,6")
    trailing = "\n".join(
        ln + "," if ln and not ln.startswith("#") else ln for ln in plain.split("\n")
    )
    assert trailing.count(",\n") == 3
    with pytest.warns(DataWarning, match=r"f\.csv: the header and every row end with 1 empty "
                      r"column\(s\) \(a trailing comma on every line\); ignored"):  # fmt: skip
        d = parse_measurements(trailing, source="f.csv")
    ref = parse_measurements(plain, source="f.csv")
    assert d.joint_names == ref.joint_names == ("q1", "q2")
    np.testing.assert_array_equal(d.q, ref.q)
    np.testing.assert_array_equal(d.points, ref.points)
    np.testing.assert_array_equal(d.rows, ref.rows)
    two = trailing.replace(",\n", ", ,\n")
    with pytest.warns(DataWarning, match=r"end with 2 empty column\(s\)"):
        parse_measurements(two, source="f.csv")


@pytest.mark.parametrize(
    "text",
    [
        "q1,x,y,z,\n1,2,3,4,\n1,2,3,4,5\n",  # one row has a value in the unnamed column
        "q1,x,y,z,\n1,2,3,4,\n1,2,3,4\n",  # one row has no trailing comma
        "q1,,x,y,z\n1,,2,3,4\n",  # an empty name in the middle
    ],
)
def test_only_empty_trailing_columns_are_accepted(text):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(DatasetError, match=r"row 1, column \d: empty column name"):
            parse_measurements(text, source="f.csv")


def test_the_real_trailing_comma_file_is_read():
    path = FIGAROH / "tiago_eye_hand_palhey5_401.csv"
    if not path.is_file():
        pytest.skip("../shared/datasets/figaroh-plus missing")
    with pytest.warns(DataWarning, match="trailing comma"):
        d = read_measurements(path)
    assert d.n_samples == 401 and d.n_markers == 1 and d.has_orientation
    assert d.joint_names[0] == "arm_1_joint" and len(d.joint_names) == 9

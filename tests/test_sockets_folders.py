"""Ball-in-socket folders as their authors publish them, and hostile ones.

``read_sockets`` (kalibrot_pin/data/sockets.py) reads one folder per placement: the socket
files ``<socket>.csv`` (one row of joint values per seating) and nothing else. MUKCa's
panda_3 (tests/data/mukca/panda_3, copied as published) has beside them ``<socket>_pose.csv``
(the robot's pose at each seating: 7 columns, like the Panda's 7 joints) and
``comments.txt``. The reader's values follow the measurement CSV reader's number grammar
and limits; every message names the file (row, column) in plain text.
"""

from __future__ import annotations

import ast
import json
import os
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import MUKCA

from kalibrot_pin.cli import main
from kalibrot_pin.data import MeasurementSet, read_sockets, with_distances
from kalibrot_pin.data.csv import read_measurements
from kalibrot_pin.exceptions import DatasetError, DataWarning

URDF = MUKCA / "panda.urdf"
PANDA_3 = MUKCA / "panda_3"
JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
ROW = "0.1,0.2,0.3,-1.0,0.5,1.5,0.7\n"
MODULE = Path(__file__).resolve().parents[1] / "kalibrot_pin" / "data" / "sockets.py"


def _lines(path: Path) -> int:
    """Rows of a header-less CSV, counted from the file (non-blank lines)."""
    return sum(1 for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip())


def _folder(tmp_path: Path, files: dict[str, str | bytes], name: str = "front") -> Path:
    folder = tmp_path / name
    folder.mkdir(parents=True)
    for file, text in files.items():
        if isinstance(text, bytes):
            (folder / file).write_bytes(text)
        else:
            (folder / file).write_text(text, encoding="utf-8")
    return folder


def _read(folders, **kw) -> MeasurementSet:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning unless a test expects one
        return read_sockets(folders, JOINTS, **kw)


# ----------------------------------------------------------------- folders as published
def test_panda_3_is_copied_as_published():
    folders = sorted(p for p in PANDA_3.iterdir() if p.is_dir())
    names = ["backcenter", "backleft", "backright", "frontcenter", "frontleft", "frontright"]
    assert [p.name for p in folders] == names
    for p in folders:
        files = ["comments.txt", "hole_0.csv", "hole_0_pose.csv", "hole_1.csv", "hole_1_pose.csv"]
        assert sorted(f.name for f in p.iterdir()) == files
        for f in p.glob("*.csv"):  # 7 columns in every CSV: poses look like joint rows
            assert np.loadtxt(f, delimiter=",", ndmin=2).shape[1] == 7


def test_a_published_folder_reads_only_its_seating_files():
    """frontcenter: hole_k.csv are the sockets; hole_k_pose.csv and comments.txt are not."""
    folder = PANDA_3 / "frontcenter"
    data = _read([folder])
    n0, n1 = _lines(folder / "hole_0.csv"), _lines(folder / "hole_1.csv")
    assert data.n_samples == n0 + n1
    assert data.labels["point"] == ("frontcenter/hole_0",) * n0 + ("frontcenter/hole_1",) * n1
    expected = np.vstack([np.loadtxt(folder / f"hole_{k}.csv", delimiter=",") for k in (0, 1)])
    np.testing.assert_array_equal(data.q, expected)
    assert data.rows.tolist() == [*range(1, n0 + 1), *range(1, n1 + 1)]  # lines in the files
    assert set(data.placements()) == {"frontcenter"}


def test_a_pose_file_with_other_rows_than_its_socket_is_a_warning():
    """frontleft/hole_1_pose.csv as published holds more rows than hole_1.csv's seatings."""
    folder = PANDA_3 / "frontleft"
    poses, seatings = _lines(folder / "hole_1_pose.csv"), _lines(folder / "hole_1.csv")
    assert poses != seatings  # the published files (40 poses, 32 seatings)
    with pytest.warns(DataWarning) as caught:
        data = read_sockets([folder], JOINTS)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1, messages
    assert f"hole_1_pose.csv: {poses} row(s) of robot poses for {seatings} seating(s) in " \
        "hole_1.csv" in messages[0]  # fmt: skip
    assert data.n_samples == _lines(folder / "hole_0.csv") + seatings


def test_pose_files_are_not_read_non_csv_and_hidden_files_are_ignored(tmp_path):
    pose = "0.6,-0.03,0.04,-0.31,-0.07,0.95,-0.02\n"  # x, y, z, qw, qx, qy, qz: 7 columns
    folder = _folder(tmp_path, {
        "hole_0.csv": ROW * 2, "hole_0_pose.csv": pose * 2, "comments.txt": "tool on row 4",
        "hole_1.CSV": ROW, "._hole_0.csv": b"\x00\x05\x16\x07\xff",  # macOS metadata
    })  # fmt: skip
    data = _read([folder])
    assert data.labels["point"] == ("front/hole_0",) * 2 + ("front/hole_1",)
    assert not np.isin(data.q, np.loadtxt(folder / "hole_0_pose.csv", delimiter=",")).any()


def test_a_pose_file_without_its_socket_file_is_refused(tmp_path):
    folder = _folder(tmp_path, {"hole_0.csv": ROW, "hole_1_pose.csv": ROW})
    with pytest.raises(DatasetError, match=r"hole_1_pose.csv: a pose file without its socket file "
                       r"hole_1.csv; expected hole_1.csv beside it"):  # fmt: skip
        read_sockets([folder], JOINTS)


# ----------------------------------------------------------------- values: the CSV grammar
CELLS = [
    "0.25", "-1.5e-3", "+.5", "5.", " 2 ", "1e6", "-1e6", "1e300", "-1e7", "1e400", "nan",
    "-inf", "Infinity", "1_0", "\uff11", "\u0663", "0x10", "1e", ".", "--1", "1.5.2", "",
]  # fmt: skip


@pytest.mark.parametrize("cell", CELLS, ids=repr)
def test_joint_values_follow_the_measurement_csv_grammar_and_limits(cell, tmp_path):
    """The socket reader accepts a value exactly when the measurement CSV reader does."""
    csv = tmp_path / "m.csv"
    cells = ROW.strip().split(",")
    cells[3] = cell
    csv.write_text(",".join([*JOINTS, "x", "y", "z"]) + "\n" + ",".join(cells) + ",0.5,0,0.3\n")
    try:
        expected = read_measurements(csv, joint_names=JOINTS).q
    except DatasetError:
        expected = None
    folder = _folder(tmp_path, {"hole_0.csv": ROW + ",".join(cells) + "\n"})
    if expected is not None:
        np.testing.assert_array_equal(_read([folder]).q[1], expected[0])
        return
    with pytest.raises(DatasetError) as err:
        read_sockets([folder], JOINTS)
    text = str(err.value)
    assert text.startswith(f"{folder / 'hole_0.csv'}, row 2, column 4 (panda_joint4): ")
    assert "expected a" in text and "np." not in text


def test_a_huge_value_names_the_limit_and_the_unit(tmp_path):
    folder = _folder(tmp_path, {"hole_0.csv": ROW + "1e300" + ROW[3:]})
    with pytest.raises(DatasetError, match=r"row 2, column 1 \(panda_joint1\): 1e300 is too large "
                       r"\(\|value\| > 1e\+06\); expected a joint value in the file's unit"):  # fmt: skip
        read_sockets([folder], JOINTS)


# ----------------------------------------------------------------- names
@pytest.mark.parametrize("name", ["hole 0", "h\u00f6le", "hole,0", "hole'0", "h:0", "hole\t0"])
def test_a_socket_name_outside_the_label_characters_is_refused(name, tmp_path):
    folder = _folder(tmp_path, {f"{name}.csv": ROW})
    with pytest.raises(DatasetError) as err:
        read_sockets([folder], JOINTS)
    text = str(err.value)
    assert text.startswith(f"{folder / (name + '.csv')}: the socket name {name!r}")
    assert "ASCII letters, digits and _ - ." in text


def test_a_placement_name_outside_the_label_characters_is_refused(tmp_path):
    folder = _folder(tmp_path, {"hole_0.csv": ROW}, name="front left")
    with pytest.raises(DatasetError, match=r"front left: the placement name 'front left' \(the "
                       r"folder's name\) has characters other than ASCII letters, digits and _ - ."):  # fmt: skip
        read_sockets([folder], JOINTS)


def test_names_of_the_label_characters_are_read_and_dot_is_the_folder(tmp_path, monkeypatch):
    folder = _folder(tmp_path, {"Hole-0.A_1.csv": ROW}, name="back.high-2")
    assert _read([folder]).labels["point"] == ("back.high-2/Hole-0.A_1",)
    monkeypatch.chdir(folder)
    assert _read(["."]).labels["point"] == ("back.high-2/Hole-0.A_1",)
    monkeypatch.chdir(folder / "..")
    assert _read([Path("back.high-2") / ".." / "back.high-2"]).n_samples == 1


# ----------------------------------------------------------------- hostile files and folders
@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", r"hole_0.csv: no row of joint values \(empty, or only blank and # lines\)"),
        ("# nothing\n\n", r"hole_0.csv: no row of joint values"),
        (",".join(JOINTS) + "\n" + ROW, r"hole_0.csv, row 1: a header row \('panda_joint1,"),
        (ROW + "0.1,0.2,0.3\n", r"hole_0.csv, row 2: 3 value\(s\), expected one per joint \(7\)$"),
        (
            ROW.replace(",", ";"),
            r"row 1: 1 value\(s\), expected one per joint \(7\); expected "
            "comma-separated values",
        ),
        ("0.1,,0.3,0,0,0,0\n", r"row 1, column 2 \(panda_joint2\): empty cell; expected a joint"),
        ("0.1,0.2,0.3,0,0,0,NaN\n", r"row 1, column 7 \(panda_joint7\): 'NaN' is not finite"),
        (b"0.1,0.2\xff\n", r"hole_0.csv, row 1: not a UTF-8 text file \(byte 0xff\)"),
    ],
    ids=["empty", "comments", "header", "ragged", "semicolons", "empty cell", "nan", "binary"],
)
def test_a_bad_socket_file_is_one_clear_error(text, message, tmp_path):
    folder = _folder(tmp_path, {"hole_0.csv": text})
    with pytest.raises(DatasetError, match=message):
        read_sockets([folder], JOINTS)


def test_what_spreadsheets_write_is_read(tmp_path):
    """A UTF-8 BOM, CRLF or CR line endings, a trailing comma, spaces: the same rows."""
    plain = _read([_folder(tmp_path, {"hole_0.csv": ROW * 3}, name="a")])
    odd = "\ufeff" + ROW.replace(",", " , ").replace("\n", ",\r\n") + ROW + ROW.strip() + "\r"
    again = _read([_folder(tmp_path, {"hole_0.csv": odd}, name="b")])
    np.testing.assert_array_equal(again.q, plain.q)
    assert again.rows.tolist() == [1, 2, 3]


def test_the_same_folder_twice_or_one_name_twice_is_refused(tmp_path):
    folder = _folder(tmp_path, {"hole_0.csv": ROW}, name="a/front")
    with pytest.raises(DatasetError, match=r"front: the placement folder is given twice; expected"):
        read_sockets([folder, folder], JOINTS)
    other = tmp_path / "a" / ".." / "a" / "front"
    with pytest.raises(DatasetError, match=r"the placement folder is given twice \(also as "):
        read_sockets([folder, other], JOINTS)
    second = _folder(tmp_path, {"hole_0.csv": ROW}, name="b/front")
    with pytest.raises(DatasetError) as err:
        read_sockets([folder, second], JOINTS)
    assert str(err.value) == (
        f"{second}: two placement folders are named 'front' ({folder} and {second}); the "
        "placement is the folder's name: expected one folder per name"
    )


def test_links_to_nothing_and_loops_are_refused_not_skipped(tmp_path):
    folder = _folder(tmp_path, {"hole_0.csv": ROW})
    os.symlink("hole_1.csv", folder / "hole_1.csv")  # a link to itself: a loop
    with pytest.raises(DatasetError, match=r"hole_1.csv: not a regular file \(a folder, a symbolic "
                       r"link to nothing or a loop of links\)"):  # fmt: skip
        read_sockets([folder], JOINTS)
    os.symlink("loop", tmp_path / "loop")
    with pytest.raises(DatasetError, match=r"loop: not a folder of socket recordings \(a symbolic "
                       r"link to nothing, or a loop of links\)"):  # fmt: skip
        read_sockets([tmp_path / "loop"], JOINTS)


def test_a_folder_without_sockets_a_file_or_no_folder_is_refused(tmp_path):
    notes = _folder(tmp_path, {"comments.txt": "nothing recorded"})
    with pytest.raises(DatasetError, match=r"front: no socket file \(\*.csv\) in the folder"):
        read_sockets([notes], JOINTS)
    with pytest.raises(DatasetError, match=r"comments.txt: not a folder of socket recordings \(a "
                       r"file\)"):  # fmt: skip
        read_sockets([notes / "comments.txt"], JOINTS)
    with pytest.raises(DatasetError, match=r"no placement folder given"):
        read_sockets([], JOINTS)
    with pytest.raises(TypeError, match=r"expected a sequence of placement folders, got one path"):
        read_sockets(str(notes), JOINTS)


def test_a_socket_with_one_seating_is_read(tmp_path):
    """The reader keeps it (a point seen once fixes nothing; the problem decides)."""
    data = _read([_folder(tmp_path, {"hole_0.csv": ROW * 3, "hole_1.csv": ROW})])
    assert data.labels["point"].count("front/hole_1") == 1


# ----------------------------------------------------------------- distances
def test_bad_distances_are_refused(tmp_path):
    data = _read([_folder(tmp_path, {"hole_0.csv": ROW, "hole_1.csv": ROW})])
    cases = [
        (["hole_0:hole_0=0.05"], r"distance hole_0:hole_0: names one point twice"),
        (["hole_0:hole_1=0.05", "hole_1:hole_0=0.05"], r"the pair has a distance already"),
        (["hole_0:hole_1=1e300"], r"the distance 1e\+300 is too large \(> 1e\+06\)"),
        ([("hole_0", "hole_1", "abc")], r"distance hole_0:hole_1: 'abc' is not a number"),
        ([("hole_0", "hole_1", True)], r"True is not a number"),
        ([("hole_0",)], r"distance \('hole_0'\): expected 'A:B=DISTANCE' or \(A, B, distance"),
    ]
    for distances, message in cases:
        with pytest.raises(DatasetError, match=message):
            with_distances(data, distances)
    both = with_distances(data, [(np.str_("hole_0"), np.str_("hole_1"), np.float64(0.05))])
    assert both.distances == (("front/hole_0", "front/hole_1", 0.05),)
    assert all(type(x) is str for x in both.distances[0][:2])


# ----------------------------------------------------------------- every message, plain text
def _message_cases(tmp_path: Path) -> list[tuple[str, object]]:
    """One call per message of the module (name, zero-argument call)."""
    t = tmp_path
    os.symlink("nowhere", t / "loop")

    def folder(name, files):
        return lambda: read_sockets([_folder(t, files, name=name)], JOINTS)

    def dist(name, distances):
        def call():
            data = read_sockets([_folder(t, {"h0.csv": ROW, "h1.csv": ROW}, name=name)], JOINTS)
            return with_distances(data, distances)

        return call

    def twice(name, other):
        def call():
            a = _folder(t, {"h0.csv": ROW}, name=f"{name}/p")
            return read_sockets([a, other(a)], JOINTS)

        return call

    return [
        ("parse", dist("d1", [np.str_("h0-h1=0.05")])),
        ("not positive", dist("d2", ["h0:h1=0"])),
        ("too large", dist("d3", ["h0:h1=1e9"])),
        ("one point", dist("d4", [(np.str_("h0"), np.str_("h0"), 0.05)])),
        ("tuple", dist("d5", [(np.str_("h0"), np.float64(1.0))])),
        ("not a number", dist("d6", [(np.str_("h0"), np.str_("h1"), np.str_("x"))])),
        ("no pair", dist("d7", [(np.str_("h0"), np.str_("h9"), 0.05)])),
        ("pair twice", dist("d8", [(np.str_("h0"), np.str_("h1"), np.float64(0.05))] * 2)),
        ("placement name", folder("p q", {"h0.csv": ROW})),
        ("given twice", twice("t1", lambda a: a)),
        ("one name", twice("t2", lambda a: _folder(t, {"h0.csv": ROW}, name="t2b/p"))),
        ("no folder", lambda: read_sockets([], JOINTS)),
        ("one path", lambda: read_sockets(str(t), JOINTS)),
        ("prismatic", lambda: read_sockets([t], JOINTS, prismatic=[False] * 6)),
        ("not a folder", lambda: read_sockets([t / "missing"], JOINTS)),
        ("link to nothing", lambda: read_sockets([t / "loop"], JOINTS)),
        ("orphan pose", folder("f1", {"h0.csv": ROW, "h1_pose.csv": ROW})),
        ("no socket", folder("f2", {"a.txt": ROW})),
        ("socket name", folder("f3", {"h 0.csv": ROW})),
        ("not regular", lambda: read_sockets([t / "f4"], JOINTS)),
        ("second file", folder("f5", {"h0.csv": ROW, "h0.CSV": ROW})),
        ("not utf-8", folder("f6", {"h0.csv": b"\xff"})),
        ("no rows", folder("f7", {"h0.csv": "#"})),
        ("huge", folder("f8", {"h0.csv": "1e7" + ROW[3:]})),
        ("header", folder("f9", {"h0.csv": "q1,q2,q3,q4,q5,q6,q7\n"})),
        ("count", folder("f10", {"h0.csv": "1;2;3;4;5;6;7\n"})),
        ("empty cell", folder("f11", {"h0.csv": ",0,0,0,0,0,0\n"})),
        ("not finite", folder("f12", {"h0.csv": "inf,0,0,0,0,0,0\n"})),
        ("not a number", folder("f13", {"h0.csv": "zero,0,0,0,0,0,0\n"})),
        ("pose rows", folder("f14", {"h0.csv": ROW, "h0_pose.csv": ROW * 2})),
        ("cannot list", folder("locked", {"h0.csv": ROW})),
        ("cannot read", folder("f15", {"locked.csv": ROW})),
        ("cannot read pose", folder("f16", {"h9.csv": ROW, "h9_pose.csv": ROW})),
    ]


def _fixed_text(node: ast.AST) -> list[str]:
    """The literal pieces (>= 12 characters) of a message expression."""
    pieces = []
    for sub in ast.walk(node):
        if isinstance(sub, ast.Constant) and isinstance(sub.value, str):
            pieces += [p.strip() for p in sub.value.split("\0") if len(p.strip()) >= 12]
    return pieces


def _module_messages() -> list[str]:
    """Literal pieces of every raise, warning and message helper of kalibrot_pin/data/sockets."""
    tree = ast.parse(MODULE.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call):
            out += _fixed_text(node.exc.args[0]) if node.exc.args else []
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "warn":
            out += _fixed_text(node.args[0])
        elif isinstance(node, ast.FunctionDef) and node.name in ("_bad_cell", "_count_error"):
            out += [p for r in ast.walk(node) if isinstance(r, ast.Return) for p in _fixed_text(r)]
    return out


def _unreadable(monkeypatch: pytest.MonkeyPatch) -> None:
    """``locked*`` and ``h9_pose.csv`` cannot be read (as without permission, even as root)."""

    def refuse(original):
        def call(self, *args, **kwargs):
            if self.name.startswith("locked") or self.name == "h9_pose.csv":
                raise PermissionError(13, "Permission denied", str(self))
            return original(self, *args, **kwargs)

        return call

    monkeypatch.setattr(Path, "iterdir", refuse(Path.iterdir))
    monkeypatch.setattr(Path, "read_bytes", refuse(Path.read_bytes))


def test_every_message_is_plain_text_naming_what_is_wrong(tmp_path, monkeypatch):
    (tmp_path / "f4" / "h0.csv").mkdir(parents=True)  # a folder named like a socket file
    (tmp_path / "f4" / "h1.csv").write_text(ROW)
    _unreadable(monkeypatch)
    seen = []
    for name, call in _message_cases(tmp_path):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                call()
            except (DatasetError, TypeError, ValueError) as err:
                text = str(err)
            else:
                assert caught, f"{name}: no error and no warning"
                text = str(caught[0].message)
        assert "np." not in text and "numpy" not in text, f"{name}: {text}"
        starts = (str(tmp_path), "distance ", "folders: ", "prismatic: ", "no placement")
        assert text.startswith(starts), text
        assert re.search(r"expected|must be|fixed points: \[|for 7 joints", text), f"{name}: {text}"
        seen.append(text)
    for piece in _module_messages():  # every message of the module was triggered
        assert any(piece in text for text in seen), f"no case triggers {piece!r}"


# ----------------------------------------------------------------- MUKCa panda_3 end to end
def _ball_centres(urdf: Path, frame: str, folder: Path) -> dict[str, np.ndarray]:
    """Per socket, the ball centres (M, 3) of a folder's seatings, by Pinocchio on a URDF."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf))
    data, fid = model.createData(), model.getFrameId(frame)
    index = [model.joints[model.getJointId(j)].idx_q for j in JOINTS]
    out = {}
    for k in (0, 1):
        centres = []
        for q in np.loadtxt(folder / f"hole_{k}.csv", delimiter=",", ndmin=2):
            full = pin.neutral(model)
            full[index] = q
            pin.framesForwardKinematics(model, data, full)
            centres.append(data.oMf[fid].translation.copy())
        out[f"hole_{k}"] = np.array(centres)
    return out


def _consistency(centres: dict[str, np.ndarray]) -> float:
    """Mean over sockets of the mean distance of the ball centres from their mean [m]."""
    return float(np.mean([np.linalg.norm(c - c.mean(0), axis=1).mean() for c in centres.values()]))


def test_mukca_panda_3_calibrates_on_one_placement_and_predicts_another(tmp_path, capsys):
    train, test = PANDA_3 / "frontcenter", PANDA_3 / "frontleft"
    out, result = tmp_path / "cal.urdf", tmp_path / "R.json"
    code = main([
        "calibrate", "--urdf", str(URDF), "--tip", "ball_link", "--sockets", str(train),
        "--test-sockets", str(test), "--distance", "hole_0:hole_1=0.050", "--result",
        str(result), "--out", str(out), "--quiet",
    ])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 0, err
    assert err.count("hole_1_pose.csv: ") == 1  # frontleft's pose file, published with extra rows
    payload = json.loads(result.read_text())
    assert set(payload["points"]) == {"frontcenter/hole_0", "frontcenter/hole_1"}
    held = payload["test"]["metrics"]["consistency"]
    nominal = _consistency(_ball_centres(URDF, "ball_link", test))
    # the calibrated URDF by Pinocchio: the ball is the frame marker_1 below ball_link
    assert _consistency(_ball_centres(out, "marker_1", test)) == pytest.approx(held, rel=1e-6)
    assert 2e-3 < nominal < 5e-3, nominal  # a few mm: the nominal Panda
    assert held < nominal / 10, (held, nominal)
    assert abs(payload["test"]["metrics"]["distance_error"]) < 0.2e-3

"""Hostile inputs end to end: CLI fuzzing, atomic outputs, unusual paths, raise sites.

Every malformed input must end in a KalibrotError (library) or in exit code 2 with ONE line
``kalibrot-pin: error: ...`` on stderr (CLI), never in a traceback or a silent result.
Outputs are written atomically, never over an input, and replaced only with ``force``.
"""

from __future__ import annotations

import ast
import builtins
import contextlib
import io
import json
import os
import re
import tempfile
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kalibrot_pin.cli import main
from kalibrot_pin.data import perturb_model, simulate_measurements
from kalibrot_pin.data.csv import read_measurements, write_measurements
from kalibrot_pin.data.model_file import read_dh_model, write_dh_model
from kalibrot_pin.exceptions import InsufficientData, OutputError
from kalibrot_pin.files import MANIFEST
from kalibrot_pin.model import DHModel

PACKAGE = Path(__file__).resolve().parents[1] / "kalibrot_pin"
URDF = Path(__file__).resolve().parents[1] / "urdf" / "planar_3r.urdf"
FUZZ_COUNT: Counter[str] = Counter()
MODEL = DHModel(  # no parallel axes: standard DH is well conditioned
    [[0.3, 0.0, 0.05, np.pi / 2], [0.1, 0.0, 0.4, -0.6], [0.0, 0.0, 0.35, 0.0]],
    "rrr",
    joint_names=("j1", "j2", "j3"),
)
_TMP = Path(tempfile.mkdtemp(prefix="kalibrot hostile ü "))
MODEL_JSON = write_dh_model(_TMP / "model ü.json", MODEL)


def _dataset(m=40, seed=0):
    true = perturb_model(MODEL, length_std=1e-3, angle_std=1e-3, rng=seed)
    q = np.random.default_rng(seed).uniform(-2, 2, (m, 3))
    return simulate_measurements(true, q, markers=[[0.02, 0.0, 0.01]], noise_position=1e-5, rng=1)


CSV = _TMP / "train data.csv"
write_measurements(CSV, _dataset())
CSV_TEXT = CSV.read_text()


def _cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with (
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore")
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def _assert_clean_error(code, err, *needles):
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("kalibrot-pin: error: "), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], lines[0]


# --------------------------------------------------------------------------- CLI fuzzing
@st.composite
def _hostile_csv(draw):
    lines = CSV_TEXT.split("\n")
    op = draw(st.integers(0, 11))
    if op == 0:  # truncated row
        k = draw(st.integers(1, len(lines) - 2))
        lines[k] = lines[k][: draw(st.integers(0, max(len(lines[k]) - 1, 0)))]
    elif op == 1:  # text in a numeric column
        k = draw(st.integers(1, len(lines) - 2))
        cells = lines[k].split(",")
        cells[draw(st.integers(0, len(cells) - 1))] = draw(
            st.sampled_from(["abc", "", "1,2", "--"])
        )
        lines[k] = ",".join(cells)
    elif op == 2:  # duplicated or shifted header
        lines[0] = draw(st.sampled_from([lines[0].replace("j2", "j1"), "," + lines[0]]))
    elif op == 3:  # wrong separator
        lines = [ln.replace(",", draw(st.sampled_from([";", "\t", " "]))) for ln in lines]
    elif op == 4:  # NaN / inf / huge
        k = draw(st.integers(1, len(lines) - 2))
        cells = lines[k].split(",")
        cells[draw(st.integers(0, len(cells) - 1))] = draw(
            st.sampled_from(["nan", "inf", "1e400", "9e9"])
        )
        lines[k] = ",".join(cells)
    elif op == 5:  # joints missing / extra
        lines[0] = draw(
            st.sampled_from([lines[0].replace("j3", "j9"), lines[0].replace("j1,", "")])
        )
    elif op == 6:  # empty file or header only
        lines = draw(st.sampled_from([[], [lines[0]]]))
    elif op == 7:  # positions in millimetres read as metres
        body = [",".join(c if i < 3 else repr(float(c) * 1000) for i, c in enumerate(ln.split(",")))
                for ln in lines[1:] if ln]  # fmt: skip
        lines = [lines[0], *body]
    elif op == 8:  # degrees read as radians
        body = [",".join(repr(float(np.degrees(float(c)))) if i < 3 else c for i, c in enumerate(ln.split(",")))
                for ln in lines[1:] if ln]  # fmt: skip
        lines = [lines[0], *body]
    elif op == 9:  # joint columns labelled in the wrong order
        lines[0] = lines[0].replace("j1", "jX").replace("j2", "j1").replace("jX", "j2")
    elif op == 10:  # non-UTF-8
        return ("\n".join(lines)).encode("latin-1") + b"\xff\xfe", op
    else:  # BOM + CRLF (valid)
        return ("\ufeff" + "\r\n".join(lines)).encode("utf-8"), op
    return "\n".join(lines).encode("utf-8"), op


@settings(max_examples=40, deadline=None)
@given(case=_hostile_csv())
def test_fuzz_cli_calibrate_exits_2_with_one_line(case):
    raw, op = case
    FUZZ_COUNT["cli"] += 1
    data = _TMP / f"fuzz {FUZZ_COUNT['cli']}.csv"
    data.write_bytes(raw)
    result = _TMP / f"result {FUZZ_COUNT['cli']}.json"
    code, _, err = _cli(
        ["calibrate", "--dh", MODEL_JSON, "--data", data, "--result", result, "--max-iter", "20"]
    )
    if code in (0, 1):
        assert op in (0, 1, 2, 4, 5, 11), f"op {op} was fitted silently"  # benign mutations only
        assert result.is_file()
        FUZZ_COUNT["cli_ok"] += 1
        return
    if code in (3, 4):  # ran, but the answer is not a calibration: one line, nothing written
        lines = [ln for ln in err.splitlines() if ln.strip() and "warning" not in ln]
        assert lines and lines[-1].startswith("kalibrot-pin: error: ") and "Traceback" not in err
        assert not result.exists()
        return
    _assert_clean_error(code, err)
    assert not result.exists()
    if op == 7:
        assert "millimetres" in err and "--length-unit mm" in err
    if op == 8:
        assert "degrees" in err and "--angle-unit deg" in err
    if op == 9:
        assert "look swapped" in err


def test_cli_unit_slip_messages_name_the_option():
    body = [",".join(c if i < 3 else repr(float(c) * 1000) for i, c in enumerate(ln.split(",")))
            for ln in CSV_TEXT.split("\n")[1:] if ln]  # fmt: skip
    mm = _TMP / "in mm.csv"
    mm.write_text("\n".join([CSV_TEXT.split("\n")[0], *body]) + "\n")
    out = _TMP / "mm result.json"
    code, _, err = _cli(["calibrate", "--dh", MODEL_JSON, "--data", mm, "--result", out])
    _assert_clean_error(code, err, "positions look like millimetres", "--length-unit mm")
    code, _, err = _cli(
        ["calibrate", "--dh", MODEL_JSON, "--data", mm, "--result", out, "--length-unit", "mm"]
    )
    assert code == 0 and out.is_file(), err


def test_cli_never_overwrites_an_input_or_an_existing_output(tmp_path):
    data = tmp_path / "d.csv"
    data.write_text(CSV_TEXT)
    before = data.read_bytes()
    code, _, err = _cli(["calibrate", "--dh", MODEL_JSON, "--data", data, "--result", data])
    _assert_clean_error(code, err, "input")
    assert data.read_bytes() == before
    res = tmp_path / "r.json"
    res.write_text("previous")
    code, _, err = _cli(["calibrate", "--dh", MODEL_JSON, "--data", data, "--result", res])
    _assert_clean_error(code, err, "--force")
    assert res.read_text() == "previous"
    code, _, err = _cli(
        ["calibrate", "--dh", MODEL_JSON, "--data", data, "--result", res, "--force"]
    )
    assert code == 0 and res.read_text() != "previous", err


# --------------------------------------------------------------------------- atomic writes
def _writers(tmp: Path):
    """(name, target path, write(force) callable) for every public writer."""
    from kalibrot_pin.solvers import calibrate
    from kalibrot_pin.urdf import dh_from_urdf, write_calibrated_urdf

    data = _dataset(30)
    chain = dh_from_urdf(URDF, "tool")
    out = {
        "measurements": tmp / "mesures é.csv",
        "dh model": tmp / "modèle dh.json",
        "urdf": tmp / "robot calibré.urdf",
    }
    return [
        ("measurements", out["measurements"], lambda f: write_measurements(out["measurements"], data, force=f)),
        ("dh model", out["dh model"], lambda f: write_dh_model(out["dh model"], MODEL, force=f)),
        ("urdf", out["urdf"], lambda f: write_calibrated_urdf(chain, chain.model, out["urdf"], force=f)),
    ], calibrate  # fmt: skip


@pytest.mark.parametrize("stage", ["replace", "write"])
def test_a_failure_mid_write_leaves_the_previous_file_intact(tmp_path, monkeypatch, stage):
    writers, _ = _writers(tmp_path)
    real_replace, real_fdopen = os.replace, os.fdopen

    def boom_replace(*a, **k):
        raise OSError(28, "No space left on device")

    def half_fdopen(fd, *a, **k):
        fh = real_fdopen(fd, *a, **k)
        real_write = fh.write

        def write_half(s):
            real_write(s[: len(s) // 2])
            raise OSError(28, "No space left on device")

        fh.write = write_half
        return fh

    for name, path, write in writers:
        path.write_text("previous content")
        if stage == "replace":
            monkeypatch.setattr(os, "replace", boom_replace)
        else:
            monkeypatch.setattr(os, "fdopen", half_fdopen)
        with pytest.raises(OSError):
            write(True)
        monkeypatch.setattr(os, "replace", real_replace)
        monkeypatch.setattr(os, "fdopen", real_fdopen)
        assert path.read_text() == "previous content", name
        leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
        assert leftovers == [], (name, leftovers)


def test_outputs_are_replaced_only_with_force_and_never_an_input(tmp_path):
    writers, _ = _writers(tmp_path)
    for name, path, write in writers:
        write(False)
        first = path.read_bytes()
        path.write_bytes(b"edited by hand")
        with pytest.raises(OutputError, match="force"):
            write(False)
        assert path.read_bytes() == b"edited by hand", name
        write(True)
        assert path.read_bytes() == first, name
    data = read_measurements(tmp_path / "mesures é.csv")
    with pytest.raises(OutputError, match="input"):
        write_measurements(tmp_path / "mesures é.csv", data, force=True)
    spec = read_dh_model(tmp_path / "modèle dh.json")
    with pytest.raises(OutputError):
        write_dh_model(tmp_path / "modèle dh.json", spec, force=True)
    from kalibrot_pin.urdf import dh_from_urdf, write_calibrated_urdf

    copy = tmp_path / "entrée robot.urdf"
    copy.write_bytes(URDF.read_bytes())
    chain = dh_from_urdf(copy, "tool")
    with pytest.raises(OutputError, match="input"):
        write_calibrated_urdf(chain, chain.model, copy, force=True)
    assert copy.read_bytes() == URDF.read_bytes()


def test_paths_with_spaces_and_non_ascii_round_trip(tmp_path):
    folder = tmp_path / "données d'étalonnage 測定"
    folder.mkdir()
    data = _dataset(12)
    p = write_measurements(folder / "mesures 1 ü.csv", data)
    back = read_measurements(p)
    np.testing.assert_array_equal(back.q, data.q)
    np.testing.assert_array_equal(back.points, data.points)
    m = write_dh_model(folder / "modèle ü.json", MODEL)
    np.testing.assert_array_equal(read_dh_model(m).model.params, MODEL.params)
    from kalibrot_pin.urdf import dh_from_urdf, write_calibrated_urdf

    chain = dh_from_urdf(URDF, "tool")
    u = write_calibrated_urdf(chain, chain.model, folder / "robot é.urdf")
    np.testing.assert_allclose(dh_from_urdf(u, "tool").model.params, chain.model.params, atol=1e-12)


def test_write_report_is_atomic_and_needs_force(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    from kalibrot_pin.report import write_report
    from kalibrot_pin.solvers import SolverOptions, calibrate

    data = _dataset(20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(MODEL, data, options=SolverOptions(max_iter=5))
    folder = tmp_path / "rapport é"
    files = write_report(folder, res, data, scene=False)
    index = folder / "index.html"
    assert index.is_file() and files is not None
    first = index.read_bytes()
    with pytest.raises(OutputError, match="force"):
        write_report(folder, res, data, scene=False)

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        write_report(folder, res, data, scene=False, force=True)
    assert index.read_bytes() == first
    assert sorted(p.name for p in tmp_path.iterdir()) == [folder.name]  # no temporary left
    assert not [p for p in folder.iterdir() if p.name.startswith(".") and p.name != MANIFEST]


# --------------------------------------------------------------------------- issue 12
ENTITY_URDF = (
    URDF.read_text()
    .replace(
        '<robot name="planar_3r">',
        '<!DOCTYPE robot [<!ENTITY one "1 0 0">]>\n<robot name="planar_3r">',
    )
    .replace('<origin xyz="1 0 0" rpy="0 0 0"/>', '<origin xyz="&one;" rpy="0 0 0"/>', 1)
)


def test_cli_refuses_an_urdf_entity_before_any_work(tmp_path):
    assert "&one;" in ENTITY_URDF
    urdf = tmp_path / "entity.urdf"
    urdf.write_text(ENTITY_URDF)
    before = sorted(tmp_path.iterdir())
    code, _, err = _cli(["calibrate", "--urdf", urdf, "--tip", "tool", "--data", CSV,
                         "--out", tmp_path / "o.urdf", "--report", tmp_path / "rep"])  # fmt: skip
    _assert_clean_error(code, err, f"{urdf}, line 3: entity declarations", "Pinocchio")
    assert sorted(tmp_path.iterdir()) == before
    code, _, err = _cli(["dh", "--urdf", urdf, "--tip", "tool"])
    _assert_clean_error(code, err, "entity declarations")


def _result_json(tmp_path):
    res = tmp_path / "r.json"
    code, _, err = _cli(["calibrate", "--dh", MODEL_JSON, "--data", CSV, "--result", res])
    assert code == 0, err
    return res.read_text()


@pytest.mark.parametrize("attack", ["deep", "huge-int", "duplicate", "nan"])
def test_cli_evaluate_refuses_hostile_result_json(tmp_path, attack):
    text = _result_json(tmp_path)
    head, sep, rest = text.partition('"measurement_frame": {')
    assert sep
    if attack == "deep":
        text = head + '"deep": ' + "[" * 50_000 + "]" * 50_000 + ", " + sep + rest
        needle = "JSON nested more than 64 levels deep"
    elif attack == "huge-int":
        text = head + sep + rest.replace('"xyz": [', '"xyz": [' + "1" * 400 + ", ", 1)
        needle = "integer literal 1111"
    elif attack == "duplicate":
        text = head + sep + '"xyz": [5, 5, 5], ' + rest
        needle = "duplicate key 'xyz'"
    else:
        text = head + sep + rest.replace('"xyz": [', '"xyz": [NaN, ', 1)
        needle = "NaN is not valid JSON"
    bad = tmp_path / "bad.json"
    bad.write_text(text)
    code, out, err = _cli(["evaluate", "--dh", MODEL_JSON, "--data", CSV, "--result", bad])
    _assert_clean_error(code, err, f"--result {bad}: ", needle)
    assert out == ""


def test_cli_refuses_a_huge_integer_in_a_dh_model(tmp_path):
    import json

    d = json.loads(MODEL_JSON.read_text())
    d["joints"][0]["d"] = 0.3
    text = json.dumps(d).replace('"d": 0.3', '"d": ' + "3" * 400, 1)
    bad = tmp_path / "huge.json"
    bad.write_text(text)
    res = tmp_path / "r.json"
    code, _, err = _cli(["calibrate", "--dh", bad, "--data", CSV, "--result", res])
    _assert_clean_error(code, err, f"{bad}: invalid JSON at line 1", "has 400 digits")
    assert not res.exists()


def test_a_calibration_parses_its_urdf_text_once(tmp_path, monkeypatch):
    import kalibrot_pin.urdf as urdf_pkg
    import kalibrot_pin.urdf.chain as chain_module
    import kalibrot_pin.urdf.export as export_module
    from kalibrot_pin.urdf import tree as tree_module

    data = tmp_path / "sim.csv"
    code, _, err = _cli(["simulate", "--urdf", URDF, "--tip", "tool", "--out", data,
                         "--perturb", "--samples", "40"])  # fmt: skip
    assert code == 0, err
    original = URDF.read_text()
    parsed: list[str] = []
    real = tree_module.parse_urdf

    def counting(text, source="<string>"):
        parsed.append("original" if text == original else "patched")
        return real(text, source)

    for module in (tree_module, chain_module, export_module, urdf_pkg):
        monkeypatch.setattr(module, "parse_urdf", counting)
    outs = ["--out", tmp_path / "cal.urdf", "--result", tmp_path / "r.json"]
    code, _, err = _cli(["calibrate", "--urdf", URDF, "--tip", "tool", "--data", data, *outs])
    assert code == 0, err
    assert parsed.count("original") == 1, parsed  # was 5: dh_from_urdf, root pose, root link, ...
    assert parsed.count("patched") == 1  # the written URDF is checked once


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["simulate", "--noise", "1_0"], "argument --noise: invalid number value: '1_0'"),
        (["simulate", "--samples", "\uff14\uff10"], "argument --samples: invalid integer value"),
        (["simulate", "--frame", "1_0,0,0,0,0,0"], "--frame: expected 6 comma-separated numbers"),
        (["simulate", "--marker", "0,0,\uff11"], "--marker: expected 3 comma-separated numbers"),
    ],
)
def test_cli_numbers_are_plain_ascii_decimals(tmp_path, argv, needle):
    out = tmp_path / "s.csv"
    code, _, err = _cli([*argv[:1], "--dh", MODEL_JSON, "--out", out, *argv[1:]])
    _assert_clean_error(code, err, needle)
    assert not out.exists()
    code, _, err = _cli(["calibrate", "--dh", MODEL_JSON, "--data", CSV, "--result",
                         tmp_path / "r.json", "--exclude-rows", "1_0"])  # fmt: skip
    _assert_clean_error(code, err, "--exclude-rows: expected comma-separated positive integers")


def test_no_command_option_takes_python_float_or_int():
    """Every numeric option of every command goes through the plain-decimal parsers
    (``float`` and ``int`` take ``1_0`` and full-width digits: plan, --distance-std and
    --prior did)."""
    import argparse

    from kalibrot_pin.cli import get_argument_parser

    sub = next(
        a for a in get_argument_parser()._actions if isinstance(a, argparse._SubParsersAction)
    )
    loose = [
        f"{name} {'/'.join(a.option_strings)}"
        for name, p in sub.choices.items()
        for a in p._actions
        if a.type in (float, int)
    ]
    assert loose == []


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["plan", "--robot", "ur5", "--count", "1_0"], "argument --count: invalid integer value"),
        (
            ["plan", "--robot", "ur5", "--count", "\uff11\uff10"],
            "argument --count: invalid integer",
        ),
        (["plan", "--robot", "ur5", "--count", "10", "--pool", "2_00"], "argument --pool: invalid"),
        (["calibrate", "--prior", "0.00_2,0.002"], "--prior: expected two positive numbers"),
        (["calibrate", "--prior", "\uff10.002,0.002"], "--prior: expected two positive numbers"),
        (["calibrate", "--distance-std", "1_0"], "--distance-std: expected a positive number"),
        (["calibrate", "--distance", "hole_0:hole_1=\uff10.050"], "expected A:B=DISTANCE"),
    ],
)
def test_numbers_of_plan_prior_and_distances_are_plain_ascii(tmp_path, argv, needle):
    out = tmp_path / "out.csv"
    if argv[0] == "calibrate":
        argv = [*argv[:1], "--dh", MODEL_JSON, "--data", CSV, "--result", out, *argv[1:]]
    else:
        argv = [*argv, "--out", out, "--no-collision-check"]
    code, _, err = _cli(argv)
    _assert_clean_error(code, err, needle)
    assert not out.exists()


def test_cli_reads_a_trailing_comma_file_with_one_warning(tmp_path):
    lines = [ln + "," for ln in CSV_TEXT.split("\n") if ln]
    data = tmp_path / "trailing.csv"
    data.write_text("\n".join(lines) + "\n")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["calibrate", "--dh", str(MODEL_JSON), "--data", str(data), "--result",
                     str(tmp_path / "r.json"), "--quiet"])  # fmt: skip
    assert code == 0, err.getvalue()
    warned = [ln for ln in err.getvalue().splitlines() if "trailing comma" in ln]
    assert warned == [
        f"kalibrot-pin: warning: {data}: the header and every row end with 1 empty column(s) "
        "(a trailing comma on every line); ignored"
    ]


# --------------------------------------------------------------------------- raise sites
# Builtin exceptions the package may raise, by site (file, function, exception): none is raised
# on a user's input that reaches the command line (there it would be a traceback).
BUILTIN_RAISES = {
    ("__init__.py", "__getattr__", "AttributeError"): "the module __getattr__ protocol",
    ("analysis/__init__.py", "__getattr__", "AttributeError"): "the module __getattr__ protocol",
    ("data/__init__.py", "__getattr__", "AttributeError"): "the module __getattr__ protocol",
    ("solvers/__init__.py", "__getattr__", "AttributeError"): "the module __getattr__ protocol",
    ("__main__.py", "", "SystemExit"): "python -m kalibrot_pin: the exit status",
    ("cli/_common.py", "number", "ValueError"): "argparse type: argparse makes a usage error",
    ("cli/_common.py", "integer", "ValueError"): "argparse type: argparse makes a usage error",
    ("cli/_view.py", "_serve._stop", "KeyboardInterrupt"): "SIGTERM/SIGHUP end view as Ctrl-C",
    ("model/kinematics.py", "chain_pass", "ValueError"): "internal: the shape of its `out` buffer",
    ("problem/measurements/tree_sensor.py", "TreeSensorMeasurement.predict",
     "NotImplementedError"): "internal: tree predictions go through predict_rows",
    ("urdf/fit.py", "_last_x", "AssertionError"): "internal invariant",
    ("viewer/_server.py", "start_server", "OSError"): "the CLI reports OSError as one line",
    ("viewer/_style.py", "_import_meshcat", "ImportError"): "meshcat missing: the install hint",
}  # fmt: skip


def _kalibrot_errors() -> dict[str, type]:
    import kalibrot_pin.exceptions as exc

    return {
        n: c
        for n, c in vars(exc).items()
        if isinstance(c, type) and issubclass(c, exc.KalibrotError)
    }


def _raise_sites():
    """Every ``raise`` of an exception in kalibrot_pin: (file, enclosing function or class
    names, the raised name, whether it is a call, whether it is a parameter of an enclosing
    function annotated ``type[...Error]``, the innermost function's node, the line)."""
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        yield from _visit(tree, path.relative_to(PACKAGE).as_posix(), [], set(), None)


def _visit(node, path, scope, typed, function):
    """The raise sites under ``node`` (see :func:`_raise_sites`)."""
    named = isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
    if named:
        scope = [*scope, node.name]
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
        function = node
        args = [*node.args.posonlyargs, *node.args.args, *node.args.kwonlyargs]
        typed = typed | {
            a.arg for a in args if a.annotation is not None
            and "Error" in ast.unparse(a.annotation) and "type[" in ast.unparse(a.annotation)
        }  # fmt: skip
    if isinstance(node, ast.Raise) and node.exc is not None:
        call = isinstance(node.exc, ast.Call)
        target = node.exc.func if call else node.exc
        name = target.id if isinstance(target, ast.Name) else getattr(target, "attr", "")
        yield path, ".".join(scope), name, call, name in typed, function, node.lineno
    for child in ast.iter_child_nodes(node):
        yield from _visit(child, path, scope, typed, function)


def _documented_or_abstract(function, name: str) -> bool:
    """Whether ``function`` documents raising the builtin ``name`` under ``Raises:`` (a
    library caller's misuse, e.g. a wrong argument type: the command line never passes one)
    or is an abstract method (its body: a docstring and ``raise NotImplementedError``)."""
    if function is None:
        return False
    body = [b for b in function.body if not (isinstance(b, ast.Expr)
                                            and isinstance(b.value, ast.Constant))]  # fmt: skip
    if name == "NotImplementedError" and len(body) == 1 and isinstance(body[0], ast.Raise):
        return True
    doc = ast.get_docstring(function) or ""
    raises = doc.split("Raises:", 1)[1] if "Raises:" in doc else ""
    return re.search(rf"^\s+{name}:", raises, re.M) is not None


def _definitions():
    """Per file: function name -> return annotations of its definitions there, and the
    exception classes not derived from a KalibrotError with whether the file catches them."""
    kalibrot = set(_kalibrot_errors())
    helpers: dict[str, dict[str, set[str]]] = {}
    sentinels: dict[tuple[str, str], bool] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        tree = ast.parse(path.read_text(encoding="utf-8"))
        caught = {
            getattr(h.type, "id", None) for h in ast.walk(tree) if isinstance(h, ast.ExceptHandler)
        }
        mine = helpers.setdefault(rel, {})
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                ann = ast.unparse(node.returns) if node.returns is not None else ""
                mine.setdefault(node.name, set()).add(ann.strip("'\""))
            if isinstance(node, ast.ClassDef):
                bases = {getattr(b, "id", getattr(b, "attr", "")) for b in node.bases}
                if not bases & kalibrot:
                    sentinels[(rel, node.name)] = node.name in caught
    return helpers, sentinels


def test_every_raise_in_the_package_is_a_clean_error_or_a_listed_builtin():
    """What the user sees of an error is behaviour: the command line turns a
    :class:`KalibrotError` (and an OSError) into one ``kalibrot-pin: error:`` line and lets
    anything else through as a traceback (checked below), so a raise site's *class* decides
    whether bad input ends cleanly. Every raise site of the package must raise a
    KalibrotError subclass: directly, through a helper annotated to return one (looked up in
    its own file first), or through a parameter typed ``type[...Error]``; or an internal
    sentinel caught in its own file; or a builtin at one of the sites of
    :data:`BUILTIN_RAISES`, each with its reason (a stale entry fails too), or one its
    function documents under ``Raises:`` (a library caller's misuse), or an abstract
    method's ``NotImplementedError``.

    This replaces a census that asserted at least 200 distinct message templates: it
    rewarded adding messages, not behaviour. The better check, that every raise line whose
    message is built from user input runs under some test, needs line coverage: ``coverage``
    is not in the project's environment (and is not to be installed into it), Python 3.11
    has no ``sys.monitoring``, and a ``sys.settrace`` hook over the suite would slow it
    several-fold, so this checks what is decidable per site instead.
    """
    kalibrot = set(_kalibrot_errors())
    helpers, sentinels = _definitions()
    everywhere: dict[str, set[str]] = {}
    for defs in helpers.values():
        for name, anns in defs.items():
            everywhere.setdefault(name, set()).update(anns)
    problems, used, sites = [], set(), 0
    for path, where, name, call, typed, function, line in _raise_sites():
        sites += 1
        at = f"kalibrot_pin/{path}:{line} ({where or 'module'})"
        returns = helpers[path].get(name) or everywhere.get(name)
        if name in kalibrot or typed:
            continue
        if (path, name) in sentinels:
            if not sentinels[(path, name)]:
                problems.append(f"{at}: {name} is not caught in its file")
        elif isinstance(getattr(builtins, name, None), type):
            if (path, where, name) in BUILTIN_RAISES:
                used.add((path, where, name))
            elif not _documented_or_abstract(function, name):
                problems.append(f"{at}: raises the builtin {name}")
        elif call and returns is not None:
            if not returns <= kalibrot:
                problems.append(f"{at}: helper {name} returns {sorted(returns)}")
        elif call:
            problems.append(f"{at}: cannot tell what {name}(...) raises")
        # else a caught exception raised again (`raise err`)
    assert not problems, "\n".join(problems)
    assert used == set(BUILTIN_RAISES), set(BUILTIN_RAISES) - used  # no stale entry
    assert sites > 500  # the walk sees the package (636 raise sites when written)


@pytest.mark.parametrize("name", sorted(_kalibrot_errors()))
def test_the_command_line_reports_every_package_error_as_one_line(name, monkeypatch):
    """Each KalibrotError class raised inside a command: exit 2, its message on one
    ``kalibrot-pin: error:`` line, no traceback; a builtin ValueError is not hidden (it is a
    bug, and the reason why the package raises none on user input)."""
    cls = _kalibrot_errors()[name]
    from kalibrot_pin.exceptions import FrameNotFound

    err = (
        FrameNotFound("tool0", ["base", "tool"], kind="link")
        if cls is FrameNotFound
        else cls("data.csv, row 3, column z:\n  expected a number, got 'x'")
    )
    shown = " ".join(str(err).split())

    def command(args):
        raise err

    monkeypatch.setattr("kalibrot_pin.cli._dh._cmd_dh", command)
    code, out, stderr = _cli(["dh", "--robot", "ur5"])
    if cls is InsufficientData:  # too few data for a measurement: nothing identified
        assert code == 3 and out == "", (code, out)
        assert stderr == f"kalibrot-pin: error: Nothing identified: {shown}. Nothing written.\n"
    else:
        assert code == 2 and out == "", (code, out)
        assert stderr == f"kalibrot-pin: error: {shown}\n", stderr

    def bug(args):
        raise ValueError("a bug")

    monkeypatch.setattr("kalibrot_pin.cli._dh._cmd_dh", bug)
    with pytest.raises(ValueError, match="a bug"):
        _cli(["dh", "--robot", "ur5"])


def test_fuzz_count_recorded():
    """Runs after the fuzz tests (file order): how many hostile inputs were tried."""
    if FUZZ_COUNT["cli"] == 0:
        pytest.skip("fuzz test not run in this session")
    n, ok = FUZZ_COUNT["cli"], FUZZ_COUNT["cli_ok"]
    print(f"\nCLI fuzz inputs tried: {n} ({ok} calibrated, {n - ok} clean errors)")
    assert n >= 20 and n - ok > 0


# --------------------------------------------------------------------------- outputs (issue 12)
# Every command's outputs are one transaction: never over an input, never two on one path,
# checked and reserved before the work, written all or none, and refused (not silently
# replaced) when another run or program writes the same path meanwhile.
def _assert_output_error(code, err, *needles):
    """Exit 2 and one error line (warnings of the solve may come before it)."""
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if ln.startswith("kalibrot-pin: error: ")]
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], lines[0]


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def _planar_csv(path: Path) -> Path:
    from kalibrot_pin.urdf import dh_from_urdf

    chain = dh_from_urdf(URDF, "tool")
    q = np.random.default_rng(0).uniform(-1, 1, (10, chain.model.n_joints))
    return write_measurements(path, simulate_measurements(chain.model, q))


def test_view_never_writes_its_html_over_an_input(tmp_path):
    # item 7: `view --data d.csv --html d.csv --force` replaced the CSV with HTML
    data = _planar_csv(tmp_path / "d.csv")
    cal = tmp_path / "cal.urdf"
    cal.write_bytes(URDF.read_bytes())
    before = {p: p.read_bytes() for p in (data, cal)}
    for path in (data, cal):
        code, _, err = _cli(
            ["view", "--urdf", URDF, "--tip", "tool", "--data", data, "--calibrated", cal,
             "--html", path, "--force"]
        )  # fmt: skip
        _assert_output_error(code, err, f"--html {path} is also an input file")
    assert {p: p.read_bytes() for p in (data, cal)} == before
    assert _listing(tmp_path) == ["cal.urdf", "d.csv"]


def test_simulate_refuses_two_outputs_on_one_path(tmp_path):
    # item 7: `simulate --out X --true-out X` wrote the CSV, then the true model over it
    x = tmp_path / "x.csv"
    code, _, err = _cli(
        ["simulate", "--dh", MODEL_JSON, "--samples", "5", "--out", x, "--true-out", x, "--force"]
    )
    _assert_output_error(code, err, f"--out {x} and --true-out {x} are the same path")
    assert _listing(tmp_path) == []


def test_calibrate_refuses_an_output_inside_the_report_folder(tmp_path):
    # item 7: `--out rep/scene.html --report rep` had the report overwrite the calibrated model
    rep = tmp_path / "rep"
    rep.mkdir()
    for option, name in (("--out", "scene.html"), ("--result", "index.html")):
        code, _, err = _cli(
            ["calibrate", "--dh", MODEL_JSON, "--data", CSV, option, rep / name, "--report", rep,
             "--force"]
        )  # fmt: skip
        _assert_output_error(code, err, f"{option} {rep / name} is inside --report {rep}")
    data = rep / "d.csv"
    data.write_text(CSV_TEXT)
    code, _, err = _cli(
        ["calibrate", "--dh", MODEL_JSON, "--data", data, "--report", rep, "--force"]
    )
    _assert_output_error(code, err, f"--report {rep} contains the input file {data}")
    assert _listing(tmp_path) == ["rep", "rep/d.csv"]


def _read_only(monkeypatch, folder: Path) -> None:
    """Make ``folder`` refuse new entries with EROFS (root ignores permission bits)."""
    import errno

    real_open, real_mkdir = os.open, os.mkdir

    def refuse(path):
        if os.path.abspath(path).startswith(str(folder)):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))

    def ro_open(path, flags, *a, **k):
        if flags & os.O_CREAT:
            refuse(path)
        return real_open(path, flags, *a, **k)

    def ro_mkdir(path, *a, **k):
        refuse(path)
        return real_mkdir(path, *a, **k)

    monkeypatch.setattr(os, "open", ro_open)
    monkeypatch.setattr(os, "mkdir", ro_mkdir)


def test_calibrate_checks_every_output_before_the_solve(tmp_path, monkeypatch):
    # item 8: a read-only --report or --result folder failed after cal.json (and r.json) were
    # written, and the rerun was then refused with "exists"
    import kalibrot_pin.solvers

    ro = tmp_path / "read-only"
    ro.mkdir()
    solves = []
    real = kalibrot_pin.solvers.calibrate
    monkeypatch.setattr(
        kalibrot_pin.solvers, "calibrate", lambda *a, **k: solves.append(1) or real(*a, **k)
    )
    out, res = tmp_path / "cal.json", tmp_path / "r.json"
    base = ["calibrate", "--dh", MODEL_JSON, "--data", CSV, "--out", out]
    with monkeypatch.context() as m:
        _read_only(m, ro)
        for extra, bad in ((["--result", res, "--report", ro / "rep"], "--report"),
                           (["--result", ro / "r.json"], "--result")):  # fmt: skip
            code, _, err = _cli(base + extra)
            _assert_output_error(code, err, f"{bad} {ro}", "cannot be written (Read-only file")
    assert solves == [] and _listing(tmp_path) == ["read-only"]
    code, _, err = _cli(base + ["--result", res, "--report", tmp_path / "rep"])  # no --force
    assert code == 0, err
    assert out.is_file() and res.is_file() and (tmp_path / "rep" / "index.html").is_file()


def test_a_full_disk_while_writing_the_report_leaves_no_output(tmp_path, monkeypatch):
    # item 8: cal.json and r.json stayed behind when the report could not be written
    pytest.importorskip("matplotlib")
    import errno

    import matplotlib.figure

    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    out, res, rep = tmp_path / "cal.json", tmp_path / "r.json", tmp_path / "rep"
    argv = ["calibrate", "--dh", MODEL_JSON, "--data", CSV, "--out", out, "--result", res,
            "--report", rep]  # fmt: skip
    with monkeypatch.context() as m:
        m.setattr(matplotlib.figure.Figure, "savefig", full)
        code, _, err = _cli(argv)
    _assert_output_error(code, err, f"--report {rep}: cannot be written (No space left on device)")
    assert _listing(tmp_path) == []  # no output, no temporary
    code, _, err = _cli(argv)  # the rerun is not refused with "exists"
    assert code == 0, err
    assert out.is_file() and res.is_file() and (rep / "index.html").is_file()


_SLOW_COMMIT = """
import os, sys, time
from kalibrot_pin.cli import main
from kalibrot_pin.solvers import SolverOptions

def slow(*a, **k):  # the run is killed while it puts its output in place
    print("writing", flush=True)
    time.sleep(600)

os.replace = slow
sys.exit(main(sys.argv[1:]))
"""


def test_simulate_killed_while_writing_leaves_nothing_behind_after_the_rerun(tmp_path):
    # item 8: a SIGKILL left a 128 MB .sim.csv.*.tmp for ever
    import signal
    import subprocess
    import sys

    out = tmp_path / "sim.csv"
    argv = ["simulate", "--dh", str(MODEL_JSON), "--samples", "3000", "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_COMMIT, *argv], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "writing"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert len(os.listdir(tmp_path)) >= 1  # the killed run's temporary
    code, _, err = _cli(argv)  # no --force needed
    assert code == 0, err
    assert sorted(os.listdir(tmp_path)) == ["sim.csv"]
    assert read_measurements(out).n_samples == 3000


def test_a_file_created_at_the_out_path_during_the_run_is_not_replaced(tmp_path, monkeypatch):
    # item 9: outputs were checked at the start and written with force at the end
    import kalibrot_pin.solvers

    out, res = tmp_path / "cal.json", tmp_path / "r.json"
    real = kalibrot_pin.solvers.calibrate

    def meddle(*a, **k):
        out.write_text("the user's own model")  # another program writes the path meanwhile
        return real(*a, **k)

    monkeypatch.setattr(kalibrot_pin.solvers, "calibrate", meddle)
    code, _, err = _cli(
        ["calibrate", "--dh", MODEL_JSON, "--data", CSV, "--out", out, "--result", res]
    )
    _assert_output_error(
        code, err, f"--out {out} was created or changed by another program during the run"
    )
    assert out.read_text() == "the user's own model"
    assert _listing(tmp_path) == ["cal.json"]


def test_a_second_calibration_on_the_same_paths_is_refused(tmp_path, monkeypatch):
    # item 9: two calibrations writing the same paths both ended with exit 0
    pytest.importorskip("matplotlib")
    import kalibrot_pin.solvers

    out, res, rep = tmp_path / "cal.json", tmp_path / "r.json", tmp_path / "rep"
    argv = ["calibrate", "--dh", MODEL_JSON, "--data", CSV, "--out", out, "--result", res,
            "--report", rep]  # fmt: skip
    real = kalibrot_pin.solvers.calibrate
    second: dict[str, tuple[int, str, str]] = {}

    def while_solving(*a, **k):
        if "started" not in second:
            second["started"] = (0, "", "")
            second["run"] = _cli(argv)  # started while the first run solves
        return real(*a, **k)

    monkeypatch.setattr(kalibrot_pin.solvers, "calibrate", while_solving)
    code, _, err = _cli(argv)
    assert code == 0, err
    code2, _, err2 = second["run"]
    _assert_output_error(code2, err2, "is being written by another kalibrot-pin run")
    assert json.loads(res.read_text())["format"] == "kalibrot-pin/result@1"
    assert sorted(os.listdir(tmp_path)) == ["cal.json", "r.json", "rep"]


def test_write_report_never_overwrites_the_users_own_files(tmp_path):
    # item 10: write_report(dir, force=False) replaced convergence.png and scene.html in a
    # folder without index.html
    pytest.importorskip("matplotlib")
    pytest.importorskip("meshcat")
    from kalibrot_pin.report import write_report
    from kalibrot_pin.solvers import SolverOptions, calibrate

    data = _dataset(20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(MODEL, data, options=SolverOptions(max_iter=5))
    mine = tmp_path / "my plots"
    mine.mkdir()
    (mine / "convergence.png").write_bytes(b"my own figure")
    (mine / "scene.html").write_text("my own scene")
    before = {p.name: p.read_bytes() for p in mine.iterdir()}
    with pytest.raises(OutputError, match=r"my plots exists; pass force=True to replace it"):
        write_report(mine, res, data)
    with pytest.raises(OutputError, match=r"holds files that kalibrot-pin did not write"):
        write_report(mine, res, data, force=True)
    assert {p.name: p.read_bytes() for p in mine.iterdir()} == before
    code, _, err = _cli(
        ["calibrate", "--dh", MODEL_JSON, "--data", CSV, "--report", mine, "--force"]
    )
    _assert_output_error(code, err, f"--report {mine} holds files that kalibrot-pin did not")
    assert {p.name: p.read_bytes() for p in mine.iterdir()} == before
    # a report of its own: force replaces the report's files and keeps the user's
    rep = tmp_path / "rep"
    first = write_report(rep, res, data, scene=False)
    assert first.index == rep / "index.html" and first.index.is_file()
    (rep / "notes.txt").write_text("my notes")
    write_report(rep, res, data, scene=True, force=True)
    assert (rep / "notes.txt").read_text() == "my notes" and (rep / "scene.html").is_file()

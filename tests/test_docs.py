"""The documentation stays true: generated pages are up to date, every public name is
documented, every CLI error message is explained, and links between pages resolve."""

from __future__ import annotations

import ast
import importlib.util
import inspect
import re
import sys
from pathlib import Path
from types import ModuleType

import pytest

from kalibrot_pin import cli, exceptions

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def load_script(name: str) -> ModuleType:
    path = DOCS / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_docs_{name}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name, page", [("gen_cli", "cli.md"), ("gen_api", "api.md")])
def test_generated_page_is_up_to_date(name: str, page: str) -> None:
    text = load_script(name).render()
    committed = (DOCS / page).read_text(encoding="utf-8")
    if committed != text:
        import difflib

        diff = "".join(
            list(difflib.unified_diff(committed.splitlines(True), text.splitlines(True)))[:40]
        )
        raise AssertionError(f"docs/{page} is stale: run python docs/scripts/{name}.py\n{diff}")


def test_cli_page_lists_every_option() -> None:
    page = (DOCS / "cli.md").read_text(encoding="utf-8")
    parser = cli.get_argument_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    commands = list(sub.choices.items())
    for name, p in commands:  # grows while iterated: the subcommands' own (datasets check)
        assert f"## {name}\n" in page
        for action in p._actions:
            if action.__class__.__name__ == "_SubParsersAction":
                commands += [(f"{name} {job}", jp) for job, jp in action.choices.items()]
            for flag in action.option_strings:
                if flag not in ("-h", "--help"):
                    assert f"`{flag}`" in page, f"{name} {flag}"


ARRAY_HINT = re.compile(r"ArrayLike|NDArray|FloatArray|BoolArray")
SHAPE_WORDS = re.compile(r"shape|\(\s*\w+\s*,|\(4,\s*4\)|\[(?:m|rad)\b|metres|radians")


# public names whose docstrings still lack shapes/units (reported to their owners)
KNOWN_GAPS: set[str] = set()  # public names whose docstrings still lack shapes or units


def public_objects() -> list[tuple[str, object]]:
    """Every public callable and class of every documented subpackage."""
    import importlib

    out = []
    for sub in load_script("gen_api").SUBPACKAGES:
        module = importlib.import_module(f"kalibrot_pin.{sub}")
        for n in getattr(module, "__all__", ()):
            obj = getattr(module, n)
            if callable(obj) or inspect.isclass(obj):
                out.append((f"{sub}.{n}", obj))
    return out


@pytest.mark.parametrize(
    "name, obj", public_objects(), ids=lambda v: v if isinstance(v, str) else ""
)
def test_public_name_is_documented(name: str, obj: object) -> None:
    if name in KNOWN_GAPS:
        pytest.xfail(f"{name}: docstring does not state shapes/units yet (reported)")
    doc = inspect.getdoc(obj) or ""
    assert len(doc) >= 20, f"{name} needs a docstring"
    try:
        sig = inspect.signature(obj)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return
    takes_arrays = any(ARRAY_HINT.search(str(p.annotation)) for p in sig.parameters.values())
    if takes_arrays:
        assert SHAPE_WORDS.search(doc), f"{name} takes arrays: say their shapes and units"


def cli_message_templates() -> list[str]:
    """Static text of every ``raise <KalibrotError subclass>(...)`` message in kalibrot_pin/cli/."""
    error_names = {
        n
        for n, v in vars(exceptions).items()
        if inspect.isclass(v) and issubclass(v, exceptions.KalibrotError)
    }
    paths = sorted((ROOT / "kalibrot_pin" / "cli").glob("*.py"))
    assert paths, "kalibrot_pin/cli/ holds no modules"
    nodes = [
        node for path in paths for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
    ]
    out = []
    for node in nodes:
        if not (isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call)):
            continue
        func = node.exc.func
        if not (isinstance(func, ast.Name) and func.id in error_names and node.exc.args):
            continue
        arg = node.exc.args[0]
        if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
            out.append(arg.value)
        elif isinstance(arg, ast.JoinedStr):
            out.append(
                "".join(v.value if isinstance(v, ast.Constant) else "\0" for v in arg.values)
            )
    return out


def test_cli_scan_finds_messages() -> None:
    templates = cli_message_templates()
    assert len(templates) >= 15
    assert any("nothing to write" in t for t in templates)


@pytest.mark.parametrize("template", cli_message_templates())
def test_every_cli_message_is_in_troubleshooting(template: str) -> None:
    page = (DOCS / "troubleshooting.md").read_text(encoding="utf-8")
    for fragment in template.split("\0"):
        fragment = fragment.strip(" '\"")
        if len(fragment) >= 4:
            assert fragment in page, f"troubleshooting.md lacks {fragment!r} (from {template!r})"


BAD_INPUTS = [
    (["calibrate", "--robot", "ur5", "--data", "missing.csv", "--out", "o.urdf"], "file not found"),
    (["calibrate", "--robot", "ur5", "--data", "{csv}"], "nothing to write"),
    (["calibrate", "--robot", "nosuch", "--data", "{csv}", "--out", "o.urdf"], "unknown robot"),
    (["calibrate", "--robot", "ur5", "--data", "{csv}", "--out", "{csv}"], "is also an input file"),
    (
        ["calibrate", "--robot", "ur5", "--data", "{bad}", "--out", "o.urdf"],
        "no measurement columns",
    ),
    (["calibrate", "--robot", "ur5", "--data", "{nan}", "--out", "o.urdf"], "is not finite"),
    (
        ["calibrate", "--robot", "ur5", "--data", "{csv}", "--out", "o.urdf", "--estimate", "foo"],
        "--estimate: unknown parameter",
    ),
    (["calibrate", "--robot", "ur5", "--data", "{csv}", "--out", "nodir/o.urdf"], "does not exist"),
    (["simulate", "--robot", "ur5", "--out", "s.csv", "--frame", "1,2"], "comma-separated numbers"),
    (
        ["plan", "--robot", "ur5", "--count", "4", "--pool", "300", "--out", "p.csv"],
        "plan at least",
    ),
]


@pytest.mark.parametrize("argv, phrase", BAD_INPUTS, ids=lambda v: v if isinstance(v, str) else "")
def test_cli_bad_input_message_is_explained(
    argv: list[str],
    phrase: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    joints = "shoulder_pan_joint,shoulder_lift_joint,elbow_joint,wrist_1_joint,wrist_2_joint,wrist_3_joint"
    (tmp_path / "ok.csv").write_text(f"{joints},x,y,z\n" + "0.1,0.2,0.3,0.4,0.5,0.6,1,2,3\n" * 3)
    (tmp_path / "bad.csv").write_text("q1,q2\n1,2\n")
    (tmp_path / "nan.csv").write_text(f"{joints},x,y,z\n0,0,0,0,0,nan,1,2,3\n")
    monkeypatch.chdir(tmp_path)
    args = [a.format(csv="ok.csv", bad="bad.csv", nan="nan.csv") for a in argv]
    before = sorted(p.name for p in tmp_path.iterdir())
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("kalibrot-pin: error: ")
    assert phrase in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written
    page = (DOCS / "troubleshooting.md").read_text(encoding="utf-8")
    assert phrase in page


LINK = re.compile(r"\]\(([^)#\s]+\.md)(?:#[^)]*)?\)")


@pytest.mark.parametrize("page", sorted(DOCS.glob("*.md")), ids=lambda p: p.name)
def test_links_between_pages_resolve(page: Path) -> None:
    # README-sections.md is written for README.md at the repository root
    base = ROOT if page.name == "README-sections.md" else page.parent
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        if "://" in target:
            continue
        assert (base / target).resolve().is_file(), f"{page.name} links to missing {target}"


def test_internals_names_every_module() -> None:
    # docs/internals.md is the module map: every module of kalibrot_pin/ is named there,
    # root modules in the first column, the others in the row of their package (`pkg/`)
    page = (DOCS / "internals.md").read_text(encoding="utf-8")
    rows = {}
    for line in page.splitlines():
        if line.startswith("| `"):
            cells = line.split("|")
            for name in re.findall(r"`([^`]+)`", cells[1]):
                rows[name] = cells[3] if len(cells) > 3 else ""
    pkg = ROOT / "kalibrot_pin"
    # a measurement type is documented by its module and the registry (the row says "one
    # module per registered type"): adding one does not edit this page
    from kalibrot_pin.problem.measurements import measurement_types

    typed = {c.__module__.rsplit(".", 1)[-1] + ".py" for c in measurement_types()}
    missing = []
    for path in sorted(pkg.rglob("*.py")):
        rel = path.relative_to(pkg)
        if len(rel.parts) == 1:
            if rel.name not in rows:
                missing.append(str(rel))
            continue
        row = rows.get(rel.parent.as_posix() + "/")
        if rel.parent.as_posix() == "problem/measurements" and path.name in typed:
            continue
        if row is None or (path.stem != "__init__" and f"`{path.name}`" not in row):
            missing.append(str(rel))
    assert not missing, f"docs/internals.md does not name: {missing}"
    stale = [
        name
        for row in rows.values()
        for name in re.findall(r"`([a-z_]+\.py)`", row)
        if not any(pkg.rglob(name))
    ]
    assert not stale, f"docs/internals.md names modules that do not exist: {stale}"

"""The house (docs/internals.md): floors, one import path per name, no private name across
subpackages, no import circles, a small root."""

from __future__ import annotations

import importlib
import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "kalibrot_pin"


def _stats_module():
    path = ROOT / "docs" / "scripts" / "layout_stats.py"
    spec = importlib.util.spec_from_file_location("_layout_stats", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


layout = _stats_module()


def _floors() -> dict[str, int]:
    """Unit (``problem``, ``exceptions``, ``__init__``...) -> floor, from the page's tables."""
    out: dict[str, int] = {}
    floor = None
    for line in (ROOT / "docs" / "internals.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"## (\d)\.", line)
        if m:
            floor = int(m.group(1))
        elif line.startswith("| `") and floor is not None:
            first = line.split("|")[1]
            for name in re.findall(r"`([^`]+)`", first):
                out[name.split("/")[0].removesuffix(".py")] = floor
    return out


def _floor_of(module: str, floors: dict[str, int]) -> int:
    parts = module.split(".")[1:]
    return floors[parts[0] if parts else "__init__"]


def test_every_module_has_a_floor_and_imports_downwards() -> None:
    floors = _floors()
    modules = layout.load(PKG)
    violations = []
    for mod in modules.values():
        mine = _floor_of(mod.name, floors)
        for module, name, line in mod.imports:
            tgt = layout.target(module, name, modules)
            theirs = _floor_of(tgt, floors)
            if theirs > mine:
                violations.append(
                    f"{mod.name} (floor {mine}) imports {tgt} (floor {theirs}), line {line}"
                )
    assert not violations, "\n".join(violations)


def test_a_planted_upward_import_is_caught(tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "kalibrot_pin"
    shutil.copytree(PKG, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "model" / "dh.py").write_text(
        (copy / "model" / "dh.py").read_text() + "\nfrom kalibrot_pin.report import _html\n"
    )
    modules = layout.load(copy)
    floors = _floors()
    ups = [
        (m.name, t)
        for m in modules.values()
        for module, name, _ in m.imports
        if _floor_of((t := layout.target(module, name, modules)), floors)
        > _floor_of(m.name, floors)
    ]
    assert ("kalibrot_pin.model.dh", "kalibrot_pin.report._html") in ups
    assert any("kalibrot_pin.model.dh" in s for s in layout.private_cross_imports(modules))


def test_the_core_never_imports_pictures_or_the_command_line() -> None:
    floors = _floors()
    assert {floors[k] for k in ("plots", "viewer", "report")} == {6}
    assert floors["cli"] == 7
    core = ("geometry", "model", "urdf", "data", "problem", "analysis", "solvers", "results")
    assert max(floors[k] for k in core) <= 5


def test_every_package_has_a_floor() -> None:
    floors = _floors()
    entries = layout.root_entries(PKG)
    missing = [e for e in entries if e.removesuffix(".py") not in floors]
    assert not missing, f"docs/internals.md gives no floor to {missing}"


def test_no_import_circle_even_through_type_only_imports() -> None:
    # issue 21: results <-> analysis (weighting's CalibrationResult), assembly <-> problem,
    # layout <-> state were circles through `if TYPE_CHECKING:` imports
    assert layout.circles(layout.load(PKG, type_only=True)) == []


def test_layout_counts() -> None:
    stats = layout.stats(PKG)
    assert len(stats["root entries"]) <= 17, stats["root entries"]  # 17: fleet/ (issue 24)
    for key in ("private cross-imports", "duplicate import paths", "circles"):
        assert stats[key] == [], f"{key}: {stats[key]}"


def test_the_counts_count(tmp_path: Path) -> None:
    """Each count sees a planted offender."""
    pkg = tmp_path / "kalibrot_pin"
    (pkg / "a").mkdir(parents=True)
    (pkg / "b").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a" / "__init__.py").write_text('from kalibrot_pin.a.x import f\n__all__ = ["f"]\n')
    (pkg / "a" / "x.py").write_text("from kalibrot_pin.b.y import g\ndef f(): pass\n_h = 1\n")
    (pkg / "b" / "__init__.py").write_text('from kalibrot_pin.a.x import f\n__all__ = ["f"]\n')
    (pkg / "b" / "y.py").write_text("def g():\n    from kalibrot_pin.a.x import _h\n")
    stats = layout.stats(pkg)
    assert stats["private cross-imports"] == ["kalibrot_pin.b.y:2 -> kalibrot_pin.a.x._h"]
    assert stats["duplicate import paths"] == ["f: kalibrot_pin.a, kalibrot_pin.b"]
    assert stats["circles"] == [["kalibrot_pin.a.x", "kalibrot_pin.b.y"]]


PACKAGES = sorted(p.name for p in PKG.iterdir() if (p / "__init__.py").is_file())


@pytest.mark.parametrize("package", PACKAGES)
def test_a_package_exports_only_its_own_names(package: str) -> None:
    mod = importlib.import_module(f"kalibrot_pin.{package}")
    for name in mod.__all__:
        value = getattr(mod, name)
        home = getattr(value, "__module__", None)
        if home is not None and (callable(value) or isinstance(value, type)):
            assert home.startswith(f"kalibrot_pin.{package}"), (
                f"{package} re-exports {name} of {home}"
            )


# the viewer's server is a child process that reports its URLs to its parent on stdout
_PRINTS_ALLOWED = {"cli", "viewer/_server.py"}


def test_only_the_command_line_prints() -> None:
    """The library logs or returns; only ``kalibrot_pin.cli`` prints (the solver's verbose
    table printed from the library before)."""
    import ast

    printing = []
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG).as_posix()
        if rel.split("/")[0] in _PRINTS_ALLOWED or rel in _PRINTS_ALLOWED:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id == "print"
            ):
                printing.append(f"{rel}:{node.lineno}")
    assert printing == []

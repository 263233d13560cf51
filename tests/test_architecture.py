"""The house's floors (docs/internals.md): a module imports only from its floor or below."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "kalibrot_pin"


def _floors() -> dict[str, int]:
    """Module key (``dh``, ``dataset``, ``solvers/_lm``...) -> floor, from the page's tables."""
    out: dict[str, int] = {}
    floor = None
    for line in (ROOT / "docs" / "internals.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"## (\d)\.", line)
        if m:
            floor = int(m.group(1))
        elif line.startswith("| `") and floor is not None:
            for name in re.findall(r"`([^`]+)`", line.split("|")[1]):
                out[name.rstrip("/").removesuffix(".py")] = floor
    return out


def _floor(module: str, floors: dict[str, int]) -> int:
    parts = module.split(".")[1:]
    if not parts:
        return floors["__init__"]
    if parts[0] == "solvers":
        return floors["solvers/" + (parts[1] if len(parts) > 1 else "__init__")]
    return floors[parts[0]]


def _runtime_imports(tree: ast.Module) -> list[tuple[str, int]]:
    """``kalibrot_pin`` modules imported at run time (``if TYPE_CHECKING:`` blocks skipped)."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for n in ast.walk(node))
    out = []
    for node in ast.walk(tree):
        if id(node) in skip or not isinstance(node, ast.ImportFrom) or not node.module:
            continue
        if node.module == "kalibrot_pin":
            out += [(f"kalibrot_pin.{a.name}", node.lineno) for a in node.names]
        elif node.module.startswith("kalibrot_pin."):
            out.append((node.module, node.lineno))
    return out


def test_every_module_has_a_floor_and_imports_downwards() -> None:
    floors = _floors()
    violations = []
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        me = ".".join(rel.parts).removesuffix(".__init__")
        mine = _floor(me, floors)
        for target, line in _runtime_imports(ast.parse(path.read_text(encoding="utf-8"))):
            theirs = _floor(target, floors)
            if theirs > mine:
                violations.append(
                    f"{me} (floor {mine}) imports {target} (floor {theirs}), line {line}"
                )
    assert not violations, "\n".join(violations)


def test_the_core_never_imports_pictures_or_the_command_line() -> None:
    floors = _floors()
    assert {floors[k] for k in ("plots", "viewer", "report")} == {5}
    assert {floors[k] for k in ("cli", "demo")} == {6}
    assert max(floors[k] for k in ("dh", "kinematics", "problem", "solvers/_lm", "result")) <= 4

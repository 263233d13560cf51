"""Count what the package layout should not have.

A crowded root, private names used across subpackages, names importable from two places,
and import circles.

``python docs/scripts/layout_stats.py [PACKAGE_DIR]`` prints the four counts (and the
offenders with ``--list``) for a source tree, e.g. an old checkout, so that a layout can be
compared before and after; ``tests/test_architecture.py`` asserts them on this tree.

Definitions:

* **root entries**: files and folders directly in the package (``__pycache__`` and
  ``py.typed`` not counted);
* **unit** of a module: its top-level subpackage (``problem`` for
  ``kalibrot_pin.problem.blocks.pose``), or the module itself for a module at the root;
* **private cross-imports**: ``from kalibrot_pin.X import name`` statements (one count per
  imported name) where the importing and the imported module are in different units and
  ``name`` or a component of ``X`` starts with ``_`` (dunders excepted);
* **duplicate import paths**: public names listed in the ``__all__`` of more than one
  place, where a module and the packages above it in the same unit count as one place; the
  top-level facade ``kalibrot_pin/__init__.py`` (the short public API) is not counted;
* **circles**: strongly connected components of more than one module in the graph of
  run-time imports (imports under ``if TYPE_CHECKING:`` are not run-time imports; imports
  inside functions are).
"""

from __future__ import annotations

import argparse
import ast
import sys
from dataclasses import dataclass, field
from pathlib import Path

ROOT_PACKAGE = "kalibrot_pin"


@dataclass
class Module:
    """One module of the tree: its dotted name, AST and whether it is a package."""

    name: str
    tree: ast.Module
    is_package: bool
    imports: list[tuple[str, str, int]] = field(default_factory=list)  # (module, name, line)


def _private(part: str) -> bool:
    return part.startswith("_") and not (part.startswith("__") and part.endswith("__"))


def load(package_dir: Path, type_only: bool = False) -> dict[str, Module]:
    """Every module of the package below ``package_dir``, with its run-time imports.

    ``type_only``: also the imports under ``if TYPE_CHECKING:`` (for type annotations).
    """
    out: dict[str, Module] = {}
    for path in sorted(package_dir.rglob("*.py")):
        rel = path.relative_to(package_dir.parent).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        tree = ast.parse(path.read_text(encoding="utf-8"))
        mod = Module(".".join(parts), tree, is_pkg)
        skip: set[int] = set()
        for node in ast.walk(tree):
            if (
                not type_only
                and isinstance(node, ast.If)
                and "TYPE_CHECKING" in ast.unparse(node.test)
            ):
                skip.update(id(n) for n in ast.walk(node))
        for node in ast.walk(tree):
            if id(node) in skip or not isinstance(node, ast.ImportFrom) or node.level:
                continue
            if node.module and (
                node.module == ROOT_PACKAGE or node.module.startswith(ROOT_PACKAGE + ".")
            ):
                for alias in node.names:
                    mod.imports.append((node.module, alias.name, node.lineno))
        out[mod.name] = mod
    return out


def unit(name: str, modules: dict[str, Module]) -> str:
    """The unit of a dotted module name (see the module docstring)."""
    parts = name.split(".")
    if len(parts) == 1:
        return name
    top = ".".join(parts[:2])
    if top in modules and modules[top].is_package:
        return top
    return top


def target(module: str, name: str, modules: dict[str, Module]) -> str:
    """The module an imported ``name`` comes from (a submodule when ``name`` is one)."""
    sub = f"{module}.{name}"
    return sub if sub in modules else module


def root_entries(package_dir: Path) -> list[str]:
    """Files and folders directly in the package."""
    return sorted(
        p.name for p in package_dir.iterdir() if p.name not in ("__pycache__", "py.typed")
    )


def private_cross_imports(modules: dict[str, Module]) -> list[str]:
    """``importer:line -> module.name`` for each private name used across units."""
    out = []
    for mod in modules.values():
        for module, name, line in mod.imports:
            tgt = target(module, name, modules)
            if unit(tgt, modules) == unit(mod.name, modules):
                continue
            parts = module.split(".")[1:] + [name]
            if any(_private(p) for p in parts):
                out.append(f"{mod.name}:{line} -> {module}.{name}")
    return out


def _all(mod: Module) -> list[str]:
    for node in mod.tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
        ):
            if isinstance(node.value, (ast.List, ast.Tuple)):
                return [e.value for e in node.value.elts if isinstance(e, ast.Constant)]
    return []


def duplicate_import_paths(modules: dict[str, Module]) -> list[str]:
    """``name: place, place`` for each public name exported from more than one place."""
    places: dict[str, set[str]] = {}
    for mod in modules.values():
        if mod.name == ROOT_PACKAGE:
            continue
        for name in _all(mod):
            if _private(name):
                continue
            places.setdefault(name, set()).add(mod.name)
    out = []
    for name, where in sorted(places.items()):
        # a module and the packages above it within its unit are one place
        groups: list[set[str]] = []
        for w in sorted(where, key=len):
            for g in groups:
                if any(w.startswith(o + ".") for o in g) and unit(w, modules) == unit(
                    next(iter(g)), modules
                ):
                    g.add(w)
                    break
            else:
                groups.append({w})
        if len(groups) > 1:
            out.append(f"{name}: {', '.join(sorted(where))}")
    return out


def circles(modules: dict[str, Module]) -> list[list[str]]:
    """Strongly connected components (> 1 module) of the run-time import graph (Tarjan)."""
    graph = {
        m.name: sorted(
            {t for module, name, _ in m.imports if (t := target(module, name, modules)) in modules}
            - {m.name}
        )
        for m in modules.values()
    }
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(10_000)

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return comps


def stats(package_dir: Path) -> dict[str, list]:
    """The four lists for the package at ``package_dir``."""
    modules = load(package_dir)
    return {
        "root entries": root_entries(package_dir),
        "private cross-imports": private_cross_imports(modules),
        "duplicate import paths": duplicate_import_paths(modules),
        "circles": circles(modules),
    }


def main(argv: list[str] | None = None) -> int:
    """Print the counts (and, with ``--list``, what they count)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    default = Path(__file__).resolve().parents[2] / ROOT_PACKAGE
    parser.add_argument("package", nargs="?", type=Path, default=default)
    parser.add_argument("--list", action="store_true", help="list the offenders")
    args = parser.parse_args(argv)
    for key, items in stats(args.package).items():
        print(f"{key}: {len(items)}")
        if args.list:
            for item in items:
                print(f"    {item}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

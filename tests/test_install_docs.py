"""The install instructions of the docs are the ones that work.

kalibrot-pin is not published on a package index: every page installs it from the repository
folder, and every page that names the Python versions says what pyproject.toml requires.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PAGES += sorted((ROOT / "examples").glob("*.md")) + sorted((ROOT / "benchmarks").glob("*.md"))


def _requires_python() -> str:
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")  # no tomllib on 3.10
    m = re.search(r'^requires-python\s*=\s*"([^"]+)"', text, re.M)
    assert m, "pyproject.toml has no requires-python"
    return m.group(1)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_page_installs_the_unpublished_name(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    bad = re.findall(r"pip install\s+(?:-U\s+|--upgrade\s+)?[\"']?kalibrot[-_]pin\b[^\n]*", text)
    assert not bad, f"{page.name}: {bad} (not on a package index: `pip install -e .`)"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_python_versions_match_pyproject(page: Path) -> None:
    minimum = re.fullmatch(r">=\s*(3\.\d+)", _requires_python())
    assert minimum, _requires_python()
    text = page.read_text(encoding="utf-8")
    for m in re.finditer(r"Python\s*(>=|≥)?\s*(3\.\d+)(\s*[-–]\s*3\.\d+)?", text):
        assert m.group(1) and not m.group(3) and m.group(2) == minimum.group(1), (
            f"{page.name}: {m.group(0)!r}, pyproject.toml requires-python {_requires_python()!r}"
        )

"""Shared entry point of the page generators: write a page, or check it is up to date."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path


def write_or_check(page: Path, render: Callable[[], str], argv: list[str] | None = None) -> int:
    """Write ``render()`` to ``page``; with ``--check`` exit 1 when the page is out of date."""
    args = sys.argv[1:] if argv is None else argv
    text = render()
    if "--check" in args:
        return 0 if page.is_file() and page.read_text(encoding="utf-8") == text else 1
    page.write_text(text, encoding="utf-8")
    print(f"wrote {page}")
    return 0

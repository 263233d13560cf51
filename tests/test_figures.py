"""The figures the README and the docs quote agree with fresh runs (docs/scripts/figures.py)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _figures():
    spec = importlib.util.spec_from_file_location(
        "kalibrot_figures", ROOT / "docs" / "scripts" / "figures.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["kalibrot_figures"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


F = _figures()


@pytest.fixture(scope="module")
def fresh():
    """Every run the pages quote, once."""
    figures, runs = F.quoted()
    F.run_all(F.needed_runs(figures, runs))
    return F


def test_every_quoted_figure_and_console_block_agrees_with_a_fresh_run(fresh):
    figures, runs = fresh.quoted()
    assert len(figures) >= 50 and len(runs) >= 7  # the pages still quote them
    assert fresh.page_problems(write=False) == []


def test_a_changed_figure_is_caught(fresh):
    text = (ROOT / "docs" / "figaroh.md").read_text(encoding="utf-8")
    assert "4.021<!--fig:ur10e.default.kfold-->" in text
    _, problems = fresh._figure_problems(
        "figaroh.md", text.replace("4.021<!--fig", "4.031<!--fig", 1)
    )
    assert problems == ["figaroh.md: ur10e.default.kfold quoted 4.031, a fresh run gives 4.021"]
    rewritten, _ = fresh._figure_problems(
        "figaroh.md", text.replace("4.021<!--fig", "4.031<!--fig", 1)
    )
    assert rewritten == text  # the regenerating mode writes the fresh figure back
    _, wrong_word = fresh._figure_problems("x", "`geometry`<!--fig:ur10e.default.chosen-->")
    assert wrong_word and "offsets" in wrong_word[0]


def test_a_changed_console_line_is_caught(fresh):
    text = (ROOT / "docs" / "trees.md").read_text(encoding="utf-8")
    line = "    geometry, positions only           11.36 mm  <- chosen"
    assert line in text
    _, problems = fresh._block_problems(
        "trees.md", text.replace(line, line.replace("11.36", "11.46"))
    )
    assert len(problems) == 1 and "11.46" in problems[0] and "11.36" in problems[0]
    _, gone = fresh._block_problems(
        "trees.md", text.replace(line, "    a line no run prints 1.0 mm")
    )
    assert len(gone) == 1 and "no longer printed" in gone[0]


@pytest.mark.parametrize(
    "quoted, fresh, agrees",
    [
        ("4.021", 4.0205, True),  # rounds to the quoted digits
        ("4.021", 4.0249, True),  # within 0.1 % of the run (another BLAS)
        ("4.021", 4.0275, False),
        ("30", 30.4, True),
        ("30", 31, False),
        ("0.0822", 0.08216, True),
    ],
)
def test_tolerance_is_half_a_last_digit_plus_a_tenth_of_a_percent(quoted, fresh, agrees):
    assert F._agrees(quoted, fresh) is agrees

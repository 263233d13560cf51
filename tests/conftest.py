"""Shared fixtures (small robots), the test data folders, and the "not checked" summary line.

Measured data whose licence allows it are in ``tests/data/`` (FIGAROH-plus, Apache-2.0; MUKCa,
MIT). Kalibrot's own test files carry no licence and are not shipped: tests marked
``@pytest.mark.kalibrot_data("what they check")`` read them from ``$KALIBROT_DATA`` or
``../shared/datasets/kalibrot`` beside the repository, and are skipped without them; the end of
the run then says in one line what was not checked.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hypothesis import settings  # noqa: E402

from kalibrot_pin.model import DHModel  # noqa: E402

# CI runs the property tests with a fixed seed (reproducible failures, no flaky runs);
# locally every run explores new examples. `HYPOTHESIS_PROFILE=dev pytest` forces that in CI.
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("dev", print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))

DATA = Path(__file__).resolve().parent / "data"
FIGAROH = DATA / "figaroh-plus"
MUKCA = DATA / "mukca"
KALIBROT = Path(
    os.environ.get("KALIBROT_DATA")
    or Path(__file__).resolve().parents[2] / "shared" / "datasets" / "kalibrot"
)
KALIBROT_SHOWN = os.environ.get("KALIBROT_DATA") or "../shared/datasets/kalibrot"
_NOT_CHECKED: dict[str, int] = {}  # what a kalibrot_data test checks -> tests skipped


@pytest.fixture
def planar_2r() -> DHModel:
    return DHModel([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.5, 0.0]], "rr", name="planar2r")


@pytest.fixture
def stanford() -> DHModel:
    p = np.pi / 2
    return DHModel(
        [
            [1, -p, 0, -p],
            [1.5, np.pi, 0, -p],
            [0, 0, 0, 0],
            [0.5, -p, 0, p],
            [0, -p, 0, -p],
            [0.1, 0, 0, 0],
        ],
        "rrprrr",
        name="stanford",
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "kalibrot_data(what): needs Kalibrot's own test files (not redistributable); `what` "
        "names the claim left unchecked without them",
    )


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    mark = item.get_closest_marker("kalibrot_data")
    if mark is None or KALIBROT.is_dir():
        return
    what = str(mark.args[0]) if mark.args else "Kalibrot's files"
    _NOT_CHECKED[what] = _NOT_CHECKED.get(what, 0) + 1
    pytest.skip(f"Kalibrot's data files are not at {KALIBROT_SHOWN} (set KALIBROT_DATA)")


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if not _NOT_CHECKED:
        return
    n = sum(_NOT_CHECKED.values())
    claims = "; ".join(f"{what} ({k})" for what, k in _NOT_CHECKED.items())
    terminalreporter.write_line(
        f"not checked: {n} test{'s' if n != 1 else ''} need Kalibrot's own data files "
        f"({KALIBROT_SHOWN}, not redistributable; set KALIBROT_DATA): {claims}",
        yellow=True,
        bold=True,
    )

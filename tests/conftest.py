"""Shared fixtures: small robots used across the test modules."""

from __future__ import annotations

import os
import sys
from pathlib import Path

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

SHARED = Path(__file__).resolve().parents[2] / "shared"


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


@pytest.fixture
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip("../shared is not beside the repository")
    return SHARED

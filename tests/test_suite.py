"""The suite itself: a test that hangs fails fast (pytest-timeout), it does not hold the run."""

from __future__ import annotations

import subprocess
import sys

import pytest

CI_LIMIT_S = 15 * 60


def test_every_test_has_a_time_limit(request: pytest.FixtureRequest) -> None:
    assert request.config.pluginmanager.hasplugin("timeout"), "pytest-timeout is not installed"
    limit = float(request.config.getini("timeout"))
    # generous (the slowest test takes about 1 minute on a loaded 2-core machine), and well
    # under CI's limit
    assert 120 <= limit <= CI_LIMIT_S / 3
    assert request.config.getini("timeout_method") == "signal"  # the run goes on after it


def test_a_spinning_test_is_stopped_and_the_run_goes_on(tmp_path) -> None:
    (tmp_path / "test_planted.py").write_text(
        "def test_spins():\n    while True:\n        pass\n\n\ndef test_after():\n    pass\n",
        encoding="utf-8",
    )
    res = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "timeout=2",
         "-o", "timeout_method=signal", str(tmp_path)],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 1, res.stdout + res.stderr
    assert "Timeout (>2.0s)" in res.stdout and "1 failed, 1 passed" in res.stdout, res.stdout

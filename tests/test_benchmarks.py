"""The benchmark harness measures what it says (benchmarks/run.py); no timing here."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

RUN = Path(__file__).resolve().parents[1] / "benchmarks" / "run.py"


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_run", RUN)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="Linux only (fork, /proc)")
def test_peak_memory_is_the_measured_process_own(bench: ModuleType) -> None:
    """A child of a large parent starts at the parent's high-water mark (Linux ru_maxrss):
    the figure must be the child's own, whatever the harness holds."""
    ballast = np.ones(40_000_000)  # 320 MB held by the harness, touched
    small = bench.run_process([sys.executable, "-c", "pass"])
    grow = bench.run_process(
        [sys.executable, "-c", "import numpy as np; a = np.ones(25_000_000); a += 1"]
    )
    assert ballast.sum() == 40_000_000
    assert small["exit"] == 0 and grow["exit"] == 0
    assert small["peak_rss_MB"] < 100  # a bare interpreter: ~10 MB, never the harness's 320+
    assert 200 < grow["peak_rss_MB"] < 300  # numpy + 200 MB it allocated itself
    assert small["launcher_peak_rss_MB"] < 50


def test_a_failing_command_is_reported(bench: ModuleType) -> None:
    with pytest.raises(RuntimeError, match="failed \\(3\\)"):
        bench.run_process([sys.executable, "-c", "import sys; sys.exit(3)"])

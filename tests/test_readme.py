"""The README's commands work as written: set-up, quick start (command line and library)."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def test_ci_runs_the_readme_test_command():
    test_cmd = next(b for b in _blocks("bash") if "pytest" in b).strip()
    tail = test_cmd.split("&&")[-1].strip()
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert tail in ci, f"{tail!r} (README) is not what .ci/run runs"


@pytest.mark.slow
def test_quick_start_runs_as_written(tmp_path):
    kp = [sys.executable, "-m", "kalibrot_pin"]
    main_job = next(b for b in _blocks("bash") if "kalibrot-pin demo" in b).strip()
    demo = shlex.split(main_job.split("&&")[-1])
    assert demo[0] == "kalibrot-pin"
    out = subprocess.run(kp + demo[1:], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert "held-out position RMS" in out.stdout
    cli_block = next(b for b in _blocks("bash") if "kalibrot-pin calibrate" in b)
    for line in cli_block.strip().splitlines():
        args = shlex.split(line)
        assert args[0] == "kalibrot-pin"
        res = subprocess.run(kp + args[1:], cwd=tmp_path, capture_output=True, text=True)
        assert res.returncode == 0, (line, res.stderr)
    assert (tmp_path / "ur5_calibrated.urdf").is_file() and (tmp_path / "scene.html").is_file()
    code = _blocks("python")[0]
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "success" in res.stdout and (tmp_path / "ur5_lib.urdf").is_file()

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


@pytest.mark.slow
def test_other_set_ups_run_as_written(tmp_path):
    """The README's "Other set-ups" commands, from a folder where tests/ is the repository's."""
    (tmp_path / "tests").symlink_to(ROOT / "tests")
    block = next(b for b in _blocks("bash") if "--sockets" in b and "--sensor" in b)
    commands = [c for c in block.replace("\\\n", " ").splitlines() if c.startswith("kalibrot-pin")]
    assert [shlex.split(c)[1] for c in commands] == ["calibrate", "calibrate", "evaluate", "plan"]
    outputs = []
    for line in commands:
        args = shlex.split(line)
        res = subprocess.run(
            [sys.executable, "-m", "kalibrot_pin", *args[1:]],
            cwd=tmp_path, capture_output=True, text=True, check=False,
        )  # fmt: skip
        assert res.returncode == 0, (line, res.stderr[-2000:])
        outputs.append(res.stdout)
    for name in ("sockets.json", "tiago.json", "tiago_calibrated.urdf", "poses.csv"):
        assert (tmp_path / name).is_file(), name
    assert "verdict: better" in outputs[2]  # the calibrated TIAGo predicts its data better

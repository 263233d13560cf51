"""Run every example script headless (subprocess, temporary --out) and check what it reports."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(p for p in EXAMPLES.glob("*.py"))


def run(script: str, out: Path, *extra: str) -> str:
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / script), "--out", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def floats_after(text: str, label: str) -> list[float]:
    return [float(v) for v in re.findall(re.escape(label) + r"\s*([-+0-9.eE]+)", text)]


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_example_conventions(path: Path) -> None:
    """Module docstring, PEP 723 header, __main__ guard, --out and --show options."""
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# /// script\n"), "PEP 723 header first"
    tree = ast.parse(text)
    doc = ast.get_docstring(tree)
    assert doc and len(doc) > 200, "a module docstring saying what the example shows"
    assert 'if __name__ == "__main__":' in text
    assert '"--out"' in text and '"--show"' in text


def test_examples_readme_lists_every_example() -> None:
    readme = (EXAMPLES / "README.md").read_text(encoding="utf-8")
    for path in SCRIPTS:
        assert path.name in readme, f"{path.name} missing from examples/README.md"


@pytest.mark.slow
def test_reproduce_kalibrot_paper(tmp_path: Path) -> None:
    out = run("reproduce_kalibrot_paper.py", tmp_path, "--cases", "3r,stanford")
    for stem in (
        "parameter_errors_pinv",
        "parameter_errors_qp",
        "identification_matrix",
        "convergence",
    ):
        for case in ("3r", "stanford"):
            assert (tmp_path / f"{case}_{stem}.png").stat().st_size > 1000
            assert (tmp_path / f"{case}_{stem}.svg").is_file()
    # the paper's finding: on the Stanford arm a3 and d4 are not identifiable separately
    protocol = re.search(r"stanford.*?protocol.*?not identifiable separately: ([^;]+);", out, re.S)
    assert protocol is not None
    assert {"a3", "d4"} <= {s.strip() for s in protocol.group(1).split(",")}
    # with 0.1 m of noise the estimated parameters are within a few 1e-2 of the truth (3R)
    rows = re.findall(r"^\s+(pinv|qp)\s+((?:\s*[-0-9.]+){6})\s*$", out, re.M)
    assert len(rows) >= 2
    for _, values in rows[:2]:
        assert max(abs(float(v)) for v in values.split()) < 0.06
    # theta3 + theta4 (the identifiable sum) is recovered on the Stanford arm
    sums = floats_after(out, "theta3 + theta4 error")
    assert len(sums) == 2 and all(abs(s) < 0.05 for s in sums)
    iterations = [int(v) for v in re.findall(r"(\d+) iterations", out)]
    assert len(iterations) == 4 and all(1 <= n < 200 for n in iterations)


def test_calibrate_ur5_tracker(tmp_path: Path) -> None:
    out = run("calibrate_ur5_tracker.py", tmp_path)
    for name in ("train.csv", "test.csv", "ur5_calibrated.urdf", "result.json"):
        assert (tmp_path / name).stat().st_size > 100
    (ratio,) = floats_after(out, "ratio")
    assert 0.85 < ratio < 1.15  # test RMS within 15% of the noise floor
    assert "success" in out


def test_calibrate_panda_mocap(tmp_path: Path) -> None:
    out = run("calibrate_panda_mocap.py", tmp_path)
    for name in ("train.csv", "test.csv", "panda_calibrated.urdf", "result.json"):
        assert (tmp_path / name).stat().st_size > 100
    ratios = floats_after(out, "(ratio")
    assert len(ratios) == 2 and all(0.85 < r < 1.15 for r in ratios)


def test_identifiability_kinova(tmp_path: Path) -> None:
    out = run("identifiability_kinova.py", tmp_path, "--configurations", "60")
    for conv in ("standard", "modified"):
        assert (tmp_path / f"kinova_{conv}_identification_matrix.png").is_file()
    ranks = [int(v) for v in re.findall(r"position only: rank (\d+) of 36", out)]
    full = [int(v) for v in re.findall(r"full pose\s*: rank (\d+) of 36", out)]
    assert len(ranks) == 2 and len(full) == 2
    assert ranks[0] == ranks[1]  # the convention does not change what is identifiable
    assert all(f > r for f, r in zip(full, ranks, strict=True))  # orientation adds rank
    o1 = floats_after(out, "log O1")
    # O1 grows with the number of configurations (last 5 values: 10..300 configurations)
    assert o1[-5:] == sorted(o1[-5:])


def test_export_and_view(tmp_path: Path) -> None:
    out = run("export_and_view_calibrated_urdf.py", tmp_path)
    assert (tmp_path / "ur5_calibrated.urdf").is_file()
    html = (tmp_path / "scene.html").read_text(encoding="utf-8")
    assert "<html" in html.lower() and len(html) > 100_000
    diffs = [
        float(v) for v in re.findall(r"difference to the calibrated DH model ([0-9.e+-]+) m", out)
    ]
    assert diffs and diffs[0] < 1e-9


def test_mukca_sockets_quick(tmp_path: Path) -> None:
    """The two bar splits of the real MUKCa Pandas (tests/data/mukca): nominal, three settings."""
    out = run("mukca_sockets.py", tmp_path, "--quick")
    for name in ("mukca_tables.md", "mukca_tables.json", "mukca_held_out.png"):
        assert (tmp_path / name).stat().st_size > 100
    bar = {"front": (7.72, 0.619, 0.61), "front_center": (7.53, 0.440, 0.17)}
    for train, (nominal, bar_c, bar_d) in bar.items():
        (line,) = re.findall(rf"^\s+{train}\s+\d+\s+(.*)$", out, re.M)
        nums = [float(v) for v in re.findall(r"[0-9]+\.[0-9]+", line)]
        assert len(nums) == 8  # nominal, default, prior, paper: consistency / distance
        (nom_c, _), default, prior, paper = (nums[i : i + 2] for i in range(0, 8, 2))
        assert abs(nom_c - nominal) < 0.01
        # the original optimiser's regulariser as a prior reproduces its figures
        assert abs(paper[0] - bar_c) < 0.005 and abs(paper[1] - bar_d) < 0.02
        # every setting removes more than 90 % of the nominal held-out error
        assert all(c < 0.1 * nom_c for c, _ in (default, prior, paper))
        # within a bootstrap spread of the bar (0.045 mm panda_1, 0.021 mm panda_2)
        assert default[0] < bar_c + 0.03 and prior[0] < bar_c + 0.01


@pytest.mark.slow
def test_engineers_day(tmp_path: Path) -> None:
    """The day's steps all succeed; the calibrated model and the commands do what they claim."""
    out = run("engineers_day.py", tmp_path / "day")
    for name in ("poses.csv", "plan.html", "measured.csv", "check.csv", "result.json",
                 "panda_calibrated.urdf", "report/index.html", "commands.csv", "scene.html"):  # fmt: skip
        assert (tmp_path / "day" / name).exists(), name
    assert "geometry + compliance" in out.split("<- chosen")[0].splitlines()[-1]
    assert "verdict: better" in out
    m = re.search(r"RMS ([\d.]+) mm, max [\d.]+ mm driven as the job says, RMS ([\d.]+) mm", out)
    assert m is not None, out[-2000:]
    before, after = float(m.group(1)), float(m.group(2))
    assert before > 1.0  # the URDF alone misses the job's points by millimetres
    assert after < 3 * 0.0866  # the compensated commands: within a few noise floors

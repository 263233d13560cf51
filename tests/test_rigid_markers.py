"""Markers of one rigid tool keep their distances: swapped labels and broken rows are named.

Issue 12 item 16: in a real 3-marker file, markers 1 and 2 swap labels in 8 of 21 rows; the
outlier cut-off flagged nothing and the fit was worse than nominal. The real TIAGo file is
read from tests/data/figaroh-plus/ (a copy of ../shared/datasets/figaroh-plus).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import poses, ur5_like

from kalibrot_pin.analysis import (
    RIGID_TOLERANCE,
    check_data,
    diagnose,
    rigid_marker_findings,
)
from kalibrot_pin.cli import main
from kalibrot_pin.data import MeasurementSet, simulate_measurements
from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.problem import CalibrationProblem, ProblemOptions
from kalibrot_pin.solvers import calibrate

HERE = Path(__file__).resolve().parent
TIAGO_CSV = "qualysis_base_hand_calibration.csv"
MARKERS = [np.array([0.05, 0.0, 0.1]), np.array([-0.03, 0.06, 0.12]), np.array([0.0, -0.04, 0.2])]


def _three_markers(n: int = 21, noise: float = 1e-4, seed: int = 0) -> MeasurementSet:
    model = ur5_like()
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n, model.n_joints))
    return simulate_measurements(model, q, markers=MARKERS, noise_position=noise, rng=rng)


def _swap(data: MeasurementSet, rows: list[int], a: int = 0, b: int = 1) -> MeasurementSet:
    pts = data.points.copy()
    pts[rows, a], pts[rows, b] = data.points[rows, b], data.points[rows, a]
    return MeasurementSet(data.q, data.joint_names, pts, rows=data.rows, source="hand.csv")


SWAPPED = [1, 4, 6, 9, 12, 14, 17, 19]  # 8 of 21 sample indices; file lines = index + 2


def test_swapped_labels_are_an_error_naming_markers_and_rows() -> None:
    data = _swap(_three_markers(), SWAPPED)
    found = rigid_marker_findings(data)
    assert [(f.check, f.severity) for f in found] == [("marker_labels", "error")]
    lines = ", ".join(str(i + 2) for i in SWAPPED)
    msg = found[0].message
    assert f"markers 1 and 2 look swapped in 8 of 21 rows (lines {lines})" in msg
    assert "--exclude-rows " + ",".join(str(i + 2) for i in SWAPPED) in msg
    problem = CalibrationProblem.for_data(ur5_like(), data, ProblemOptions(orientation="none"))
    assert "marker_labels" in {f.check for f in diagnose(problem, data).errors}
    with pytest.raises(DatasetError, match="hand.csv: markers 1 and 2 look swapped"):
        check_data(problem, data)
    with pytest.raises(DatasetError, match="look swapped"):
        calibrate(ur5_like(), data)
    # the swap of markers 2 and 3 is told apart from that of 1 and 2
    other = rigid_marker_findings(_swap(_three_markers(), [3, 5], 1, 2))
    assert "markers 2 and 3 look swapped in 2 of 21 rows (lines 5, 7)" in other[0].message


def test_a_displaced_marker_is_a_warning_naming_the_rows() -> None:
    data = _three_markers()
    pts = data.points.copy()
    for r in (2, 10):  # marker 3 moved 5 mm away from markers 1 and 2 in two rows
        away = pts[r, 2] - pts[r, :2].mean(axis=0)
        pts[r, 2] += 0.005 * away / np.linalg.norm(away)
    bad = MeasurementSet(data.q, data.joint_names, pts)
    found = rigid_marker_findings(bad)
    assert [(f.check, f.severity) for f in found] == [("rigid_markers", "warning")]
    assert "change in 2 of 21 rows (lines 4, 12;" in found[0].message
    assert "--exclude-rows 4,12" in found[0].message
    assert rigid_marker_findings(bad, markers=[1, 2]) == []  # marker 3 is the wrong one
    assert rigid_marker_findings(bad, markers=[3])[0].check == "rigid_markers"


def test_noisy_rigid_markers_and_copied_markers_raise_nothing() -> None:
    data = _three_markers(n=300, noise=5e-4, seed=3)  # a 0.5 mm tracker, 300 rows
    assert rigid_marker_findings(data) == []
    copied = np.concatenate([data.points, data.points[:, 2:3]], axis=1)  # marker 4 = marker 3
    assert rigid_marker_findings(MeasurementSet(data.q, data.joint_names, copied)) == []
    one = MeasurementSet(data.q, data.joint_names, data.points[:, :1])
    assert rigid_marker_findings(one) == []


def test_only_findings_about_the_markers_used_are_kept() -> None:
    data = _swap(_three_markers(), SWAPPED)
    assert rigid_marker_findings(data, markers=[3]) == []  # markers 1 and 2 are not used
    assert rigid_marker_findings(data, markers=[1])[0].check == "marker_labels"


def test_pooled_rows_are_named_by_file() -> None:
    clean = _three_markers(n=10, seed=1)
    a = MeasurementSet(clean.q, clean.joint_names, clean.points, source="A.csv")
    b = _swap(_three_markers(n=12, seed=2), [3])
    b = MeasurementSet(b.q, b.joint_names, b.points, source="B.csv")
    found = rigid_marker_findings(MeasurementSet.concatenate([a, b]))
    assert "1 of 22 rows (lines B.csv:5)" in found[0].message
    assert "--exclude-rows B.csv:5" in found[0].message


@settings(max_examples=30, deadline=None)
@given(
    body=st.lists(poses(scale=0.3), min_size=4, max_size=4),
    n=st.integers(12, 40),
    seed=st.integers(0, 2**31 - 1),
)
def test_any_minority_swap_is_found_exactly(body: list[np.ndarray], n: int, seed: int) -> None:
    """Property: K = 4 rigid markers in random poses; a swap in a minority of rows is found."""
    rng = np.random.default_rng(seed)
    marker = np.array([T[:3, 3] for T in body])  # 4 points of a rigid body
    D = np.linalg.norm(marker[:, None] - marker[None], axis=2)
    a, b = sorted(rng.choice(4, 2, replace=False).tolist())
    others = [k for k in range(4) if k not in (a, b)]
    # the swap must show: markers a and b differ by more than the tolerance in distance
    # to some other marker
    if max(abs(D[a, k] - D[b, k]) for k in others) < 5 * RIGID_TOLERANCE:
        return
    frames = [_random_pose(rng) for _ in range(n)]
    pts = np.stack([marker @ T[:3, :3].T + T[:3, 3] for T in frames])
    pts += rng.normal(0.0, 1e-5, pts.shape)
    rows = sorted(rng.choice(n, int(rng.integers(1, (n - 1) // 2 + 1)), replace=False).tolist())
    pts[rows, a], pts[rows, b] = pts[rows, b].copy(), pts[rows, a].copy()
    data = MeasurementSet(np.zeros((n, 1)), ("q1",), pts)
    found = rigid_marker_findings(data)
    assert len(found) == 1 and found[0].check == "marker_labels", [f.message for f in found]
    named = ", ".join(str(r + 2) for r in rows)
    msg = found[0].message
    assert f"markers {a + 1} and {b + 1}" in msg.split(" look swapped")[0]  # (or a symmetric pair)
    assert f" look swapped in {len(rows)} of {n} rows" in msg
    if len(rows) <= 12:
        assert f"(lines {named})" in found[0].message


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    from kalibrot_pin.geometry import exp6

    return exp6(rng.normal(size=6))


# --------------------------------------------------------------------------- real data
def _tiago_csv() -> Path:
    path = HERE / "data" / "figaroh-plus" / TIAGO_CSV
    if not path.is_file():
        pytest.skip(f"{path} is missing")
    return path


@pytest.fixture
def tiago_files(tmp_path: Path) -> tuple[Path, Path, list[int]]:
    """21 rows of the TIAGo hand file (row index 9 left out), and a copy whose markers 1
    and 2 swap labels in 8 of them; returns (clean, swapped, swapped file lines)."""
    src = _tiago_csv()
    header, *body = src.read_text(encoding="utf-8").splitlines()
    keep = [body[i] for i in range(len(body)) if i != 9][:21]
    swapped = []
    for k, line in enumerate(keep):
        v = line.split(",")
        if k in SWAPPED:
            v[0:3], v[3:6] = v[3:6], v[0:3]
        swapped.append(",".join(v))
    clean_csv, swapped_csv = tmp_path / "hand.csv", tmp_path / "hand_swapped.csv"
    clean_csv.write_text("\n".join([header, *keep]) + "\n", encoding="utf-8")
    swapped_csv.write_text("\n".join([header, *swapped]) + "\n", encoding="utf-8")
    return clean_csv, swapped_csv, [k + 2 for k in SWAPPED]


TIAGO = ["--robot", "tiago", "--tip", "wrist_ft_tool_link"]


def test_real_tiago_file_with_swapped_labels_is_refused(
    tiago_files: tuple[Path, Path, list[int]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    clean, swapped, lines = tiago_files
    listed = ", ".join(map(str, lines))
    for use in ("1,2,3", "1"):
        out = tmp_path / f"r{use}.json"
        code = main(["calibrate", *TIAGO, "--data", str(swapped), "--use-markers", use,
                     "--result", str(out)])  # fmt: skip
        err = capsys.readouterr().err
        assert code == 2 and not out.exists()
        line = [s for s in err.splitlines() if s.startswith("kalibrot-pin: error:")]
        assert len(line) == 1, err
        assert f"markers 1 and 2 look swapped in 8 of 21 rows (lines {listed})" in line[0]
    # marker 3 alone is not touched by the swap of 1 and 2; the clean file raises nothing
    for data, use in ((swapped, "3"), (clean, "1,2,3")):
        code = main(["calibrate", *TIAGO, "--data", str(data), "--use-markers", use,
                     "--estimate", "frame,markers", "--result", str(tmp_path / "ok.json"),
                     "--force", "--quiet"])  # fmt: skip
        assert code == 0, capsys.readouterr().err
        assert "swapped" not in capsys.readouterr().err
    # the rows the message names can be left out as it says
    code = main(["calibrate", *TIAGO, "--data", str(swapped), "--use-markers", "1,2,3",
                 "--exclude-rows", ",".join(map(str, lines)), "--estimate", "frame,markers",
                 "--result", str(tmp_path / "kept.json"), "--quiet"])  # fmt: skip
    assert code == 0, capsys.readouterr().err

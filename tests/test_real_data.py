"""Measured FIGAROH-plus datasets through the command line (tests/data/figaroh-plus).

The nominal figures (only the measurement frame and the marker fitted) must reproduce the
README's "nominal residual"; the full fits are judged on held-out (k-fold) errors.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
from types import ModuleType

import pytest
from conftest import FIGAROH

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "real_figaroh_datasets.py"


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder laid out as the example expects (``datasets/figaroh-plus``), linking to the
    shipped copy in tests/data."""
    root = tmp_path_factory.mktemp("shared")
    (root / "datasets").mkdir()
    (root / "datasets" / "figaroh-plus").symlink_to(FIGAROH, target_is_directory=True)
    return root


@pytest.fixture(scope="module")
def example() -> ModuleType:
    spec = importlib.util.spec_from_file_location("real_figaroh_datasets", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_ur10e_camera(example: ModuleType, shared: Path, tmp_path: Path) -> None:
    name = "UR10e camera (6-D)"
    nom = example.calibrate_case(name, shared, tmp_path, nominal=True, kfold=5)
    full = example.calibrate_case(name, shared, tmp_path, nominal=False, kfold=5)
    # README: 3.83 mm / 0.51 deg with X, Y fitted on the nominal URDF
    assert nom["train"]["position_rms"] == pytest.approx(3.83e-3, abs=0.02e-3)
    assert math.degrees(nom["train"]["orientation_rms"]) == pytest.approx(0.51, abs=0.01)
    assert nom["train"]["n_samples"] == 23
    # the full fit lowers the training error a lot more than the held-out one (23 samples)
    assert full["train"]["position_rms"] < 0.85 * nom["train"]["position_rms"]
    assert full["kfold"]["position_rms"] > 1.2 * full["train"]["position_rms"]
    assert full["kfold"]["position_rms"] < nom["kfold"]["position_rms"]
    assert (tmp_path / "UR10e_camera__6_D__full.urdf").is_file()


def test_tiago_outlier_and_overfitting(example: ModuleType, shared: Path, tmp_path: Path) -> None:
    all_rows = example.calibrate_case(
        "TIAGo mocap, marker 1, 35 rows", shared, tmp_path, nominal=True, kfold=5
    )
    # README: 12.04 mm on all 35 rows, row index 9 (file line 11) 66 mm off
    assert all_rows["train"]["position_rms"] == pytest.approx(12.04e-3, abs=0.1e-3)
    worst = all_rows["outliers"][0]
    assert (worst["row"], worst["index"]) == (11, 9)
    assert worst["position_error"] == pytest.approx(0.066, abs=0.002)
    assert len(all_rows["outliers"]) == 1
    clean_nom = example.calibrate_case(
        "TIAGo mocap, marker 1, 34 rows", shared, tmp_path, nominal=True, kfold=5
    )
    clean_full = example.calibrate_case(
        "TIAGo mocap, marker 1, 34 rows", shared, tmp_path, nominal=False, kfold=5
    )
    # README: erd tiago, 34 rows, marker 1: 4.09 mm
    assert clean_nom["train"]["n_samples"] == 34
    assert clean_nom["train"]["position_rms"] == pytest.approx(4.09e-3, abs=0.05e-3)
    # 34 samples, ~33 parameters: training error halves, held-out error does not improve
    assert clean_full["train"]["position_rms"] < 0.7 * clean_nom["train"]["position_rms"]
    assert clean_full["kfold"]["position_rms"] > clean_nom["kfold"]["position_rms"]


def test_talos_free_flyer_robot(example: ModuleType, shared: Path, tmp_path: Path) -> None:
    name = "TALOS left arm mocap"
    nom = example.calibrate_case(name, shared, tmp_path, nominal=True, kfold=3)
    full = example.calibrate_case(name, shared, tmp_path, nominal=False, kfold=3)
    # README: 5.16 mm with the marker offset and the rigid frame fitted
    assert nom["train"]["position_rms"] == pytest.approx(5.16e-3, abs=0.02e-3)
    assert nom["robot"]["base_link"] == "base_link"
    # the default pinv solver converges: the wrist directions the noise decides are held
    # (before, it crept along them for 100 iterations, d6 0.2 m off)
    assert full["solver"] == "pinv" and full["success"] and full["iterations"] < 40
    assert "outside" not in full["message"]  # nothing wandered off its default bounds
    # 61 samples: the full fit holds up on held-out data (well below the nominal)
    assert full["kfold"]["position_rms"] < 0.3 * nom["kfold"]["position_rms"]


def test_tiago_kfold_warning_names_the_corrupt_row_before_the_sample_size(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # issue 12, item 19: the warning blamed the sample size whatever the cause
    from kalibrot_pin.cli import main

    base = ["calibrate", "--robot", "tiago", "--tip", "wrist_ft_tool_link", "--data",
            str(FIGAROH / "qualysis_base_hand_calibration.csv"), "--use-markers", "1",
            "--estimate", "dh,frame,markers", "--kfold", "5", "--quiet"]  # fmt: skip
    warnings_of = {}
    for case, extra in (("all", []), ("clean", ["--exclude-rows", "11"])):
        code = main([*base, *extra, "--result", str(tmp_path / f"{case}.json")])
        assert code == 0
        err = capsys.readouterr().err
        (warning,) = [s for s in err.splitlines() if "predicts held-out configurations" in s]
        warnings_of[case] = warning
    # row 11 is 66 mm off: corrupt data first, the sample size second
    assert (
        "(1) corrupt or mislabelled data: 1 configuration(s) more than twice" in warnings_of["all"]
    )
    assert (
        "at CSV lines 11;" in warnings_of["all"]  # the line --exclude-rows 11 leaves out
        and "(2) too few configurations" in warnings_of["all"]
    )
    # without it: 34 rows for 32 parameters, the sample size first, no corrupt data
    assert "(1) too few configurations: 3.19 equations per" in warnings_of["clean"]
    assert "corrupt" not in warnings_of["clean"]


def test_shipped_data_are_as_their_readmes_say() -> None:
    """tests/data holds the licensed copies: each with its licence, MUKCa's 24 recordings."""
    import numpy as np
    from conftest import DATA, MUKCA

    from kalibrot_pin.urdf import dh_from_urdf

    for folder in (FIGAROH, MUKCA):
        assert (folder / "LICENSE").is_file() and (folder / "README.md").is_file()
    assert "Apache License, Version 2.0" in (FIGAROH / "LICENSE").read_text(encoding="utf-8")
    assert "MIT License" in (MUKCA / "LICENSE").read_text(encoding="utf-8")
    files = sorted(MUKCA.glob("panda_[12]/*/hole_?.csv"))
    placements = {f.parent.relative_to(MUKCA).as_posix() for f in files}
    assert len(placements) == 3 + 9 and len(files) == 24
    rows = [np.loadtxt(f, delimiter=",", ndmin=2) for f in files]
    assert all(r.shape[1] == 7 and 30 <= r.shape[0] <= 37 for r in rows)
    assert sum(r.shape[0] for r in rows) == 741
    chain = dh_from_urdf(MUKCA / "panda.urdf", "ball_link", "panda_link0")
    assert chain.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    three = sorted(MUKCA.glob("panda_3/*/hole_?.csv"))  # beside them: hole_?_pose.csv, comments.txt
    assert len({f.parent for f in three}) == 6 and len(three) == 12
    assert sum(np.loadtxt(f, delimiter=",", ndmin=2).shape[0] for f in three) == 387
    assert sum(f.stat().st_size for f in DATA.rglob("*") if f.is_file()) < 600_000

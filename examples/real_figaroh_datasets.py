# /// script
# requires-python = ">=3.10"
# dependencies = ["kalibrot-pin"]
# ///
"""Calibrate the three measured FIGAROH-plus datasets through the command line.

The data (UR10e + wrist camera, TIAGo + Qualisys markers, TALOS torso/left arm + mocap) are
described in ``../shared/datasets/figaroh-plus/README.md``. For each one this script runs
``kalibrot-pin calibrate`` twice, with 5-fold cross-validation:

* **nominal**: the URDF as it is; only the measurement frame and the marker are fitted
  (``--estimate frame,markers``) -- the README's "nominal residual";
* **full**: every identifiable DH parameter too.

With 23-61 configurations and ~30 parameters a full fit can overfit, so the held-out
(k-fold) error is the figure that counts, not the training error.

What had to be said on the command line (the "conversion"):

* UR10e: ``--urdf robot.urdf --tip wrist_3_link``; columns ``x1,y1,z1,phix1,phiy1,phiz1``
  are the camera frame's pose (Pinocchio rpy), read as a 6-D measurement as they are.
* TIAGo: ``--robot tiago --tip wrist_ft_tool_link``; the file's ``x4,y4,z4`` is a copy of
  marker 3 in every row, so ``--use-markers 1`` (FIGAROH's choice) or ``--use-markers 1,2,3``;
  the torso joint is prismatic, in metres. Row index 9 (file line 11) is an outlier: it is
  flagged in RESULT.json's ``outliers`` and left out with ``--exclude-rows 11``.
* TALOS: ``--robot talos --tip gripper_left_base_link --base base_link``: example-robot-data
  loads TALOS with a free-flyer root; the URDF itself starts at ``base_link``, which is the
  base of the chain (the free-flyer is the identity). The ``t`` column is ignored. The 61
  poses move the arm on about four degrees of freedom: four wrist directions are decided by
  the noise and held (the warning names them), and the default ``pinv`` solver converges in
  25 iterations (``qp`` gives the same fit).

Run: ``python examples/real_figaroh_datasets.py [--shared ../shared] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import warnings
from pathlib import Path

from kalibrot_pin.cli import main

HERE = Path(__file__).resolve().parent
DEFAULT_SHARED = HERE.parents[1] / "shared"

#: name -> (robot options, data file, extra options, README nominal RMS [mm])
CASES: dict[str, tuple[list[str], str, list[str], float]] = {
    "UR10e camera (6-D)": (
        ["--urdf", "{fig}/robot.urdf", "--tip", "wrist_3_link"],
        "calibration.csv",
        [],
        3.83,
    ),
    "TIAGo mocap, marker 1, 35 rows": (
        ["--robot", "tiago", "--tip", "wrist_ft_tool_link"],
        "qualysis_base_hand_calibration.csv",
        ["--use-markers", "1"],
        12.04,
    ),
    "TIAGo mocap, marker 1, 34 rows": (
        ["--robot", "tiago", "--tip", "wrist_ft_tool_link"],
        "qualysis_base_hand_calibration.csv",
        ["--use-markers", "1", "--exclude-rows", "11"],
        3.96,
    ),
    "TIAGo mocap, markers 1-3, 34 rows": (
        ["--robot", "tiago", "--tip", "wrist_ft_tool_link"],
        "qualysis_base_hand_calibration.csv",
        ["--use-markers", "1,2,3", "--exclude-rows", "11"],
        4.20,
    ),
    "TALOS left arm mocap": (
        ["--robot", "talos", "--tip", "gripper_left_base_link", "--base", "base_link"],
        "talos_left_arm_02_10_contact.csv",
        [],
        5.16,
    ),
}


def calibrate_case(
    name: str, shared: Path, out: Path, *, nominal: bool, kfold: int = 5
) -> dict[str, object]:
    """Run ``kalibrot-pin calibrate`` on one case; returns the RESULT.json content."""
    robot, data, extra, _ = CASES[name]
    fig = shared / "datasets" / "figaroh-plus"
    tag = "".join(c if c.isalnum() else "_" for c in name) + ("_nominal" if nominal else "_full")
    result = out / f"{tag}.json"
    args = ["calibrate", *[a.format(fig=fig) for a in robot], "--data", str(fig / data)]
    args += [*extra, "--kfold", str(kfold), "--result", str(result), "--force", "--quiet"]
    if nominal:  # as the datasets' README: the registration with unit weights
        args += ["--estimate", "frame,markers", "--unit-weights"]
    else:  # the full geometry (the tool's own choice by cross-validation: --model auto)
        args += ["--out", str(out / f"{tag}.urdf"), "--model", "geometry"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(args)
    if code not in (0, 1):
        raise SystemExit(f"calibrate failed on {name} (exit {code})")
    payload = json.loads(result.read_text(encoding="utf-8"))
    if code == 1:
        print(f"note: {name} ({'nominal' if nominal else 'full'}): {payload['message']}")
    return payload


def _mm(x: object) -> str:
    return "-" if x is None else f"{float(x) * 1e3:6.2f}"  # type: ignore[arg-type]


def _deg(x: object) -> str:
    return "" if x is None else f" / {math.degrees(float(x)):.2f} deg"  # type: ignore[arg-type]


def run(shared: Path, out: Path, kfold: int = 5) -> list[dict[str, object]]:
    """All cases, nominal and full; prints the table and returns one row per case."""
    rows = []
    print(
        f"{'dataset':<36} {'n':>3} {'README':>7} | {'nominal train':>14} {'held-out':>9} "
        f"| {'full train':>11} {'held-out':>9} | outlier lines"
    )
    for name in CASES:
        nom = calibrate_case(name, shared, out, nominal=True, kfold=kfold)
        full = calibrate_case(name, shared, out, nominal=False, kfold=kfold)
        row = {
            "name": name,
            "samples": nom["train"]["n_samples"],  # type: ignore[index]
            "readme_nominal_mm": CASES[name][3],
            "nominal_train": nom["train"],
            "nominal_kfold": nom["kfold"],
            "full_train": full["train"],
            "full_kfold": full["kfold"],
            "nominal_outliers": [o["row"] for o in nom["outliers"]],  # type: ignore[union-attr]
            "full_outliers": [o["row"] for o in full["outliers"]],  # type: ignore[union-attr]
            "estimated": sum(p["estimated"] for p in full["parameters"]),  # type: ignore[union-attr]
        }
        rows.append(row)
        nt, nk = nom["train"], nom["kfold"]
        ft, fk = full["train"], full["kfold"]
        print(
            f"{name:<36} {row['samples']:>3} {CASES[name][3]:>7.2f} | "
            f"{_mm(nt['position_rms']):>14} {_mm(nk['position_rms']):>9} | "  # type: ignore[index]
            f"{_mm(ft['position_rms']):>11} {_mm(fk['position_rms']):>9} | "  # type: ignore[index]
            f"{row['nominal_outliers']}"
        )
        if nt.get("orientation_rms") is not None:  # type: ignore[union-attr]
            print(
                f"{'':<36} {'':>3} {'0.51':>7} | rotation {_deg(nt['orientation_rms'])}"  # type: ignore[index]
                f" held-out{_deg(nk['orientation_rms'])} | full{_deg(ft['orientation_rms'])}"  # type: ignore[index]
                f" held-out{_deg(fk['orientation_rms'])}"  # type: ignore[index]
            )
    print(f"(position RMS in mm; held-out = {kfold}-fold cross-validation; README = nominal RMS)")
    return rows


def _main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", type=Path, default=DEFAULT_SHARED, help="the shared folder")
    parser.add_argument("--out", type=Path, help="folder for URDFs and RESULT.json files")
    parser.add_argument("--kfold", type=int, default=5)
    parser.add_argument("--show", action="store_true", help="(no plots here; kept for symmetry)")
    args = parser.parse_args()
    if not (args.shared / "datasets" / "figaroh-plus").is_dir():
        raise SystemExit(f"{args.shared}/datasets/figaroh-plus not found (use --shared)")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        run(args.shared, args.out, args.kfold)
        return
    with tempfile.TemporaryDirectory() as tmp:
        run(args.shared, Path(tmp), args.kfold)


if __name__ == "__main__":
    _main()

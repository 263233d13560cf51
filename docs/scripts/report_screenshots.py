"""Screenshots of the report's first screen (headless chromium) for docs/img/.

Three cases, each calibrated and reported as a user would:

* ``demo-report.png``: the bundled UR5 demo (``kalibrot-pin demo``: a tracker, one marker);
* ``report-panda.png``: the Panda of ``examples/calibrate_panda_mocap.py`` (motion capture
  measuring the pose of a rigid body: points and orientations);
* ``report-mukca.png``: the measured MUKCa ball-in-socket recordings of ``tests/data/mukca``
  (a real Panda, two sockets 50 mm apart, no external sensor): six placements to
  calibrate, three held out, through ``kalibrot-pin calibrate --sockets``.

Needs Debian's ``chromium`` (``apt-get install -y chromium``). Usage::

    python docs/scripts/report_screenshots.py [--out docs/img] [--keep DIR]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

from kalibrot_pin.problem import ProblemOptions

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))  # browser.py: the chromium helpers of the tests

MUKCA = ROOT / "tests" / "data" / "mukca"
TRAIN_PLACEMENTS = ("back_left", "back_right", "front_center", "front_left", "front_right",
                    "mid_left")  # fmt: skip
TEST_PLACEMENTS = ("high", "mid-high", "mid_right")


def ur5_demo(folder: Path) -> Path:
    """The demo's report (``kalibrot-pin demo``)."""
    from kalibrot_pin.cli.demo import run_demo

    run_demo(folder, force=True)
    return folder / "report" / "index.html"


def panda_mocap(folder: Path) -> Path:
    """The Panda of examples/calibrate_panda_mocap.py: points and orientations."""
    from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
    from kalibrot_pin.geometry import matrix_from_rpy, transform
    from kalibrot_pin.report import write_report
    from kalibrot_pin.solvers import calibrate
    from kalibrot_pin.urdf import load_robot_chain
    from kalibrot_pin.viewer import urdf_scene_robots

    body = transform(matrix_from_rpy(np.array([0.3, -0.1, 0.8])), np.array([0.0, 0.03, 0.04]))
    mocap = transform(matrix_from_rpy(np.array([0.0, 0.0, -1.2])), np.array([-1.5, 0.8, -0.9]))
    rng = np.random.default_rng(5)
    chain = load_robot_chain("panda", convention="modified")
    true = perturb_model(chain.model, rng=rng)
    sets = {}
    for name, m in (("train", 150), ("test", 100)):
        q = random_configurations(chain.model, m, rng)
        sets[name] = simulate_measurements(
            true, q, measurement_frame=mocap, markers=[body], orientation=True,
            noise_position=2e-4, noise_orientation=math.radians(0.1), rng=rng,
        )  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(
            chain.model, sets["train"], problem=ProblemOptions(orientation="log"), test=sets["test"]
        )
        nominal, calibrated = urdf_scene_robots(chain, result.model)
    write_report(
        folder / "report", result, sets["train"], sets["test"], chain=chain,
        nominal_scene=nominal, calibrated_scene=calibrated, title="Calibration of panda (mocap)",
        force=True,
    )  # fmt: skip
    return folder / "report" / "index.html"


def mukca(folder: Path) -> Path:
    """The MUKCa recordings through the command line."""
    from kalibrot_pin.cli import main

    folder.mkdir(parents=True, exist_ok=True)
    args = ["calibrate", "--urdf", str(MUKCA / "panda.urdf"), "--tip", "ball_link", "--sockets"]
    args += [str(MUKCA / "panda_2" / p) for p in TRAIN_PLACEMENTS]
    args += ["--test-sockets", *[str(MUKCA / "panda_2" / p) for p in TEST_PLACEMENTS]]
    args += ["--distance", "hole_0:hole_1=0.050", "--report", str(folder / "report")]
    args += ["--result", str(folder / "RESULT.json"), "--force", "--quiet"]
    code = main(args)
    if code != 0:
        raise SystemExit(f"kalibrot-pin calibrate exited {code}")
    return folder / "report" / "index.html"


def main() -> None:
    """Command line entry point."""
    import browser

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img")
    ap.add_argument("--keep", type=Path, help="keep the reports in this folder")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    cases = (("demo-report.png", ur5_demo), ("report-panda.png", panda_mocap),
             ("report-mukca.png", mukca))  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        for png, make in cases:
            page = make(base / png.removesuffix(".png"))
            shot = browser.screenshot(page, args.out / png, width=1280, height=900)
            print(f"wrote {shot}")


if __name__ == "__main__":
    main()

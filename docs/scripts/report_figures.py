"""The report's pictures and sizes for docs/visualization.md (headless chromium).

* ``report-histograms.png``: the residuals figure of the demo's report (a UR5, 300 training
  configurations, 0.05 mm noise) as the page shows it;
* ``report-tiago-scene.png``: the 3-D scene of FIGAROH's TIAGo head-camera recording (401
  configurations, ``calibrate`` with its defaults), both robots and the lengthened error
  segments, and ``report-tiago-nominal.png``, the same with the nominal robot alone (the
  "nominal" button);
* ``report-selection.png``: the first screen of MUKCa's panda_2 (``--sockets``, the 50 mm
  distance, ``--inertias panda``): the model chosen by cross-validation and the joint
  compliances.

``--sizes`` also measures the report folder at the demo's size (300 + 100 configurations)
and at W2's (63,500 + 5,000 Panda points, ``benchmarks/run.py``'s data; about a minute).

Needs Debian's ``chromium``. Usage::

    python docs/scripts/report_figures.py [--out docs/img] [--sizes] [--keep DIR]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))  # browser.py: the chromium helpers of the tests
sys.path.insert(0, str(ROOT / "benchmarks"))  # run.py (W2's data), bench_report.py (the demo's)

FIGAROH = ROOT / "tests" / "data" / "figaroh-plus"
MUKCA = ROOT / "tests" / "data" / "mukca"


def _cli(*args: object) -> None:
    cmd = [sys.executable, "-m", "kalibrot_pin", *[str(a) for a in args], "--quiet", "--force"]
    subprocess.run(cmd, check=True, cwd=ROOT)


def _small_png(path: Path) -> Path:
    """The screenshot with 128 colours (a third of the size, the same to the eye)."""
    from PIL import Image

    Image.open(path).convert("RGB").quantize(colors=128).save(path, optimize=True)
    return path


def _shot(page: str, out: Path, width: int, height: int) -> Path:
    """A screenshot of ``page`` (a file URL, maybe with a fragment)."""
    import browser

    res = browser._run([width, height, 20000, f"--screenshot={out.resolve()}", page], 120.0)
    if not out.exists():
        raise RuntimeError(f"chromium made no screenshot of {page}: {res.stderr[-500:]!r}")
    return _small_png(out)


def _figure_page(report: Path, name: str) -> Path:
    """A page with the report's style and one of its figures, as the report shows it."""
    text = (report / "index.html").read_text(encoding="utf-8")
    style = re.search(r"<style>.*?</style>", text, re.S)
    figure = re.search(rf'<figure id="fig-{name}".*?</figure>', text, re.S)
    assert style and figure, f"no figure {name} in {report}"
    page = report / f"only-{name}.html"
    page.write_text(f"<!DOCTYPE html><html><head>{style.group(0)}</head><body>"
                    f"{figure.group(0)}</body></html>", encoding="utf-8")  # fmt: skip
    return page


def histograms(work: Path, out: Path) -> None:
    """The demo's residuals figure in its page."""
    from kalibrot_pin.cli.demo import run_demo

    run_demo(work / "demo", force=True)
    page = _figure_page(work / "demo" / "report", "residuals")
    _shot(page.as_uri(), out / "report-histograms.png", 1280, 560)


def tiago_scene(work: Path, out: Path) -> None:
    """TIAGo's head-camera recording: the scene with both robots, and the nominal alone."""
    report = work / "tiago"
    _cli("calibrate", "--urdf", FIGAROH / "tiago_hey5.urdf", "--tip", "hand_tool_link",
         "--sensor", "xtion_rgb_optical_frame", "--data",
         FIGAROH / "tiago_eye_hand_palhey5_401.csv", "--report", report)  # fmt: skip
    scene = (report / "scene.html").as_uri()
    _shot(scene, out / "report-tiago-scene.png", 1000, 680)
    _shot(scene + "#nominal", out / "report-tiago-nominal.png", 1000, 680)


def selection(work: Path, out: Path) -> None:
    """MUKCa's panda_2: the first screen with the selection and the compliances."""
    robot = MUKCA / "panda_2"
    report = work / "mukca"
    _cli("calibrate", "--urdf", MUKCA / "panda.urdf", "--tip", "ball_link", "--sockets",
         robot / "front_center", "--test-sockets", robot / "front_left", robot / "high",
         "--distance", "hole_0:hole_1=0.050", "--inertias", "panda", "--report", report)  # fmt: skip
    _shot((report / "index.html").as_uri(), out / "report-selection.png", 1280, 1240)


def _folder_size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def _report_size(chain, train, test, folder: Path) -> int:
    from kalibrot_pin.report import write_report
    from kalibrot_pin.solvers import calibrate
    from kalibrot_pin.viewer import urdf_scene_robots

    result = calibrate(chain.model, train, test=test)
    nominal, calibrated = urdf_scene_robots(chain, result.model)
    write_report(folder, result, train, test, chain=chain, nominal_scene=nominal,
                 calibrated_scene=calibrated, force=True)  # fmt: skip
    return _folder_size(folder)


def sizes(work: Path) -> None:
    """The report folder at the demo's size and at W2's, printed."""
    import run
    from bench_report import demo_data

    from kalibrot_pin.data.csv import read_measurements
    from kalibrot_pin.urdf import load_robot_chain

    chain, train, test = demo_data()
    print(
        f"300 configurations (UR5, meshes): {_report_size(chain, train, test, work / 's300'):,} B"
    )
    tr, te, _ = run.make_panda_data(work, 63_500, "w2")
    panda = load_robot_chain("panda", run.PANDA_TIP)
    size = _report_size(panda, read_measurements(tr), read_measurements(te), work / "s63500")
    print(f"63,500 configurations (Panda, meshes): {size:,} B")


def main() -> None:
    """Make the pictures (and measure the sizes)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img")
    ap.add_argument("--sizes", action="store_true", help="measure the report folder's size")
    ap.add_argument("--keep", type=Path, help="keep the reports in this folder")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    with tempfile.TemporaryDirectory(prefix="kalibrot-report-figures-") as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        args.out.mkdir(parents=True, exist_ok=True)
        histograms(work, args.out)
        tiago_scene(work, args.out)
        selection(work, args.out)
        if args.sizes:
            sizes(work)


if __name__ == "__main__":
    main()

"""Benchmark: the HTML report against the solve it reports on, at the demo size.

Two measurements, best of ``--repeat`` each:

* ``demo``: the size of ``kalibrot-pin demo`` (the example-robot-data UR5 with its meshes,
  300 training and 100 held-out configurations of one marker seen by a tracker). The solve is
  ``calibrate()`` in the same process (warm); the report is what the CLI does for
  ``--report``: the robots with their meshes (``urdf_scene_robots``) and ``write_report``
  (figures, tables, the 3-D scene). Reports both times (wall and CPU: the CPU ratio moves
  less with the machine's load), ``report / solve`` and the report's own split
  (``ReportFiles.timings``).
* ``cli`` (``--cli``): the same data through ``kalibrot-pin calibrate`` in a fresh process,
  with and without ``--report``: what a user waits for. Reports both wall times and
  ``(with - without) / without``, the report's cost as a ratio to the run without it.

A third figure, ``dh_case``, keeps the earlier reference: ``write_report`` of a 6-DOF DH
calibration (60 full-pose samples, true values known) against one 4-panel Matplotlib figure
saved as PNG and SVG in the same run (``report_in_baseline_figures``), which moves less with
the machine's load than seconds do.

The script runs against whichever ``kalibrot_pin`` the interpreter imports, so the same
script measures an older checkout (``write_report`` without ``chain`` there is called
without it). Usage::

    python benchmarks/bench_report.py [--repeat 3] [--cli] [--json out.json]
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

NOISE = 5e-5  # the demo's: 0.05 mm per coordinate
MARKER = (0.01, -0.02, 0.1)
FRAME_XYZ = (2.1, -0.6, 0.35)
FRAME_RPY = (0.02, -0.03, 2.4)


def demo_data(seed: int = 7):
    """The demo's robot and data: (chain, train, test)."""
    from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
    from kalibrot_pin.geometry import matrix_from_rpy, transform
    from kalibrot_pin.urdf import load_robot_chain

    rng = np.random.default_rng(seed)
    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, rng=rng)
    frame = transform(matrix_from_rpy(np.array(FRAME_RPY)), np.array(FRAME_XYZ))
    sets = []
    for m in (300, 100):
        q = random_configurations(chain.model, m, rng)
        sets.append(
            simulate_measurements(
                true,
                q,
                measurement_frame=frame,
                markers=[np.array(MARKER)],
                noise_position=NOISE,
                rng=rng,
            )  # fmt: skip
        )
    return chain, sets[0], sets[1]


def bench_demo(repeat: int, tmp: Path) -> dict[str, object]:
    from kalibrot_pin.report import write_report
    from kalibrot_pin.solvers import calibrate
    from kalibrot_pin.viewer import urdf_scene_robots

    chain, train, test = demo_data()
    takes_chain = "chain" in inspect.signature(write_report).parameters
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        calibrate(chain.model, train, test=test)  # warm-up: imports
        solve = report = solve_cpu = report_cpu = np.inf
        split: dict[str, float] = {}
        for i in range(repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            result = calibrate(chain.model, train, test=test)
            solve = min(solve, time.perf_counter() - t0)
            solve_cpu = min(solve_cpu, time.process_time() - c0)
            t0, c0 = time.perf_counter(), time.process_time()
            nominal, calibrated = urdf_scene_robots(chain, result.model)
            extra = {"chain": chain} if takes_chain else {}
            files = write_report(tmp / f"demo{i}", result, train, test, nominal_scene=nominal,
                                 calibrated_scene=calibrated, **extra)  # fmt: skip
            dt = time.perf_counter() - t0
            report_cpu = min(report_cpu, time.process_time() - c0)
            if dt < report:
                report, split = dt, dict(files.timings)
    return {
        "solve_s": solve,
        "report_s": report,
        "report_over_solve": report / solve,
        "solve_cpu_s": solve_cpu,
        "report_cpu_s": report_cpu,
        "report_over_solve_cpu": report_cpu / solve_cpu,
        "report_timings_s": split,
    }


def bench_cli(repeat: int, tmp: Path) -> dict[str, object]:
    from kalibrot_pin.data.csv import write_measurements

    _, train, test = demo_data()
    a = write_measurements(tmp / "train.csv", train)
    b = write_measurements(tmp / "test.csv", test)
    base = [sys.executable, "-m", "kalibrot_pin", "calibrate", "--robot", "ur5", "--data", str(a),
            "--test", str(b), "--out", str(tmp / "cal.urdf"), "--result", str(tmp / "r.json"),
            "--force", "--quiet"]  # fmt: skip
    env = dict(os.environ, PYTHONWARNINGS="ignore")

    def run(args: list[str]) -> float:
        t0 = time.perf_counter()
        subprocess.run(args, check=True, capture_output=True, env=env)
        return time.perf_counter() - t0

    run(base)  # warm-up: the file cache
    without = with_report = np.inf
    for _ in range(repeat):
        without = min(without, run(base))
        with_report = min(with_report, run([*base, "--report", str(tmp / "rep")]))
    return {
        "without_report_s": without,
        "with_report_s": with_report,
        "report_over_run_without": (with_report - without) / without,
    }


def dh_case():
    from kalibrot_pin.data import perturb_model, simulate_measurements
    from kalibrot_pin.model import DHModel
    from kalibrot_pin.solvers import calibrate

    p = np.pi / 2
    nominal = DHModel(
        [[0.089, 0, 0, p], [0, 0, -0.425, 0], [0, 0, -0.392, 0], [0.109, 0, 0, p],
         [0.095, 0, 0, -p], [0.082, 0, 0, 0]],
        "rrrrrr",
        hayati=(False, False, True, False, False, False),
        name="ur5_like",
    )  # fmt: skip
    true = perturb_model(nominal, rng=1)
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (60, 6))
    Tm = np.eye(4)
    Tm[:3, 3] = [0.5, 0.2, 0.0]
    data = simulate_measurements(
        true, q, orientation=True, noise_position=1e-4, measurement_frame=Tm, rng=2
    )
    train, test = data.split(0.25, rng=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(nominal, train, test=test, solver="qp")
    truth = dict(zip(nominal.parameter_names, true.vector, strict=True))
    return result, train, test, truth


def baseline_figure(out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.linspace(0.0, 1.0, 300)
    fig, axes = plt.subplots(2, 2, figsize=(8, 6))
    for k, ax in enumerate(axes.flat):
        ax.plot(x, np.sin((k + 1) * 6 * x), label=f"curve {k}")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [mm]")
        ax.set_title(f"panel {k}")
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "baseline.png", dpi=100)
    fig.savefig(out / "baseline.svg")
    plt.close(fig)


def bench_dh(repeat: int, tmp: Path) -> dict[str, object]:
    from kalibrot_pin.report import write_report

    result, train, test, truth = dh_case()
    best_base = best_report = np.inf
    baseline_figure(tmp)  # warm-up: imports, font cache
    for i in range(repeat):
        t0 = time.perf_counter()
        baseline_figure(tmp)
        best_base = min(best_base, time.perf_counter() - t0)
        t0 = time.perf_counter()
        write_report(tmp / f"dh{i}", result, train, test, true_parameters=truth)
        best_report = min(best_report, time.perf_counter() - t0)
    return {
        "report_s": best_report,
        "baseline_figure_s": best_base,
        "report_in_baseline_figures": best_report / best_base,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    ap.add_argument("--cli", action="store_true", help="also time the command line")
    ap.add_argument("--json", type=Path, help="write the figures to this JSON file")
    args = ap.parse_args()
    import kalibrot_pin

    out: dict[str, object] = {
        "kalibrot_pin": str(Path(kalibrot_pin.__file__).parent),
        "load_average": os.getloadavg(),
    }
    with tempfile.TemporaryDirectory() as tmp:
        out["demo"] = bench_demo(args.repeat, Path(tmp))
        if args.cli:
            out["cli"] = bench_cli(args.repeat, Path(tmp))
        out["dh_case"] = bench_dh(args.repeat, Path(tmp))
    out["load_average_after"] = os.getloadavg()
    print(json.dumps(out, indent=1))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()

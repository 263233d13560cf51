"""Benchmark: writing the HTML report of a calibration, against a same-run Matplotlib baseline.

The case of ``tests/test_report.py``: a UR5-like 6-DOF arm, 60 simulated full-pose samples
(45 train, 15 test), the ``qp`` solver; :func:`kalibrot_pin.report.write_report` with the true
parameters writes 7 figures (PNG and SVG), the tables and the 3-D scene. The baseline, timed
in the same run, is one Matplotlib figure of 4 line plots (300 points each) saved as PNG and
SVG: the report's cost is mostly Matplotlib's text layout, so its ratio to the baseline
changes much less with the machine and its load than the seconds do. Reports best-of-N
seconds, the ratio, and the report's own split (``ReportFiles.timings``).

Usage::

    python benchmarks/bench_report.py [--repeat 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np


def calibrated_case():
    from kalibrot_pin.data import perturb_model, simulate_measurements
    from kalibrot_pin.model import DHModel
    from kalibrot_pin.solvers import calibrate

    p = np.pi / 2
    nominal = DHModel(
        [
            [0.089, 0, 0, p],
            [0, 0, -0.425, 0],
            [0, 0, -0.392, 0],
            [0.109, 0, 0, p],
            [0.095, 0, 0, -p],
            [0.082, 0, 0, 0],
        ],
        "rrrrrr",
        hayati=(False, False, True, False, False, False),
        name="ur5_like",
    )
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    ap.add_argument("--json", type=Path, help="write the figures to this JSON file")
    args = ap.parse_args()
    from kalibrot_pin.report import write_report

    result, train, test, truth = calibrated_case()
    best_base = best_report = np.inf
    split: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        baseline_figure(Path(tmp))  # warm-up: imports, font cache
        for i in range(args.repeat):
            t0 = time.perf_counter()
            baseline_figure(Path(tmp))
            best_base = min(best_base, time.perf_counter() - t0)
            t0 = time.perf_counter()
            files = write_report(Path(tmp) / f"rep{i}", result, train, test, true_parameters=truth)
            dt = time.perf_counter() - t0
            if dt < best_report:
                best_report, split = dt, dict(files.timings)
    out = {
        "report_s": best_report,
        "baseline_figure_s": best_base,
        "report_in_baseline_figures": best_report / best_base,
        "report_timings_s": split,
    }
    print(json.dumps(out, indent=1))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()

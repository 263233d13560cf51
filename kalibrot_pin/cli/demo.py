"""The bundled example: a UR5 measured by a laser tracker, calibrated end to end.

Everything is generated here (no data files ship with the package): the "true" robot is
the example-robot-data UR5 with its joint origins off by about 1 mm and 0.15 deg and its
joint zero offsets off by about 0.2 deg; a tracker of unknown pose measures a marker 10 cm
from the flange with 0.05 mm noise at 300 training and 100 test configurations. The demo
calibrates the nominal URDF on the training set and writes, into one folder:

* ``train.csv``, ``test.csv``: the measurements (the CSV format of ``docs/formats.md``);
* ``ur5_true.urdf``: the simulated true robot, for comparison;
* ``ur5_calibrated.urdf``: the calibrated URDF (meshes untouched, joint origins patched);
* ``result.json``: the result (``kalibrot-pin/result@1``);
* ``report/index.html``: the report (plots and the 3-D scene), unless disabled.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from kalibrot_pin.cli._common import examples
from kalibrot_pin.exceptions import OutputError
from kalibrot_pin.files import OutputTransaction

NOISE = 5e-5  # 0.05 mm
MARKER = (0.01, -0.02, 0.1)  # 10 cm from the flange [m]
FRAME_XYZ = (2.1, -0.6, 0.35)  # the tracker 2 m away [m]
FRAME_RPY = (0.02, -0.03, 2.4)  # [rad]
OUTPUTS = ("train.csv", "test.csv", "ur5_true.urdf", "ur5_calibrated.urdf", "result.json", "report")


def run_demo(
    out: str | os.PathLike[str] = "kalibrot-demo",
    *,
    force: bool = False,
    solver: str = "pinv",
    report: bool = True,
    seed: int = 7,
) -> str:
    """Simulate, calibrate and export the UR5 example; returns a printable summary.

    Args:
        out: Output folder (created).
        force: Replace the outputs of a previous run in ``out``.
        solver: ``"pinv"`` or ``"qp"``.
        report: Also write the HTML report (plots and meshcat scene).
        seed: Seed of the simulation.

    Raises:
        OutputError: ``out`` already holds demo outputs and ``force`` is False, or an output
            cannot be written (then none is).
    """
    folder = Path(out)
    existing = [name for name in OUTPUTS if os.path.lexists(folder / name)]
    if existing and not force:
        raise OutputError(
            f"{folder} already holds {', '.join(existing)}; pass --force to replace them"
        )
    with OutputTransaction(force=force, hint="--force") as tx:
        for name in OUTPUTS:
            if name == "report":
                if report:
                    tx.add_directory(folder / name, label="--out", parents=True)
            else:
                tx.add_file(folder / name, label="--out", parents=True)
        tx.reserve()  # before the work
        summary = _run_demo(folder, solver, report, seed, tx)
        tx.commit()
    return summary


def _run_demo(folder: Path, solver: str, report: bool, seed: int, tx: OutputTransaction) -> str:
    from kalibrot_pin.cli._common import _Robot
    from kalibrot_pin.cli._outputs import result_payload
    from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
    from kalibrot_pin.data.csv import write_measurements
    from kalibrot_pin.geometry import matrix_from_rpy, transform
    from kalibrot_pin.solvers import calibrate
    from kalibrot_pin.urdf import load_robot_chain, write_calibrated_urdf

    rng = np.random.default_rng(seed)
    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, rng=rng)
    frame = transform(matrix_from_rpy(np.array(FRAME_RPY)), np.array(FRAME_XYZ))
    marker = [np.array(MARKER)]
    data = {}
    for name, m in (("train", 300), ("test", 100)):
        q = random_configurations(chain.model, m, rng)
        data[name] = simulate_measurements(
            true, q, measurement_frame=frame, markers=marker, noise_position=NOISE, rng=rng
        )
        write_measurements(folder / f"{name}.csv", data[name], transaction=tx)
    write_calibrated_urdf(chain, true, folder / "ur5_true.urdf", transaction=tx)
    result = calibrate(chain.model, data["train"], test=data["test"], solver=solver)
    write_calibrated_urdf(
        chain,
        result.model,
        folder / "ur5_calibrated.urdf",
        markers=list(result.markers),
        transaction=tx,
    )
    robot = _Robot(chain.model, chain=chain, source="robot:ur5")
    payload = result_payload(result, robot, data=data["train"])
    tx.write_text(folder / "result.json", json.dumps(payload, indent=1, allow_nan=False) + "\n")
    if report:
        from kalibrot_pin.report import write_report
        from kalibrot_pin.viewer import urdf_scene_robots

        nominal_scene, calibrated_scene = urdf_scene_robots(chain, result.model)
        write_report(
            folder / "report",
            result,
            data["train"],
            data["test"],
            chain=chain,
            nominal_scene=nominal_scene,
            calibrated_scene=calibrated_scene,
            transaction=tx,
        )
    floor = NOISE * math.sqrt(3.0)
    test_rms = float("nan")
    if result.test_errors is not None and result.test_errors.position_rms is not None:
        test_rms = result.test_errors.position_rms
    lines = [
        "kalibrot-pin demo: UR5 (example-robot-data), laser tracker of unknown pose, marker 10 cm",
        f"  true robot off by ~1 mm / 0.15 deg (joint offsets ~0.2 deg); noise {NOISE * 1e3:.3f} mm",
        result.summary(),
        f"  held-out position RMS {test_rms * 1e3:.4f} mm vs noise floor {floor * 1e3:.4f} mm "
        f"(ratio {test_rms / floor:.3f})",
    ]
    return "\n".join(lines)


EXAMPLES = (
    "kalibrot-pin demo --out my-demo --no-report",
    "kalibrot-pin demo --out my-demo --no-report --solver qp --force",
    "kalibrot-pin demo --out kalibrot-demo  # exits 2: the folder holds a demo (--force "
    "replaces it)",
)
"""The command lines that end ``demo --help`` (run by tests/test_help_examples.py)."""


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``demo`` command to ``sub``."""
    demo = sub.add_parser(
        "demo",
        help="calibrate the bundled example end to end",
        description="Simulate a UR5 (example-robot-data) off by ~1 mm and 0.2 deg, measured by a "
        "laser tracker of unknown pose with a marker 10 cm from the flange; calibrate it and write "
        "the data, the calibrated URDF, RESULT.json and the report into --out.",
        **examples(*EXAMPLES),
    )
    demo.add_argument("--out", type=Path, default=Path("kalibrot-demo"), metavar="DIR")
    demo.add_argument("--solver", choices=("pinv", "qp"), default="pinv")
    demo.add_argument("--no-report", action="store_true", help="skip the HTML report")
    demo.add_argument("--force", action="store_true", help="replace a previous demo in --out")
    demo.set_defaults(func=_cmd_demo)


def _cmd_demo(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    summary = run_demo(args.out, force=args.force, solver=args.solver, report=not args.no_report)
    print(summary)
    print(f"demo finished in {time.perf_counter() - t0:.1f} s; outputs in {args.out}/")
    return 0

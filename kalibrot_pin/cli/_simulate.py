"""``kalibrot-pin simulate``: a simulated measurement CSV (and the true robot)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import (
    _add_robot_options,
    _floats,
    _load_robot,
    _Robot,
    examples,
    integer,
    number,
)
from kalibrot_pin.files import OutputTransaction

EXAMPLES = (
    "kalibrot-pin simulate --robot ur5 --samples 50 --perturb --out sim.csv --true-out "
    "sim_true.urdf",
    "kalibrot-pin simulate --robot panda --tip panda_hand --samples 50 --orientation "
    "--orientation-noise 1e-3 --out panda.csv",
    "kalibrot-pin simulate --robot ur5 --protocol paper --length-unit mm --out paper_mm.csv",
)
"""The command lines that end ``simulate --help`` (run by tests/test_help_examples.py)."""


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``simulate`` command to ``sub``."""
    sim = sub.add_parser(
        "simulate",
        help="write a simulated measurement CSV",
        description="Simulate measurements of a (optionally perturbed) robot: the Kalibrot paper's "
        "protocol or random configurations, noise, an unknown sensor frame and a marker.",
        **examples(*EXAMPLES),
    )
    _add_robot_options(sim, trees=False)
    sim.add_argument("--out", type=Path, required=True, metavar="DATA.csv")
    sim.add_argument("--protocol", choices=("random", "paper"), default="random")
    sim.add_argument(
        "--samples", type=integer, default=300, help="random configurations (default 300)"
    )
    sim.add_argument(
        "--noise", type=number, default=5e-5, help="position noise std [m] (default 5e-5)"
    )
    sim.add_argument("--orientation", action="store_true", help="also measure the orientation")
    sim.add_argument(
        "--orientation-noise", type=number, default=0.0, help="orientation noise std [rad]"
    )
    sim.add_argument(
        "--frame",
        metavar="X,Y,Z,R,P,Y",
        help="sensor frame: pose of the robot's world frame (the URDF root link) in the sensor "
        "[m, rad]",
    )
    sim.add_argument("--marker", metavar="X,Y,Z", help="marker position in the tip frame [m]")
    sim.add_argument(
        "--perturb", action="store_true", help="simulate a perturbed 'true' robot (~1 mm, 0.15 deg)"
    )
    sim.add_argument(
        "--true-out", type=Path, metavar="FILE", help="write the true robot (URDF or DH JSON)"
    )
    sim.add_argument("--length-unit", choices=("m", "cm", "mm"), default="m")
    sim.add_argument("--seed", type=integer, default=0)
    sim.add_argument("--force", action="store_true", help="replace existing outputs")
    sim.set_defaults(func=_cmd_simulate)


def _cmd_simulate(args: argparse.Namespace) -> int:
    with OutputTransaction(force=args.force, hint="--force") as tx:
        return _simulate(args, tx)


def _simulate(args: argparse.Namespace, tx: OutputTransaction) -> int:
    import numpy as np

    from kalibrot_pin.data import perturb_model, simulate_measurements
    from kalibrot_pin.data.csv import write_measurements

    robot = _load_robot(args, trees=False)
    chain_urdf = robot.chain.urdf_path if robot.chain is not None else None
    tx.add_inputs([*robot.inputs, chain_urdf])
    tx.add_file(args.out, label="--out")
    tx.add_file(args.true_out, label="--true-out")
    tx.reserve()  # before the simulation
    rng = np.random.default_rng(args.seed)
    model = robot.model
    true = perturb_model(model, rng=rng) if args.perturb else model
    q = _configurations(args, model, rng)
    frame, markers = _frame(args), _markers(args)
    data = simulate_measurements(
        true,
        q,
        measurement_frame=frame,
        markers=markers,
        orientation=args.orientation,
        noise_position=args.noise,
        noise_orientation=args.orientation_noise,
        rng=rng,
    )
    write_measurements(args.out, data, length_unit=args.length_unit, transaction=tx)
    if args.true_out is not None:
        _write_true(robot, true, args.true_out, tx)
    tx.commit()
    print(
        f"wrote {args.out}: {data.n_samples} configurations, {data.n_markers} marker(s)"
        + (", orientation" if data.has_orientation else "")
    )
    if args.true_out is not None:
        print(f"wrote {args.true_out} (the simulated true robot)")
    return 0


def _configurations(args: argparse.Namespace, model: Any, rng: Any) -> Any:
    """The paper's protocol over the joint ranges, or --samples random configurations.

    The paper's ranges are the joint limits when all are finite, else -pi..pi (revolute)
    and 0..0.5 m (prismatic).
    """
    import numpy as np

    from kalibrot_pin.data import random_configurations
    from kalibrot_pin.data.paper import paper_configurations

    if args.protocol != "paper":
        return random_configurations(model, args.samples, rng)
    if model.joint_limits is not None and np.all(np.isfinite(model.joint_limits)):
        lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
    else:
        lo = np.where(model.is_prismatic, 0.0, -np.pi)
        hi = np.where(model.is_prismatic, 0.5, np.pi)
    return paper_configurations(lo, hi)


def _frame(args: argparse.Namespace) -> Any:
    """--frame X,Y,Z,R,P,Y as a 4x4 transform [m, rad], or None."""
    import numpy as np

    from kalibrot_pin.geometry import matrix_from_rpy, transform

    if not args.frame:
        return None
    v = _floats(args.frame, 6, "--frame")
    return transform(matrix_from_rpy(np.array(v[3:])), np.array(v[:3]))


def _markers(args: argparse.Namespace) -> Any:
    """--marker X,Y,Z as the one marker [m], or None."""
    import numpy as np

    if not args.marker:
        return None
    return [np.array(_floats(args.marker, 3, "--marker"))]


def _write_true(robot: _Robot, true: Any, path: Path, tx: OutputTransaction) -> None:
    """--true-out: the simulated true robot, a calibrated-style URDF or a DH model file."""
    if robot.chain is not None:
        from kalibrot_pin.urdf import write_calibrated_urdf

        write_calibrated_urdf(robot.chain, true, path, transaction=tx)
    else:
        from kalibrot_pin.data.model_file import write_dh_model

        write_dh_model(path, true, transaction=tx)

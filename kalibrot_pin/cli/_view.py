"""``kalibrot-pin view``: the nominal and calibrated robot in meshcat, live or as HTML.

With ``--result RESULT.json`` the scene is the calibration's: the measured points of
``--data`` in the robot's (URDF root) frame, ``inv(measurement_frame) · p_sensor``, next to
the calibrated model's predictions ``FK_root_tip(q) · markers[k]`` and the error segments;
fixed points and planes with the predicted ball centres and contacts. RESULT.json is read
and checked as ``evaluate`` does (its robot's tip, base, convention and CSV units are the
defaults). The robots are drawn with the URDF's meshes when they can be loaded (cylinders
otherwise, with a warning saying so). The live server listens on loopback unless ``--host``
says otherwise and never outlives the command.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from kalibrot_pin.cli._common import (
    LENGTH_UNIT_CHOICES,
    _add_robot_options,
    _calibrated_tip_chain,
    _load_robot,
    _read_data,
    _require_file,
    examples,
)
from kalibrot_pin.cli._evaluate import (
    MATCH_TOL,
    _agree,
    _check_chains,
    _load_given_robot,
    _max_pose_gap,
)
from kalibrot_pin.cli._view_plan import is_plan_view, plan_view_scene
from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.files import OutputTransaction

DEFAULT_HOST = "127.0.0.1"
WILDCARD_HOSTS = ("", "0.0.0.0", "::", "*")
"""Hosts that mean every interface (a warning says so)."""

if TYPE_CHECKING:
    from kalibrot_pin.results import SavedResult

EXAMPLES = (
    "kalibrot-pin view --robot ur5 --result kalibrot-demo/result.json --data "
    "kalibrot-demo/test.csv --html scene.html",
    "kalibrot-pin view --robot ur5 --calibrated kalibrot-demo/ur5_calibrated.urdf --cylinders "
    "--html robots.html",
    "kalibrot-pin plan --robot ur5 --count 20 --pool 500 --out poses.csv --result plan.json",
    "kalibrot-pin view --robot ur5 --data poses.csv --plan plan.json --cylinders --html plan.html",
)
"""The command lines that end ``view --help`` (run by tests/test_help_examples.py; each
writes a static --html scene: without it, view serves the scene until interrupted)."""


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``view`` command to ``sub``."""
    view = sub.add_parser(
        "view",
        help="show the nominal and calibrated robot in meshcat",
        description="Serve a meshcat scene (prints the URL, opens nothing by default; the "
        "server listens on 127.0.0.1 unless --host says otherwise) or write a "
        "self-contained HTML file with --html. With --result, the measured points of "
        "--data are drawn in the robot's frame with the calibrated model's predictions and "
        "the error segments. The robots are drawn with the URDF's meshes when they load.",
        **examples(*EXAMPLES),
    )
    _add_robot_options(view)
    view.set_defaults(convention=None)  # None: RESULT.json's, or standard
    view.add_argument(
        "--calibrated",
        type=Path,
        metavar="CALIBRATED.urdf",
        help="the calibrated URDF (default with --result: RESULT.json's model)",
    )
    view.add_argument(
        "--result",
        type=Path,
        metavar="RESULT.json",
        help="the calibration's result: measurement frame, markers, fixed points, planes",
    )
    view.add_argument(
        "--data",
        type=Path,
        metavar="DATA.csv",
        help="step through these configurations (a measurement CSV, or joint values only: "
        "what `plan` writes)",
    )
    view.add_argument(
        "--plan",
        type=Path,
        metavar="PLAN.json",
        help="a plan (`plan --result`): its configurations (unless --data), with the marker, "
        "sockets or planes it assumed",
    )
    view.add_argument(
        "--length-unit",
        choices=LENGTH_UNIT_CHOICES,
        help="unit of the CSV positions (default: RESULT.json's units.input_length_unit, or m)",
    )
    view.add_argument("--use-markers", metavar="LIST", help="CSV marker numbers to use")
    view.add_argument(
        "--cylinders",
        action="store_true",
        help="draw the robots as cylinders between DH frames, not with the URDF's meshes",
    )
    view.add_argument(
        "--html", type=Path, metavar="FILE", help="write a static HTML scene instead of serving"
    )
    view.add_argument("--open", action="store_true", help="open a browser on the live scene")
    view.add_argument(
        "--host",
        default=DEFAULT_HOST,
        metavar="ADDRESS",
        help="address the live server listens on (default 127.0.0.1, this machine only; "
        "0.0.0.0 or :: for every interface)",
    )
    view.add_argument("--force", action="store_true")
    view.set_defaults(func=_cmd_view)


def _calibrated_chain(args: argparse.Namespace, robot: Any) -> Any:
    """The chain of --calibrated, to the tip that carries the calibrated tool."""
    from kalibrot_pin.urdf import dh_from_urdf

    _require_file(args.calibrated, "--calibrated")
    chain = robot.chain
    tip = chain.tip if chain is not None else args.tip
    if tip is None:
        raise ProblemError("--tip FRAME is required with --calibrated")
    base = chain.base_link if chain is not None else args.base
    options = _calibrated_options(args, chain)
    if chain is not None:
        text = args.calibrated.read_text(encoding="utf-8", errors="replace")
        found = _calibrated_tip_chain(args.calibrated, text, chain, base, **options)
        if found is not None:
            return found
    return dh_from_urdf(args.calibrated, tip, base, **options)


def _calibrated_options(args: argparse.Namespace, chain: Any) -> dict[str, Any]:
    """The package directories and DH convention of the --calibrated URDF's chain."""
    dirs = list(getattr(chain, "package_dirs", ())) + [str(d) for d in args.package_dir]
    convention = chain.model.convention if chain is not None else (args.convention or "standard")
    return {"package_dirs": dirs, "convention": convention}


def _check_calibrated(args: argparse.Namespace, cal: Any, saved: SavedResult, q: Any) -> None:
    """--calibrated must be the calibrated model of --result (the predictions use the latter)."""
    import math

    if tuple(cal.model.joint_names) != tuple(saved.model.joint_names):
        raise ProblemError(
            f"--calibrated {args.calibrated} has joints {list(cal.model.joint_names)} but "
            f"{args.result}: model.joint_names are {list(saved.model.joint_names)}"
        )
    dp, dr = _max_pose_gap(cal.model, saved.model, q)
    if dp > MATCH_TOL or dr > MATCH_TOL:
        raise ProblemError(
            f"--calibrated {args.calibrated} is not the calibrated model of {args.result}: "
            f"their tip poses differ by up to {dp * 1e3:.4g} mm and {math.degrees(dr):.4g} deg; "
            "give the URDF written with this result, or leave --calibrated out"
        )


def _sample_q(model: Any) -> Any:
    """A few configurations within the joint limits (for model comparisons without data)."""
    import numpy as np

    from kalibrot_pin.data import random_configurations

    return np.vstack([np.zeros(model.n_joints), random_configurations(model, 8, rng=0)])


def _cmd_view(args: argparse.Namespace) -> int:
    with OutputTransaction(force=args.force, hint="--force") as tx:
        return _view(args, tx)


def _view(args: argparse.Namespace, tx: OutputTransaction) -> int:
    saved, robot = _view_robot(args)
    if args.html is not None:
        _reserve_html(args, robot, tx)
    from kalibrot_pin import viewer

    cal_chain = _calibrated_chain(args, robot) if args.calibrated is not None else None
    data, data_error = _measurements(args, robot, saved)
    if saved is None and is_plan_view(args, data_error):
        scene = plan_view_scene(
            viewer, args, robot, _scene_robots(viewer, args, robot, None, None)[0]
        )
    else:
        if saved is not None:
            _check_view_inputs(args, robot, saved, data, cal_chain)
        scene = _scene(viewer, args, robot, cal_chain, saved, data)
    if args.html is None:
        return _serve(scene, args)
    scene.write_html(args.html, transaction=tx)
    tx.commit()
    print(f"wrote {args.html}")
    return 0


def _measurements(
    args: argparse.Namespace, robot: Any, saved: SavedResult | None
) -> tuple[Any, DatasetError | None]:
    """--data as measurements, or (None, why not) for a file a plan's view can show."""
    if args.data is None or (saved is None and args.plan is not None):
        return None, None
    try:
        return _read_data(args.data, robot, args, "--data"), None
    except DatasetError as err:
        if saved is not None or not is_plan_view(args, err):
            raise
        return None, err


def _view_robot(args: argparse.Namespace) -> tuple[SavedResult | None, Any]:
    """(RESULT.json or None, the robot): with --result, its tip, base, units by default."""
    if args.result is None:
        args.convention = args.convention or "standard"
        return None, _load_robot(args)
    from kalibrot_pin.results import read_result

    saved = read_result(args.result)
    if saved.chains:
        _tree_options(args, saved.payload)
    args.length_unit = _agree(
        args.length_unit,
        saved.length_unit,
        "--length-unit",
        args.result,
        "units.input_length_unit",
    )
    args.angle_unit = saved.angle_unit
    robot = _load_given_robot(args, saved)
    assert robot is not None  # a robot option is required
    return saved, robot


def _reserve_html(args: argparse.Namespace, robot: Any, tx: OutputTransaction) -> None:
    """Check and reserve --html before the scene is built (no input may be the output)."""
    chain_urdf = robot.chain.urdf_path if robot.chain is not None else None
    tx.add_inputs([*robot.inputs, chain_urdf, args.calibrated, args.data, args.result])
    tx.add_file(args.html, label="--html")
    tx.reserve()


def _check_view_inputs(
    args: argparse.Namespace, robot: Any, saved: SavedResult, data: Any, cal_chain: Any
) -> None:
    """The robot, --calibrated and --data must be those of RESULT.json."""
    q = data.q if data is not None else _sample_q(robot.model)
    if data is not None:
        _check_chains(args, robot, saved, data)
    elif tuple(robot.model.joint_names) != tuple(saved.model.joint_names):
        raise ProblemError(
            f"the robot's joints {list(robot.model.joint_names)} are not those of "
            f"{args.result}: model.joint_names are {list(saved.model.joint_names)}"
        )
    if cal_chain is not None:
        _check_calibrated(args, cal_chain, saved, q)
    if data is not None and data.n_markers != len(saved.markers) and data.n_markers:
        raise ProblemError(
            f"--data {args.data} has {data.n_markers} markers but --result {args.result} "
            f"has {len(saved.markers)} (choose them with --use-markers)"
        )


def _scene(
    viewer: Any,
    args: argparse.Namespace,
    robot: Any,
    cal_chain: Any,
    saved: SavedResult | None,
    data: Any,
) -> Any:
    """The calibration's scene (--result), or the robots stepping through --data."""
    nominal, calibrated = _scene_robots(viewer, args, robot, cal_chain, saved)
    if saved is None:
        return _plain_scene(viewer, args, nominal, calibrated, data)
    setup = viewer.CalibratedSetup(
        model=saved.model,
        measurement_frame=saved.frame,
        markers=tuple(saved.markers),
        points=dict(saved.points),
        planes=dict(saved.planes),
        sensor_model=saved.chains.get("sensor"),
        branches={c: m for c, m in saved.chains.items() if c != "sensor"},
        # joint compliance: the calibrated robot drawn at q + c tau(q), as it predicts
        compliance=[saved.compliance[j] for j in saved.model.joint_names]
        if saved.compliance
        else None,
        gravity=saved.gravity(),
    )
    return viewer.calibration_scene(nominal, calibrated, setup, data)


def _scene_robots(
    viewer: Any, args: argparse.Namespace, robot: Any, cal_chain: Any, saved: SavedResult | None
) -> tuple[Any, Any]:
    """The nominal and calibrated robots drawn: URDF meshes when possible, else DH models."""
    calibrated = (
        cal_chain.model if cal_chain is not None else saved.model if saved is not None else None
    )
    others = _saved_others(robot, saved)
    if robot.chain is None or (args.cylinders and not others):
        return robot.model, calibrated
    return viewer.urdf_scene_robots(
        robot.chain,
        cal_chain if cal_chain is not None else calibrated,
        package_dirs=[str(d) for d in args.package_dir],
        others=others,
        meshes=not args.cylinders,
    )


def _plain_scene(
    viewer: Any, args: argparse.Namespace, nominal: Any, calibrated: Any, data: Any
) -> Any:
    """Without --result: the robots, and --data's configurations and points (sensor frame)."""
    options: dict[str, Any] = {}
    if data is not None:
        options["q"] = data.q
        if data.n_markers:
            options["measured"] = data.points
            print(
                f"kalibrot-pin: warning: {args.data}: the measured points are drawn in "
                "the sensor's frame, not the robot's; give --result RESULT.json to "
                "place them on the robot",
                file=sys.stderr,
            )
    return viewer.show_calibration(nominal, calibrated, **options)


def _tree_options(args: argparse.Namespace, payload: Any) -> None:
    """A RESULT.json of a tree: its sensor link / branch tips become --sensor / --tip."""
    info = payload.get("robot") if isinstance(payload, dict) else None
    info = info if isinstance(info, dict) else {}
    _check_tree_robot_options(args)
    sensor = info.get("sensor")
    if isinstance(sensor, dict):
        link = _sensor_link(args, sensor)
        args.sensor = _agree(args.sensor, link, "--sensor", args.result, "robot.sensor.link")
    branches = info.get("branches")
    if isinstance(branches, dict) and branches:
        tips = ",".join(str(t) for t in branches)
        args.tip = _agree(args.tip, tips, "--tip", args.result, "robot.branches")


def _check_tree_robot_options(args: argparse.Namespace) -> None:
    """A tree is drawn from the robot's URDF and RESULT.json alone."""
    if args.dh is not None or (args.urdf is None and args.robot is None):
        raise ProblemError(
            f"--result {args.result} calibrates several chains: give the robot's URDF "
            "(--urdf FILE or --robot NAME) to draw them"
        )
    if args.calibrated is not None:
        raise ProblemError(
            f"--result {args.result} calibrates several chains: the calibrated robot is "
            "rebuilt from it; drop --calibrated"
        )


def _sensor_link(args: argparse.Namespace, sensor: dict[str, Any]) -> str:
    """RESULT.json's robot.sensor.link, checked."""
    link = sensor.get("link")
    if not isinstance(link, str) or not link:
        raise ProblemError(f"--result {args.result}: robot.sensor.link must be a link name")
    return link


def _saved_others(robot: Any, saved: SavedResult | None) -> list[tuple[Any, ...]]:
    """The sensor chain or the branches of a tree, with RESULT.json's calibrated models."""
    if saved is None or not saved.chains:
        return []
    out: list[tuple[Any, ...]] = []
    if robot.sensor_chain is not None:
        out.append((robot.sensor_chain, saved.chains["sensor"]))
    for k, (tip, chain) in enumerate((robot.branches or {}).items()):
        out.append((chain, saved.chains[tip], saved.markers[k : k + 1]))
    return out


def _serve(scene: Any, args: argparse.Namespace) -> int:
    """Serve ``scene`` until Ctrl-C, SIGTERM or SIGHUP; the server never outlives us."""

    def _stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    live = scene.serve(open=args.open, host=args.host)
    stops = [signal.SIGTERM] + ([signal.SIGHUP] if hasattr(signal, "SIGHUP") else [])
    previous = {s: signal.signal(s, _stop) for s in stops}  # `kill` stops the server too
    try:
        if args.host.strip() in WILDCARD_HOSTS:
            print(
                f"kalibrot-pin: warning: --host {args.host or '(empty)'}: the viewer listens on "
                "every interface; anyone who can reach this machine can open the scene",
                file=sys.stderr,
            )
        print(f"meshcat scene at {live.url} (Ctrl-C to stop)", flush=True)
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        live.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0

"""``kalibrot-pin view``: the nominal and calibrated robot in meshcat, live or as HTML."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import (
    _add_robot_options,
    _load_robot,
    _read_data,
    _require_file,
)
from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.files import OutputTransaction


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``view`` command to ``sub``."""
    view = sub.add_parser(
        "view",
        help="show the nominal and calibrated robot in meshcat",
        description="Serve a meshcat scene (prints the URL, opens nothing by default) or write a "
        "self-contained HTML file with --html.",
    )
    _add_robot_options(view)
    view.add_argument("--calibrated", type=Path, metavar="CALIBRATED.urdf")
    view.add_argument(
        "--data", type=Path, metavar="DATA.csv", help="step through these configurations"
    )
    view.add_argument("--length-unit", choices=("m", "cm", "mm"), default="m")
    view.add_argument(
        "--html", type=Path, metavar="FILE", help="write a static HTML scene instead of serving"
    )
    view.add_argument("--open", action="store_true", help="open a browser on the live scene")
    view.add_argument("--force", action="store_true")
    view.set_defaults(func=_cmd_view)


def _cmd_view(args: argparse.Namespace) -> int:
    with OutputTransaction(force=args.force, hint="--force") as tx:
        return _view(args, tx)


def _view(args: argparse.Namespace, tx: OutputTransaction) -> int:
    robot = _load_robot(args)
    if args.html is not None:
        chain_urdf = robot.chain.urdf_path if robot.chain is not None else None
        tx.add_inputs([*robot.inputs, chain_urdf, args.calibrated, args.data])
        tx.add_file(args.html, label="--html")
        tx.reserve()  # before the scene is built
    from kalibrot_pin import viewer

    nominal: Any = robot.model
    calibrated: Any = None
    options: dict[str, Any] = {}
    if args.calibrated is not None:
        from kalibrot_pin.urdf import dh_from_urdf

        _require_file(args.calibrated, "--calibrated")
        tip = robot.chain.tip if robot.chain is not None else args.tip
        if tip is None:
            raise ProblemError("--tip FRAME is required with --calibrated")
        base = robot.chain.base_link if robot.chain is not None else args.base
        cal_chain = dh_from_urdf(
            args.calibrated, tip, base, package_dirs=list(getattr(robot.chain, "package_dirs", ()))
        )
        calibrated = cal_chain.model
    if args.data is not None:
        data = _read_data(args.data, robot, args, "--data")
        options["q"] = data.q
        options["measured"] = data.points
    if args.html is not None:
        viewer.write_static_html(args.html, nominal, calibrated, transaction=tx, **options)
        tx.commit()
        print(f"wrote {args.html}")
        return 0
    import signal

    def _stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    live = viewer.start_viewer(nominal, calibrated, open=args.open, **options)
    previous = signal.signal(signal.SIGTERM, _stop)  # `kill` stops the server too
    print(f"meshcat scene at {live.url} (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        live.close()
        signal.signal(signal.SIGTERM, previous)
    return 0

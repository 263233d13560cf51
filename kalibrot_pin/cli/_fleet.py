"""``kalibrot-pin fleet``: calibrate many robots, and see which ones drift.

Subcommands: ``simulate`` (a simulated fleet folder), ``check`` (validate a fleet folder),
``calibrate`` (every campaign, resumable, on local processes or a Dask cluster) and
``drift`` (each robot's calibrations compared campaign to campaign). The library does the
work (:mod:`kalibrot_pin.fleet`); this module parses, prints and chooses exit codes.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import examples, integer, number
from kalibrot_pin.exceptions import ProblemError

EXIT_SOME_NOT_CALIBRATED = 1
"""``fleet calibrate``: some campaigns were refused or failed (the others are written)."""
EXIT_INVALID = 2
"""``fleet check``: some campaign is invalid (and every command: bad input)."""
PROGRESS_EVERY = 2.0
"""Seconds between two progress lines of ``fleet calibrate`` on stderr."""


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``fleet`` command and its subcommands to ``sub``."""
    fleet = sub.add_parser(
        "fleet",
        help="calibrate a fleet of robots (local processes or Dask) and find which ones drift",
        description="A fleet folder is FLEET/<robot id>/<campaign>/, each campaign a dataset\n"
        "folder (docs/fleet.md). Calibrate every campaign as 'kalibrot-pin calibrate\n"
        "--dataset' would, resumably, on local processes or a Dask cluster; then compare\n"
        "each robot's calibrations campaign to campaign.",
        **examples(
            "kalibrot-pin fleet simulate FLEET --robots 3 --campaigns 2",
            "kalibrot-pin fleet calibrate FLEET --out RESULTS --workers 2",
            "kalibrot-pin fleet drift RESULTS --html drift.html",
        ),
    )
    fsub = fleet.add_subparsers(dest="fleet_command", metavar="SUBCOMMAND")
    _add_simulate(fsub)
    _add_check(fsub)
    _add_calibrate(fsub)
    _add_drift(fsub)
    fleet.set_defaults(func=lambda _args: _no_subcommand(fleet))


def _no_subcommand(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 0


def _add_simulate(fsub: argparse._SubParsersAction[Any]) -> None:
    p = fsub.add_parser(
        "simulate",
        help="write a simulated fleet folder (to try the fleet commands)",
        description="Write a simulated fleet FLEET/<robot>/<campaign>/: example-robot-data\n"
        "arms, each perturbed on its own (about 1 mm and 0.15 deg), measured by a tracker\n"
        "set up anew every campaign; optionally a fraction of the campaigns corrupted\n"
        "(unit slip, swapped joint columns, another robot) and of the robots drifting\n"
        "before their last campaign. The truth is in FLEET/simulation.json.",
        **examples(
            "kalibrot-pin fleet simulate FLEET --robots 3 --campaigns 2",
            "kalibrot-pin fleet simulate STUDY --robots 12 --campaigns 3 --corrupt 0.05 "
            "--drift 0.1 --points 300",
        ),
    )
    p.add_argument("fleet", type=Path, metavar="FLEET", help="the fleet folder to write")
    p.add_argument("--robots", type=integer, default=3, help="number of robots (default 3)")
    p.add_argument("--campaigns", type=integer, default=2, help="campaigns per robot (default 2)")
    p.add_argument(
        "--points", type=integer, default=100, help="configurations per campaign (default 100)"
    )
    p.add_argument("--noise", type=number, default=5e-5, help="position noise std [m] (5e-5)")
    p.add_argument("--corrupt", type=number, default=0.0, help="fraction of corrupted campaigns")
    p.add_argument("--drift", type=number, default=0.0, help="fraction of drifting robots")
    p.add_argument(
        "--types",
        default="ur5,panda,kinova",
        help="robot types, in turn (default ur5,panda,kinova)",
    )
    p.add_argument("--seed", type=integer, default=0, help="seed (default 0)")
    p.add_argument("--force", action="store_true", help="replace a fleet folder it wrote before")
    p.set_defaults(func=_cmd_simulate)


def _add_check(fsub: argparse._SubParsersAction[Any]) -> None:
    p = fsub.add_parser(
        "check",
        help="validate a fleet folder (its layout and every campaign's dataset)",
        description="Validate a fleet folder: the layout FLEET/<robot>/<campaign>/, every\n"
        "campaign loaded as 'kalibrot-pin datasets' does (robot and measurements), and\n"
        "the campaigns of each robot describing the same robot. One line per campaign;\n"
        "exit 2 if any is invalid.",
        **examples(
            "kalibrot-pin fleet simulate FLEET --robots 3 --campaigns 2",
            "kalibrot-pin fleet check FLEET",
            "kalibrot-pin fleet check FLEET --json",
        ),
    )
    p.add_argument("fleet", type=Path, metavar="FLEET")
    p.add_argument("--json", action="store_true", help="print the checks as JSON")
    p.set_defaults(func=_cmd_check)


def _add_calibrate(fsub: argparse._SubParsersAction[Any]) -> None:
    p = fsub.add_parser(
        "calibrate",
        help="calibrate every campaign of a fleet (resumable; local processes or Dask)",
        description="Calibrate every campaign of FLEET as 'kalibrot-pin calibrate --dataset'\n"
        "would, into RESULTS/<robot>/<campaign>/ (calibrated.urdf, result.json,\n"
        "calibrate.log, campaign.json), each campaign one transaction, and write the\n"
        "summary RESULTS/fleet.json (kalibrot-pin/fleet@1). A campaign whose inputs\n"
        "(files, options, version) did not change is not computed again (--force: all).\n"
        "Runs on local processes (Dask's local cluster, or a process pool without Dask)\n"
        "or, with --scheduler, on a Dask cluster whose workers see FLEET and RESULTS at\n"
        "the same paths. Progress on stderr.\n\n"
        "exit status: 0 every campaign calibrated; 1 some were refused or failed (see\n"
        "RESULTS/fleet.json; the others are written); 2 bad input (nothing run).",
        **examples(
            "kalibrot-pin fleet simulate FLEET --robots 3 --campaigns 2",
            "kalibrot-pin fleet calibrate FLEET --out RESULTS --workers 2",
            "kalibrot-pin fleet calibrate FLEET --out RESULTS --workers 2 --force --quiet",
        ),
    )
    p.add_argument("fleet", type=Path, metavar="FLEET")
    p.add_argument("--out", type=Path, required=True, metavar="RESULTS", help="results folder")
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--workers", type=integer, metavar="N", help="local worker processes (default: the CPUs)"
    )
    g.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="run on the Dask cluster of this scheduler (dask scheduler / dask worker)",
    )
    p.add_argument("--force", action="store_true", help="calibrate every campaign again")
    p.add_argument("--quiet", action="store_true", help="no progress and no summary")
    p.set_defaults(func=_cmd_calibrate)


def _add_drift(fsub: argparse._SubParsersAction[Any]) -> None:
    p = fsub.add_parser(
        "drift",
        help="compare each robot's calibrations campaign to campaign: which ones drift",
        description="For each robot of RESULTS, compare its calibrated campaigns in order:\n"
        "every joint origin and zero offset change (mm, deg) with its std, the predicted\n"
        "tip change over fixed reference configurations (max and RMS), and one\n"
        "chi-square test over the robot's identifiable parameters at --false-alarm per\n"
        "robot and campaign pair (docs/fleet.md). A pair is flagged 'drifted' by the\n"
        "test, or when the tip moves by more than --tolerance.",
        **examples(
            "kalibrot-pin fleet simulate FLEET --robots 3 --campaigns 2",
            "kalibrot-pin fleet calibrate FLEET --out RESULTS --workers 2",
            "kalibrot-pin fleet drift RESULTS --html drift.html --tolerance 0.5",
            "kalibrot-pin fleet drift RESULTS --json",
        ),
    )
    p.add_argument("results", type=Path, metavar="RESULTS")
    p.add_argument("--json", action="store_true", help="print the drift as JSON (SI units)")
    p.add_argument("--html", type=Path, metavar="PAGE", help="write the fleet's HTML page")
    p.add_argument(
        "--tolerance", type=number, metavar="MM", help="flag a tip change above this [mm]"
    )
    p.add_argument(
        "--false-alarm",
        type=number,
        default=0.01,
        metavar="P",
        help="false-alarm rate of the test per robot and campaign pair (default 0.01)",
    )
    p.add_argument("--force", action="store_true", help="replace the --html page")
    p.set_defaults(func=_cmd_drift)


# ----------------------------------------------------------------------------- simulate, check
def _cmd_simulate(args: argparse.Namespace) -> int:
    from kalibrot_pin.fleet import simulate_fleet

    types = tuple(t.strip() for t in args.types.split(",") if t.strip())
    if not types:
        raise ProblemError("--types: expected robot names such as ur5,panda,kinova")
    sim = simulate_fleet(
        args.fleet, robots=args.robots, campaigns=args.campaigns, points=args.points,
        noise=args.noise, corrupt=args.corrupt, drift=args.drift, types=types,
        seed=args.seed, force=args.force,
    )  # fmt: skip
    print(
        f"wrote {args.fleet}/: {len(sim.robots)} robot(s) x {len(sim.campaigns)} campaign(s) "
        f"of {sim.points} configurations; {len(sim.corrupted)} corrupted, "
        f"{len(sim.drifts)} drifting (the truth: {args.fleet / 'simulation.json'})"
    )
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    from kalibrot_pin.fleet import check_fleet, read_fleet

    checks = check_fleet(args.fleet)
    if args.json:
        print(json.dumps([c.to_dict() for c in checks], indent=1))
    else:
        for c in checks:
            if not c.valid:
                print(f"INVALID {c.campaign.key}: {c.error}")
                continue
            d = c.description or {}
            print(
                f"ok {c.campaign.key}: {d.get('robot')}, {len(d.get('joints', []))} joints; "
                f"{d['train']['samples']} samples"
            )
        for robot in read_fleet(args.fleet).empty_robots:
            print(f"warning: {robot}: no campaign folder", file=sys.stderr)
    bad = sum(not c.valid for c in checks)
    if bad:
        print(
            f"kalibrot-pin: error: {bad} of {len(checks)} campaign(s) are invalid", file=sys.stderr
        )
        return EXIT_INVALID
    return 0


# ----------------------------------------------------------------------------- calibrate
_CALIBRATE_LOCK = threading.Lock()


def calibrate_here(folder: str, urdf: str, result: str) -> tuple[int, str]:
    """Run ``kalibrot-pin calibrate`` on one campaign in this process (a fleet worker).

    The same command as a shell would run (``kalibrot_pin.cli.main``), its stdout and
    stderr captured as the campaign's log; one campaign at a time per process (the
    capture replaces ``sys.stdout``), so give Dask workers one thread each.
    """
    from kalibrot_pin.fleet import calibrate_arguments

    # the package that registers this module, imported by name when a worker runs it
    cli = importlib.import_module("kalibrot_pin.cli")
    buf = io.StringIO()
    with _CALIBRATE_LOCK, contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        code = int(cli.main(calibrate_arguments(folder, urdf, result)))
    return code, buf.getvalue()


class _Reporter:
    """Progress lines on stderr: done / failed / remaining and the rate, every few seconds."""

    def __init__(self) -> None:
        self.last = 0.0

    def __call__(self, p: Any) -> None:
        if p.last is not None and p.last.status != "ok":
            print(f"kalibrot-pin: fleet: {p.last.key} {p.last.status}: {p.last.message}",
                  file=sys.stderr, flush=True)  # fmt: skip
        if self._due(p):
            print(f"kalibrot-pin: fleet: {self.line(p)}", file=sys.stderr, flush=True)

    def _due(self, p: Any) -> bool:
        """The first line, the last one, and one every PROGRESS_EVERY seconds between."""
        now = time.monotonic()
        if p.done == 0 and p.remaining == 0:
            return False
        if p.remaining and p.done and now - self.last < PROGRESS_EVERY:
            return False
        self.last = now
        return True

    @staticmethod
    def line(p: Any) -> str:
        """``12 done (1 not calibrated), 30 remaining, 0.52 campaigns/s, about 58 s left``."""
        left = f", about {_duration(p.remaining / p.rate)} left" if p.rate and p.remaining else ""
        kept = f" ({p.skipped} unchanged, kept)" if p.skipped else ""
        return (
            f"{p.done} done ({p.failed} not calibrated), {p.remaining} remaining{kept}, "
            f"{p.rate:.2f} campaigns/s{left}"
        )


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from kalibrot_pin.fleet import calibrate_fleet

    run = calibrate_fleet(
        args.fleet, args.out, calibrate=calibrate_here, workers=args.workers,
        scheduler=args.scheduler, force=args.force,
        progress=None if args.quiet else _Reporter(),
    )  # fmt: skip
    if not args.quiet:
        _print_run(run)
    return 0 if run.all_ok else EXIT_SOME_NOT_CALIBRATED


def _print_run(run: Any) -> None:
    counts = run.counts()
    kept = len(run.records) - len(run.computed)
    how = (
        f"{len(run.computed)} computed on {run.workers} {run.engine} worker(s) in "
        f"{run.wall_time:.1f} s, {kept} unchanged"
        if run.computed
        else f"nothing computed: {kept} unchanged"
    )
    print(
        f"fleet {run.fleet}: {len(run.records)} campaign(s): {counts['ok']} ok, "
        f"{counts['refused']} refused, {counts['failed']} failed ({how})"
    )
    for r in run.records:
        if r.status != "ok":
            print(f"  {r.status} {r.key}: {r.message}")
    print(f"wrote {run.results / 'fleet.json'}")


# ----------------------------------------------------------------------------- drift
def _cmd_drift(args: argparse.Namespace) -> int:
    from kalibrot_pin.fleet import fleet_drift, format_drift, write_drift_page

    tol = None if args.tolerance is None else args.tolerance * 1e-3
    if args.tolerance is not None and not args.tolerance > 0:
        raise ProblemError(f"--tolerance: expected a number of mm > 0, got {args.tolerance!r}")
    if not 0 < args.false_alarm < 1:
        raise ProblemError(f"--false-alarm: expected a number in (0, 1), got {args.false_alarm!r}")
    drift = fleet_drift(args.results, false_alarm=args.false_alarm, tolerance=tol)
    if args.html is not None:
        write_drift_page(drift, args.html, force=args.force)
    if args.json:
        print(json.dumps(drift.to_dict(), indent=1, allow_nan=False))
    else:
        print(format_drift(drift))
        if args.html is not None:
            print(f"wrote {args.html}")
    return 0

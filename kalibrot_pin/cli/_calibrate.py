"""``kalibrot-pin calibrate``: calibrate a URDF or DH model on measurements.

Its options, the settings a ``--dataset`` folder gives, the run and the K-fold
cross-validation.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import math
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import (
    ANGLE_UNIT_CHOICES,
    EXIT_NOT_A_CALIBRATION,
    EXIT_NOTHING_IDENTIFIED,
    EXIT_WORSE_THAN_NOMINAL,
    LENGTH_UNIT_CHOICES,
    _add_robot_options,
    _check_rigid,
    _ints,
    _load_robot,
    _read_data,
    _Robot,
    examples,
    integer,
    limit,
    number,
)
from kalibrot_pin.cli._measurements import add_measurement_options, measurement_values
from kalibrot_pin.cli._model import add_keep_worse, add_model_choice, choose
from kalibrot_pin.cli._options import _calibration_options, _check_numbers
from kalibrot_pin.cli._outputs import (
    _plan_outputs,
    _result_payload,
    _write_json,
    _write_model_output,
    _write_report,
)
from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.files import OutputTransaction

_REJECTED = {
    -1: EXIT_NOT_A_CALIBRATION,  # a numerical failure
    -3: EXIT_NOT_A_CALIBRATION,  # not finite at the start
    -4: EXIT_NOT_A_CALIBRATION,  # diverged
    -5: EXIT_NOTHING_IDENTIFIED,
    -6: EXIT_NOT_A_CALIBRATION,
    -7: EXIT_NOT_A_CALIBRATION,
}
"""Statuses that are not a calibration (nothing is written) and their exit codes."""


EXAMPLES = (
    "kalibrot-pin calibrate --robot ur5 --data kalibrot-demo/train.csv --test "
    "kalibrot-demo/test.csv --out cal.urdf --result result.json --quiet",
    "kalibrot-pin calibrate --robot ur5 --data kalibrot-demo/train.csv --model offsets "
    "--kfold 5 --result offsets.json",
    "kalibrot-pin calibrate --robot ur5 --data kalibrot-demo/train.csv --exclude-rows 141,152 "
    "--out cal2.urdf --quiet",
    "kalibrot-pin calibrate --robot ur5 --data kalibrot-demo/train.csv --markers tool "
    "--estimate offsets,frame --result tool.json --quiet  "
    "# exits 4: the marker is 10 cm off the tip, nothing written",
)
"""The command lines that end ``calibrate --help`` (run by tests/test_help_examples.py)."""

GROUPS = {
    "data": "data (CSV lines are numbered from the header, line 1)",
    "measurements": "data: the measurement types' own options (docs/formats.md)",
    "model": "model and parameters (docs/solvers.md#the-model-chosen-by-cross-validation)",
    "solver": "solver (the cost, its weights, the iterations)",
    "checks": "checks and limits (exit 4 or 5: not a calibration, nothing written)",
    "outputs": "outputs (one or more of --out, --result, --report)",
}
"""The titles of ``calibrate``'s option groups (after the robot's), in ``--help`` order."""


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``calibrate`` command to ``sub``."""
    cal = sub.add_parser(
        "calibrate",
        help="calibrate a URDF or DH model on measurements",
        description="Calibrate a robot from a URDF (or a DH model) on a measurement CSV and write "
        "the calibrated URDF, RESULT.json and an optional HTML report.",
        **examples(*EXAMPLES),
    )
    _add_robot_options(cal, dataset=True)
    _add_data_options(cal.add_argument_group(GROUPS["data"]))
    add_measurement_options(cal, title=GROUPS["measurements"])
    model = cal.add_argument_group(GROUPS["model"])
    add_model_choice(model)
    _add_parameter_options(model)
    _add_solver_options(cal.add_argument_group(GROUPS["solver"]))
    checks = cal.add_argument_group(GROUPS["checks"])
    _add_check_options(checks)
    add_keep_worse(checks)
    _add_output_options(cal.add_argument_group(GROUPS["outputs"]))
    cal.set_defaults(func=_cmd_calibrate)


def _add_data_options(g: argparse._ArgumentGroup) -> None:
    """The measurement files, their units and the rows and markers used."""
    g.add_argument(
        "--dataset",
        type=Path,
        metavar="DIR",
        help="a dataset folder (dataset.json: robot, data, units; docs/datasets.md)",
    )
    g.add_argument(
        "--data",
        type=Path,
        nargs="+",
        metavar="TRAIN.csv",
        help="training measurements; several files are pooled (the same columns; rows named "
        "FILE:LINE), or see --sensor-per-file",
    )
    tg = g.add_mutually_exclusive_group()
    tg.add_argument(
        "--test",
        type=Path,
        nargs="+",
        metavar="TEST.csv",
        help="held-out measurements (several files: as --data; with --sensor-per-file one "
        "per --data file, in the same order)",
    )
    tg.add_argument(
        "--test-fraction", type=number, metavar="F", help="hold out a seeded fraction of --data"
    )
    g.add_argument(
        "--sockets",
        nargs="+",
        type=Path,
        metavar="DIR",
        help="ball-in-socket recordings instead of --data: one folder per placement holding one "
        "header-less CSV of joint values per socket (docs/formats.md)",
    )
    g.add_argument(
        "--test-sockets",
        nargs="+",
        type=Path,
        metavar="DIR",
        help="held-out socket recordings (other placements)",
    )
    g.add_argument(
        "--length-unit", choices=LENGTH_UNIT_CHOICES, help="unit of the CSV positions (default m)"
    )
    g.add_argument(
        "--angle-unit", choices=ANGLE_UNIT_CHOICES, help="unit of the CSV angles (default rad)"
    )
    g.add_argument("--positions-only", action="store_true", help="ignore orientation columns")
    g.add_argument(
        "--use-markers",
        metavar="LIST",
        help="CSV marker numbers to use, e.g. 1 or 1,2,3 (default all)",
    )
    g.add_argument(
        "--exclude-rows",
        metavar="LINES",
        help="leave out these CSV line numbers (the header is line 1; the summary's and "
        "RESULT.json's outliers are named so), e.g. 141,152; with several --data files "
        "FILE:LINE, e.g. B.csv:17",
    )
    g.add_argument(
        "--sensor-per-file",
        action="store_true",
        help="each --data file has its own sensor frame (e.g. a tracker moved between "
        "sessions), named after the file (frame_<stem>_x, ...)",
    )


def _add_parameter_options(g: argparse._ArgumentGroup) -> None:
    """What is estimated: --estimate, --fix, the sensor frame and the markers."""
    g.add_argument(
        "--estimate",
        metavar="NAMES",
        help="comma-separated parameters to estimate: 'dh' (all DH parameters), 'offsets' (the "
        "joint zero offsets), 'frame', 'markers' or parameter names",
    )
    g.add_argument("--fix", metavar="NAMES", help="comma-separated parameters to hold at nominal")
    g.add_argument(
        "--all-parameters",
        action="store_true",
        help="estimate unidentifiable parameters too (not recommended)",
    )
    g.add_argument(
        "--measurement-frame",
        choices=("estimate", "identity"),
        help="estimate the sensor frame (default) or take it as the robot's world frame (the "
        "URDF root link)",
    )
    g.add_argument(
        "--markers",
        choices=("estimate", "tool"),
        help="estimate the marker offsets (default) or put them at the tip origin",
    )


def _add_solver_options(g: argparse._ArgumentGroup) -> None:
    """The solver, the cost (components, weights, loss) and the iterations."""
    g.add_argument("--solver", choices=("pinv", "qp"), help="solver (default pinv)")
    g.add_argument(
        "--orientation",
        choices=("log", "quaternion"),
        help="orientation residual when orientations are measured (default log)",
    )
    g.add_argument(
        "--components",
        metavar="NAMES",
        help="pose components in the cost, e.g. x,y,qz,qw (default all)",
    )
    g.add_argument(
        "--weights",
        metavar="SPEC",
        help="per-component weights on squared residuals, e.g. x=1,y=1,z=1,rx=0.01,ry=0.01,"
        "rz=0.01 (components not named get 0; instead of --components)",
    )
    wg = g.add_mutually_exclusive_group()
    wg.add_argument(
        "--auto-weights",
        action="store_const",
        const=True,
        help="weight every group of rows (positions, orientations, fixed points, planes) by its "
        "noise level, estimated from the residuals (the default unless --weights or "
        "--components are given or the loss is robust)",
    )
    wg.add_argument(
        "--unit-weights",
        action="store_true",
        help="unit weights (Kalibrot's): no noise-level weighting",
    )
    g.add_argument(
        "--loss",
        choices=("linear", "huber", "soft_l1"),
        default="linear",
        help="robust loss (IRLS)",
    )
    g.add_argument("--loss-scale", type=number, metavar="M", help="robust loss scale [m]")
    g.add_argument("--max-iter", type=integer, default=100, help="maximum iterations (default 100)")
    g.add_argument(
        "--damping", type=number, default=1e-3, help="initial Levenberg-Marquardt lambda"
    )
    g.add_argument(
        "--verbose",
        type=integer,
        choices=(0, 1, 2),
        default=0,
        help="solver output on stdout: 1 a final report, 2 a table per iteration",
    )


def _add_check_options(g: argparse._ArgumentGroup) -> None:
    """K-fold, the seed, the outlier threshold and the residual limits."""
    g.add_argument(
        "--kfold",
        type=integer,
        metavar="K",
        help="also report K-fold cross-validated (held-out) errors",
    )
    g.add_argument(
        "--seed",
        type=integer,
        default=0,
        help="seed of the test split (--test-fraction), the folds and the model choice",
    )
    g.add_argument(
        "--outlier-threshold",
        type=number,
        metavar="M",
        help="outlier distance [m] (default 3 robust sigmas)",
    )
    g.add_argument(
        "--max-residual",
        type=limit,
        metavar="M",
        help="training position RMS [m] above which the fit is not a calibration (exit 4; "
        "default 0.02, or a tenth of the robot's reach if smaller; inf: no limit)",
    )
    g.add_argument(
        "--max-rotation-residual",
        type=limit,
        metavar="DEG",
        help="training rotation RMS [deg] above which the fit is not a calibration (exit 4; "
        "default 5)",
    )


def _add_output_options(g: argparse._ArgumentGroup) -> None:
    """The files written and --force / --quiet."""
    g.add_argument(
        "--out",
        type=Path,
        metavar="CALIBRATED.urdf",
        help="calibrated URDF (or .json DH model for --dh)",
    )
    g.add_argument(
        "--result",
        type=Path,
        metavar="RESULT.json",
        help="result file (format kalibrot-pin/result@1)",
    )
    g.add_argument(
        "--report", type=Path, metavar="DIR", help="write an HTML report (plots, 3-D scene) here"
    )
    g.add_argument("--force", action="store_true", help="replace existing outputs")
    g.add_argument("--quiet", action="store_true", help="print nothing on success")


def _cmd_calibrate(args: argparse.Namespace) -> int:
    with OutputTransaction(force=args.force, hint="--force") as tx:
        return _calibrate(args, tx)


def _calibrate(args: argparse.Namespace, tx: OutputTransaction) -> int:
    t0 = time.perf_counter()
    _check_options(args)
    _apply_dataset(args)
    ds = args.loaded_dataset
    _check_sources(args, ds)
    _default_settings(args)
    measurements = measurement_values(args, args.length_unit)
    sensors = _sensor_labels(args)
    robot = _load_robot(args)
    # the outputs are checked and reserved before any work
    _plan_outputs(tx, args, robot, _input_files(args, robot))
    data, test = _inputs(args, robot, ds, sensors)
    settings = _settings(args, robot, data, measurements)
    progress = _Progress(args.quiet)
    settings, selection = choose(args, robot, data, settings, progress)
    result = _solve(args, robot, data, test, settings, progress)
    if selection is not None:
        result = dataclasses.replace(result, selection=selection)
    refused = _refused(result, selection, args, data)
    if refused is not None:  # not a calibration: nothing is written
        return refused
    if not args.quiet:  # as soon as the solve ends, before the outputs are written
        _print_summary(result, data)
    payload = _payload(result, robot, args, data)
    cv = _cross_validate(args, robot, data, result, settings, progress, payload)
    if args.out is not None:
        _write_model_output(robot, result, args.out, tx)
    if payload is not None:
        payload["wall_time"] = time.perf_counter() - t0
        _write_json(args.result, payload, tx)
    if args.report is not None:
        with progress.step("writing the report") as part:
            _write_report(args.report, result, data, test, robot, tx, kfold=cv, progress=part)
    tx.commit()  # all outputs or none
    if not args.quiet:
        _print_written(args)
    return 0 if result.success else 1


def _check_options(args: argparse.Namespace) -> None:
    """The checks that read no file: something to write, the numbers, the residual limits."""
    if args.out is None and args.result is None and args.report is None:
        raise ProblemError("nothing to write: give --out, --result and/or --report")
    _check_numbers(args)
    for option, value in (
        ("--max-residual", args.max_residual),
        ("--max-rotation-residual", args.max_rotation_residual),
    ):
        if value is not None and not value > 0:
            raise ProblemError(f"{option}: expected a number > 0 (inf: no limit), got {value!r}")


def _check_sources(args: argparse.Namespace, ds: Any) -> None:
    """The measurements are given once: --sockets, --data or --dataset."""
    if args.sockets is not None and (args.data is not None or ds is not None):
        raise ProblemError("--sockets: give the measurements once (--sockets, --data or --dataset)")
    if ds is None and args.data is None and args.sockets is None:
        raise ProblemError(
            "give the measurements: --data TRAIN.csv (or --sockets DIR..., --dataset DIR)"
        )


def _default_settings(args: argparse.Namespace) -> None:
    """The defaults of the settings neither an option nor the dataset gave."""
    args.solver = args.solver or "pinv"
    args.orientation = args.orientation or "log"
    args.measurement_frame = args.measurement_frame or "estimate"
    args.markers = args.markers or "estimate"


def _input_files(args: argparse.Namespace, robot: _Robot) -> list[Path]:
    """Every input file (no output may be one of them): the robot's, the data, the sockets."""
    inputs = list(robot.inputs)
    inputs += [p.resolve() for p in [*(args.data or ()), *(args.test or ())]]
    inputs += [p.resolve() for p in (args.sockets or []) + (args.test_sockets or [])]
    return inputs


def _settings(
    args: argparse.Namespace, robot: _Robot, data: Any, measurements: dict[str, Any]
) -> dict[str, Any]:
    """The keyword arguments of :func:`kalibrot_pin.calibrate` (and of its cross-validation)."""
    from kalibrot_pin.solvers import CheckOptions

    problem, solver_options, auto = _calibration_options(robot, args, data, measurements)
    checks = CheckOptions(
        max_residual=args.max_residual,
        max_rotation_residual=None
        if args.max_rotation_residual is None
        else math.radians(args.max_rotation_residual),
    )
    return {
        "solver": args.solver, "problem": problem, "options": solver_options, "checks": checks,
        "auto_weights": auto,
    }  # fmt: skip


def _solve(
    args: argparse.Namespace,
    robot: _Robot,
    data: Any,
    test: Any,
    settings: dict[str, Any],
    progress: _Progress,
) -> Any:
    """The calibration (with the solver's ``--verbose`` output on stdout)."""
    from kalibrot_pin.solvers import calibrate

    with (
        progress.step(f"calibrating on {data.n_samples} configurations"),
        _solver_output(args.verbose),
    ):
        return calibrate(robot.tree, data, test=test, rng=args.seed, **settings)


def _refused(result: Any, selection: Any, args: argparse.Namespace, data: Any) -> int | None:
    """The exit code of a fit that is not a calibration (after its messages), or None."""
    if result.status in _REJECTED:
        return _rejected(result, args.quiet, data.row_name)
    if selection is not None and selection.worse_than_nominal and not args.keep_worse:
        return _worse_than_nominal(result, selection, args.quiet, data.row_name)
    return None


def _worse_than_nominal(
    result: Any, selection: Any, quiet: bool, row_name: Callable[[int], str]
) -> int:
    """Even the chosen model predicts held-out data worse than the nominal one: exit 5."""
    if not quiet:
        print(result.summary(row_name=row_name))
    best = selection.chosen_score
    print(
        f"kalibrot-pin: error: Not a calibration: even the best model ({selection.chosen}) "
        f"predicts held-out configurations worse than the nominal robot ({selection.k}-fold "
        f"{selection.metric.replace('_', ' ')} {best * 1e3:.4g} mm against "
        f"{selection.nominal * 1e3:.4g} mm with only the set-up fitted): these data do not "
        "support a calibration (too few or too similar configurations, or errors the model "
        "cannot express). Nothing written (--keep-worse writes it anyway).",
        file=sys.stderr,
    )
    return EXIT_WORSE_THAN_NOMINAL


def _rejected(result: Any, quiet: bool, row_name: Callable[[int], str]) -> int:
    """A fit that is not a calibration: its summary, one error line and its exit code.

    The reason (the result's message) is the error line's: the summary leaves it out, so
    that it is printed once.
    """
    if not quiet:
        lines = result.summary(row_name=row_name).splitlines()
        print("\n".join(line for line in lines if line != f"  {result.message}"))
    reason = " ".join(result.message.split())
    print(f"kalibrot-pin: error: {reason} Nothing written.", file=sys.stderr)
    return _REJECTED[result.status]


def _print_summary(result: Any, data: Any) -> None:
    """The result's summary, its outliers named by CSV line (``B.csv:17`` for pooled files)."""
    print(result.summary(row_name=data.row_name), flush=True)


def _payload(result: Any, robot: _Robot, args: argparse.Namespace, data: Any) -> Any:
    """RESULT.json's content for --result (outliers named FILE:LINE with several files), or None."""
    if args.result is None:
        return None
    payload = _result_payload(result, robot, args, 0.0, data)
    if data.parts:
        for item in payload.get("outliers", []):
            item["where"] = data.row_name(item["row"])  # the file and its line
    return payload


def _cross_validate(
    args: argparse.Namespace,
    robot: _Robot,
    data: Any,
    result: Any,
    settings: dict[str, Any],
    progress: _Progress,
    payload: dict[str, Any] | None,
) -> dict[str, Any] | None:
    """--kfold K: the folds' figures (also in ``payload``, printed unless --quiet), or None."""
    if args.kfold is None:
        return None
    from kalibrot_pin.solvers import cross_validate

    with progress.step(f"{args.kfold}-fold cross-validation"):
        folds = cross_validate(
            robot.tree, data, int(args.kfold), seed=args.seed, result=result, **settings
        )
    cv: dict[str, Any] = folds.to_dict()
    if payload is not None:
        payload["kfold"] = cv
    if not args.quiet:
        print(folds.summary(), flush=True)
    return cv


def _print_written(args: argparse.Namespace) -> None:
    for path in (args.out, args.result, args.report):
        if path is not None:
            print(f"wrote {path}")


def _inputs(args: argparse.Namespace, robot: _Robot, ds: Any, sensors: Any) -> tuple[Any, Any]:
    """(training data, held-out data or fraction) of --dataset, --sockets or --data."""
    if ds is not None:
        data = _select_rows(ds.train, args)
        test: Any = ds.test if ds.test is not None else None
    elif args.sockets is not None:
        data = _read_sockets(args.sockets, robot, args, "--sockets")
        test = None
    else:
        data = _read_data(args.data, robot, args, "--data", sensors=sensors)
        test = None
    if args.test is not None:
        test = _read_data(args.test, robot, args, "--test", sensors=sensors)
    elif args.test_sockets is not None:
        test = _read_sockets(args.test_sockets, robot, args, "--test-sockets")
    elif test is None:
        test = args.test_fraction
    return data, test


PROGRESS_DELAY = 1.0
"""Seconds after which a step that is still running says so on stderr (``--quiet``: never).

Only on a terminal: when stderr is a file or a pipe (a script, a log, CI) no progress line is
printed, so that what a command writes does not depend on how fast the host is (0 or less:
every step says so at once, wherever stderr goes)."""


def _interactive() -> bool:
    """Whether stderr is a terminal."""
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed
        return False


class _Progress:
    """Progress lines on stderr for the steps that take longer than :data:`PROGRESS_DELAY`.

    A step that ends sooner prints nothing. A longer one prints ``kalibrot-pin: <step> ...``
    once it has run that long, each of its parts as it starts (``<step>: <part> ...``) and
    ``<step>: done in <t> s`` at its end. With ``quiet``, or when stderr is not a terminal,
    nothing is printed (see :data:`PROGRESS_DELAY`).
    """

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet or (PROGRESS_DELAY > 0 and not _interactive())

    @contextlib.contextmanager
    def step(self, label: str) -> Iterator[Callable[[str], None]]:
        """Run a step; yields a function that names the part of the step now running."""
        if self.quiet:
            yield lambda _part: None
            return
        lock = threading.Lock()
        state = {"now": label, "shown": False, "done": False}

        def say(text: str) -> None:
            print(f"kalibrot-pin: {text}", file=sys.stderr, flush=True)

        def announce() -> None:
            with lock:
                if not state["done"] and not state["shown"]:
                    state["shown"] = True
                    say(f"{state['now']} ...")

        def part(name: str) -> None:
            with lock:
                state["now"] = f"{label}: {name}"
                if state["shown"]:
                    say(f"{state['now']} ...")

        t0 = time.perf_counter()
        timer = threading.Timer(PROGRESS_DELAY, announce)
        timer.daemon = True
        if PROGRESS_DELAY <= 0:
            announce()
        else:
            timer.start()
        try:
            yield part
        finally:
            timer.cancel()
            with lock:
                state["done"] = True
                if state["shown"]:
                    say(f"{label}: done in {time.perf_counter() - t0:.1f} s")


@contextlib.contextmanager
def _solver_output(verbose: int) -> Iterator[None]:
    """Print the solver's ``verbose`` lines (its progress logger) on stdout meanwhile."""
    if not verbose:
        yield
        return
    from kalibrot_pin.solvers import PROGRESS_LOGGER

    log = logging.getLogger(PROGRESS_LOGGER)
    handler = logging.StreamHandler(sys.stdout)
    handler.setFormatter(logging.Formatter("%(message)s"))
    level, propagate = log.level, log.propagate
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    log.propagate = False  # printed here, not twice through a root handler
    try:
        yield
    finally:
        log.removeHandler(handler)
        log.setLevel(level)
        log.propagate = propagate


def _read_sockets(folders: list[Path], robot: _Robot, args: argparse.Namespace, option: str) -> Any:
    """Socket recordings (one folder per placement).

    Their known distances are the ``--distance`` options (the distance measurement type's).
    """
    from kalibrot_pin.data import read_sockets
    from kalibrot_pin.data.csv import ANGLE_UNITS, LENGTH_UNITS

    return read_sockets(
        folders,
        robot.model.joint_names,
        length_scale=LENGTH_UNITS[args.length_unit or "m"],
        angle_scale=ANGLE_UNITS[args.angle_unit or "rad"],
        prismatic=[t == "prismatic" for t in robot.model.joint_types],
    )


def _sensor_labels(args: argparse.Namespace) -> list[str] | None:
    """--sensor-per-file: the sensor labels of the --data files (their stems), or None."""
    if not args.sensor_per_file:
        return None
    if args.loaded_dataset is not None or not args.data or len(args.data) < 2:
        raise ProblemError("--sensor-per-file needs several --data files (one sensor frame each)")
    if args.measurement_frame == "identity":
        raise ProblemError(
            "--sensor-per-file estimates one sensor frame per file; it cannot be combined "
            "with --measurement-frame identity"
        )
    _check_distinct_stems(args.data)
    if args.test is not None and len(args.test) != len(args.data):
        raise ProblemError(
            f"--sensor-per-file: {len(args.test)} --test file(s) for {len(args.data)} --data "
            "files; expected one test file per data file, in the same order (the same sensor)"
        )
    return [p.stem for p in args.data]


def _check_distinct_stems(files: list[Path]) -> None:
    """--sensor-per-file: the files name the sensors, so no two may have the same stem."""
    stems = [p.stem for p in files]
    for i, stem in enumerate(stems):
        if stem in stems[:i]:
            raise ProblemError(
                f"--sensor-per-file: {files[stems.index(stem)]} and {files[i]} have the "
                f"same name {stem!r}; the files name the sensors, so their names must differ"
            )


def _select_rows(data: Any, args: argparse.Namespace) -> Any:
    """--use-markers and --exclude-rows on a dataset's measurements."""
    from kalibrot_pin.data.datasets import exclude_rows, select_markers

    rows = _ints(getattr(args, "exclude_rows", None), "--exclude-rows")
    if rows:
        data = exclude_rows(data, rows, f"--exclude-rows: {data.source}")
    use = _ints(getattr(args, "use_markers", None), "--use-markers")
    if use is not None:
        _check_rigid(data, use, Path(str(data.source)))  # on every marker of the file
        data = select_markers(data, use, f"--use-markers: {data.source}")
    return data


_DATASET_GIVES = (
    ("--urdf", "urdf"),
    ("--robot", "robot"),
    ("--dh", "dh"),
    ("--data", "data"),
    ("--tip", "tip"),
    ("--base", "base"),
)
"""The options a ``--dataset`` gives (with it, refused when set)."""
_DATASET_UNITS = (("--length-unit", "length_unit"), ("--angle-unit", "angle_unit"))
"""The unit options a ``--dataset`` gives (with it, refused when given at all)."""


def _apply_dataset(args: argparse.Namespace) -> None:
    """Load --dataset DIR into ``args`` (robot, data, units, calibration settings)."""
    args.loaded_dataset = None
    if getattr(args, "dataset", None) is None:
        return
    _refuse_dataset_options(args)
    from kalibrot_pin.data.datasets import load_dataset

    ds = load_dataset(args.dataset)
    _check_dataset_selection(args, ds.info)
    for note in ds.warnings:
        warnings.warn(note, stacklevel=2)
    args.loaded_dataset = ds
    _dataset_settings(args, ds.info)


def _refuse_dataset_options(args: argparse.Namespace) -> None:
    """--dataset gives the robot, the data and their units: no option may give them too."""
    given = [option for option, attr in _DATASET_GIVES if getattr(args, attr)]
    given += [option for option, attr in _DATASET_UNITS if getattr(args, attr) is not None]
    if given:
        raise ProblemError(
            f"--dataset {args.dataset} gives the robot, the data and their units; "
            f"do not combine it with {', '.join(given)}"
        )


def _check_dataset_selection(args: argparse.Namespace, info: Any) -> None:
    """--use-markers and --test, refused when the dataset already makes that choice."""
    if args.use_markers is not None and info.markers is not None:
        raise ProblemError(
            f"--use-markers: the dataset {args.dataset} already selects markers {list(info.markers)}"
        )
    if args.test is not None and info.test is not None:
        raise ProblemError(f"--test: the dataset {args.dataset} already has a test set")


def _dataset_settings(args: argparse.Namespace, info: Any) -> None:
    """The dataset's units, and its calibration settings where no option gave them."""
    args.length_unit = info.length_unit
    args.angle_unit = info.angle_unit
    if args.components is None and args.weights is None and info.components is not None:
        args.components = ",".join(info.components)
    for attr, value in (
        ("orientation", info.orientation_residual),
        ("measurement_frame", info.measurement_frame),
        ("markers", info.marker_mode),
        ("solver", info.solver),  # None: the default
    ):
        if getattr(args, attr) is None:
            setattr(args, attr, value)

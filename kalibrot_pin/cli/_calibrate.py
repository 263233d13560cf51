"""``kalibrot-pin calibrate``: calibrate a URDF or DH model on measurements.

Its options, the settings a ``--dataset`` folder gives, the run and the K-fold
cross-validation.
"""

from __future__ import annotations

import argparse
import contextlib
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
    EXIT_NOT_A_CALIBRATION,
    EXIT_NOTHING_IDENTIFIED,
    _add_robot_options,
    _check_rigid,
    _ints,
    _load_robot,
    _read_data,
    _Robot,
    integer,
    limit,
    number,
)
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

_REJECTED = {-5: EXIT_NOTHING_IDENTIFIED, -6: EXIT_NOT_A_CALIBRATION, -7: EXIT_NOT_A_CALIBRATION}
FEW_EQUATIONS_PER_PARAMETER = 5
"""K-fold warning: fewer residual equations per estimated parameter than this support "too few
configurations" (the noise fitted into the parameters inflates held-out errors by
``sqrt((r + 1) / (r - 1))``, 22 % at r = 5)."""
NOISY_RESIDUAL = 0.01
"""K-fold warning: a training RMS corrected for the fitted parameters (``train * sqrt(E / (E -
n))``, the noise estimate of a right model) above this [m] is more than the sensors used for
calibration measure (tracker 0.01-0.1 mm, motion capture about 1 mm, a camera a few mm): the
data hold errors other than noise."""
CORRUPT_FACTOR = 2.0
"""K-fold warning: a held-out RMS above this times what fitting the noise explains
(``train * sqrt((E_f + n) / (E_f - n))``, E_f equations of a fold's training part, n
parameters) points at corrupt data; judged only with at least
:data:`FEW_EQUATIONS_PER_PARAMETER` equations per parameter in a fold (with fewer, held-out
errors of an ill-conditioned fit are not predictable)."""


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``calibrate`` command to ``sub``."""
    cal = sub.add_parser(
        "calibrate",
        help="calibrate a URDF or DH model on measurements",
        description="Calibrate a robot from a URDF (or a DH model) on a measurement CSV and write "
        "the calibrated URDF, RESULT.json and an optional HTML report.",
    )
    _add_robot_options(cal, dataset=True)
    cal.add_argument(
        "--dataset",
        type=Path,
        metavar="DIR",
        help="a dataset folder (dataset.json: robot, data, units; docs/datasets.md)",
    )
    cal.add_argument(
        "--data",
        type=Path,
        nargs="+",
        metavar="TRAIN.csv",
        help="training measurements; several files are pooled (the same columns; rows named "
        "FILE:LINE), or see --sensor-per-file",
    )
    tg = cal.add_mutually_exclusive_group()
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
    cal.add_argument("--solver", choices=("pinv", "qp"), help="solver (default pinv)")
    cal.add_argument(
        "--length-unit", choices=("m", "cm", "mm"), help="unit of the CSV positions (default m)"
    )
    cal.add_argument(
        "--angle-unit", choices=("rad", "deg"), help="unit of the CSV angles (default rad)"
    )
    cal.add_argument(
        "--orientation",
        choices=("log", "quaternion"),
        help="orientation residual when orientations are measured (default log)",
    )
    cal.add_argument(
        "--components",
        metavar="NAMES",
        help="pose components in the cost, e.g. x,y,qz,qw (default all)",
    )
    cal.add_argument(
        "--weights",
        metavar="SPEC",
        help="per-component weights on squared residuals, e.g. x=1,y=1,z=1,rx=0.01,ry=0.01,"
        "rz=0.01 (components not named get 0; instead of --components)",
    )
    wg = cal.add_mutually_exclusive_group()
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
    cal.add_argument(
        "--sockets",
        nargs="+",
        type=Path,
        metavar="DIR",
        help="ball-in-socket recordings instead of --data: one folder per placement holding one "
        "header-less CSV of joint values per socket (docs/formats.md)",
    )
    cal.add_argument(
        "--test-sockets",
        nargs="+",
        type=Path,
        metavar="DIR",
        help="held-out socket recordings (other placements)",
    )
    cal.add_argument(
        "--distance",
        action="append",
        metavar="A:B=D",
        help="a known distance between two fixed points (socket names, in --length-unit), "
        "e.g. hole_0:hole_1=0.050; repeatable",
    )
    cal.add_argument(
        "--distance-std",
        type=number,
        metavar="M",
        help="accuracy of the known distances [m] (default 5e-5)",
    )
    cal.add_argument(
        "--prior",
        metavar="LENGTH,ANGLE",
        help="tolerances of the nominal DH parameters, e.g. 0.002,0.002 [m, rad]: a prior that "
        "steers only what the data cannot tell apart",
    )
    cal.add_argument(
        "--use-markers",
        metavar="LIST",
        help="CSV marker numbers to use, e.g. 1 or 1,2,3 (default all)",
    )
    cal.add_argument(
        "--exclude-rows",
        metavar="LINES",
        help="leave out these CSV line numbers (as reported in the result's outliers); with "
        "several --data files FILE:LINE, e.g. B.csv:17",
    )
    cal.add_argument(
        "--kfold",
        type=integer,
        metavar="K",
        help="also report K-fold cross-validated (held-out) errors",
    )
    cal.add_argument("--positions-only", action="store_true", help="ignore orientation columns")
    cal.add_argument(
        "--sensor-per-file",
        action="store_true",
        help="each --data file has its own sensor frame (e.g. a tracker moved between "
        "sessions), named after the file (frame_<stem>_x, ...)",
    )
    cal.add_argument(
        "--estimate",
        metavar="NAMES",
        help="comma-separated parameters to estimate: 'dh' (all DH parameters), 'offsets' (the "
        "joint zero offsets), 'frame', 'markers' or parameter names",
    )
    cal.add_argument("--fix", metavar="NAMES", help="comma-separated parameters to hold at nominal")
    cal.add_argument(
        "--measurement-frame",
        choices=("estimate", "identity"),
        help="estimate the sensor frame (default) or take it as the robot's world frame (the "
        "URDF root link)",
    )
    cal.add_argument(
        "--markers",
        choices=("estimate", "tool"),
        help="estimate the marker offsets (default) or put them at the tip origin",
    )
    cal.add_argument(
        "--loss",
        choices=("linear", "huber", "soft_l1"),
        default="linear",
        help="robust loss (IRLS)",
    )
    cal.add_argument("--loss-scale", type=number, metavar="M", help="robust loss scale [m]")
    cal.add_argument(
        "--outlier-threshold",
        type=number,
        metavar="M",
        help="outlier distance [m] (default 3 robust sigmas)",
    )
    cal.add_argument(
        "--max-iter", type=integer, default=100, help="maximum iterations (default 100)"
    )
    cal.add_argument(
        "--damping", type=number, default=1e-3, help="initial Levenberg-Marquardt lambda"
    )
    cal.add_argument(
        "--max-residual",
        type=limit,
        metavar="M",
        help="training position RMS [m] above which the fit is not a calibration (exit 4; "
        "default 0.02, or a tenth of the robot's reach if smaller; inf: no limit)",
    )
    cal.add_argument(
        "--max-rotation-residual",
        type=limit,
        metavar="DEG",
        help="training rotation RMS [deg] above which the fit is not a calibration (exit 4; "
        "default 5)",
    )
    cal.add_argument(
        "--all-parameters",
        action="store_true",
        help="estimate unidentifiable parameters too (not recommended)",
    )
    cal.add_argument("--seed", type=integer, default=0, help="seed of the test split")
    cal.add_argument(
        "--verbose",
        type=integer,
        choices=(0, 1, 2),
        default=0,
        help="solver output on stdout: 1 a final report, 2 a table per iteration",
    )
    cal.add_argument(
        "--out",
        type=Path,
        metavar="CALIBRATED.urdf",
        help="calibrated URDF (or .json DH model for --dh)",
    )
    cal.add_argument(
        "--result",
        type=Path,
        metavar="RESULT.json",
        help="result file (format kalibrot-pin/result@1)",
    )
    cal.add_argument(
        "--report", type=Path, metavar="DIR", help="write an HTML report (plots, 3-D scene) here"
    )
    cal.add_argument("--force", action="store_true", help="replace existing outputs")
    cal.add_argument("--quiet", action="store_true", help="print nothing on success")
    cal.set_defaults(func=_cmd_calibrate)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    with OutputTransaction(force=args.force, hint="--force") as tx:
        return _calibrate(args, tx)


def _calibrate(args: argparse.Namespace, tx: OutputTransaction) -> int:
    t0 = time.perf_counter()
    if args.out is None and args.result is None and args.report is None:
        raise ProblemError("nothing to write: give --out, --result and/or --report")
    _check_numbers(args)
    for option, value in (
        ("--max-residual", args.max_residual),
        ("--max-rotation-residual", args.max_rotation_residual),
    ):
        if value is not None and not value > 0:
            raise ProblemError(f"{option}: expected a number > 0 (inf: no limit), got {value!r}")
    _apply_dataset(args)
    ds = args.loaded_dataset
    if args.sockets is not None and (args.data is not None or ds is not None):
        raise ProblemError("--sockets: give the measurements once (--sockets, --data or --dataset)")
    if ds is None and args.data is None and args.sockets is None:
        raise ProblemError(
            "give the measurements: --data TRAIN.csv (or --sockets DIR..., --dataset DIR)"
        )
    args.solver = args.solver or "pinv"
    args.orientation = args.orientation or "log"
    args.measurement_frame = args.measurement_frame or "estimate"
    args.markers = args.markers or "estimate"
    sensors = _sensor_labels(args)
    robot = _load_robot(args)
    inputs = list(robot.inputs)
    inputs += [p.resolve() for p in [*(args.data or ()), *(args.test or ())]]
    inputs += [p.resolve() for p in (args.sockets or []) + (args.test_sockets or [])]
    _plan_outputs(tx, args, robot, inputs)  # checked and reserved before any work
    if ds is not None:
        data = _select_rows(ds.train, args)
        test: Any = ds.test if ds.test is not None else None
    elif args.sockets is not None:
        data = _read_sockets(args.sockets, robot, args, "--sockets")
        test = None
    else:
        data = _with_distances(_read_data(args.data, robot, args, "--data", sensors=sensors), args)
        test = None
    if args.test is not None:
        test = _with_distances(_read_data(args.test, robot, args, "--test", sensors=sensors), args)
    elif args.test_sockets is not None:
        test = _read_sockets(args.test_sockets, robot, args, "--test-sockets")
    elif test is None:
        test = args.test_fraction
    from kalibrot_pin.solvers import calibrate

    options = _calibration_options(robot, args, data)
    if args.distance_std is not None:
        if not (math.isfinite(args.distance_std) and args.distance_std > 0):
            raise ProblemError(
                f"--distance-std: expected a positive number [m], got {args.distance_std!r}"
            )
        options["distances"] = [(*d, args.distance_std) for d in data.distances]
    if args.prior is not None:
        options["prior"] = _prior(args.prior)
    options["max_residual"] = args.max_residual
    if args.max_rotation_residual is not None:
        options["max_rotation_residual"] = math.radians(args.max_rotation_residual)
    progress = _Progress(args.quiet)
    with (
        progress.step(f"calibrating on {data.n_samples} configurations"),
        _solver_output(args.verbose),
    ):
        result = calibrate(
            robot.model, data, test=test, verbose=args.verbose, rng=args.seed, **options
        )
    if result.status in _REJECTED:  # not a calibration: nothing is written
        if not args.quiet:
            print(result.summary())
        reason = " ".join(result.message.split())
        print(f"kalibrot-pin: error: {reason} Nothing written.", file=sys.stderr)
        return _REJECTED[result.status]
    if not args.quiet:  # as soon as the solve ends, before the outputs are written
        print(result.summary(), flush=True)
        if data.parts and result.outliers:
            where = ", ".join(data.row_name(o.row) for o in result.outliers[:10])
            print(f"  outlier rows by file: {where}", flush=True)
    payload = _result_payload(result, robot, args, 0.0) if args.result is not None else None
    if payload is not None and data.parts:
        for item in payload.get("outliers", []):
            item["where"] = data.row_name(item["row"])  # the file and its line
    cv = None
    if args.kfold is not None:
        with progress.step(f"{args.kfold}-fold cross-validation"):
            cv = _kfold(robot, args, data, options, result)
        if payload is not None:
            payload["kfold"] = cv
        if not args.quiet:
            print(_kfold_line(cv), flush=True)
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
        for path in (args.out, args.result, args.report):
            if path is not None:
                print(f"wrote {path}")
    return 0 if result.success else 1


PROGRESS_DELAY = 1.0
"""Seconds after which a step that is still running says so on stderr (``--quiet``: never)."""


class _Progress:
    """Progress lines on stderr for the steps that take longer than :data:`PROGRESS_DELAY`.

    A step that ends sooner prints nothing. A longer one prints ``kalibrot-pin: <step> ...``
    once it has run that long, each of its parts as it starts (``<step>: <part> ...``) and
    ``<step>: done in <t> s`` at its end. With ``quiet`` nothing is printed.
    """

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet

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


def _kfold_line(cv: dict[str, Any]) -> str:
    """The summary line of the k-fold cross-validation (only the figures it has)."""
    pos = cv["position_rms"]
    ori = cv["orientation_rms"]
    parts = [] if pos is None else [f"position RMS {pos * 1e3:.4g} mm"]
    if cv.get("consistency") is not None:
        parts.append(f"consistency {cv['consistency'] * 1e3:.4g} mm (by placement)")
    if cv.get("distance_error") is not None:
        parts.append(f"distance error {cv['distance_error'] * 1e3:.4g} mm")
    if ori is not None:
        parts.append(f"rotation RMS {math.degrees(ori):.4g} deg")
    line = f"  {cv['k']}-fold held-out: " + ", ".join(parts)
    ref = cv.get("reference")
    if ref is not None and ref["position_rms"] is not None:
        line += f"; nominal model ({ref['estimated']}): {ref['position_rms'] * 1e3:.4g} mm"
    return line


def _distances(args: argparse.Namespace) -> list[tuple[str, str, float]]:
    """The --distance options, in metres."""
    from kalibrot_pin.data import parse_distance
    from kalibrot_pin.data.csv import LENGTH_UNITS
    from kalibrot_pin.exceptions import DatasetError

    unit = LENGTH_UNITS[getattr(args, "length_unit", None) or "m"]
    out = []
    for text in getattr(args, "distance", None) or []:
        try:
            a, b, d = parse_distance(text)
        except DatasetError as err:
            raise ProblemError(f"--distance: {err}") from None
        out.append((a, b, d * unit))
    return out


def _with_distances(data: Any, args: argparse.Namespace) -> Any:
    """A CSV's measurements with the --distance options between its fixed points."""
    from kalibrot_pin.data import with_distances
    from kalibrot_pin.exceptions import DatasetError

    distances = _distances(args)
    if not distances:
        return data
    try:
        return with_distances(data, distances)
    except DatasetError as err:
        raise ProblemError(f"--distance: {err}") from None


def _read_sockets(folders: list[Path], robot: _Robot, args: argparse.Namespace, option: str) -> Any:
    """Socket recordings (one folder per placement) with the --distance options."""
    from kalibrot_pin.data import read_sockets
    from kalibrot_pin.data.csv import ANGLE_UNITS, LENGTH_UNITS
    from kalibrot_pin.exceptions import DatasetError

    unit = LENGTH_UNITS[args.length_unit or "m"]
    try:
        distances = _distances(args)
    except DatasetError as err:
        raise ProblemError(f"--distance: {err}") from None
    try:
        return read_sockets(
            folders,
            robot.model.joint_names,
            distances=distances,
            length_scale=unit,
            angle_scale=ANGLE_UNITS[args.angle_unit or "rad"],
            prismatic=[t == "prismatic" for t in robot.model.joint_types],
        )
    except DatasetError as err:
        if str(err).startswith("distance "):
            raise ProblemError(f"--distance: {err}") from None
        raise


def _prior(text: str) -> tuple[float, float]:
    """``--prior 0.002,0.002`` -> (lengths [m], angles [rad])."""
    parts = [s.strip() for s in text.split(",")]
    try:
        values = tuple(number(v) for v in parts)
    except ValueError:
        values = ()
    if len(values) != 2 or not all(math.isfinite(v) and v > 0 for v in values):
        raise ProblemError(
            f"--prior: expected two positive numbers LENGTH,ANGLE [m, rad], e.g. 0.002,0.002, got {text!r}"
        )
    return values[0], values[1]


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
    stems = [p.stem for p in args.data]
    for i, stem in enumerate(stems):
        if stem in stems[:i]:
            raise ProblemError(
                f"--sensor-per-file: {args.data[stems.index(stem)]} and {args.data[i]} have the "
                f"same name {stem!r}; the files name the sensors, so their names must differ"
            )
    if args.test is not None and len(args.test) != len(args.data):
        raise ProblemError(
            f"--sensor-per-file: {len(args.test)} --test file(s) for {len(args.data)} --data "
            "files; expected one test file per data file, in the same order (the same sensor)"
        )
    return stems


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


def _apply_dataset(args: argparse.Namespace) -> None:
    """Load --dataset DIR into ``args`` (robot, data, units, calibration settings)."""
    args.loaded_dataset = None
    if getattr(args, "dataset", None) is None:
        return
    given = [o for o, v in (("--urdf", args.urdf), ("--robot", args.robot), ("--dh", args.dh)) if v]
    given += [
        o for o, v in (("--data", args.data), ("--tip", args.tip), ("--base", args.base)) if v
    ]
    given += [
        o
        for o, v in (("--length-unit", args.length_unit), ("--angle-unit", args.angle_unit))
        if v is not None
    ]
    if given:
        raise ProblemError(
            f"--dataset {args.dataset} gives the robot, the data and their units; "
            f"do not combine it with {', '.join(given)}"
        )
    from kalibrot_pin.data.datasets import load_dataset

    ds = load_dataset(args.dataset)
    info = ds.info
    if args.use_markers is not None and info.markers is not None:
        raise ProblemError(
            f"--use-markers: the dataset {args.dataset} already selects markers {list(info.markers)}"
        )
    if args.test is not None and info.test is not None:
        raise ProblemError(f"--test: the dataset {args.dataset} already has a test set")
    for note in ds.warnings:
        warnings.warn(note, stacklevel=2)
    args.loaded_dataset = ds
    args.length_unit = info.length_unit
    args.angle_unit = info.angle_unit
    if args.components is None and args.weights is None and info.components is not None:
        args.components = ",".join(info.components)
    if args.orientation is None:
        args.orientation = info.orientation_residual
    if args.measurement_frame is None:
        args.measurement_frame = info.measurement_frame
    if args.markers is None:
        args.markers = info.marker_mode
    if args.solver is None and info.solver is not None:
        args.solver = info.solver


def _kfold(
    robot: _Robot,
    args: argparse.Namespace,
    data: Any,
    options: dict[str, Any],
    result: Any,
) -> dict[str, Any]:
    """K-fold cross-validation: held-out errors of fits on k - 1 folds.

    When DH parameters are estimated, the same folds are also fitted with the DH model held
    at its nominal values (only the measurement frame and markers estimated, as far as the
    calibration estimates them): the ``reference``. A calibrated model that predicts the
    held-out configurations worse than that reference overfits, and a warning says so.
    """
    import numpy as np

    from kalibrot_pin.exceptions import DatasetError

    k = int(args.kfold)
    groups = data.placements()
    if groups is None and k > data.n_samples:
        raise DatasetError(f"--kfold {k}: the data have only {data.n_samples} configurations")
    if groups is not None and k > len(set(groups.tolist())):
        raise DatasetError(
            f"--kfold {k}: the data have only {len(set(groups.tolist()))} placements (the folds "
            "hold out whole placements)"
        )
    out = _kfold_run(robot, args, data, options, k)
    problem = result.problem
    layout = problem.layout
    est = np.asarray(problem.estimate, dtype=bool)
    if not np.any(est & layout.mask(blocks=["dh"])):
        return out
    pose = [
        n
        for n, e in zip(
            problem.parameter_names,
            est & layout.mask(roles=["sensor", "marker"]),
            strict=True,
        )
        if e
    ]
    ref_options = dict(options, estimate=pose) if pose else dict(options, max_iter=0)
    ref = _kfold_run(robot, args, data, ref_options, k)
    what = "frame and markers fitted" if pose else "nothing fitted"
    out["reference"] = {
        "estimated": what,
        "position_rms": ref["position_rms"],
        "orientation_rms": ref["orientation_rms"],
    }
    cal, nom = out["position_rms"], ref["position_rms"]
    if cal is not None and nom is not None and cal > nom:
        warnings.warn(_kfold_warning(result, data, out, nom, what), stacklevel=2)
    return out


def _kfold_warning(result: Any, data: Any, out: dict[str, Any], nom: float, what: str) -> str:
    """What is known when the calibrated model predicts held-out data worse than the nominal.

    The held-out and training figures, then the likely causes, most likely first: corrupt or
    mislabelled data (when configurations lie more than twice the outlier threshold off, one
    fold predicts far worse than the others,
    the training residual corrected for the fitted parameters exceeds :data:`NOISY_RESIDUAL`,
    or the held-out error is more than :data:`CORRUPT_FACTOR` times what fitting the noise
    into the parameters explains), too few configurations (only when there are fewer than
    :data:`FEW_EQUATIONS_PER_PARAMETER` residual equations per estimated parameter), and
    overfitting.
    """
    import numpy as np

    cal, k = out["position_rms"], out["k"]
    problem = result.problem
    E = int(problem.sample_dofs(problem.observations(data)).sum())
    n, M = len(result.estimated_names), data.n_samples
    train = result.train_errors.position_rms
    known = (
        f"the calibrated model predicts held-out configurations worse than the nominal one "
        f"({cal * 1e3:.4g} mm vs {nom * 1e3:.4g} mm RMS, {k}-fold, {what} for the nominal)"
    )
    if train is not None:
        known += f"; it fits its training data to {train * 1e3:.4g} mm"
    known += f" with {n} parameters from {M} configurations ({E} equations)"
    evidence = []
    gross = [o for o in result.outliers if o.position_error > 2.0 * result.outlier_threshold]
    if gross:  # twice the outlier threshold (6 robust sigmas): not noise of an overfit
        listed = ", ".join(str(o.row) for o in gross[:8])
        more = ", ..." if len(gross) > 8 else ""
        evidence.append(
            f"{len(gross)} configuration(s) more than twice the outlier threshold "
            f"({result.outlier_threshold * 1e3:.3g} mm) off, at rows {listed}{more}"
        )
    folds = [f for f in out["folds"] if f["test_position_rms"] is not None]
    if len(folds) >= 3:
        errs = np.array([f["test_position_rms"] for f in folds])
        worst = int(np.argmax(errs))
        rest = float(np.median(np.delete(errs, worst)))
        if errs[worst] > 3.0 * rest:
            f = folds[worst]
            rows_of = "" if f["test_rows"] is None else f" (rows {_rows(f['test_rows'])})"
            evidence.append(
                f"fold {f['fold']}{rows_of} is predicted to {errs[worst] * 1e3:.4g} mm, the "
                f"others to {rest * 1e3:.4g} mm (median)"
            )
    if train is not None and E > n:
        sigma = train * math.sqrt(E / (E - n))
        if sigma > NOISY_RESIDUAL:
            evidence.append(
                f"the training residual, {sigma * 1e3:.4g} mm once corrected for the {n} "
                f"fitted parameters, is more than a sensor's noise (> {NOISY_RESIDUAL * 1e3:g} mm)"
            )
        E_fold = E * (k - 1) / k
        expected = train * math.sqrt((E_fold + n) / max(E_fold - n, 1e-300))
        if E_fold >= FEW_EQUATIONS_PER_PARAMETER * n and cal > CORRUPT_FACTOR * expected:
            evidence.append(
                f"the held-out error is {cal / expected:.3g} times what fitting the noise into "
                f"{n} parameters explains ({expected * 1e3:.4g} mm)"
            )
    causes = []
    if evidence:
        named = bool(gross) or any(e.startswith("fold") for e in evidence)
        causes.append(
            "corrupt or mislabelled data: "
            + "; ".join(evidence)
            + ("; check those rows (--exclude-rows)" if named else "; check the marker labels")
            + " or try --loss huber"
        )
    if E < FEW_EQUATIONS_PER_PARAMETER * n:
        causes.append(
            f"too few configurations: {E / max(n, 1):.3g} equations per parameter (fewer than "
            f"{FEW_EQUATIONS_PER_PARAMETER}); measure more configurations or estimate fewer "
            "(--estimate, --fix)"
        )
    causes.append(
        "overfitting: some estimated parameters are poorly excited by these configurations "
        "(see their standard deviations in the result); estimate fewer (--estimate, --fix) or "
        "spread the configurations over the workspace"
    )
    listed = "; ".join(f"({i}) {c}" for i, c in enumerate(causes, 1))
    return f"{known}. Likely causes, most likely first: {listed}"


def _rows(rows: list[int]) -> str:
    shown = ", ".join(str(r) for r in rows[:8])
    return shown + (", ..." if len(rows) > 8 else "")


def _kfold_run(
    robot: _Robot, args: argparse.Namespace, data: Any, options: dict[str, Any], k: int
) -> dict[str, Any]:
    """Fit on k - 1 folds, predict the k-th; per-fold and pooled held-out errors."""
    import numpy as np

    from kalibrot_pin.solvers import calibrate

    folds = []
    pos2 = ori2 = 0.0
    n_pos = n_ori = 0
    cons, dists = [], []
    groups = data.placements()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i, (train, test) in enumerate(data.kfold(k, rng=args.seed, groups=groups)):
            res = calibrate(robot.model, train, test=test, verbose=0, **options)
            err = res.test_errors
            assert err is not None  # a test set was given
            fold = {
                "fold": i + 1,
                "train_samples": train.n_samples,
                "test_rows": [int(r) for r in test.rows] if test.rows is not None else None,
                "train_position_rms": res.train_errors.position_rms,
                "test_position_rms": err.position_rms,
                "test_orientation_rms": err.orientation_rms,
                "success": bool(res.success),
            }
            if groups is not None:
                fold["test_placements"] = sorted(set(test.placements().tolist()))
                fold["test_consistency"] = err.consistency
                fold["test_distance_error"] = err.distance_error
                if err.consistency is not None:
                    cons.append(err.consistency)
                if err.distance_error is not None:
                    dists.append(err.distance_error)
            folds.append(fold)
            if err.position_rms is not None:
                pos2 += err.position_rms**2 * test.n_samples
                n_pos += test.n_samples
            if err.orientation_rms is not None:
                ori2 += err.orientation_rms**2 * test.n_samples
                n_ori += test.n_samples
    return {
        "k": k,
        "seed": args.seed,
        "position_rms": float(np.sqrt(pos2 / n_pos)) if n_pos else None,
        "orientation_rms": float(np.sqrt(ori2 / n_ori)) if n_ori else None,
        "consistency": float(np.mean(cons)) if cons else None,
        "distance_error": float(np.mean(dists)) if dists else None,
        "folds": folds,
    }

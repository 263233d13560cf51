"""The ``kalibrot-pin`` command line: parses arguments, calls the library, writes files.

Subcommands: ``calibrate``, ``evaluate``, ``dh``, ``simulate``, ``view``, ``datasets`` and
``demo``. Every subcommand exits 0 on success and, on bad input, prints one line
``kalibrot-pin: error: ...`` to stderr and exits 2, having written nothing (outputs are
checked before any work and written atomically). Heavy modules are imported inside the
subcommands so that ``kalibrot-pin --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kalibrot_pin._version import __version__
from kalibrot_pin.exceptions import DataWarning, KalibrotError, OutputError, ProblemError

RESULT_FORMAT = "kalibrot-pin/result@1"


# --------------------------------------------------------------------------- helpers
@dataclass(frozen=True)
class _Robot:
    """The robot a command works on: a DH model, and the URDF chain it came from."""

    model: Any  # DHModel
    chain: Any = None  # URDFChain or None (bare DH model)
    spec: Any = None  # DHModelSpec (bounds, mask) for --dh
    source: str = ""
    inputs: tuple[Path, ...] = ()

    def describe(self) -> dict[str, Any]:
        info: dict[str, Any] = {
            "source": self.source,
            "joint_names": list(self.model.joint_names),
            "convention": self.model.convention,
        }
        if self.chain is not None:
            info.update(
                base_link=self.chain.base_link,
                tip=self.chain.tip,
                hayati_links=list(self.chain.hayati_links),
            )
        return info


def _add_robot_options(
    p: argparse.ArgumentParser, *, tip_required: bool = False, dataset: bool = False
) -> None:
    title = "robot (one of --urdf, --robot, --dh" + (", or --dataset)" if dataset else ")")
    g = p.add_argument_group(title)
    src = g.add_mutually_exclusive_group(required=not dataset)
    src.add_argument("--urdf", type=Path, metavar="FILE", help="a URDF file")
    src.add_argument(
        "--robot", metavar="NAME", help="an example-robot-data robot (ur5, panda, kinova, ...)"
    )
    src.add_argument(
        "--dh", type=Path, metavar="MODEL.json", help="a DH model file (docs/formats.md)"
    )
    g.add_argument(
        "--tip", metavar="FRAME", required=tip_required, help="tip link or frame of the chain"
    )
    g.add_argument("--base", metavar="LINK", help="base link of the chain (default: the URDF root)")
    g.add_argument(
        "--package-dir",
        action="append",
        default=[],
        metavar="DIR",
        help="directory resolving package:// paths (repeatable)",
    )
    g.add_argument(
        "--convention",
        choices=("standard", "modified"),
        default="standard",
        help="DH convention used for a URDF chain (default standard)",
    )


def _load_robot(args: argparse.Namespace) -> _Robot:
    if getattr(args, "loaded_dataset", None) is not None:
        ds = args.loaded_dataset
        return _Robot(
            ds.model,
            chain=ds.chain,
            spec=ds.spec,
            source=f"dataset:{ds.info.folder}",
            inputs=tuple(p.resolve() for p in ds.info.input_files),
        )
    if args.urdf is None and args.robot is None and args.dh is None:
        raise ProblemError("give the robot: one of --urdf FILE, --robot NAME, --dh MODEL.json")
    if getattr(args, "dh", None) is not None:
        from kalibrot_pin.model_io import read_dh_model

        _require_file(args.dh, "--dh")
        spec = read_dh_model(args.dh)
        return _Robot(spec.model, spec=spec, source=str(args.dh), inputs=(args.dh.resolve(),))
    if getattr(args, "robot", None) is not None:
        from kalibrot_pin.robots import load_robot_chain

        chain = load_robot_chain(args.robot, args.tip, args.base, convention=args.convention)
        return _Robot(chain.model, chain=chain, source=f"robot:{args.robot}")
    from kalibrot_pin.urdf import dh_from_urdf

    _require_file(args.urdf, "--urdf")
    if not args.tip:
        raise ProblemError("--tip FRAME is required with --urdf")
    dirs = [str(d) for d in args.package_dir] or [str(args.urdf.resolve().parent)]
    chain = dh_from_urdf(
        args.urdf, args.tip, args.base, package_dirs=dirs, convention=args.convention
    )
    return _Robot(chain.model, chain=chain, source=str(args.urdf), inputs=(args.urdf.resolve(),))


def _require_file(path: Path, option: str) -> None:
    if not path.is_file():
        raise ProblemError(f"{option}: file not found: {path}")


def _check_output(path: Path | None, inputs: Sequence[Path], force: bool, option: str) -> None:
    """Refuse, before any work, an output that is an input or exists without --force."""
    if path is None:
        return
    resolved = path.resolve()
    for inp in inputs:
        if resolved == Path(inp).resolve():
            raise OutputError(f"{option} {path} is also an input file; choose another output path")
    if path.exists() and not force:
        raise OutputError(f"{option} {path} exists; pass --force to replace it")
    if path.exists() and path.is_dir() and option != "--report":
        raise OutputError(f"{option} {path} is a directory")
    parent = resolved.parent
    if not parent.is_dir():
        raise OutputError(f"{option} {path}: directory {parent} does not exist")


def _write_json(path: Path, payload: dict[str, Any]) -> None:
    from kalibrot_pin._io import write_text_atomic

    write_text_atomic(path, json.dumps(payload, indent=1, allow_nan=False) + "\n", force=True)


def _names(value: str | None) -> list[str] | None:
    if value is None:
        return None
    return [s.strip() for s in value.split(",") if s.strip()]


def _floats(value: str, count: int, option: str) -> list[float]:
    try:
        out = [float(s) for s in value.split(",")]
    except ValueError as err:
        raise ProblemError(
            f"{option}: expected {count} comma-separated numbers, got {value!r}"
        ) from err
    if len(out) != count or not all(math.isfinite(v) for v in out):
        raise ProblemError(f"{option}: expected {count} comma-separated numbers, got {value!r}")
    return out


def _read_data(path: Path, robot: _Robot, args: argparse.Namespace, option: str) -> Any:
    from kalibrot_pin.dataset import read_measurements

    _require_file(path, option)
    prismatic = [
        n
        for n, t in zip(robot.model.joint_names, robot.model.joint_types, strict=True)
        if t == "prismatic"
    ]
    data = read_measurements(
        path,
        joint_names=robot.model.joint_names,
        length_unit=getattr(args, "length_unit", None) or "m",
        angle_unit=getattr(args, "angle_unit", None) or "rad",
        orientation="ignore" if getattr(args, "positions_only", False) else None,
        prismatic_joints=prismatic,
    )
    return _select(data, args, path)


def _select(data: Any, args: argparse.Namespace, path: Path) -> Any:
    """Apply --use-markers and --exclude-rows; warn about markers copied in every row."""
    from kalibrot_pin.datasets import duplicate_markers, exclude_rows, select_markers

    use = _ints(getattr(args, "use_markers", None), "--use-markers")
    if use is not None:
        data = select_markers(data, use, f"--use-markers: {path}")
    else:
        dup = duplicate_markers(data)
        if dup:
            pairs = ", ".join(f"{i} = {j}" for i, j in dup)
            warnings.warn(
                f"{path}: markers {pairs} are identical in every row (counted twice); "
                "choose markers with --use-markers",
                DataWarning,
                stacklevel=2,
            )
    rows = _ints(getattr(args, "exclude_rows", None), "--exclude-rows")
    if rows:
        data = exclude_rows(data, rows, f"--exclude-rows: {path}")
    return data


def _ints(value: str | None, option: str) -> list[int] | None:
    if value is None:
        return None
    try:
        out = [int(s) for s in value.split(",") if s.strip()]
    except ValueError:
        raise ProblemError(
            f"{option}: expected comma-separated positive integers, got {value!r}"
        ) from None
    if not out or any(v < 1 for v in out):
        raise ProblemError(f"{option}: expected comma-separated positive integers, got {value!r}")
    return out


def _root_from_base(robot: _Robot) -> Any:
    """``T_root_base`` (4, 4): pose of the chain's base link in the URDF root link, or None.

    Joints off the chain are at Pinocchio's neutral value. None for a bare DH model (no
    URDF: the measurement frame is then the pose of the DH world frame).
    """
    if robot.chain is None:
        return None
    import numpy as np

    from kalibrot_pin.urdf import parse_urdf

    # compose the joint origins from the root down to the base link (moving joints at zero,
    # which is Pinocchio's neutral value for them): no Pinocchio model needed
    tree = parse_urdf(robot.chain.urdf_text, robot.chain.source)
    T = np.eye(4)
    for name in tree.path_to(robot.chain.base_link):
        T = T @ tree.joints[name].origin
    return T


def _estimate_names(
    robot: _Robot, args: argparse.Namespace, n_markers: int, orientation: bool
) -> Any:
    """The names to estimate from --estimate / --fix / the DH file's mask, or None (defaults)."""
    from kalibrot_pin.problem import CalibrationProblem

    explicit = _names(args.estimate)
    fixed = set(_names(args.fix) or [])
    if explicit is None and not fixed and (robot.spec is None or robot.spec.estimate is None):
        return None
    probe = CalibrationProblem.create(
        robot.model,
        n_markers=n_markers,
        orientation="log" if orientation else "none",
        measurement_frame=args.measurement_frame,
        markers=None if args.markers == "tool" else "estimate",
    )
    names = list(probe.parameter_names)
    if explicit is not None:
        chosen = []
        for item in explicit:
            if item == "dh":
                chosen += list(robot.model.parameter_names)
            elif item in ("frame", "measurement_frame"):
                chosen += [
                    s for s, k in zip(names, probe.parameter_kinds, strict=True) if k == "frame"
                ]
            elif item == "markers":
                # marker rotations only when orientations are measured
                chosen += [
                    s
                    for s, k in zip(names, probe.parameter_kinds, strict=True)
                    if k == "marker" or (k == "marker_rot" and orientation)
                ]
            elif item in names:
                chosen.append(item)
            else:
                raise ProblemError(
                    f"--estimate: unknown parameter {item!r}; valid: {', '.join(names)}"
                )
    else:
        chosen = [s for s, e in zip(names, probe.estimate, strict=True) if e]
        if robot.spec is not None and robot.spec.estimate is not None:
            dh_names = robot.model.parameter_names
            off = {s for s, e in zip(dh_names, robot.spec.estimate, strict=True) if not e}
            chosen = [s for s in chosen if s not in off]
    for item in fixed:
        if item not in names:
            raise ProblemError(f"--fix: unknown parameter {item!r}; valid: {', '.join(names)}")
    return [s for s in chosen if s not in fixed]


def _bounds(robot: _Robot) -> Any:
    if robot.spec is None or robot.spec.lower is None or robot.spec.upper is None:
        return None
    names = robot.model.parameter_names
    return {
        s: (float(lo), float(hi))
        for s, lo, hi in zip(names, robot.spec.lower, robot.spec.upper, strict=True)
        if math.isfinite(lo) or math.isfinite(hi)
    }


def _result_payload(
    result: Any, robot: _Robot, args: argparse.Namespace, elapsed: float
) -> dict[str, Any]:
    return result_payload(result, robot, args.length_unit or "m", elapsed)


def result_payload(
    result: Any, robot: _Robot, length_unit: str = "m", elapsed: float | None = None
) -> dict[str, Any]:
    """RESULT.json content: ``result.to_dict()`` with the frames a URDF user needs.

    ``measurement_frame`` is the pose of the URDF ROOT link in the measurement frame (so
    that ``p = measurement_frame * FK_root_tip(q) * markers[k]`` with the calibrated URDF
    alone, joints off the chain at zero); ``measurement_frame_base_link`` is the pose of
    the chain's base link (the DH world frame) in the measurement frame.
    """
    import numpy as np

    from kalibrot_pin._se3 import inverse, xyz_quat_from_pose

    def pose(T: Any) -> dict[str, list[float]]:
        xyz, quat = xyz_quat_from_pose(np.asarray(T, dtype=float))
        return {"xyz": [float(v) for v in xyz], "quat_xyzw": [float(v) for v in quat]}

    payload = result.to_dict()
    payload["format"] = RESULT_FORMAT
    payload["robot"] = robot.describe()
    payload["units"] = {"length": "m", "angle": "rad", "input_length_unit": length_unit}
    if elapsed is not None:
        payload["wall_time"] = elapsed
    T_sensor_base = np.asarray(result.measurement_frame, dtype=float)
    T_root_base = _root_from_base(robot)
    payload["measurement_frame_base_link"] = pose(T_sensor_base)
    if T_root_base is not None:
        payload["measurement_frame"] = pose(T_sensor_base @ inverse(T_root_base))
        payload["root_link"] = _root_link(robot)
        payload["measurement_frame_meaning"] = (
            f"pose of the URDF root link {payload['root_link']!r} in the measurement frame: "
            "p = measurement_frame * FK_root_tip(q) * markers[k] (joints off the chain at 0); "
            "measurement_frame_base_link is the pose of the chain's base link "
            f"{robot.chain.base_link!r}"
        )
    else:
        payload["measurement_frame_meaning"] = (
            "pose of the DH model's world frame in the measurement frame: "
            "p = measurement_frame * FK_tool(q) * markers[k]"
        )
    payload["markers_meaning"] = "pose of each marker in the tip frame, in the CSV marker order"
    return payload


def _root_link(robot: _Robot) -> str:
    from kalibrot_pin.urdf import parse_urdf

    roots = parse_urdf(robot.chain.urdf_text, robot.chain.source).roots
    return str(roots[0]) if roots else ""


def _write_model_output(robot: _Robot, result: Any, out: Path) -> None:
    """Write the calibrated model: a patched URDF, or a DH JSON / generated URDF."""
    markers = list(result.markers)
    if robot.chain is not None:
        from kalibrot_pin.urdf_export import write_calibrated_urdf

        write_calibrated_urdf(
            robot.chain, result.model, out, measurement_frame=None, markers=markers, force=True
        )
        return
    if out.suffix.lower() == ".json":
        from kalibrot_pin.model_io import write_dh_model

        spec = robot.spec
        write_dh_model(
            out,
            result.model,
            lower=None if spec is None else spec.lower,
            upper=None if spec is None else spec.upper,
            estimate=None if spec is None else spec.estimate,
            force=True,
        )
        return
    from kalibrot_pin._io import write_text_atomic
    from kalibrot_pin.urdf_export import urdf_from_dh

    write_text_atomic(out, urdf_from_dh(result.model), force=True)


# --------------------------------------------------------------------------- commands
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
    from kalibrot_pin.datasets import load_dataset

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
    if args.components is None and info.components is not None:
        args.components = ",".join(info.components)
    if args.orientation is None:
        args.orientation = info.orientation_residual
    if args.measurement_frame is None:
        args.measurement_frame = info.measurement_frame
    if args.markers is None:
        args.markers = info.marker_mode
    if args.solver is None and info.solver is not None:
        args.solver = info.solver


def _calibration_options(robot: _Robot, args: argparse.Namespace, data: Any) -> dict[str, Any]:
    """Keyword arguments of :func:`kalibrot_pin.calibrate` from the command line."""
    weights = None
    comps = _names(args.components)
    if comps is not None:
        if not comps:
            raise ProblemError("--components: expected comma-separated names such as x,y,z")
        weights = dict.fromkeys(comps, 1.0)
    return {
        "solver": args.solver,
        "estimate": _estimate_names(robot, args, data.n_markers, data.has_orientation),
        "bounds": _bounds(robot),
        "weights": weights,
        "orientation": args.orientation,
        "measurement_frame": args.measurement_frame,
        "markers": None if args.markers == "tool" else "estimate",
        "loss": args.loss,
        "loss_scale": args.loss_scale,
        "max_iter": args.max_iter,
        "damping": args.damping,
        "identifiable_only": not args.all_parameters,
        "outlier_threshold": args.outlier_threshold,
    }


def _check_numbers(args: argparse.Namespace) -> None:
    """Reject out-of-range numeric options before any work."""
    checks = [
        ("--max-iter", args.max_iter, args.max_iter is not None and args.max_iter >= 1),
        ("--damping", args.damping, math.isfinite(args.damping) and args.damping >= 0),
    ]
    for option, value in (
        ("--loss-scale", args.loss_scale),
        ("--outlier-threshold", args.outlier_threshold),
    ):
        if value is not None:
            checks.append((option, value, math.isfinite(value) and value > 0))
    if args.test_fraction is not None:
        f = args.test_fraction
        checks.append(("--test-fraction", f, math.isfinite(f) and 0 < f < 1))
    if args.kfold is not None:
        checks.append(("--kfold", args.kfold, args.kfold >= 2))
    for option, value, ok in checks:
        if not ok:
            expected = {
                "--max-iter": "an integer >= 1",
                "--damping": "a finite number >= 0",
                "--test-fraction": "a number in (0, 1)",
                "--kfold": "an integer >= 2",
            }.get(option, "a finite number > 0")
            raise ProblemError(f"{option}: expected {expected}, got {value!r}")


def _kfold(
    robot: _Robot, args: argparse.Namespace, data: Any, options: dict[str, Any]
) -> dict[str, Any]:
    """K-fold cross-validation: held-out errors of fits on k - 1 folds."""
    import numpy as np

    from kalibrot_pin.calibrate import calibrate
    from kalibrot_pin.exceptions import DatasetError

    k = int(args.kfold)
    if k > data.n_samples:
        raise DatasetError(f"--kfold {k}: the data have only {data.n_samples} configurations")
    folds = []
    pos2 = ori2 = 0.0
    n_pos = n_ori = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i, (train, test) in enumerate(data.kfold(k, rng=args.seed)):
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
        "folds": folds,
    }


def _cmd_calibrate(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    if args.out is None and args.result is None and args.report is None:
        raise ProblemError("nothing to write: give --out, --result and/or --report")
    _check_numbers(args)
    _apply_dataset(args)
    ds = args.loaded_dataset
    if ds is None and args.data is None:
        raise ProblemError("give the measurements: --data TRAIN.csv (or --dataset DIR)")
    args.solver = args.solver or "pinv"
    args.orientation = args.orientation or "log"
    args.measurement_frame = args.measurement_frame or "estimate"
    args.markers = args.markers or "estimate"
    robot = _load_robot(args)
    inputs = list(robot.inputs)
    inputs += [p.resolve() for p in (args.data, args.test) if p is not None]
    _check_output(args.out, inputs, args.force, "--out")
    _check_output(args.result, inputs, args.force, "--result")
    _check_output(args.report, inputs, args.force, "--report")
    outs = [p.resolve() for p in (args.out, args.result) if p is not None]
    if len(set(outs)) != len(outs):
        raise OutputError("--out and --result must be different files")
    if ds is not None:
        data = _select_rows(ds.train, args)
        test: Any = ds.test if ds.test is not None else None
    else:
        data = _read_data(args.data, robot, args, "--data")
        test = None
    if args.test is not None:
        test = _read_data(args.test, robot, args, "--test")
    elif test is None:
        test = args.test_fraction
    from kalibrot_pin.calibrate import calibrate

    options = _calibration_options(robot, args, data)
    result = calibrate(robot.model, data, test=test, verbose=args.verbose, rng=args.seed, **options)
    payload = _result_payload(result, robot, args, 0.0) if args.result is not None else None
    if args.kfold is not None:
        cv = _kfold(robot, args, data, options)
        if payload is not None:
            payload["kfold"] = cv
    if args.out is not None:
        _write_model_output(robot, result, args.out)
    if payload is not None:
        payload["wall_time"] = time.perf_counter() - t0
        _write_json(args.result, payload)
    if args.report is not None:
        _write_report(args.report, result, data, test, robot)
    if not args.quiet:
        print(result.summary())
        if args.kfold is not None:
            pos = cv["position_rms"]
            ori = cv["orientation_rms"]
            line = f"  {cv['k']}-fold held-out: position RMS "
            line += "-" if pos is None else f"{pos * 1e3:.4g} mm"
            if ori is not None:
                line += f", rotation RMS {math.degrees(ori):.4g} deg"
            print(line)
        for path in (args.out, args.result, args.report):
            if path is not None:
                print(f"wrote {path}")
    return 0 if result.success else 1


def _select_rows(data: Any, args: argparse.Namespace) -> Any:
    """--use-markers and --exclude-rows on a dataset's measurements."""
    from kalibrot_pin.datasets import exclude_rows, select_markers

    use = _ints(getattr(args, "use_markers", None), "--use-markers")
    if use is not None:
        data = select_markers(data, use, f"--use-markers: {data.source}")
    rows = _ints(getattr(args, "exclude_rows", None), "--exclude-rows")
    if rows:
        data = exclude_rows(data, rows, f"--exclude-rows: {data.source}")
    return data


def _write_report(directory: Path, result: Any, data: Any, test: Any, robot: _Robot) -> None:
    from kalibrot_pin.report import write_report

    nominal_scene = calibrated_scene = None
    if robot.chain is not None:
        nominal_scene, calibrated_scene = _urdf_scenes(robot, result)
    write_report(
        directory,
        result,
        data,
        test if not isinstance(test, float) else None,
        nominal_scene=nominal_scene,
        calibrated_scene=calibrated_scene,
        force=True,
    )


def _urdf_scenes(robot: _Robot, result: Any) -> tuple[Any, Any]:
    """(pinocchio model, visual geometry) of the nominal and the calibrated URDF."""
    from kalibrot_pin.viewer import urdf_scene_robots

    return urdf_scene_robots(robot.chain, result.model)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    import numpy as np

    from kalibrot_pin._se3 import pose_from_xyz_quat
    from kalibrot_pin.problem import CalibrationProblem
    from kalibrot_pin.result import compute_errors

    robot = _load_robot(args)
    _require_file(args.result, "--result")
    try:
        payload = json.loads(args.result.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ProblemError(f"--result {args.result}: not a readable JSON file ({err})") from err
    if not isinstance(payload, dict) or payload.get("format") != RESULT_FORMAT:
        raise ProblemError(f"--result {args.result}: expected a {RESULT_FORMAT!r} file")
    try:
        frame = pose_from_xyz_quat(
            payload["measurement_frame"]["xyz"], payload["measurement_frame"]["quat_xyzw"]
        )
        markers = [pose_from_xyz_quat(m["xyz"], m["quat_xyzw"]) for m in payload["markers"]]
        if not markers:
            raise ValueError("no marker")
    except (KeyError, TypeError, ValueError) as err:
        raise ProblemError(
            f"--result {args.result}: missing or malformed 'measurement_frame'/'markers' ({err})"
        ) from err
    T_root_base = _root_from_base(robot)
    if T_root_base is not None:
        frame = np.asarray(frame) @ T_root_base  # root pose -> base-link pose in the sensor
    data = _read_data(args.data, robot, args, "--data")
    if data.n_markers != len(markers) and not (data.n_markers == 0 and len(markers) == 1):
        raise ProblemError(
            f"--data {args.data} has {data.n_markers} markers but --result {args.result} has {len(markers)}"
        )
    orient = "log" if data.has_orientation else "none"
    problem = CalibrationProblem.create(
        robot.model,
        n_markers=data.n_markers,
        orientation=orient,
        measurement_frame=frame,
        markers=[np.asarray(T) for T in markers],
        identifiable_only=False,
    )
    obs = problem.observations(data)
    errors = compute_errors(problem, problem.initial_state(obs), obs)
    report = errors.to_dict()
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print(f"{args.data}: {errors.n_samples} samples")
        if errors.position_rms is not None:
            worst = errors.max_position_error or 0.0
            print(f"  position RMS {errors.position_rms * 1e3:.4f} mm, max {worst * 1e3:.4f} mm")
        if errors.orientation_rms is not None:
            print(f"  rotation RMS {math.degrees(errors.orientation_rms):.4f} deg")
        for k, v in errors.mse.items():
            unit = "mm^2" if k in ("x", "y", "z") else "rad^2"
            scale = 1e6 if k in ("x", "y", "z") else 1.0
            print(f"  MSE {k}: {v * scale:.6g} {unit}")
    return 0


def _cmd_dh(args: argparse.Namespace) -> int:
    import numpy as np

    robot = _load_robot(args)
    model = robot.model
    if args.json:
        from kalibrot_pin.model_io import dh_model_to_dict

        print(json.dumps(dh_model_to_dict(model), indent=1))
        return 0
    hay = set(
        getattr(robot.chain, "hayati_links", ()) or [i + 1 for i, h in enumerate(model.hayati) if h]
    )
    print(
        f"{model.name}: {model.n_joints} joints, {model.convention} DH (lengths in m, angles in rad)"
    )
    print(
        f"{'#':>2} {'joint':<22} {'type':<9} {'d / beta':>12} {'theta':>12} {'a':>12} {'alpha':>12}"
    )
    for i in range(model.n_joints):
        d, th, a, al = model.params[i]
        tag = " (Hayati: beta)" if (i + 1) in hay else ""
        print(
            f"{i + 1:>2} {model.joint_names[i]:<22} {model.joint_types[i]:<9} "
            f"{d:>12.6f} {th:>12.6f} {a:>12.6f} {al:>12.6f}{tag}"
        )
    np.set_printoptions(precision=6, suppress=True)
    print("base (T_world_0):")
    print(np.array2string(model.base))
    print("tool (T_n_tool):")
    print(np.array2string(model.tool))
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from kalibrot_pin._se3 import matrix_from_rpy, transform
    from kalibrot_pin.dataset import write_measurements
    from kalibrot_pin.simulate import (
        paper_configurations,
        perturb_model,
        random_configurations,
        simulate_measurements,
    )

    robot = _load_robot(args)
    _check_output(args.out, robot.inputs, args.force, "--out")
    _check_output(args.true_out, robot.inputs, args.force, "--true-out")
    rng = np.random.default_rng(args.seed)
    model = robot.model
    true = perturb_model(model, rng=rng) if args.perturb else model
    if args.protocol == "paper":
        if model.joint_limits is not None and np.all(np.isfinite(model.joint_limits)):
            lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
        else:
            lo = np.where(model.is_prismatic, 0.0, -np.pi)
            hi = np.where(model.is_prismatic, 0.5, np.pi)
        q = paper_configurations(lo, hi)
    else:
        q = random_configurations(model, args.samples, rng)
    frame = None
    if args.frame:
        v = _floats(args.frame, 6, "--frame")
        frame = transform(matrix_from_rpy(np.array(v[3:])), np.array(v[:3]))
    markers = None
    if args.marker:
        v = _floats(args.marker, 3, "--marker")
        markers = [np.array(v)]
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
    write_measurements(args.out, data, length_unit=args.length_unit, force=args.force)
    if args.true_out is not None:
        if robot.chain is not None:
            from kalibrot_pin.urdf_export import write_calibrated_urdf

            write_calibrated_urdf(robot.chain, true, args.true_out, force=args.force)
        else:
            from kalibrot_pin.model_io import write_dh_model

            write_dh_model(args.true_out, true, force=args.force)
    print(
        f"wrote {args.out}: {data.n_samples} configurations, {data.n_markers} marker(s)"
        + (", orientation" if data.has_orientation else "")
    )
    if args.true_out is not None:
        print(f"wrote {args.true_out} (the simulated true robot)")
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    robot = _load_robot(args)
    if args.html is not None:
        _check_output(args.html, robot.inputs, args.force, "--html")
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
        viewer.write_static_html(args.html, nominal, calibrated, force=args.force, **options)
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


def _cmd_datasets(args: argparse.Namespace) -> int:
    from kalibrot_pin.datasets import (
        describe_dataset,
        find_datasets,
        generate_paper_datasets,
        generator_cases,
        load_dataset,
    )

    if args.generate is not None:
        cases = generator_cases(args.generate)
        if args.folder is None:
            raise ProblemError(
                "--generate NAME needs the output folder: datasets --generate NAME DIR"
            )
        folders = generate_paper_datasets(
            args.folder, cases, noise_position=args.noise, seed=args.seed, force=args.force
        )
        for f in folders:
            print(f"wrote {f}/ (dataset.json, measurements.csv, model.json, true.json)")
        return 0
    root = args.folder if args.folder is not None else Path.cwd()
    found = find_datasets(root)
    if not found:
        raise ProblemError(f"{root}: no dataset folder (no dataset.json) found")
    reports: list[dict[str, Any]] = []
    failures = 0
    for folder in found:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                info = load_dataset(folder)
            reports.append({"valid": True, **describe_dataset(info)})
        except KalibrotError as err:
            failures += 1
            reports.append({"valid": False, "folder": str(folder), "error": str(err)})
    if args.json:
        print(json.dumps(reports, indent=1))
    else:
        for r in reports:
            if not r["valid"]:
                print(f"INVALID {r['folder']}: {r['error']}")
                continue
            tr = r["train"]
            what = f"{tr['samples']} samples, {tr['markers']} marker(s)"
            what += ", orientation" if tr["orientation"] else ""
            if r["test"]:
                what += f"; test {r['test']['samples']} samples"
            chain = f" {r['base']} -> {r['tip']}," if r["tip"] else ""
            print(f"ok {r['name']}: {r['robot']},{chain} {len(r['joints'])} joints; {what}")
            print(f"   {r['folder']}  licence: {r['licence'] or '-'}")
            for w in r["warnings"]:
                print(f"   warning: {w}")
    if failures:
        print(
            f"kalibrot-pin: error: {failures} of {len(reports)} dataset(s) are invalid",
            file=sys.stderr,
        )
        return 2
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from kalibrot_pin.demo import run_demo

    t0 = time.perf_counter()
    summary = run_demo(args.out, force=args.force, solver=args.solver, report=not args.no_report)
    print(summary)
    print(f"demo finished in {time.perf_counter() - t0:.1f} s; outputs in {args.out}/")
    return 0


# --------------------------------------------------------------------------- parser
class _UsageError(Exception):
    """An argparse error, reported as one ``kalibrot-pin: error:`` line."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``kalibrot-pin: error: calibrate: ...``), no exit."""

    def error(self, message: str) -> Any:  # type: ignore[override]
        command = self.prog.removeprefix("kalibrot-pin").strip()
        where = f"{command}: " if command else ""
        raise _UsageError(
            f"{where}{message} (see kalibrot-pin {command} --help)".replace("  ", " ")
        )


def get_argument_parser() -> argparse.ArgumentParser:
    """The argument parser of ``kalibrot-pin`` with all subcommands."""
    parser = _Parser(
        prog="kalibrot-pin",
        description="Robot kinematic calibration on DH models and URDFs, checked with Pinocchio.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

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
    cal.add_argument("--data", type=Path, metavar="TRAIN.csv", help="training measurements")
    tg = cal.add_mutually_exclusive_group()
    tg.add_argument("--test", type=Path, metavar="TEST.csv", help="held-out measurements")
    tg.add_argument(
        "--test-fraction", type=float, metavar="F", help="hold out a seeded fraction of --data"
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
        "--use-markers",
        metavar="LIST",
        help="CSV marker numbers to use, e.g. 1 or 1,2,3 (default all)",
    )
    cal.add_argument(
        "--exclude-rows",
        metavar="LINES",
        help="leave out these CSV line numbers (as reported in the result's outliers)",
    )
    cal.add_argument(
        "--kfold",
        type=int,
        metavar="K",
        help="also report K-fold cross-validated (held-out) errors",
    )
    cal.add_argument("--positions-only", action="store_true", help="ignore orientation columns")
    cal.add_argument(
        "--estimate",
        metavar="NAMES",
        help="comma-separated parameters to estimate ('dh', 'frame', 'markers' or names)",
    )
    cal.add_argument("--fix", metavar="NAMES", help="comma-separated parameters to hold at nominal")
    cal.add_argument(
        "--measurement-frame",
        choices=("estimate", "identity"),
        help="estimate the sensor frame (default) or take it as the robot base frame",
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
    cal.add_argument("--loss-scale", type=float, metavar="M", help="robust loss scale [m]")
    cal.add_argument(
        "--outlier-threshold",
        type=float,
        metavar="M",
        help="outlier distance [m] (default 3 robust sigmas)",
    )
    cal.add_argument("--max-iter", type=int, default=100, help="maximum iterations (default 100)")
    cal.add_argument(
        "--damping", type=float, default=1e-3, help="initial Levenberg-Marquardt lambda"
    )
    cal.add_argument(
        "--all-parameters",
        action="store_true",
        help="estimate unidentifiable parameters too (not recommended)",
    )
    cal.add_argument("--seed", type=int, default=0, help="seed of the test split")
    cal.add_argument(
        "--verbose", type=int, choices=(0, 1, 2), default=0, help="solver output level"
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

    ev = sub.add_parser(
        "evaluate",
        help="errors of a calibrated model on other data",
        description="Predict p = measurement_frame * FK_tip(q) * marker from a calibrated URDF and "
        "RESULT.json, and report the errors on a measurement CSV.",
    )
    _add_robot_options(ev)
    ev.add_argument("--result", type=Path, required=True, metavar="RESULT.json")
    ev.add_argument("--data", type=Path, required=True, metavar="TEST.csv")
    ev.add_argument("--length-unit", choices=("m", "cm", "mm"), default="m")
    ev.add_argument("--angle-unit", choices=("rad", "deg"), default="rad")
    ev.add_argument("--positions-only", action="store_true", help="ignore orientation columns")
    ev.add_argument("--use-markers", metavar="LIST", help="CSV marker numbers to use")
    ev.add_argument("--exclude-rows", metavar="LINES", help="leave out these CSV line numbers")
    ev.add_argument("--json", action="store_true", help="print the errors as JSON")
    ev.set_defaults(func=_cmd_evaluate)

    dh = sub.add_parser(
        "dh",
        help="print the DH table of a URDF chain",
        description="Print the DH table (and base/tool transforms) of a URDF chain or DH model.",
    )
    _add_robot_options(dh)
    dh.add_argument("--json", action="store_true", help="print the DH model file (docs/formats.md)")
    dh.set_defaults(func=_cmd_dh)

    sim = sub.add_parser(
        "simulate",
        help="write a simulated measurement CSV",
        description="Simulate measurements of a (optionally perturbed) robot: the Kalibrot paper's "
        "protocol or random configurations, noise, an unknown sensor frame and a marker.",
    )
    _add_robot_options(sim)
    sim.add_argument("--out", type=Path, required=True, metavar="DATA.csv")
    sim.add_argument("--protocol", choices=("random", "paper"), default="random")
    sim.add_argument("--samples", type=int, default=300, help="random configurations (default 300)")
    sim.add_argument(
        "--noise", type=float, default=5e-5, help="position noise std [m] (default 5e-5)"
    )
    sim.add_argument("--orientation", action="store_true", help="also measure the orientation")
    sim.add_argument(
        "--orientation-noise", type=float, default=0.0, help="orientation noise std [rad]"
    )
    sim.add_argument(
        "--frame",
        metavar="X,Y,Z,R,P,Y",
        help="sensor frame: pose of the base in the sensor [m, rad]",
    )
    sim.add_argument("--marker", metavar="X,Y,Z", help="marker position in the tip frame [m]")
    sim.add_argument(
        "--perturb", action="store_true", help="simulate a perturbed 'true' robot (~1 mm, 0.15 deg)"
    )
    sim.add_argument(
        "--true-out", type=Path, metavar="FILE", help="write the true robot (URDF or DH JSON)"
    )
    sim.add_argument("--length-unit", choices=("m", "cm", "mm"), default="m")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--force", action="store_true", help="replace existing outputs")
    sim.set_defaults(func=_cmd_simulate)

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

    dsp = sub.add_parser(
        "datasets",
        help="list and validate dataset folders, or generate the paper's simulated sets",
        description="List and validate every dataset folder (a folder with a dataset.json, "
        "docs/datasets.md) under FOLDER (default: the current folder), or, with --generate, "
        "write the Kalibrot paper's simulated datasets (3R, Stanford arm, KUKA) into FOLDER.",
    )
    dsp.add_argument("folder", nargs="?", type=Path, metavar="FOLDER")
    dsp.add_argument(
        "--generate",
        metavar="NAME",
        help="paper-3r, paper-stanford, paper-kuka or paper (all three)",
    )
    dsp.add_argument("--noise", type=float, default=0.0, help="position noise std [m] (default 0)")
    dsp.add_argument("--seed", type=int, default=0, help="seed of the noise")
    dsp.add_argument("--json", action="store_true", help="print the listing as JSON")
    dsp.add_argument("--force", action="store_true", help="replace generated files")
    dsp.set_defaults(func=_cmd_datasets)

    demo = sub.add_parser(
        "demo",
        help="calibrate the bundled example end to end",
        description="Simulate a UR5 (example-robot-data) off by ~1 mm and 0.2 deg, measured by a "
        "laser tracker of unknown pose with a marker 10 cm from the flange; calibrate it and write "
        "the data, the calibrated URDF, RESULT.json and the report into --out.",
    )
    demo.add_argument("--out", type=Path, default=Path("kalibrot-demo"), metavar="DIR")
    demo.add_argument("--solver", choices=("pinv", "qp"), default="pinv")
    demo.add_argument("--no-report", action="store_true", help="skip the HTML report")
    demo.add_argument("--force", action="store_true", help="replace a previous demo in --out")
    demo.set_defaults(func=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 success, 1 not converged, 2 bad input).

    Errors are one line on stderr, ``kalibrot-pin: error: ...``, never a traceback; a
    closed output pipe (``kalibrot-pin dh ... | head``) ends the command quietly.
    """
    parser = get_argument_parser()
    try:
        args = parser.parse_args(argv)
    except _UsageError as err:
        print(f"kalibrot-pin: error: {err}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help, --version
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    with warnings.catch_warnings():
        # warnings are part of the tool's output: one line each on stderr, whatever the
        # caller's warning filters (e.g. a test runner's) say
        warnings.simplefilter("default")
        warnings.simplefilter("ignore", DeprecationWarning)  # third-party deprecations
        warnings.showwarning = _show_warning
        return _run(args)


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    print(f"kalibrot-pin: warning: {_one_line(message)}", file=sys.stderr)  # type: ignore[arg-type]


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args))
    except BrokenPipeError:
        _silence_stdout()
        return 0
    except KalibrotError as err:
        print(f"kalibrot-pin: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"kalibrot-pin: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("kalibrot-pin: interrupted", file=sys.stderr)
        return 130


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def _silence_stdout() -> None:
    """After EPIPE: point stdout at /dev/null so the interpreter's final flush is quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # pragma: no cover - no real stdout
        pass

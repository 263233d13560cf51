"""Pieces shared by the commands.

The robot options and the robot they load, the measurement files, the checks of the output
paths (made before any work) and the parsing of option values.
"""

from __future__ import annotations

import argparse
import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kalibrot_pin.exceptions import DataWarning, OutputError, ProblemError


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
    p: argparse.ArgumentParser,
    *,
    tip_required: bool = False,
    dataset: bool = False,
    optional: str | None = None,
) -> None:
    """The robot options; ``optional``: the title's note when none of them is required."""
    title = "robot (one of --urdf, --robot, --dh" + (", or --dataset)" if dataset else ")")
    if optional is not None:
        title = f"robot (at most one of --urdf, --robot, --dh; {optional})"
    g = p.add_argument_group(title)
    src = g.add_mutually_exclusive_group(required=not dataset and optional is None)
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
        from kalibrot_pin.data.model_file import read_dh_model

        _require_file(args.dh, "--dh")
        spec = read_dh_model(args.dh)
        return _Robot(spec.model, spec=spec, source=str(args.dh), inputs=(args.dh.resolve(),))
    if getattr(args, "robot", None) is not None:
        from kalibrot_pin.urdf import load_robot_chain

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


def _names(value: str | None) -> list[str] | None:
    if value is None:
        return None
    return [s.strip() for s in value.split(",") if s.strip()]


# plain ASCII decimal notation only (Python's float() and int() also take "1_0.5", "nan" and
# full-width or other Unicode digits)
_DECIMAL_RE = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_INTEGER_RE = re.compile(r"[+-]?[0-9]+")


def number(text: str) -> float:
    """A finite float written in plain ASCII decimal notation (an argparse ``type``).

    Raises:
        ValueError: Anything else (argparse then says ``invalid number value``).
    """
    s = text.strip()
    value = float(s) if _DECIMAL_RE.fullmatch(s) else math.nan
    if not math.isfinite(value):
        raise ValueError(f"not a finite number in decimal notation: {text!r}")
    return value


def limit(text: str) -> float:
    """A threshold: a number in plain ASCII decimal notation, or ``inf`` (an argparse ``type``).

    Raises:
        ValueError: Anything else (argparse then says ``invalid limit value``).
    """
    s = text.strip()
    if s.lower() in ("inf", "+inf"):
        return math.inf
    return number(s)


def integer(text: str) -> int:
    """An integer written in plain ASCII digits (an argparse ``type``).

    Raises:
        ValueError: Anything else (argparse then says ``invalid integer value``).
    """
    s = text.strip()
    if not _INTEGER_RE.fullmatch(s) or len(s) > 18:
        raise ValueError(f"not an integer in plain digits: {text!r}")
    return int(s)


def _floats(value: str, count: int, option: str) -> list[float]:
    try:
        out = [number(s) for s in value.split(",")]
    except ValueError as err:
        raise ProblemError(
            f"{option}: expected {count} comma-separated numbers, got {value!r}"
        ) from err
    if len(out) != count or not all(math.isfinite(v) for v in out):
        raise ProblemError(f"{option}: expected {count} comma-separated numbers, got {value!r}")
    return out


def _read_data(path: Path, robot: _Robot, args: argparse.Namespace, option: str) -> Any:
    from kalibrot_pin.data.csv import read_measurements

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
    from kalibrot_pin.data.datasets import duplicate_markers, exclude_rows, select_markers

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
        out = [integer(s) for s in value.split(",") if s.strip()]
    except ValueError:
        raise ProblemError(
            f"{option}: expected comma-separated positive integers, got {value!r}"
        ) from None
    if not out or any(v < 1 for v in out):
        raise ProblemError(f"{option}: expected comma-separated positive integers, got {value!r}")
    return out

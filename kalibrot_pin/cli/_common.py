"""Pieces shared by the commands.

The robot options and the robot they load (a chain, a sensor chain, a tree; the chain to
the ``<tip>_calibrated`` link of a calibrated URDF), the measurement files, the range checks
of numeric options and the parsing of option values. The output paths are checked by
:class:`kalibrot_pin.files.OutputTransaction`.
"""

from __future__ import annotations

import argparse
import math
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kalibrot_pin.exceptions import DataWarning, ProblemError


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Wraps the description's paragraphs; keeps indented lines (the examples) as written."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        out: list[str] = []
        for block in re.split(r"\n\s*\n", text.strip("\n")):
            if block.startswith(" ") or "\n " in block:  # an indented block: as written
                out.append("".join(indent + line for line in block.splitlines(keepends=True)))
            else:
                out.append(argparse.HelpFormatter._fill_text(self, block, width, indent))
        return "\n\n".join(out)


def examples(*lines: str) -> dict[str, Any]:
    """The ``add_parser`` keywords of a command's help ending with example command lines.

    Each of ``lines`` is one command line (``kalibrot-pin calibrate ...``), optionally
    followed by a comment (``# exits 4 ...``, the exit status when not 0);
    ``tests/test_help_examples.py`` runs them (in a folder holding ``kalibrot-pin demo --out
    kalibrot-demo``'s files, one command's examples in order).
    """
    body = "\n".join(f"  {line}" for line in lines)
    return {"formatter_class": _HelpFormatter, "epilog": f"examples:\n{body}"}


@dataclass(frozen=True)
class _Robot:
    """The robot a command works on: a DH model, and the URDF chain it came from."""

    model: Any  # DHModel
    chain: Any = None  # URDFChain or None (bare DH model)
    spec: Any = None  # DHModelSpec (bounds, mask) for --dh
    source: str = ""
    inputs: tuple[Path, ...] = ()
    sensor_chain: Any = None  # URDFChain to the sensor link (--sensor), or None
    branches: Any = None  # tip -> URDFChain from the trunk (--tip A,B), or None

    @property
    def tree(self) -> Any:
        """The robot's chains (a KinematicTree): main, sensor chain (--sensor), branches."""
        from kalibrot_pin.model import KinematicTree

        return KinematicTree(
            self.model,
            None if self.sensor_chain is None else self.sensor_chain.model,
            {t: c.model for t, c in (self.branches or {}).items()},
        )

    def _extra(self) -> list[Any]:
        out = [] if self.sensor_chain is None else [self.sensor_chain]
        return out + list((self.branches or {}).values())

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The joints the data hold: the main chain's, then the sensor chain's, the branches'."""
        return tuple(self.model.joint_names) + tuple(
            n for c in self._extra() for n in c.model.joint_names
        )

    @property
    def joint_types(self) -> tuple[str, ...]:
        """Joint types in the order of :attr:`joint_names`."""
        return tuple(self.model.joint_types) + tuple(
            t for c in self._extra() for t in c.model.joint_types
        )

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
        if self.branches:
            info["branches"] = {
                t: {"joint_names": list(c.model.joint_names), "marker": k + 1}
                for k, (t, c) in enumerate(self.branches.items())
            }
        if self.sensor_chain is not None:
            info["sensor"] = {
                "link": self.sensor_chain.tip,
                "joint_names": list(self.sensor_chain.model.joint_names),
                "hayati_links": list(self.sensor_chain.hayati_links),
            }
        return info


def _add_robot_options(
    p: argparse.ArgumentParser,
    *,
    tip_required: bool = False,
    dataset: bool = False,
    optional: str | None = None,
    trees: bool = True,
) -> None:
    """The robot options; ``optional``: the title's note when none of them is required.

    ``trees``: the command calibrates a tree (``--sensor LINK``, ``--tip A,B``); without it
    there is no ``--sensor`` and :func:`_load_robot` refuses several tips.
    """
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
    if trees:
        g.add_argument(
            "--sensor",
            metavar="LINK",
            help="the measurements are in the frame of this link of the same URDF (a camera on "
            "the robot): the tip and sensor branches from their common ancestor are calibrated "
            "together (the data hold the joints of both)",
        )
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


def _load_robot(args: argparse.Namespace, *, trees: bool = True) -> _Robot:
    """The robot of the options: the --dataset's, a --dh model, a --robot or a --urdf chain.

    A URDF chain can come with a sensor chain (``--sensor LINK``) or be a tree (``--tip
    A,B``; only when ``trees``).
    """
    if getattr(args, "loaded_dataset", None) is not None:
        return _dataset_robot(args.loaded_dataset)
    if args.urdf is None and args.robot is None and args.dh is None:
        raise ProblemError("give the robot: one of --urdf FILE, --robot NAME, --dh MODEL.json")
    if getattr(args, "dh", None) is not None:
        return _dh_robot(args)
    sensor = getattr(args, "sensor", None)
    tips = _tips(args, trees)
    if tips is not None:
        return _load_tree(args, tips, sensor)
    if getattr(args, "robot", None) is not None:
        return _named_robot(args, sensor)
    return _urdf_robot(args, sensor)


def _dataset_robot(ds: Any) -> _Robot:
    """The robot of a loaded --dataset folder."""
    return _Robot(
        ds.model,
        chain=ds.chain,
        spec=ds.spec,
        source=f"dataset:{ds.info.folder}",
        inputs=tuple(p.resolve() for p in ds.info.input_files),
    )


def _dh_robot(args: argparse.Namespace) -> _Robot:
    """--dh MODEL.json: a bare DH model (its bounds and mask in ``spec``)."""
    from kalibrot_pin.data.model_file import read_dh_model

    if getattr(args, "sensor", None):
        raise ProblemError("--sensor LINK needs the robot's URDF: --urdf FILE or --robot NAME")
    _require_file(args.dh, "--dh")
    spec = read_dh_model(args.dh)
    return _Robot(spec.model, spec=spec, source=str(args.dh), inputs=(args.dh.resolve(),))


def _tips(args: argparse.Namespace, trees: bool) -> list[str] | None:
    """--tip A,B: the tips of a tree; None for one tip (or none)."""
    if not args.tip or "," not in args.tip:
        return None
    if not trees:
        raise ProblemError(
            f"--tip {args.tip}: this command takes one tip (several tips, a tree, are for "
            "calibrate, evaluate and view)"
        )
    return [t.strip() for t in args.tip.split(",")]


def _named_robot(args: argparse.Namespace, sensor: str | None) -> _Robot:
    """--robot NAME: an example-robot-data robot's chain (with its sensor chain for --sensor)."""
    from kalibrot_pin.urdf import dh_chains_from_urdf, load_robot_chain, load_robot_description

    source = f"robot:{args.robot}"
    if not sensor:
        chain = load_robot_chain(args.robot, args.tip, args.base, convention=args.convention)
        return _Robot(chain.model, chain=chain, source=source)
    desc = load_robot_description(args.robot)
    tip_chain, sensor_chain = dh_chains_from_urdf(
        desc.urdf_path,
        args.tip or desc.default_tip,
        sensor,
        args.base,
        package_dirs=desc.package_dirs,
        convention=args.convention,
    )
    return _Robot(tip_chain.model, chain=tip_chain, source=source, sensor_chain=sensor_chain)


def _urdf_robot(args: argparse.Namespace, sensor: str | None) -> _Robot:
    """--urdf FILE --tip FRAME: the URDF's chain (with its sensor chain for --sensor)."""
    from kalibrot_pin.urdf import dh_chains_from_urdf, dh_from_urdf

    _require_file(args.urdf, "--urdf")
    if not args.tip:
        raise ProblemError("--tip FRAME is required with --urdf")
    dirs = [str(d) for d in args.package_dir] or [str(args.urdf.resolve().parent)]
    source, inputs = str(args.urdf), (args.urdf.resolve(),)
    if sensor:
        tip_chain, sensor_chain = dh_chains_from_urdf(
            args.urdf, args.tip, sensor, args.base, package_dirs=dirs, convention=args.convention
        )
        return _Robot(
            tip_chain.model,
            chain=tip_chain,
            source=source,
            inputs=inputs,
            sensor_chain=sensor_chain,
        )
    chain = dh_from_urdf(
        args.urdf, args.tip, args.base, package_dirs=dirs, convention=args.convention
    )
    return _Robot(chain.model, chain=chain, source=source, inputs=inputs)


def _load_tree(args: argparse.Namespace, tips: list[str], sensor: str | None) -> _Robot:
    """--tip A,B: the trunk and one branch per tip (marker column k on tip k)."""
    from kalibrot_pin.urdf import dh_tree_from_urdf, load_robot_description

    if sensor:
        raise ProblemError("--sensor with several --tip frames is not supported; give one of them")
    if any(not t for t in tips):
        raise ProblemError(f"--tip: expected comma-separated frame names, got {args.tip!r}")
    inputs: tuple[Path, ...] = ()
    if getattr(args, "robot", None) is not None:
        desc = load_robot_description(args.robot)
        urdf, dirs, source = desc.urdf_path, desc.package_dirs, f"robot:{args.robot}"
    else:
        _require_file(args.urdf, "--urdf")
        urdf = args.urdf
        dirs = tuple(str(d) for d in args.package_dir) or (str(args.urdf.resolve().parent),)
        source, inputs = str(args.urdf), (args.urdf.resolve(),)
    trunk, branches = dh_tree_from_urdf(
        urdf, tips, args.base, package_dirs=dirs, convention=args.convention
    )
    return _Robot(trunk.model, chain=trunk, source=source, inputs=inputs, branches=branches)


def _calibrated_tip_chain(
    urdf: Any, text: str, chain: Any, base: str | None, **options: Any
) -> Any:
    """The chain to the ``<tip>_calibrated`` link of a calibrated URDF, or None.

    ``calibrate`` adds a ``<tip>_calibrated`` link carrying the calibrated tool when the tip
    is the child of the last moving joint: the calibrated model ends there. ``urdf``: the
    calibrated URDF (a path or its text), ``text`` its text, ``chain`` the chain to the tip;
    ``options``: of :func:`kalibrot_pin.urdf.dh_from_urdf`. None when the URDF has no such
    link, or the chain to it cannot be built or has other joints than ``chain``.
    """
    from kalibrot_pin.exceptions import FrameNotFound, URDFError
    from kalibrot_pin.urdf import dh_from_urdf

    special = f"{chain.tip_link}_calibrated"
    if not any(f"{c}{special}{c}" in text for c in "\"'"):
        return None
    try:
        found = dh_from_urdf(urdf, special, base, **options)
    except (FrameNotFound, URDFError):
        return None
    return found if found.joint_names == chain.joint_names else None


def _require_file(path: Path, option: str) -> None:
    if not path.is_file():
        raise ProblemError(f"{option}: file not found: {path}")


def _names(value: str | None) -> list[str] | None:
    if value is None:
        return None
    return [s.strip() for s in value.split(",") if s.strip()]


LENGTH_UNIT_CHOICES = ("m", "cm", "mm")
"""The ``--length-unit`` choices (the keys of ``kalibrot_pin.data.csv.LENGTH_UNITS``, spelled out
so that ``--help`` does not import the readers)."""
ANGLE_UNIT_CHOICES = ("rad", "deg")
"""The ``--angle-unit`` choices (the keys of ``kalibrot_pin.data.csv.ANGLE_UNITS``)."""

EXIT_NOTHING_IDENTIFIED = 3
"""Exit code of a calibration that identified nothing (status -5); nothing is written."""
EXIT_NOT_A_CALIBRATION = 4
"""Exit code of a fit that is not a calibration (status -6 implausible lengths, -7 residual far
beyond any sensor noise, training or held-out; nothing is written), and of ``evaluate`` when
the calibration predicts the data with errors far beyond any sensor noise."""
EXIT_WORSE_THAN_NOMINAL = 5
"""Exit code of ``calibrate`` when even the model chosen by cross-validation predicts held-out
configurations worse than the nominal robot (nothing is written without --keep-worse)."""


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


_RangeCheck = tuple[str, str, bool, Callable[[Any], bool], str]
"""(option, attribute, checked when not given too, accepted values, what is expected)."""


def _check_ranges(args: argparse.Namespace, checks: Sequence[_RangeCheck]) -> None:
    """Reject the first option of ``checks`` out of its range, before any work.

    Raises:
        ProblemError: ``<option>: expected <what>, got <value>``.
    """
    for option, attr, always, accepted, expected in checks:
        value = getattr(args, attr)
        if (always or value is not None) and not accepted(value):
            raise ProblemError(f"{option}: expected {expected}, got {value!r}")


def _positive(value: Any) -> bool:
    """A finite number > 0."""
    return math.isfinite(value) and value > 0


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


def _read_data(
    paths: Path | Sequence[Path],
    robot: _Robot,
    args: argparse.Namespace,
    option: str,
    *,
    sensors: Sequence[str] | None = None,
) -> Any:
    """Read one measurement file, or several pooled into one set (rows named ``B.csv:17``).

    ``sensors``: one sensor label per file (``--sensor-per-file``), or None (one sensor).
    """
    from kalibrot_pin.data import MeasurementSet

    files = [paths] if isinstance(paths, Path) else list(paths)
    seen = [p.resolve() for p in files]
    for i, p in enumerate(seen):
        if p in seen[:i]:
            raise ProblemError(f"{option}: {files[i]} is given twice")
    parts = [_read_file(path, robot, args, option) for path in files]
    if len(parts) == 1 and sensors is None:
        return _select(parts[0], args, files[0])
    data = MeasurementSet.concatenate(parts, sensors=sensors)
    return _select(data, args, Path(data.source or option))


def _read_file(path: Path, robot: _Robot, args: argparse.Namespace, option: str) -> Any:
    from kalibrot_pin.data.csv import read_measurements

    _require_file(path, option)
    prismatic = [
        n for n, t in zip(robot.joint_names, robot.joint_types, strict=True) if t == "prismatic"
    ]
    return read_measurements(
        path,
        joint_names=robot.joint_names,
        optional_joints=robot.joint_names if robot._extra() else (),
        length_unit=getattr(args, "length_unit", None) or "m",
        angle_unit=getattr(args, "angle_unit", None) or "rad",
        orientation="ignore" if getattr(args, "positions_only", False) else None,
        prismatic_joints=prismatic,
    )


def _select(data: Any, args: argparse.Namespace, path: Path) -> Any:
    """Apply --exclude-rows and --use-markers; warn about markers copied in every row.

    With --use-markers the marker distances of the rigid tool are checked on every marker
    of the file first (a swap of markers 1 and 2 corrupts marker 1 alone).
    """
    from kalibrot_pin.data.datasets import duplicate_markers, exclude_rows, select_markers

    rows = _row_spec(getattr(args, "exclude_rows", None), data, "--exclude-rows")
    if rows:
        data = exclude_rows(data, rows, f"--exclude-rows: {path}")
    use = _ints(getattr(args, "use_markers", None), "--use-markers")
    if use is not None:
        _check_rigid(data, use, path)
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
    return data


def _check_rigid(data: Any, use: Sequence[int], path: Path) -> None:
    """Marker distances on every marker of the file, for the markers ``use``d.

    Errors raise; warnings are issued only when fewer than two markers are used (with two
    or more, the calibration's own data checks see and report them).
    """
    from kalibrot_pin.analysis import rigid_marker_findings
    from kalibrot_pin.exceptions import DatasetError

    if max(use) > data.n_markers:
        return  # select_markers names the missing marker
    found = rigid_marker_findings(data, use)
    errors = [f.message for f in found if f.severity == "error"]
    if errors:
        raise DatasetError(f"{path}: " + "; ".join(errors))
    if len(set(use)) < 2:
        for f in found:
            warnings.warn(f"{path}: {f.message}", DataWarning, stacklevel=3)


def _row_spec(value: str | None, data: Any, option: str) -> list[int] | None:
    """Source rows of ``--exclude-rows``: line numbers, or FILE:LINE with several files."""
    if value is None:
        return None
    items = [s.strip() for s in value.split(",") if s.strip()]
    parts = dict(data.parts) if getattr(data, "parts", ()) else {}
    if not parts:
        return _ints(value, option)
    have = {int(r) for r in data.rows}
    out = [_file_row(item, data, parts, have, option) for item in items]
    if not out:
        raise ProblemError(
            f"{option}: expected comma-separated rows, got {value!r}; {_file_row_hint(parts)}"
        )
    return out


def _file_row_hint(parts: dict[str, int]) -> str:
    return f"name each row FILE:LINE (e.g. {next(iter(parts))}:2)"


def _file_row(item: str, data: Any, parts: dict[str, int], have: set[int], option: str) -> int:
    """The source row of one ``FILE:LINE`` of ``option`` (``parts``: file -> first row)."""
    name, sep, line = item.rpartition(":")
    if not sep:
        raise ProblemError(
            f"{option}: {item!r}: the data come from several files; {_file_row_hint(parts)}"
        )
    if name not in parts:
        raise ProblemError(
            f"{option}: {item!r}: no data file named {name!r}; the files are {', '.join(parts)}"
        )
    n = _ints(line, f"{option} {item}")
    assert n is not None
    row = parts[name] + n[0]
    if row not in have or data.row_name(row) != f"{name}:{n[0]}":
        raise ProblemError(
            f"{option}: {item} holds no configuration (data lines of {name}: "
            f"{_line_span(data, have, name, parts[name])})"
        )
    return row


def _line_span(data: Any, have: set[int], name: str, start: int) -> str:
    """The data lines of the file ``name`` (its rows from ``start``), e.g. ``2..41``."""
    lines = sorted(int(r) - start for r in have if data.row_name(r).startswith(f"{name}:"))
    return f"{lines[0]}..{lines[-1]}" if lines else "none"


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

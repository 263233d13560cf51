"""Writing measurements as a CSV file (full precision, atomically, never over an input)."""

from __future__ import annotations

import logging
import os
from collections.abc import Collection, Iterable, Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.data.csv._columns import _measurement_kind
from kalibrot_pin.data.csv._convert import ANGLE_UNITS, LENGTH_UNITS, _unit
from kalibrot_pin.data.csv._table import _looks_like_number
from kalibrot_pin.data.measurements import MeasurementSet
from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.files import OutputTransaction, joined
from kalibrot_pin.geometry import se3

logger = logging.getLogger("kalibrot_pin.data.csv")  # one logger for the package, as before

PathLike = str | os.PathLike[str]
FloatArray = NDArray[np.float64]


def _check_column_name(name: str) -> None:
    if (
        not name
        or name != name.strip()
        or any(ch in name for ch in ",\"'#")
        or not name.isprintable()
        or _measurement_kind(name) is not None
        or _looks_like_number(name)
    ):
        raise DatasetError(
            f"joint name {name!r} cannot be a CSV column (empty, numeric, has a comma, quote, "
            "'#' or control character, or collides with a measurement column name)"
        )


def _check_options(data: MeasurementSet, orientation_format: str) -> None:
    """Refuse a ``data`` that is not a set, or an unknown orientation format."""
    if not isinstance(data, MeasurementSet):
        raise DatasetError(f"`data` must be a MeasurementSet, got {type(data).__name__}")
    if orientation_format not in ("quat", "rpy"):
        raise DatasetError(
            f"`orientation_format` must be 'quat' or 'rpy', got {orientation_format!r}"
        )


def _input_paths(data: MeasurementSet, inputs: Iterable[PathLike]) -> list[Path]:
    """The run's inputs and the files ``data`` was read from (``data.source``)."""
    in_paths = [Path(p) for p in inputs]
    if data.source:
        in_paths += [Path(s.strip()) for s in data.source.split(" + ")]
    return in_paths


def _prismatic_set(
    prismatic_joints: Collection[str] | None, joint_names: Sequence[str]
) -> set[str]:
    """The names of ``prismatic_joints``, each a joint of the data."""
    prismatic = set(prismatic_joints or ())
    unknown = sorted(prismatic - set(joint_names))
    if unknown:
        raise DatasetError(f"`prismatic_joints` names {unknown}, not joints of the data")
    return prismatic


def _joint_block(
    data: MeasurementSet, prismatic: set[str], length: float, angle: float
) -> FloatArray:
    """The joint values (M, n) in the file's units."""
    if length == 1.0 and angle == 1.0:
        return data.q
    scale = np.array([length if s in prismatic else angle for s in data.joint_names])
    return data.q / scale


def _point_header(K: int) -> list[str]:
    """``x,y,z`` for one marker, ``x1,y1,z1,x2,...`` for several (nothing for none)."""
    if K == 1:
        return ["x", "y", "z"]
    return [f"{a}{k + 1}" for k in range(K) for a in "xyz"]


def _orientation_block(
    rotations: FloatArray, orientation_format: str, suffix: str, angle: float
) -> tuple[list[str], FloatArray]:
    """The orientation columns' names and values (M, 4 or 3); rows without one are NaN."""
    M = rotations.shape[0]
    finite = np.all(np.isfinite(rotations.reshape(M, 9)), axis=1)
    safe = np.where(finite[:, None, None], rotations, np.eye(3))
    if orientation_format == "quat":
        names = [f"q{a}{suffix}" for a in "xyzw"]
        ori = se3.quat_from_matrix(safe)
    else:
        names = [f"phi{a}{suffix}" for a in "xyz"]
        ori = se3.rpy_from_matrix(safe) / angle
    ori[~finite] = np.nan
    return names, ori


def _check_finite(values: FloatArray, labels: dict[str, tuple[str, ...]]) -> None:
    """Refuse non-finite values, but for the absent measurements of contact rows."""
    contact = np.zeros(values.shape[0], dtype=bool)
    for key in ("point", "plane"):
        if key in labels:
            contact |= np.array([bool(x) for x in labels[key]])
    absent = np.isnan(values) & contact[:, None]
    if not np.all(np.isfinite(values) | absent):
        raise DatasetError("measurements hold non-finite values after unit conversion")


def _check_labels(labels: dict[str, tuple[str, ...]]) -> None:
    """Refuse labels that cannot be CSV cells (commas, quotes, surrounding spaces)."""
    for key, vals in labels.items():
        bad = [x for x in vals if "," in x or '"' in x or "'" in x or x != x.strip()]
        if bad:
            raise DatasetError(
                f"`labels`[{key!r}]: {bad[0]!r} cannot be a CSV label (no commas, quotes or "
                "surrounding spaces)"
            )


def _csv_text(header: list[str], values: FloatArray, labels: dict[str, tuple[str, ...]]) -> str:
    """The file's text: header, then one line per row (shortest repr; NaN is an empty cell)."""
    cells = [["" if v != v else repr(v) for v in row] for row in values.tolist()]
    for vals in labels.values():
        for row, text in zip(cells, vals, strict=True):
            row.append(text)
    body = "\n".join(",".join(row) for row in cells)
    return ",".join(header) + "\n" + body + "\n"


def write_measurements(
    path: PathLike,
    data: MeasurementSet,
    *,
    length_unit: str = "m",
    angle_unit: str = "rad",
    orientation_format: Literal["quat", "rpy"] = "quat",
    prismatic_joints: Collection[str] | None = None,
    inputs: Iterable[PathLike] = (),
    force: bool = False,
    transaction: OutputTransaction | None = None,
) -> Path:
    """Write measurements in the CSV format read by :func:`read_measurements`.

    The header is the joint names, then ``x,y,z`` (one marker) or ``x1,y1,z1,x2,...``
    (several), then ``qx,qy,qz,qw`` or ``phix,phiy,phiz`` (numbered ``...1`` when the markers
    are numbered) if the set has orientations, then the label columns (``point``, ``plane``,
    ``sensor``) the set has; a fixed-point or plane row's missing measurements are empty
    cells. (Known distances are not part of the CSV: ``--distance A:B=D``.) Values are written with full precision
    (shortest repr that reads back to the same float), so ``q`` and ``points`` round-trip
    exactly in SI units; rotations round-trip to ~1e-16 through the quaternion / rpy code.
    The file is written atomically (temporary file in the same directory, then rename).

    Args:
        path: Output file.
        data: The measurements.
        length_unit: Unit for the point columns (and ``prismatic_joints``): ``m``, ``cm``, ``mm``.
        angle_unit: Unit for the rpy columns and the other joint columns: ``rad`` or ``deg``.
        orientation_format: ``"quat"`` (``qx,qy,qz,qw``, ``qw >= 0``) or ``"rpy"``.
        prismatic_joints: Joint names holding lengths (see :func:`read_measurements`).
        inputs: Input files of the run; writing over one of them is refused (``data.source``
            is always considered an input).
        force: Overwrite an existing file (never an input).
        transaction: Write within this :class:`~kalibrot_pin.files.OutputTransaction`
            (committed by its owner with the other outputs) instead of on its own.

    Returns:
        The path written.

    Raises:
        OutputError: The path exists (without ``force``), is an input, is being written by
            another run, or cannot be written.
        DatasetError: Invalid options or joint names that cannot be CSV columns.
    """
    _check_options(data, orientation_format)
    length = _unit(length_unit, LENGTH_UNITS, "length_unit")
    angle = _unit(angle_unit, ANGLE_UNITS, "angle_unit")
    out = Path(path)
    in_paths = _input_paths(data, inputs)
    for s in data.joint_names:
        _check_column_name(s)
    prismatic = _prismatic_set(prismatic_joints, data.joint_names)
    M, K = data.n_samples, data.n_markers
    header = list(data.joint_names) + _point_header(K)
    blocks = [_joint_block(data, prismatic, length, angle)]
    if K:
        blocks.append(data.points.reshape(M, 3 * K) / length)
    if data.rotations is not None:
        suffix = "1" if K > 1 else ""
        names, ori = _orientation_block(data.rotations, orientation_format, suffix, angle)
        header += names
        blocks.append(ori)
    values = np.hstack(blocks)
    labels = {k: v for k, v in (data.labels or {}).items() if any(v)}
    _check_finite(values, labels)
    _check_labels(labels)
    header += list(labels)
    with joined(transaction) as tx:
        tx.add_inputs(in_paths)
        tx.ensure_file(out, force=force, parents=True)
        tx.reserve()  # before the text is built
        tx.write_text(out, _csv_text(header, values, labels))
    logger.info("wrote %d measurements to %s", M, out)
    return out

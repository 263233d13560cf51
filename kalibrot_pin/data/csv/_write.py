"""Writing measurements as a CSV file (full precision, atomically, never over an input)."""

from __future__ import annotations

import logging
import os
from collections.abc import Collection, Iterable
from pathlib import Path
from typing import Literal

import numpy as np

from kalibrot_pin.data.csv._columns import _measurement_kind
from kalibrot_pin.data.csv._convert import ANGLE_UNITS, LENGTH_UNITS, _unit
from kalibrot_pin.data.csv._table import _looks_like_number
from kalibrot_pin.data.measurements import MeasurementSet
from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.files import OutputTransaction, joined
from kalibrot_pin.geometry import se3

logger = logging.getLogger("kalibrot_pin.data.csv")  # one logger for the package, as before

PathLike = str | os.PathLike[str]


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
    if not isinstance(data, MeasurementSet):
        raise DatasetError(f"`data` must be a MeasurementSet, got {type(data).__name__}")
    if orientation_format not in ("quat", "rpy"):
        raise DatasetError(
            f"`orientation_format` must be 'quat' or 'rpy', got {orientation_format!r}"
        )
    length = _unit(length_unit, LENGTH_UNITS, "length_unit")
    angle = _unit(angle_unit, ANGLE_UNITS, "angle_unit")
    out = Path(path)
    in_paths = [Path(p) for p in inputs]
    if data.source:
        in_paths += [Path(s.strip()) for s in data.source.split(" + ")]
    for s in data.joint_names:
        _check_column_name(s)
    prismatic = set(prismatic_joints or ())
    unknown = sorted(prismatic - set(data.joint_names))
    if unknown:
        raise DatasetError(f"`prismatic_joints` names {unknown}, not joints of the data")
    M, K = data.n_samples, data.n_markers
    header = list(data.joint_names)
    blocks = [data.q]
    if length != 1.0 or angle != 1.0:
        scale = np.array([length if s in prismatic else angle for s in data.joint_names])
        blocks = [data.q / scale]
    if K == 1:
        header += ["x", "y", "z"]
    else:
        header += [f"{a}{k + 1}" for k in range(K) for a in "xyz"]
    if K:
        blocks.append(data.points.reshape(M, 3 * K) / length)
    if data.rotations is not None:
        suffix = "1" if K > 1 else ""
        finite = np.all(np.isfinite(data.rotations.reshape(M, 9)), axis=1)
        safe = np.where(finite[:, None, None], data.rotations, np.eye(3))
        if orientation_format == "quat":
            header += [f"q{a}{suffix}" for a in "xyzw"]
            ori = se3.quat_from_matrix(safe)
        else:
            header += [f"phi{a}{suffix}" for a in "xyz"]
            ori = se3.rpy_from_matrix(safe) / angle
        ori[~finite] = np.nan
        blocks.append(ori)
    values = np.hstack(blocks)
    labels = {k: v for k, v in (data.labels or {}).items() if any(v)}
    contact = np.zeros(M, dtype=bool)
    for key in ("point", "plane"):
        if key in labels:
            contact |= np.array([bool(x) for x in labels[key]])
    absent = np.isnan(values) & contact[:, None]
    if not np.all(np.isfinite(values) | absent):
        raise DatasetError("measurements hold non-finite values after unit conversion")
    for key, vals in labels.items():
        bad = [x for x in vals if "," in x or '"' in x or "'" in x or x != x.strip()]
        if bad:
            raise DatasetError(
                f"`labels`[{key!r}]: {bad[0]!r} cannot be a CSV label (no commas, quotes or "
                "surrounding spaces)"
            )
    header += list(labels)
    with joined(transaction) as tx:
        tx.add_inputs(in_paths)
        tx.ensure_file(out, force=force, parents=True)
        tx.reserve()  # before the text is built
        cells = [["" if v != v else repr(v) for v in row] for row in values.tolist()]
        for vals in labels.values():
            for row, text in zip(cells, vals, strict=True):
                row.append(text)
        body = "\n".join(",".join(row) for row in cells)
        tx.write_text(out, ",".join(header) + "\n" + body + "\n")
    logger.info("wrote %d measurements to %s", M, out)
    return out

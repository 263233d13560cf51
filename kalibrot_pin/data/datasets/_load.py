"""Loading a dataset: its robot, its measurements, marker and row selection, a summary."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kalibrot_pin.data.datasets._description import _check_inside, read_dataset
from kalibrot_pin.data.datasets._info import DatasetInfo, MeasurementFile
from kalibrot_pin.data.measurements import MeasurementSet
from kalibrot_pin.exceptions import DatasetError


@dataclass(frozen=True, eq=False)
class LoadedDataset:
    """A dataset with its robot and measurements loaded (see :func:`load_dataset`).

    Attributes:
        info: The parsed ``dataset.json``.
        model: Nominal DH model of the chain.
        chain: The URDF chain (:class:`~kalibrot_pin.urdf.URDFChain`) or None for a DH file.
        spec: The DH model file's spec (bounds, estimate mask) or None.
        train: Training measurements (markers selected, rows excluded, SI units).
        test: Held-out measurements or None.
        warnings: Things worth knowing (duplicate markers, ...), one line each.
    """

    info: DatasetInfo
    model: Any
    chain: Any
    spec: Any
    train: MeasurementSet
    test: MeasurementSet | None
    warnings: tuple[str, ...] = ()


def select_markers(
    data: MeasurementSet, markers: Sequence[int], source: str = ""
) -> MeasurementSet:
    """Keep the markers numbered ``markers`` (1-based, CSV numbering), in that order.

    Orientations (those of marker 1's frame) are kept only when marker 1 stays first.

    Raises:
        DatasetError: A number outside ``1 .. K``.
    """
    import dataclasses

    K = data.n_markers
    bad = [k for k in markers if not 1 <= int(k) <= K]
    if bad or not markers:
        raise DatasetError(
            f"{source or data.source}: marker number(s) {bad or list(markers)} out of range; "
            f"the file has markers 1..{K}"
        )
    idx = [int(k) - 1 for k in markers]
    rotations = data.rotations if idx[0] == 0 else None
    return dataclasses.replace(data, points=data.points[:, idx], rotations=rotations)


def exclude_rows(data: MeasurementSet, rows: Sequence[int], source: str = "") -> MeasurementSet:
    """Leave out the configurations read from file lines ``rows``.

    Raises:
        DatasetError: A line number that holds no configuration, or nothing left.
    """
    if not rows:
        return data
    where = source or data.source
    if data.rows is None:
        raise DatasetError(f"{where}: the data have no source row numbers")
    have = set(int(r) for r in data.rows)
    missing = [r for r in rows if int(r) not in have]
    if missing:
        raise DatasetError(
            f"{where}: line(s) {missing} hold no configuration "
            f"(data lines are {min(have)}..{max(have)})"
        )
    keep = ~np.isin(data.rows, np.asarray(rows, dtype=int))
    if not keep.any():
        raise DatasetError(f"{where}: every configuration is excluded")
    return data.subset(keep)


def duplicate_markers(data: MeasurementSet, tol: float = 0.0) -> list[tuple[int, int]]:
    """Pairs (i, j) of 1-based marker numbers whose points are equal in every row (to ``tol`` m)."""
    K = data.n_markers
    out = []
    for i in range(K):
        for j in range(i + 1, K):
            if np.all(np.abs(data.points[:, i] - data.points[:, j]) <= tol):
                out.append((i + 1, j + 1))
    return out


def load_dataset(info: DatasetInfo | str | os.PathLike[str]) -> LoadedDataset:
    """Load a dataset's robot and measurements (this validates the whole dataset).

    Args:
        info: A :class:`DatasetInfo` or a dataset folder.

    Raises:
        DatasetError: Malformed dataset, CSV or row / marker selection.
        URDFError, FrameNotFound, ModelError: The robot cannot be loaded as described.
    """
    if not isinstance(info, DatasetInfo):
        info = read_dataset(info)
    _check_paths(info)
    chain = spec = None
    if info.dh is not None:
        from kalibrot_pin.data.model_file._read import read_dh_model

        spec = read_dh_model(info.dh)
        model = spec.model
    elif info.urdf is not None:
        from kalibrot_pin.urdf import dh_from_urdf

        assert info.tip is not None  # checked by dataset_from_dict
        dirs = [str(p) for p in info.package_dirs] or [str(info.urdf.parent)]
        chain = dh_from_urdf(
            info.urdf, info.tip, info.base, package_dirs=dirs, convention=info.convention
        )
        model = chain.model
    else:
        from kalibrot_pin.urdf import load_robot_chain

        assert info.robot is not None
        chain = load_robot_chain(info.robot, info.tip, info.base, convention=info.convention)
        model = chain.model
    notes: list[str] = []
    train = _read(info, info.train, model, notes)
    test = None if info.test is None else _read(info, info.test, model, notes)
    return LoadedDataset(info, model, chain, spec, train, test, tuple(notes))


def _check_paths(info: DatasetInfo) -> None:
    """Refuse a file of ``info`` outside its folder, symbolic links followed.

    Checked again here: a :class:`DatasetInfo` may be built by hand, or a link changed
    since ``dataset.json`` was read.
    """
    src = str(info.folder / "dataset.json")
    named: list[tuple[str, Path | None]] = [("robot.urdf", info.urdf), ("robot.dh", info.dh)]
    named += [(f"robot.package_dirs[{i}]", p) for i, p in enumerate(info.package_dirs)]
    for key, mf in (("measurements.train", info.train), ("measurements.test", info.test)):
        if mf is not None:
            named += [(key, mf.path)] if mf.poses is None else [
                (f"{key}.joints", mf.path), (f"{key}.poses", mf.poses)
            ]  # fmt: skip
    for key, path in named:
        if path is not None:
            _check_inside(src, info.folder, key, Path(path))


def _read(info: DatasetInfo, mf: MeasurementFile, model: Any, notes: list[str]) -> MeasurementSet:
    import warnings

    from kalibrot_pin.data.csv._read import read_kalibrot_pair, read_measurements

    src = str(mf.path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if mf.poses is not None:
            data = read_kalibrot_pair(
                mf.path, mf.poses, quaternion_tolerance=info.quaternion_tolerance
            )
            names = tuple(model.joint_names)
            if data.joint_names != names:
                data = data.reorder_joints(names)
        else:
            prismatic = [
                n
                for n, t in zip(model.joint_names, model.joint_types, strict=True)
                if t == "prismatic"
            ]
            data = read_measurements(
                mf.path,
                joint_names=model.joint_names,
                length_unit=info.length_unit,
                angle_unit=info.angle_unit,
                orientation="ignore" if info.orientation == "ignore" else None,
                prismatic_joints=prismatic,
                quaternion_tolerance=info.quaternion_tolerance,
            )
    notes += [f"{src}: {w.message}" for w in caught]
    if info.markers is not None:
        data = select_markers(data, info.markers, src)
    else:
        dup = duplicate_markers(data)
        if dup:
            pairs = ", ".join(f"{i} = {j}" for i, j in dup)
            notes.append(
                f"{src}: markers {pairs} are identical in every row; "
                "select markers with 'measurements.markers'"
            )
    return exclude_rows(data, info.exclude_rows, src)


def describe_dataset(ds: LoadedDataset) -> dict[str, Any]:
    """A JSON-ready summary of a loaded dataset (what ``kalibrot-pin datasets`` prints)."""
    info = ds.info

    def one(d: MeasurementSet | None) -> dict[str, Any] | None:
        if d is None:
            return None
        return {
            "samples": d.n_samples,
            "markers": d.n_markers,
            "orientation": d.has_orientation,
            "source": d.source,
        }

    robot = (
        str(info.urdf.name)
        if info.urdf is not None
        else str(info.dh.name)
        if info.dh is not None
        else f"example-robot-data:{info.robot}"
    )
    return {
        "name": info.name,
        "folder": str(info.folder),
        "robot": robot,
        "tip": None if ds.chain is None else ds.chain.tip,
        "base": None if ds.chain is None else ds.chain.base_link,
        "joints": list(ds.model.joint_names),
        "train": one(ds.train),
        "test": one(ds.test),
        "sensor": info.metadata.get("sensor"),
        "licence": info.licence,
        "warnings": list(ds.warnings),
    }

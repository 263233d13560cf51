"""The calibration-dataset database: a folder format, its reader, validator and generator.

A *dataset* is a folder holding a ``dataset.json`` file (format
``"kalibrot-pin/dataset@1"``, specified in ``docs/datasets.md``) next to its measurement
CSV files and the robot's URDF or DH model file. ``dataset.json`` says which robot and
chain the data belong to (a URDF + tip frame + base link, a DH model file, or an
example-robot-data robot name), how to read the measurements (units, which markers, rows
to leave out, which pose components to use), and the metadata a user needs to trust the
data: sensor, frames, initial guesses, licence and source.

* :func:`read_dataset` parses and checks ``dataset.json`` (every path is relative to the
  folder; nothing outside it is read, except example-robot-data robots).
* :func:`load_dataset` also loads the robot and the measurements (a
  :class:`LoadedDataset`), which validates the whole dataset.
* :func:`find_datasets` lists the datasets of a folder tree (the ``kalibrot-pin datasets``
  command).
* :func:`generate_paper_datasets` writes the simulated datasets of the Kalibrot paper
  (planar 3R, Stanford arm, KUKA iiwa-like 7R) with the package's own simulator.

Units inside are SI (m, rad); the CSV units are converted on reading.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kalibrot_pin.exceptions import DatasetError, OutputError
from kalibrot_pin.measurements import MeasurementSet

DATASET_FORMAT = "kalibrot-pin/dataset@1"
DATASET_FILE = "dataset.json"
PAPER_CASES = ("3r", "stanford", "kuka")
GENERATORS = ("paper", "paper-3r", "paper-stanford", "paper-kuka")

_TOP_KEYS = (
    "format",
    "name",
    "description",
    "robot",
    "measurements",
    "calibration",
    "sensor",
    "frames",
    "initial_guess",
    "licence",
    "license",
    "source",
    "reference",
    "notes",
)
_ROBOT_KEYS = ("urdf", "dh", "example_robot_data", "tip", "base", "convention", "package_dirs")
_MEAS_KEYS = (
    "train",
    "test",
    "length_unit",
    "angle_unit",
    "orientation",
    "markers",
    "exclude_rows",
    "quaternion_tolerance",
)
_CAL_KEYS = ("components", "orientation", "measurement_frame", "markers", "solver")


@dataclass(frozen=True)
class MeasurementFile:
    """One measurement source: a CSV file, or a Kalibrot pair (joint CSV, pose CSV)."""

    path: Path
    poses: Path | None = None  # Kalibrot pair: the P_m_*.csv file

    @property
    def files(self) -> tuple[Path, ...]:
        """The files read."""
        return (self.path,) if self.poses is None else (self.path, self.poses)


@dataclass(frozen=True)
class DatasetInfo:
    """The content of a ``dataset.json`` file (paths resolved against its folder).

    Attributes:
        folder: The dataset folder.
        name: Short name. description: One paragraph.
        urdf / dh / robot: Exactly one robot source: a URDF file, a DH model file or an
            example-robot-data robot name.
        tip: Tip frame (URDF / robot). base: Base link (None: the URDF root).
        convention: DH convention used for a URDF chain.
        package_dirs: Folders resolving ``package://`` URIs (relative to ``folder``).
        train: The training measurements. test: Held-out measurements or None.
        length_unit / angle_unit: Units of the CSV columns.
        orientation: ``"auto"`` (use orientation columns when present) or ``"ignore"``.
        markers: 1-based marker numbers to use, or None (all).
        exclude_rows: Source-file line numbers to leave out.
        quaternion_tolerance: Accepted ``|norm - 1|`` of CSV quaternions.
        components: Pose components of the cost (e.g. ``("x", "y", "qz", "qw")``) or None.
        orientation_residual: ``"log"`` or ``"quaternion"``.
        measurement_frame: ``"estimate"`` or ``"identity"``.
        marker_mode: ``"estimate"`` or ``"tool"`` (markers at the tip origin).
        solver: Suggested solver (``"pinv"`` / ``"qp"``) or None.
        metadata: The descriptive entries (sensor, frames, initial_guess, licence, source,
            reference, notes), verbatim.
    """

    folder: Path
    name: str
    description: str
    urdf: Path | None
    dh: Path | None
    robot: str | None
    tip: str | None
    base: str | None
    convention: str
    package_dirs: tuple[Path, ...]
    train: MeasurementFile
    test: MeasurementFile | None
    length_unit: str = "m"
    angle_unit: str = "rad"
    orientation: str = "auto"
    markers: tuple[int, ...] | None = None
    exclude_rows: tuple[int, ...] = ()
    quaternion_tolerance: float = 1e-3
    components: tuple[str, ...] | None = None
    orientation_residual: str = "log"
    measurement_frame: str = "estimate"
    marker_mode: str = "estimate"
    solver: str | None = None
    metadata: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def licence(self) -> str | None:
        """The licence identifier, if given."""
        value = self.metadata.get("licence", self.metadata.get("license"))
        return None if value is None else str(value)

    @property
    def input_files(self) -> tuple[Path, ...]:
        """Every file of the folder this dataset reads."""
        out = [self.folder / DATASET_FILE]
        out += [p for p in (self.urdf, self.dh) if p is not None]
        out += list(self.train.files)
        if self.test is not None:
            out += list(self.test.files)
        return tuple(out)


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


# --------------------------------------------------------------------------- reading
def _where(folder: Path) -> str:
    return str(folder / DATASET_FILE)


def _str(src: str, key: str, value: object, choices: Sequence[str] | None = None) -> str:
    if not isinstance(value, str) or not value.strip():
        raise DatasetError(f"{src}: {key!r} must be a non-empty string, got {value!r}")
    if choices is not None and value not in choices:
        raise DatasetError(f"{src}: {key!r} must be one of {list(choices)}, got {value!r}")
    return value


def _rel_path(src: str, folder: Path, key: str, value: object, must_exist: bool = True) -> Path:
    text = _str(src, key, value)
    rel = Path(text)
    if rel.is_absolute() or ".." in rel.parts:
        raise DatasetError(
            f"{src}: {key!r} = {text!r} must be a path relative to the dataset folder "
            "(no absolute path, no '..')"
        )
    path = folder / rel
    if must_exist and not path.is_file():
        raise DatasetError(f"{src}: {key!r}: file not found: {path}")
    return path


def _unknown(src: str, where: str, obj: dict[str, Any], allowed: Sequence[str]) -> None:
    bad = sorted(k for k in obj if k not in allowed)
    if bad:
        raise DatasetError(f"{src}: unknown key(s) {bad} in {where}; allowed: {list(allowed)}")


def _object(src: str, key: str, value: object) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise DatasetError(f"{src}: {key!r} must be a JSON object, got {type(value).__name__}")
    return value


def _measurement_file(src: str, folder: Path, key: str, value: object) -> MeasurementFile:
    if isinstance(value, dict):
        _unknown(src, f"measurements.{key}", value, ("joints", "poses"))
        if "joints" not in value or "poses" not in value:
            raise DatasetError(
                f"{src}: measurements.{key} as an object needs 'joints' and 'poses' "
                "(a Kalibrot Q_*.csv / P_m_*.csv pair)"
            )
        return MeasurementFile(
            _rel_path(src, folder, f"measurements.{key}.joints", value["joints"]),
            _rel_path(src, folder, f"measurements.{key}.poses", value["poses"]),
        )
    return MeasurementFile(_rel_path(src, folder, f"measurements.{key}", value))


def _int_list(src: str, key: str, value: object, minimum: int) -> tuple[int, ...]:
    if not isinstance(value, list) or not all(
        isinstance(v, int) and not isinstance(v, bool) and v >= minimum for v in value
    ):
        raise DatasetError(f"{src}: {key!r} must be a list of integers >= {minimum}, got {value!r}")
    if len(set(value)) != len(value):
        raise DatasetError(f"{src}: {key!r} has repeated entries: {value!r}")
    return tuple(value)


def dataset_from_dict(data: object, folder: str | os.PathLike[str]) -> DatasetInfo:
    """Check a parsed ``dataset.json`` object and resolve its paths against ``folder``.

    Args:
        data: The JSON object.
        folder: The dataset folder.

    Returns:
        The dataset description.

    Raises:
        DatasetError: Any malformed or missing entry (the message names the file and key).
    """
    root = Path(folder)
    src = _where(root)
    obj = _object(src, "the top level", data)
    _unknown(src, "the top level", obj, _TOP_KEYS)
    fmt = obj.get("format")
    if fmt != DATASET_FORMAT:
        raise DatasetError(f"{src}: 'format' must be {DATASET_FORMAT!r}, got {fmt!r}")
    name = _str(src, "name", obj.get("name", root.resolve().name))
    description = obj.get("description", "")
    if not isinstance(description, str):
        raise DatasetError(f"{src}: 'description' must be a string")
    robot = _object(src, "robot", obj.get("robot"))
    _unknown(src, "robot", robot, _ROBOT_KEYS)
    sources = [k for k in ("urdf", "dh", "example_robot_data") if k in robot]
    if len(sources) != 1:
        raise DatasetError(
            f"{src}: 'robot' needs exactly one of 'urdf', 'dh', 'example_robot_data'; "
            f"got {sources or 'none'}"
        )
    urdf = _rel_path(src, root, "robot.urdf", robot["urdf"]) if "urdf" in robot else None
    dh = _rel_path(src, root, "robot.dh", robot["dh"]) if "dh" in robot else None
    erd = (
        _str(src, "robot.example_robot_data", robot["example_robot_data"])
        if not (urdf or dh)
        else None
    )
    tip = robot.get("tip")
    if tip is not None:
        tip = _str(src, "robot.tip", tip)
    if urdf is not None and tip is None:
        raise DatasetError(f"{src}: 'robot.tip' (the tip frame) is required with 'robot.urdf'")
    base = robot.get("base")
    if base is not None:
        base = _str(src, "robot.base", base)
    convention = _str(
        src, "robot.convention", robot.get("convention", "standard"), ("standard", "modified")
    )
    pkg = robot.get("package_dirs", [])
    if not isinstance(pkg, list):
        raise DatasetError(f"{src}: 'robot.package_dirs' must be a list of folders")
    package_dirs = tuple(root / _str(src, "robot.package_dirs", p) for p in pkg)

    meas = _object(src, "measurements", obj.get("measurements"))
    _unknown(src, "measurements", meas, _MEAS_KEYS)
    if "train" not in meas:
        raise DatasetError(f"{src}: 'measurements.train' (the measurement CSV) is required")
    train = _measurement_file(src, root, "train", meas["train"])
    test = _measurement_file(src, root, "test", meas["test"]) if meas.get("test") else None
    length_unit = _str(
        src, "measurements.length_unit", meas.get("length_unit", "m"), ("m", "cm", "mm")
    )
    angle_unit = _str(src, "measurements.angle_unit", meas.get("angle_unit", "rad"), ("rad", "deg"))
    orientation = _str(
        src, "measurements.orientation", meas.get("orientation", "auto"), ("auto", "ignore")
    )
    markers = None
    if meas.get("markers") is not None:
        markers = _int_list(src, "measurements.markers", meas["markers"], 1)
        if not markers:
            raise DatasetError(f"{src}: 'measurements.markers' must not be empty")
    exclude = _int_list(src, "measurements.exclude_rows", meas.get("exclude_rows", []), 1)
    qtol = meas.get("quaternion_tolerance", 1e-3)
    if not isinstance(qtol, (int, float)) or isinstance(qtol, bool) or not 0 < qtol < 1:
        raise DatasetError(f"{src}: 'measurements.quaternion_tolerance' must be in (0, 1)")

    cal = _object(src, "calibration", obj.get("calibration", {}))
    _unknown(src, "calibration", cal, _CAL_KEYS)
    components = None
    if cal.get("components") is not None:
        comps = cal["components"]
        if not isinstance(comps, list) or not comps or not all(isinstance(c, str) for c in comps):
            raise DatasetError(f"{src}: 'calibration.components' must be a list of names")
        components = tuple(comps)
    solver = cal.get("solver")
    if solver is not None:
        solver = _str(src, "calibration.solver", solver, ("pinv", "qp"))
    meta = {k: obj[k] for k in obj if k not in ("format", "name", "description")}
    for k in ("robot", "measurements", "calibration"):
        meta.pop(k, None)
    return DatasetInfo(
        folder=root,
        name=name,
        description=description,
        urdf=urdf,
        dh=dh,
        robot=erd,
        tip=tip,
        base=base,
        convention=convention,
        package_dirs=package_dirs,
        train=train,
        test=test,
        length_unit=length_unit,
        angle_unit=angle_unit,
        orientation=orientation,
        markers=markers,
        exclude_rows=exclude,
        quaternion_tolerance=float(qtol),
        components=components,
        orientation_residual=_str(
            src, "calibration.orientation", cal.get("orientation", "log"), ("log", "quaternion")
        ),
        measurement_frame=_str(
            src,
            "calibration.measurement_frame",
            cal.get("measurement_frame", "estimate"),
            ("estimate", "identity"),
        ),
        marker_mode=_str(
            src, "calibration.markers", cal.get("markers", "estimate"), ("estimate", "tool")
        ),
        solver=solver,
        metadata=meta,
    )


def read_dataset(folder: str | os.PathLike[str]) -> DatasetInfo:
    """Read and check ``folder/dataset.json`` (see ``docs/datasets.md``).

    Args:
        folder: The dataset folder (or the ``dataset.json`` file itself).

    Raises:
        DatasetError: No such folder or file, invalid JSON (line and column), or any
            malformed entry.
    """
    root = Path(folder)
    if root.is_file() and root.name == DATASET_FILE:
        root = root.parent
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset folder not found")
    src = _where(root)
    try:
        text = (root / DATASET_FILE).read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise DatasetError(f"{root}: not a dataset folder (no {DATASET_FILE})") from None
    except (OSError, UnicodeDecodeError) as err:
        raise DatasetError(f"{src}: cannot be read ({err})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise DatasetError(
            f"{src}: invalid JSON at line {err.lineno}, column {err.colno}: {err.msg}"
        ) from None
    return dataset_from_dict(data, root)


def find_datasets(root: str | os.PathLike[str], max_depth: int = 3) -> list[Path]:
    """Dataset folders (holding a ``dataset.json``) under ``root``, sorted, ``root`` included.

    Raises:
        DatasetError: ``root`` is not a folder.
    """
    top = Path(root)
    if not top.is_dir():
        raise DatasetError(f"{top}: folder not found")
    found: list[Path] = []

    def walk(folder: Path, depth: int) -> None:
        if (folder / DATASET_FILE).is_file():
            found.append(folder)
        if depth >= max_depth:
            return
        try:
            children = sorted(p for p in folder.iterdir() if p.is_dir())
        except OSError:
            return
        for child in children:
            if not child.name.startswith("."):
                walk(child, depth + 1)

    walk(top, 0)
    return found


# --------------------------------------------------------------------------- loading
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
    if data.rows is None:
        raise DatasetError(f"{source or data.source}: the data have no source row numbers")
    have = set(int(r) for r in data.rows)
    missing = [r for r in rows if int(r) not in have]
    if missing:
        raise DatasetError(
            f"{source or data.source}: line(s) {missing} hold no configuration "
            f"(data lines are {min(have)}..{max(have)})"
        )
    keep = ~np.isin(data.rows, np.asarray(rows, dtype=int))
    if not keep.any():
        raise DatasetError(f"{source or data.source}: every configuration is excluded")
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
    chain = spec = None
    if info.dh is not None:
        from kalibrot_pin.model_io import read_dh_model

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
        from kalibrot_pin.robots import load_robot_chain

        assert info.robot is not None
        chain = load_robot_chain(info.robot, info.tip, info.base, convention=info.convention)
        model = chain.model
    notes: list[str] = []
    train = _read(info, info.train, model, notes)
    test = None if info.test is None else _read(info, info.test, model, notes)
    return LoadedDataset(info, model, chain, spec, train, test, tuple(notes))


def _read(info: DatasetInfo, mf: MeasurementFile, model: Any, notes: list[str]) -> MeasurementSet:
    import warnings

    from kalibrot_pin.dataset import read_kalibrot_pair, read_measurements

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


# --------------------------------------------------------------------------- generation
def _write_json(path: Path, payload: dict[str, Any]) -> None:
    from kalibrot_pin._io import write_text_atomic

    write_text_atomic(path, json.dumps(payload, indent=1, allow_nan=False) + "\n", force=True)


def generate_paper_datasets(
    directory: str | os.PathLike[str],
    cases: Sequence[str] = PAPER_CASES,
    *,
    noise_position: float = 0.0,
    noise_orientation: float = 0.0,
    seed: int = 0,
    force: bool = False,
) -> list[Path]:
    """Write the Kalibrot paper's simulated datasets, one folder per case.

    Each folder ``paper-<case>`` gets ``measurements.csv`` (the paper's joint trajectories,
    the flange pose with its quaternion, simulated by
    :func:`~kalibrot_pin.simulate.simulate_measurements` from the true model),
    ``model.json`` (the paper's initial guess, bounds and estimate mask), ``true.json``
    (the true model) and ``dataset.json`` (measurement frame = robot base, markers at the
    flange, the paper's pose components and the QP solver).

    Args:
        directory: Parent folder (created if missing).
        cases: Among ``"3r"``, ``"stanford"``, ``"kuka"``.
        noise_position: Position noise std [m] (the paper's data are noise-free).
        noise_orientation: Orientation noise std [rad].
        seed: Seed of the noise.
        force: Replace the files of a previous run.

    Returns:
        The dataset folders written.

    Raises:
        DatasetError: Unknown case. OutputError: Existing files without ``force``, or the
            parent of ``directory`` does not exist.
    """
    from kalibrot_pin import simulate
    from kalibrot_pin.dataset import write_measurements
    from kalibrot_pin.model_io import write_dh_model

    bad = [c for c in cases if c not in PAPER_CASES]
    if bad or not cases:
        raise DatasetError(f"unknown paper case(s) {bad}; expected some of {list(PAPER_CASES)}")
    top = Path(directory)
    if not top.resolve().parent.is_dir():
        raise OutputError(f"{top}: parent folder {top.resolve().parent} does not exist")
    if top.exists() and not top.is_dir():
        raise OutputError(f"{top} exists and is not a folder")
    names = ("dataset.json", "measurements.csv", "model.json", "true.json")
    if not force:
        existing = [top / f"paper-{c}" / n for c in cases for n in names]
        existing = [p for p in existing if p.exists()]
        if existing:
            raise OutputError(f"{existing[0]} exists; pass --force (force=True) to replace it")
    builders = {
        "3r": simulate.paper_3r,
        "stanford": simulate.paper_stanford,
        "kuka": simulate.paper_kuka,
    }
    rng = np.random.default_rng(seed)
    out = []
    for c in cases:
        case = builders[c]()
        folder = top / f"paper-{c}"
        folder.mkdir(parents=True, exist_ok=True)
        q = case.configurations()
        data = simulate.simulate_measurements(
            case.true,
            q,
            orientation=True,
            noise_position=noise_position,
            noise_orientation=noise_orientation,
            rng=rng,
        )
        write_measurements(folder / "measurements.csv", data, force=True)
        write_dh_model(
            folder / "model.json",
            case.initial,
            lower=case.lower,
            upper=case.upper,
            estimate=case.estimate,
            force=True,
        )
        write_dh_model(folder / "true.json", case.true, force=True)
        quaternion = any(s.startswith("q") for s in case.components)
        meta = {
            "format": DATASET_FORMAT,
            "name": f"paper-{c}",
            "description": f"Kalibrot paper (IROS 2021) simulated case {c!r}: {case!r}, "
            f"{q.shape[0]} configurations (51 (2^n - 1) joint sinusoids), simulated by "
            "kalibrot-pin from the true model in true.json.",
            "robot": {"dh": "model.json"},
            "measurements": {"train": "measurements.csv", "length_unit": "m", "angle_unit": "rad"},
            "calibration": {
                "components": list(case.components),
                "orientation": "quaternion" if quaternion else "log",
                "measurement_frame": "identity",
                "markers": "tool",
                "solver": "qp",
            },
            "sensor": {
                "type": "simulated",
                "measures": "flange pose (position and unit quaternion xyzw)",
                "noise_position_m": noise_position,
                "noise_orientation_rad": noise_orientation,
                "seed": seed,
            },
            "frames": {
                "measurement_frame": "the robot base frame (DH frame 0)",
                "tracked_frame": "the flange (DH frame n, tool = identity)",
            },
            "initial_guess": {"dh": "model.json (the paper's initial table, bounds, mask)"},
            "reference": {"true_model": "true.json", "damping": case.damping},
            "licence": "CC0-1.0 (generated data)",
            "source": {
                "generator": f"kalibrot-pin datasets --generate paper-{c}",
                "paper": "Kalibrot, IROS 2021",
            },
        }
        _write_json(folder / "dataset.json", meta)
        out.append(folder)
    return out


def generator_cases(name: str) -> tuple[str, ...]:
    """The paper cases of a ``--generate`` name (``paper`` = all three).

    Raises:
        DatasetError: Unknown generator name.
    """
    if name not in GENERATORS:
        raise DatasetError(f"unknown generator {name!r}; expected one of {list(GENERATORS)}")
    return PAPER_CASES if name == "paper" else (name.removeprefix("paper-"),)


__all__ = [
    "DATASET_FILE",
    "DATASET_FORMAT",
    "GENERATORS",
    "PAPER_CASES",
    "DatasetInfo",
    "LoadedDataset",
    "MeasurementFile",
    "dataset_from_dict",
    "describe_dataset",
    "duplicate_markers",
    "exclude_rows",
    "find_datasets",
    "generate_paper_datasets",
    "generator_cases",
    "load_dataset",
    "read_dataset",
    "select_markers",
]

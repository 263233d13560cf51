"""Reading and checking a dataset folder's ``dataset.json``; finding dataset folders.

Every path in ``dataset.json`` is relative to the folder and must stay inside it, also once
symbolic links are followed (a link to a file outside the folder is refused, and the
refused file is never read); every problem is a
:class:`~kalibrot_pin.exceptions.DatasetError` naming the file and the key.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from kalibrot_pin.data.datasets._info import (
    DATASET_FILE,
    DATASET_FORMAT,
    DatasetInfo,
    MeasurementFile,
)
from kalibrot_pin.data.json_file import read_json
from kalibrot_pin.exceptions import DatasetError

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
    _check_inside(src, folder, key, path)
    if must_exist and not path.is_file():
        raise DatasetError(f"{src}: {key!r}: file not found: {path}")
    return path


def _check_inside(src: str, folder: Path, key: str, path: Path) -> None:
    """Refuse a path that leaves ``folder`` once symbolic links are followed."""
    base = folder.resolve()
    try:
        target = path.resolve()
    except (OSError, RuntimeError) as err:  # a symlink loop
        raise DatasetError(f"{src}: {key!r}: {path} cannot be resolved ({err})") from None
    if not target.is_relative_to(base):
        raise DatasetError(
            f"{src}: {key!r}: {path} resolves to {target}, outside the dataset folder {base} "
            "(a symbolic link?); expected a file inside the folder"
        )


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


def _optional_str(
    src: str, key: str, value: object, choices: Sequence[str] | None = None
) -> str | None:
    """:func:`_str` of ``value``, or None when it is null or absent."""
    return None if value is None else _str(src, key, value, choices)


def _robot_source(src: str, root: Path, robot: dict[str, Any]) -> dict[str, Any]:
    """The one robot source: ``urdf`` or ``dh`` (a file), or ``example_robot_data`` (a name)."""
    sources = [k for k in ("urdf", "dh", "example_robot_data") if k in robot]
    if len(sources) != 1:
        raise DatasetError(
            f"{src}: 'robot' needs exactly one of 'urdf', 'dh', 'example_robot_data'; "
            f"got {sources or 'none'}"
        )
    key = sources[0]
    if key == "example_robot_data":
        name = _str(src, "robot.example_robot_data", robot[key])
        return {"urdf": None, "dh": None, "robot": name}
    path = _rel_path(src, root, f"robot.{key}", robot[key])
    return {"urdf": None, "dh": None, "robot": None, key: path}


def _package_dirs(src: str, root: Path, value: object) -> tuple[Path, ...]:
    """The ``robot.package_dirs`` folders (inside the dataset folder; may not exist)."""
    if not isinstance(value, list):
        raise DatasetError(f"{src}: 'robot.package_dirs' must be a list of folders")
    return tuple(
        _rel_path(src, root, f"robot.package_dirs[{i}]", p, must_exist=False)
        for i, p in enumerate(value)
    )


def _robot_entries(src: str, root: Path, value: object) -> dict[str, Any]:
    """The :class:`DatasetInfo` fields of the ``robot`` object."""
    robot = _object(src, "robot", value)
    _unknown(src, "robot", robot, _ROBOT_KEYS)
    out = _robot_source(src, root, robot)
    out["tip"] = _optional_str(src, "robot.tip", robot.get("tip"))
    if out["urdf"] is not None and out["tip"] is None:
        raise DatasetError(f"{src}: 'robot.tip' (the tip frame) is required with 'robot.urdf'")
    out["base"] = _optional_str(src, "robot.base", robot.get("base"))
    out["convention"] = _str(
        src, "robot.convention", robot.get("convention", "standard"), ("standard", "modified")
    )
    out["package_dirs"] = _package_dirs(src, root, robot.get("package_dirs", []))
    return out


def _markers(src: str, value: object) -> tuple[int, ...] | None:
    """``measurements.markers``: a non-empty list of marker numbers from 1, or None (all)."""
    if value is None:
        return None
    markers = _int_list(src, "measurements.markers", value, 1)
    if not markers:
        raise DatasetError(f"{src}: 'measurements.markers' must not be empty")
    return markers


def _quaternion_tolerance(src: str, value: object) -> float:
    """``measurements.quaternion_tolerance``: a number in (0, 1)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not 0 < value < 1:
        raise DatasetError(f"{src}: 'measurements.quaternion_tolerance' must be in (0, 1)")
    return float(value)


def _measurement_entries(src: str, root: Path, value: object) -> dict[str, Any]:
    """The :class:`DatasetInfo` fields of the ``measurements`` object."""
    meas = _object(src, "measurements", value)
    _unknown(src, "measurements", meas, _MEAS_KEYS)
    if "train" not in meas:
        raise DatasetError(f"{src}: 'measurements.train' (the measurement CSV) is required")
    test = meas.get("test")
    return {
        "train": _measurement_file(src, root, "train", meas["train"]),
        "test": _measurement_file(src, root, "test", test) if test else None,
        "length_unit": _str(
            src, "measurements.length_unit", meas.get("length_unit", "m"), ("m", "cm", "mm")
        ),
        "angle_unit": _str(
            src, "measurements.angle_unit", meas.get("angle_unit", "rad"), ("rad", "deg")
        ),
        "orientation": _str(
            src, "measurements.orientation", meas.get("orientation", "auto"), ("auto", "ignore")
        ),
        "markers": _markers(src, meas.get("markers")),
        "exclude_rows": _int_list(
            src, "measurements.exclude_rows", meas.get("exclude_rows", []), 1
        ),
        "quaternion_tolerance": _quaternion_tolerance(src, meas.get("quaternion_tolerance", 1e-3)),
    }


def _components(src: str, value: object) -> tuple[str, ...] | None:
    """``calibration.components``: a non-empty list of component names, or None."""
    if value is None:
        return None
    if not isinstance(value, list) or not value or not all(isinstance(c, str) for c in value):
        raise DatasetError(f"{src}: 'calibration.components' must be a list of names")
    return tuple(value)


def _calibration_entries(src: str, value: object) -> dict[str, Any]:
    """The :class:`DatasetInfo` fields of the ``calibration`` object."""
    cal = _object(src, "calibration", value)
    _unknown(src, "calibration", cal, _CAL_KEYS)
    return {
        "components": _components(src, cal.get("components")),
        "solver": _optional_str(src, "calibration.solver", cal.get("solver"), ("pinv", "qp")),
        "orientation_residual": _str(
            src, "calibration.orientation", cal.get("orientation", "log"), ("log", "quaternion")
        ),
        "measurement_frame": _str(
            src,
            "calibration.measurement_frame",
            cal.get("measurement_frame", "estimate"),
            ("estimate", "identity"),
        ),
        "marker_mode": _str(
            src, "calibration.markers", cal.get("markers", "estimate"), ("estimate", "tool")
        ),
    }


_ENTRY_KEYS = ("format", "name", "description", "robot", "measurements", "calibration")
"""Top-level keys read into :class:`DatasetInfo` fields; the others are its metadata."""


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
    robot = _robot_entries(src, root, obj.get("robot"))
    measurements = _measurement_entries(src, root, obj.get("measurements"))
    calibration = _calibration_entries(src, obj.get("calibration", {}))
    return DatasetInfo(
        folder=root,
        name=name,
        description=description,
        **robot,
        **measurements,
        **calibration,
        metadata={k: obj[k] for k in obj if k not in _ENTRY_KEYS},
    )


def read_dataset(folder: str | os.PathLike[str]) -> DatasetInfo:
    """Read and check ``folder/dataset.json`` (see ``docs/datasets.md``).

    Args:
        folder: The dataset folder (or the ``dataset.json`` file itself).

    Raises:
        DatasetError: No such folder or file, invalid JSON (line and column), a key given
            twice, NaN or out-of-range numbers, too deep nesting (the strict
            :func:`~kalibrot_pin.data.read_json`), or any malformed entry.
    """
    root = Path(folder)
    if root.is_file() and root.name == DATASET_FILE:
        root = root.parent
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset folder not found")
    if not (root / DATASET_FILE).is_file():
        raise DatasetError(f"{root}: not a dataset folder (no {DATASET_FILE})")
    data = read_json(root / DATASET_FILE)  # strict: duplicate keys, NaN, depth, huge integers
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

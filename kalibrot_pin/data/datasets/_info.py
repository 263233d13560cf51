"""The ``kalibrot-pin/dataset@1`` description types: :class:`DatasetInfo`, :class:`MeasurementFile`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DATASET_FORMAT = "kalibrot-pin/dataset@1"
DATASET_FILE = "dataset.json"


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

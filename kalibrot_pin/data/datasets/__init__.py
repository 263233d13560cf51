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

from kalibrot_pin.data.datasets._description import dataset_from_dict, find_datasets, read_dataset
from kalibrot_pin.data.datasets._generate import (
    GENERATORS,
    PAPER_CASES,
    generate_paper_datasets,
    generator_cases,
)
from kalibrot_pin.data.datasets._info import (
    DATASET_FILE,
    DATASET_FORMAT,
    DatasetInfo,
    MeasurementFile,
)
from kalibrot_pin.data.datasets._load import (
    LoadedDataset,
    describe_dataset,
    duplicate_markers,
    exclude_rows,
    load_dataset,
    select_markers,
)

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

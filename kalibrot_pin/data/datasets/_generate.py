"""Generating the Kalibrot paper's simulated datasets (``kalibrot-pin datasets --generate``)."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from kalibrot_pin.data.datasets._info import DATASET_FORMAT
from kalibrot_pin.exceptions import DatasetError, OutputError
from kalibrot_pin.files import OutputTransaction, joined

PAPER_CASES = ("3r", "stanford", "kuka")
GENERATORS = ("paper", "paper-3r", "paper-stanford", "paper-kuka")


def generate_paper_datasets(
    directory: str | os.PathLike[str],
    cases: Sequence[str] = PAPER_CASES,
    *,
    noise_position: float = 0.0,
    noise_orientation: float = 0.0,
    seed: int = 0,
    force: bool = False,
    transaction: OutputTransaction | None = None,
) -> list[Path]:
    """Write the Kalibrot paper's simulated datasets, one folder per case.

    Each folder ``paper-<case>`` gets ``measurements.csv`` (the paper's joint trajectories,
    the flange pose with its quaternion, simulated by
    :func:`~kalibrot_pin.data.simulate.simulate_measurements` from the true model),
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
        transaction: Write within this :class:`~kalibrot_pin.files.OutputTransaction`
            (committed by its owner) instead of on its own. Either way the files of every
            case are written all or none.

    Returns:
        The dataset folders written.

    Raises:
        DatasetError: Unknown case. OutputError: Existing files without ``force``, the
            parent of ``directory`` does not exist, or a file cannot be written.
    """
    bad = [c for c in cases if c not in PAPER_CASES]
    if bad or not cases:
        raise DatasetError(f"unknown paper case(s) {bad}; expected some of {list(PAPER_CASES)}")
    top = Path(directory)
    if not top.resolve().parent.is_dir():
        raise OutputError(f"{top}: parent folder {top.resolve().parent} does not exist")
    if top.exists() and not top.is_dir():
        raise OutputError(f"{top} exists and is not a folder")
    names = ("dataset.json", "measurements.csv", "model.json", "true.json")
    with joined(transaction) as tx:
        for c in cases:
            for n in names:
                tx.ensure_file(top / f"paper-{c}" / n, force=force, parents=True)
        tx.reserve()  # before the simulation
        folders = _generate(top, cases, noise_position, noise_orientation, seed, tx)
    return folders


def _generate(
    top: Path,
    cases: Sequence[str],
    noise_position: float,
    noise_orientation: float,
    seed: int,
    tx: OutputTransaction,
) -> list[Path]:
    from kalibrot_pin.data import paper, simulate
    from kalibrot_pin.data.csv._write import write_measurements
    from kalibrot_pin.data.model_file._write import write_dh_model

    builders = {
        "3r": paper.paper_3r,
        "stanford": paper.paper_stanford,
        "kuka": paper.paper_kuka,
    }
    rng = np.random.default_rng(seed)
    out = []
    for c in cases:
        case = builders[c]()
        folder = top / f"paper-{c}"
        q = case.configurations()
        data = simulate.simulate_measurements(
            case.true,
            q,
            orientation=True,
            noise_position=noise_position,
            noise_orientation=noise_orientation,
            rng=rng,
        )
        write_measurements(folder / "measurements.csv", data, transaction=tx)
        write_dh_model(
            folder / "model.json",
            case.initial,
            lower=case.lower,
            upper=case.upper,
            estimate=case.estimate,
            transaction=tx,
        )
        write_dh_model(folder / "true.json", case.true, transaction=tx)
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
        tx.write_text(folder / "dataset.json", json.dumps(meta, indent=1, allow_nan=False) + "\n")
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

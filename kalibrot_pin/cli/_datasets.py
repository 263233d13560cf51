"""``kalibrot-pin datasets``: list and validate dataset folders, or generate the paper's sets."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import integer, number
from kalibrot_pin.exceptions import KalibrotError, ProblemError


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``datasets`` command to ``sub``."""
    dsp = sub.add_parser(
        "datasets",
        help="list and validate dataset folders, or generate the paper's simulated sets",
        description="List and validate every dataset folder (a folder with a dataset.json, "
        "docs/datasets.md) under FOLDER (default: the current folder), or, with --generate, "
        "write the Kalibrot paper's simulated datasets (3R, Stanford arm, KUKA) into FOLDER.",
    )
    dsp.add_argument("folder", nargs="?", type=Path, metavar="FOLDER")
    dsp.add_argument(
        "--generate",
        metavar="NAME",
        help="paper-3r, paper-stanford, paper-kuka or paper (all three)",
    )
    dsp.add_argument("--noise", type=number, default=0.0, help="position noise std [m] (default 0)")
    dsp.add_argument("--seed", type=integer, default=0, help="seed of the noise")
    dsp.add_argument("--json", action="store_true", help="print the listing as JSON")
    dsp.add_argument("--force", action="store_true", help="replace generated files")
    dsp.set_defaults(func=_cmd_datasets)


def _cmd_datasets(args: argparse.Namespace) -> int:
    from kalibrot_pin.data.datasets import find_datasets

    if args.generate is not None:
        return _generate(args)
    root = args.folder if args.folder is not None else Path.cwd()
    found = find_datasets(root)
    if not found:
        raise ProblemError(f"{root}: no dataset folder (no dataset.json) found")
    reports = [_validate(folder) for folder in found]
    if args.json:
        print(json.dumps(reports, indent=1))
    else:
        for r in reports:
            _print_report(r)
    failures = sum(not r["valid"] for r in reports)
    if failures:
        print(
            f"kalibrot-pin: error: {failures} of {len(reports)} dataset(s) are invalid",
            file=sys.stderr,
        )
        return 2
    return 0


def _generate(args: argparse.Namespace) -> int:
    """--generate NAME DIR: write the paper's simulated datasets."""
    from kalibrot_pin.data.datasets import generate_paper_datasets, generator_cases
    from kalibrot_pin.files import OutputTransaction

    cases = generator_cases(args.generate)
    if args.folder is None:
        raise ProblemError("--generate NAME needs the output folder: datasets --generate NAME DIR")
    with OutputTransaction(force=args.force, hint="--force") as tx:
        folders = generate_paper_datasets(
            args.folder, cases, noise_position=args.noise, seed=args.seed, transaction=tx
        )
        tx.commit()
    for f in folders:
        print(f"wrote {f}/ (dataset.json, measurements.csv, model.json, true.json)")
    return 0


def _validate(folder: Path) -> dict[str, Any]:
    """One dataset folder's listing entry: its description, or why it is invalid."""
    from kalibrot_pin.data.datasets import describe_dataset, load_dataset

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            info = load_dataset(folder)
        return {"valid": True, **describe_dataset(info)}
    except KalibrotError as err:
        return {"valid": False, "folder": str(folder), "error": str(err)}


def _print_report(r: dict[str, Any]) -> None:
    """One dataset's lines of the text listing."""
    if not r["valid"]:
        print(f"INVALID {r['folder']}: {r['error']}")
        return
    tr = r["train"]
    what = f"{tr['samples']} samples, {tr['markers']} marker(s)"
    what += ", orientation" if tr["orientation"] else ""
    if r["test"]:
        what += f"; test {r['test']['samples']} samples"
    chain = f" {r['base']} -> {r['tip']}," if r["tip"] else ""
    print(f"ok {r['name']}: {r['robot']},{chain} {len(r['joints'])} joints; {what}")
    print(f"   {r['folder']}  licence: {r['licence'] or '-'}")
    for w in r["warnings"]:
        print(f"   warning: {w}")

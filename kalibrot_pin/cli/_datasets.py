"""``kalibrot-pin datasets``: two jobs, two subcommands.

``datasets check [FOLDER]`` lists and validates the dataset folders under FOLDER;
``datasets generate NAME FOLDER`` writes the Kalibrot paper's simulated datasets. The older
forms ``datasets [FOLDER]`` and ``datasets --generate NAME FOLDER`` still work
(:func:`older_form`).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import examples, integer, number
from kalibrot_pin.exceptions import KalibrotError, ProblemError

EXAMPLES = (
    "kalibrot-pin datasets generate paper-3r paper",
    "kalibrot-pin datasets check paper",
    "kalibrot-pin datasets check paper --json",
)
"""The command lines that end ``datasets --help`` (run by tests/test_help_examples.py)."""
CHECK_EXAMPLES = ("kalibrot-pin datasets check kalibrot-demo  # exits 2: no dataset.json in it",)
GENERATE_EXAMPLES = (
    "kalibrot-pin datasets generate paper-stanford stanford --noise 5e-5 --seed 1",
)
JOBS = ("check", "generate")
"""The subcommands of ``datasets``."""


def add_parser(sub: argparse._SubParsersAction[Any]) -> None:
    """Add the ``datasets`` command (and its ``check`` and ``generate``) to ``sub``."""
    dsp = sub.add_parser(
        "datasets",
        help="check dataset folders, or generate the paper's simulated sets",
        description="Two jobs: 'check' lists and validates every dataset folder (a folder with "
        "a dataset.json, docs/datasets.md) under a folder; 'generate' writes the Kalibrot "
        "paper's simulated datasets (3R, Stanford arm, KUKA) into a folder. The older forms "
        "'datasets [FOLDER]' and 'datasets --generate NAME FOLDER' still work.",
        **examples(*EXAMPLES),
    )
    jobs = dsp.add_subparsers(dest="job", metavar="JOB", parser_class=type(dsp))
    check = jobs.add_parser(
        "check",
        help="list and validate the dataset folders under FOLDER",
        description="List and validate every dataset folder (a folder with a dataset.json, "
        "docs/datasets.md) under FOLDER (default: the current folder); exit 2 when one is "
        "invalid or there is none.",
        **examples(*EXAMPLES, *CHECK_EXAMPLES),
    )
    check.add_argument(
        "folder",
        nargs="?",
        type=Path,
        metavar="FOLDER",
        help="where to look, subfolders included (default: the current folder)",
    )
    check.add_argument("--json", action="store_true", help="print the listing as JSON")
    check.set_defaults(func=_cmd_check)
    gen = jobs.add_parser(
        "generate",
        help="write the paper's simulated datasets into FOLDER",
        description="Write the Kalibrot paper's simulated datasets (3R, Stanford arm, KUKA) "
        "into FOLDER, one dataset folder each (dataset.json, measurements.csv, model.json, "
        "true.json).",
        **examples(EXAMPLES[0], *GENERATE_EXAMPLES),
    )
    gen.add_argument(
        "name",
        metavar="NAME",
        help="paper-3r, paper-stanford, paper-kuka or paper (all three)",
    )
    gen.add_argument("folder", type=Path, metavar="FOLDER", help="the folder to write into")
    gen.add_argument("--noise", type=number, default=0.0, help="position noise std [m] (default 0)")
    gen.add_argument("--seed", type=integer, default=0, help="seed of the noise")
    gen.add_argument("--force", action="store_true", help="replace generated files")
    gen.set_defaults(func=_generate)
    dsp.set_defaults(func=_cmd_check, folder=None, json=False)  # bare `datasets`: check


def older_form(argv: Sequence[str]) -> list[str]:
    """``argv`` with the older ``datasets`` forms spelt as the subcommands.

    ``datasets [FOLDER] [--json]`` is ``datasets check ...`` and ``datasets --generate NAME
    FOLDER ...`` is ``datasets generate NAME FOLDER ...``; anything else is unchanged.
    """
    args = list(argv)
    if not args or args[0] != "datasets" or len(args) == 1:
        return args
    rest = args[1:]
    if rest[0] in (*JOBS, "-h", "--help"):
        return args
    for i, word in enumerate(rest):
        if word == "--generate" and i + 1 < len(rest):
            return ["datasets", "generate", rest[i + 1], *rest[:i], *rest[i + 2 :]]
        if word.startswith("--generate="):
            return ["datasets", "generate", word.partition("=")[2], *rest[:i], *rest[i + 1 :]]
    return ["datasets", "check", *rest]


def _cmd_check(args: argparse.Namespace) -> int:
    """``datasets check [FOLDER]``: list and validate; 2 when one is invalid or none is found."""
    from kalibrot_pin.data.datasets import find_datasets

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
    if _is_fleet(Path(root), found):
        failures += _fleet_disagreements(Path(root), quiet=args.json)
    if failures:
        print(
            f"kalibrot-pin: error: {failures} of {len(reports)} dataset(s) are invalid",
            file=sys.stderr,
        )
        return 2
    return 0


def _is_fleet(root: Path, found: list[Path]) -> bool:
    """Whether the dataset folders are a fleet's: every one ``root/<robot>/<campaign>/``."""
    return bool(found) and all(f.resolve().parent.parent == root.resolve() for f in found)


def _fleet_disagreements(root: Path, *, quiet: bool) -> int:
    """A fleet's own checks (each robot's campaigns describe one robot): the failures.

    Prints the campaigns that are valid datasets but disagree with their robot's others, and
    one line naming the fleet (``kalibrot-pin fleet check`` runs these checks alone).
    """
    from kalibrot_pin.exceptions import KalibrotError
    from kalibrot_pin.fleet import check_fleet

    try:
        checks = check_fleet(root)
    except KalibrotError as err:  # dataset folders two levels down, but not a fleet's layout
        if not quiet:
            print(f"   not a fleet folder ({err}); checked as dataset folders")
        return 0
    bad = [c for c in checks if not c.valid and c.description is not None]
    if not quiet:
        robots = len({c.campaign.robot for c in checks})
        print(f"fleet: {robots} robot(s), {len(checks)} campaign(s) (kalibrot-pin fleet check)")
        for c in bad:
            print(f"INVALID {c.campaign.key}: {c.error}")
    return len(bad)


def _generate(args: argparse.Namespace) -> int:
    """``datasets generate NAME FOLDER``: write the paper's simulated datasets."""
    from kalibrot_pin.data.datasets import generate_paper_datasets, generator_cases
    from kalibrot_pin.files import OutputTransaction

    cases = generator_cases(args.name)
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

"""The ``kalibrot-pin`` command line: parses arguments, calls the library, writes files.

Subcommands: ``calibrate``, ``evaluate``, ``compensate``, ``dh``, ``diff``, ``simulate``,
``plan``, ``view``, ``datasets`` and ``demo``. Every subcommand exits 0 on success and, on
bad input, prints one line ``kalibrot-pin: error: ...`` to stderr and exits 2, having written nothing (a command's
outputs are one ``kalibrot_pin.files.OutputTransaction``: reserved before any work and
written all or none). Heavy modules are imported inside the
subcommands so that ``kalibrot-pin --help`` stays fast.

The package holds one module per command (``_calibrate``, ``_evaluate``, ``_compensate``,
``_dh``, ``_diff``, ``_simulate``, ``_plan``, ``_view``, ``_datasets``, ``demo``, each with its
options and its run), the pieces they share (``_common``), the calibration settings (``_options``) and what
``calibrate`` writes (``_outputs``); this module assembles the parser and runs a command.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Sequence
from typing import Any

from kalibrot_pin import __version__
from kalibrot_pin.cli import (
    _calibrate,
    _compensate,
    _datasets,
    _dh,
    _diff,
    _evaluate,
    _fleet,
    _import_bag,
    _plan,
    _simulate,
    _view,
    demo,
)
from kalibrot_pin.cli._common import EXIT_NOTHING_IDENTIFIED
from kalibrot_pin.exceptions import InsufficientData, KalibrotError

__all__ = ["get_argument_parser", "main"]


class _UsageError(Exception):
    """An argparse error, reported as one ``kalibrot-pin: error:`` line."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``kalibrot-pin: error: calibrate: ...``), no exit."""

    def error(self, message: str) -> Any:  # type: ignore[override]
        command = self.prog.removeprefix("kalibrot-pin").strip()
        where = f"{command}: " if command else ""
        raise _UsageError(
            f"{where}{message} (see kalibrot-pin {command} --help)".replace("  ", " ")
        )


def get_argument_parser() -> argparse.ArgumentParser:
    """The argument parser of ``kalibrot-pin`` with all subcommands."""
    parser = _Parser(
        prog="kalibrot-pin",
        description="Robot kinematic calibration on DH models and URDFs, checked with Pinocchio.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _calibrate.add_parser(sub)
    _evaluate.add_parser(sub)
    _compensate.add_parser(sub)
    _dh.add_parser(sub)
    _diff.add_parser(sub)
    _simulate.add_parser(sub)
    _import_bag.add_parser(sub)
    _plan.add_parser(sub)
    _view.add_parser(sub)
    _datasets.add_parser(sub)
    _fleet.add_parser(sub)
    demo.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    0 success, 1 not converged, 2 bad input, 3 nothing identified (too few or degenerate
    data for a measurement, or a fit that determines no robot parameter), 4 the fit is not a
    calibration (diverged, implausible lengths, residual beyond sensor noise), 5 even the
    model chosen by cross-validation predicts held-out data worse than the nominal robot
    (``calibrate``, without ``--keep-worse``); with 3, 4 and 5 nothing is written.

    Errors are one line on stderr, ``kalibrot-pin: error: ...``, never a traceback; a
    closed output pipe (``kalibrot-pin dh ... | head``) ends the command quietly.
    """
    parser = get_argument_parser()
    try:
        args = parser.parse_args(_datasets.older_form(sys.argv[1:] if argv is None else argv))
    except _UsageError as err:
        print(f"kalibrot-pin: error: {err}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help, --version
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    with warnings.catch_warnings():
        # warnings are part of the tool's output: one line each on stderr, whatever the
        # caller's warning filters (e.g. a test runner's) say
        warnings.simplefilter("default")
        warnings.simplefilter("ignore", DeprecationWarning)  # third-party deprecations
        warnings.showwarning = _show_warning
        return _run(args)


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    print(f"kalibrot-pin: warning: {_one_line(message)}", file=sys.stderr)  # type: ignore[arg-type]


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args))
    except BrokenPipeError:
        _silence_stdout()
        return 0
    except InsufficientData as err:  # nothing can be identified: as a refused calibration
        text = _one_line(err)
        end = "" if text.endswith(".") else "."
        print(f"kalibrot-pin: error: Nothing identified: {text}{end} Nothing written.",
              file=sys.stderr)  # fmt: skip
        return EXIT_NOTHING_IDENTIFIED
    except KalibrotError as err:
        print(f"kalibrot-pin: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"kalibrot-pin: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("kalibrot-pin: interrupted", file=sys.stderr)
        return 130


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def _silence_stdout() -> None:
    """After EPIPE: point stdout at /dev/null so the interpreter's final flush is quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # pragma: no cover - no real stdout
        pass

"""The measurement types' own options on the command line, from the registry.

Every registered measurement type declares its options
(:class:`~kalibrot_pin.problem.ModelOption`: ``--distance``, ``--prior``, ``--point-at``,
...); :func:`add_measurement_options` adds them to a command, :func:`measurement_values`
parses what was given into the ``measurements`` options of
:class:`~kalibrot_pin.problem.ProblemOptions` (SI values, in the command's length unit).
"""

from __future__ import annotations

import argparse
from typing import Any

from kalibrot_pin.exceptions import ProblemError


def _dest(name: str) -> str:
    return f"measurement_{name}"


DEFAULT_TITLE = "measurement types (each registered type's own options; docs/formats.md)"
"""The title of the group of the measurement types' options."""


def add_measurement_options(
    parser: argparse.ArgumentParser, *, evaluation: bool = False, title: str = DEFAULT_TITLE
) -> None:
    """Add every registered type's options to ``parser`` (one group, titled ``title``).

    ``evaluation``: only the options that apply to evaluating a calibration on other data.
    """
    from kalibrot_pin.problem import measurement_options

    group = parser.add_argument_group(title)
    for option in measurement_options():
        if evaluation and not option.evaluation:
            continue
        group.add_argument(
            option.flag,
            dest=_dest(option.name),
            action="append" if option.repeat else "store",
            metavar=option.metavar,
            help=option.help,
        )


def measurement_values(args: argparse.Namespace, length_unit: str | None) -> dict[str, Any]:
    """The given measurement options, parsed (SI values), by option name.

    Raises:
        ProblemError: A value its type cannot parse (the message names the flag).
    """
    from kalibrot_pin.data.csv import ANGLE_UNITS, LENGTH_UNITS
    from kalibrot_pin.problem import Units, measurement_options

    units = Units(
        length=LENGTH_UNITS[length_unit or "m"],
        angle=ANGLE_UNITS[getattr(args, "angle_unit", None) or "rad"],
    )
    out: dict[str, Any] = {}
    for option in measurement_options():
        given = getattr(args, _dest(option.name), None)
        if given is None:
            continue
        if option.repeat:
            out[option.name] = tuple(option.parse(text, units) for text in given)
        else:
            out[option.name] = option.parse(given, units)
    return out


def reject_measurement_values(args: argparse.Namespace, why: str) -> None:
    """Refuse every measurement option given (``why``: the reason, for the message)."""
    from kalibrot_pin.problem import measurement_options

    for option in measurement_options():
        if getattr(args, _dest(option.name), None) is not None:
            raise ProblemError(f"{option.flag}: {why}")


__all__ = ["add_measurement_options", "measurement_values", "reject_measurement_values"]

"""The calibration settings of ``calibrate``.

Range checks of the numeric options, and the keyword arguments of
:func:`kalibrot_pin.calibrate`: the parameters to estimate, their bounds, the weights.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import Any

from kalibrot_pin.cli._common import _check_ranges, _names, _positive, _RangeCheck, _Robot
from kalibrot_pin.cli._common import number as decimal
from kalibrot_pin.exceptions import ProblemError


def _at_least_one(value: Any) -> bool:
    return value is not None and value >= 1


def _at_least_two(value: Any) -> bool:
    return bool(value >= 2)


def _non_negative(value: Any) -> bool:
    return math.isfinite(value) and value >= 0


def _fraction(value: Any) -> bool:
    return math.isfinite(value) and 0 < value < 1


_NUMBER_CHECKS: tuple[_RangeCheck, ...] = (
    ("--max-iter", "max_iter", True, _at_least_one, "an integer >= 1"),
    ("--damping", "damping", True, _non_negative, "a finite number >= 0"),
    ("--loss-scale", "loss_scale", False, _positive, "a finite number > 0"),
    ("--outlier-threshold", "outlier_threshold", False, _positive, "a finite number > 0"),
    ("--test-fraction", "test_fraction", False, _fraction, "a number in (0, 1)"),
    ("--kfold", "kfold", False, _at_least_two, "an integer >= 2"),
)
"""The ranges of ``calibrate``'s numeric options (option, attribute, checked when not given, accepted, expected)."""


def _check_numbers(args: argparse.Namespace) -> None:
    """Reject out-of-range numeric options before any work."""
    _check_ranges(args, _NUMBER_CHECKS)


def _calibration_options(
    robot: _Robot, args: argparse.Namespace, data: Any, measurements: dict[str, Any]
) -> tuple[Any, Any, bool | None]:
    """(ProblemOptions, SolverOptions, auto_weights) of :func:`kalibrot_pin.calibrate`.

    ``measurements``: the measurement types' options (``--distance``, ``--prior``, ...).
    """
    from kalibrot_pin.problem import ProblemOptions
    from kalibrot_pin.solvers import SolverOptions

    weights: dict[str, float] | str | None = None
    comps = _names(args.components)
    if comps is not None:
        if not comps:
            raise ProblemError("--components: expected comma-separated names such as x,y,z")
        weights = dict.fromkeys(comps, 1.0)
    if args.weights is not None:
        if comps is not None:
            raise ProblemError("--weights and --components: give one of them, not both")
        weights = _weight_spec(args.weights)
    if weights is None and getattr(args, "unit_weights", False):
        weights = "unit"
    base = ProblemOptions(
        measurement_frame=args.measurement_frame,
        markers=None if args.markers == "tool" else "estimate",
        orientation=args.orientation,
        measurements=measurements,
    )
    problem = base.replace(
        estimate=_estimate_names(robot, data, base, args),
        bounds=_bounds(robot),
        weights=weights,
        loss=args.loss,
        loss_scale=args.loss_scale,
        identifiable_only=not args.all_parameters,
    )
    solver = SolverOptions(
        max_iter=args.max_iter,
        damping=args.damping,
        verbose=args.verbose,
        outlier_threshold=args.outlier_threshold,
    )
    auto = False if getattr(args, "unit_weights", False) else args.auto_weights
    return problem, solver, auto


def _weight_spec(value: str) -> dict[str, float]:
    """``x=1,y=1,rz=0.5`` -> ``{"x": 1.0, "y": 1.0, "rz": 0.5}`` (names checked later)."""
    out: dict[str, float] = {}
    for item in (s.strip() for s in value.split(",")):
        name, sep, number = item.partition("=")
        name = name.strip()
        try:
            w = decimal(number) if sep else float("nan")
        except ValueError:
            w = float("nan")
        if not name or not (math.isfinite(w) and w >= 0):
            raise ProblemError(
                f"--weights: expected component=weight pairs such as x=1,y=1,rz=0.5 "
                f"(weights finite and >= 0), got {item!r}"
            )
        if name in out:
            raise ProblemError(f"--weights: component {name!r} is given twice")
        out[name] = w
    return out


def _estimate_names(robot: _Robot, data: Any, base: Any, args: argparse.Namespace) -> Any:
    """The names to estimate from --estimate / --fix / the DH file's mask, or None (defaults).

    ``--estimate`` takes parameter names and the groups ``dh``, ``offsets`` (the joint zero
    offsets), ``frame`` (the sensor frames) and ``markers`` (positions, and the tracked
    frame's rotation when orientations are measured); fixed points and planes are always
    estimated.
    """
    from kalibrot_pin.problem import CalibrationProblem

    explicit = _names(args.estimate)
    fixed = set(_names(args.fix) or [])
    masked = robot.spec is not None and robot.spec.estimate is not None
    if explicit is None and not fixed and not masked:
        return None
    probe = CalibrationProblem.for_data(robot.tree, data, base)
    names = list(probe.parameter_names)
    chosen = _chosen_names(explicit, robot, probe, names)
    _check_fixed(fixed, names)
    # the nuisance parameters are estimated anyway, per data set
    held = fixed | set(_masked(names, probe.layout.mask(roles=["nuisance"])))
    return [s for s in chosen if s not in held]


def _chosen_names(
    explicit: list[str] | None, robot: _Robot, probe: Any, names: list[str]
) -> list[str]:
    """The names --estimate gives (its groups expanded), or the defaults without it."""
    if explicit is None:
        return _default_names(robot, probe, names)
    return [n for item in explicit for n in _expand(item, probe, names)]


def _check_fixed(fixed: set[str], names: list[str]) -> None:
    for item in fixed:
        if item not in names:
            raise ProblemError(f"--fix: unknown parameter {item!r}; valid: {', '.join(names)}")


def _masked(names: list[str], mask: Any) -> list[str]:
    """The ``names`` where ``mask`` is true."""
    return [s for s, m in zip(names, mask, strict=True) if m]


def _dh_names(probe: Any, names: list[str]) -> list[str]:
    """--estimate dh: every DH parameter."""
    return _masked(names, probe.layout.mask(kinds=["dh"]))


def _offset_names(probe: Any, names: list[str]) -> list[str]:
    """--estimate offsets: the joint zero offsets of every DH block."""
    from kalibrot_pin.problem import DHBlock

    blocks = probe.layout.select(kinds=["dh"])
    return [n for b in blocks if isinstance(b, DHBlock) for n in b.joint_offsets()]


def _frame_names(probe: Any, names: list[str]) -> list[str]:
    """--estimate frame: the sensor frames."""
    return _masked(names, probe.layout.mask(roles=["sensor"]))


def _marker_names(probe: Any, names: list[str]) -> list[str]:
    """--estimate markers: their positions, and rotations when orientations are measured."""
    out = _masked(names, probe.layout.mask(roles=["marker"], kinds=["point"]))
    if probe.orientation != "none":
        out += _masked(names, probe.layout.mask(roles=["marker"], kinds=["rotation"]))
    return out


_ESTIMATE_GROUPS: dict[str, Callable[[Any, list[str]], list[str]]] = {
    "dh": _dh_names,
    "offsets": _offset_names,
    "frame": _frame_names,
    "measurement_frame": _frame_names,
    "markers": _marker_names,
}
"""The groups --estimate takes, by name (before parameter names)."""


def _expand(item: str, probe: Any, names: list[str]) -> list[str]:
    """One --estimate item: a group's parameter names, or the parameter itself."""
    group = _ESTIMATE_GROUPS.get(item)
    if group is not None:
        return group(probe, names)
    if item in names:
        return [item]
    raise ProblemError(f"--estimate: unknown parameter {item!r}; valid: {', '.join(names)}")


def _default_names(robot: _Robot, probe: Any, names: list[str]) -> list[str]:
    """The problem's default estimate, less the DH parameters the DH file's mask holds."""
    chosen = [s for s, e in zip(names, probe.estimate, strict=True) if e]
    if robot.spec is not None and robot.spec.estimate is not None:
        dh_names = robot.model.parameter_names
        off = {s for s, e in zip(dh_names, robot.spec.estimate, strict=True) if not e}
        chosen = [s for s in chosen if s not in off]
    return chosen


def _bounds(robot: _Robot) -> Any:
    if robot.spec is None or robot.spec.lower is None or robot.spec.upper is None:
        return None
    names = robot.model.parameter_names
    return {
        s: (float(lo), float(hi))
        for s, lo, hi in zip(names, robot.spec.lower, robot.spec.upper, strict=True)
        if math.isfinite(lo) or math.isfinite(hi)
    }

"""The calibration settings of ``calibrate``.

Range checks of the numeric options, and the keyword arguments of
:func:`kalibrot_pin.calibrate`: the parameters to estimate, their bounds, the weights.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from kalibrot_pin.cli._common import _names, _Robot
from kalibrot_pin.cli._common import number as decimal
from kalibrot_pin.exceptions import ProblemError


def _check_numbers(args: argparse.Namespace) -> None:
    """Reject out-of-range numeric options before any work."""
    checks = [
        ("--max-iter", args.max_iter, args.max_iter is not None and args.max_iter >= 1),
        ("--damping", args.damping, math.isfinite(args.damping) and args.damping >= 0),
    ]
    for option, value in (
        ("--loss-scale", args.loss_scale),
        ("--outlier-threshold", args.outlier_threshold),
    ):
        if value is not None:
            checks.append((option, value, math.isfinite(value) and value > 0))
    if args.test_fraction is not None:
        f = args.test_fraction
        checks.append(("--test-fraction", f, math.isfinite(f) and 0 < f < 1))
    if args.kfold is not None:
        checks.append(("--kfold", args.kfold, args.kfold >= 2))
    for option, value, ok in checks:
        if not ok:
            expected = {
                "--max-iter": "an integer >= 1",
                "--damping": "a finite number >= 0",
                "--test-fraction": "a number in (0, 1)",
                "--kfold": "an integer >= 2",
            }.get(option, "a finite number > 0")
            raise ProblemError(f"{option}: expected {expected}, got {value!r}")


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
    from kalibrot_pin.problem import CalibrationProblem, DHBlock

    explicit = _names(args.estimate)
    fixed = set(_names(args.fix) or [])
    if explicit is None and not fixed and (robot.spec is None or robot.spec.estimate is None):
        return None
    probe = CalibrationProblem.for_data(robot.tree, data, base)
    layout = probe.layout
    names = list(probe.parameter_names)

    def group(mask: Any) -> list[str]:
        return [s for s, m in zip(names, mask, strict=True) if m]

    if explicit is not None:
        chosen = []
        for item in explicit:
            if item == "dh":
                chosen += group(layout.mask(kinds=["dh"]))
            elif item == "offsets":
                chosen += [
                    n
                    for b in layout.select(kinds=["dh"])
                    if isinstance(b, DHBlock)
                    for n in b.joint_offsets()
                ]
            elif item in ("frame", "measurement_frame"):
                chosen += group(layout.mask(roles=["sensor"]))
            elif item == "markers":  # marker rotations only when orientations are measured
                chosen += group(layout.mask(roles=["marker"], kinds=["point"]))
                if probe.orientation != "none":
                    chosen += group(layout.mask(roles=["marker"], kinds=["rotation"]))
            elif item in names:
                chosen.append(item)
            else:
                raise ProblemError(
                    f"--estimate: unknown parameter {item!r}; valid: {', '.join(names)}"
                )
    else:
        chosen = [s for s, e in zip(names, probe.estimate, strict=True) if e]
        if robot.spec is not None and robot.spec.estimate is not None:
            dh_names = robot.model.parameter_names
            off = {s for s, e in zip(dh_names, robot.spec.estimate, strict=True) if not e}
            chosen = [s for s in chosen if s not in off]
    for item in fixed:
        if item not in names:
            raise ProblemError(f"--fix: unknown parameter {item!r}; valid: {', '.join(names)}")
    nuisance = set(group(layout.mask(roles=["nuisance"])))  # estimated anyway, per data set
    return [s for s in chosen if s not in fixed and s not in nuisance]


def _bounds(robot: _Robot) -> Any:
    if robot.spec is None or robot.spec.lower is None or robot.spec.upper is None:
        return None
    names = robot.model.parameter_names
    return {
        s: (float(lo), float(hi))
        for s, lo, hi in zip(names, robot.spec.lower, robot.spec.upper, strict=True)
        if math.isfinite(lo) or math.isfinite(hi)
    }

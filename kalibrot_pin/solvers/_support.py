"""Pieces of a Levenberg-Marquardt run: option checks, angles and bounds, result parts.

The result parts are the held-parameter warning, the bound notes and the parameter table.
"""

from __future__ import annotations

import logging
import math
import os
import sys
import warnings

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.analysis import BaseParameters
from kalibrot_pin.exceptions import RankDeficientWarning
from kalibrot_pin.problem import (
    DEFAULT_ANGLE_BOUND,
    DEFAULT_LENGTH_BOUND,
    CalibrationProblem,
    CalibrationState,
)
from kalibrot_pin.results import ParameterRow
from kalibrot_pin.solvers._subset import UNIDENTIFIED_FRACTION

FloatArray = NDArray[np.float64]
logger = logging.getLogger(__name__)

TWO_PI = 2.0 * math.pi


_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep


def external_stacklevel() -> int:
    """``warnings.warn`` stack level of the first caller outside the package.

    Counted from the function that calls this one (level 1), so that a warning issued deep
    in the solver points at the user's line, whether it came through :func:`calibrate`,
    :func:`kalibrot_pin.solvers.solve` or a solver module's ``solve``.
    """
    frame = sys._getframe(1)
    level = 1
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE_DIR):
        frame = frame.f_back  # type: ignore[assignment]
        level += 1
    return level


def full_circle(problem: CalibrationProblem) -> NDArray[np.bool_]:
    """Additive angles whose bounds span a whole turn (treated as unbounded, then wrapped)."""
    layout = problem.layout
    return layout.additive & layout.angles & ((problem.upper - problem.lower) >= TWO_PI - 1e-9)


def wrap_into(x: FloatArray, lo: FloatArray, hi: FloatArray, mask: NDArray[np.bool_]) -> FloatArray:
    """Shift angles by multiples of 2 pi into [lo, hi] where possible (``mask`` entries)."""
    out = x.copy()
    for j in np.flatnonzero(mask):
        if lo[j] <= out[j] <= hi[j] or not (np.isfinite(lo[j]) and np.isfinite(hi[j])):
            continue
        k = math.ceil((lo[j] - out[j]) / TWO_PI)
        cand = out[j] + k * TWO_PI
        if cand <= hi[j] + 1e-12:
            out[j] = min(cand, hi[j])
    return out


def set_additive(
    state: CalibrationState, values: FloatArray, problem: CalibrationProblem
) -> CalibrationState:
    """Replace the additive coordinates of ``state`` (DH parameters, points) by ``values`` (N,)."""
    return problem.layout.with_coordinates(state, values, np.flatnonzero(problem.layout.additive))


def reset_coordinates(
    state: CalibrationState, x0: FloatArray, columns: NDArray[np.int64], problem: CalibrationProblem
) -> CalibrationState:
    """``state`` with the coordinates ``columns`` set back to their values in ``x0``."""
    return problem.layout.with_coordinates(state, x0, columns)


def warn_held(
    problem: CalibrationProblem,
    fcols: NDArray[np.int64],
    scols: NDArray[np.int64],
    bp_final: BaseParameters | None,
    held_by_noise: list[str],
) -> None:
    """The :class:`RankDeficientWarning` naming the parameters held (or estimated anyway)."""
    if bp_final is None:
        return
    names = problem.parameter_names
    held = [names[j] for j in fcols if j not in set(scols.tolist())]
    dependent = [names[j] for j in fcols[~bp_final.independent]]
    if problem.identifiable_only and held:
        noisy = (
            f" ({', '.join(held_by_noise)}: along directions the measurement noise decides, "
            f"standard deviation above {UNIDENTIFIED_FRACTION:g} of their range)"
            if held_by_noise
            else ""
        )
        warnings.warn(
            f"the data cannot identify {len(held)} of the {fcols.size} requested parameters "
            f"separately (rank {bp_final.rank}); held at their initial values: "
            f"{', '.join(held)}{noisy}",
            RankDeficientWarning,
            stacklevel=external_stacklevel(),
        )
    elif not problem.identifiable_only and dependent:
        warnings.warn(
            f"the data cannot identify {len(dependent)} of the {fcols.size} requested "
            f"parameters separately (rank {bp_final.rank}); estimated anyway "
            f"(identifiable_only=False), their values are arbitrary: {', '.join(dependent)}",
            RankDeficientWarning,
            stacklevel=external_stacklevel(),
        )


def bound_notes(
    problem: CalibrationProblem,
    x: FloatArray,
    estimated: NDArray[np.bool_],
    bounded: bool,
    circle: NDArray[np.bool_],
    solver_name: str,
) -> tuple[NDArray[np.int64], str]:
    """Active-bound mask (N,) (-1 / 0 / +1) and the message notes on bounds."""
    if not bounded:
        active = np.zeros(len(problem.parameter_names), dtype=np.int64)
        return active, _outside_note(problem, x, estimated, circle, solver_name)
    active = _active_bounds(problem, x, estimated)
    return active, _default_bound_note(problem, active, solver_name)


def _active_bounds(
    problem: CalibrationProblem, x: FloatArray, estimated: NDArray[np.bool_]
) -> NDArray[np.int64]:
    """-1 / +1 where an estimated parameter is at its lower / upper bound, 0 elsewhere (N,)."""
    active = np.zeros(len(problem.parameter_names), dtype=np.int64)
    tol = 1e-10 * np.maximum(1.0, np.abs(x))
    active[(x - problem.lower <= tol) & estimated] = -1
    active[(problem.upper - x <= tol) & estimated] = 1
    return active


def _default_bound_note(
    problem: CalibrationProblem, active: NDArray[np.int64], solver_name: str
) -> str:
    """The note naming the parameters that ended on a default bound ("" if none)."""
    if problem.default_bounded is None:
        return ""
    names = problem.parameter_names
    on_default = [names[j] for j in np.flatnonzero((active != 0) & problem.default_bounded)]
    if not on_default:
        return ""
    logger.info("%s ended on default bounds: %s", solver_name, ", ".join(on_default))
    return (
        f" Note: {', '.join(on_default)} ended on a default bound (nominal +- "
        f"{DEFAULT_LENGTH_BOUND} m / +- {DEFAULT_ANGLE_BOUND} rad); give explicit "
        "bounds if that limit is not intended."
    )


def _outside_note(
    problem: CalibrationProblem,
    x: FloatArray,
    estimated: NDArray[np.bool_],
    circle: NDArray[np.bool_],
    solver_name: str,
) -> str:
    """The note of a solver that ignores bounds: the estimates outside them ("" if none)."""
    names = problem.parameter_names
    outside = [
        names[j]
        for j in np.flatnonzero(estimated)
        if not problem.lower[j] - 1e-12 <= x[j] <= problem.upper[j] + 1e-12 and not circle[j]
    ]
    if not outside:
        return ""
    return f" Note: {solver_name} ignores bounds; outside them: {', '.join(outside)}."


def parameter_rows(
    problem: CalibrationProblem,
    x0: FloatArray,
    x: FloatArray,
    std: FloatArray,
    estimated: NDArray[np.bool_],
    identifiable: NDArray[np.bool_],
) -> tuple[ParameterRow, ...]:
    """The per-parameter table of the result."""
    names = problem.parameter_names
    N = len(names)
    joints = problem.layout.owners
    return tuple(
        ParameterRow(
            name=names[j],
            joint=joints[j],
            initial=float(x0[j]),
            final=float(x[j]),
            std=float(std[j]),
            estimated=bool(estimated[j]),
            identifiable=bool(identifiable[j]),
            lower=float(problem.lower[j]),
            upper=float(problem.upper[j]),
        )
        for j in range(N)
    )


__all__ = [
    "bound_notes",
    "external_stacklevel",
    "full_circle",
    "parameter_rows",
    "reset_coordinates",
    "set_additive",
    "warn_held",
    "wrap_into",
]

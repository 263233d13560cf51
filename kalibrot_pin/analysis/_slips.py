"""Unit and convention slips: undo a candidate slip, register again, compare residuals."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.analysis._findings import (
    _LENGTH_HINT,
    _LENGTH_SCALES,
    EXTENT_RATIO,
    IMPROVEMENT_RATIO,
    SPAN_RATIO_WARNING,
    SUSPICIOUS_ANGLE,
    SUSPICIOUS_FRACTION,
    SUSPICIOUS_RESIDUAL,
    Finding,
    length_slip,
)
from kalibrot_pin.analysis._residuals import (
    _fixed_markers,
    _fk,
    _fmt_len,
    orientation_residual,
    position_residual,
    position_scale,
)
from kalibrot_pin.geometry import se3
from kalibrot_pin.problem import CalibrationProblem, Observations

FloatArray = NDArray[np.float64]


def _residual_findings(
    problem: CalibrationProblem,
    sub: Observations,
    p_tool: FloatArray,
    R_tool: FloatArray,
    pos_res: float | None,
    ori_res: float | None,
    reach: float,
    maybe_deg: bool,
    maybe_rad: bool,
) -> list[Finding]:
    """Slips found by re-registration: angle unit, length unit / quaternion, joint order.

    A later check runs only when no earlier one explained the data.
    """
    base_err = pos_res if pos_res is not None else ori_res
    if base_err is None:
        return []
    residual_of = _residual_of(problem, sub, pos_res is not None)
    unit = "m" if pos_res is not None else "rad"
    angle = _angle_findings(problem, sub, base_err, unit, residual_of, maybe_deg, maybe_rad)
    if angle:
        return angle
    out = _unit_findings(problem, sub, p_tool, R_tool, pos_res, ori_res, reach)
    if any(f.severity == "error" for f in out):
        return out
    if _poor_fit(problem, base_err, pos_res is not None, reach):
        out = [f for f in out if f.check != "quaternion_order"]
        out += _swap_findings(problem, sub, base_err, residual_of, unit)
    return out


def _unit_findings(
    problem: CalibrationProblem,
    sub: Observations,
    p_tool: FloatArray,
    R_tool: FloatArray,
    pos_res: float | None,
    ori_res: float | None,
    reach: float,
) -> list[Finding]:
    """Length-unit slips of the positions, quaternion orders of the orientations."""
    mk, rx = _fixed_markers(problem)
    out: list[Finding] = []
    if pos_res is not None:
        out += _length_findings(problem, sub, pos_res, reach, p_tool, R_tool, mk)
    if sub.rotations is not None and ori_res is not None:
        out += _quaternion_findings(R_tool, sub.rotations, ori_res, rx)
    return out


def _poor_fit(problem: CalibrationProblem, err: float, positions: bool, reach: float) -> bool:
    """Whether the registration residual is large enough to search for swapped joints."""
    threshold = (
        max(SUSPICIOUS_RESIDUAL, SUSPICIOUS_FRACTION * reach) if positions else SUSPICIOUS_ANGLE
    )
    return err > threshold and 2 <= problem.model.n_joints <= 12


def _residual_of(
    problem: CalibrationProblem, sub: Observations, positions: bool
) -> Callable[[FloatArray], float]:
    """The registration residual of the nominal model at other joint values (M, n).

    Of the positions [m] when ``positions``, else of the orientations [rad].
    """
    mk, rx = _fixed_markers(problem)
    rotations = sub.rotations

    def residual_of(q: FloatArray) -> float:
        p, R = _fk(problem, q, sub)
        if positions:
            return position_residual(p, R, sub.points, mk)
        assert rotations is not None
        return orientation_residual(R, rotations, rx)

    return residual_of


def _angle_findings(
    problem: CalibrationProblem,
    sub: Observations,
    base_err: float,
    unit: str,
    residual_of: Callable[[FloatArray], float],
    maybe_deg: bool,
    maybe_rad: bool,
) -> list[Finding]:
    """An angle-unit slip (degrees as radians, or the reverse) that converting undoes."""
    revolute = np.array([t == "revolute" for t in problem.model.joint_types])
    for flag, factor, msg, hint in (
        (maybe_deg, math.pi / 180.0, "joint values look like degrees", "deg"),
        (maybe_rad, 180.0 / math.pi, "joint values look like radians read as degrees", "rad"),
    ):
        if not flag:
            continue
        q2 = sub.q.copy()
        q2[:, revolute] *= factor
        alt = residual_of(q2)
        if alt * IMPROVEMENT_RATIO <= base_err:
            return [
                Finding(
                    "angle_unit",
                    "error",
                    f"{msg} (registration residual {base_err:.3g} {unit}; {alt:.3g} {unit} "
                    f"after converting): pass angle_unit='{hint}' / --angle-unit {hint}",
                    base_err / max(alt, 1e-300),
                    IMPROVEMENT_RATIO,
                )
            ]
    return []


def _length_findings(
    problem: CalibrationProblem,
    sub: Observations,
    res: float,
    reach: float,
    p_tool: FloatArray,
    R_tool: FloatArray,
    markers: FloatArray | None,
) -> list[Finding]:
    """Length-unit slips: the data's span against the nominal model's, then re-registration.

    The span ratio (:func:`position_scale`) says how much larger the measured point cloud is
    than the nominal model predicts; each slip between m, cm and mm (x10, x100, x1000 and
    their inverses) is undone on the points (and on prismatic joint values, which the CSV
    reader scales by the same unit) and registered again. A slip that divides the residual by
    :data:`IMPROVEMENT_RATIO` is an error naming the unit to pass.
    """
    pts = sub.points
    ratio = position_scale(p_tool, R_tool, pts, markers)
    span = f"the points span {ratio:.4g} times what the nominal model predicts"
    if res > SUSPICIOUS_RESIDUAL:
        alt, scale, msg = min(_rescaled_residuals(problem, sub, p_tool, R_tool, markers))
        if alt * IMPROVEMENT_RATIO <= res:
            hint = _LENGTH_HINT[scale]
            return [
                Finding(
                    "length_unit",
                    "error",
                    f"{msg} ({span}; registration residual {_fmt_len(res)}; {_fmt_len(alt)} "
                    f"after scaling by {scale:g}): pass length_unit='{hint}' / --length-unit "
                    f"{hint}",
                    res / max(alt, 1e-300),
                    IMPROVEMENT_RATIO,
                )
            ]
    flat = pts.reshape(-1, 3)
    extent = float(np.linalg.norm(flat - flat.mean(axis=0), axis=1).max())
    if extent > EXTENT_RATIO * reach or extent < reach / EXTENT_RATIO:
        return [
            Finding(
                "length_unit",
                "warning",
                f"the measured points spread over {_fmt_len(extent)} while the robot reaches "
                f"at most {_fmt_len(reach)} (ratio {extent / reach:.3g}): wrong length unit?",
                extent / reach,
                EXTENT_RATIO,
            )
        ]
    if not (1.0 / SPAN_RATIO_WARNING <= ratio <= SPAN_RATIO_WARNING):
        slip = length_slip(ratio)
        cause = f"{slip[1]}?" if slip else "wrong length unit, wrong robot or wrong joint values?"
        return [
            Finding(
                "span",
                "warning",
                f"{span} over the same configurations (expected about 1, outside "
                f"[{1 / SPAN_RATIO_WARNING:g}, {SPAN_RATIO_WARNING:g}]): {cause}",
                ratio,
                SPAN_RATIO_WARNING,
            )
        ]
    return []


def _rescaled_residuals(
    problem: CalibrationProblem,
    sub: Observations,
    p_tool: FloatArray,
    R_tool: FloatArray,
    markers: FloatArray | None,
) -> list[tuple[float, float, str]]:
    """(residual [m], scale, message) of each length slip undone on the points.

    And on the prismatic joint values too, when there are any.
    """
    pts = sub.points
    prismatic = np.array([t == "prismatic" for t in problem.model.joint_types])
    tried = []
    for scale, msg in _LENGTH_SCALES:
        tried.append((position_residual(p_tool, R_tool, pts * scale, markers), scale, msg))
        if prismatic.any():
            q2 = sub.q.copy()
            q2[:, prismatic] *= scale
            p2, R2 = _fk(problem, q2, sub)
            tried.append((position_residual(p2, R2, pts * scale, markers), scale, msg))
    return tried


def _reorder(R: FloatArray, order: tuple[int, int, int, int]) -> FloatArray:
    q = se3.quat_from_matrix(R)[:, list(order)]
    return se3.matrix_from_quat(q / np.linalg.norm(q, axis=1, keepdims=True))


def _quaternion_findings(
    R_tool: FloatArray, R_meas: FloatArray, res: float, marker_rotation: FloatArray | None
) -> list[Finding]:
    if res <= SUSPICIOUS_ANGLE:
        return []
    for order, what in (
        ((1, 2, 3, 0), "(w, x, y, z) given as (x, y, z, w): the qx column holds w"),
        ((3, 0, 1, 2), "(x, y, z, w) given as (w, x, y, z): the qw column holds z"),
    ):
        alt = orientation_residual(R_tool, _reorder(R_meas, order), marker_rotation)
        if alt * IMPROVEMENT_RATIO <= res:
            return [
                Finding(
                    "quaternion_order",
                    "error",
                    f"the quaternions look like {what} (orientation registration residual "
                    f"{res:.3g} rad; {alt:.3g} rad after reordering): write the columns "
                    "qx,qy,qz,qw in that order (scalar last)",
                    res / max(alt, 1e-300),
                    IMPROVEMENT_RATIO,
                )
            ]
    return [
        Finding(
            "quaternion_order",
            "warning",
            f"the measured orientations do not fit the nominal model (registration residual "
            f"{res:.3g} rad > {SUSPICIOUS_ANGLE:g}): wrong tip frame, rpy convention or "
            "quaternion order?",
            res,
            SUSPICIOUS_ANGLE,
        )
    ]


def _swap_findings(
    problem: CalibrationProblem,
    sub: Observations,
    res: float,
    residual_of: Callable[[FloatArray], float],
    unit: str,
) -> list[Finding]:
    model = problem.model
    n = model.n_joints
    best = (math.inf, -1, -1)
    for i in range(n):
        for j in range(i + 1, n):
            if model.joint_types[i] != model.joint_types[j]:
                continue
            q2 = sub.q.copy()
            q2[:, [i, j]] = q2[:, [j, i]]
            alt = residual_of(q2)
            if alt < best[0]:
                best = (alt, i, j)
    alt, i, j = best
    if i >= 0 and alt * IMPROVEMENT_RATIO <= res:
        a, b = model.joint_names[i], model.joint_names[j]
        return [
            Finding(
                "joint_order",
                "error",
                f"the joint columns {a!r} and {b!r} look swapped (registration residual "
                f"{res:.3g} {unit}; {alt:.3g} {unit} with the two columns exchanged): check "
                "the CSV header's joint names",
                res / max(alt, 1e-300),
                IMPROVEMENT_RATIO,
            )
        ]
    return [
        Finding(
            "registration",
            "warning",
            f"the nominal model fits the data poorly even after registration (residual "
            f"{res:.3g} {unit}): wrong tip frame, markers, or a far-off nominal model?",
            res,
            0.0,
        )
    ]

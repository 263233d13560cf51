"""Checks of what the configurations can identify, and of plausible joint values."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.analysis._findings import COLLINEAR_RATIO, FULL_TURN, STATIC_RANGE, Finding
from kalibrot_pin.problem import CalibrationProblem, Observations

FloatArray = NDArray[np.float64]


def _static_joint_findings(problem: CalibrationProblem, obs: Observations) -> list[Finding]:
    out: list[Finding] = []
    q = obs.q
    if q.shape[0] < 2:
        return out
    spread = q.max(axis=0) - q.min(axis=0)
    model = problem.model
    names = problem.parameter_names
    for j in np.flatnonzero(spread <= STATIC_RANGE):
        i = int(j) + 1
        var = "theta" if model.joint_types[j] == "revolute" else "d"
        own = f"{var}{i}"
        params = tuple(p for p in (own,) if p in names and problem.estimate[names.index(p)])
        out.append(
            Finding(
                "static_joint",
                "rank",
                f"joint {model.joint_names[j]!r} never moves (range {spread[j]:.3g} over "
                f"{q.shape[0]} configurations <= {STATIC_RANGE:g}): its axis is not excited, "
                f"so {own} (and parameters of the links around it) cannot be separated; "
                "move every joint during data collection",
                float(spread[j]),
                STATIC_RANGE,
                params or (own,),
            )
        )
    return out


def _count_findings(problem: CalibrationProblem, obs: Observations) -> list[Finding]:
    """Too few distinct configurations or equations, collinear points, missing orientations."""
    est = problem.estimated_names
    return [
        *_identical_findings(obs, est),
        *_equation_findings(problem, obs, est),
        *_collinear_findings(problem, obs),
        *_orientation_findings(problem, obs),
    ]


def _identical_findings(obs: Observations, est: tuple[str, ...]) -> list[Finding]:
    M = obs.n_samples
    if M < 2 or not bool(np.all(obs.q == obs.q[0])):  # O(M); np.unique(axis=0) would sort
        return []
    return [
        Finding(
            "identical_configurations",
            "rank",
            f"all {M} configurations are identical: the data fix one pose only, not "
            f"the {len(est)} requested parameters ({', '.join(est)})",
            1.0,
            1.0,
            tuple(est),
        )
    ]


def _equation_findings(
    problem: CalibrationProblem, obs: Observations, est: tuple[str, ...]
) -> list[Finding]:
    equations = 0
    for m, s_rows in zip(problem.measurements, obs.samples, strict=True):
        n = m.n_constraints if s_rows is None else s_rows.size
        equations += n * int(np.count_nonzero(problem.row_weights_of(m)))
    if equations >= len(est):
        return []
    M = obs.n_samples
    rows = int(np.count_nonzero(problem.row_weights))
    what = (
        f"{M} configurations x {rows} residual rows = {equations} equations"
        if len(problem.measurements) == 1 and problem.sensor is not None
        else f"{M} configurations give {equations} equations"
    )
    return [
        Finding(
            "few_configurations",
            "rank",
            f"{what} for {len(est)} requested parameters: at most {equations} can be identified",
            float(equations),
            float(len(est)),
            tuple(est[equations:]),
        )
    ]


def _collinear_findings(problem: CalibrationProblem, obs: Observations) -> list[Finding]:
    sensor = problem.sensor
    srows = None if sensor is None else obs.samples[problem.measurements.index(sensor)]
    if sensor is None or not problem.n_markers or srows is None or srows.size < 3:
        return []
    pts = obs.points[srows, 0, :]
    s = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
    if not (s[0] > 0 and s[1] <= COLLINEAR_RATIO * s[0]):
        return []
    frame = _frame_rotations(problem, sensor.registered_block)
    return [
        Finding(
            "collinear_points",
            "rank",
            f"the measured points of marker 1 are collinear (singular values ratio "
            f"{s[1] / s[0]:.3g} <= {COLLINEAR_RATIO:g}): the rotation about that line "
            "is not identifiable" + (f" ({', '.join(frame)} are coupled)" if frame else ""),
            float(s[1] / s[0]),
            COLLINEAR_RATIO,
            frame,
        )
    ]


def _frame_rotations(problem: CalibrationProblem, block: str) -> tuple[str, ...]:
    """The estimated rotation parameters (``rx``, ``ry``, ``rz``) of a sensor frame's block."""
    sensor_rows = problem.estimate & problem.layout.mask(blocks=[block])
    return tuple(
        n
        for n, e in zip(problem.parameter_names, sensor_rows, strict=True)
        if e and n[-2:] in ("rx", "ry", "rz")
    )


def _orientation_findings(problem: CalibrationProblem, obs: Observations) -> list[Finding]:
    if obs.rotations is not None:
        return []
    rot_mask = problem.estimate & problem.layout.mask(roles=["marker"], kinds=["rotation"])
    rot = tuple(n for n, e in zip(problem.parameter_names, rot_mask, strict=True) if e)
    if not rot:
        return []
    return [
        Finding(
            "marker_orientation",
            "rank",
            f"{', '.join(rot)} (the orientation of the tracked frame) are requested "
            "but the data hold positions only: they cannot be identified",
            0.0,
            0.0,
            rot,
        )
    ]


def _joint_value_findings(
    problem: CalibrationProblem, obs: Observations
) -> tuple[list[Finding], bool, bool]:
    """Range checks of joint values; returns findings and (maybe degrees, maybe radians)."""
    out, maybe_deg, maybe_rad = _angle_unit_findings(problem, obs)
    return out + _limit_findings(problem, obs), maybe_deg, maybe_rad


def _angle_unit_findings(
    problem: CalibrationProblem, obs: Observations
) -> tuple[list[Finding], bool, bool]:
    """Revolute joints beyond a turn (degrees?), or all within a few (radians read as degrees?)."""
    model = problem.model
    revolute = np.array([t == "revolute" for t in model.joint_types])
    q = obs.q
    if not (revolute.any() and q.size):
        return [], False, False
    out: list[Finding] = []
    mags = np.abs(q[:, revolute]).max(axis=0)
    j_max = int(np.argmax(mags))
    name = [n for n, r in zip(model.joint_names, revolute, strict=True) if r][j_max]
    maybe_deg = bool(mags[j_max] > FULL_TURN * (1 + 1e-9))
    if maybe_deg:
        out.append(
            Finding(
                "angle_unit",
                "warning",
                f"joint {name!r} reaches |q| = {mags[j_max]:.4g} rad > 2 pi: degrees given "
                "as radians? (pass angle_unit='deg' / --angle-unit deg)",
                float(mags[j_max]),
                FULL_TURN,
            )
        )
    spread = np.ptp(q[:, revolute], axis=0)
    maybe_rad = bool(0 < spread.max() <= 2 * FULL_TURN * math.pi / 180.0)
    return out, maybe_deg, maybe_rad


def _limit_findings(problem: CalibrationProblem, obs: Observations) -> list[Finding]:
    """Joint values beyond the limits by more than 1 % of the range."""
    model = problem.model
    q = obs.q
    if model.joint_limits is None or not q.size:
        return []
    out: list[Finding] = []
    lim = np.asarray(model.joint_limits, dtype=float)
    span = np.where(np.isfinite(lim[:, 1] - lim[:, 0]), lim[:, 1] - lim[:, 0], 0.0)
    tol = 1e-6 + 0.01 * span
    below = q < lim[:, 0] - tol
    above = q > lim[:, 1] + tol
    bad = below | above
    for j in np.flatnonzero(bad.any(axis=0)):
        r = int(np.flatnonzero(bad[:, j])[0])
        worst = float(np.max(np.maximum(lim[j, 0] - q[:, j], q[:, j] - lim[j, 1])))
        out.append(
            Finding(
                "joint_limits",
                "warning",
                f"joint {model.joint_names[j]!r}: {int(bad[:, j].sum())} of {q.shape[0]} "
                f"values outside its limits [{lim[j, 0]:.4g}, {lim[j, 1]:.4g}] (first at row "
                f"{int(obs.rows[r])}: {q[r, j]:.6g}; worst by {worst:.4g}); wrong unit or "
                "joint order?",
                worst,
                float(tol[j]),
            )
        )
    return out

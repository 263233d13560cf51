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
    out: list[Finding] = []
    M = obs.n_samples
    est = problem.estimated_names
    if M >= 2:
        if bool(np.all(obs.q == obs.q[0])):  # O(M); np.unique(axis=0) would sort the rows
            out.append(
                Finding(
                    "identical_configurations",
                    "rank",
                    f"all {M} configurations are identical: the data fix one pose only, not "
                    f"the {len(est)} requested parameters ({', '.join(est)})",
                    1.0,
                    1.0,
                    tuple(est),
                )
            )
    equations = 0
    for m, s_rows in zip(problem.measurements, obs.samples, strict=True):
        n = m.n_constraints if s_rows is None else s_rows.size
        equations += n * int(np.count_nonzero(problem.row_weights_of(m)))
    rows = int(np.count_nonzero(problem.row_weights))
    if equations < len(est):
        what = (
            f"{M} configurations x {rows} residual rows = {equations} equations"
            if len(problem.measurements) == 1 and problem.sensor is not None
            else f"{M} configurations give {equations} equations"
        )
        out.append(
            Finding(
                "few_configurations",
                "rank",
                f"{what} for {len(est)} requested parameters: at most {equations} can be "
                "identified",
                float(equations),
                float(len(est)),
                tuple(est[equations:]),
            )
        )
    sensor = problem.sensor
    srows = None if sensor is None else obs.samples[problem.measurements.index(sensor)]
    if sensor is not None and problem.n_markers and srows is not None and srows.size >= 3:
        pts = obs.points[srows, 0, :]
        s = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        if s[0] > 0 and s[1] <= COLLINEAR_RATIO * s[0]:
            sensor_rows = problem.estimate & problem.layout.mask(blocks=[sensor.registered_block])
            frame = tuple(
                n
                for n, e in zip(problem.parameter_names, sensor_rows, strict=True)
                if e and n[-2:] in ("rx", "ry", "rz")
            )
            out.append(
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
            )
    if obs.rotations is None:
        rot_mask = problem.estimate & problem.layout.mask(roles=["marker"], kinds=["rotation"])
        rot = tuple(n for n, e in zip(problem.parameter_names, rot_mask, strict=True) if e)
        if rot:
            out.append(
                Finding(
                    "marker_orientation",
                    "rank",
                    f"{', '.join(rot)} (the orientation of the tracked frame) are requested "
                    "but the data hold positions only: they cannot be identified",
                    0.0,
                    0.0,
                    rot,
                )
            )
    return out


def _joint_value_findings(
    problem: CalibrationProblem, obs: Observations
) -> tuple[list[Finding], bool, bool]:
    """Range checks of joint values; returns findings and (maybe degrees, maybe radians)."""
    out: list[Finding] = []
    model = problem.model
    revolute = np.array([t == "revolute" for t in model.joint_types])
    q = obs.q
    maybe_deg = maybe_rad = False
    if revolute.any() and q.size:
        mags = np.abs(q[:, revolute]).max(axis=0)
        j_max = int(np.argmax(mags))
        name = [n for n, r in zip(model.joint_names, revolute, strict=True) if r][j_max]
        if mags[j_max] > FULL_TURN * (1 + 1e-9):
            maybe_deg = True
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
        if 0 < spread.max() <= 2 * FULL_TURN * math.pi / 180.0:
            maybe_rad = True
    if model.joint_limits is not None and q.size:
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
    return out, maybe_deg, maybe_rad

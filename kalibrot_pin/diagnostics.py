"""Data checks run before a fit: unit and convention slips, and data that cannot identify.

:func:`diagnose` looks at the measurements against the NOMINAL model and returns a
:class:`DataDiagnosis` listing :class:`Finding` s; :func:`check_data` runs it and acts on the
findings: an ``"error"`` (a fit would be meaningless, e.g. positions in millimetres read as
metres) raises :class:`~kalibrot_pin.exceptions.DatasetError`, a ``"warning"`` issues a
:class:`~kalibrot_pin.exceptions.DataWarning` (for a ``"rank"`` finding it names the cause,
e.g. a joint that never moves; the solver's
:class:`~kalibrot_pin.exceptions.RankDeficientWarning` then names exactly the parameters
held at their initial values). :func:`kalibrot_pin.calibrate.calibrate` calls :func:`check_data` before the
solver (``check_data=False`` turns it off).

How a slip is detected: the nominal model's tool poses are rigidly registered onto the
measurements (measurement frame by Kabsch, marker positions in closed form, alternated;
orientations by a two-sided rotation fit). A rigid registration cannot absorb a scale
factor, a permutation of quaternion components or of joint columns, so the registration
residual is large. Each candidate slip is then undone on the data (points x 1e-3, joints
x pi/180, quaternion reordered, two joint columns swapped) and registered again; a residual
that drops by :data:`IMPROVEMENT_RATIO` or more names the likely cause. The checks are
vectorised and cheap: at most :data:`MAX_SAMPLES` configurations (evenly spaced), one
forward-kinematics pass per candidate (and joint swaps only when the residual is already
suspicious).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin import _se3
from kalibrot_pin.exceptions import DatasetError, DataWarning
from kalibrot_pin.kinematics import chain_pass
from kalibrot_pin.measurements import MeasurementSet
from kalibrot_pin.problem import CalibrationProblem, Observations, kabsch

FloatArray = NDArray[np.float64]

MAX_SAMPLES = 400
"""Configurations used by the residual checks (evenly spaced subsample of bigger sets)."""
MIN_SAMPLES = 8
"""Below this many configurations the registration checks are skipped (they would fit)."""
IMPROVEMENT_RATIO = 10.0
"""A candidate slip is reported when undoing it divides the registration residual by this."""
SUSPICIOUS_RESIDUAL = 0.01
"""Registration residual [m] (or a fraction :data:`SUSPICIOUS_FRACTION` of the reach, the
larger) above which the joint-swap search runs."""
SUSPICIOUS_FRACTION = 0.02
SUSPICIOUS_ANGLE = 0.05
"""Orientation registration residual [rad] above which quaternion orders are tried."""
EXTENT_RATIO = 50.0
"""Points spread over more than this times the reach (or less than 1/this) look mis-scaled."""
FULL_TURN = 2.0 * math.pi
STATIC_RANGE = 1e-9
"""A joint whose range is at most this [rad or m] never moves."""
COLLINEAR_RATIO = 1e-6
"""Second over first singular value of the centred points below which they are collinear."""

_LENGTH_SCALES: tuple[tuple[float, str], ...] = (
    (1e-3, "positions look like millimetres read as metres"),
    (1e-2, "positions look like centimetres read as metres"),
    (1e3, "positions look like metres read as millimetres"),
)
_LENGTH_HINT = {1e-3: "mm", 1e-2: "cm", 1e3: "m"}


@dataclass(frozen=True)
class Finding:
    """One result of a data check.

    Attributes:
        check: Name of the check (``"length_unit"``, ``"angle_unit"``, ``"joint_limits"``,
            ``"quaternion_order"``, ``"joint_order"``, ``"static_joint"``,
            ``"identical_configurations"``, ``"few_configurations"``,
            ``"collinear_points"``, ``"marker_orientation"``).
        severity: ``"error"`` (the fit would be meaningless), ``"warning"`` (suspicious) or
            ``"rank"`` (some parameters cannot be identified).
        message: What was seen, the figure that triggered it and what to do.
        value: The triggering figure (units in ``message``).
        threshold: The threshold it crossed.
        parameters: Names of the parameters concerned (``"rank"`` findings).
    """

    check: str
    severity: str
    message: str
    value: float
    threshold: float
    parameters: tuple[str, ...] = ()


@dataclass(frozen=True)
class DataDiagnosis:
    """Findings of :func:`diagnose` and the figures they were computed from.

    Attributes:
        findings: The findings, errors first.
        position_residual: RMS point distance [m] after rigid registration of the nominal
            model onto the (subsampled) data, or None (no points / too few samples).
        orientation_residual: RMS angle [rad] after rotation registration, or None.
        reach: Upper bound of the nominal chain's reach [m] (sum of link lengths and offsets).
        n_checked: Configurations used by the residual checks.
    """

    findings: tuple[Finding, ...]
    position_residual: float | None
    orientation_residual: float | None
    reach: float
    n_checked: int

    @property
    def errors(self) -> tuple[Finding, ...]:
        """Findings of severity ``"error"``."""
        return tuple(f for f in self.findings if f.severity == "error")

    @property
    def warnings(self) -> tuple[Finding, ...]:
        """Findings of severity ``"warning"`` or ``"rank"``."""
        return tuple(f for f in self.findings if f.severity != "error")


# --------------------------------------------------------------------------- registration
def _project(M: FloatArray) -> FloatArray:
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


def position_residual(
    p_tool: FloatArray,
    R_tool: FloatArray,
    points: FloatArray,
    markers: FloatArray | None = None,
) -> float:
    """RMS distance [m] after registering the frame and marker positions (alternated).

    Args:
        p_tool: Model tool positions (M, 3) [m] in the model world frame.
        R_tool: Model tool rotations (M, 3, 3).
        points: Measured points (M, K, 3) [m] in the sensor frame.
        markers: Fixed marker positions (K, 3) [m] in the tool frame, or None to fit them.

    Returns:
        ``sqrt(mean ||T p_k(q) - y_k||^2)`` at the (locally) best rigid ``T`` and markers.
    """
    M, K, _ = points.shape
    fixed = markers is not None
    markers = np.zeros((K, 3)) if markers is None else np.asarray(markers, dtype=float)
    meas = points.reshape(-1, 3)
    frame = np.eye(4)
    with np.errstate(all="ignore"):
        for _ in range(1 if fixed else 60):
            pts = p_tool[:, None, :] + np.einsum("mij,kj->mki", R_tool, markers)
            frame = kabsch(pts.reshape(-1, 3), meas)
            Rf, tf = frame[:3, :3], frame[:3, 3]
            local = np.einsum("ji,mkj->mki", Rf, points - tf) - p_tool[:, None, :]
            new = np.einsum("mji,mkj->mki", R_tool, local).mean(axis=0)
            done = float(np.abs(new - markers).max()) < 1e-12
            markers = new
            if done:
                break
        pts = p_tool[:, None, :] + np.einsum("mij,kj->mki", R_tool, markers)
        pred = pts.reshape(-1, 3) @ frame[:3, :3].T + frame[:3, 3]
        value = float(np.sqrt(np.mean(np.sum((pred - meas) ** 2, axis=1))))
    return value if math.isfinite(value) else math.inf


def orientation_residual(
    R_tool: FloatArray, R_meas: FloatArray, marker_rotation: FloatArray | None = None
) -> float:
    """RMS angle [rad] of ``R_meas ~ A R_tool B`` after fitting both rotations ``A``, ``B``.

    Args:
        R_tool: Model tool rotations (M, 3, 3).
        R_meas: Measured rotations (M, 3, 3) in the sensor frame.
        marker_rotation: Fixed ``B`` (3, 3), or None to fit it.

    Returns:
        The RMS rotation angle of the remaining error (alternating two-sided Procrustes,
        started from a few ``B`` so that a half-turn marker rotation is found too).
    """
    best = math.inf
    starts = [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0])]
    starts.append(np.diag([-1.0, -1.0, 1.0]))
    fixed = marker_rotation is not None
    if fixed:
        starts = [np.asarray(marker_rotation, dtype=float)]
    for B in starts:
        A = np.eye(3)
        for _ in range(30):
            A_new = _project(np.tensordot(R_meas, R_tool @ B, axes=([0, 2], [0, 2])))
            if not fixed:
                B = _project(np.tensordot(A_new @ R_tool, R_meas, axes=([0, 1], [0, 1])))
            done = float(np.abs(A_new - A).max()) < 1e-12
            A = A_new
            if done:
                break
        E = A @ R_tool @ B
        c = (np.einsum("mij,mij->m", E, R_meas) - 1.0) / 2.0
        ang = np.arccos(np.clip(c, -1.0, 1.0))
        best = min(best, float(np.sqrt(np.mean(ang**2))))
        if best <= SUSPICIOUS_ANGLE:
            break
    return best


def reach_bound(problem: CalibrationProblem, q: FloatArray) -> float:
    """Upper bound [m] of the distance from the base to the tool (and markers)."""
    model = problem.model
    P = np.abs(model.params)
    total = float(P[:, 0].sum() + P[:, 2].sum())
    prismatic = np.array([t == "prismatic" for t in model.joint_types])
    if prismatic.any() and q.size:
        total += float(np.abs(q[:, prismatic]).max(axis=0).sum())
    total += float(np.linalg.norm(model.tool[:3, 3]))
    if problem.markers.size:
        total += float(np.linalg.norm(problem.markers, axis=1).max())
    return max(total, 1e-3)


# --------------------------------------------------------------------------- checks
def _fk(problem: CalibrationProblem, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    cp = chain_pass(problem.model, q, jacobian=False)
    return cp.position.T, np.moveaxis(cp.rotation, -1, 0)


def _fmt_len(v: float) -> str:
    if not math.isfinite(v):
        return "inf"
    if abs(v) < 0.1:
        return f"{v * 1e3:.3g} mm"
    return f"{v:.3g} m"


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
    rows = int(np.count_nonzero(problem.row_weights))
    if M * rows < len(est):
        out.append(
            Finding(
                "few_configurations",
                "rank",
                f"{M} configurations x {rows} residual rows = {M * rows} equations for "
                f"{len(est)} requested parameters: at most {M * rows} can be identified",
                float(M * rows),
                float(len(est)),
                tuple(est[M * rows :]),
            )
        )
    if problem.n_markers and M >= 3:
        pts = obs.points[:, 0, :]
        s = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        if s[0] > 0 and s[1] <= COLLINEAR_RATIO * s[0]:
            frame = tuple(
                n
                for n, k, e in zip(
                    problem.parameter_names, problem.parameter_kinds, problem.estimate, strict=True
                )
                if k == "frame" and e and n[-2:] in ("rx", "ry", "rz")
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
        rot = tuple(
            n
            for n, k, e in zip(
                problem.parameter_names, problem.parameter_kinds, problem.estimate, strict=True
            )
            if k == "marker_rot" and e
        )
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


def diagnose(
    problem: CalibrationProblem,
    data: MeasurementSet,
    *,
    max_samples: int = MAX_SAMPLES,
) -> DataDiagnosis:
    """Check measurements against a problem's nominal model (no exception, no warning).

    Args:
        problem: The calibration problem (its nominal model, markers, estimate mask).
        data: The measurements (validated by :meth:`CalibrationProblem.observations`).
        max_samples: Configurations used by the residual checks (evenly spaced subsample).

    Returns:
        The :class:`DataDiagnosis`.

    Raises:
        DatasetError: The data do not fit the problem at all (joint names, marker count).
    """
    obs = problem.observations(data)
    findings = _static_joint_findings(problem, obs) + _count_findings(problem, obs)
    joint_findings, maybe_deg, maybe_rad = _joint_value_findings(problem, obs)
    findings += joint_findings
    M = obs.n_samples
    idx = np.unique(np.linspace(0, M - 1, min(M, max_samples)).round().astype(np.int64))
    sub = obs.subset(idx)
    reach = reach_bound(problem, sub.q)
    pos_res = ori_res = None
    if M >= MIN_SAMPLES and np.unique(sub.q, axis=0).shape[0] >= MIN_SAMPLES:
        p_tool, R_tool = _fk(problem, sub.q)
        mk, rx = _fixed_markers(problem)
        if problem.n_markers:
            pos_res = position_residual(p_tool, R_tool, sub.points, mk)
        if sub.rotations is not None:
            ori_res = orientation_residual(R_tool, sub.rotations, rx)
        findings += _residual_findings(
            problem, sub, p_tool, R_tool, pos_res, ori_res, reach, maybe_deg, maybe_rad
        )
    order = {"error": 0, "warning": 1, "rank": 2}
    findings.sort(key=lambda f: order[f.severity])
    return DataDiagnosis(tuple(findings), pos_res, ori_res, reach, int(idx.size))


def _fixed_markers(problem: CalibrationProblem) -> tuple[FloatArray | None, FloatArray | None]:
    """The problem's marker positions / rotation when they are not estimated (else None)."""
    kinds = problem.parameter_kinds
    est_mk = any(e and k == "marker" for e, k in zip(problem.estimate, kinds, strict=True))
    est_rx = any(e and k == "marker_rot" for e, k in zip(problem.estimate, kinds, strict=True))
    return (
        None if est_mk else problem.markers,
        None if est_rx else problem.marker_rotation,
    )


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
    model = problem.model
    revolute = np.array([t == "revolute" for t in model.joint_types])
    rotations = sub.rotations
    mk, rx = _fixed_markers(problem)

    def residual_of(q: FloatArray) -> float:
        p, R = _fk(problem, q)
        if pos_res is not None:
            return position_residual(p, R, sub.points, mk)
        assert rotations is not None
        return orientation_residual(R, rotations, rx)

    base_err = pos_res if pos_res is not None else ori_res
    if base_err is None:
        return []
    unit = "m" if pos_res is not None else "rad"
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
    out: list[Finding] = []
    if pos_res is not None:
        out += _length_findings(sub.points, pos_res, reach, p_tool, R_tool, mk)
    if rotations is not None and ori_res is not None:
        out += _quaternion_findings(R_tool, rotations, ori_res, rx)
    if any(f.severity == "error" for f in out):
        return out
    threshold = (
        max(SUSPICIOUS_RESIDUAL, SUSPICIOUS_FRACTION * reach)
        if pos_res is not None
        else SUSPICIOUS_ANGLE
    )
    if base_err > threshold and 2 <= model.n_joints <= 12:
        out = [f for f in out if f.check != "quaternion_order"]
        out += _swap_findings(problem, sub, base_err, residual_of, unit)
    return out


def _length_findings(
    pts: FloatArray,
    res: float,
    reach: float,
    p_tool: FloatArray,
    R_tool: FloatArray,
    markers: FloatArray | None,
) -> list[Finding]:
    out: list[Finding] = []
    flat = pts.reshape(-1, 3)
    extent = float(np.linalg.norm(flat - flat.mean(axis=0), axis=1).max())
    tried = [
        (position_residual(p_tool, R_tool, pts * scale, markers), scale, msg)
        for scale, msg in (_LENGTH_SCALES if res > SUSPICIOUS_RESIDUAL else ())
    ]
    if tried:
        alt, scale, msg = min(tried)
        if alt * IMPROVEMENT_RATIO <= res:
            hint = _LENGTH_HINT[scale]
            out.append(
                Finding(
                    "length_unit",
                    "error",
                    f"{msg} (registration residual {_fmt_len(res)}; {_fmt_len(alt)} after "
                    f"scaling by {scale:g}): pass length_unit='{hint}' / --length-unit {hint}",
                    res / max(alt, 1e-300),
                    IMPROVEMENT_RATIO,
                )
            )
            return out
    if extent > EXTENT_RATIO * reach or extent < reach / EXTENT_RATIO:
        out.append(
            Finding(
                "length_unit",
                "warning",
                f"the measured points spread over {_fmt_len(extent)} while the robot reaches "
                f"at most {_fmt_len(reach)} (ratio {extent / reach:.3g}): wrong length unit?",
                extent / reach,
                EXTENT_RATIO,
            )
        )
    return out


def _reorder(R: FloatArray, order: tuple[int, int, int, int]) -> FloatArray:
    q = _se3.quat_from_matrix(R)[:, list(order)]
    return _se3.matrix_from_quat(q / np.linalg.norm(q, axis=1, keepdims=True))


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
    problem: CalibrationProblem, sub: Observations, res: float, residual_of: object, unit: str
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
            alt = residual_of(q2)  # type: ignore[operator]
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


def check_data(
    problem: CalibrationProblem,
    data: MeasurementSet,
    *,
    max_samples: int = MAX_SAMPLES,
    stacklevel: int = 2,
) -> DataDiagnosis:
    """Run :func:`diagnose` and act: raise on errors, warn on the rest.

    Args:
        problem: The calibration problem.
        data: The measurements.
        max_samples: Configurations used by the residual checks.
        stacklevel: ``warnings.warn`` stack level (of the caller of this function).

    Returns:
        The diagnosis (when there is no error).

    Raises:
        DatasetError: A finding of severity ``"error"`` (all errors in one message, naming
            the source file when known).
    """
    diag = diagnose(problem, data, max_samples=max_samples)
    where = f"{data.source}: " if data.source else ""
    if diag.errors:
        raise DatasetError(where + "; ".join(f.message for f in diag.errors))
    for f in diag.warnings:
        warnings.warn(where + f.message, DataWarning, stacklevel=stacklevel + 1)
    return diag


__all__ = [
    "DataDiagnosis",
    "Finding",
    "check_data",
    "diagnose",
    "orientation_residual",
    "position_residual",
    "reach_bound",
]

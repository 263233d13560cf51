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
residual is large. Each candidate slip is then undone on the data (points x 1e-3 ... 1e3, joints
x pi/180, quaternion reordered, two joint columns swapped) and registered again; a residual
that drops by :data:`IMPROVEMENT_RATIO` or more names the likely cause. Length units are
also judged by the data's span: a similarity registration (:func:`position_scale`) gives the
ratio of the measured point cloud's size to the one the nominal model predicts over the same
configurations (about 1; 10, 100, 1000 or their inverses after a slip between m, cm and mm,
all six tried). The checks are
vectorised and cheap: at most :data:`MAX_SAMPLES` configurations (evenly spaced), one
forward-kinematics pass per candidate (and joint swaps only when the residual is already
suspicious).
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.analysis._coverage import (
    _count_findings,
    _joint_value_findings,
    _static_joint_findings,
)
from kalibrot_pin.analysis._findings import (
    MAX_SAMPLES,
    MIN_SAMPLES,
    DataDiagnosis,
)
from kalibrot_pin.analysis._pooled import pooled_frame_findings
from kalibrot_pin.analysis._residuals import (
    _fixed_markers,
    _fk,
    orientation_residual,
    position_residual,
    reach_bound,
)
from kalibrot_pin.analysis._rigid import rigid_marker_findings
from kalibrot_pin.analysis._slips import _residual_findings
from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, DataWarning
from kalibrot_pin.problem import CalibrationProblem

FloatArray = NDArray[np.float64]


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
    obs = problem.observations(data, check=False)  # the models' own checks: check_data
    findings = _static_joint_findings(problem, obs) + _count_findings(problem, obs)
    joint_findings, maybe_deg, maybe_rad = _joint_value_findings(problem, obs)
    findings += joint_findings
    findings += rigid_marker_findings(data)  # marker distances of the rigid tool
    sensor = problem.sensor
    if sensor is None:  # fixed points and planes: no registration residual to check
        findings.sort(key=lambda f: {"error": 0, "warning": 1, "rank": 2}[f.severity])
        return DataDiagnosis(tuple(findings), None, None, reach_bound(problem, obs.q), 0)
    rows = obs.samples[problem.measurements.index(sensor)]
    assert rows is not None
    obs = obs.subset(rows)  # the residual checks look at the sensor's rows
    M = obs.n_samples
    idx = np.unique(np.linspace(0, M - 1, min(M, max_samples)).round().astype(np.int64))
    sub = obs.subset(idx)
    reach = reach_bound(problem, sub.q)
    pos_res = ori_res = None
    branches = len(problem.sensors) > 1 and bool(problem.chain_models)
    if (
        not branches  # markers on several branches: no single tool pose to register
        and M >= MIN_SAMPLES
        and np.unique(sub.q, axis=0).shape[0] >= MIN_SAMPLES
    ):
        p_tool, R_tool = _fk(problem, sub.q, sub)
        mk, rx = _fixed_markers(problem)
        if problem.n_markers:
            pos_res = position_residual(p_tool, R_tool, sub.points, mk)
        if sub.rotations is not None:
            ori_res = orientation_residual(R_tool, sub.rotations, rx)
        findings += _residual_findings(
            problem, sub, p_tool, R_tool, pos_res, ori_res, reach, maybe_deg, maybe_rad
        )
        findings += pooled_frame_findings(data, sub.rows, p_tool, R_tool, sub.points, mk, pos_res)
    order = {"error": 0, "warning": 1, "rank": 2}
    findings.sort(key=lambda f: order[f.severity])
    return DataDiagnosis(tuple(findings), pos_res, ori_res, reach, int(idx.size))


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
            the source file when known), checked before the measurement models' own checks
            (a unit slip is named as such, not as an implausible known distance); then
            those checks (:meth:`~kalibrot_pin.problem.MeasurementModel.validate`).
    """
    diag = diagnose(problem, data, max_samples=max_samples)
    where = f"{data.source}: " if data.source else ""
    if diag.errors:
        raise DatasetError(where + "; ".join(f.message for f in diag.errors))
    problem.observations(data)  # then each measurement model's checks of its data
    for f in diag.warnings:
        warnings.warn(where + f.message, DataWarning, stacklevel=stacklevel + 1)
    return diag


__all__ = ["check_data", "diagnose"]

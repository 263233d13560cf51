"""Joint compliance in a problem: the joint values the geometry sees, and their Jacobian.

With a :class:`~kalibrot_pin.problem.blocks.ComplianceBlock` in the layout, every
joint-driven measurement model
(:attr:`~kalibrot_pin.problem.measurements.MeasurementModel.joint_driven`: a sensor, fixed
points, known points, plane contacts) predicts at the deflected joint values::

    theta_i = q_i + c_i tau_i(q)

``tau`` (M, n) is data (:attr:`~kalibrot_pin.problem.state.Observations.torques`): the
torques the joints carry at the measured configurations, from the robot's inertial model at
its *nominal* geometry (a calibration moves joint origins by millimetres, which change the
torques by a fraction of a per cent), or measured. So the prediction's derivative with
respect to ``c_i`` is its derivative with respect to ``q_i`` times ``tau_i``, and the
derivative with respect to ``q_i`` is the model's own Jacobian on the joint offset of joint
``i`` (``theta_i``, ``d_i`` of a prismatic joint): exact, and no model changes.

A joint whose torque does not vary over the data cannot be told from its zero offset: the
identifiability analysis sees two equal columns and holds one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import MutableMapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.problem._protocols import ProblemLike
from kalibrot_pin.problem.measurements import MeasurementModel
from kalibrot_pin.problem.state import DH_BLOCK, CalibrationState, Observations

COMPLIANCE_BLOCK = "compliance"
"""Name of the block of the main chain's joint compliances."""
DEFLECTION_MEMO = 2
"""Deflected observations kept per state (the training and the held-out measurements)."""

MIN_TORQUE_FRACTION = 0.01
"""A joint whose torque varies over the data by less than this fraction of the largest
joint's variation has a compliance that cannot be told from its zero offset: held."""
MIN_DEFLECTION = 1e-5
"""[rad, m] Nor can one whose torque variation, at a soft joint's compliance
(:data:`~kalibrot_pin.problem.blocks.COMPLIANCE_SCALE`), deflects it by less than this."""

IntArray = NDArray[np.int64]


def has_compliance(problem: ProblemLike) -> bool:
    """Whether the problem models joint compliance (its layout has the block)."""
    return COMPLIANCE_BLOCK in problem.layout


def touched_blocks(problem: ProblemLike, model: MeasurementModel) -> tuple[str, ...]:
    """The blocks ``model``'s predictions depend on.

    Its own, and the compliances when it is joint-driven and the problem has them.
    """
    if model.joint_driven and has_compliance(problem):
        return (*model.blocks, COMPLIANCE_BLOCK)
    return model.blocks


def deflected(problem: ProblemLike, state: CalibrationState, obs: Observations) -> Observations:
    """``obs`` with the joint values the geometry sees, ``q + c tau``.

    ``obs`` itself without compliance, without torques or with all compliances zero. The last :data:`DEFLECTION_MEMO` results are kept with the state.
    """
    if not has_compliance(problem) or obs.torques is None:
        return obs
    c = np.asarray(state.values[COMPLIANCE_BLOCK], dtype=float)
    if not np.any(c):
        return obs
    memo: list[tuple[Observations, Observations]] = state._cached("_deflected_memo", list)
    for seen, out in memo:
        if seen is obs:
            return out
    out = dataclasses.replace(obs, q=obs.q + obs.torques * c[None, :])
    memo.insert(0, (obs, out))
    del memo[DEFLECTION_MEMO:]
    return out


def weak_compliances(joint_names: tuple[str, ...], torques: NDArray[np.float64]) -> dict[str, str]:
    """The compliances the torques ``(M, n)`` cannot determine, with the reason.

    A joint whose torque varies by less than :data:`MIN_TORQUE_FRACTION` of the largest
    variation, or deflects by less than :data:`MIN_DEFLECTION` at
    :data:`~kalibrot_pin.problem.blocks.COMPLIANCE_SCALE` (a joint about a vertical axis
    carries no gravity torque at all): its compliance column is (nearly) its zero offset's.
    """
    from kalibrot_pin.problem.blocks import COMPLIANCE_SCALE

    span = np.ptp(torques, axis=0) if torques.shape[0] else np.zeros(torques.shape[1])
    top = float(span.max(initial=0.0))
    weak = [
        (name, float(v))
        for name, v in zip(joint_names, span, strict=True)
        if v < MIN_TORQUE_FRACTION * top or v * COMPLIANCE_SCALE < MIN_DEFLECTION
    ]
    listed = ", ".join(f"{name} {v:.2g} N·m" for name, v in weak)
    reason = (
        f"their joints' torques vary too little over the data ({listed}; the largest joint's "
        f"by {top:.3g} N·m) to tell a compliance from a zero offset"
    )
    out = {f"compliance_{name}": reason for name, _ in weak}
    return out


def offset_rows(problem: ProblemLike) -> IntArray:
    """Rows of the ``dh`` block of the main chain's joint offsets, in joint order (n,)."""
    names = problem.model.parameter_names
    return np.array([names.index(n) for n in problem.model.joint_offset_names], dtype=np.int64)


def add_jacobian(
    problem: ProblemLike,
    model: MeasurementModel,
    obs: Observations,
    idx: IntArray | None,
    jacobians: MutableMapping[str, Any],
) -> None:
    """Add the compliances' Jacobian (n, R, Mc) of a joint-driven model's chunk.

    Its rows are the model's ``dh`` rows of the joint offsets times the chunk's torques;
    zero without torques.
    """
    if not (model.joint_driven and has_compliance(problem)) or DH_BLOCK not in jacobians:
        return
    J = jacobians[DH_BLOCK][offset_rows(problem)]  # (n, R, Mc)
    if obs.torques is None or idx is None:
        jacobians[COMPLIANCE_BLOCK] = np.zeros_like(J)
        return
    tau = obs.torques[idx]  # (Mc, n)
    jacobians[COMPLIANCE_BLOCK] = J * tau.T[:, None, :]


__all__ = [
    "COMPLIANCE_BLOCK",
    "DEFLECTION_MEMO",
    "MIN_DEFLECTION",
    "MIN_TORQUE_FRACTION",
    "add_jacobian",
    "deflected",
    "has_compliance",
    "offset_rows",
    "touched_blocks",
    "weak_compliances",
]

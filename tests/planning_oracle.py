"""An independent computation of what a campaign plan predicts (points and poses).

:mod:`kalibrot_pin.analysis.planning` predicts the calibrated model's mean squared error over
the working volume as ``trace(C · sum_h J_h^T J_h) / H``, ``C`` the inverse of the design's
information matrix (rows weighted by ``1 / noise``) over the identifiable parameters. This
module computes the same from the definition, sharing nothing with the planner but forward
kinematics: the marker's position ``p = R_f (R_tool(q) m + t_tool(q)) + t_f`` and the tracked
frame's rotation ``R_f R_tool(q) R_m`` in the sensor frame, the parameters in a chart of its
own (DH values, the frame's translation and rotation vector, the marker point and rotation
vector), their derivatives by central differences, the rotations' by SciPy's rotation vector.
The trace is invariant under a change of chart, so the two must agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from kalibrot_pin.model import DHModel, forward_kinematics

EPS = 1e-6  # central-difference step [m, rad]
Z = 4.0  # standard errors allowed between a plan's mean over its pool and the oracle's


def working_volume(chain, count: int, seed: int) -> np.ndarray:
    """About ``count`` configurations of the plan's working volume: uniform within the joint
    limits less the default 2 % margin, free of self-collision (the plan's pool, drawn anew)."""
    from kalibrot_pin.analysis import SelfCollision, planning_limits
    from kalibrot_pin.data import random_configurations

    q = random_configurations(planning_limits(chain.model, 0.02), count, seed)
    return q[~SelfCollision(chain).colliding(q)]


@dataclass(frozen=True)
class Predicted:
    """Per held-out configuration, the expected squared model errors.

    Attributes:
        position: ``E ||dp_h||^2`` (H,) [m^2].
        orientation: ``E ||dw_h||^2`` (H,) [rad^2], or None (points).
    """

    position: np.ndarray
    orientation: np.ndarray | None

    def sampling_se(self, values: np.ndarray, pool: int) -> float:
        """Standard error [m^2 or rad^2] between a mean over ``pool`` random configurations
        (the plan's) and this mean over ``values.size`` others: ``std * sqrt(1/pool + 1/H)``."""
        return float(values.std(ddof=1) * np.sqrt(1.0 / pool + 1.0 / values.size))

    def assert_agrees(self, values: np.ndarray, predicted_mse: float, pool: int, what: str):
        """``predicted_mse`` (the plan's mean over its ``pool``) within :data:`Z` sampling
        standard errors of the mean of ``values``."""
        se = self.sampling_se(values, pool)
        z = (predicted_mse - float(values.mean())) / se
        assert abs(z) <= Z, (
            f"{what}: the plan predicts {predicted_mse:.6g}, the independent computation "
            f"{values.mean():.6g} (z = {z:.1f} sampling standard errors of {se:.3g})"
        )


def _predict(model: DHModel, x: dict[str, np.ndarray], q: np.ndarray):
    """Positions (M, 3) and rotations (M, 3, 3) in the sensor frame at the chart point ``x``."""
    T = forward_kinematics(model.with_vector(x["dh"]), q).transforms()
    Rf = Rotation.from_rotvec(x["frame_r"]).as_matrix()
    Rm = Rotation.from_rotvec(x["marker_r"]).as_matrix()
    p = (T[:, :3, :3] @ x["marker"] + T[:, :3, 3]) @ Rf.T + x["frame_t"]
    return p, Rf @ T[:, :3, :3] @ Rm


def _coordinate(model: DHModel, name: str) -> tuple[str, int]:
    """Where parameter ``name`` (the planner's name) is in this module's chart."""
    if name in model.parameter_names:
        return "dh", model.parameter_names.index(name)
    table = {
        "frame_x": ("frame_t", 0), "frame_y": ("frame_t", 1), "frame_z": ("frame_t", 2),
        "frame_rx": ("frame_r", 0), "frame_ry": ("frame_r", 1), "frame_rz": ("frame_r", 2),
        "marker1_x": ("marker", 0), "marker1_y": ("marker", 1), "marker1_z": ("marker", 2),
        "marker_rx": ("marker_r", 0), "marker_ry": ("marker_r", 1), "marker_rz": ("marker_r", 2),
    }  # fmt: skip
    return table[name]


def _jacobians(model: DHModel, marker: np.ndarray, names, q: np.ndarray):
    """Derivatives (M, 3, p) of the position and of the rotation (as a rotation vector)."""
    x0 = {
        "dh": model.vector.astype(float), "frame_t": np.zeros(3), "frame_r": np.zeros(3),
        "marker": np.asarray(marker, dtype=float), "marker_r": np.zeros(3),
    }  # fmt: skip
    p0, R0 = _predict(model, x0, q)
    Jp = np.empty((q.shape[0], 3, len(names)))
    Jr = np.empty((q.shape[0], 3, len(names)))
    for j, name in enumerate(names):
        block, k = _coordinate(model, name)
        out = []
        for sign in (1.0, -1.0):
            x = {b: v.copy() for b, v in x0.items()}
            x[block][k] += sign * EPS
            out.append(_predict(model, x, q))
        (pp, Rp), (pm, Rm) = out
        Jp[:, :, j] = (pp - pm) / (2 * EPS)
        wp = Rotation.from_matrix(np.swapaxes(R0, 1, 2) @ Rp).as_rotvec()
        wm = Rotation.from_matrix(np.swapaxes(R0, 1, 2) @ Rm).as_rotvec()
        Jr[:, :, j] = (wp - wm) / (2 * EPS)
    return Jp, Jr


def predicted_errors(
    model: DHModel,
    design: np.ndarray,
    held_out: np.ndarray,
    identifiable,
    marker,
    noise: float,
    orientation_noise: float | None = None,
) -> Predicted:
    """The expected squared model errors at ``held_out`` (H, n) of a calibration on the
    configurations ``design`` (N, n) estimating the parameters ``identifiable``, positions
    measured with ``noise`` [m] per coordinate (and orientations with ``orientation_noise``
    [rad] per component)."""
    names = list(identifiable)
    Jp, Jr = _jacobians(model, marker, names, design)
    rows = [Jp / noise]
    if orientation_noise is not None:
        rows.append(Jr / orientation_noise)
    A = np.concatenate(rows, axis=1).reshape(-1, len(names))
    C = np.linalg.inv(A.T @ A)
    Hp, Hr = _jacobians(model, marker, names, held_out)
    position = np.einsum("hrj,jk,hrk->h", Hp, C, Hp)
    orientation = np.einsum("hrj,jk,hrk->h", Hr, C, Hr) if orientation_noise else None
    return Predicted(position, orientation)

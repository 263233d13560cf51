"""Rigid registration: the rigid transform between two point sets, the nearest rotation.

Numpy only. Used to start a calibration (the sensor frame from the nominal model's points)
and by the data checks.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.geometry import se3

FloatArray = NDArray[np.float64]


def kabsch(source: FloatArray, target: FloatArray) -> FloatArray:
    """Rigid transform (4, 4) ``T`` minimising ``sum ||T·source_i - target_i||^2`` (Kabsch).

    Args:
        source: Points (P, 3) [m] in the frame being registered (here: model world frame).
        target: The same points (P, 3) [m] measured in the target frame (the sensor frame).

    Returns:
        ``T_target_source`` (4, 4). Degenerate point sets (collinear, identical) give one of
        the minimisers.
    """
    cs = source.mean(axis=0)
    ct = target.mean(axis=0)
    C = (target - ct).T @ (source - cs)
    U, _, Vt = np.linalg.svd(C)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    return se3.transform(R, ct - R @ cs)


def project_rotation(M: FloatArray) -> FloatArray:
    """The rotation (3, 3) nearest to ``M`` in the Frobenius norm (SVD, det +1)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


__all__ = ["kabsch", "project_rotation"]

"""The DH parameters that move a whole robot rigidly, like its base.

Nothing measured in a world the robot is not tied to (free sockets, unknown planes, a sensor
whose frame is estimated) can tell such a change from a move of that world itself: these
parameters are the gauge of such set-ups (:func:`kalibrot_pin.problem.build.gauge`).
"""

from __future__ import annotations

import numpy as np

from kalibrot_pin.model import DHModel, chain_pass

RIGID_SAMPLES = 12
"""Configurations on which :func:`rigid_parameters` compares the twists."""


def _spread(m: int, n: int) -> np.ndarray:
    """``m`` configurations of ``n`` joints spread over [-2, 2) rad.

    A Kronecker sequence on the square roots of the primes: deterministic, no two joints in
    step, no random state.
    """
    primes = [p for p in range(2, 20 * n + 20) if all(p % d for d in range(2, int(p**0.5) + 1))]
    alpha = np.sqrt(np.asarray(primes[:n], dtype=float)) % 1.0
    return -2.0 + 4.0 * ((np.arange(1, m + 1)[:, None] * alpha[None, :]) % 1.0)


def rigid_parameters(model: DHModel) -> tuple[str, ...]:
    """DH parameters whose change moves the whole robot rigidly (like its base).

    A parameter is *rigid* when the twist it induces on the tool (in the world frame, at the
    origin) is the same at every configuration: ``d1`` and ``theta1`` of a standard DH
    chain (they precede or commute with joint 1), all of link 1 in the modified convention.
    """
    q = _spread(RIGID_SAMPLES, model.n_joints)
    cp = chain_pass(model, q, jacobian=True)
    assert cp.jacobian_points is not None and cp.jacobian_angular is not None
    n4 = model.n_params
    w = cp.jacobian_angular[:n4]
    v = cp.jacobian_points[:n4, 0:3] - np.cross(w, cp.position[None], axis=1)
    twist = np.concatenate([v, w], axis=1)  # (4 n, 6, M)
    dev = np.abs(twist - twist[:, :, :1]).max(axis=(1, 2))
    size = np.abs(twist).max(axis=(1, 2))
    names = model.parameter_names
    return tuple(
        names[j] for j in range(n4) if size[j] > 0 and dev[j] <= 1e-9 * max(1.0, float(size[j]))
    )


__all__ = ["RIGID_SAMPLES", "rigid_parameters"]

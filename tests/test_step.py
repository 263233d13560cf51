"""The Jacobi-scaled system and the damped step (kalibrot_pin.solvers._step)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from kalibrot_pin.solvers._step import DEAD_COLUMN, pinv_step, scaled_system


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 9),
    dead=st.integers(0, 8),
    tiny=st.floats(0.0, 1e-14),
    damping=st.floats(1e-9, 10.0),
)
def test_a_column_that_moves_nothing_takes_no_step(seed, n, dead, tiny, damping):
    # J with one column of rounding noise (or exactly zero): the scaled system zeroes that
    # row and column, its step is exactly 0, and the other parameters take the step of the
    # system without it
    rng = np.random.default_rng(seed)
    dead %= n
    J = rng.normal(size=(40, n)) * np.exp(rng.uniform(-3, 3, size=n))
    J[:, dead] = tiny * rng.normal(size=40)
    r = rng.normal(size=40)
    H, g = J.T @ J, J.T @ r
    scales = np.exp(rng.uniform(-2, 2, size=n))
    Hs, gs, d = scaled_system(H, g, scales)
    ds = pinv_step(Hs, gs, damping, gs, gs)
    dx = ds / d
    assert dx[dead] == 0.0
    keep = np.arange(n) != dead
    Hk, gk, dk = scaled_system(H[np.ix_(keep, keep)], g[keep], scales[keep])
    np.testing.assert_allclose(dx[keep], pinv_step(Hk, gk, damping, gk, gk) / dk, rtol=1e-9)
    # the scaled system of the live columns has a unit diagonal
    np.testing.assert_allclose(np.diag(Hs)[keep], 1.0, rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 8), damping=st.floats(1e-9, 1e3))
def test_the_damped_step_solves_the_damped_system(seed, n, damping):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(30, n))
    r = rng.normal(size=30)
    Hs, gs, d = scaled_system(J.T @ J, J.T @ r, np.ones(n))
    ds = pinv_step(Hs, gs, damping, gs, gs)
    np.testing.assert_allclose((Hs + damping * np.eye(n)) @ ds, gs, atol=1e-9 * (1 + abs(gs).max()))
    # more damping, a shorter step (the LM trust region)
    assert np.linalg.norm(pinv_step(Hs, gs, 10 * damping, gs, gs)) <= np.linalg.norm(ds) + 1e-12


def test_the_dead_column_threshold_is_relative():
    # a column 1e-11 below the others, times its plausible range, is dead; 1e-9 is not
    H = np.diag([1.0, 1e-22, 1e-18])
    g = np.array([1.0, 1e-11, 1e-9])
    Hs, gs, d = scaled_system(H, g, np.ones(3))
    assert DEAD_COLUMN == 1e-10
    assert Hs[1, 1] == 0.0 and gs[1] == 0.0 and d[1] == 1.0
    assert Hs[2, 2] == 1.0 and d[2] == 1e-9

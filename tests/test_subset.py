"""The identifiable subset during the iterations (kalibrot_pin.solvers._subset.update_subset).

A crafted two-parameter normal matrix: parameter 0 is estimated, parameter 1 has become
identifiable. With correlation ``rho`` between the two (column-scaled H), adding parameter 1
multiplies parameter 0's standard deviation by ``1 / sqrt(1 - rho^2)``. Parameter 0 is
poorly determined already (its std exceeds ``ROBUST_STD_FRACTION`` of its range): the
hysteresis allowance lets it stay as long as its std at most doubles, i.e. ``rho^2 <= 3/4``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kalibrot_pin.analysis import base_parameters
from kalibrot_pin.solvers._subset import (
    ROBUST_STD_FRACTION,
    UNIDENTIFIED_FRACTION,
    update_subset,
)

RANK_TOL = 1e-6
FCOLS = np.array([0, 1])
SCOLS = np.array([0])


def _update(a: float, c: float, rho: float, scales: np.ndarray, sigma2: float = 1.0):
    b = rho * math.sqrt(a * c)
    H = np.array([[a, b], [b, c]])
    pref = np.ones(2)
    bp_free = base_parameters(H, normal=True, rank_tol=RANK_TOL, preference=pref)
    assert bp_free.rank == 2
    return update_subset(H, FCOLS, SCOLS, bp_free, pref, sigma2, scales, RANK_TOL)


def _scales(a: float, c: float, sigma2: float = 1.0) -> np.ndarray:
    """Parameter 0: its std alone is 10x the robust limit; parameter 1: well determined
    (its std even after the coupling is below 1/100 of the robust limit)."""
    std0, std1 = math.sqrt(sigma2 / a), math.sqrt(sigma2 / c)
    return np.array([std0 / (10 * ROBUST_STD_FRACTION), 1000 * std1 / ROBUST_STD_FRACTION])


def test_a_poorly_determined_member_may_stay_when_its_std_at_most_doubles():
    a, c = 1.0, 1e6
    scales = _scales(a, c)
    # rho^2 = 0.5: std of parameter 0 grows by sqrt(2): the larger subset is taken
    np.testing.assert_array_equal(_update(a, c, math.sqrt(0.5), scales), [0, 1])
    # rho^2 = 0.8: it grows by sqrt(5) > 2: the subset is kept
    np.testing.assert_array_equal(_update(a, c, math.sqrt(0.8), scales), [0])
    # a new member that is not robustly determined is refused whatever the coupling
    weak = np.array([scales[0], 1e-9])
    np.testing.assert_array_equal(_update(a, c, 0.1, weak), [0])


@settings(max_examples=60, deadline=None)
@given(
    log_a=st.floats(-6, 6),
    log_c=st.floats(-6, 6),
    rho2=st.floats(0.0, 0.95).filter(lambda r: abs(r - 0.75) > 0.01),
    sign=st.sampled_from([-1.0, 1.0]),
    sigma2=st.floats(1e-8, 1e2),
)
def test_the_allowance_is_twice_the_current_std(log_a, log_c, rho2, sign, sigma2):
    a, c = 10.0**log_a, 10.0**log_c
    scales = _scales(a, c, sigma2)
    out = _update(a, c, sign * math.sqrt(rho2), scales, sigma2)
    expected = [0, 1] if rho2 < 0.75 else [0]
    np.testing.assert_array_equal(out, expected)


@pytest.mark.parametrize("rho2", [0.0, 0.5, 0.7])
def test_a_well_determined_member_needs_no_allowance(rho2):
    """Both parameters below the robust limit: the larger subset is taken."""
    a, c = 1.0, 1e6
    scales = np.array([1e3, 1e3])
    np.testing.assert_array_equal(_update(a, c, math.sqrt(rho2), scales), [0, 1])


def _update3(H: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Parameters 0 and 1 estimated, parameter 2 has become identifiable (unit variance)."""
    pref = np.ones(3)
    bp_free = base_parameters(H, normal=True, rank_tol=RANK_TOL, preference=pref)
    assert bp_free.rank == 3
    return update_subset(H, np.arange(3), np.array([0, 1]), bp_free, pref, 1.0, scales, RANK_TOL)


@pytest.mark.parametrize(("ratio", "expected"), [(0.4, [0, 1, 2]), (0.6, [0, 2]), (30.0, [0, 2])])
def test_a_member_the_data_do_not_determine_is_held_when_the_rank_increases(ratio, expected):
    """Parameter 1's standard deviation is ``ratio`` times its range (the plane case: a1, d4
    at 9 to 19): above UNIDENTIFIED_FRACTION it is held while parameter 2 joins."""
    H = np.diag([1e4, 1.0, 1e6])
    std = np.sqrt(np.diag(np.linalg.inv(H)))  # the oracle: (H^-1)_jj, unit variance
    scales = np.array([100 * std[0], std[1] / ratio, 1000 * std[2]])
    assert ratio <= UNIDENTIFIED_FRACTION or expected == [0, 2]
    np.testing.assert_array_equal(_update3(H, scales), expected)


def test_a_near_dependent_pair_is_never_exchanged():
    """Parameters 1 and 2 act nearly alike (the Stanford arm's theta3, theta4 once alpha3
    left 0): either alone is determined, together neither is. Parameter 1 has a std far
    above its range together with 2, and 2 would be determined once 1 is held; the larger
    subset is refused (2 judged with 1 in), not swapped for 1."""
    c = 1.0 - 1e-8
    H = np.array([[1e4, 0.0, 0.0], [0.0, 1.0, c], [0.0, c, 1.0]])
    together = np.sqrt(np.diag(np.linalg.inv(H)))
    alone = np.sqrt(1.0 / np.diag(H))
    scales = np.array([100 * together[0], alone[1] * 10, alone[2] * 1000])
    assert together[1] > UNIDENTIFIED_FRACTION * scales[1]  # 1 is not determined with 2
    np.testing.assert_array_equal(_update3(H, scales), [0, 1])


def test_the_least_determined_member_is_held_first():
    """Parameters 1 and 2 are coupled (a1 and a plane's offset): together both have stds
    above their ranges' UNIDENTIFIED_FRACTION, parameter 1 (10 ranges) far more than 2 (1
    range); without 1, parameter 2 is determined (0.01 of its range). Only 1 is held while
    the new parameter 3 joins."""
    rho = math.sqrt(1.0 - 1e-4)
    H = np.eye(4) * [1e4, 1.0, 1.0, 1e6]
    H[1, 2] = H[2, 1] = rho
    together = np.sqrt(np.diag(np.linalg.inv(H)))  # 100 for parameters 1 and 2
    scales = np.array([100 * together[0], together[1] / 10, together[2], 1000 * together[3]])
    assert 1 / scales[2] < UNIDENTIFIED_FRACTION  # parameter 2 alone: std 1 [its unit]
    pref = np.ones(4)
    bp_free = base_parameters(H, normal=True, rank_tol=RANK_TOL, preference=pref)
    assert bp_free.rank == 4
    out = update_subset(H, np.arange(4), np.array([0, 1, 2]), bp_free, pref, 1.0, scales, RANK_TOL)
    np.testing.assert_array_equal(out, [0, 2, 3])

"""Rigid registration (kalibrot_pin.geometry.registration): the reflection case.

The best orthogonal matrix between two point sets can be a reflection (det -1), e.g. when
the target is a mirror image of the source, or when noise dominates a flat point set. Kabsch
must then return the best *proper* rotation, which differs from the SVD's plain ``U Vt``.
The oracle is SciPy's ``Rotation.align_vectors`` (the same minimisation, over SO(3)), and a
brute-force check that no rotation near the answer does better.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from kalibrot_pin.geometry import kabsch, project_rotation, se3

MIRROR = np.diag([1.0, 1.0, -1.0])


def _cost(T: np.ndarray, src: np.ndarray, dst: np.ndarray) -> float:
    return float(np.sum((src @ T[:3, :3].T + T[:3, 3] - dst) ** 2))


def _mirrored_pair(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A 3-D point cloud and its mirror image, moved rigidly: the best orthogonal map is a
    reflection (det -1), so the proper rotation must come from the guarded branch."""
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(20, 3)) * [1.0, 0.6, 0.3]
    T = se3.exp6(rng.normal(size=6))
    dst = (src @ MIRROR) @ T[:3, :3].T + T[:3, 3] + rng.normal(size=(20, 3)) * 1e-3
    return src, dst


def _unguarded_det(src: np.ndarray, dst: np.ndarray) -> float:
    C = (dst - dst.mean(0)).T @ (src - src.mean(0))
    U, _, Vt = np.linalg.svd(C)
    return float(np.linalg.det(U @ Vt))


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_kabsch_reflection_gives_the_best_proper_rotation(seed):
    src, dst = _mirrored_pair(seed)
    assert _unguarded_det(src, dst) < 0  # the reflection branch is the one under test
    T = kabsch(src, dst)
    R = T[:3, :3]
    assert np.linalg.det(R) > 0.999
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    # oracle: SciPy's minimiser over SO(3) of sum ||R (src_i - cs) - (dst_i - ct)||^2
    cs, ct = src.mean(0), dst.mean(0)
    ref, _ = Rotation.align_vectors(dst - ct, src - cs)
    np.testing.assert_allclose(R, ref.as_matrix(), atol=1e-8)
    np.testing.assert_allclose(T[:3, 3], ct - R @ cs, atol=1e-12)
    # brute force: no nearby rotation (nor a random one) does better
    rng = np.random.default_rng(seed)
    best = _cost(T, src, dst)
    for w in np.concatenate([rng.normal(size=(200, 3)) * 1e-2, rng.normal(size=(50, 3))]):
        Rw = se3.exp3(w) @ R
        assert _cost(se3.transform(Rw, ct - Rw @ cs), src, dst) >= best - 1e-12


def test_kabsch_reflection_differs_from_the_plain_svd_answer():
    """The plain ``U Vt`` fits the mirrored set better but is not a rotation; the answer is
    ``U diag(1, 1, -1) Vt``, whose cost exceeds the reflection's by 4 s_3 exactly."""
    src, dst = _mirrored_pair(7)
    cs, ct = src.mean(0), dst.mean(0)
    C = (dst - ct).T @ (src - cs)
    U, s, Vt = np.linalg.svd(C)
    reflection = U @ Vt
    assert np.linalg.det(reflection) < -0.999
    T = kabsch(src, dst)
    np.testing.assert_allclose(T[:3, :3], U @ MIRROR @ Vt, atol=1e-12)
    refl_cost = _cost(se3.transform(reflection, ct - reflection @ cs), src, dst)
    assert _cost(T, src, dst) == pytest.approx(refl_cost + 4 * s[2], rel=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_project_rotation_of_an_improper_matrix(seed):
    """The nearest rotation to a matrix with det < 0 (oracle: align_vectors, which
    maximises ``trace(R^T M)`` over SO(3), i.e. minimises ``||R - M||_F``)."""
    rng = np.random.default_rng(seed)
    M = se3.exp3(rng.normal(size=3)) @ MIRROR + rng.normal(size=(3, 3)) * 0.05
    if np.linalg.det(M) >= 0:
        M = M @ MIRROR
    assert np.linalg.det(M) < 0
    R = project_rotation(M)
    assert np.linalg.det(R) > 0.999
    ref, _ = Rotation.align_vectors(M.T, np.eye(3))
    np.testing.assert_allclose(R, ref.as_matrix(), atol=1e-8)
    for w in rng.normal(size=(100, 3)) * 1e-2:
        assert np.linalg.norm(se3.exp3(w) @ R - M) >= np.linalg.norm(R - M) - 1e-12


# --------------------------------------------------------------------------- pivoted QR
@pytest.mark.parametrize("shape", [(3, 8), (8, 3), (6, 6), (1, 5), (12, 40)])
@pytest.mark.parametrize("seed", range(5))
def test_qr_pivots_is_lapacks_column_order(shape, seed):
    """Same permutation as LAPACK's ``dgeqp3`` (``scipy.linalg.qr(pivoting=True)``, the
    oracle), and ``A[:, piv] = Q R`` with each ``|R_kk|`` the largest remaining column norm."""
    import scipy.linalg

    from kalibrot_pin.geometry import qr_pivots

    rng = np.random.default_rng(seed)
    A = rng.normal(size=shape) * rng.uniform(0.1, 10.0, shape[1])  # distinct column norms
    piv = qr_pivots(A)
    assert piv.dtype == np.int64 and sorted(piv) == list(range(shape[1]))
    _, oracle = scipy.linalg.qr(A, mode="r", pivoting=True)
    np.testing.assert_array_equal(piv, oracle)
    R = np.linalg.qr(A[:, piv], mode="r")
    for k in range(min(shape)):
        remaining = np.linalg.norm(R[k:, k:], axis=0)
        assert abs(R[k, k]) == pytest.approx(remaining.max(), rel=1e-12)


def test_qr_pivots_reveals_a_rank_deficiency():
    """One column a combination of two others: the last ``|R_kk|`` is zero, the others not."""
    from kalibrot_pin.geometry import qr_pivots

    rng = np.random.default_rng(0)
    A = rng.normal(size=(6, 3))
    A = np.column_stack([A, A[:, 0] + A[:, 1]])  # column 3 depends on 0 and 1
    A[:, 3] *= 0.1  # and is the shortest
    piv = qr_pivots(A)
    R = np.linalg.qr(A[:, piv], mode="r")
    assert abs(R[3, 3]) < 1e-12 * abs(R[0, 0])
    assert min(abs(np.diag(R)[:3])) > 0.1

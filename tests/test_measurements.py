import numpy as np
import pytest

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError


def _set(m=20, k=2, rotations=False):
    rng = np.random.default_rng(0)
    R = np.broadcast_to(np.eye(3), (m, 3, 3)) if rotations else None
    return MeasurementSet(rng.normal(size=(m, 3)), ("a", "b", "c"), rng.normal(size=(m, k, 3)), R)


def test_shapes_rows_and_immutability():
    d = _set()
    assert (d.n_samples, d.n_markers, len(d)) == (20, 2, 20)
    np.testing.assert_array_equal(d.rows, np.arange(2, 22))
    with pytest.raises(ValueError):
        d.q[0, 0] = 1.0
    one = MeasurementSet(np.zeros((4, 1)), ("j",), np.zeros((4, 3)))  # (M, 3) -> one marker
    assert one.points.shape == (4, 1, 3)


def test_split_and_kfold_partition_the_rows_deterministically():
    d = _set(m=23)
    train, test = d.split(0.25, rng=3)
    assert len(train) + len(test) == 23 and len(test) == 6
    assert set(train.rows) | set(test.rows) == set(d.rows) and not set(train.rows) & set(test.rows)
    again = d.split(0.25, rng=3)[1]
    np.testing.assert_array_equal(again.rows, test.rows)
    folds = d.kfold(4, rng=1)
    tested = np.concatenate([f[1].rows for f in folds])
    assert sorted(tested.tolist()) == d.rows.tolist()
    for tr, te in folds:
        assert not set(tr.rows) & set(te.rows)


def test_subset_and_reorder_keep_rows_together():
    d = _set(rotations=True)
    s = d.subset(np.array([5, 1]))
    np.testing.assert_array_equal(s.q, d.q[[5, 1]])
    np.testing.assert_array_equal(s.points, d.points[[5, 1]])
    assert s.rotations.shape == (2, 3, 3)
    r = d.reorder_joints(["c", "a", "b"])
    np.testing.assert_array_equal(r.q[:, 0], d.q[:, 2])
    assert r.joint_names == ("c", "a", "b")
    with pytest.raises(DatasetError, match=r"lack joint column\(s\) \['z'\]"):
        d.reorder_joints(["a", "z", "b"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"q": np.zeros(3)}, r"`q` must have shape \(M, n\)"),
        ({"joint_names": ("a",)}, "has 1 names for 3 joint columns"),
        ({"points": np.zeros((5, 2, 3))}, r"`points` must have shape \(20, K, 3\)"),
        ({"rotations": np.zeros((20, 3))}, r"`rotations` must have shape \(20, 3, 3\)"),
        ({"points": np.zeros((20, 0, 3))}, "neither points nor orientations"),
        ({"rows": np.arange(3)}, r"`rows` must have shape \(20,\)"),
    ],
)
def test_malformed_sets_are_rejected(kwargs, match):
    base = {"q": np.zeros((20, 3)), "joint_names": ("a", "b", "c"), "points": np.zeros((20, 1, 3))}
    base.update(kwargs)
    with pytest.raises(DatasetError, match=match):
        MeasurementSet(**base)


def test_non_finite_values_name_the_row():
    q = np.zeros((5, 1))
    q[3, 0] = np.nan
    with pytest.raises(DatasetError, match="`q`, row 5: value is not finite"):
        MeasurementSet(q, ("j",), np.zeros((5, 3)))
    with pytest.raises(DatasetError, match=r"`k` must be in \[2, 20\]"):
        _set().kfold(1)
    with pytest.raises(DatasetError, match="`test_fraction` must be in"):
        _set().split(1.5)

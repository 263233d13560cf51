import dataclasses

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


def test_non_finite_rotations_name_the_row_unless_the_row_is_a_contact():
    R = np.tile(np.eye(3), (4, 1, 1))
    R[2] = np.nan
    with pytest.raises(DatasetError, match="`rotations` in f.csv, row 4: value is not finite"):
        MeasurementSet(np.zeros((4, 1)), ("j",), np.zeros((4, 3)), R, source="f.csv")
    pts = np.zeros((4, 1, 3))
    pts[2] = np.nan
    d = MeasurementSet(np.zeros((4, 1)), ("j",), pts, R, labels={"point": ("", "", "P", "")})
    assert np.isnan(d.rotations[2]).all() and not d.sensor_rows[2] and d.sensor_rows[3]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"labels": [("point", "P")]}, "`labels` must be a mapping column -> labels"),
        ({"labels": {"place": ("",) * 20}}, "unknown label column 'place'"),
        ({"labels": {"sensor": ("s",) * 19}}, r"`labels`\['sensor'\] has 19 entries for 20 rows"),
        ({"parts": [("A.csv",)]}, r"`parts`: expected \(name, row offset\), got \('A.csv',\)"),
        ({"parts": [("A.csv", 0), ("B.csv", 0)]}, "`parts`: row offsets must increase"),
        (
            {"distances": [("A", "B")]},
            r"`distances`: expected \(a, b, distance\), got \('A', 'B'\)",
        ),
        ({"distances": [("marker1", "marker2", "far")]}, r"expected \(a, b, distance\)"),
        (
            {"distances": [("marker1", "marker2", 0.0)]},
            "marker1:marker2 must be a positive distance",
        ),
        (
            {"distances": [("marker1", "P", 0.1)]},
            r"'P' is not a fixed point of the data \(\[\]\) nor a marker",
        ),
    ],
)
def test_malformed_labels_parts_and_distances_are_rejected(kwargs, match):
    base = {"q": np.zeros((20, 3)), "joint_names": ("a", "b", "c"), "points": np.zeros((20, 1, 3))}
    with pytest.raises(DatasetError, match=match):
        MeasurementSet(**base, **kwargs)


def _sourced(source, m=3, k=1, rotations=False, **kwargs):
    rng = np.random.default_rng(len(source))
    R = np.tile(np.eye(3), (m, 1, 1)) if rotations else None
    return MeasurementSet(
        rng.normal(size=(m, 2)), ("a", "b"), rng.normal(size=(m, k, 3)), R, source=source, **kwargs
    )


def test_concatenate_numbers_rows_file_after_file_and_joins_labels():
    a = _sourced("A.csv", labels={"sensor": ("t1", "t1", "t2")})
    b = dataclasses.replace(_sourced("B.csv", m=2), rows=np.array([3, 7]))
    b = b.reorder_joints(["b", "a"])
    ab = MeasurementSet.concatenate([a, b])
    assert ab.source == "A.csv + B.csv" and ab.parts == (("A.csv", 0), ("B.csv", 4))
    assert ab.rows.tolist() == [2, 3, 4, 7, 11] and ab.row_names([3, 11]) == ["A.csv:3", "B.csv:7"]
    np.testing.assert_array_equal(ab.q[3:], b.reorder_joints(["a", "b"]).q)
    assert ab.labels == {"sensor": ("t1", "t1", "t2", "", "")}
    again = MeasurementSet.concatenate([ab, _sourced("C.csv")])
    assert again.parts == (("A.csv", 0), ("B.csv", 4), ("C.csv", 11))


def test_concatenate_with_one_sensor_per_set():
    a, b = _sourced("A.csv"), _sourced("B.csv", m=2)
    ab = MeasurementSet.concatenate([a, b], sensors=["left", "right"])
    assert ab.labels == {"sensor": ("left",) * 3 + ("right",) * 2}
    with pytest.raises(DatasetError, match="1 sensor labels for 2 measurement sets"):
        MeasurementSet.concatenate([a, b], sensors=["left"])
    labelled = _sourced("C.csv", labels={"sensor": ("s",) * 3})
    with pytest.raises(DatasetError, match="C.csv: the rows already have sensor labels"):
        MeasurementSet.concatenate([a, labelled], sensors=["left", "right"])


@pytest.mark.parametrize(
    ("other", "match"),
    [
        (
            lambda: _sourced("B.csv", k=2),
            r"B.csv: 2 markers \(x1,y1,z1 ... x2,y2,z2\) differ from those of A.csv \(1 marker \(x,y,z\)\)",
        ),
        (
            lambda: _sourced("B.csv", rotations=True),
            r"A.csv: no orientation columns .* but B.csv has them",
        ),
        (
            lambda: MeasurementSet(
                np.zeros((2, 2)),
                ("a", "b"),
                np.zeros((2, 0, 3)),
                source="B.csv",
                labels={"point": ("P", "P")},
            ),
            r"B.csv: no marker columns differ from those of A.csv",
        ),
        (
            lambda: MeasurementSet(np.zeros((2, 2)), ("a", "z"), np.zeros((2, 3)), source="B.csv"),
            r"B.csv: joint columns \['a', 'z'\] differ",
        ),
    ],
)
def test_concatenate_refuses_sets_whose_columns_differ(other, match):
    with pytest.raises(DatasetError, match=match):
        MeasurementSet.concatenate([_sourced("A.csv"), other()])
    with pytest.raises(DatasetError, match="nothing to concatenate"):
        MeasurementSet.concatenate([])


def test_subset_keeps_the_distances_between_the_points_left():
    labels = {"point": ("P", "P", "Q", "Q", "")}
    d = MeasurementSet(
        np.zeros((5, 1)),
        ("j",),
        np.where(np.arange(5)[:, None, None] < 4, np.nan, 0.0) * np.ones((5, 1, 3)),
        labels=labels,
        distances=(("P", "Q", 0.5), ("P", "marker1", 0.1)),
    )
    assert d.subset([0, 1, 2, 4]).distances == d.distances
    assert d.subset([0, 4]).distances == (("P", "marker1", 0.1),)
    assert d.subset(np.array([False, False, True, True, True])).distances == ()

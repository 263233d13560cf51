"""Tables (pandas DataFrames and alike) as joint values, points and rotations: read by name.

pandas is not a dependency of the package (the test extra installs it): a table is anything
with ``columns`` (or ``index``) and ``to_numpy()``. The fake tables below run always; the
pandas tests are skipped without pandas.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import configurations, dh_models, ur5_like

from kalibrot_pin.data import MeasurementSet, simulate_measurements
from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.geometry import matrix_from_quat, matrix_from_rpy, quat_from_matrix
from kalibrot_pin.model import (
    DHModel,
    as_configurations,
    forward_kinematics,
    pose_jacobian,
    split_table,
)
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import calibrate


class FakeFrame:
    """The least a DataFrame offers: named columns and ``to_numpy()``."""

    def __init__(self, columns: list[object], values: np.ndarray) -> None:
        self.columns = list(columns)
        self._values = np.asarray(values)

    def to_numpy(self) -> np.ndarray:
        return self._values.copy()

    def __getitem__(self, names: list[str]) -> FakeFrame:
        idx = [self.columns.index(c) for c in names]
        return FakeFrame(names, self._values[:, idx])


class FakeSeries:
    """One row: named by its ``index``."""

    def __init__(self, index: list[object], values: np.ndarray) -> None:
        self.index = list(index)
        self._values = np.asarray(values)

    def to_numpy(self) -> np.ndarray:
        return self._values.copy()


ARM = DHModel([[0, 0, 1.0, 0], [0, 0, 0.5, 0]], "rr")  # joints q1, q2


# --------------------------------------------------------------------------- joint values
def test_joint_table_is_read_by_name() -> None:
    q = np.array([[0.3, 1.2], [-0.4, 0.7]])
    swapped = FakeFrame(["q2", "q1"], q[:, ::-1])
    expected = forward_kinematics(ARM, q)
    got = forward_kinematics(ARM, swapped)
    np.testing.assert_allclose(got.positions, expected.positions, atol=1e-15)
    np.testing.assert_allclose(got.rotations, expected.rotations, atol=1e-15)
    np.testing.assert_allclose(pose_jacobian(ARM, swapped), pose_jacobian(ARM, q), atol=1e-15)
    # other columns are left out; a Series is one configuration
    wide = FakeFrame(["t", "q2", "x", "q1"], np.column_stack([[0, 1], q[:, 1], [5, 5], q[:, 0]]))
    np.testing.assert_array_equal(as_configurations(ARM, wide), q)
    row = FakeSeries(["q2", "q1"], q[0, ::-1])
    np.testing.assert_array_equal(as_configurations(ARM, row), q[:1])
    # every function that takes joint values goes through as_configurations
    np.testing.assert_array_equal(
        simulate_measurements(ARM, swapped).points, simulate_measurements(ARM, q).points
    )


def test_joint_table_with_other_names_is_refused() -> None:
    q = np.array([[0.3, 1.2]])
    with pytest.raises(DatasetError) as err:
        forward_kinematics(ARM, FakeFrame(["a", "b"], q))
    msg = str(err.value)
    assert "['a', 'b']" in msg and "lack ['q1', 'q2']" in msg and "to_numpy()" in msg
    with pytest.raises(DatasetError, match=r"name \['q1'\] twice"):
        as_configurations(ARM, FakeFrame(["q1", "q2", "q1"], np.zeros((1, 3))))
    with pytest.raises(DatasetError, match=r"`q_urdf`: the table's columns"):
        as_configurations(ARM, FakeSeries(["q1", "x"], q[0]), name="q_urdf")


def test_table_with_default_labels_is_positional() -> None:
    q = np.array([[0.3, 1.2]])
    values, names = split_table(FakeFrame([0, 1], q))  # type: ignore[misc]
    assert names is None
    np.testing.assert_array_equal(as_configurations(ARM, FakeFrame([0, 1], q)), q)
    assert split_table(q) is None and split_table([0.3, 1.2]) is None  # lists have .index()
    assert split_table(FakeFrame([1, 0], q))[1] == ["1", "0"]  # type: ignore[index]


@settings(max_examples=40, deadline=None)
@given(model=dh_models(min_joints=2, max_joints=6), seed=st.integers(0, 2**31 - 1))
def test_any_column_order_gives_the_same_poses(model: DHModel, seed: int) -> None:
    """Property: a table of joint values in any column order gives the array's poses."""
    q = configurations(model, 5, seed)
    perm = np.random.default_rng(seed).permutation(model.n_joints)
    table = FakeFrame([model.joint_names[j] for j in perm], q[:, perm])
    np.testing.assert_allclose(
        forward_kinematics(model, table).positions, forward_kinematics(model, q).positions
    )


def test_reference_quaternion_table_is_read_by_name() -> None:
    q = np.array([[0.3, 1.2], [-0.4, 0.7]])
    ref = quat_from_matrix(forward_kinematics(ARM, q).rotations)  # x, y, z, w
    w_first = FakeFrame(["qw", "qx", "qy", "qz"], ref[:, [3, 0, 1, 2]])
    np.testing.assert_allclose(
        pose_jacobian(ARM, q, orientation="quaternion", reference=w_first),
        pose_jacobian(ARM, q, orientation="quaternion", reference=ref),
    )
    with pytest.raises(ProblemError, match=r"lack \['qw'\]"):
        pose_jacobian(
            ARM, q, orientation="quaternion", reference=FakeFrame(["qx", "qy", "qz", "w"], ref)
        )


# --------------------------------------------------------------------------- measurement sets
def test_measurement_set_tables_are_read_by_name() -> None:
    rng = np.random.default_rng(1)
    q = rng.uniform(-1, 1, (4, 2))
    pts = rng.normal(size=(4, 2, 3))
    R = matrix_from_rpy(rng.uniform(-1, 1, (4, 3)))
    qu = quat_from_matrix(R)
    flat = pts.reshape(4, 6)
    names = ["x1", "y1", "z1", "x2", "y2", "z2"]
    order = [5, 0, 4, 1, 3, 2]
    data = MeasurementSet(
        FakeFrame(["q2", "q1"], q[:, ::-1]),
        ("q1", "q2"),
        FakeFrame([names[j] for j in order], flat[:, order]),
        rotations=FakeFrame(["qw", "qz", "qy", "qx"], qu[:, [3, 2, 1, 0]]),
    )
    np.testing.assert_array_equal(data.q, q)
    np.testing.assert_array_equal(data.points, pts)
    np.testing.assert_allclose(data.rotations, R, atol=1e-12)
    one = MeasurementSet(q, ("q1", "q2"), FakeFrame(["z", "y", "x"], pts[:, 0, ::-1]))
    np.testing.assert_array_equal(one.points[:, 0], pts[:, 0])
    rpy = FakeFrame(["phiz", "phix", "phiy"], np.column_stack([[0.3] * 4, [0.1] * 4, [0.2] * 4]))
    with_rpy = MeasurementSet(q, ("q1", "q2"), pts, rotations=rpy)
    np.testing.assert_allclose(with_rpy.rotations[0], matrix_from_rpy(np.array([0.1, 0.2, 0.3])))
    np.testing.assert_allclose(matrix_from_quat(qu), R, atol=1e-12)


@pytest.mark.parametrize(
    ("kind", "columns", "fragment"),
    [
        ("q", ["a", "q2"], "`q`: the table's columns ['a', 'q2'] lack ['q1']"),
        ("points", ["px", "py", "pz"], "name no point; expected x, y, z"),
        ("points", ["x1", "y1", "z1", "x3", "y3", "z3"], "numbered [1, 3]"),
        ("points", ["x", "y", "z", "x1", "y1", "z1"], "mix x, y, z with numbered markers"),
        ("points", ["x1", "y1", "z1", "x2", "y2", "w2"], "no column z2"),
        ("rotations", ["a", "b", "c", "d"], "expected quaternion columns qx, qy, qz, qw"),
        ("rotations", ["qx", "qy", "qz", "qw", "phix", "phiy", "phiz"], "expected quaternion"),
    ],
)
def test_measurement_set_tables_with_other_names_are_refused(
    kind: str, columns: list[str], fragment: str
) -> None:
    q = np.zeros((3, 2))
    pts = np.zeros((3, 3))
    args = {"q": q, "points": pts, "rotations": None}
    values = np.tile([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0][: len(columns)], (3, 1))
    if kind == "points":
        values = np.ones((3, len(columns)))
    if kind == "q":
        values = q
    args[kind] = FakeFrame(columns, values)
    with pytest.raises(DatasetError) as err:
        MeasurementSet(args["q"], ("q1", "q2"), args["points"], rotations=args["rotations"])
    assert fragment in str(err.value), str(err.value)


def test_quaternion_table_must_be_unit() -> None:
    bad = FakeFrame(["qx", "qy", "qz", "qw"], np.array([[0.0, 0.0, 0.0, 2.0]]))
    with pytest.raises(DatasetError, match="table row 0: quaternion norm 2"):
        MeasurementSet(np.zeros((1, 2)), ("q1", "q2"), np.zeros((1, 3)), rotations=bad)


# --------------------------------------------------------------------------- real pandas
def test_pandas_forward_kinematics_uses_the_names() -> None:
    pd = pytest.importorskip("pandas")
    df = pd.DataFrame([[0.3, 1.2], [-0.4, 0.7]], columns=["q1", "q2"])
    expected = forward_kinematics(ARM, df.to_numpy()).positions
    np.testing.assert_allclose(forward_kinematics(ARM, df[["q2", "q1"]]).positions, expected)
    np.testing.assert_allclose(forward_kinematics(ARM, df.iloc[1]).positions, expected[1:])
    positional = pd.DataFrame(df.to_numpy())  # columns 0, 1: positional
    np.testing.assert_allclose(forward_kinematics(ARM, positional).positions, expected)
    with pytest.raises(DatasetError, match="lack"):
        forward_kinematics(ARM, df.rename(columns={"q1": "j1"}))


def test_pandas_measurement_set_with_zyx_columns_calibrates() -> None:
    """Issue 12 item 5: points columns [z, y, x] gave 1.08 m RMS with success=True."""
    pd = pytest.importorskip("pandas")
    model = ur5_like()
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (60, model.n_joints))
    true = simulate_measurements(model, q, noise_position=5e-5, rng=rng)
    qdf = pd.DataFrame(true.q, columns=list(model.joint_names))
    pdf = pd.DataFrame(true.points[:, 0], columns=["x", "y", "z"])
    data = MeasurementSet(
        qdf[list(model.joint_names)[::-1]], model.joint_names, pdf[["z", "y", "x"]]
    )
    np.testing.assert_array_equal(data.points, true.points)
    np.testing.assert_array_equal(data.q, true.q)
    res = calibrate(
        model,
        data,
        problem=ProblemOptions(estimate=["frame_x", "frame_y", "frame_z"], markers=None),
    )
    assert res.success and res.train_errors.position_rms < 2e-4
    np.testing.assert_allclose(res.predict(qdf[list(model.joint_names)[::-1]]), res.predict(q))
    with pytest.raises(DatasetError, match="name no point"):
        MeasurementSet(qdf, model.joint_names, pdf.rename(columns=str.upper))

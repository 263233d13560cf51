"""Identifiability: rank counts of serial robots, base parameters, K, observability."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import sensor_problem

from kalibrot_pin.analysis import (
    base_parameters,
    identification_matrix,
    observability_indices,
    parameter_std,
)
from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import ProblemError, RankDeficientWarning
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel
from kalibrot_pin.problem import ProblemOptions


def _rank(seed: int, full_pose: bool, convention: str) -> tuple[int, int, int]:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 7))
    types = "".join(rng.choice(["r", "p"], size=n, p=[0.7, 0.3]))
    model = DHModel(
        rng.uniform(-0.5, 0.5, size=(n, 4)) * [1, 3, 1, 3], types, convention=convention
    )
    q = rng.uniform(-2, 2, size=(80, n))
    R = np.stack([se3.exp3(v) for v in rng.normal(size=(80, 3))]) if full_pose else None
    data = MeasurementSet(q, model.joint_names, rng.normal(size=(80, 1, 3)), R)
    problem = sensor_problem(
        model, 1, "log" if full_pose else "none", ProblemOptions(measurement_frame="identity")
    )
    est = problem.estimate.copy()
    est |= problem.layout.mask(roles=["sensor"])
    obs = problem.observations(data)
    state = problem.initial_state(obs)
    cols = np.flatnonzero(est)
    ne = problem.normal_equations(state, obs, cols)
    bp = base_parameters(ne.H, [problem.parameter_names[j] for j in cols], normal=True)
    R_count = types.count("r")
    return bp.rank, R_count, n - R_count


@pytest.mark.parametrize("convention", ["standard", "modified"])
@pytest.mark.parametrize("seed", range(6))
def test_identifiable_count_of_serial_robots(seed, convention):
    rank, R, P = _rank(seed, True, convention)
    assert rank == 4 * R + 2 * P + 6
    rank, R, P = _rank(seed, False, convention)
    assert rank == 4 * R + 2 * P + 3


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 4))
def test_identification_matrix_keeps_predictions(seed, deficiency):
    rng = np.random.default_rng(seed)
    N = 8
    B = rng.normal(size=(50, N - deficiency))
    J = B @ rng.normal(size=(N - deficiency, N)) * rng.uniform(0.1, 10, size=N)
    bp = base_parameters(J)
    assert bp.rank == N - deficiency
    assert bp.independent.sum() == bp.rank
    # J dx = J K dx for every dx: the base parameters carry all that the data can see
    np.testing.assert_allclose(J @ (np.eye(N) - bp.K), 0.0, atol=1e-8 * np.abs(J).max())
    assert np.all(bp.K[~bp.independent] == 0.0)
    np.testing.assert_allclose(J @ bp.null_space, 0.0, atol=1e-8 * np.abs(J).max())
    # the independent columns have full rank
    assert np.linalg.matrix_rank(J[:, bp.independent]) == bp.rank
    np.testing.assert_allclose(identification_matrix(J.T @ J, normal=True), bp.K, atol=1e-6)


def test_base_parameters_of_a_known_combination():
    J = np.array([[1.0, 2.0, 0.0], [0.5, 1.0, 1.0], [0.0, 0.0, 3.0]])  # col 1 = 2 col 0
    bp = base_parameters(J, ["a", "b", "c"], normal=False)
    assert bp.rank == 2
    assert bp.dependent_names == ("b",)
    assert bp.expressions[0] == "a + 2 b"
    assert list(bp.identifiable) == [False, False, True]
    # preference keeps b instead of a
    bp2 = base_parameters(J, ["a", "b", "c"], normal=False, preference=[1.0, 10.0, 1.0])
    assert bp2.dependent_names == ("a",)
    assert bp2.expressions[0] == "b + 0.5 a"
    zero = base_parameters(np.array([[1.0, 0.0]]), ["x", "y"], normal=False)
    assert zero.rank == 1 and zero.dependent_names == ("y",) and zero.expressions == ("x",)


def test_observability_indices_match_the_svd():
    rng = np.random.default_rng(1)
    J = rng.normal(size=(200, 6)) * [1, 2, 3, 4, 5, 60]
    s = np.linalg.svd(J, compute_uv=False)
    for o in (
        observability_indices(J),
        observability_indices(J.T @ J),
        observability_indices(J.reshape(50, 4, 6)),
    ):
        assert o.log_o1 == pytest.approx(np.sum(np.log(s)))
        assert o.o2 == pytest.approx(s[0] / s[-1])
        assert o.o3 == pytest.approx(s[-1])
        assert o.o4 == pytest.approx(s[-1] ** 2 / s[0])
    big = observability_indices(np.eye(400) * 1e3, normal=False)
    assert np.isfinite(big.log_o1) and big.log_o1 == pytest.approx(400 * np.log(1e3))
    deficient = observability_indices(np.array([[1.0, 1.0], [2.0, 2.0]]), normal=False)
    assert deficient.log_o1 == -np.inf and deficient.o2 == np.inf
    assert deficient.to_dict()["o2"] is None


def test_parameter_std_is_the_covariance_diagonal():
    rng = np.random.default_rng(2)
    J = rng.normal(size=(100, 3)) * [1, 10, 0.1]
    std, cov = parameter_std(J.T @ J, 4.0)
    np.testing.assert_allclose(cov, 4.0 * np.linalg.inv(J.T @ J), rtol=1e-10)
    np.testing.assert_allclose(std, np.sqrt(np.diag(cov)))


def test_bad_input_is_rejected():
    with pytest.raises(ProblemError, match="2 names given for 3"):
        base_parameters(np.eye(3), ["a", "b"])
    with pytest.raises(ProblemError, match="non-finite"):
        observability_indices(np.array([[np.nan, 1.0]]))
    with pytest.raises(ProblemError, match="preference"):
        base_parameters(np.eye(2), preference=[1.0, -1.0])


def test_an_imposed_rank_drops_the_weakest_direction():
    # c is almost b (a 1e-3 difference): full rank by the threshold, rank 2 when imposed
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(2, 300))
    c = b + 1e-3 * rng.normal(size=300)
    J = np.stack([a, b, c], axis=1)
    free = base_parameters(J, ["a", "b", "c"], normal=False)
    assert free.rank == 3 and not free.dependent_names
    forced = base_parameters(J, ["a", "b", "c"], normal=False, rank=2)
    assert forced.rank == 2 and forced.dependent_names == ("c",)
    assert forced.expressions[1].startswith("b + 1")  # b stands for b + c
    kept_c = base_parameters(J, ["a", "b", "c"], normal=False, rank=2, preference=[1, 1, 1e6])
    assert kept_c.dependent_names == ("b",)
    assert base_parameters(J, normal=False, rank=0).rank == 0
    for bad in (-1, 4, 1.5, True):
        with pytest.raises(ProblemError, match="`rank` must be an integer in"):
            base_parameters(J, normal=False, rank=bad)


def test_expressions_and_k_display_leave_out_the_fitted_geometrys_cross_terms():
    # the Stanford arm of the paper at an estimate 0.007 off the true geometry (the size of
    # a fit to Kalibrot's noisy file): its exact combinations a2 + a3, d3 + d4 and
    # theta3 + theta4 come with cross-terms like "d2 + 0.00886 a3 - 0.00436 theta4", which
    # vanish at the true geometry; they stay in K, not in the expressions or in K_display
    from kalibrot_pin.data.paper import paper_stanford
    from kalibrot_pin.model import pose_jacobian

    pc = paper_stanford()
    rng = np.random.default_rng(0)
    model = pc.true.with_vector(pc.true.vector + rng.normal(0.0, 0.007, 24))
    J = pose_jacobian(model, pc.configurations(), orientation="quaternion", base_tool=False)
    names = model.parameter_names
    bp = base_parameters(J, names, rank=21)
    combos = [e for e in bp.expressions if " " in e]
    pairs = [(e.split()[0], e.split()[3]) for e in combos]
    assert len(combos) == 3 and all(len(e.split()) == 4 for e in combos), combos
    assert pairs == [("a2", "a3"), ("d3", "d4"), ("theta3", "theta4")]
    dep = ~bp.independent
    coupled = {(names.index(a), names.index(b)) for a, b in pairs}
    K_cross = bp.K[:, dep].copy()
    for j, c in coupled:
        K_cross[j, list(np.flatnonzero(dep)).index(c)] = 0.0
    # the raw K keeps 1e-5 .. 1e-2 cross-terms; K_display only the combinations
    assert 1e-3 < np.abs(K_cross).max() < 0.05
    shown = np.argwhere(bp.K_display[:, dep] != 0)
    assert {(int(j), int(np.flatnonzero(dep)[c])) for j, c in shown} == coupled
    np.testing.assert_array_equal(bp.K_display[:, bp.independent], bp.K[:, bp.independent])
    # display_tol=0 shows every term; the true geometry has none
    every = base_parameters(J, names, rank=21, display_tol=0.0)
    assert "d2 + 0.00885803 a3 + 0.000289277 d4 - 0.00436385 theta4" in every.expressions
    np.testing.assert_allclose(every.K_display, every.K, rtol=0, atol=1e-9)  # all but 1e-9
    Jt = pose_jacobian(pc.true, pc.configurations(), orientation="quaternion", base_tool=False)
    true_bp = base_parameters(Jt, names, rank=21, display_tol=0.0)
    assert [e for e in true_bp.expressions if " " in e] == [
        "a2 + 1 a3",
        "d3 + 1 d4",
        "theta3 + 1 theta4",
    ]
    with pytest.raises(ProblemError, match="display_tol"):
        base_parameters(J, names, rank=21, display_tol=1.0)


def test_parameters_frozen_by_equal_bounds_are_not_reported_unidentifiable():
    import warnings

    from kalibrot_pin.data import simulate_measurements
    from kalibrot_pin.solvers import calibrate

    arm = DHModel([[0.1, 0.0, 0.5, np.pi / 2], [0.0, 0.2, 0.4, 0.0], [0.0, 0.0, 0.3, 0.0]], "rrr")
    q = np.random.default_rng(0).uniform(-2, 2, (60, 3))
    data = simulate_measurements(arm, q, noise_position=1e-4, rng=1)
    start = arm.with_vector(arm.vector + 0.01)
    # d2 and d3 move the tip together (parallel axes 2 and 3): one of them is held; a2 is
    # frozen by its bounds (min = max, as Kalibrot's DH_param_lims allow)
    kw = ProblemOptions(
        estimate=["theta1", "a1", "d2", "theta2", "a2", "d3", "theta3", "a3"],
        bounds={"a2": (0.41, 0.41)},
        measurement_frame="identity",
        markers=None,
        orientation="none",
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = calibrate(start, data, solver="qp", problem=kw)
    assert res.unidentifiable_names == ("d3",)
    assert res.frozen_names == ("a2",)
    assert res.model.vector[arm.parameter_names.index("a2")] == 0.41
    lines = res.summary().splitlines()
    assert "  held (not identifiable): d3" in lines
    assert "  frozen by their bounds (lower = upper): a2" in lines
    assert any(ln.startswith("  a2 ") and ln.endswith("(frozen)") for ln in lines)
    assert res.to_dict()["frozen"] == ["a2"] and res.to_dict()["unidentifiable"] == ["d3"]
    held = [str(w.message) for w in caught if issubclass(w.category, RankDeficientWarning)]
    assert held and all("a2" not in m for m in held)
    # pinv ignores bounds: it estimates a2, which is then not frozen
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        free = calibrate(start, data, solver="pinv", problem=kw)
    assert free.frozen_names == () and "a2" in free.estimated_names

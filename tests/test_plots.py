"""Tests of the matplotlib figures: content (markers, bars, cells, ticks, scales), files."""

from __future__ import annotations

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from kalibrot_pin.exceptions import DatasetError, OutputError  # noqa: E402
from kalibrot_pin.model import DHModel, forward_kinematics  # noqa: E402
from kalibrot_pin.plots import (  # noqa: E402
    parameter_group,
    plot_configuration_errors,
    plot_convergence,
    plot_identification_matrix,
    plot_observability,
    plot_parameter_changes,
    plot_parameter_errors,
    plot_parameters,
    plot_residuals,
    plot_robot,
    plot_singular_values,
    save_figure,
)

NAMES = ["d1", "theta1", "a1", "alpha1", "d2", "theta2", "a2", "alpha2"]


def _lines(ax, gid):
    return [ln for ln in ax.get_lines() if ln.get_gid() == gid]


def _ticklabels(ax, axis="x"):
    ticks = ax.get_xticklabels() if axis == "x" else ax.get_yticklabels()
    return [t.get_text() for t in ticks]


@pytest.fixture
def values():
    rng = np.random.default_rng(0)
    initial = rng.normal(0.0, 0.5, len(NAMES))
    final = initial + rng.normal(0.0, 0.02, len(NAMES))
    return initial, final


def test_parameters_one_marker_each_and_names_as_ticks(values):
    initial, final = values
    ax = plot_parameters(NAMES, initial, final)
    (ini,) = _lines(ax, "initial")
    (fin,) = _lines(ax, "final")
    np.testing.assert_allclose(ini.get_ydata(), initial)
    np.testing.assert_allclose(fin.get_ydata(), final)
    assert len(fin.get_xdata()) == len(NAMES)
    assert _ticklabels(ax) == NAMES
    assert not [c for c in ax.collections if c.get_gid() == "bounds"]  # no bounds given
    assert not _lines(ax, "true")
    # grouped by joint: one separator between joint 1 and joint 2
    assert len(_lines(ax, "joint-separator")) == 1
    texts = [t.get_text() for t in ax.texts]
    assert texts == ["joint 1", "joint 2"]


def test_parameters_bounds_drawn_only_where_given(values):
    initial, final = values
    lower = initial - 0.1
    upper = initial + 0.1
    lower[2] = -np.inf
    upper[2] = np.inf  # a1 unbounded: no segment
    ax = plot_parameters(NAMES, initial, final, true=initial, lower=lower, upper=upper)
    (bounds,) = [c for c in ax.collections if c.get_gid() == "bounds"]
    segs = bounds.get_segments()
    assert len(segs) == len(NAMES) - 1
    xs = sorted(float(s[0][0]) for s in segs)
    assert 2.0 not in xs
    seg0 = next(s for s in segs if s[0][0] == 0.0)
    np.testing.assert_allclose(sorted([seg0[0][1], seg0[1][1]]), [lower[0], upper[0]])
    (true,) = _lines(ax, "true")
    np.testing.assert_allclose(true.get_ydata(), initial)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "bounds" in labels


def test_parameters_relative_shifts_every_series(values):
    initial, final = values
    ax = plot_parameters(NAMES, initial, final, lower=initial - 0.1, relative=True)
    np.testing.assert_allclose(_lines(ax, "initial")[0].get_ydata(), 0.0)
    np.testing.assert_allclose(_lines(ax, "final")[0].get_ydata(), final - initial)
    np.testing.assert_allclose(_lines(ax, "lower-caps")[0].get_ydata(), -0.1)
    assert "change" in ax.get_ylabel()


def test_parameters_shape_mismatch_is_reported(values):
    initial, final = values
    with pytest.raises(DatasetError, match="`final` has 7 values but there are 8"):
        plot_parameters(NAMES, initial, final[:7])


def test_parameter_errors_bars(values):
    initial, final = values
    true = initial + 0.05
    ax = plot_parameter_errors(NAMES, final, true)
    assert len(ax.patches) == len(NAMES)
    np.testing.assert_allclose([p.get_height() for p in ax.patches], final - true)
    ax2 = plot_parameter_errors(NAMES, final, true, initial=initial)
    assert len(ax2.patches) == 2 * len(NAMES)
    assert _ticklabels(ax2) == NAMES


def test_identification_matrix_cells_and_names():
    K = np.zeros((4, 4))
    K[0, 0] = 1.0
    K[1, 1] = 0.5
    K[1, 3] = -0.5
    K[2, 2] = 1e-12  # below tol: white
    names = NAMES[:4]
    ax = plot_identification_matrix(K, names)
    (img,) = ax.get_images()
    mask = np.asarray(img.get_array())
    np.testing.assert_array_equal(mask, (np.abs(K) > 1e-8).astype(float))
    assert mask.sum() == 3
    assert _ticklabels(ax, "x") == names and _ticklabels(ax, "y") == names
    # black where non-zero: the colormap maps 1 to black
    assert img.cmap(img.norm(1.0))[:3] == pytest.approx((0.0, 0.0, 0.0))


def test_identification_matrix_rectangular_and_errors():
    K = np.ones((2, 3))
    ax = plot_identification_matrix(K, ["a", "b", "c"])
    assert _ticklabels(ax, "y") == ["1", "2"]
    with pytest.raises(DatasetError, match="3 columns but there are 2 names"):
        plot_identification_matrix(K, ["a", "b"])
    with pytest.raises(DatasetError, match="2-D"):
        plot_identification_matrix(np.ones(3), ["a", "b", "c"])


def test_convergence_log_scale_one_line_per_solver():
    hist = {"pinv": [10.0, 1.0, 0.1, 0.01], "qp": [10.0, 2.0, 0.5], "lm": [10.0, 0.0, 1e-3]}
    ax = plot_convergence(hist)
    assert ax.get_yscale() == "log"
    lines = ax.get_lines()
    assert [ln.get_label() for ln in lines] == ["pinv", "qp", "lm"]
    assert len(lines[0].get_xdata()) == 4 and len(lines[1].get_xdata()) == 3
    assert np.isnan(lines[2].get_ydata()[1])  # a zero cost is not drawn on a log axis
    single = plot_convergence([3.0, 2.0, 1.0])
    assert len(single.get_lines()) == 1
    with pytest.raises(DatasetError, match="empty"):
        plot_convergence({})


def test_observability_layouts_agree():
    per_iter = [{"O1": 1.0, "O2": 0.1}, {"O1": 2.0, "O2": 0.2}, {"O1": 3.0, "O2": 0.3}]
    ax = plot_observability(per_iter)
    ax2 = plot_observability({"O1": [1.0, 2.0, 3.0], "O2": [0.1, 0.2, 0.3]})
    for a, b in zip(ax.get_lines(), ax2.get_lines(), strict=True):
        assert a.get_label() == b.get_label()
        np.testing.assert_allclose(a.get_ydata(), b.get_ydata())
    assert ax.get_yscale() == "log"
    assert plot_observability([1.0, 2.0], log=False).get_yscale() == "linear"


def test_residuals_histograms_per_component_unit():
    rng = np.random.default_rng(1)
    before = rng.normal(0.0, 2e-3, (50, 4))
    after = rng.normal(0.0, 2e-4, (40, 4))
    units = [(1e3, "mm")] * 3 + [(180 / np.pi, "deg")]
    fig = plot_residuals(before, after, ["x", "y", "z", "rx"], units=units, bins=10)
    axes = fig.get_axes()
    assert len(axes) == 4  # one panel per component, no norm mixing metres and radians
    assert [ax.get_xlabel() for ax in axes] == ["x [mm]", "y [mm]", "z [mm]", "rx [deg]"]
    for k, ax in enumerate(axes):
        (hb,) = [p for p in ax.patches if p.get_gid() == "before"]
        (ha,) = [p for p in ax.patches if p.get_gid() == "after"]
        assert hb.get_data().values.sum() == 50 and ha.get_data().values.sum() == 40
        f = units[k][0]
        edges = hb.get_data().edges
        assert edges[0] <= f * min(before[:, k].min(), after[:, k].min()) + 1e-12
    held = rng.normal(0.0, 3e-4, (20, 4))
    fig = plot_residuals(before, after, ["x", "y", "z", "rx"], units=units, held_out=held)
    for k, ax in enumerate(fig.get_axes()):
        (hh,) = [p for p in ax.patches if p.get_gid() == "held-out"]
        assert hh.get_data().values.sum() == pytest.approx(40)  # scaled to the count of after
        assert hh.get_data().edges[-1] >= units[k][0] * held[:, k].max() - 1e-12
    fig = plot_residuals(before[:, :3], after[:, :3], ["x", "y", "z"], scale=1e3, unit="mm")
    assert fig.get_axes()[0].get_xlabel() == "x [mm]"
    with pytest.raises(DatasetError, match="3 component names"):
        plot_residuals(before[:, :2], after, ["x", "y", "z"])
    with pytest.raises(DatasetError, match="`units` has 1 entries for 4 components"):
        plot_residuals(before, after, ["x", "y", "z", "rx"], units=units[:1])


def test_convergence_and_observability_ticks_are_integers():
    ax = plot_convergence([10.0, 1.0, 0.1])
    ax.figure.canvas.draw()
    ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
    assert ticks and all(float(t).is_integer() for t in ticks)
    ax = plot_observability({"O1": [1.0, 2.0, 3.0]})
    ax.figure.canvas.draw()
    assert all(float(t).is_integer() for t in ax.get_xticks())


@pytest.mark.parametrize("dof", [1, 2, 3, 6, 30, 150])
def test_the_95_percent_line_is_the_chi2_quantile_of_scipy(dof):
    """RMS of ``K = dof / 3`` points (or ``dof`` coordinates): ``sigma sqrt(chi2_dof(0.95) / K)``."""
    stats = pytest.importorskip("scipy.stats")
    sigma, k = 2e-5, (dof // 3 if dof % 3 == 0 else dof)
    ax = plot_configuration_errors(np.full(5, sigma), sigma, dof=dof)
    (q95,) = _lines(ax, "noise-95")
    expected = np.sqrt(stats.chi2.ppf(0.95, dof) / k) * sigma * 1e3
    assert q95.get_ydata()[0] == pytest.approx(expected, rel=1e-9)


def test_configuration_errors_refuse_a_dof_below_one():
    with pytest.raises(DatasetError, match="needs dof >= 1, got dof=0"):
        plot_configuration_errors([1e-4, 2e-4], 1e-5, dof=0)


def test_configuration_errors_against_the_noise_lines():
    rng = np.random.default_rng(2)
    sigma = 5e-5
    errors = np.linalg.norm(rng.normal(0.0, sigma, (400, 3)), axis=1)
    errors[:3] = 10 * sigma  # three bad rows
    ax = plot_configuration_errors(errors, sigma)
    (rms,) = _lines(ax, "noise-rms")
    (q95,) = _lines(ax, "noise-95")
    assert rms.get_ydata()[0] == pytest.approx(np.sqrt(3) * sigma * 1e3)
    assert q95.get_ydata()[0] == pytest.approx(np.sqrt(7.814727903251) * sigma * 1e3)
    (above,) = _lines(ax, "above")
    n_above = len(above.get_xdata())
    assert 3 <= n_above <= 3 + 40  # the bad rows, and about 5 % of pure noise
    np.testing.assert_array_equal(above.get_xdata()[:3], [1, 2, 3])  # 1-based configurations
    assert ax.get_ylabel() == "position error [mm]"
    # K markers: the RMS over 3 K coordinates, 95 % line from chi2_3K / K
    ax = plot_configuration_errors(errors, sigma, dof=6)
    (q95,) = _lines(ax, "noise-95")
    assert q95.get_ydata()[0] == pytest.approx(np.sqrt(12.591587243743977 / 2) * sigma * 1e3)
    assert not _lines(plot_configuration_errors(errors), "noise-rms")  # no sigma: no lines


def test_singular_values_bars_below_the_threshold_are_red():
    s = np.array([2.0, 1.0, 0.5, 1e-9, 1e-12])
    ax = plot_singular_values(s, 1e-7)
    seen = [p for p in ax.patches if p.get_gid() == "seen"]
    unseen = [p for p in ax.patches if p.get_gid() == "unseen"]
    assert len(seen) == 3 and len(unseen) == 2
    np.testing.assert_allclose([p.get_height() for p in seen], s[:3])
    assert [p.get_x() + p.get_width() / 2 for p in unseen] == [4, 5]
    assert ax.get_yscale() == "log"
    (thr,) = _lines(ax, "threshold")
    assert thr.get_ydata()[0] == 1e-7


def test_parameter_changes_one_panel_per_unit_with_two_sigma():
    names = ["d1", "theta1", "a1", "alpha1", "frame_x"]
    change = np.array([0.27, -0.13, 1.9, 0.2, 0.15])
    std = np.array([0.003, 0.0004, np.nan, 0.001, 0.003])
    units = ["mm", "deg", "mm", "deg", "mm"]
    fig = plot_parameter_changes(names, change, std, units, at_bound=[0, 0, 1, 0, 0])
    mm, deg = fig.get_axes()
    assert mm.get_ylabel() == "change [mm]" and deg.get_ylabel() == "change [deg]"
    assert _ticklabels(mm) == ["d1", "a1", "frame_x"] and _ticklabels(deg) == ["theta1", "alpha1"]
    bars = [p.get_height() for p in mm.patches if p.get_gid() == "change"]
    np.testing.assert_allclose(bars, [0.27, 1.9, 0.15])
    (whiskers,) = [c for c in mm.containers if c.get_label() == "± 2 std"]
    segs = whiskers.lines[2][0].get_segments()
    assert len(segs) == 2  # a1 has no std
    np.testing.assert_allclose([s[1][1] - s[0][1] for s in segs], [4 * 0.003, 4 * 0.003])
    (bound,) = _lines(mm, "at-bound")
    np.testing.assert_allclose(bound.get_xdata(), [1.0])  # only a1 stopped at its bound
    assert not _lines(deg, "at-bound")
    with pytest.raises(DatasetError, match="`units` has 2 entries for 5 parameters"):
        plot_parameter_changes(names, change, std, units[:2])


def test_robot_links_join_frame_origins():
    model = DHModel([[0.3, 0, 0.2, np.pi / 2], [0, 0, 0.4, 0], [0, 0, 0.3, 0]], "rrr")
    q = np.array([0.1, -0.4, 0.7])
    ax = plot_robot(model, q)
    (links,) = _lines(ax, "links")
    x, y, z = links.get_data_3d()
    fk = forward_kinematics(model, q, frames=True)
    expected = np.vstack([fk.frames[0, :, :3, 3], fk.positions])
    np.testing.assert_allclose(np.stack([x, y, z], axis=1), expected, atol=1e-12)
    assert len(_lines(ax, "triad")) == 3 * (model.n_joints + 2)
    ax2 = plot_robot(model, q, triads=False)
    assert not _lines(ax2, "triad")
    with pytest.raises(DatasetError, match="one configuration"):
        plot_robot(model, np.zeros((2, 3)))


def test_save_figure_writes_png_and_svg_atomically(tmp_path, values):
    ax = plot_parameters(NAMES, *values)
    paths = save_figure(ax, tmp_path / "sub" / "params")
    assert [p.name for p in paths] == ["params.png", "params.svg"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<svg" in paths[1].read_text()
    assert sorted(p.name for p in (tmp_path / "sub").iterdir()) == ["params.png", "params.svg"]
    with pytest.raises(OutputError, match="exist"):
        save_figure(ax.figure, tmp_path / "sub" / "params", force=False)
    with pytest.raises(OutputError, match="Figure or Axes"):
        save_figure("not a figure", tmp_path / "x")


@settings(max_examples=20, deadline=None)
@given(st.from_regex(r"\A(d|theta|a|alpha|beta)[1-9][0-9]?\Z"))
def test_parameter_group_is_the_joint_number(name):
    digits = "".join(ch for ch in name if ch.isdigit())
    assert parameter_group(name) == digits


def test_parameter_group_of_base_and_tool():
    assert parameter_group("base_rx") == "base" and parameter_group("tool_z") == "tool"


def test_observability_of_a_calibration_history():
    # docs/kalibrot.md and docs/visualization.md: plot_observability(result.history)
    import warnings

    from kalibrot_pin.data import simulate_measurements
    from kalibrot_pin.solvers import calibrate

    arm = DHModel([[0.1, 0, 0.5, np.pi / 2], [0, 0, 0.4, 0], [0, 0, 0.3, 0]], "rrr")
    q = np.random.default_rng(0).uniform(-2, 2, (40, 3))
    data = simulate_measurements(arm, q, noise_position=1e-4, rng=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # base / tool against the DH parameters
        res = calibrate(arm.with_vector(arm.vector + 0.01), data)
    ax = plot_observability(res.history)
    lines = ax.get_lines()
    assert [ln.get_label() for ln in lines] == ["log_o1", "o2", "o3", "o4"]
    records = [h for h in res.history if h.observability is not None]
    assert len(records) >= 2
    for ln in lines:
        name = ln.get_label()
        np.testing.assert_array_equal(ln.get_xdata(), [h.iteration for h in records])
        np.testing.assert_allclose(
            ln.get_ydata(), [getattr(h.observability, name) for h in records]
        )
    # the final indices alone (a sequence of ObservabilityIndices) give the same lines
    ax2 = plot_observability([h.observability for h in records], log=False)
    np.testing.assert_allclose(ax2.get_lines()[2].get_ydata(), lines[2].get_ydata())
    with pytest.raises(DatasetError, match="no observability values"):
        plot_observability([])


def test_identification_matrix_of_base_parameters_draws_what_the_expressions_say():
    from kalibrot_pin.analysis import base_parameters

    # c equals a + b (exactly) and carries a small cross-term with d
    rng = np.random.default_rng(4)
    a, b, d = rng.normal(size=(3, 200))
    J = np.stack([a, b, a + b + 0.01 * d, d], axis=1)
    bp = base_parameters(J, ["a", "b", "c", "d"], rank=3)
    assert bp.expressions == ("a + 1 c", "b + 1 c", "d")
    assert bp.K[3, 2] == pytest.approx(0.01, rel=0.05) and bp.K_display[3, 2] == 0.0
    ax = plot_identification_matrix(bp)
    mask = np.asarray(ax.get_images()[0].get_array())
    np.testing.assert_array_equal(mask, (bp.K_display != 0).astype(float))
    assert _ticklabels(ax, "x") == ["a", "b", "c", "d"]
    with pytest.raises(DatasetError, match="names"):
        plot_identification_matrix(np.eye(2))

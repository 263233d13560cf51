"""Tests of the HTML report: the first screen, the tables, figures, scene, a real browser.

How long a report takes is measured in ``benchmarks/bench_report.py``, never here.
"""

from __future__ import annotations

import json
import math
import re
import warnings

import numpy as np
import pytest

pytest.importorskip("matplotlib")
pytest.importorskip("meshcat")

import browser  # noqa: E402

from kalibrot_pin.exceptions import OutputError, ProblemError  # noqa: E402
from kalibrot_pin.model import DHModel  # noqa: E402
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.report import judge, result_dict, write_report  # noqa: E402
from kalibrot_pin.report._numbers import significant, unit_of, with_std  # noqa: E402
from kalibrot_pin.report._write import CAPTIONS  # noqa: E402


@pytest.fixture(scope="module")
def calibrated():
    from kalibrot_pin.data import perturb_model, simulate_measurements
    from kalibrot_pin.solvers import calibrate

    p = np.pi / 2
    nominal = DHModel(
        [
            [0.089, 0, 0, p],
            [0, 0, -0.425, 0],
            [0, 0, -0.392, 0],
            [0.109, 0, 0, p],
            [0.095, 0, 0, -p],
            [0.082, 0, 0, 0],
        ],
        "rrrrrr",
        hayati=(False, False, True, False, False, False),
        name="ur5_like",
    )
    true = perturb_model(nominal, rng=1)
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (60, 6))
    Tm = np.eye(4)
    Tm[:3, 3] = [0.5, 0.2, 0.0]
    data = simulate_measurements(
        true, q, orientation=True, noise_position=1e-4, measurement_frame=Tm, rng=2
    )
    train, test = data.split(0.25, rng=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # rank deficiency is expected (base/tool vs DH)
        result = calibrate(
            nominal, train, problem=ProblemOptions(weights="unit"), test=test, solver="qp"
        )
    truth = dict(zip(nominal.parameter_names, true.vector, strict=True))
    return nominal, result, train, test, truth


@pytest.fixture(scope="module")
def report(calibrated, tmp_path_factory):
    _, result, train, test, truth = calibrated
    out = tmp_path_factory.mktemp("report") / "rep"
    return write_report(out, result, train, test, true_parameters=truth)


NOISE = 5e-5  # [m] per coordinate


def _ur5_sets(true, chain, rng, n_train=200, n_test=60):
    from kalibrot_pin.data import random_configurations, simulate_measurements
    from kalibrot_pin.geometry import matrix_from_rpy, transform

    frame = transform(matrix_from_rpy(np.array([0.02, -0.03, 2.4])), np.array([2.1, -0.6, 0.35]))
    out = []
    for m in (n_train, n_test):
        q = random_configurations(chain.model, m, rng)
        out.append(simulate_measurements(true, q, measurement_frame=frame,
                                         markers=[np.array([0.01, -0.02, 0.1])],
                                         noise_position=NOISE, rng=rng))  # fmt: skip
    return out


@pytest.fixture(scope="module")
def ur5_urdf(tmp_path_factory):
    """A URDF calibration as the demo does it: the report's first screen lists URDF changes."""
    from kalibrot_pin.data import perturb_model
    from kalibrot_pin.solvers import calibrate
    from kalibrot_pin.urdf import load_robot_chain

    chain = load_robot_chain("ur5")
    rng = np.random.default_rng(7)
    true = perturb_model(chain.model, rng=rng)
    train, test = _ur5_sets(true, chain, rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(chain.model, train, test=test)
    out = tmp_path_factory.mktemp("ur5") / "rep"
    files = write_report(out, result, train, test, chain=chain, scene=False)
    return chain, result, train, test, files


def _cells(html_text: str, table_class: str) -> list[list[str]]:
    m = re.search(rf'<table class="{table_class}">(.*?)</table>', html_text, re.S)
    assert m, f"no table {table_class}"
    rows = re.findall(r"<tr[^>]*>(.*?)</tr>", m.group(1), re.S)
    return [re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", r, re.S) for r in rows]


def _value(cell: str) -> tuple[float, float | None]:
    """``"-0.2718 ± 0.0030"`` -> (-0.2718, 0.003); ``"0"`` -> (0.0, None)."""
    parts = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", cell)]
    return parts[0], (parts[1] if len(parts) > 1 else None)


# ----------------------------------------------------------------------------- numbers
@pytest.mark.parametrize(
    "value, std, unit, text",
    [
        (-0.27177, 0.003008, "mm", "-0.2718 ± 0.0030"),
        (1.9012345, 0.03412, "mm", "1.901 ± 0.034"),
        (0.134081, 0.000401, "deg", "0.13408 ± 0.00040"),
        (-0.0940, 0.0113, "deg", "-0.094 ± 0.011"),
        (12.3456, 2.3, "mm", "12.3 ± 2.3"),
        (-3.7e-7, 2.2e-9, "mm", "0"),  # below 0.1 um: the value alone, and no "-0"
        (-3.7e-4, 2.2e-9, "mm", "-0.0004"),
        (2.64711e-50, None, "mm", "0.000"),
        (-1.93494e-17, None, "deg", "0.0000"),
        (None, 0.1, "mm", "&ndash;"),
    ],
)
def test_values_are_rounded_to_two_digits_of_their_std(value, std, unit, text):
    assert with_std(value, std, unit) == text


def test_error_figures_have_three_significant_digits_and_units_come_from_names():
    assert significant(8.2157e-05, scale=1e3) == "0.0822"
    assert significant(4.1673) == "4.17" and significant(125.4) == "125"
    assert significant(None) == "&ndash;" and significant(float("nan")) == "&ndash;"
    assert [unit_of(n) for n in ("d1", "theta2", "beta3", "frame_rz", "marker1_x", "tool_x")] == [
        "m", "rad", "rad", "rad", "m", "m"
    ]  # fmt: skip


# ----------------------------------------------------------------------------- the verdict
def _summary(test_rms, train_rms=None, sigma=NOISE, **extra):
    d = {
        "success": True,
        "message": "ftol",
        "train": {"n_samples": 300, "position_rms": train_rms or math.sqrt(3) * sigma},
        "test": {"n_samples": 100, "position_rms": test_rms},
        "variance_components": {"groups": ["position"], "sigma": [sigma], "n_rows": [900]},
        "parameters": [{"name": f"p{i}", "estimated": True} for i in range(30)],
    }
    d.update(extra)
    return d


def test_verdict_bands_are_the_held_out_rms_over_the_noise_rms():
    floor = math.sqrt(3) * NOISE
    for ratio, level in ((0.95, "good"), (1.2, "good"), (1.21, "close"), (2.0, "close"),
                         (2.01, "poor"), (8.0, "poor")):  # fmt: skip
        v = judge(_summary(ratio * floor, train_rms=ratio * floor))
        assert v.level == level, (ratio, v.text)
        assert v.ratios["position"] == pytest.approx(ratio)
        assert (
            f"Held-out position RMS {significant(ratio * floor, scale=1e3)} mm = {ratio:.2f} ×"
            in v.text
        )
        assert not v.warnings  # train and test agree
    assert judge(_summary(floor)).text.endswith("the model is as good as the sensor allows.")
    assert "worse than the sensor's noise" in judge(_summary(3 * floor, 3 * floor)).text
    failed = judge(_summary(floor, success=False, message="The maximum number of iterations"))
    assert failed.level == "failed" and failed.text.startswith("Not converged: The maximum")


def test_verdict_warns_when_train_and_test_disagree_or_the_kfold_check_fires():
    floor = math.sqrt(3) * NOISE
    # E = 900 equations, n = 30 parameters: test / train is expected to be sqrt(930 / 870)
    worse = judge(_summary(2 * floor, train_rms=floor))
    (w,) = worse.warnings
    assert w.startswith("Train and test disagree: the held-out configurations are predicted 1.9")
    assert "30 parameters to 900 equations explains a factor 1.034" in w
    better = judge(_summary(floor / 2, train_rms=floor))
    assert "predicted 2.1 times better" in better.warnings[0]
    assert not judge(_summary(1.3 * floor, train_rms=floor)).warnings  # within 1.5
    kfold = {"k": 5, "position_rms": 2e-3, "reference": {"position_rms": 1e-3,
             "estimated": "frame and markers fitted"}}  # fmt: skip
    v = judge(_summary(floor), kfold=kfold)
    assert any(x.startswith("The k-fold check fired: in 5-fold") and "(2.00 mm vs 1.00 mm RMS" in x
               for x in v.warnings)  # fmt: skip
    kfold["position_rms"] = 0.5e-3
    assert not judge(_summary(floor), kfold=kfold).warnings


def test_verdict_without_held_out_data_or_noise_level_says_so():
    d = _summary(None)
    d["test"] = None
    v = judge(d)
    assert v.level == "unknown" and "No held-out data" in v.text and "--test-fraction" in v.text
    kfold = {"k": 5, "position_rms": math.sqrt(3) * NOISE * 1.1}
    v = judge(d, kfold=kfold)  # the k-fold held-out RMS stands in for a test set
    assert v.level == "good" and v.text.startswith("Converged. 5-fold held-out position RMS")
    d = _summary(1e-4)
    d["variance_components"] = None
    assert "No noise level was estimated" in judge(d).text


def test_verdict_of_orientations_and_fixed_points():
    sp, so = 2e-4, math.radians(0.1)
    d = _summary(math.sqrt(3) * sp, sigma=sp, weight_components=["x", "y", "z", "rx", "ry", "rz"])
    d["test"]["orientation_rms"] = 2.5 * math.sqrt(3) * so
    d["variance_components"] = {"groups": ["position", "orientation"], "sigma": [sp, so]}
    v = judge(d)
    assert v.ratios["orientation"] == pytest.approx(2.5) and v.level == "poor"  # the worse
    assert "rotation RMS 0.433 deg = 2.50 ×" in v.text
    # quaternion residuals: sigma is in quaternion units, no orientation ratio
    d["weight_components"] = ["x", "y", "z", "qx", "qy", "qz", "qw"]
    assert "orientation" not in judge(d).ratios
    sf = 5e-5
    fixed = {"success": True, "test": {"metrics": {"consistency": 1.1 * math.sqrt(8 / math.pi) * sf}},
             "variance_components": {"groups": ["fixed_point"], "sigma": [sf]}}  # fmt: skip
    v = judge(fixed)
    assert v.ratios == {"fixed_point": pytest.approx(1.1)} and v.level == "good"
    assert "Held-out fixed-point consistency 0.0878 mm = 1.10 × the noise level" in v.text


def test_report_files_and_tables(calibrated, report):
    _, result, _, _, _ = calibrated
    files = report
    out = files.index.parent
    text = files.index.read_text()
    expected = {
        "parameters", "parameter_errors", "configuration_errors", "residuals", "convergence",
        "singular_values", "identification",
    }  # fmt: skip
    assert set(files.figures) == expected
    for name in expected:
        (png,) = files.figures[name]  # rendered once, as PNG only
        assert png == out / f"{name}.png" and png.stat().st_size > 1000
        assert not (out / f"{name}.svg").exists()
        caption = re.search(
            rf'<figure id="fig-{name}"[^>]*>.*?<figcaption>(.*?)</figcaption>', text, re.S
        )
        assert caption and caption.group(1) == CAPTIONS[name].replace("'", "&#x27;")
    srcs = re.findall(r'<img src="([^"]+)"', text)
    assert srcs and all((out / s).exists() for s in srcs)
    assert files.scene == out / "scene.html" and 'src="scene.html"' in text
    # summary: the solver and the iteration count of the result
    summary = dict((r[0], r[1]) for r in _cells(text, "summary")[1:])
    assert summary["solver"] == "qp" and summary["iterations"] == str(result.nit)
    # errors: two header rows, then train and test; RMS after is the result's, below before
    errors = _cells(text, "errors")[2:]
    assert [r[0].split(" ")[0] for r in errors] == ["train", "test"]
    for row, rep in zip(errors, (result.train_errors, result.test_errors), strict=True):
        before, after = float(row[1]), float(row[2])
        assert after == pytest.approx(rep.position_rms * 1e3, rel=5e-3)
        assert before > 3 * after
    # the parameter table: no row that is structurally zero, held rows grey
    params = _cells(text, "parameters")
    structural = [p for p in result.parameters if not p.estimated and p.final == p.initial
                  and p.name not in result.problem.estimated_names
                  and p.name not in result.problem.gauge]  # fmt: skip
    assert len(params) - 1 == len(result.parameters) - len(structural)
    shown = {r[0] for r in params[1:]}
    assert not shown & {p.name for p in structural}
    held = sum(1 for p in result.parameters if not p.estimated) - len(structural)
    assert text.count('<tr class="held">') == held
    # no URDF: the DH changes per joint, in mm and degrees
    dh = _cells(text, "dh-changes")
    assert dh[0][0] == "joint" and "[mm]" in dh[0][1]
    assert set(files.timings) >= {"figures", "scene", "total"}


def test_report_refuses_to_overwrite_without_force(tmp_path):
    d = {"solver": "pinv", "iterations": 0, "message": "nothing to do"}
    write_report(tmp_path, d, scene=False)
    with pytest.raises(OutputError, match="force=True"):
        write_report(tmp_path, d, scene=False)
    write_report(tmp_path, d, scene=False, force=True)
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OutputError, match="existing file"):
        write_report(f, d)
    with pytest.raises(OutputError, match="to_dict"):
        write_report(tmp_path / "other", 42)


def test_report_from_a_plain_dict(calibrated, tmp_path):
    _, result, _, _, _ = calibrated
    d = result_dict(result)
    files = write_report(tmp_path, d)  # no data, no models in a dict: no residuals, no scene
    assert files.scene is None and not (tmp_path / "scene.html").exists()
    assert set(files.figures) == {"parameters", "convergence"}
    text = files.index.read_text()
    assert "<h2>Errors before and after calibration</h2>" in text
    assert 'id="verdict" class="verdict unknown"' in text  # unit weights: no noise level
    # only "after" is known from the dict: the before columns are empty
    row = _cells(text, "errors")[2]
    assert row[1] == "&ndash;" and float(row[2]) == pytest.approx(
        result.train_errors.position_rms * 1e3, rel=5e-3
    )


def test_report_with_explicit_residuals_and_scene_robots(calibrated, tmp_path):
    nominal, result, _, _, _ = calibrated
    rng = np.random.default_rng(5)
    before, after = rng.normal(0, 2e-3, (30, 3)), rng.normal(0, 1e-4, (30, 3))
    d = result_dict(result)
    d["train"] = None
    files = write_report(
        tmp_path,
        d,
        residuals={"train": (before, after)},
        residual_components=["x", "y", "z"],
        nominal_scene=nominal,
        calibrated_scene=result.model,
    )
    assert "residuals" in files.figures and files.scene is not None
    row = _cells(files.index.read_text(), "errors")[2]
    rms = lambda r: np.sqrt(np.mean(np.sum(r**2, axis=1))) * 1e3  # noqa: E731
    assert float(row[1]) == pytest.approx(rms(before), rel=5e-3)
    assert float(row[2]) == pytest.approx(rms(after), rel=5e-3)


def test_first_screen_of_a_urdf_calibration(ur5_urdf):
    from kalibrot_pin.urdf import calibration_origin_changes

    chain, result, _, _, files = ur5_urdf
    text = files.index.read_text()
    # the verdict: held-out RMS over sqrt(3) sigma of the noise the fit estimated
    (sigma,) = result.variance_components.sigma
    assert sigma == pytest.approx(NOISE, rel=0.15)
    ratio = result.test_errors.position_rms / (math.sqrt(3) * sigma)
    m = re.search(r'<p id="verdict" class="verdict (\w+)"><strong>(.)</strong> (.*?)</p>', text)
    assert m and m.group(1) == "good" and m.group(2) == "✔"
    assert f"Held-out position RMS {significant(result.test_errors.position_rms, scale=1e3)} mm" \
        f" = {ratio:.2f} × the noise level" in m.group(3)  # fmt: skip
    # the URDF changes: every changed joint of the chain, then the added marker link
    changes = calibration_origin_changes(chain, result.model, covariance=result.covariance,
                                         covariance_names=result.covariance_names)  # fmt: skip
    rows = _cells(text, "urdf-changes")
    assert rows[0] == ["joint", "dx [mm]", "dy [mm]", "dz [mm]", "rotation [deg]",
                       "zero offset [deg]"]  # fmt: skip
    assert [r[0] for r in rows[1:]] == [c.joint for c in changes] + [
        "marker_1_joint (added link on tool0)"
    ]
    for row, c in zip(rows[1:], changes, strict=False):
        for k in range(3):
            value, std = _value(row[1 + k])
            if std is not None:
                assert std == pytest.approx(c.translation_std[k] * 1e3, rel=0.05, abs=1e-4)
            assert value == pytest.approx(c.translation[k] * 1e3, abs=max(std or 0, 1e-4))
        value, std = _value(row[5])
        assert value == pytest.approx(math.degrees(c.zero_offset), abs=max(std or 0, 1e-5))
    marker = _value(rows[-1][3])  # dz of the marker, ± its std
    assert marker[0] == pytest.approx(result.markers[0][2, 3] * 1e3, abs=1e-3)
    # what was held and why, in words, from the base-parameter expressions
    held = re.search(r'<ul class="held">(.*?)</ul>', text, re.S).group(1)
    # d1 and theta1 move the robot rigidly: the estimated frame absorbs them (the gauge)
    assert "<code>d1</code>" in held and "<code>theta1</code>" in held
    assert "the estimated sensor frame absorbs them" in held
    # no structurally zero rows: base and tool are named once, below the table
    names = {r[0] for r in _cells(text, "parameters")[1:]}
    assert not {n for n in names if n.startswith(("base_", "tool_"))}
    assert re.search(r"Not part of this calibration \(.*?\): base_x, base_y", text)
    assert {"singular_values", "configuration_errors", "identification"} <= set(files.figures)


def test_verdict_of_a_robot_that_changed_between_train_and_test(tmp_path):
    from kalibrot_pin.data import perturb_model
    from kalibrot_pin.solvers import calibrate
    from kalibrot_pin.urdf import load_robot_chain

    chain = load_robot_chain("ur5")
    rng = np.random.default_rng(8)
    true = perturb_model(chain.model, rng=rng)
    train, _ = _ur5_sets(true, chain, rng, 100, 10)
    _, test = _ur5_sets(
        perturb_model(true, rng=rng, length_std=3e-3, angle_std=math.radians(0.5)),
        chain,
        rng,
        10,
        40,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(chain.model, train, test=test)
    files = write_report(tmp_path / "rep", result, train, test, chain=chain, scene=False)
    text = files.index.read_text()
    assert 'class="verdict poor"' in text and "worse than the sensor&#x27;s noise" in text
    assert re.search(r'<ul id="warnings" class="warnings"><li>Train and test disagree: the '
                     r"held-out configurations are predicted [\d.]+ times worse", text)  # fmt: skip


def test_errors_table_has_a_column_per_metric_of_the_registered_types(tmp_path):
    """The metric columns come from the measurement types' ``metric_labels``: a type
    registered outside the package brings its own, in the registry's order."""
    from kalibrot_pin.problem import (
        MeasurementModel,
        measurement_types,
        register_measurement_type,
        unregister_measurement_type,
    )

    class Wobble(MeasurementModel):  # only its metadata is read: never instantiated
        kind = "wobble_for_the_report_test"
        metric_labels = {"wobble": "tool wobble"}

    figures = {
        "consistency": 2.5e-4,
        "flatness": 3.1e-5,
        "distance_error": 4.2e-4,
        "wobble": 1.7e-3,
    }
    d = {"success": True, "train": {"n_samples": 12, "metrics": figures},
         "test": {"n_samples": 4, "metrics": {k: 2 * v for k, v in figures.items()}}}  # fmt: skip
    register_measurement_type(Wobble)
    try:
        registered = dict.fromkeys(k for cls in measurement_types() for k in cls.metric_labels)
        order = [k for k in registered if k in figures]  # the columns of the figures present
        text = write_report(tmp_path / "rep", d, scene=False).index.read_text()
    finally:
        unregister_measurement_type(Wobble.kind)
    header, _, train, test = _cells(text, "errors")
    words = {"consistency": "fixed-point consistency", "flatness": "plane flatness",
             "distance_error": "distance error", "wobble": "tool wobble"}  # fmt: skip
    assert header[1:] == [f"{words[k]} [mm]" for k in order]
    assert order.index("wobble") == len(order) - 1  # priority 100: after the package's types
    assert train[2::2] == [significant(figures[k], scale=1e3) for k in order]  # after
    assert test[2::2] == [significant(2 * figures[k], scale=1e3) for k in order]
    # without the type, its figure has no column (the page names only registered metrics)
    text = write_report(tmp_path / "again", d, scene=False).index.read_text()
    assert "tool wobble" not in text and _cells(text, "errors")[0][-1] == "distance error [mm]"


def test_fixed_point_report(tmp_path, monkeypatch):
    from kalibrot_pin.data import perturb_model, simulate_fixed_points
    from kalibrot_pin.model import forward_kinematics
    from kalibrot_pin.solvers import calibrate
    from kalibrot_pin.urdf import load_robot_chain

    chain = load_robot_chain("panda")
    true = perturb_model(chain.model, rng=11)
    ball, rng = np.array([0.0, 0.0, 0.03]), np.random.default_rng(13)
    q0 = np.array([0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.5])
    P = forward_kinematics(true, q0).transforms()[0] @ np.r_[ball, 1.0]

    def placement(offset, labels):
        pts = np.array([P[:3], P[:3] + [0.05, 0.0, 0.0]]) + offset
        return simulate_fixed_points(true, 2, 20, marker=ball, seating_noise=NOISE, points=pts,
                                     labels=labels, rng=rng)  # fmt: skip

    from test_measurement_models import _merge

    data = _merge([placement(o, (f"A{k}", f"B{k}")) for k, o in
                   enumerate([[0, 0, 0], [0.15, 0.25, -0.1], [-0.2, 0.1, 0.15]])])  # fmt: skip
    test = placement([0.05, -0.2, 0.05], ("C", "D"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(chain.model, data, test=test)
    from kalibrot_pin import plots

    drawn = []

    def recording(names, *args, **kwargs):
        drawn.append(list(names))
        return plot_parameter_changes(names, *args, **kwargs)

    plot_parameter_changes = plots.plot_parameter_changes
    monkeypatch.setattr(plots, "plot_parameter_changes", recording)
    files = write_report(tmp_path / "rep", result, data, test, chain=chain, scene=False)
    text = files.index.read_text()
    # the sockets' positions are in the table, not in the figure of the changes
    sockets = {n for b in result.problem.layout.select(roles=["nuisance"]) for n in b.names}
    assert sockets and len(drawn) == 1
    estimated = [p.name for p in result.parameters if p.estimated]
    assert drawn[0] == [n for n in estimated if n not in sockets]
    rows = {r[0] for r in _cells(text, "parameters")[1:]}
    assert sockets <= rows
    sigma = dict(zip(result.variance_components.groups, result.variance_components.sigma,
                     strict=True))["fixed_point"]  # fmt: skip
    ratio = result.test_errors.consistency / (math.sqrt(8 / math.pi) * sigma)
    assert (
        f"Held-out fixed-point consistency {significant(result.test_errors.consistency, scale=1e3)} mm = {ratio:.2f} ×"
        in text
    )
    header = _cells(text, "errors")[0]
    assert "fixed-point consistency [mm]" in header and "distance error [mm]" in header
    assert "configuration_errors" in files.figures
    assert "held by the set-up: fixed points do not fix the robot&#x27;s base pose" in text
    assert not [r for r in _cells(text, "urdf-changes")[1:] if r[0].startswith("point")]


@pytest.mark.slow
def test_browser_loads_every_report_image(report):
    if browser.find_chromium() is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    files = report
    probe = """
<script>
window.addEventListener("load", function () {
  var imgs = Array.from(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  document.body.setAttribute("data-images", ok + "/" + imgs.length);
});
</script>
</body>"""
    page = files.index.parent / "probe.html"  # beside the images; without the 3-D iframe
    text = re.sub(r"<iframe.*?</iframe>", "", files.index.read_text(), flags=re.S)
    page.write_text(text.replace("</body>", probe))
    dom = browser.dump_dom(page)
    m = re.search(r'data-images="(\d+)/(\d+)"', dom)
    assert m, "the probe script did not run"
    ok, total = int(m.group(1)), int(m.group(2))
    assert total == len(files.figures) and ok == total


@pytest.mark.slow
def test_browser_reads_the_verdict_and_the_urdf_changes(ur5_urdf):
    """What the engineer sees: the rendered text (innerText, after layout), not the source."""
    if browser.find_chromium() is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    from kalibrot_pin.urdf import calibration_origin_changes

    chain, result, _, _, files = ur5_urdf
    probe = """
<script>
window.addEventListener("load", function () {
  var v = document.getElementById("verdict");
  var rows = Array.from(document.querySelectorAll("table.urdf-changes tr")).map(function (r) {
    return Array.from(r.cells).map(function (c) { return c.innerText; });
  });
  var box = v.getBoundingClientRect();
  var out = {verdict: v.innerText, rows: rows, top: box.top, visible: box.height > 0};
  var pre = document.createElement("pre");
  pre.id = "probe";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>
</body>"""
    page = files.index.parent / "probe_verdict.html"
    page.write_text(files.index.read_text().replace("</body>", probe))
    dom = browser.dump_dom(page)
    m = re.search(r'<pre id="probe">(.*?)</pre>', dom, re.S)
    assert m, "the probe script did not run"
    seen = json.loads(m.group(1).replace("&amp;", "&").replace("&lt;", "<").replace("&gt;", ">"))
    assert seen["visible"] and seen["top"] < 200  # on the first screen, near the top
    (sigma,) = result.variance_components.sigma
    ratio = result.test_errors.position_rms / (math.sqrt(3) * sigma)
    verdict = seen["verdict"]
    assert verdict.startswith("✔ Converged. Held-out position RMS ")
    assert f"= {ratio:.2f} × the noise level" in verdict
    assert verdict.endswith("at the noise level: the model is as good as the sensor allows.")
    changes = calibration_origin_changes(chain, result.model, covariance=result.covariance,
                                         covariance_names=result.covariance_names)  # fmt: skip
    rows = seen["rows"]
    assert rows[0][:4] == ["joint", "dx [mm]", "dy [mm]", "dz [mm]"]
    assert [r[0] for r in rows[1:-1]] == [c.joint for c in changes]
    for row, c in zip(rows[1:], changes, strict=False):
        value, std = _value(row[1])
        assert value == pytest.approx(c.translation[0] * 1e3, abs=max(std or 0, 1e-4))
        assert std == pytest.approx(c.translation_std[0] * 1e3, rel=0.05, abs=1e-4)
        value, _ = _value(row[4])
        assert value == pytest.approx(math.degrees(c.rotation_angle), rel=0.01, abs=1e-4)


def test_report_shows_the_estimated_noise(calibrated, tmp_path):
    _, result, _, _, _ = calibrated
    d = result_dict(result)
    text = write_report(tmp_path / "plain", d).index.read_text()
    assert "noise estimated" not in text  # unit weights: nothing estimated
    d["variance_components"] = {"groups": ["position", "orientation"], "sigma": [1e-4, 2e-3],
                                "rounds": 3}  # fmt: skip
    rows = _cells(write_report(tmp_path / "auto", d).index.read_text(), "summary")
    row = [r for r in rows if r and r[0].startswith("noise estimated")]
    assert len(row) == 1 and "(3 rounds)" in row[0][1]
    assert "position 0.100 mm" in row[0][1] and "orientation 0.115 deg" in row[0][1]


def test_report_takes_true_values_as_an_array_or_a_model(calibrated, tmp_path):
    nominal, result, train, _, truth = calibrated
    # an array over result.parameter_names (the DH values, then the others at their estimate)
    values = np.array([truth.get(n, result.x[j]) for j, n in enumerate(result.parameter_names)])
    mapping = dict(zip(result.parameter_names, values, strict=True))
    tables = {}
    for key, true in (("array", values), ("mapping", mapping)):
        files = write_report(tmp_path / key, result, train, scene=False, true_parameters=true)
        assert "parameter_errors" in files.figures
        tables[key] = _cells(files.index.read_text(), "parameters")
    assert tables["array"] == tables["mapping"]
    # the true DHModel: its parameter names and values
    true_model = nominal.with_vector(np.array([truth[n] for n in nominal.parameter_names]))
    files = write_report(tmp_path / "model", result, train, scene=False, true_parameters=true_model)
    model_table = _cells(files.index.read_text(), "parameters")
    dh_rows = [
        (row_m, row_a)
        for row_m, row_a in zip(model_table[1:], tables["array"][1:], strict=True)
        if row_a[0] in nominal.parameter_names
    ]
    assert len(dh_rows) == len(nominal.parameter_names)
    assert all(row_m == row_a for row_m, row_a in dh_rows)
    with pytest.raises(ProblemError, match=r"shape \(3,\); expected \(\d+,\), one value per name"):
        write_report(tmp_path / "bad", result, train, scene=False, true_parameters=values[:3])
    assert not (tmp_path / "bad").exists()


# ----------------------------------------------------------------------------- command line
def test_cli_prints_the_summary_first_and_progress_on_stderr(tmp_path, capsys, monkeypatch):
    import kalibrot_pin.report as report_package
    from kalibrot_pin.cli import _calibrate, main
    from kalibrot_pin.data import perturb_model
    from kalibrot_pin.data.csv import write_measurements
    from kalibrot_pin.urdf import load_robot_chain

    chain = load_robot_chain("ur5")
    rng = np.random.default_rng(3)
    train, _ = _ur5_sets(perturb_model(chain.model, rng=rng), chain, rng, 60, 1)
    csv = write_measurements(tmp_path / "train.csv", train)
    printed_before_the_report = []
    real = report_package.write_report

    def spy(*args, **kwargs):
        printed_before_the_report.append(capsys.readouterr())
        return real(*args, **kwargs)

    monkeypatch.setattr(report_package, "write_report", spy)
    monkeypatch.setattr(_calibrate, "PROGRESS_DELAY", 0.0)  # every step says so, at once
    args = ["calibrate", "--robot", "ur5", "--data", str(csv), "--out", str(tmp_path / "c.urdf"),
            "--report", str(tmp_path / "rep")]  # fmt: skip
    assert main(args) == 0
    (before,) = printed_before_the_report
    assert before.out.startswith("kalibrot-pin calibration (pinv): success")  # before the report
    out, err = capsys.readouterr()
    err = before.err + err
    assert "kalibrot-pin calibration" not in out  # printed once
    assert out.splitlines()[-2:] == [f"wrote {tmp_path / 'c.urdf'}", f"wrote {tmp_path / 'rep'}"]
    progress = [s for s in err.splitlines() if not s.startswith("kalibrot-pin: warning:")]
    # 60 configurations: the model is chosen by cross-validation first
    assert progress[0] == "kalibrot-pin: choosing the model by cross-validation ..."
    assert re.fullmatch(r"kalibrot-pin: choosing the model by cross-validation: done in \d+\.\d s",
                        progress[1])  # fmt: skip
    progress = progress[2:]
    assert progress[0] == "kalibrot-pin: calibrating on 60 configurations ..."
    assert re.fullmatch(r"kalibrot-pin: calibrating on 60 configurations: done in \d+\.\d s",
                        progress[1])  # fmt: skip
    assert progress[2:6] == [
        "kalibrot-pin: writing the report ...",
        "kalibrot-pin: writing the report: loading the meshes ...",
        "kalibrot-pin: writing the report: figures ...",
        "kalibrot-pin: writing the report: 3-D scene ...",
    ]
    assert re.fullmatch(r"kalibrot-pin: writing the report: done in \d+\.\d s", progress[-1])
    # --quiet silences them (and the summary)
    assert main([*args, "--force", "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert out == "" and not [
        s for s in err.splitlines() if not s.startswith("kalibrot-pin: warning:")
    ]


def test_a_scene_that_cannot_be_drawn_leaves_the_rest_of_the_report(calibrated, tmp_path):
    from kalibrot_pin.exceptions import KalibrotWarning

    _, result, train, test, _ = calibrated
    planar = DHModel([[0, 0, 0.3, 0], [0, 0, 0.2, 0]], "rr", name="planar")  # 2 joints, q has 6
    with pytest.warns(KalibrotWarning, match=r"the report has no 3-D scene: .*q"):
        files = write_report(tmp_path / "rep", result, train, test, nominal_scene=planar)
    assert files.scene is None and not (tmp_path / "rep" / "scene.html").exists()
    text = files.index.read_text()
    assert "<iframe" not in text and 'id="verdict"' in text and files.figures


@pytest.mark.parametrize("terminal", [False, True])
def test_progress_lines_only_on_a_terminal(tmp_path, capsys, monkeypatch, terminal):
    """A slow step says so on a terminal; in a pipe or a log the output never depends on speed."""
    import sys

    from kalibrot_pin.cli import _calibrate, main
    from kalibrot_pin.data import perturb_model
    from kalibrot_pin.data.csv import write_measurements
    from kalibrot_pin.urdf import load_robot_chain

    chain = load_robot_chain("ur5")
    rng = np.random.default_rng(4)
    train, _ = _ur5_sets(perturb_model(chain.model, rng=rng), chain, rng, 40, 1)
    csv = write_measurements(tmp_path / "train.csv", train)
    monkeypatch.setattr(_calibrate, "PROGRESS_DELAY", 1e-9)  # every step is "slow"
    monkeypatch.setattr(sys.stderr, "isatty", lambda: terminal, raising=False)
    args = ["calibrate", "--robot", "ur5", "--data", str(csv), "--select", "off",
            "--result", str(tmp_path / "r.json")]  # fmt: skip
    assert main(args) == 0
    err = capsys.readouterr().err
    lines = [s for s in err.splitlines() if s.endswith(" ...") or " done in " in s]
    assert bool(lines) is terminal, err


def test_without_held_out_data_the_verdict_takes_the_selections_k_fold_figure():
    floor = math.sqrt(3) * NOISE
    selection = {"metric": "position_rms", "k": 5, "candidates": [
        {"name": "offsets", "score": 9 * floor, "chosen": False},
        {"name": "geometry", "score": 1.5 * floor, "chosen": True}]}  # fmt: skip
    d = _summary(None, selection=selection)
    d.pop("test")
    v = judge(d)
    assert v.ratios["position"] == pytest.approx(1.5)
    assert "5-fold held-out (the model selection's) position RMS" in v.text
    assert v.level == "close"
    d.pop("selection")
    assert "No held-out data" in judge(d).text  # nothing held out at all: said so

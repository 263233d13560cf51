"""Tests of the HTML report: files, tables, figures, scene, and a real browser.

How long a report takes is measured in ``benchmarks/``, never here.
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

pytest.importorskip("matplotlib")
pytest.importorskip("meshcat")

import browser  # noqa: E402

from kalibrot_pin.exceptions import OutputError, ProblemError  # noqa: E402
from kalibrot_pin.model import DHModel  # noqa: E402
from kalibrot_pin.report import result_dict, write_report  # noqa: E402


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
        result = calibrate(nominal, train, test=test, solver="qp", weights="unit")
    truth = dict(zip(nominal.parameter_names, true.vector, strict=True))
    return nominal, result, train, test, truth


@pytest.fixture(scope="module")
def report(calibrated, tmp_path_factory):
    _, result, train, test, truth = calibrated
    out = tmp_path_factory.mktemp("report") / "rep"
    return write_report(out, result, train, test, true_parameters=truth)


def _cells(html_text: str, table_class: str) -> list[list[str]]:
    m = re.search(rf'<table class="{table_class}">(.*?)</table>', html_text, re.S)
    assert m, f"no table {table_class}"
    rows = re.findall(r"<tr[^>]*>(.*?)</tr>", m.group(1), re.S)
    return [re.findall(r"<t[dh]>(.*?)</t[dh]>", r, re.S) for r in rows]


def test_report_files_and_tables(calibrated, report):
    _, result, _, _, _ = calibrated
    files = report
    out = files.index.parent
    text = files.index.read_text()
    expected = {
        "parameters", "parameter_errors", "convergence", "observability", "identification",
        "residuals_train", "residuals_test",
    }  # fmt: skip
    assert set(files.figures) == expected
    for name in expected:
        assert (out / f"{name}.png").stat().st_size > 1000
        assert (out / f"{name}.svg").read_text().lstrip().startswith("<?xml")
        assert f'src="{name}.png"' in text and f'href="{name}.svg"' in text
    srcs = re.findall(r'<img src="([^"]+)"', text)
    assert srcs and all((out / s).exists() for s in srcs)
    assert files.scene == out / "scene.html" and 'src="scene.html"' in text
    # summary: the solver and the iteration count of the result
    summary = dict((r[0], r[1]) for r in _cells(text, "summary")[1:])
    assert summary["solver"] == "qp" and summary["iterations"] == str(result.nit)
    # errors: train and test rows, RMS after is the result's, smaller than before
    errors = _cells(text, "errors")[1:]
    assert [r[0].split(" ")[0] for r in errors] == ["train", "test"]
    for row, report in zip(errors, (result.train_errors, result.test_errors), strict=True):
        before, after = float(row[1]), float(row[2])
        assert after == pytest.approx(report.position_rms * 1e3, rel=1e-3)
        assert before > 3 * after
    # one table row per parameter, held ones greyed out
    params = _cells(text, "parameters")
    assert len(params) - 1 == len(result.parameters)
    held = sum(1 for p in result.parameters if not p.estimated)
    assert text.count('<tr class="held">') == held
    assert set(files.timings) >= {"figures", "residuals", "scene", "total"}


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
    assert set(files.figures) == {"parameters", "convergence", "observability"}
    text = files.index.read_text()
    assert "<h2>Errors before and after calibration</h2>" in text
    # only "after" is known from the dict: the before columns are empty
    row = _cells(text, "errors")[1]
    assert row[1] == "&ndash;" and float(row[2]) == pytest.approx(
        result.train_errors.position_rms * 1e3, rel=1e-3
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
    assert "residuals_train" in files.figures and files.scene is not None
    row = _cells(files.index.read_text(), "errors")[1]
    rms = lambda r: np.sqrt(np.mean(np.sum(r**2, axis=1))) * 1e3  # noqa: E731
    assert float(row[1]) == pytest.approx(rms(before), rel=1e-3)
    assert float(row[2]) == pytest.approx(rms(after), rel=1e-3)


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


def test_report_shows_the_estimated_noise(calibrated, tmp_path):
    _, result, _, _, _ = calibrated
    d = result_dict(result)
    text = write_report(tmp_path / "plain", d).index.read_text()
    assert "noise estimated" not in text  # unit weights: nothing estimated
    d["variance_components"] = {"groups": ["position", "orientation"], "sigma": [1e-4, 2e-3],
                                "rounds": 3}  # fmt: skip
    rows = _cells(write_report(tmp_path / "auto", d).index.read_text(), "summary")
    row = [r for r in rows if r and r[0].startswith("noise estimated")]
    assert len(row) == 1 and "position" in row[0][1] and "(3 rounds)" in row[0][1]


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

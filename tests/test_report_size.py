"""The report's weak spots (issue 23 item 5): its size, its histograms, its 3-D scene.

* The report folder stays under 2 MB at any data size: at the demo's 300 configurations
  (a UR5 with its meshes) and at 20,000, where the scene draws a subsample of 1,000 and
  the page says so with the count.
* The residual histograms are readable at the page's width: shown unscaled (100 dpi, as
  wide as the page), fonts at least the body text (14 px), and "after" is no spike: before
  and after both spread over several bins (log axis), and each axis after calibration
  over its own bins.
* The 3-D scene: error segments lengthened by a factor the legend gives, so that they show
  (the demo's are 0.05 mm); buttons show one robot at a time (a real browser: the calibrated
  robot's orange is gone with ``#nominal``); the large sphere is in the legend.
"""

from __future__ import annotations

import base64
import re
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")
pytest.importorskip("meshcat")
umsgpack = pytest.importorskip("umsgpack")

import browser  # noqa: E402

from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements  # noqa: E402
from kalibrot_pin.geometry import matrix_from_rpy, transform  # noqa: E402
from kalibrot_pin.report import write_report  # noqa: E402
from kalibrot_pin.solvers import calibrate  # noqa: E402
from kalibrot_pin.urdf import load_robot_chain  # noqa: E402
from kalibrot_pin.viewer import urdf_scene_robots  # noqa: E402

LIMIT = 2_000_000  # [bytes] the report folder, at any data size
NOISE = 5e-5  # the demo's: 0.05 mm per coordinate
BODY_PX = 14.0  # the report's body text [px]


def _demo_sets(n_train: int, n_test: int, seed: int = 7):
    """The demo's UR5, tracker and marker: (chain, train, test)."""
    rng = np.random.default_rng(seed)
    chain = load_robot_chain("ur5")
    true = perturb_model(chain.model, rng=rng)
    frame = transform(matrix_from_rpy(np.array([0.02, -0.03, 2.4])), np.array([2.1, -0.6, 0.35]))
    sets = [
        simulate_measurements(
            true,
            random_configurations(chain.model, m, rng),
            measurement_frame=frame,
            markers=[np.array([0.01, -0.02, 0.1])],
            noise_position=NOISE,
            rng=rng,
        )  # fmt: skip
        for m in (n_train, n_test)
    ]
    return chain, sets[0], sets[1]


def _report(tmp: Path, n_train: int, n_test: int):
    """The report as ``calibrate --report`` writes it: the URDF's meshes in the scene."""
    chain, train, test = _demo_sets(n_train, n_test)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(chain.model, train, test=test)
    nominal, calibrated = urdf_scene_robots(chain, result.model)
    files = write_report(tmp, result, train, test, chain=chain, nominal_scene=nominal,
                         calibrated_scene=calibrated)  # fmt: skip
    return result, train, test, files


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return _report(tmp_path_factory.mktemp("demo") / "report", 300, 100)


def _folder_size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def _commands(page: Path) -> list[dict]:
    text = page.read_text(encoding="utf-8")
    start = text.index("var kalibrotCommands = [")
    block = text[start : text.index("];", start)]
    return [
        umsgpack.unpackb(base64.b64decode(b)) for b in re.findall(r'"([A-Za-z0-9+/=]+)"', block)
    ]


def _positions(cmds: list[dict], path: str) -> np.ndarray:
    obj = next(d for d in cmds if d["type"] == "set_object" and d["path"] == path)
    pos = obj["object"]["geometries"][0]["data"]["attributes"]["position"]["array"]
    return np.frombuffer(getattr(pos, "data", pos), dtype=np.float32).reshape(-1, 3).astype(float)


def _triangles(cmds: list[dict], root: str) -> int:
    """The triangles of a robot's meshes in the scene (their index arrays)."""
    out = 0
    for d in cmds:
        if d["type"] == "set_object" and d["path"].startswith(f"/meshcat/{root}/visuals/"):
            for g in d["object"]["geometries"]:
                index = g.get("data", {}).get("index")
                if index is not None:
                    data = getattr(index["array"], "data", index["array"])
                    out += len(data) // (2 if index["type"] == "Uint16Array" else 4) // 3
    return out


# --------------------------------------------------------------------------- size
def test_the_demo_report_is_under_2_mb(demo):
    _, _, _, files = demo
    folder = files.index.parent
    assert _folder_size(folder) < LIMIT, {p.name: p.stat().st_size for p in folder.iterdir()}
    cmds = _commands(files.scene)
    # the meshes simplified to about 10,000 triangles per robot (the UR5's have 95,672)
    for root in ("nominal", "calibrated"):
        assert 5_000 < _triangles(cmds, root) <= 10_500
    # every configuration drawn (300 <= 1,000): no subsample to state
    assert len(_positions(cmds, "/meshcat/measurements/measured")) == 300
    assert "configurations drawn" not in files.index.read_text(encoding="utf-8")


def test_a_large_report_draws_a_subsample_and_says_so(tmp_path):
    result, train, _, files = _report(tmp_path / "report", 20_000, 2_000)
    folder = files.index.parent
    assert _folder_size(folder) < LIMIT, {p.name: p.stat().st_size for p in folder.iterdir()}
    cmds = _commands(files.scene)
    measured = _positions(cmds, "/meshcat/measurements/measured")
    assert measured.shape == (1000, 3)
    # the rows drawn are evenly spaced over the data: the first and the last among them
    T_root_sensor = np.linalg.inv(result.measurement_frame)
    world = train.points[:, 0] @ T_root_sensor[:3, :3].T + T_root_sensor[:3, 3]
    np.testing.assert_allclose(measured[0], world[0], atol=1e-5)
    np.testing.assert_allclose(measured[-1], world[-1], atol=1e-5)
    text = files.index.read_text(encoding="utf-8")
    assert "1,000 of 20,000 configurations drawn (evenly spaced rows)." in text
    assert "1,000 of 20,000 configurations drawn" in files.scene.read_text(encoding="utf-8")


# --------------------------------------------------------------------------- histograms
def _png_width(path: Path) -> int:
    with path.open("rb") as f:
        head = f.read(24)
    return struct.unpack(">I", head[16:20])[0]


def test_the_histograms_are_shown_unscaled_with_fonts_at_least_the_body_text(demo):
    result, train, test, files = demo
    text = files.index.read_text(encoding="utf-8")
    assert '<figure id="fig-residuals" class="wide">' in text
    width = _png_width(files.figures["residuals"][0])
    # as wide as the page shows it (figure.wide: 1180 px at most): drawn at its own size
    assert 900 <= width <= 1180
    max_width = re.search(r"figure\.wide \{ display: block; max-width: (\d+)px", text)
    assert max_width and width <= int(max_width.group(1))

    from kalibrot_pin import plots
    from kalibrot_pin.report._inputs import residual_pair

    (b, a), (_, h) = residual_pair(result, train), residual_pair(result, test)
    fig = plots.plot_residual_distributions(b, a, ["x", "y", "z"],
                                            units=[(1e3, "mm")] * 3, held_out=h)  # fmt: skip
    fig.canvas.draw()
    texts = [t for t in fig.findobj(lambda o: hasattr(o, "get_fontsize") and hasattr(o, "get_text"))
             if t.get_text().strip() and t.get_visible()]  # fmt: skip
    assert texts
    smallest = min(t.get_fontsize() for t in texts) * fig.dpi / 72.0  # [px] at the saved dpi
    assert smallest >= BODY_PX, [(t.get_text(), t.get_fontsize()) for t in texts][:5]


def _steps(fig, gid: str) -> np.ndarray:
    (patch,) = [p for ax in fig.axes for p in ax.patches if p.get_gid() == gid]
    return np.asarray(patch.get_data().values)


def test_after_calibration_is_no_spike(demo):
    """Before (4 mm) and after (0.05 mm) differ 50 times: both spread over bins."""
    result, train, test, _ = demo
    from kalibrot_pin import plots
    from kalibrot_pin.report._inputs import residual_pair

    (b, a), (_, h) = residual_pair(result, train), residual_pair(result, test)
    fig = plots.plot_residual_distributions(b, a, ["x", "y", "z"],
                                            units=[(1e3, "mm")] * 3, held_out=h)  # fmt: skip
    for gid in ("before", "after", "held-out", "after-x", "after-y", "after-z"):
        shares = _steps(fig, gid)
        assert np.count_nonzero(shares) >= 8, (gid, shares)
        assert shares.max() < 40.0, (gid, shares)  # no bin holds most of the set [%]
        assert shares.sum() == pytest.approx(100.0, abs=1.0)  # every value in a bin
    # the old figure's shared linear bins: "after" in one or two bins (the spike)
    old = plots.plot_residuals(b * 1e3, a * 1e3, ["x", "y", "z"], bins=25)
    after = [p for ax in old.axes for p in ax.patches if p.get_gid() == "after"][0]
    assert np.count_nonzero(after.get_data().values) <= 3


# --------------------------------------------------------------------------- the scene
def test_error_segments_are_lengthened_by_the_factor_the_legend_gives(demo):
    result, train, _, files = demo
    cmds = _commands(files.scene)
    measured = _positions(cmds, "/meshcat/measurements/measured")
    predicted = _positions(cmds, "/meshcat/measurements/predicted")
    seg = _positions(cmds, "/meshcat/measurements/errors").reshape(-1, 2, 3)
    page = files.scene.read_text(encoding="utf-8")
    m = re.search(r"error segments ×(\d+) \(drawn \1 times longer than the errors\)", page)
    assert m, "the legend gives the factor"
    factor = float(m.group(1))
    assert factor >= 100  # 0.05 mm errors in a 2 m scene
    np.testing.assert_allclose(seg[:, 0], measured, atol=1e-6)
    # (the points are float32: 1e-7 m at 2 m from the origin, lengthened with the segment)
    np.testing.assert_allclose(
        seg[:, 1] - seg[:, 0], factor * (predicted - measured), atol=factor * 2.5e-7
    )
    # long enough to show: the median segment beyond a point's diameter (2 % of the extent)
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    assert np.median(lengths) >= 0.006
    text = files.index.read_text(encoding="utf-8")
    assert f"drawn {factor:g} times longer than the errors (×{factor:g})" in text
    assert "large sphere: the measured point of the configuration shown" in page
    assert page.count('data-show="') == 3 and "kalibrotShow" in page  # both, nominal, calibrated


@pytest.mark.slow
def test_the_buttons_show_one_robot_at_a_time(demo, tmp_path):
    if browser.find_chromium() is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    from PIL import Image

    _, _, _, files = demo
    masks = {}
    for show in ("both", "nominal"):
        shot = tmp_path / f"{show}.png"
        url = files.scene.resolve().as_uri() + ("" if show == "both" else "#nominal")
        browser._run([1000, 750, 20000, f"--screenshot={shot}", url], 90.0)
        img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
        r, g, b = img[..., 0], img[..., 1], img[..., 2]
        masks[show] = (r > 150) & (r - b > 110) & (g > 0.25 * r) & (g < 0.8 * r)
    # where the calibrated robot (solid orange) is drawn with both robots shown
    ys, xs = np.nonzero(masks["both"])
    (x0, x1), (y0, y1) = (
        np.percentile(xs, [5, 95]).astype(int),
        np.percentile(ys, [5, 95]).astype(int),
    )
    orange = {k: int(m[y0:y1, x0:x1].sum()) for k, m in masks.items()}
    assert orange["both"] > 2000, orange
    # "#nominal" (the button's state at load): the orange robot is gone (a triad's axis stays)
    assert orange["nominal"] < orange["both"] / 5, orange


@pytest.mark.slow
def test_the_compact_animation_plays_as_meshcats_own(tmp_path):
    """The report's float32 animation (``compact``) ends where meshcat's key lists end, and
    not where it starts (a real browser plays both to their last frame)."""
    if browser.find_chromium() is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    from PIL import Image

    from kalibrot_pin.viewer import calibration_scene

    chain, data, _ = _demo_sets(10, 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = calibrate(chain.model, data)
    nominal, calibrated = urdf_scene_robots(chain, result.model)
    shots = {}
    for tag, options in (("first", {"play": False}), ("plain", {"play": True, "fps": 4.0}),
                         ("compact", {"play": True, "fps": 4.0, "compact": True})):  # fmt: skip
        scene = calibration_scene(nominal, calibrated, result, data, **options)
        page = scene.write_html(tmp_path / f"{tag}.html")
        png = browser.screenshot(page, tmp_path / f"{tag}.png", width=800, height=600)
        shots[tag] = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert np.abs(shots["plain"] - shots["first"]).mean() > 0.5  # the robots moved
    assert np.abs(shots["compact"] - shots["plain"]).mean() < 0.05  # to the same place
    plain = len(calibration_scene(nominal, calibrated, result, data).html())
    compact = len(calibration_scene(nominal, calibrated, result, data, compact=True).html())
    assert compact < plain

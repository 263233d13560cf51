"""An HTML report of a calibration: summary tables, figures (PNG + SVG) and the 3-D scene.

:func:`write_report` writes, into one directory::

    index.html          summary, errors before/after (train and test), parameter table,
                        observability, solver and timing; embeds the figures, links the scene
    parameters.png/svg  initial vs calibrated parameters with their bounds
    convergence.png/svg cost per iteration (log)
    observability.png/svg  observability indices per iteration
    identification.png/svg identification matrix (when available)
    residuals_train.png/svg (and residuals_test) residual histograms before / after
    parameter_errors.png/svg   when the true parameters are known (synthetic data)
    scene.html          self-contained meshcat scene (nominal grey, calibrated orange)

The inputs are duck-typed: ``result`` is a :class:`~kalibrot_pin.result.CalibrationResult`
or the dictionary of its ``to_dict()`` (keys ``parameters``, ``train``, ``test``,
``solver``, ``iterations``, ``message``, ``history``, ``observability``, ``rank``,
``timings``); missing keys leave out the matching part. Residuals before calibration
and the scene need the result object (or explicit ``residuals`` / robots).
"""

from __future__ import annotations

import html
import logging
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin._io import write_text_atomic
from kalibrot_pin.exceptions import OutputError

FloatArray = NDArray[np.float64]
logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReportFiles:
    """What :func:`write_report` wrote: the index page, the figures, the scene, timings [s]."""

    index: Path
    figures: dict[str, list[Path]] = field(default_factory=dict)
    scene: Path | None = None
    timings: dict[str, float] = field(default_factory=dict)


# --------------------------------------------------------------------------- inputs
def result_dict(result: Any) -> dict[str, Any]:
    """The plain dictionary of a result: ``result.to_dict()``, or ``result`` if a mapping."""
    if isinstance(result, Mapping):
        return dict(result)
    if hasattr(result, "to_dict"):
        return dict(result.to_dict())
    raise OutputError(
        f"`result` must be a CalibrationResult or its to_dict() mapping, got {type(result).__name__}"
    )


def _residual_pair(result: Any, data: Any) -> tuple[FloatArray, FloatArray] | None:
    """(before, after) residuals (M, c) of the nominal and calibrated models on ``data``."""
    problem = getattr(result, "problem", None)
    if data is None or problem is None or not hasattr(result, "residuals"):
        return None
    try:
        obs = problem.observations(data)
        before = problem.residuals(problem.initial_state(obs), obs)
        after = result.residuals(data)
    except Exception as err:  # a result of another layout: leave the figure out
        logger.warning("residuals not available for the report: %s", err)
        return None
    return np.asarray(before, dtype=float), np.asarray(after, dtype=float)


def _component_names(result: Any, c: int) -> list[str]:
    names = list(getattr(getattr(result, "problem", None), "component_names", ()) or ())
    if len(names) == c:
        return names
    n_markers = int(getattr(getattr(result, "problem", None), "n_markers", 0) or 0)
    if n_markers > 1 and len(names) >= 3 and c == 3 * n_markers + len(names) - 3:
        pos = [f"{a}{k + 1}" for k in range(n_markers) for a in "xyz"]
        return pos + names[3:]
    return [f"r{k + 1}" for k in range(c)]


def _error_stats(res: FloatArray, names: Sequence[str]) -> dict[str, float | None]:
    """Position RMS / max [m] and orientation RMS [rad] from residuals (M, c)."""
    pos_cols = [k for k, s in enumerate(names) if s[:1] in "xyz" and s[1:].isdigit() or s in "xyz"]
    out: dict[str, float | None] = {"position_rms": None, "max_position_error": None}
    if pos_cols and len(pos_cols) % 3 == 0:
        P = res[:, pos_cols].reshape(res.shape[0], -1, 3)
        d = np.linalg.norm(P, axis=2)
        out["position_rms"] = float(np.sqrt(np.mean(d**2)))
        out["max_position_error"] = float(d.max())
    rot = [k for k, s in enumerate(names) if s in ("rx", "ry", "rz")]
    out["orientation_rms"] = (
        float(np.sqrt(np.mean(np.sum(res[:, rot] ** 2, axis=1)))) if len(rot) == 3 else None
    )
    return out


# --------------------------------------------------------------------------- HTML helpers
def _fmt(v: Any, scale: float = 1.0, digits: int = 4) -> str:
    if v is None:
        return "&ndash;"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    try:
        x = float(v) * scale
    except (TypeError, ValueError):
        return html.escape(str(v))
    if not math.isfinite(x):
        return "&ndash;"
    return f"{x:.{digits}g}"


def _table(
    header: Sequence[str],
    rows: Sequence[Sequence[str]],
    cls: str = "",
    row_classes: Sequence[str] | None = None,
) -> str:
    head = "".join(f"<th>{h}</th>" for h in header)
    rc = list(row_classes) if row_classes is not None else [""] * len(rows)
    body = "\n".join(
        (f'<tr class="{k}">' if k else "<tr>") + "".join(f"<td>{c}</td>" for c in r) + "</tr>"
        for r, k in zip(rows, rc, strict=True)
    )
    klass = f' class="{cls}"' if cls else ""
    return f"<table{klass}><thead><tr>{head}</tr></thead><tbody>\n{body}\n</tbody></table>"


_CSS = """
body { font-family: sans-serif; margin: 24px auto; max-width: 1200px; color: #222; }
h1 { margin-bottom: 4px; } h2 { border-bottom: 1px solid #ccc; padding-bottom: 2px; }
table { border-collapse: collapse; margin: 8px 0 16px; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: right; }
th { background: #f0f0f0; } td:first-child, th:first-child { text-align: left; }
tr.held td { color: #999; } .ok { color: #1a7f37; } .bad { color: #c0392b; }
figure { display: inline-block; margin: 8px; vertical-align: top; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 12px; color: #555; }
iframe { width: 100%; height: 600px; border: 1px solid #ccc; }
"""


def _figure_html(name: str, caption: str) -> str:
    return (
        f'<figure id="fig-{name}"><a href="{name}.svg"><img src="{name}.png" '
        f'alt="{html.escape(caption)}"></a><figcaption>{html.escape(caption)} '
        f'(<a href="{name}.svg">SVG</a>)</figcaption></figure>'
    )


# --------------------------------------------------------------------------- the report
def write_report(
    directory: str | os.PathLike[str],
    result: Any,
    data: Any = None,
    test: Any = None,
    *,
    nominal_scene: Any = None,
    calibrated_scene: Any = None,
    scene: bool = True,
    true_parameters: Mapping[str, float] | None = None,
    residuals: Mapping[str, tuple[Any, Any]] | None = None,
    residual_components: Sequence[str] | None = None,
    title: str | None = None,
    force: bool = False,
) -> ReportFiles:
    """Write the HTML report of a calibration into ``directory``.

    Args:
        directory: Output directory (created if needed).
        result: A :class:`~kalibrot_pin.result.CalibrationResult`, or its ``to_dict()``.
        data: Training :class:`~kalibrot_pin.measurements.MeasurementSet` (residual plots,
            errors before calibration and the points of the scene need it).
        test: Optional test set (residual plots of the test set).
        nominal_scene: Nominal robot for the 3-D scene: a DHModel or a ``(pinocchio.Model,
            GeometryModel)`` pair (e.g. a URDF with meshes). Default: the result's nominal
            DH model.
        calibrated_scene: Calibrated robot for the scene (default: ``result.model``).
        scene: Write ``scene.html`` (needs robots: from the result object or given above).
        true_parameters: ``{name: true value}`` (synthetic data): adds the parameter-error
            figure and a column of the table.
        residuals: Explicit ``{"train": (before, after), "test": (before, after)}`` residuals
            (M, c) when ``result`` is a plain dictionary.
        residual_components: Names of the c residual columns (default from the problem).
        title: Page title (default ``"Calibration of <robot name>"``).
        force: Overwrite an existing report (``index.html``) in ``directory``.

    Returns:
        A :class:`ReportFiles` with the written paths and the time each part took.

    Raises:
        OutputError: ``directory`` is a file, or holds a report and ``force`` is False.
    """
    from kalibrot_pin import plots

    t_start = time.perf_counter()
    out = Path(directory)
    if out.exists() and not out.is_dir():
        raise OutputError(f"report directory {out} is an existing file")
    if (out / "index.html").exists() and not force:
        raise OutputError(f"{out / 'index.html'} exists; pass force=True to overwrite the report")
    summary = result_dict(result)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    figures: dict[str, list[Path]] = {}
    captions: dict[str, str] = {}

    def save(name: str, fig: Any, caption: str) -> None:
        figures[name] = plots.save_figure(fig, out / name, force=True)
        captions[name] = caption

    t0 = time.perf_counter()
    params = list(summary.get("parameters") or [])
    shown = [p for p in params if p.get("estimated") or p.get("identifiable")] or params
    if shown:
        names = [str(p["name"]) for p in shown]
        init = np.array([float(p["initial"]) for p in shown])
        fin = np.array([float(p["final"]) for p in shown])
        lo = np.array([_nan(p.get("lower"), -np.inf) for p in shown])
        hi = np.array([_nan(p.get("upper"), np.inf) for p in shown])
        has_bounds = bool(np.any(np.isfinite(lo) | np.isfinite(hi)))
        tru = None
        if true_parameters is not None:
            tru = np.array([float(true_parameters.get(s, np.nan)) for s in names])
        ax = plots.plot_parameters(
            names, init, fin, tru, lo if has_bounds else None, hi if has_bounds else None,
            relative=True, title="Calibrated change of the parameters (bounds in red)",
            groups=[str(p.get("joint") or plots.parameter_group(str(p["name"]))) for p in shown],
        )  # fmt: skip
        save("parameters", ax, "Change of each estimated parameter from its initial value")
        known = np.isfinite(tru) if tru is not None else np.zeros(len(names), dtype=bool)
        if tru is not None and known.any():
            ax = plots.plot_parameter_errors(
                [s for s, k in zip(names, known, strict=True) if k],
                fin[known], tru[known], initial=init[known],
            )  # fmt: skip
            save("parameter_errors", ax, "Parameter errors against the true values")
    history = list(summary.get("history") or [])
    costs = [summary.get("initial_cost")] + [h.get("cost") for h in history]
    costs_arr = np.array([np.nan if c is None else float(c) for c in costs])
    if np.isfinite(costs_arr).sum() >= 1:
        label = str(summary.get("solver", "cost"))
        save("convergence", plots.plot_convergence({label: costs_arr}), "Cost per iteration")
    obs_hist = [h.get("observability") for h in history if h.get("observability")]
    if obs_hist:
        keys = [
            k for k in ("log_o1", "o2", "o3", "o4") if all(o.get(k) is not None for o in obs_hist)
        ]
        series = {k: [float(o[k]) for o in obs_hist] for k in keys}
        if series:
            ax = plots.plot_observability(series)
            save("observability", ax, "Observability indices per iteration")
    base = getattr(result, "base", None)
    if base is not None and getattr(base, "K", None) is not None:
        ax = plots.plot_identification_matrix(base.K, list(base.names))
        save("identification", ax, "Identification matrix (black: non-zero)")
    timings["figures"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    res_pairs: dict[str, tuple[FloatArray, FloatArray]] = {}
    if residuals is not None:
        for key, (b, a) in residuals.items():
            res_pairs[key] = (np.asarray(b, dtype=float), np.asarray(a, dtype=float))
    else:
        for key, ds in (("train", data), ("test", test)):
            pair = _residual_pair(result, ds)
            if pair is not None:
                res_pairs[key] = pair
    stats_before: dict[str, dict[str, float | None]] = {}
    comps: list[str] = []
    for key, (b, a) in res_pairs.items():
        comps = (
            list(residual_components)
            if residual_components
            else _component_names(result, b.shape[1])
        )
        position = [k for k, s in enumerate(comps) if s[:1] in "xyz"]
        scale, unit = (1e3, "mm") if len(position) == len(comps) else (1.0, "m or rad")
        fig = plots.plot_residuals(
            b, a, comps, scale=scale, unit=unit, title=f"Residuals on the {key} set"
        )
        save(f"residuals_{key}", fig, f"Residuals before / after calibration ({key} set)")
        stats_before[key] = _error_stats(b, comps)
        if summary.get(key) is None:
            summary[key] = {"n_samples": int(a.shape[0]), **_error_stats(a, comps)}
    timings["residuals"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    scene_path: Path | None = None
    if scene:
        scene_path = _write_scene(out, result, data, nominal_scene, calibrated_scene, title)
    timings["scene"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    name = (
        summary.get("model", {}).get("name") if isinstance(summary.get("model"), Mapping) else None
    )
    page_title = title or f"Calibration of {name or 'the robot'}"
    text = _index_html(page_title, summary, stats_before, captions, scene_path, true_parameters)
    index = write_text_atomic(out / "index.html", text, force=True)
    timings["index"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    logger.info("report written to %s in %.2f s", index, timings["total"])
    return ReportFiles(index=index, figures=figures, scene=scene_path, timings=timings)


def _nan(v: Any, default: float) -> float:
    return default if v is None else float(v)


def _write_scene(
    out: Path, result: Any, data: Any, nominal: Any, calibrated: Any, title: str | None
) -> Path | None:
    from kalibrot_pin import _se3
    from kalibrot_pin.viewer import show_calibration

    problem = getattr(result, "problem", None)
    if nominal is None:
        nominal = getattr(problem, "model", None)
    if calibrated is None:
        calibrated = getattr(result, "model", None)
    if nominal is None and calibrated is None:
        logger.info("no robot model for the 3-D scene (pass nominal_scene=...); skipped")
        return None
    if nominal is None:
        nominal, calibrated = calibrated, None
    options: dict[str, Any] = {}
    if data is not None:
        options["q"] = data.q
        options["measured"] = data.points if data.points.shape[1] else None
        if hasattr(result, "predict") and data.points.shape[1]:
            try:
                options["predicted"] = result.predict(data)
            except Exception as err:  # a result of another layout
                logger.warning("predictions not available for the scene: %s", err)
        T_sensor_world = getattr(result, "measurement_frame", None)
        if T_sensor_world is not None:
            options["measurement_frame"] = _se3.inverse(np.asarray(T_sensor_world, dtype=float))
    scene = show_calibration(
        nominal, calibrated, title=title or "kalibrot-pin calibration", **options
    )
    return scene.write_html(out / "scene.html", force=True)


def _index_html(
    title: str,
    s: dict[str, Any],
    before: dict[str, dict[str, float | None]],
    captions: dict[str, str],
    scene: Path | None,
    true_parameters: Mapping[str, float] | None,
) -> str:
    parts = [f"<h1>{html.escape(title)}</h1>"]
    ok = s.get("success")
    status = (
        ""
        if ok is None
        else (
            '<span class="ok">converged</span>' if ok else '<span class="bad">not converged</span>'
        )
    )
    parts.append(f"<p>{status} {html.escape(str(s.get('message', '')))}</p>")
    timings = s.get("timings") or {}
    rows = [
        ["solver", html.escape(str(s.get("solver", "")))],
        ["iterations", _fmt(s.get("iterations"))],
        [
            "cost (initial &rarr; final)",
            f"{_fmt(s.get('initial_cost'))} &rarr; {_fmt(s.get('cost'))}",
        ],
        ["rank", _fmt(s.get("rank"))],
        [
            "not identifiable (held)",
            html.escape(", ".join(s.get("unidentifiable") or [])) or "&ndash;",
        ],
        ["solve time [s]", _fmt(timings.get("total"))],
    ]
    vc = s.get("variance_components")
    if isinstance(vc, Mapping) and vc.get("sigma"):
        noise = ", ".join(
            f"{html.escape(str(g))} {_fmt(v)}"
            for g, v in zip(vc.get("groups") or [], vc.get("sigma") or [], strict=False)
        )
        rows.append(
            [
                "noise estimated from the residuals (auto weights)",
                f"{noise} ({_fmt(vc.get('rounds'))} rounds)",
            ]
        )
    parts += ["<h2>Summary</h2>", _table(["", "value"], rows, "summary")]

    err_rows = []
    for key in ("train", "test"):
        after = s.get(key)
        if after is None and key not in before:
            continue
        after = after or {}
        b = before.get(key, {})
        n = after.get("n_samples")
        err_rows.append([
            f"{key} ({_fmt(n)} samples)" if n is not None else key,
            _fmt(b.get("position_rms"), 1e3), _fmt(after.get("position_rms"), 1e3),
            _fmt(b.get("max_position_error"), 1e3), _fmt(after.get("max_position_error"), 1e3),
            _fmt(b.get("orientation_rms"), 180 / math.pi),
            _fmt(after.get("orientation_rms"), 180 / math.pi),
        ])  # fmt: skip
    if err_rows:
        header = [
            "set", "position RMS before [mm]", "position RMS after [mm]", "max before [mm]",
            "max after [mm]", "rotation RMS before [deg]", "rotation RMS after [deg]",
        ]  # fmt: skip
        parts += [
            "<h2>Errors before and after calibration</h2>",
            _table(header, err_rows, "errors"),
        ]

    obs = s.get("observability")
    if isinstance(obs, Mapping) and obs:
        labels = {"log_o1": "log O1", "o2": "O2 (condition number)", "o3": "O3 (min singular value)",
                  "o4": "O4 (noise amplification)", "n_params": "parameters"}  # fmt: skip
        rows = [[labels.get(k, html.escape(str(k))), _fmt(v)] for k, v in obs.items()]
        parts += [
            "<h2>Observability (final)</h2>",
            _table(["index", "value"], rows, "observability"),
        ]

    params = s.get("parameters") or []
    if params:
        header = ["parameter", "joint", "initial", "final", "change", "std", "estimated",
                  "identifiable", "lower", "upper"]  # fmt: skip
        if true_parameters is not None:
            header.append("true")
        rows = []
        for p in params:
            change = None
            if p.get("final") is not None and p.get("initial") is not None:
                change = float(p["final"]) - float(p["initial"])
            row = [
                html.escape(str(p.get("name"))), html.escape(str(p.get("joint", ""))),
                _fmt(p.get("initial"), digits=6), _fmt(p.get("final"), digits=6),
                _fmt(change, digits=3), _fmt(p.get("std"), digits=3), _fmt(p.get("estimated")),
                _fmt(p.get("identifiable")), _fmt(p.get("lower")), _fmt(p.get("upper")),
            ]  # fmt: skip
            if true_parameters is not None:
                row.append(_fmt(true_parameters.get(str(p.get("name"))), digits=6))
            rows.append(row)
        parts += [
            "<h2>Parameters</h2>",
            "<p>Metres and radians. Held parameters (not estimated) are grey.</p>",
            _table(
                header, rows, "parameters", ["" if p.get("estimated") else "held" for p in params]
            ),
        ]

    if captions:
        parts.append("<h2>Figures</h2>")
        parts += [_figure_html(name, cap) for name, cap in captions.items()]
    if scene is not None:
        parts += [
            "<h2>3-D scene</h2>",
            f'<p><a href="{scene.name}">Open the 3-D scene</a> (nominal robot grey, calibrated '
            "orange, measured points green, predictions purple, errors red; the page works "
            "offline; the Animations folder of its controls steps through the data).</p>",
            f'<iframe src="{scene.name}" loading="lazy" title="3-D scene"></iframe>',
        ]
    body = "\n".join(parts)
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"{body}\n</body>\n</html>\n"
    )


__all__ = ["ReportFiles", "result_dict", "write_report"]

""":func:`write_report`: the figures (PNG + SVG), the 3-D scene and the page, into one directory."""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kalibrot_pin.exceptions import OutputError, ProblemError
from kalibrot_pin.files import OutputTransaction, joined
from kalibrot_pin.report._html import _index_html
from kalibrot_pin.report._inputs import (
    FloatArray,
    _component_names,
    _error_stats,
    _nan,
    _residual_pair,
    result_dict,
)

logger = logging.getLogger("kalibrot_pin.report")  # one logger for the package, as before


@dataclass(frozen=True)
class ReportFiles:
    """What :func:`write_report` wrote: the index page, the figures, the scene, timings [s]."""

    index: Path
    figures: dict[str, list[Path]] = field(default_factory=dict)
    scene: Path | None = None
    timings: dict[str, float] = field(default_factory=dict)


def write_report(
    directory: str | os.PathLike[str],
    result: Any,
    data: Any = None,
    test: Any = None,
    *,
    nominal_scene: Any = None,
    calibrated_scene: Any = None,
    scene: bool = True,
    true_parameters: Mapping[str, float] | Any = None,
    residuals: Mapping[str, tuple[Any, Any]] | None = None,
    residual_components: Sequence[str] | None = None,
    title: str | None = None,
    force: bool = False,
    transaction: OutputTransaction | None = None,
) -> ReportFiles:
    """Write the HTML report of a calibration into ``directory``, all files or none.

    The report is built in a temporary folder next to ``directory`` and renamed into place
    when complete (see :class:`~kalibrot_pin.files.OutputTransaction`): a failure leaves no
    half-written report and the previous one intact.

    Args:
        directory: Output directory: a new path (its parents are created) or an empty
            folder. An existing report needs ``force``.
        result: A :class:`~kalibrot_pin.results.result.CalibrationResult`, or its ``to_dict()``.
        data: Training :class:`~kalibrot_pin.data.measurements.MeasurementSet` (residual plots,
            errors before calibration and the points of the scene need it).
        test: Optional test set (residual plots of the test set).
        nominal_scene: Nominal robot for the 3-D scene: a DHModel or a ``(pinocchio.Model,
            GeometryModel)`` pair (e.g. a URDF with meshes). Default: the result's nominal
            DH model.
        calibrated_scene: Calibrated robot for the scene (default: ``result.model``).
        scene: Write ``scene.html`` (needs robots: from the result object or given above).
        true_parameters: The true values (synthetic data): ``{name: value}``, an array
            (N,) over the result's ``parameter_names``, or a DHModel (its
            ``parameter_names`` and ``vector``). Adds the parameter-error figure and a
            column of the table.
        residuals: Explicit ``{"train": (before, after), "test": (before, after)}`` residuals
            (M, c) when ``result`` is a plain dictionary.
        residual_components: Names of the c residual columns (default from the problem).
        title: Page title (default ``"Calibration of <robot name>"``).
        force: Replace a report written earlier into ``directory`` by kalibrot-pin: its
            files (those named in its manifest ``.kalibrot-output.json``) are replaced or
            removed, any other file in the folder is kept. A folder that kalibrot-pin did
            not write (e.g. your own ``convergence.png`` and ``scene.html``, with or
            without an ``index.html``) is never written into, even with ``force``.
        transaction: Write within this :class:`~kalibrot_pin.files.OutputTransaction`
            (committed by its owner with the other outputs) instead of on its own.

    Returns:
        A :class:`ReportFiles` with the written paths (in ``directory``) and the time each
        part took.

    Raises:
        OutputError: ``directory`` is a file; it is not empty and ``force`` is False; it
            holds files kalibrot-pin did not write; it is being written by another run; or
            it cannot be written.
        ProblemError: ``true_parameters`` is an array of another length than the result's
            parameters.
    """
    t_start = time.perf_counter()
    final = Path(directory)
    summary = result_dict(result)
    true_parameters = _true_values(true_parameters, summary)  # before any file is written
    with joined(transaction) as tx:
        tx.ensure_directory(final, label="report directory", force=force, parents=True)
        out = tx.temporary(final)  # reserved, before any work; renamed to `final` at commit
        try:
            written = _write_files(
                out,
                summary,
                result,
                data,
                test,
                nominal_scene=nominal_scene,
                calibrated_scene=calibrated_scene,
                scene=scene,
                true_parameters=true_parameters,
                residuals=residuals,
                residual_components=residual_components,
                title=title,
            )
        except OSError as err:  # a full disk: name the report, not its temporary folder
            cause = err.__cause__ if isinstance(err.__cause__, OSError) else err
            reason = cause.strerror or str(cause)
            raise OutputError(f"{tx.describe(final)}: cannot be written ({reason})") from err
    index, figures, scene_path, timings = written

    def moved(p: Path) -> Path:
        return final / p.relative_to(out)

    timings["total"] = time.perf_counter() - t_start
    logger.info("report written to %s in %.2f s", final, timings["total"])
    return ReportFiles(
        index=moved(index),
        figures={k: [moved(p) for p in v] for k, v in figures.items()},
        scene=None if scene_path is None else moved(scene_path),
        timings=timings,
    )


def _write_files(
    out: Path,
    summary: dict[str, Any],
    result: Any,
    data: Any,
    test: Any,
    *,
    nominal_scene: Any,
    calibrated_scene: Any,
    scene: bool,
    true_parameters: Mapping[str, float] | None,
    residuals: Mapping[str, tuple[Any, Any]] | None,
    residual_components: Sequence[str] | None,
    title: str | None,
) -> tuple[Path, dict[str, list[Path]], Path | None, dict[str, float]]:
    """The report's files, written into the (temporary) folder ``out``."""
    from kalibrot_pin import plots

    timings: dict[str, float] = {}
    figures: dict[str, list[Path]] = {}
    captions: dict[str, str] = {}

    def save(name: str, fig: Any, caption: str) -> None:
        figures[name] = plots.save_figure(fig, out / name, force=False)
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
        ax = plots.plot_identification_matrix(base)  # its K_display, as its expressions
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
    index = out / "index.html"
    index.write_text(text, encoding="utf-8")  # the folder is renamed into place when complete
    timings["index"] = time.perf_counter() - t0
    return index, figures, scene_path, timings


def _true_values(true: Any, summary: Mapping[str, Any]) -> dict[str, float] | None:
    """``true_parameters`` as ``{name: value}``: from a mapping, a DHModel or an array (N,)."""
    if true is None:
        return None
    if isinstance(true, Mapping):
        return {str(k): float(v) for k, v in true.items()}
    if hasattr(true, "parameter_names") and hasattr(true, "vector"):  # a DHModel
        return dict(zip(true.parameter_names, map(float, true.vector), strict=True))
    names = [str(p["name"]) for p in summary.get("parameters") or []]
    try:
        values = np.asarray(true, dtype=float)
    except (TypeError, ValueError) as err:
        raise ProblemError(f"`true_parameters` must be numbers: {err}") from err
    if values.shape != (len(names),):
        raise ProblemError(
            f"`true_parameters` has shape {values.shape}; expected ({len(names)},), one value "
            "per name of the result's parameter_names, a {name: value} mapping or a DHModel"
        )
    return dict(zip(names, map(float, values), strict=True))


def _write_scene(
    out: Path, result: Any, data: Any, nominal: Any, calibrated: Any, title: str | None
) -> Path | None:
    from kalibrot_pin.geometry import se3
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
            options["measurement_frame"] = se3.inverse(np.asarray(T_sensor_world, dtype=float))
    scene = show_calibration(
        nominal, calibrated, title=title or "kalibrot-pin calibration", **options
    )
    return scene.write_html(out / "scene.html")

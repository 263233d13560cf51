""":func:`write_report`: the figures (each rendered once), the 3-D scene and the page."""

from __future__ import annotations

import logging
import math
import os
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kalibrot_pin.exceptions import KalibrotError, KalibrotWarning, OutputError, ProblemError
from kalibrot_pin.files import OutputTransaction, joined
from kalibrot_pin.report._html import PageParts, index_html, scene_words
from kalibrot_pin.report._inputs import (
    FloatArray,
    ParameterView,
    SingularValues,
    component_names,
    configuration_errors,
    error_stats,
    errors_before,
    fixed_point_errors,
    held_in_words,
    parameter_views,
    residual_pair,
    result_dict,
    singular_values,
)
from kalibrot_pin.report._numbers import display_unit
from kalibrot_pin.report._verdict import judge, noise_levels

logger = logging.getLogger("kalibrot_pin.report")  # one logger for the package, as before

RESIDUALS_WIDTH = 11.6
"""Width [in] of the residuals figure: at 100 dpi as wide as the page shows it, unscaled."""

FIGURE_FORMATS: tuple[str, ...] = ("png",)
"""Default formats of the figures: PNG only (dense plots; an SVG of them is larger and
slower and shows nothing more); pass ``figure_formats=("png", "svg")`` for vector copies."""

SCENE_OPTIONS: dict[str, Any] = {
    "max_points": 1000,
    "max_triangles": 10_000,
    "max_frames": 30,
    "dots": True,
    "error_scale": "auto",
    "compact": True,
}
"""The report's 3-D scene: at most 1,000 configurations drawn (30 of them animated), each
robot's meshes simplified to about 10,000 triangles and the animation packed as float32, so that the
folder stays under 2 MB at any data size (the scene's page alone holds 0.85 MB of
three.js); points as shaded dots, the error segments drawn long enough to see (the factor
in its legend). ``view`` draws everything."""

CAPTIONS: dict[str, str] = {
    "parameters": "Change of each estimated parameter from its nominal value (lengths in mm, "
    "angles in degrees; the sockets' and planes' positions are in the table); whiskers ±2σ: a bar whose whiskers cross zero did not change "
    "significantly; a red triangle marks a bound that stopped the parameter.",
    "parameter_errors": "Estimate minus the true value (simulated data), whiskers ±2σ: about "
    "95 % of the whiskers should cross zero.",
    "configuration_errors": "Each dot is one held-out configuration; with a model as good as "
    "the sensor about 95 % of them lie below the dashed line (from the noise level σ the fit "
    "estimated); red dots are configurations worth a look.",
    "residuals": "Left: the error of each configuration (the length of its residual, log "
    "scale) before (grey) and after (orange) calibration on the training set, after on the "
    "held-out set (blue, dashed), and the noise level the fit estimated (green, dotted): "
    "after, close to the noise and the same on both sets. Right: each axis' residual after "
    "calibration on its own scale (training solid, held-out dashed): narrow and centred on "
    "zero.",
    "convergence": "Cost per iteration (log scale): a steep drop, then flat, means the "
    "solver converged.",
    "singular_values": "What the data can see: one bar per direction in parameter space "
    "(singular values of the column-scaled Jacobian); red bars under the dashed rank "
    "threshold are combinations the data cannot see (the parameters held above).",
    "identification": "The combinations: each row is an estimated parameter that stands for "
    "the black cells of its row (itself and the held parameters it absorbs); the data see "
    "each row only as a whole.",
}
"""One line per figure: how to read it."""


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
    chain: Any = None,
    others: Sequence[tuple[Any, str]] = (),
    kfold: Mapping[str, Any] | None = None,
    nominal_scene: Any = None,
    calibrated_scene: Any = None,
    scene: bool = True,
    true_parameters: Mapping[str, float] | Any = None,
    residuals: Mapping[str, tuple[Any, Any]] | None = None,
    residual_components: Sequence[str] | None = None,
    title: str | None = None,
    figure_formats: Sequence[str] = FIGURE_FORMATS,
    progress: Callable[[str], None] | None = None,
    force: bool = False,
    transaction: OutputTransaction | None = None,
) -> ReportFiles:
    """Write the HTML report of a calibration into ``directory``, all files or none.

    The first screen of ``index.html`` answers: did it work and how good is the model
    against the sensor's noise (the verdict line), the errors before and after, what changed
    in the URDF (joint origins in mm and degrees with 1-sigma std; with a bare DH model the
    DH changes) and what the data could not tell. Below: the figures, each with a caption,
    the parameter table in mm and degrees, the solver's figures and the 3-D scene. See
    ``docs/visualization.md``.

    The report is built in a temporary folder next to ``directory`` and renamed into place
    when complete (see :class:`~kalibrot_pin.files.OutputTransaction`): a failure leaves no
    half-written report and the previous one intact.

    Args:
        directory: Output directory: a new path (its parents are created) or an empty
            folder. An existing report needs ``force``.
        result: A :class:`~kalibrot_pin.results.result.CalibrationResult`, or its ``to_dict()``.
        data: Training :class:`~kalibrot_pin.data.measurements.MeasurementSet` (residual plots,
            errors before calibration, the singular values and the points of the scene).
        test: Optional held-out set (its residuals and its errors per configuration).
        chain: The :class:`~kalibrot_pin.urdf.URDFChain` the calibration started from: the
            first screen then lists the URDF joint-origin changes (and the marker links
            ``--out`` adds) with their std; without it, the DH parameter changes.
        others: The other chains of a tree calibration (``calibrate --sensor`` or
            ``--tip A,B``): ``(URDFChain, chain name)`` pairs, the chain name that of the
            problem (``"sensor"``, the branch's tip); their joint-origin changes follow
            the main chain's, as the export writes them.
        kfold: The ``kfold`` part of RESULT.json (``calibrate --kfold``): its held-out RMS
            stands in for a test set, and the verdict warns when its check fired.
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
        figure_formats: File formats of each figure; the first is embedded in the page.
        progress: Called with a short label (``"figures"``, ``"3-D scene"``, ``"page"``) as
            each part starts, e.g. to print progress; the library itself only logs.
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
    formats = tuple(str(f).lower() for f in figure_formats) or FIGURE_FORMATS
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
                chain=chain,
                others=others,
                kfold=kfold,
                nominal_scene=nominal_scene,
                calibrated_scene=calibrated_scene,
                scene=scene,
                true_parameters=true_parameters,
                residuals=residuals,
                residual_components=residual_components,
                title=title,
                formats=formats,
                progress=progress or (lambda _label: None),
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


# ----------------------------------------------------------------------------- the parts
@dataclass
class _Residuals:
    pairs: dict[str, tuple[FloatArray, FloatArray]] = field(default_factory=dict)
    components: list[str] = field(default_factory=list)


def _residuals(
    result: Any,
    data: Any,
    test: Any,
    explicit: Mapping[str, tuple[Any, Any]] | None,
    names: Sequence[str] | None,
) -> _Residuals:
    out = _Residuals()
    if explicit is not None:
        for key, (b, a) in explicit.items():
            out.pairs[key] = (np.asarray(b, dtype=float), np.asarray(a, dtype=float))
    else:
        for key, ds in (("train", data), ("test", test)):
            pair = residual_pair(result, ds)
            if pair is not None:
                out.pairs[key] = pair
    if out.pairs:
        c = next(iter(out.pairs.values()))[0].shape[1]
        out.components = list(names) if names else component_names(result, c)
    return out


def _component_units(names: Sequence[str], summary: Mapping[str, Any]) -> list[tuple[float, str]]:
    """(scale, display unit) of each residual component: mm, deg, quaternion or none."""
    log = "rx" in list(summary.get("weight_components") or []) or any(
        n in ("rx", "ry", "rz") for n in names
    )
    return [_component_unit(n, log) for n in names]


def _component_unit(name: str, log: bool) -> tuple[float, str]:
    """(scale, display unit) of one residual component (``log``: rotation vectors)."""
    if name[:1] in "xyz" and (name[1:].isdigit() or not name[1:]):
        return display_unit("m")
    if name in ("rx", "ry", "rz") and log:
        return display_unit("rad")
    return (1.0, "quaternion" if name.startswith("q") else "")


def _markers(
    result: Any, chain: Any, params: Sequence[ParameterView]
) -> list[tuple[str, str, Sequence[float], Sequence[float] | None]]:
    from kalibrot_pin.urdf import MARKER_LINK_PREFIX

    markers = list(getattr(result, "markers", ()) or ())
    by_name = {p.name: p for p in params}
    out: list[tuple[str, str, Sequence[float], Sequence[float] | None]] = []
    for k, T in enumerate(markers):
        xyz = np.asarray(T, dtype=float)[:3, 3] * 1e3
        stds = [getattr(by_name.get(f"marker{k + 1}_{a}"), "std", None) for a in "xyz"]
        std = [float(v) for v in stds if v is not None]
        out.append(
            (f"{MARKER_LINK_PREFIX}{k + 1}", str(chain.tip_link), [float(v) for v in xyz],
             std if len(std) == 3 else None)
        )  # fmt: skip
    return out


def _origin_changes(
    result: Any, chain: Any, others: Sequence[tuple[Any, str]] = ()
) -> tuple[Any, ...] | None:
    if chain is None or getattr(result, "model", None) is None:
        return None
    from kalibrot_pin.urdf import calibration_origin_changes

    names = getattr(result, "covariance_names", None)
    try:
        extra = [
            (other, result.state.chain_model(name), _chain_names(result, name, names))
            for other, name in others
        ]
        return calibration_origin_changes(
            chain,
            result.model,
            covariance=getattr(result, "covariance", None),
            covariance_names=names,
            others=extra,
        )
    except Exception as err:  # another chain than the result's: no table rather than none
        logger.warning("URDF changes not available for the report: %s", err)
        return None


def _chain_names(result: Any, chain: str, names: Sequence[str] | None) -> list[str] | None:
    """The covariance's names in chain ``chain``'s own terms (d1, base_x, tool_x).

    The others are prefixed with ``"/"``, which no chain's names have.
    """
    if names is None:
        return None
    from kalibrot_pin.model import BASE_TOOL_NAMES
    from kalibrot_pin.problem import base_block, dh_block, tool_block

    layout = result.state.layout
    own: dict[str, str] = {}
    for block, mine in (
        (dh_block(chain), result.state.chain_model(chain).parameter_names),
        (base_block(chain), BASE_TOOL_NAMES[:6]),
        (tool_block(chain), BASE_TOOL_NAMES[6:]),
    ):
        own.update(zip(layout[block].names, mine, strict=True))
    return [own.get(n, "/" + n) for n in names]


def _errors_before(
    summary: dict[str, Any], result: Any, data: Any, test: Any, res: _Residuals, *, explicit: bool
) -> dict[str, Any]:
    """The nominal model's errors per set; the residuals' figures fill what is missing.

    A set the summary has no errors for gets those of its residuals after calibration.
    """
    before: dict[str, Any] = {} if explicit else errors_before(result, data, test)
    for key, (b, a) in res.pairs.items():
        before.setdefault(key, error_stats(b, res.components))
        if summary.get(key) is None:
            summary[key] = {"n_samples": int(a.shape[0]), **error_stats(a, res.components)}
    return before


def _n_equations(result: Any, data: Any) -> int | None:
    """Training equations E of a sensor's problem on ``data`` (None: let the verdict count)."""
    problem = getattr(result, "problem", None)
    if problem is None or data is None or getattr(problem, "sensor", None) is None:
        return None
    return int(np.count_nonzero(problem.row_weights)) * int(data.n_samples)


def _default_title(summary: Mapping[str, Any]) -> str:
    """``Calibration of <the model's name>``."""
    model = summary.get("model")
    name = model.get("name") if isinstance(model, Mapping) else None
    return f"Calibration of {name or 'the robot'}"


def _write_files(
    out: Path,
    summary: dict[str, Any],
    result: Any,
    data: Any,
    test: Any,
    *,
    chain: Any,
    others: Sequence[tuple[Any, str]],
    kfold: Mapping[str, Any] | None,
    nominal_scene: Any,
    calibrated_scene: Any,
    scene: bool,
    true_parameters: Mapping[str, float] | None,
    residuals: Mapping[str, tuple[Any, Any]] | None,
    residual_components: Sequence[str] | None,
    title: str | None,
    formats: tuple[str, ...],
    progress: Callable[[str], None],
) -> tuple[Path, dict[str, list[Path]], Path | None, dict[str, float]]:
    """The report's files, written into the (temporary) folder ``out``."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    res = _residuals(result, data, test, residuals, residual_components)
    before = _errors_before(summary, result, data, test, res, explicit=residuals is not None)
    params = parameter_views(result, summary)
    sv = singular_values(result, data)
    changes = _origin_changes(result, chain, others)
    markers = _markers(result, chain, params) if changes is not None else []
    verdict = judge(summary, kfold=kfold, n_equations=_n_equations(result, data))
    timings["inputs"] = time.perf_counter() - t0

    progress("figures")
    t0 = time.perf_counter()
    figures, captions = _figures(
        out, summary, result, params, res, sv, true_parameters, test, formats
    )
    timings["figures"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    drawn = None
    if scene:
        progress("3-D scene")
        drawn = _write_scene(out, result, data, nominal_scene, calibrated_scene, title)
    scene_path = None if drawn is None else drawn[0]
    timings["scene"] = time.perf_counter() - t0

    progress("page")
    t0 = time.perf_counter()
    parts = PageParts(
        title=title or _default_title(summary),
        summary=summary,
        verdict=verdict,
        before=before,
        parameters=params,
        held=held_in_words(summary),
        origin_changes=changes,
        markers=markers,
        captions=captions,
        figure_files={k: [p.name for p in v] for k, v in figures.items()},
        scene=scene_path,
        scene_words=[] if drawn is None else scene_words(drawn[1]),
        true_parameters=true_parameters,
    )
    index = out / "index.html"
    index.write_text(index_html(parts), encoding="utf-8")  # the folder is renamed when complete
    timings["index"] = time.perf_counter() - t0
    return index, figures, scene_path, timings


def _sheet(
    width: float,
    height: float,
    *,
    left: float = 0.75,
    right: float = 0.15,
    bottom: float = 0.5,
    top: float = 0.35,
    hspace: float = 0.0,
    wspace: float = 0.0,
) -> Any:
    """A Figure (inches) with fixed margins [in] instead of a layout engine.

    Matplotlib's constrained layout measures every text twice per figure: fixed margins,
    chosen per figure for its labels, make the figures several times cheaper to draw.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    fig.subplots_adjust(
        left=left / width, right=1.0 - right / width, bottom=bottom / height,
        top=1.0 - top / height, hspace=hspace, wspace=wspace,
    )  # fmt: skip
    return fig


def _name_margin(names: Sequence[str]) -> float:
    """Height [in] of parameter names written vertically at 7 pt (about 0.06 in a character)."""
    return 0.2 + 0.062 * max((len(n) for n in names), default=4)


@dataclass
class _Figures:
    """The figures saved so far (in page order) and their captions."""

    out: Path
    formats: tuple[str, ...]
    files: dict[str, list[Path]] = field(default_factory=dict)
    captions: dict[str, str] = field(default_factory=dict)

    def save(self, name: str, fig: Any) -> None:
        """Save figure ``name`` once in every format (nothing when ``fig`` is None)."""
        if fig is None:
            return
        from kalibrot_pin import plots

        self.files[name] = plots.save_figure(
            fig, self.out / name, formats=self.formats, dpi=100, force=False
        )
        self.captions[name] = CAPTIONS[name]


def _figures(
    out: Path,
    summary: Mapping[str, Any],
    result: Any,
    params: Sequence[ParameterView],
    res: _Residuals,
    sv: SingularValues | None,
    truth: Mapping[str, float] | None,
    test: Any,
    formats: tuple[str, ...],
) -> tuple[dict[str, list[Path]], dict[str, str]]:
    """Each figure built and saved once (in ``formats``), with its caption, in page order."""
    figures = _Figures(out, formats)
    for name, fig in _parameter_figures(result, params, truth):
        figures.save(name, fig)
    figures.save("configuration_errors", _configuration_errors_figure(summary, result, res, test))
    figures.save("residuals", _residuals_figure(summary, res))
    figures.save("convergence", _convergence_figure(summary))
    figures.save("singular_values", _singular_values_figure(sv))
    figures.save("identification", _identification_figure(result))
    return figures.files, figures.captions


def _parameter_figures(
    result: Any, params: Sequence[ParameterView], truth: Mapping[str, float] | None
) -> list[tuple[str, Any]]:
    """The change of each estimated parameter and, with the true values, its error."""
    est = [p for p in params if p.estimated and not p.nuisance]  # sockets, planes: the table
    known, errors = _truth_errors(est, truth)
    groups = _short_groups(result, params)
    out = []
    for name, shown, values, title, ylabel in (
        ("parameters", est, [p.change for p in est], "Change of each estimated parameter",
         "change"),
        ("parameter_errors", known, errors, "Estimate minus the true value", "error"),
    ):  # fmt: skip
        if shown:
            bounds = [p.at_bound for p in shown] if name == "parameters" else None
            out.append((name, _change_figure(shown, values, bounds, groups, title, ylabel)))
    return out


def _truth_errors(
    est: Sequence[ParameterView], truth: Mapping[str, float] | None
) -> tuple[list[ParameterView], list[float]]:
    """The parameters whose true value is known, and estimate minus truth (display units)."""
    if truth is None:
        return [], []
    known = [p for p in est if p.name in truth]
    return known, [p.final - float(truth[p.name]) * p.scale for p in known]


def _change_figure(
    shown: Sequence[ParameterView],
    values: Sequence[float],
    at_bound: Sequence[int] | None,
    groups: Mapping[str, str],
    title: str,
    ylabel: str,
) -> Any:
    """Bars of ``values`` (display units) with ±2σ whiskers, one panel per unit."""
    from kalibrot_pin import plots

    units = [p.unit for p in shown]
    n_panels = len(set(units))
    widest = max(units.count(u) for u in set(units))
    margin = _name_margin([p.name for p in shown])
    fig = _sheet(max(6.0, 0.22 * widest + 1.2), (1.9 + margin + 0.3) * n_panels + 0.35,
                 bottom=margin, top=0.6, hspace=(margin + 0.3) / 1.9)  # fmt: skip
    return plots.plot_parameter_changes(
        [p.name for p in shown],
        values,
        [np.nan if p.std is None else p.std for p in shown],
        units,
        at_bound=at_bound,
        groups=[groups.get(p.name, "") for p in shown],
        fig=fig,
        title=title,
        ylabel=ylabel,
    )


def _held_out_errors(result: Any, res: _Residuals, test: Any) -> dict[str, FloatArray]:
    """Per held-out configuration: the sensor's errors, else the distances to the sockets."""
    if "test" in res.pairs:
        return configuration_errors(res.pairs["test"][1], res.components)
    if test is None:
        return {}
    fp = fixed_point_errors(result, test)
    return {"fixed_point": fp} if fp is not None and fp.size else {}


def _configuration_errors_figure(
    summary: Mapping[str, Any], result: Any, res: _Residuals, test: Any
) -> Any:
    """The error per held-out configuration against the noise level (None: no held-out)."""
    errs = _held_out_errors(result, res, test)
    if not errs:
        return None
    return _configuration_figure(errs, noise_levels(summary), res.components, summary)


def _residuals_figure(summary: Mapping[str, Any], res: _Residuals) -> Any:
    """Residual distributions before / after, per unit (None without residuals)."""
    pair = res.pairs.get("train") or res.pairs.get("test")
    if pair is None:
        return None
    from kalibrot_pin import plots

    b, a = pair
    held = res.pairs["test"][1] if "train" in res.pairs and "test" in res.pairs else None
    units = _component_units(res.components, summary)
    rows = len({u for _, u in units})
    fig = _sheet(RESIDUALS_WIDTH, 3.9 * rows + 0.55, left=0.85, right=0.25, bottom=0.7,
                 top=0.8, hspace=1.05 / 3.0, wspace=0.24)  # fmt: skip
    label = "training" if "train" in res.pairs else "held-out"
    noise = noise_levels(summary)
    by_unit = {"mm": noise.get("position"), "deg": noise.get("orientation")}
    return plots.plot_residual_distributions(
        b, a, res.components, units=units, held_out=held, fig=fig,
        noise={u: s for u, s in by_unit.items() if s is not None},
        title=f"Residuals ({label} set) before and after calibration",
    )  # fmt: skip


def _convergence_figure(summary: Mapping[str, Any]) -> Any:
    """The cost per iteration (None with fewer than two finite costs)."""
    history = list(summary.get("history") or [])
    costs = [summary.get("initial_cost")] + [h.get("cost") for h in history]
    costs_arr = np.array([np.nan if c is None else float(c) for c in costs])
    if np.isfinite(costs_arr).sum() < 2:
        return None
    from kalibrot_pin import plots

    label = str(summary.get("solver", "cost"))
    ax = _sheet(5.0, 3.0).add_subplot()
    return plots.plot_convergence({label: costs_arr}, ax=ax)


def _singular_values_figure(sv: SingularValues | None) -> Any:
    """The singular values as bars against the rank threshold (None without them)."""
    if sv is None or not sv.values.size:
        return None
    from kalibrot_pin import plots

    ax = _sheet(6.0, 3.0, left=0.7).add_subplot()
    return plots.plot_singular_values(sv.values, sv.threshold, ax=ax)


def _identification_figure(result: Any) -> Any:
    """The combinations the data see (None when every parameter stands for itself)."""
    sub = _combinations(result)
    if sub is None:
        return None
    from kalibrot_pin import plots

    K, row_names, col_names = sub
    bottom, left = _name_margin(col_names), _name_margin(row_names)
    w, h = 0.28 * len(col_names), 0.28 * len(row_names)
    ax = _sheet(max(w + left + 0.3, 3.5), h + bottom + 0.45, left=left, bottom=bottom,
                right=0.3, top=0.45).add_subplot()  # fmt: skip
    return plots.plot_identification_matrix(
        K, col_names, row_names=row_names, ax=ax, title="Combinations the data see"
    )


def _identification_matrix(result: Any) -> tuple[FloatArray, list[str], Any] | None:
    """The result's identification matrix K (N, N), its names and its independent mask."""
    base = getattr(result, "base", None)
    K = getattr(base, "K_display", None)  # without a fitted geometry's small cross-terms
    if K is None:
        K = getattr(base, "K", None)
    if K is None:
        return None
    K = np.asarray(K, dtype=float)
    names = list(getattr(base, "names", ()))
    independent = np.asarray(getattr(base, "independent", np.ones(len(names), bool)), bool)
    if K.shape != (len(names), len(names)):
        return None
    return K, names, independent


def _combinations(result: Any) -> tuple[FloatArray, list[str], list[str]] | None:
    """The part of the identification matrix K with the combinations: (K_sub, rows, columns).

    Rows: the identifiable parameters that stand for a combination (a non-zero entry in a
    held parameter's column); columns: those parameters and the held ones they combine.
    None when every requested parameter is identifiable on its own.
    """
    found = _identification_matrix(result)
    if found is None:
        return None
    K, names, independent = found
    if independent.all():
        return None
    dep = ~independent
    rows = np.array(
        [i for i in np.flatnonzero(independent) if np.any(np.abs(K[i, dep]) > 1e-8)], dtype=int
    )
    if not rows.size:
        return None
    cols = np.array(sorted({int(j) for i in rows for j in np.flatnonzero(np.abs(K[i]) > 1e-8)}))
    return K[np.ix_(rows, cols)], [names[i] for i in rows], [names[j] for j in cols]


def _short_groups(result: Any, params: Sequence[ParameterView]) -> dict[str, str]:
    """Short group labels of the parameter figures: joint numbers, ``frame``, ``marker 1``."""
    model = getattr(result, "model", None)
    joints = list(getattr(model, "joint_names", ()) or ())
    out = {}
    for p in params:
        if p.joint in joints:
            out[p.name] = str(joints.index(p.joint) + 1)
        elif p.joint.startswith("measurement_frame"):
            out[p.name] = "frame"
        else:
            out[p.name] = p.joint.replace("marker", "marker ") if p.joint else ""
    return out


def _panel(
    key: str, noise: Mapping[str, float], k_markers: int
) -> tuple[float | None, dict[str, Any]]:
    """The noise level and the options of one panel of the configuration errors."""
    if key == "position":
        more = " (RMS over markers)" if k_markers > 1 else ""
        return noise.get("position"), {"scale": 1e3, "unit": "mm", "dof": 3 * k_markers,
                                       "ylabel": "position error" + more}  # fmt: skip
    if key == "orientation":
        return noise.get("orientation"), {"scale": 180.0 / math.pi, "unit": "deg", "dof": 3,
                                          "ylabel": "rotation error"}  # fmt: skip
    return noise.get("fixed_point"), {"scale": 1e3, "unit": "mm", "dof": 3,
                                      "ylabel": "distance to socket"}  # fmt: skip


def _configuration_figure(
    errs: Mapping[str, FloatArray],
    noise: Mapping[str, float],
    components: Sequence[str],
    summary: Mapping[str, Any],
) -> Any:
    from kalibrot_pin import plots

    keys = [k for k in ("position", "orientation", "fixed_point") if k in errs]
    if "orientation" in keys and "rx" not in list(summary.get("weight_components") or []):
        keys.remove("orientation")  # quaternion residuals: no angle per configuration
    fig = _sheet(6.0, 2.3 * len(keys) + 0.45, top=0.35, bottom=0.45, hspace=0.35)
    axes = fig.subplots(len(keys), 1, squeeze=False)[:, 0]
    k_markers = max(1, sum(1 for c in components if c[:1] == "x"))
    for ax, key in zip(axes, keys, strict=True):
        sigma, options = _panel(key, noise, k_markers)
        plots.plot_configuration_errors(errs[key], sigma, ax=ax, title=None, **options)
    fig.suptitle("Error per held-out configuration against the noise level")
    return fig


def _scene_robots(result: Any, nominal: Any, calibrated: Any) -> tuple[Any, Any] | None:
    """(nominal, calibrated) robots of the scene: given, else the result's; None: no robot."""
    if nominal is None:
        nominal = getattr(getattr(result, "problem", None), "model", None)
    if calibrated is None:
        calibrated = getattr(result, "model", None)
    if nominal is None and calibrated is None:
        return None
    if nominal is None:
        return calibrated, None
    return nominal, calibrated


def _show_options(result: Any, data: Any) -> dict[str, Any]:
    """The data options of :func:`~kalibrot_pin.viewer.show_calibration` (no problem)."""
    from kalibrot_pin.geometry import se3

    if data is None:
        return {}
    options: dict[str, Any] = {"q": data.q}
    options["measured"] = data.points if data.points.shape[1] else None
    if hasattr(result, "predict") and data.points.shape[1]:
        try:
            options["predicted"] = result.predict(data)
        except Exception as err:  # a result of another layout
            logger.warning("predictions not available for the scene: %s", err)
    T_sensor_world = getattr(result, "measurement_frame", None)
    if T_sensor_world is not None:
        options["measurement_frame"] = se3.inverse(np.asarray(T_sensor_world, dtype=float))
    return options


def _write_scene(
    out: Path, result: Any, data: Any, nominal: Any, calibrated: Any, title: str | None
) -> tuple[Path, Any] | None:
    """``scene.html`` (:data:`SCENE_OPTIONS`) and the scene; None: no robot, or no scene."""
    from kalibrot_pin.viewer import calibration_scene, show_calibration

    robots = _scene_robots(result, nominal, calibrated)
    if robots is None:
        logger.info("no robot model for the 3-D scene (pass nominal_scene=...); skipped")
        return None
    nominal, calibrated = robots
    title = title or "kalibrot-pin calibration"
    of_result = data is not None and getattr(result, "problem", None) is not None
    options = {**SCENE_OPTIONS, "title": title}
    try:
        if of_result:  # the view's scene: `view --result`
            scene = calibration_scene(nominal, calibrated, result, data, **options)
        else:
            scene = show_calibration(nominal, calibrated, **options, **_show_options(result, data))
    except KalibrotError as err:  # e.g. robots that do not take these joint columns
        warnings.warn(f"the report has no 3-D scene: {err}", KalibrotWarning, stacklevel=3)
        return None
    return scene.write_html(out / "scene.html"), scene

"""The report's page, ``index.html``: the first screen, the figures and the tables.

The first screen answers four questions: did it work and how good is the model against
the sensor's noise (the verdict line, ``#verdict``, and its warnings), the errors before
and after (``table.errors``), what changed in the URDF (``table.urdf-changes``: joint
origins in mm and degrees with their 1-sigma std; for a bare DH model
``table.dh-changes``) and what the data could not tell (``ul.held``). Below it: the
figures with a one-line caption each, the parameter table in mm and degrees, the solver's
figures and the 3-D scene.
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kalibrot_pin.report._inputs import ParameterView, metric_words
from kalibrot_pin.report._model import compliance_html, selection_html
from kalibrot_pin.report._numbers import (
    DEFAULT_DECIMALS,
    decimals_for,
    fixed,
    significant,
    with_std,
)
from kalibrot_pin.report._verdict import Verdict

_RAD2DEG = 180.0 / math.pi
WIDE = ("residuals",)
"""Figures shown across the page at their own size (100 dpi, as wide as the page)."""


@dataclass
class PageParts:
    """What :func:`index_html` puts on the page (built by :mod:`kalibrot_pin.report._write`).

    Attributes:
        title: Page title.
        summary: The result's dictionary (``to_dict()``), errors after calibration included.
        verdict: The verdict line.
        before: ``{"train": ErrorReport dict, "test": ...}`` of the nominal model.
        parameters: The parameter rows in display units.
        held: What was held and why (sentences, names in backticks).
        origin_changes: The URDF joint-origin changes (``OriginChange``), or None.
        markers: Added marker links: (name, parent link, xyz [mm], std [mm] or None).
        captions: Figure name -> caption (in page order).
        figure_files: Figure name -> file names (the first is embedded).
        scene: The scene file, or None.
        scene_words: What the scene draws besides the legend (:func:`scene_words`).
        true_parameters: ``{name: true value}`` [SI], or None.
    """

    title: str
    summary: dict[str, Any]
    verdict: Verdict
    before: dict[str, Any] = field(default_factory=dict)
    parameters: list[ParameterView] = field(default_factory=list)
    held: list[str] = field(default_factory=list)
    origin_changes: Sequence[Any] | None = None
    markers: list[tuple[str, str, Sequence[float], Sequence[float] | None]] = field(
        default_factory=list
    )
    captions: dict[str, str] = field(default_factory=dict)
    figure_files: dict[str, list[str]] = field(default_factory=dict)
    scene: Path | None = None
    scene_words: list[str] = field(default_factory=list)
    true_parameters: Mapping[str, float] | None = None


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


def _code(text: str) -> str:
    """Escape ``text`` and turn its `backticked` names into ``<code>``."""
    return re.sub(r"`([^`]*)`", r"<code>\1</code>", html.escape(text))


_CSS = """
body { font-family: system-ui, sans-serif; margin: 12px auto; max-width: 1240px; color: #222;
       font-size: 14px; }
h1 { margin: 0 0 6px; font-size: 22px; } h1 small { font-size: 13px; color: #666; }
h2 { font-size: 16px; border-bottom: 1px solid #ccc; padding-bottom: 2px; margin: 14px 0 6px; }
table { border-collapse: collapse; margin: 4px 0 10px; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 2px 7px; text-align: right; white-space: nowrap; }
th { background: #f0f0f0; } td:first-child, th:first-child { text-align: left; }
tr.held td { color: #888; } tr.added td { color: #555; font-style: italic; }
tr.chosen td { font-weight: 600; background: #eef7ee; } tr.nominal td { color: #555; }
table.selection th { white-space: normal; max-width: 170px; }
table.selection td:nth-child(2), table.selection th:nth-child(2) { white-space: normal;
  text-align: left; min-width: 220px; max-width: 360px; }
p.chosen { margin: 4px 0; } p.worse { color: #9a3412; font-weight: 600; margin: 4px 0; }
p.geometric { margin: 4px 0; }
.verdict { font-size: 15px; padding: 8px 12px; border-radius: 4px; margin: 6px 0; }
.verdict.good { background: #e6f4ea; border-left: 6px solid #1a7f37; }
.verdict.close { background: #fff6e0; border-left: 6px solid #d4a017; }
.verdict.poor, .verdict.failed { background: #fdecea; border-left: 6px solid #c0392b; }
.verdict.unknown { background: #eef2f7; border-left: 6px solid #6b7c93; }
ul.warnings { margin: 4px 0; padding-left: 20px; color: #9a3412; }
.first { display: flex; gap: 24px; flex-wrap: wrap; align-items: flex-start; }
.first > section { flex: 1 1 420px; } .first > section#errors { flex: 0 1 auto; }
ul.held { margin: 4px 0; padding-left: 18px; } ul.held li { margin-bottom: 3px; }
p.note { font-size: 12px; color: #555; margin: 2px 0 4px; }
code { font-size: 12px; background: #f4f4f4; padding: 0 2px; }
figure { display: inline-block; margin: 8px; vertical-align: top; max-width: 600px; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figure.wide { display: block; max-width: 1180px; }
figcaption { font-size: 12px; color: #444; } figure.wide figcaption { font-size: 14px; }
iframe { width: 100%; height: 600px; border: 1px solid #ccc; }
"""


# ----------------------------------------------------------------------------- first screen
def _verdict_html(v: Verdict) -> str:
    mark = {"good": "✔", "close": "●", "poor": "✘", "failed": "✘", "unknown": "?"}[v.level]
    parts = [f'<p id="verdict" class="verdict {v.level}"><strong>{mark}</strong> '
             f"{html.escape(v.text)}</p>"]  # fmt: skip
    if v.warnings:
        items = "".join(f"<li>{html.escape(w)}</li>" for w in v.warnings)
        parts.append(f'<ul id="warnings" class="warnings">{items}</ul>')
    return "\n".join(parts)


_SENSOR_COLUMNS: tuple[tuple[str, str, float, str], ...] = (
    ("position_rms", "position RMS", 1e3, "mm"),
    ("max_position_error", "max", 1e3, "mm"),
    ("orientation_rms", "rotation RMS", _RAD2DEG, "deg"),
)
"""The sensor's columns of the errors table: (key, words, SI -> display scale, unit)."""


def _error_columns() -> list[tuple[str, str, float, str]]:
    """The sensor's columns, then one per metric of the registered measurement types [mm]."""
    metrics = [(key, words, 1e3, "mm") for key, words in metric_words().items()]
    return [*_SENSOR_COLUMNS, *metrics]


def _figure(report: Any, key: str) -> Any:
    """A figure of an error report (``ErrorReport.to_dict()``): its own key or a metric's."""
    if not isinstance(report, Mapping):
        return None
    return report.get(key) if key in report else (report.get("metrics") or {}).get(key)


def _errors_row(
    name: str, after: Any, before: Any, columns: Sequence[tuple[str, str, float, str]]
) -> str:
    """One set's row: its name (configurations), then before / after per column."""
    n = after.get("n_samples") if isinstance(after, Mapping) else None
    row = [f"{name} ({n})" if n is not None else name]
    for key, _, scale, _ in columns:
        row += [significant(_figure(before, key), scale=scale),
                significant(_figure(after, key), scale=scale)]  # fmt: skip
    return "<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>"


def _error_sets(
    summary: Mapping[str, Any], before: Mapping[str, Any]
) -> list[tuple[str, Any, Any]]:
    """(set, its report after, its report before) of ``train`` and ``test``, those there are."""
    return [
        (k, summary.get(k) or {}, before.get(k) or {})
        for k in ("train", "test")
        if summary.get(k) is not None or k in before
    ]


def _shown(sets: Sequence[tuple[str, Any, Any]], key: str) -> bool:
    """Whether a report of some set, before or after, has the figure ``key``."""
    return any(_figure(a, key) is not None or _figure(b, key) is not None for _, a, b in sets)


def _errors_html(summary: Mapping[str, Any], before: Mapping[str, Any]) -> str:
    sets = _error_sets(summary, before)
    if not sets:
        return ""
    used = [c for c in _error_columns() if _shown(sets, c[0])]
    top = '<th rowspan="2">set (configurations)</th>' + "".join(
        f'<th colspan="2">{html.escape(label)} [{unit}]</th>' for _, label, _, unit in used
    )
    sub = "<th>before</th><th>after</th>" * len(used)
    rows = [_errors_row(k, after, b, used) for k, after, b in sets]
    return (
        f'<table class="errors"><thead><tr>{top}</tr><tr>{sub}</tr></thead><tbody>\n'
        + "\n".join(rows)
        + "\n</tbody></table>"
    )


def _scaled(value: float | None, scale: float) -> float | None:
    return None if value is None else float(value) * scale


def _zero_offset_cell(c: Any) -> str:
    """A joint's zero offset ± std: mm for a prismatic joint, deg otherwise, or a dash."""
    if c.zero_offset is None:
        return "&ndash;"
    if c.type == "prismatic":
        return with_std(c.zero_offset * 1e3, _scaled(c.zero_offset_std, 1e3), "mm") + " mm"
    return with_std(math.degrees(c.zero_offset), _scaled(c.zero_offset_std, _RAD2DEG), "deg")


def _origin_row(c: Any) -> list[str]:
    """A joint-origin change: joint, dx, dy, dz [mm], rotation [deg], zero offset."""
    ts = c.translation_std
    cells = [
        with_std(float(c.translation[i]) * 1e3, None if ts is None else float(ts[i]) * 1e3, "mm")
        for i in range(3)
    ]
    rot = with_std(math.degrees(c.rotation_angle), _scaled(c.rotation_std, _RAD2DEG), "deg")
    return [html.escape(c.joint), *cells, rot, _zero_offset_cell(c)]


def _marker_row(
    name: str, parent: str, xyz: Sequence[float], std: Sequence[float] | None
) -> list[str]:
    """An added marker link: its joint, dx, dy, dz [mm] (no rotation, no offset)."""
    cells = [
        with_std(float(xyz[i]), None if std is None else float(std[i]), "mm") for i in range(3)
    ]
    return [f"{html.escape(name)}_joint (added link on {html.escape(parent)})", *cells,
            "&ndash;", "&ndash;"]  # fmt: skip


def _urdf_html(changes: Sequence[Any], markers: Sequence[Any]) -> str:
    rows = [_origin_row(c) for c in changes] + [_marker_row(*m) for m in markers]
    if not rows:
        return "<p>No joint origin changed.</p>"
    classes = [""] * len(changes) + ["added"] * len(markers)
    header = ["joint", "dx [mm]", "dy [mm]", "dz [mm]", "rotation [deg]", "zero offset [deg]"]
    return _table(header, rows, "urdf-changes", classes)


_DH_COLUMNS: dict[str, str] = {
    "d": "&Delta;d [mm]",
    "theta": "&Delta;&theta; [deg]",
    "a": "&Delta;a [mm]",
    "alpha": "&Delta;&alpha; [deg]",
    "beta": "&Delta;&beta; [deg]",
}
"""The DH parameter kinds, in the table's order, and their column headers."""


def _dh_by_joint(params: Sequence[ParameterView]) -> dict[str, dict[str, ParameterView]]:
    """The estimated DH parameters by joint and kind (``d``, ``theta``, ...)."""
    by_joint: dict[str, dict[str, ParameterView]] = {}
    for p in params:
        m = re.fullmatch(r"(d|theta|a|alpha|beta)(\d+)", p.name)
        if m and p.estimated:
            by_joint.setdefault(p.joint or m.group(2), {})[m.group(1)] = p
    return by_joint


def _dh_html(params: Sequence[ParameterView]) -> str:
    """Per joint, the changes of the estimated DH parameters (no URDF to show)."""
    by_joint = _dh_by_joint(params)
    used = [k for k in _DH_COLUMNS if any(k in v for v in by_joint.values())]
    if not used:
        return "<p>No DH parameter was estimated.</p>"
    header = ["joint"] + [_DH_COLUMNS[k] for k in used]
    rows = [
        [html.escape(joint)]
        + [with_std(ps[k].change, ps[k].std, ps[k].unit) if k in ps else "&ndash;" for k in used]
        for joint, ps in by_joint.items()
    ]
    return _table(header, rows, "dh-changes")


def _n_samples(summary: Mapping[str, Any], key: str) -> Any:
    """The configurations of the ``train`` or ``test`` errors (None if not there)."""
    rep = summary.get(key)
    return rep.get("n_samples") if isinstance(rep, Mapping) else None


def _subtitle(summary: Mapping[str, Any]) -> str:
    """The solver, and the training / held-out configurations."""
    n_train, n_test = _n_samples(summary, "train"), _n_samples(summary, "test")
    sub = [str(summary.get("solver", ""))]
    if n_train is not None:
        sub.append(f"{n_train} training" + (f" / {n_test} held-out" if n_test else "")
                   + " configurations")  # fmt: skip
    return " · ".join(sub)


def _changes_html(parts: PageParts) -> str:
    """What changed: the URDF's joint origins, or (a bare DH model) the DH parameters."""
    if parts.origin_changes is not None:
        return (
            '<section id="urdf"><h2>What changed in the URDF</h2><p class="note">Joint '
            "<code>&lt;origin&gt;</code>s, in each joint's parent link frame, ± one standard "
            "deviation (1σ). Rotation: the origin's rotation change (for a revolute joint, the "
            "tilt of its axis); zero offset: the turn about the joint's own axis (the joint "
            "reads q where it used to read q + offset). <code>kalibrot-pin diff</code> prints "
            "the same from two URDF files.</p>"
            + _urdf_html(parts.origin_changes, parts.markers)
            + "</section>"
        )
    return (
        '<section id="dh"><h2>What changed in the DH model</h2><p class="note">Per joint, '
        "the change of each estimated DH parameter, ± one standard deviation (1σ).</p>"
        + _dh_html(parts.parameters)
        + "</section>"
    )


def _first_screen(parts: PageParts) -> str:
    s = parts.summary
    out = [f"<h1>{html.escape(parts.title)} <small>{html.escape(_subtitle(s))}</small></h1>",
           _verdict_html(parts.verdict)]  # fmt: skip
    selection = selection_html(s)  # the model the data support: next to the verdict
    if selection:
        out.append(selection)
    errors = _errors_html(s, parts.before)
    held = (
        '<ul class="held">' + "".join(f"<li>{_code(h)}</li>" for h in parts.held) + "</ul>"
        if parts.held
        else "<p>Nothing: every requested parameter was estimated.</p>"
    )
    out.append('<div class="first">')
    if errors:
        out.append(f'<section id="errors"><h2>Errors before and after calibration</h2>{errors}'
                   "</section>")  # fmt: skip
    out.append(f'<section id="held"><h2>What the data could not tell</h2>{held}</section>')
    out.append("</div>")
    out.append(_changes_html(parts))
    compliance = compliance_html(s)  # what the URDF cannot hold, after what it does
    if compliance:
        out.append(compliance)
    return "\n".join(out)


# ----------------------------------------------------------------------------- the rest
def _figures_html(parts: PageParts) -> str:
    if not parts.captions:
        return ""
    out = ["<h2>Figures</h2>"]
    for name, caption in parts.captions.items():
        files = parts.figure_files.get(name) or [f"{name}.png"]
        alt = html.escape(caption)
        others = "".join(f' (<a href="{f}">{f.rsplit(".", 1)[-1].upper()}</a>)' for f in files[1:])
        wide = ' class="wide"' if name in WIDE else ""
        out.append(
            f'<figure id="fig-{name}"{wide}><img src="{files[0]}" alt="{alt}">'
            f"<figcaption>{alt}{others}</figcaption></figure>"
        )
    return "\n".join(out)


def _determined_as(p: ParameterView) -> str:
    """How the fit determined a parameter: held, through a base parameter, or itself."""
    if not p.estimated:
        return "held (see above)"
    if p.stands_for:
        return f"<code>{html.escape(p.stands_for)}</code>"
    return "itself"


def _parameter_row(p: ParameterView, truth: Mapping[str, float] | None) -> list[str]:
    """A row of the parameter table (display units; the true value when known)."""
    d = p.std
    dec = decimals_for(d, DEFAULT_DECIMALS.get(p.unit, 4))
    bound = {-1: "at lower bound", 1: "at upper bound"}.get(p.at_bound, "")
    row = [
        html.escape(p.name), html.escape(p.joint), p.unit, fixed(p.initial, dec),
        fixed(p.final, dec), with_std(p.change, d, p.unit) if p.estimated else "0",
        "yes" if p.estimated else "no", _determined_as(p), bound,
    ]  # fmt: skip
    if truth is not None:
        t = truth.get(p.name)
        row.append("&ndash;" if t is None else fixed(float(t) * p.scale, dec))
    return row


def _structural_note(parameters: Sequence[ParameterView]) -> str:
    """The rows left out of the table: not part of this calibration."""
    structural = [p.name for p in parameters if p.structural]
    if not structural:
        return ""
    return (
        f'<p class="note">Not part of this calibration (not estimated, unchanged; in '
        f"RESULT.json): {html.escape(', '.join(structural))}.</p>"
    )


def _parameters_html(parts: PageParts) -> str:
    params = [p for p in parts.parameters if not p.structural]
    if not params:
        return ""
    header = ["parameter", "joint / object", "unit", "initial", "final", "change ± 1σ",
              "estimated", "determined as", "bound"]  # fmt: skip
    truth = parts.true_parameters
    if truth is not None:
        header.append("true")
    rows = [_parameter_row(p, truth) for p in params]
    classes = ["" if p.estimated else "held" for p in params]
    return (
        '<h2>Parameters</h2><p class="note">Lengths in mm, angles in degrees (pose and '
        "rotation parameters: translation and rotation-vector components); each change is "
        "rounded to two significant digits of its standard deviation.</p>"
        + _table(header, rows, "parameters", classes)
        + _structural_note(parts.parameters)
    )


def _noise_row(s: Mapping[str, Any]) -> list[str] | None:
    """The noise levels the fit estimated (σ per coordinate and group), or None."""
    vc = s.get("variance_components")
    if not (isinstance(vc, Mapping) and vc.get("sigma")):
        return None
    units = {"position": (1e3, "mm"), "orientation": (_RAD2DEG, "deg")}
    log = "rx" in list(s.get("weight_components") or [])
    noise = []
    for g, v in zip(vc.get("groups") or [], vc.get("sigma") or [], strict=False):
        scale, unit = units.get(str(g), (1e3, "mm"))
        if str(g) == "orientation" and not log:
            scale, unit = 1.0, "(quaternion)"
        noise.append(f"{html.escape(str(g))} {significant(v, scale=scale)} {unit}")
    return [
        "noise estimated from the residuals (σ per coordinate)",
        f"{', '.join(noise)} ({significant(vc.get('rounds'), 3)} rounds)",
    ]


def _outliers_row(s: Mapping[str, Any]) -> list[str] | None:
    """The CSV rows of the outliers (the first ten), or None."""
    outliers = s.get("outliers") or []
    if not outliers:
        return None
    shown = ", ".join(str(o.get("row")) for o in outliers[:10])
    more = "" if len(outliers) <= 10 else f" ... ({len(outliers)} in all)"
    return ["outliers (CSV rows)", shown + more]


def _loss_row(s: Mapping[str, Any]) -> list[str] | None:
    """The robust loss, or None for the linear (least-squares) one."""
    loss = s.get("loss")
    if isinstance(loss, Mapping) and loss.get("name") not in (None, "linear"):
        return ["robust loss", html.escape(str(loss.get("name")))]
    return None


_OBSERVABILITY = {"log_o1": "log O1", "o2": "O2 (condition number)",
                  "o3": "O3 (min singular value)", "o4": "O4 (noise amplification)",
                  "n_params": "parameters"}  # fmt: skip
"""The observability indices' names."""


def _observability_html(s: Mapping[str, Any]) -> list[str]:
    """The observability indices' heading and table (nothing without them)."""
    obs = s.get("observability")
    if not (isinstance(obs, Mapping) and obs):
        return []
    rows = [[_OBSERVABILITY.get(k, html.escape(str(k))), significant(v, 4)] for k, v in obs.items()]
    return [
        "<h2>Observability indices (final)</h2>",
        _table(["index", "value"], rows, "observability"),
    ]


def _details_html(s: Mapping[str, Any]) -> str:
    timings = s.get("timings") or {}
    rows = [
        ["solver", html.escape(str(s.get("solver", "")))],
        ["iterations", significant(s.get("iterations"), 6)],
        ["stopped because", html.escape(" ".join(str(s.get("message", "")).split()))],
        ["cost (initial &rarr; final)",
         f"{significant(s.get('initial_cost'), 4)} &rarr; {significant(s.get('cost'), 4)}"],
        ["rank", significant(s.get("rank"), 6)],
    ]  # fmt: skip
    rows += [r for r in (_noise_row(s), _loss_row(s), _outliers_row(s)) if r is not None]
    rows.append(["solve time [s]", significant(timings.get("total"), 3)])
    out = ["<h2>Solver and noise</h2>", _table(["", "value"], rows, "summary")]
    return "\n".join(out + _observability_html(s))


def scene_words(scene: Any) -> list[str]:
    """What a :class:`~kalibrot_pin.viewer.CalibrationScene` draws, for the page.

    Its legend's notes (a subsample of the configurations, simplified meshes, the joint
    compliance's deflection), and the factor its error segments are drawn longer by.
    """
    out = [f"{n[:1].upper()}{n[1:]}." if not n.endswith(".") else n for n in scene.notes]
    factor = float(getattr(scene, "error_scale", 1.0))
    if factor != 1.0:
        out.append(
            f"The error segments are drawn {factor:g} times longer than the errors (×{factor:g}), "
            "from each measured point towards its prediction, so that they show at the "
            "scene's scale."
        )
    return out


def index_html(parts: PageParts) -> str:
    """The whole page."""
    body = [_first_screen(parts)]
    if parts.verdict.notes:
        body.append("".join(f'<p class="note">{html.escape(n)}</p>' for n in parts.verdict.notes))
    body += [_figures_html(parts), _parameters_html(parts), _details_html(parts.summary)]
    if parts.scene is not None:
        body += [
            "<h2>3-D scene</h2>",
            f'<p><a href="{parts.scene.name}">Open the 3-D scene</a> (nominal robot grey, '
            "calibrated orange: the buttons under its legend show one of them at a time; "
            "measured points green, predictions purple, error segments red; the large green "
            "sphere marks the configuration shown; the page works offline; the Animations "
            "folder of its controls steps through the data).</p>",
            *(f'<p class="note scene">{html.escape(w)}</p>' for w in parts.scene_words),
            f'<iframe src="{parts.scene.name}" loading="lazy" title="3-D scene"></iframe>',
        ]
    text = "\n".join(b for b in body if b)
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(parts.title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"{text}\n</body>\n</html>\n"
    )

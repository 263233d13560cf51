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

from kalibrot_pin.report._inputs import ParameterView
from kalibrot_pin.report._numbers import (
    DEFAULT_DECIMALS,
    decimals_for,
    fixed,
    significant,
    with_std,
)
from kalibrot_pin.report._verdict import Verdict

_RAD2DEG = 180.0 / math.pi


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
figcaption { font-size: 12px; color: #444; }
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


def _errors_html(summary: Mapping[str, Any], before: Mapping[str, Any]) -> str:
    sets = [k for k in ("train", "test") if summary.get(k) is not None or k in before]
    if not sets:
        return ""

    def get(rep: Any, key: str) -> Any:
        if not isinstance(rep, Mapping):
            return None
        return rep.get(key) if key in rep else (rep.get("metrics") or {}).get(key)

    cols = [
        ("position_rms", "position RMS", 1e3, "mm"),
        ("max_position_error", "max", 1e3, "mm"),
        ("orientation_rms", "rotation RMS", _RAD2DEG, "deg"),
        ("consistency", "fixed-point consistency", 1e3, "mm"),
        ("distance_error", "distance error", 1e3, "mm"),
    ]
    used = [
        c
        for c in cols
        if any(
            get(summary.get(k), c[0]) is not None or get(before.get(k), c[0]) is not None
            for k in sets
        )  # fmt: skip
    ]
    top = '<th rowspan="2">set (configurations)</th>' + "".join(
        f'<th colspan="2">{label} [{unit}]</th>' for _, label, _, unit in used
    )
    sub = "<th>before</th><th>after</th>" * len(used)
    rows = []
    for k in sets:
        after, b = summary.get(k) or {}, before.get(k) or {}
        n = after.get("n_samples") if isinstance(after, Mapping) else None
        row = [f"{k} ({n})" if n is not None else k]
        for key, _, scale, _ in used:
            row += [
                significant(get(b, key), scale=scale),
                significant(get(after, key), scale=scale),
            ]
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>")
    return (
        f'<table class="errors"><thead><tr>{top}</tr><tr>{sub}</tr></thead><tbody>\n'
        + "\n".join(rows)
        + "\n</tbody></table>"
    )


def _urdf_html(changes: Sequence[Any], markers: Sequence[Any]) -> str:
    rows, classes = [], []
    for c in changes:
        ts = c.translation_std
        cells = [
            with_std(
                float(c.translation[i]) * 1e3, None if ts is None else float(ts[i]) * 1e3, "mm"
            )
            for i in range(3)
        ]
        rot = with_std(
            math.degrees(c.rotation_angle),
            None if c.rotation_std is None else math.degrees(c.rotation_std),
            "deg",
        )
        if c.zero_offset is None:
            off = "&ndash;"
        elif c.type == "prismatic":
            std = None if c.zero_offset_std is None else c.zero_offset_std * 1e3
            off = with_std(c.zero_offset * 1e3, std, "mm") + " mm"
        else:
            std = None if c.zero_offset_std is None else math.degrees(c.zero_offset_std)
            off = with_std(math.degrees(c.zero_offset), std, "deg")
        rows.append([html.escape(c.joint), *cells, rot, off])
        classes.append("")
    for name, parent, xyz, std in markers:
        cells = [
            with_std(float(xyz[i]), None if std is None else float(std[i]), "mm") for i in range(3)
        ]
        rows.append([f"{html.escape(name)}_joint (added link on {html.escape(parent)})", *cells,
                     "&ndash;", "&ndash;"])  # fmt: skip
        classes.append("added")
    if not rows:
        return "<p>No joint origin changed.</p>"
    header = ["joint", "dx [mm]", "dy [mm]", "dz [mm]", "rotation [deg]", "zero offset [deg]"]
    return _table(header, rows, "urdf-changes", classes)


def _dh_html(params: Sequence[ParameterView]) -> str:
    """Per joint, the changes of the estimated DH parameters (no URDF to show)."""
    kinds = ("d", "theta", "a", "alpha", "beta")
    by_joint: dict[str, dict[str, ParameterView]] = {}
    for p in params:
        m = re.fullmatch(r"(d|theta|a|alpha|beta)(\d+)", p.name)
        if m and p.estimated:
            by_joint.setdefault(p.joint or m.group(2), {})[m.group(1)] = p
    used = [k for k in kinds if any(k in v for v in by_joint.values())]
    if not used:
        return "<p>No DH parameter was estimated.</p>"
    header = ["joint"] + [
        f"&Delta;{'&theta;' if k == 'theta' else '&alpha;' if k == 'alpha' else '&beta;' if k == 'beta' else k} "
        f"[{'mm' if k in ('d', 'a') else 'deg'}]"
        for k in used
    ]
    rows = []
    for joint, ps in by_joint.items():
        rows.append(
            [html.escape(joint)]
            + [
                with_std(ps[k].change, ps[k].std, ps[k].unit) if k in ps else "&ndash;"
                for k in used
            ]
        )
    return _table(header, rows, "dh-changes")


def _first_screen(parts: PageParts) -> str:
    s = parts.summary
    n_train = (
        (s.get("train") or {}).get("n_samples") if isinstance(s.get("train"), Mapping) else None
    )
    n_test = (s.get("test") or {}).get("n_samples") if isinstance(s.get("test"), Mapping) else None
    sub = [str(s.get("solver", ""))]
    if n_train is not None:
        sub.append(f"{n_train} training" + (f" / {n_test} held-out" if n_test else "")
                   + " configurations")  # fmt: skip
    out = [f"<h1>{html.escape(parts.title)} <small>{html.escape(' · '.join(sub))}</small></h1>",
           _verdict_html(parts.verdict)]  # fmt: skip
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
    if parts.origin_changes is not None:
        out.append(
            '<section id="urdf"><h2>What changed in the URDF</h2><p class="note">Joint '
            "<code>&lt;origin&gt;</code>s, in each joint's parent link frame, ± one standard "
            "deviation (1σ). Rotation: the origin's rotation change (for a revolute joint, the "
            "tilt of its axis); zero offset: the turn about the joint's own axis (the joint "
            "reads q where it used to read q + offset). <code>kalibrot-pin diff</code> prints "
            "the same from two URDF files.</p>"
            + _urdf_html(parts.origin_changes, parts.markers)
            + "</section>"
        )
    else:
        out.append(
            '<section id="dh"><h2>What changed in the DH model</h2><p class="note">Per joint, '
            "the change of each estimated DH parameter, ± one standard deviation (1σ).</p>"
            + _dh_html(parts.parameters)
            + "</section>"
        )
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
        out.append(
            f'<figure id="fig-{name}"><img src="{files[0]}" alt="{alt}">'
            f"<figcaption>{alt}{others}</figcaption></figure>"
        )
    return "\n".join(out)


def _parameters_html(parts: PageParts) -> str:
    params = [p for p in parts.parameters if not p.structural]
    if not params:
        return ""
    header = ["parameter", "joint / object", "unit", "initial", "final", "change ± 1σ",
              "estimated", "determined as", "bound"]  # fmt: skip
    truth = parts.true_parameters
    if truth is not None:
        header.append("true")
    rows, classes = [], []
    for p in params:
        d = p.std
        dec = decimals_for(d, DEFAULT_DECIMALS.get(p.unit, 4))
        if not p.estimated:
            what = "held (see above)"
        elif p.stands_for:
            what = f"<code>{html.escape(p.stands_for)}</code>"
        else:
            what = "itself"
        bound = {-1: "at lower bound", 1: "at upper bound"}.get(p.at_bound, "")
        row = [
            html.escape(p.name), html.escape(p.joint), p.unit, fixed(p.initial, dec),
            fixed(p.final, dec), with_std(p.change, d, p.unit) if p.estimated else "0",
            "yes" if p.estimated else "no", what, bound,
        ]  # fmt: skip
        if truth is not None:
            t = truth.get(p.name)
            row.append("&ndash;" if t is None else fixed(float(t) * p.scale, dec))
        rows.append(row)
        classes.append("" if p.estimated else "held")
    structural = [p.name for p in parts.parameters if p.structural]
    note = (
        f'<p class="note">Not part of this calibration (not estimated, unchanged; in '
        f"RESULT.json): {html.escape(', '.join(structural))}.</p>"
        if structural
        else ""
    )
    return (
        '<h2>Parameters</h2><p class="note">Lengths in mm, angles in degrees (pose and '
        "rotation parameters: translation and rotation-vector components); each change is "
        "rounded to two significant digits of its standard deviation.</p>"
        + _table(header, rows, "parameters", classes)
        + note
    )


def _details_html(s: Mapping[str, Any]) -> str:
    timings = s.get("timings") or {}
    vc = s.get("variance_components")
    rows = [
        ["solver", html.escape(str(s.get("solver", "")))],
        ["iterations", significant(s.get("iterations"), 6)],
        ["stopped because", html.escape(" ".join(str(s.get("message", "")).split()))],
        ["cost (initial &rarr; final)",
         f"{significant(s.get('initial_cost'), 4)} &rarr; {significant(s.get('cost'), 4)}"],
        ["rank", significant(s.get("rank"), 6)],
    ]  # fmt: skip
    if isinstance(vc, Mapping) and vc.get("sigma"):
        units = {"position": (1e3, "mm"), "orientation": (_RAD2DEG, "deg")}
        noise = []
        for g, v in zip(vc.get("groups") or [], vc.get("sigma") or [], strict=False):
            scale, unit = units.get(str(g), (1e3, "mm"))
            if str(g) == "orientation" and "rx" not in list(s.get("weight_components") or []):
                scale, unit = 1.0, "(quaternion)"
            noise.append(f"{html.escape(str(g))} {significant(v, scale=scale)} {unit}")
        rows.append([
            "noise estimated from the residuals (σ per coordinate)",
            f"{', '.join(noise)} ({significant(vc.get('rounds'), 3)} rounds)",
        ])  # fmt: skip
    loss = s.get("loss")
    if isinstance(loss, Mapping) and loss.get("name") not in (None, "linear"):
        rows.append(["robust loss", html.escape(str(loss.get("name")))])
    outliers = s.get("outliers") or []
    if outliers:
        shown = ", ".join(str(o.get("row")) for o in outliers[:10])
        more = "" if len(outliers) <= 10 else f" ... ({len(outliers)} in all)"
        rows.append(["outliers (CSV rows)", shown + more])
    rows.append(["solve time [s]", significant(timings.get("total"), 3)])
    out = ["<h2>Solver and noise</h2>", _table(["", "value"], rows, "summary")]
    obs = s.get("observability")
    if isinstance(obs, Mapping) and obs:
        labels = {"log_o1": "log O1", "o2": "O2 (condition number)", "o3": "O3 (min singular value)",
                  "o4": "O4 (noise amplification)", "n_params": "parameters"}  # fmt: skip
        orows = [[labels.get(k, html.escape(str(k))), significant(v, 4)] for k, v in obs.items()]
        out += [
            "<h2>Observability indices (final)</h2>",
            _table(["index", "value"], orows, "observability"),
        ]
    return "\n".join(out)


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
            "calibrated orange, measured points green, predictions purple, errors red; the "
            "page works offline; the Animations folder of its controls steps through the "
            "data).</p>",
            f'<iframe src="{parts.scene.name}" loading="lazy" title="3-D scene"></iframe>',
        ]
    text = "\n".join(b for b in body if b)
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(parts.title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"{text}\n</body>\n</html>\n"
    )

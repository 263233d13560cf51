"""The report's page, ``index.html``: the tables, the figures and the link to the scene."""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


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

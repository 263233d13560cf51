"""What the fit chose to estimate and what the URDF cannot hold, as parts of the page.

* The model selection (RESULT.json ``selection``, ``calibrate --select`` or the default on
  small data): per candidate its k-fold held-out figure [mm] with its standard error over the
  folds and its difference from the best candidate with the paired standard error the
  one-standard-error rule compares, which one was kept and why (``table.selection``).
* The joint compliances (RESULT.json ``compliance``, the ``compliance_<joint>`` parameters and
  ``weak``): per joint the compliance ± 1σ, and as a stiffness ``-1/c`` (a joint that sags
  under its gravity torque has ``c < 0``) when it differs from zero by more than
  :data:`SIGNIFICANT` standard deviations; the joints the data cannot tell are held
  (``table.compliance``). Then where the torques come from (the inertial model, the payload)
  and that the calibrated URDF stays geometric.

Both work from the result's dictionary alone: the numbers on the page are RESULT.json's.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from kalibrot_pin.report._inputs import metric_words
from kalibrot_pin.report._numbers import significant, with_std

SIGNIFICANT = 2.0
"""A compliance is shown as a stiffness when ``|c| > SIGNIFICANT * std`` (about 95 %)."""
SCORE_DIGITS = 4
"""Significant digits of a held-out figure in the selection table (candidates can be close)."""

_FOLDS_BY = {
    "placements": "placements (each fold holds out whole placements)",
    "rows": "configurations (each fold holds out rows)",
}


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], cls: str,
           classes: Sequence[str]) -> str:  # fmt: skip
    head = "".join(f"<th>{h}</th>" for h in header)
    body = "\n".join(
        (f'<tr class="{k}">' if k else "<tr>") + "".join(f"<td>{c}</td>" for c in r) + "</tr>"
        for r, k in zip(rows, classes, strict=True)
    )
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>\n{body}\n</tbody></table>'


# ----------------------------------------------------------------------------- selection
def metric_name(metric: str) -> str:
    """The words of a selection's held-out figure (``position RMS``, ``fixed-point consistency``)."""
    if metric == "position_rms":
        return "position RMS"
    return metric_words().get(metric, metric.replace("_", " "))


def _folds(candidate: Mapping[str, Any]) -> np.ndarray:
    """A candidate's figure per fold [m] (NaN for a failed fold)."""
    return np.array([np.nan if v is None else float(v) for v in candidate.get("folds") or []])


def standard_error(folds: np.ndarray) -> float | None:
    """The standard error [m] of the mean over the folds, ``std(folds, ddof=1) / sqrt(k)``."""
    if folds.size < 2 or not np.all(np.isfinite(folds)):
        return None
    return float(np.std(folds, ddof=1) / math.sqrt(folds.size))


def _best(candidates: Sequence[Mapping[str, Any]]) -> int | None:
    """The candidate with the lowest mean over its folds (all finite), as the rule takes it."""
    means = [float(np.mean(f)) if f.size and np.all(np.isfinite(f)) else math.inf
             for f in map(_folds, candidates)]  # fmt: skip
    if not means or not math.isfinite(min(means)):
        return None
    return int(np.argmin(means))


def _difference(folds: np.ndarray, best: np.ndarray) -> str:
    """Mean difference from the best candidate over the folds ± its paired standard error."""
    if folds.shape != best.shape or not np.all(np.isfinite(folds - best)):
        return "&ndash;"
    d = folds - best
    if not np.any(d):
        return "best"
    se = standard_error(d)
    text = with_std(float(d.mean()) * 1e3, None if se is None else se * 1e3, "mm")
    return text if text.startswith("-") else "+" + text


def _candidate_row(c: Mapping[str, Any], best_folds: np.ndarray) -> list[str]:
    """A candidate: name, what it estimates, held-out figure, its SE, vs the best, chosen."""
    folds = _folds(c)
    score = c.get("score")
    return [
        html.escape(str(c.get("name"))), html.escape(str(c.get("description") or "")),
        "failed" if score is None else significant(score, SCORE_DIGITS, 1e3),
        significant(standard_error(folds), 2, 1e3), _difference(folds, best_folds),
        "&#10004; chosen" if c.get("chosen") else "",
    ]  # fmt: skip


def _selection_rows(sel: Mapping[str, Any]) -> tuple[list[list[str]], list[str]]:
    """The table's rows and row classes: the candidates, then the nominal robot."""
    candidates = [c for c in sel.get("candidates") or [] if isinstance(c, Mapping)]
    best = _best(candidates)
    best_folds = _folds(candidates[best]) if best is not None else np.array([])
    rows = [_candidate_row(c, best_folds) for c in candidates]
    classes = ["chosen" if c.get("chosen") else "" for c in candidates]
    if sel.get("nominal") is not None:
        rows.append(["nominal robot", "only the sensor frame and the markers (no calibration)",
                     significant(sel.get("nominal"), SCORE_DIGITS, 1e3), "&ndash;", "&ndash;",
                     ""])  # fmt: skip
        classes.append("nominal")
    return rows, classes


def _chosen_description(sel: Mapping[str, Any]) -> str:
    """`` (what it estimates)`` of the kept candidate, or nothing."""
    for c in sel.get("candidates") or []:
        if isinstance(c, Mapping) and c.get("name") == sel.get("chosen") and c.get("description"):
            return f" ({html.escape(str(c['description']))})"
    return ""


def _worse_html(sel: Mapping[str, Any]) -> str:
    """The warning when even the kept candidate predicts worse than the nominal robot."""
    if not sel.get("worse_than_nominal"):
        return ""
    chosen = next((c.get("score") for c in sel.get("candidates") or []
                   if isinstance(c, Mapping) and c.get("chosen")), None)  # fmt: skip
    return (
        '<p class="worse">Worse than nominal: even the chosen model predicts held-out '
        f"configurations worse than the nominal robot ({significant(chosen, SCORE_DIGITS, 1e3)} "
        f"mm against {significant(sel.get('nominal'), SCORE_DIGITS, 1e3)} mm): the data do not "
        "support a calibration of the robot; this one was written only because it was asked "
        "for (<code>--keep-worse</code>).</p>"
    )


def selection_html(summary: Mapping[str, Any]) -> str:
    """The model selection's section (nothing when the result has none)."""
    sel = summary.get("selection")
    if not isinstance(sel, Mapping) or not sel.get("candidates"):
        return ""
    k, what = sel.get("k"), metric_name(str(sel.get("metric") or ""))
    by = _FOLDS_BY.get(str(sel.get("folds_by")), html.escape(str(sel.get("folds_by"))))
    rows, classes = _selection_rows(sel)
    header = ["candidate", "what it estimates", f"{k}-fold held-out {html.escape(what)} [mm]",
              "standard error [mm]", "vs the best ± paired SE [mm]", "chosen"]  # fmt: skip
    return (
        '<section id="selection"><h2>Model chosen by cross-validation</h2>'
        f'<p class="chosen">Chosen by {k}-fold cross-validation over {by}: '
        f"<strong>{html.escape(str(sel.get('chosen')))}</strong>"
        f"{_chosen_description(sel)}.</p>"
        + _worse_html(sel)
        + _table(header, rows, "selection", classes)
        + '<p class="note">Why: '
        + html.escape(str(sel.get("reason") or ""))
        + ". The one-standard-error rule keeps, in order of complexity, the simplest "
        "candidate whose mean held-out figure is within one standard error of the best "
        "one's (the paired standard error of their difference over the same folds), so that "
        "no candidate is taken for a difference another fold assignment could reverse. The "
        "nominal robot is scored on the same folds.</p></section>"
    )


# ----------------------------------------------------------------------------- compliance
_MICRO = 1e6


def _compliance_rows(summary: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The ``compliance_<joint>`` rows of the parameter table, in joint order."""
    return [
        p
        for p in summary.get("parameters") or []
        if isinstance(p, Mapping) and str(p.get("name", "")).startswith("compliance_")
    ]


def stiffness(c: float, std: float | None) -> tuple[float, float | None]:
    """The stiffness ``-1 / c`` and its first-order std ``std / c**2`` (SI units)."""
    return -1.0 / c, None if std is None else std / (c * c)


def _units(prismatic: bool) -> tuple[str, str]:
    """(compliance, stiffness) display units of a joint."""
    return ("µm/N", "kN/m") if prismatic else ("µrad/(N·m)", "kN·m/rad")


def _stiffness_cell(c: float, std: float | None, unit: str) -> str:
    """The stiffness when the compliance is significant, else why not."""
    if std is None or not math.isfinite(std) or std <= 0:
        return "&ndash;"
    if abs(c) <= SIGNIFICANT * std:
        return f"not significant (|c| &lt; {SIGNIFICANT:g}σ)"
    k, k_std = stiffness(c, std)
    text = f"{with_std(k * 1e-3, None if k_std is None else k_std * 1e-3)} {unit}"
    if c > 0:
        text += " (c &gt; 0: turns against its load, no sag)"
    return text


def _compliance_row(p: Mapping[str, Any], joint_type: str, weak: Mapping[str, Any]) -> list[str]:
    """One joint: its name, the compliance ± 1σ, the stiffness (or why it is held)."""
    cu, ku = _units(joint_type == "prismatic")
    name = str(p.get("name"))
    joint = html.escape(str(p.get("joint") or name.removeprefix("compliance_")))
    c = float(p.get("final") or 0.0)
    std = p.get("std")
    if name in weak:
        return [joint, "held (the data cannot tell)", "&ndash;"]
    if not p.get("estimated"):
        return [joint, "held (not identifiable)", "&ndash;"]
    s = None if std is None else float(std)
    cell = f"{with_std(c * _MICRO, None if s is None else s * _MICRO)} {cu}"
    return [joint, cell, _stiffness_cell(c, s, ku)]


def _joint_types(summary: Mapping[str, Any]) -> dict[str, str]:
    """Joint name -> ``revolute`` / ``prismatic`` of the result's model (revolute if unknown)."""
    model = summary.get("model")
    if not isinstance(model, Mapping):
        return {}
    names, types = model.get("joint_names") or [], model.get("joint_types") or []
    return {str(n): ("prismatic" if str(t)[:1] in ("p", "P") else "revolute")
            for n, t in zip(names, types, strict=False)}  # fmt: skip


def _inertias_sentence(summary: Mapping[str, Any]) -> str:
    """Where the torques come from: the inertial model, how far it is, the payload."""
    record = (summary.get("compliance") or {}).get("inertias")
    if not isinstance(record, Mapping):
        return ""
    source = html.escape(str(record.get("source", "?")))
    gap = record.get("origin_gap")
    mass = record.get("mass")
    parts = [f"Torques τ(q): the gravity torques of the inertial model <code>{source}</code>"]
    if mass is not None:
        parts.append(f" ({significant(mass)} kg on the joints{_gap_words(gap)})")
    parts.append(", at the measured joint values of the nominal geometry. ")
    return "".join(parts) + _payload_words(summary, record)


def _gap_words(gap: Any) -> str:
    """How far the inertial model's joint origins are from the calibration URDF's."""
    if gap is None:
        return ""
    if float(gap) < 1e-6:
        return "; its joint origins are the calibration URDF's"
    return f"; its joint origins within {significant(gap, 2, 1e3)} mm of the calibration URDF's"


def _payload_words(summary: Mapping[str, Any], record: Mapping[str, Any]) -> str:
    """The payload at the tip, or that there is none."""
    payload = summary.get("payload") or record.get("payload")
    if not isinstance(payload, Mapping) or not payload.get("mass"):
        return "Payload: none."
    com = ", ".join(significant(v, 3, 1e3) for v in payload.get("com") or [])
    on = record.get("payload")
    link = on.get("link") if isinstance(on, Mapping) else None
    where = f" in <code>{html.escape(str(link))}</code>" if link else " in the tip frame"
    return f"Payload: {significant(payload.get('mass'))} kg, centre of mass ({com}) mm{where}."


_GEOMETRIC = (
    "The calibrated URDF stays geometric: no URDF tag holds a compliance. The joint values "
    "its geometry sees are q + c·τ(q), and kalibrot-pin applies the compliances of "
    "RESULT.json in its predictions, <code>evaluate</code>, <code>view</code> and "
    "<code>compensate</code>; a program that reads only the URDF does not."
)


def compliance_html(summary: Mapping[str, Any]) -> str:
    """The joint compliance section (nothing when the result has no compliance)."""
    rows = _compliance_rows(summary)
    if not rows:
        return ""
    raw = summary.get("weak")
    weak: Mapping[str, Any] = raw if isinstance(raw, Mapping) else {}
    types = _joint_types(summary)
    cells = [_compliance_row(p, types.get(str(p.get("joint")), "revolute"), weak) for p in rows]
    classes = ["held" if not p.get("estimated") or p.get("name") in weak else "" for p in rows]
    reasons = sorted({str(weak[str(p.get("name"))]) for p in rows if p.get("name") in weak})
    held = "".join(f'<p class="note">Held: {html.escape(r)}.</p>' for r in reasons)
    header = ["joint", "compliance c ± 1σ", "stiffness −1/c ± 1σ"]
    return (
        '<section id="compliance"><h2>Joint compliance (not in the URDF)</h2><p class="note">'
        "The angle the geometry sees is q + c·τ(q), τ the torque the joint carries; a joint "
        "that sags under its load has c &lt; 0 and the stiffness −1/c, shown where c differs "
        f"from zero by more than {SIGNIFICANT:g}σ.</p>"
        + _table(header, cells, "compliance", classes)
        + held
        + f'<p class="note">{_inertias_sentence(summary)}</p>'
        + f'<p class="geometric">{_GEOMETRIC}</p></section>'
    )

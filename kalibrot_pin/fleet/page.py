"""The fleet at a glance: one self-contained HTML page of :func:`fleet_drift`'s answer.

:func:`drift_page` builds it (no script, no external file): a table of the robots with
their latest campaign, its status and the latest change (drifted or not, the test's
p-value, the tip's largest and RMS change against what noise alone gives, the worst
joint), the drifted robots first; then per robot its campaigns and the history of its
worst joints, pair after pair (the change in mm or degrees with its 1-sigma std).
:func:`write_drift_page` writes it (one transaction).
"""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import Any

from kalibrot_pin.files import OutputTransaction
from kalibrot_pin.fleet.drift import CampaignChange, FleetDrift, JointChange, RobotDrift

WORST_JOINTS = 3
"""Joints shown per robot in its history (those of largest change against their std)."""

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; }
th { background: #f3f3f3; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.drifted td { background: #fde2e1; }
tr.notok td { background: #fff4d6; }
.flag { font-weight: bold; color: #b00020; }
.small { color: #666; font-size: 0.9em; }
"""


def _e(value: Any) -> str:
    return html.escape(str(value))


def _latest(d: RobotDrift) -> tuple[str, str]:
    return d.campaigns[-1] if d.campaigns else ("-", "-")


def _order(item: tuple[str, RobotDrift]) -> tuple[int, str]:
    robot, d = item
    rank = 0 if d.drifted else 1 if _latest(d)[1] != "ok" else 2
    return rank, robot


def _change_cells(c: CampaignChange | None) -> str:
    """The cells of a robot's latest change (or empty ones)."""
    if c is None:
        return "<td>-</td>" * 5
    p = f"{c.test.p_value:.2g}" if c.test.compared else "not tested"
    worst = c.worst_joints(1)
    joint = f"{_e(worst[0].joint)}: {_e(worst[0].worst())}" if worst else "-"
    return (
        f"<td>{_e(c.before)} &rarr; {_e(c.after)}</td><td class='num'>{_e(p)}</td>"
        f"<td class='num'>{c.tip.max * 1e3:.3g}</td><td class='num'>{c.tip.rms * 1e3:.3g} "
        f"<span class='small'>({c.tip.expected_rms * 1e3:.2g})</span></td><td>{joint}</td>"
    )


def _robots_table(drift: FleetDrift) -> str:
    rows = []
    for robot, d in sorted(drift.robots.items(), key=_order):
        name, status = _latest(d)
        ok = sum(s == "ok" for _, s in d.campaigns)
        cls = "drifted" if d.drifted else "notok" if status != "ok" else ""
        flag = "<span class='flag'>drifted</span>" if d.drifted else "no"
        rows.append(
            f"<tr class='{cls}'><td><a href='#{_e(robot)}'>{_e(robot)}</a></td>"
            f"<td class='num'>{ok} / {len(d.campaigns)}</td><td>{_e(name)}</td>"
            f"<td>{_e(status)}</td><td>{flag}</td>"
            f"{_change_cells(d.changes[-1] if d.changes else None)}</tr>"
        )
    head = (
        "<tr><th>robot</th><th>calibrated</th><th>latest campaign</th><th>status</th>"
        "<th>drifted</th><th>latest change</th><th>p-value</th><th>tip max [mm]</th>"
        "<th>tip RMS [mm] <span class='small'>(noise alone)</span></th><th>worst joint</th></tr>"
    )
    return f"<table>{head}{''.join(rows)}</table>"


def _worst_names(d: RobotDrift) -> list[str]:
    """The robot's joints of largest change against their std over all its pairs."""
    best: dict[str, float] = {}
    for c in d.changes:
        for j in c.joints:
            best[j.joint] = max(best.get(j.joint, 0.0), j.z)
    return sorted(best, key=lambda n: -best[n])[:WORST_JOINTS]


def _joint_cell(j: JointChange | None) -> str:
    if j is None:
        return "<td>-</td>"
    return f"<td>{_e(j.worst())} <span class='small'>({j.z:.3g} &sigma;)</span></td>"


def _pair_head(c: CampaignChange) -> str:
    flag = " <span class='flag'>drifted</span>" if c.drifted else ""
    return f"<th>{_e(c.before)} &rarr; {_e(c.after)}{flag}</th>"


def _test_cell(c: CampaignChange) -> str:
    if c.test.compared:
        return f"<td class='num'>{c.test.p_value:.2g}</td>"
    return f"<td>not tested: {_e(c.test.reason)}</td>"


def _tip_cell(c: CampaignChange) -> str:
    return f"<td class='num'>{c.tip.max * 1e3:.3g} / {c.tip.rms * 1e3:.3g}</td>"


def _history_table(d: RobotDrift) -> str:
    """A robot's pairs as columns: the test, the tip, then its worst joints."""
    rows = [
        f"<tr><td>test (p-value)</td>{''.join(_test_cell(c) for c in d.changes)}</tr>",
        f"<tr><td>tip max / RMS [mm]</td>{''.join(_tip_cell(c) for c in d.changes)}</tr>",
    ]
    for name in _worst_names(d):
        by = [{j.joint: j for j in c.joints}.get(name) for c in d.changes]
        rows.append(f"<tr><td>{_e(name)}</td>{''.join(_joint_cell(j) for j in by)}</tr>")
    head = "".join(_pair_head(c) for c in d.changes)
    return f"<table><tr><th></th>{head}</tr>{''.join(rows)}</table>"


def _history(d: RobotDrift) -> str:
    """A robot's section: its campaigns, then its worst joints pair after pair."""
    camps = ", ".join(f"{_e(c)} ({_e(s)})" for c, s in d.campaigns)
    out = [f"<h3 id='{_e(d.robot)}'>{_e(d.robot)}</h3><p>campaigns: {camps}</p>"]
    if not d.changes:
        out.append("<p>nothing to compare: fewer than 2 calibrated campaigns</p>")
        return "".join(out)
    out.append(_history_table(d))
    reasons = [f"<li>{_e(c.after)}: {_e(r)}</li>" for c in d.changes for r in c.reasons]
    if reasons:
        out.append(f"<ul>{''.join(reasons)}</ul>")
    return "".join(out)


def drift_page(drift: FleetDrift) -> str:
    """The HTML page of ``drift`` (a complete, self-contained document)."""
    tol = "none" if drift.tolerance is None else f"{drift.tolerance * 1e3:g} mm"
    intro = (
        f"<p>{len(drift.robots)} robot(s), <b>{len(drift.drifted)} drifted</b>. A change is "
        "flagged when one chi-square test over the robot's identifiable parameters rejects "
        f"it at a false-alarm rate of {100 * drift.false_alarm:g} % per robot and campaign "
        f"pair, or when the predicted tip moves by more than the tolerance ({_e(tol)}) at a "
        "reference configuration (docs/fleet.md). Changes are given with one standard "
        "deviation from both calibrations.</p>"
    )
    sections = "".join(_history(d) for _, d in sorted(drift.robots.items(), key=_order))
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>kalibrot-pin fleet drift: {_e(drift.results)}</title><style>{_CSS}</style>"
        f"</head><body><h1>Fleet drift</h1><p class='small'>{_e(drift.results)}</p>{intro}"
        f"<h2>Robots</h2>{_robots_table(drift)}<h2>History per robot</h2>{sections}"
        "</body></html>\n"
    )


def write_drift_page(
    drift: FleetDrift,
    path: str | os.PathLike[str],
    *,
    force: bool = False,
    transaction: OutputTransaction | None = None,
) -> Path:
    """Write :func:`drift_page` to ``path`` (atomically; an existing file only with ``force``).

    With ``transaction``, the page is one of its outputs (written at its commit).
    """
    text = drift_page(drift)
    if transaction is not None:
        transaction.ensure_file(path, label="--html", force=force)
        transaction.write_text(path, text)
        return Path(path)
    with OutputTransaction(force=force, hint="--force") as tx:
        tx.add_file(path, label="--html")
        tx.reserve()
        tx.write_text(path, text)
        tx.commit()
    return Path(path)


__all__ = ["WORST_JOINTS", "drift_page", "write_drift_page"]

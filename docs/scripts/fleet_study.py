"""The numbers behind ``docs/fleet.md``: a simulated fleet, calibrated and checked for drift.

``python docs/scripts/fleet_study.py --dir /tmp/fleet-study`` simulates the issue's fleet
(``kalibrot-pin fleet simulate``: 200 robots, UR5 / Panda / Kinova in turn, each perturbed
on its own, x 3 campaigns of 300 configurations, 5 % of the campaigns corrupted, 10 % of
the robots drifting before their last campaign), calibrates it (``kalibrot-pin fleet
calibrate``, resumable: run it again after an interruption), compares the calibrations
(``fleet_drift``) and prints what the docs quote:

* the corrupted campaigns: how many were refused or failed, with the reason matching the
  corruption, and whether anything else failed;
* the drift: recall per injected size (the drifted pair flagged), precision, and the
  false-alarm rate on the other pairs (with a 95 % Clopper-Pearson interval), by the test
  alone and with ``--tolerance``;
* the cost: seconds per campaign (worker time, and the run's wall time per campaign), the
  workers' peak memory, the size of RESULTS per campaign.

``--robots``, ``--campaigns``, ``--points`` scale it down; ``--json FILE`` writes the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

from scipy import stats

from kalibrot_pin.cli import main
from kalibrot_pin.fleet import fleet_drift, read_simulation, read_summary

REASONS = {
    "unit slip": ("millimetres",),
    "swapped columns": ("swapped",),
    "another robot": ("Implausible", "another robot", "Not a calibration"),
}
"""Words the refusal of each corruption must contain."""


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval of ``k`` successes in ``n``."""
    if n == 0:
        return (math.nan, math.nan)
    a = (1 - level) / 2
    lo = stats.beta.ppf(a, k, n - k + 1) if k > 0 else 0.0
    hi = stats.beta.ppf(1 - a, k + 1, n - k) if k < n else 1.0
    return float(lo), float(hi)


def corruption_figures(sim: Any, records: list[dict[str, Any]]) -> dict[str, Any]:
    """Were the corrupted campaigns caught with the right reason, and nothing else failed?"""
    caught: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    unexpected = []
    for r in records:
        key = f"{r['robot']}/{r['campaign']}"
        kind = sim.corrupted.get(key)
        if kind is None:
            if r["status"] != "ok":
                unexpected.append({"campaign": key, "status": r["status"], "message": r["message"]})
            continue
        caught[kind][1] += 1
        reason_ok = any(w in (r["message"] or "") for w in REASONS[kind])
        caught[kind][0] += r["status"] != "ok" and reason_ok
    return {
        "by_kind": {k: {"caught": v[0], "corrupted": v[1]} for k, v in sorted(caught.items())},
        "unexpected_failures": unexpected,
    }


def _pairs(drift: Any) -> list[tuple[str, Any]]:
    return [(robot, c) for robot, d in drift.robots.items() for c in d.changes]


def drift_figures(sim: Any, drift: Any) -> dict[str, Any]:
    """Recall per injected size, precision and false alarms of one drift answer."""
    by_size: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    false_alarms = others = flagged = true_flags = not_tested = 0
    fa_models_differ = [0, 0]
    for robot, c in _pairs(drift):
        injected = sim.drifts.get(robot)
        is_drift = injected is not None and c.after >= injected.campaign > c.before
        flagged += c.drifted
        not_tested += not c.test.compared
        if is_drift:
            unit, scale = ("mm", 1e3) if injected.kind == "length" else ("deg", 180 / math.pi)
            size = f"{injected.kind} {abs(injected.size) * scale:.2g} {unit}"
            by_size[size][1] += 1
            by_size[size][0] += c.drifted
            true_flags += c.drifted
        else:
            others += 1
            false_alarms += c.drifted
            if c.models[0] != c.models[1]:
                fa_models_differ[1] += 1
                fa_models_differ[0] += c.drifted
    lo, hi = clopper_pearson(false_alarms, others)
    return {
        "recall_by_size": {
            s: {"flagged": v[0], "injected": v[1], "recall": v[0] / v[1]}
            for s, v in sorted(by_size.items())
        },
        "recall": sum(v[0] for v in by_size.values()) / max(1, sum(v[1] for v in by_size.values())),
        "precision": true_flags / flagged if flagged else math.nan,
        "flagged": flagged,
        "false_alarms": false_alarms,
        "pairs_without_drift": others,
        "false_alarm_rate": false_alarms / others if others else math.nan,
        "false_alarm_rate_95": [lo, hi],
        "pairs_of_different_models": {"pairs": fa_models_differ[1], "flagged": fa_models_differ[0]},
        "pairs_not_tested": not_tested,
    }


def missed(sim: Any, drift: Any) -> list[dict[str, Any]]:
    """The injected drifts the test missed, with their pair's figures."""
    out = []
    for robot, c in _pairs(drift):
        d = sim.drifts.get(robot)
        if d is not None and c.after >= d.campaign > c.before and not c.drifted:
            out.append({
                "robot": robot, "parameter": d.parameter, "size": d.size,
                "p_value": c.test.p_value, "tip_max_mm": c.tip.max * 1e3,
                "tip_expected_rms_mm": c.tip.expected_rms * 1e3,
            })  # fmt: skip
    return out


def cost_figures(results: Path, summary: dict[str, Any]) -> dict[str, Any]:
    """Seconds per campaign, the workers' peak memory and the size of RESULTS."""
    records = summary["campaigns"]
    computed = [r for r in records if r["computed"]]
    ok = [r for r in records if r["status"] == "ok"]
    size = sum(p.stat().st_size for p in results.rglob("*") if p.is_file())
    rss = [r["max_rss"] for r in records if r.get("max_rss")]
    return {
        "campaigns": len(records),
        "computed": len(computed),
        "wall_time": summary["wall_time"],
        "engine": summary["engine"],
        "workers": summary["workers"],
        "wall_per_campaign": summary["wall_time"] / len(computed) if computed else math.nan,
        "worker_seconds_per_campaign": sum(r["seconds"] for r in computed) / max(1, len(computed)),
        "worker_seconds_per_ok_campaign": sum(r["seconds"] for r in ok) / max(1, len(ok)),
        "cpu_seconds_per_campaign": sum(r["cpu_seconds"] for r in computed) / max(1, len(computed)),
        "cpu_seconds_per_ok_campaign": sum(r["cpu_seconds"] for r in ok) / max(1, len(ok)),
        "worker_peak_rss_MB": max(rss) / 2**20 if rss else math.nan,
        "results_bytes_per_campaign": size / len(records),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Simulate (unless there), calibrate (resuming), compare; the figures."""
    root = Path(args.dir)
    fleet, results = root / "FLEET", root / "RESULTS"
    if not fleet.exists():
        done = main([
            "fleet", "simulate", str(fleet), "--robots", str(args.robots),
            "--campaigns", str(args.campaigns), "--points", str(args.points),
            "--corrupt", str(args.corrupt), "--drift", str(args.drift), "--seed", str(args.seed),
        ])  # fmt: skip
        if done != 0:
            raise SystemExit(f"fleet simulate failed ({done})")
    t0 = time.perf_counter()
    argv = ["fleet", "calibrate", str(fleet), "--out", str(results), "--workers", str(args.workers)]
    code = main(argv)
    calibrate_seconds = time.perf_counter() - t0
    sim = read_simulation(fleet)
    summary = read_summary(results)
    t0 = time.perf_counter()
    drift = fleet_drift(results)
    drift_seconds = time.perf_counter() - t0
    tolerant = fleet_drift(results, tolerance=args.tolerance * 1e-3)
    return {
        "settings": vars(args),
        "calibrate_exit": code,
        "calibrate_seconds_this_call": calibrate_seconds,
        "drift_seconds": drift_seconds,
        "corruptions": corruption_figures(sim, summary["campaigns"]),
        "drift": drift_figures(sim, drift),
        "drift_with_tolerance": drift_figures(sim, tolerant),
        "missed": missed(sim, drift),
        "cost": cost_figures(results, summary),
    }


def main_(argv: list[str] | None = None) -> int:
    """Command line of the study."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dir", required=True, help="working folder (FLEET/ and RESULTS/ in it)")
    p.add_argument("--robots", type=int, default=200)
    p.add_argument("--campaigns", type=int, default=3)
    p.add_argument("--points", type=int, default=300)
    p.add_argument("--corrupt", type=float, default=0.05)
    p.add_argument("--drift", type=float, default=0.1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--tolerance", type=float, default=0.1, help="tip tolerance [mm]")
    p.add_argument("--json", type=Path, help="write the figures here")
    args = p.parse_args(argv)
    figures = run(args)
    text = json.dumps(figures, indent=1, default=str)
    print(text)
    if args.json is not None:
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main_())

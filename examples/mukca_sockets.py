# /// script
# requires-python = ">=3.10"
# dependencies = ["kalibrot-pin"]
# ///
"""Calibrate two real Pandas from ball-in-socket data (MUKCa): train on one placement, test on the others.

The data (``tests/data/mukca``, MIT, from the MUKCa authors): a ball on the flange seated by
hand in two sockets 50 mm apart, about 30 configurations per socket, no external sensor;
the fixture was put in 3 places in front of ``panda_1`` and 9 in front of ``panda_2``. The
only knowledge is that every configuration of one socket puts the ball centre at one
unknown point, and that the two points are 50 mm apart (``--distance
hole_0:hole_1=0.050``). The chain is ``panda_link0`` -> ``ball_link`` of the data set's
URDF (standard DH; the ball offset is part of the tool).

For each robot and each **training placement** this script calibrates on that placement
alone and reports, on **every other placement**, the held-out consistency (per socket, the
mean distance of the predicted ball centres from their mean; averaged over the sockets)
and the distance error (the predicted distance between the two socket centres minus
50 mm, absolute), for the nominal model and three settings:

* **default**: ``calibrate(model, data)`` (CLI: ``calibrate --sockets DIR --distance
  hole_0:hole_1=0.050``): noise-level weights, no prior;
* **prior**: ``prior=(0.002, 0.002)`` (CLI ``--prior 0.002,0.002``): the nominal DH
  lengths known to 2 mm and angles to 2 mrad, weighted against the data by their
  estimated noise level;
* **paper**: the original optimiser's regulariser (``1e-4`` times the squared change of
  every joint origin's xyz / rpy, relative to the mean squared deviation of the ball
  centres) expressed as a diagonal DH prior with unit weights (Kalibrot's: every point row
  of weight 1 [1/m^2], a prior row of weight 1e-6): ``sigma = sqrt(2) s`` on every theta
  and d, ``s`` on every a and alpha, ``s = sqrt(1e-6) / sqrt(N 1e-4)``, N the training
  configurations (library only: the CLI's ``--prior`` takes one length and one angle).

Then the leave-one-placement-out figures (train on all other placements, test on one:
the k-fold across placements with k = the number of placements) for the default and
the prior settings.

The bar (the original optimiser with its paper settings, trained on ``front`` for panda_1
and ``front_center`` for panda_2): held-out consistency 0.619 mm and 0.440 mm, distance
errors 0.61 and 0.17 mm (nominal 7.72 and 7.53 mm). docs/mukca.md has the tables and what
they show; ``--quick`` runs the two bar splits only.

Run: ``python examples/mukca_sockets.py [--quick] [--out DIR]`` (about a minute; writes the
tables as ``mukca_tables.md`` and ``mukca_tables.json``, and the figure
``mukca_held_out.png`` / ``.svg`` into ``--out``).
"""

from __future__ import annotations

import argparse
import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from kalibrot_pin.data import MeasurementSet, read_sockets
from kalibrot_pin.model import DHModel
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import CheckOptions, SolverOptions, calibrate
from kalibrot_pin.urdf import dh_from_urdf

HERE = Path(__file__).resolve().parent
DEFAULT_MUKCA = HERE.parent / "tests" / "data" / "mukca"
DISTANCE = "hole_0:hole_1=0.050"
ROBOTS = ("panda_1", "panda_2")
BAR = {  # the original optimiser: training placement -> (consistency, distance error) [mm]
    "panda_1": ("front", 0.619, 0.61),
    "panda_2": ("front_center", 0.440, 0.17),
}
SETTINGS = ("default", "prior", "paper")
PAPER_WEIGHT = 1e-4  # the original optimiser's regulariser
UNIT_PRIOR_WEIGHT = 1e-6  # weight of a prior row with unit weights (problem.options)


def paper_prior(model: DHModel, n_rows: int) -> dict[str, float]:
    """The original optimiser's 1e-4 regulariser as DH tolerances [m, rad] (unit weights).

    Its cost is ``mean_m |p_m - P_g|^2 + 1e-4 sum (y - y_nominal)^2`` over the URDF joint
    origins' xyz and rpy; times N (the training configurations) the point rows have unit
    weight, and a prior row ``(x - x0) / sigma`` of weight 1e-6 matches ``N 1e-4 (x - x0)^2``
    for ``sigma = s = sqrt(1e-6 / (N 1e-4))``. Mapped onto standard DH increments the
    isotropic URDF prior is ``sqrt(2) s`` on theta and d (each is the sum of two origin
    coordinates) and ``s`` on a and alpha.
    """
    s = math.sqrt(UNIT_PRIOR_WEIGHT) / math.sqrt(n_rows * PAPER_WEIGHT)
    return {
        name: (math.sqrt(2.0) * s if name.startswith(("theta", "d")) else s)
        for name in model.parameter_names
    }


def options(setting: str, model: DHModel, train: MeasurementSet) -> dict[str, Any]:
    """The calibrate() options of a setting."""
    if setting == "default":
        return {}
    if setting == "prior":
        return {"problem": ProblemOptions(measurements={"prior": (0.002, 0.002)})}
    prior = paper_prior(model, train.n_samples)
    return {"problem": ProblemOptions(weights="unit", measurements={"prior": prior})}


def fit(model: DHModel, train: MeasurementSet, setting: str) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the gauge (d1, theta1) and the held parameters
        return calibrate(model, train, **options(setting, model, train))


def nominal_errors(model: DHModel, data: MeasurementSet) -> tuple[float, float]:
    """Consistency and distance error [m] of the nominal model (nothing fitted)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        err = calibrate(
            model, data, options=SolverOptions(max_iter=0), checks=CheckOptions(check_data=False)
        ).train_errors
    return float(err.consistency), float(err.distance_error)


def run_robot(
    mukca: Path, robot: str, model: DHModel, trainings: list[str] | None, lopo: bool
) -> dict[str, Any]:
    """Every single-placement training of one robot, and leave-one-placement-out."""
    folders = sorted(p for p in (mukca / robot).iterdir() if p.is_dir())
    sets = {f.name: read_sockets([f], model.joint_names, distances=[DISTANCE]) for f in folders}
    names = list(sets)
    nominal = {p: nominal_errors(model, d) for p, d in sets.items()}
    out: dict[str, Any] = {"placements": names, "rows": {p: d.n_samples for p, d in sets.items()}}
    out["nominal"] = {p: {"consistency": c, "distance_error": e} for p, (c, e) in nominal.items()}
    splits: dict[str, Any] = {}
    for train_name in trainings or names:
        train = sets[train_name]
        row: dict[str, Any] = {}
        for setting in SETTINGS:
            res = fit(model, train, setting)
            tests = {p: res.evaluate(d) for p, d in sets.items() if p != train_name}
            row[setting] = {
                "success": bool(res.success),
                "iterations": int(res.nit),
                "train": {
                    "consistency": res.train_errors.consistency,
                    "distance_error": res.train_errors.distance_error,
                },
                "test": {
                    p: {"consistency": e.consistency, "distance_error": e.distance_error}
                    for p, e in tests.items()
                },
                "held_out_consistency": float(np.mean([e.consistency for e in tests.values()])),
                "held_out_distance_error": float(
                    np.mean([e.distance_error for e in tests.values()])
                ),
            }
        others = [p for p in names if p != train_name]
        row["nominal"] = {
            "held_out_consistency": float(np.mean([nominal[p][0] for p in others])),
            "held_out_distance_error": float(np.mean([nominal[p][1] for p in others])),
        }
        splits[train_name] = row
    out["splits"] = splits
    if lopo:
        out["leave_one_out"] = {}
        for setting in ("default", "prior"):
            per: dict[str, Any] = {}
            for test_name in names:
                train = MeasurementSet.concatenate([sets[p] for p in names if p != test_name])
                res = fit(model, train, setting)
                e = res.evaluate(sets[test_name])
                per[test_name] = {
                    "consistency": e.consistency,
                    "distance_error": e.distance_error,
                    "success": bool(res.success),
                    "status": int(res.status),
                }
            out["leave_one_out"][setting] = per
    return out


def _mm(x: float) -> str:
    return f"{x * 1e3:.3f}"


FAILED = "!"
"""Marks a figure of a fit that did not succeed (not converged, or implausible lengths)."""


def _flag(fit: dict[str, Any]) -> str:
    return "" if fit.get("success", True) else FAILED


def tables(robot: str, r: dict[str, Any]) -> list[str]:
    """Markdown tables of one robot (summary, per-split matrices, leave-one-out)."""
    names, splits = r["placements"], r["splits"]
    lines = [f"### {robot}", ""]
    lines.append(
        "Held-out mean over the other placements, consistency / distance error [mm] "
        "(training placement's own consistency in brackets):"
    )
    lines += ["", "| train on | rows | nominal | default | prior 2 mm, 2 mrad | paper 1e-4 |"]
    lines.append("| --- | ---: | --- | --- | --- | --- |")
    means: dict[str, list[tuple[float, float]]] = {s: [] for s in ("nominal", *SETTINGS)}
    for p, row in splits.items():
        cells = []
        for s in ("nominal", *SETTINGS):
            c, d = row[s]["held_out_consistency"], row[s]["held_out_distance_error"]
            means[s].append((c, d))
            own = "" if s == "nominal" else f" ({_mm(row[s]['train']['consistency'])})"
            cells.append(f"{_mm(c)} / {_mm(d)}{own}{_flag(row[s])}")
        bold = "**" if BAR[robot][0] == p else ""
        lines.append(f"| {bold}{p}{bold} | {r['rows'][p]} | " + " | ".join(cells) + " |")
    if len(splits) > 1:
        cells = [
            f"{_mm(float(np.mean([c for c, _ in v])))} / {_mm(float(np.mean([d for _, d in v])))}"
            for v in means.values()
        ]
        lines.append("| mean | | " + " | ".join(cells) + " |")
    bar_p, bar_c, bar_d = BAR[robot]
    lines += ["", f"The bar (original optimiser, trained on `{bar_p}`): {bar_c} / {bar_d} mm.", ""]
    lines += [f"`{FAILED}`: the fit did not succeed (not converged in 100 iterations, or DH lengths "
              "moved implausibly: `success` false); its figures are those of where it stopped.", ""]  # fmt: skip
    for s in SETTINGS:
        for metric, label in (("consistency", "consistency"), ("distance_error", "distance error")):
            lines.append(f"{s}: held-out {label} [mm], train (rows) x test (columns):")
            lines += ["", "| train \\ test | " + " | ".join(names) + " |"]
            lines.append("| --- |" + " ---: |" * len(names))
            for p, row in splits.items():
                cells = [
                    f"({_mm(row[s]['train'][metric])})"
                    if q == p
                    else _mm(row[s]["test"][q][metric])
                    for q in names
                ]
                cells[0] += _flag(row[s])
                lines.append(f"| {p} | " + " | ".join(cells) + " |")
            lines.append("")
    lines.append("Nominal model per placement, consistency / distance error [mm]: " + ", ".join(
        f"{p} {_mm(v['consistency'])} / {_mm(v['distance_error'])}" for p, v in r["nominal"].items()
    ) + ".")  # fmt: skip
    lines.append("")
    if "leave_one_out" in r:
        lines.append(
            "Leave one placement out (train on all the others), consistency / distance error [mm]:"
        )
        lines += ["", "| test | " + " | ".join(r["leave_one_out"]) + " |"]
        lines.append("| --- |" + " --- |" * len(r["leave_one_out"]))
        for p in names:
            cells = [
                f"{_mm(v[p]['consistency'])} / {_mm(v[p]['distance_error'])}{_flag(v[p])}"
                for v in r["leave_one_out"].values()
            ]
            lines.append(f"| {p} | " + " | ".join(cells) + " |")
        cells = [
            f"{_mm(float(np.mean([x['consistency'] for x in v.values()])))} / "
            f"{_mm(float(np.mean([x['distance_error'] for x in v.values()])))}"
            for v in r["leave_one_out"].values()
        ]
        lines += ["| mean | " + " | ".join(cells) + " |", ""]
    return lines


def figure(results: dict[str, Any], out: Path, show: bool) -> None:
    """Held-out consistency per training placement and setting (one panel per robot)."""
    from matplotlib.figure import Figure

    from kalibrot_pin.plots import save_figure

    fig = Figure(figsize=(11, 4), layout="constrained")
    axes = fig.subplots(1, len(results), squeeze=False)[0]
    for ax, (robot, r) in zip(axes, results.items(), strict=True):
        names = list(r["splits"])
        x = np.arange(len(names))
        for i, s in enumerate(SETTINGS):
            ax.bar(
                x + (i - 1) * 0.27,
                [r["splits"][p][s]["held_out_consistency"] * 1e3 for p in names],
                0.27,
                label=s,
            )
        bar_p, bar_c, _ = BAR[robot]
        if bar_p in names:
            xb = names.index(bar_p)
            ax.plot([xb - 0.45, xb + 0.45], [bar_c, bar_c], "k--", lw=1.5,
                    label=f"original optimiser ({bar_p})")  # fmt: skip
        ax.set_xticks(x, names, rotation=30, ha="right")
        ax.set_ylabel("held-out consistency [mm]")
        ax.set_title(f"{robot}: trained on one placement, tested on the others")
        ax.legend(fontsize=8)
    save_figure(fig, out / "mukca_held_out")
    if show:  # pragma: no cover - interactive
        import matplotlib.pyplot as plt

        plt.imshow(plt.imread(out / "mukca_held_out.png"))
        plt.axis("off")
        plt.show()


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mukca", type=Path, default=DEFAULT_MUKCA, help="the MUKCa folder")
    parser.add_argument("--out", type=Path, default=Path("mukca-out"), metavar="DIR")
    parser.add_argument(
        "--quick", action="store_true", help="only the bar splits (front, front_center)"
    )
    parser.add_argument("--show", action="store_true", help="show the figure in a window")
    args = parser.parse_args(argv)
    if not (args.mukca / "panda.urdf").is_file():
        raise SystemExit(f"{args.mukca}/panda.urdf not found (use --mukca)")
    args.out.mkdir(parents=True, exist_ok=True)
    model = dh_from_urdf(args.mukca / "panda.urdf", tip="ball_link").model
    results: dict[str, Any] = {}
    lines: list[str] = []
    for robot in ROBOTS:
        trainings = [BAR[robot][0]] if args.quick else None
        r = run_robot(args.mukca, robot, model, trainings, lopo=not args.quick)
        results[robot] = r
        lines += tables(robot, r)
        print(f"=== {robot}: {len(r['placements'])} placements ({', '.join(r['placements'])})")
        print(f"  {'train on':<13} {'rows':>4}  held-out consistency / distance error [mm]")
        print(f"  {'':<13} {'':>4}  {'nominal':<15} " + " ".join(f"{s:<15}" for s in SETTINGS))
        for p, row in r["splits"].items():
            cells = [
                f"{_mm(row[s]['held_out_consistency'])} / {_mm(row[s]['held_out_distance_error'])}"
                f"{_flag(row[s])}"
                for s in ("nominal", *SETTINGS)
            ]
            print(f"  {p:<13} {r['rows'][p]:>4}  " + " ".join(f"{c:<15}" for c in cells))
        if len(r["splits"]) > 1:
            cells = [
                f"{_mm(float(np.mean([row[s]['held_out_consistency'] for row in r['splits'].values()])))}"
                f" / {_mm(float(np.mean([row[s]['held_out_distance_error'] for row in r['splits'].values()])))}"
                for s in ("nominal", *SETTINGS)
            ]  # fmt: skip
            print(f"  {'mean':<13} {'':>4}  " + " ".join(f"{c:<15}" for c in cells))
        bar_p, bar_c, bar_d = BAR[robot]
        print(f"  bar (original optimiser, trained on {bar_p}): {bar_c:.3f} / {bar_d:.2f}")
        for s, per in r.get("leave_one_out", {}).items():
            c = np.mean([v["consistency"] for v in per.values()])
            d = np.mean([v["distance_error"] for v in per.values()])
            bad = [p for p, v in per.items() if not v["success"]]
            note = f" ({FAILED} failed when testing on {', '.join(bad)})" if bad else ""
            print(f"  leave one placement out, {s}: {_mm(float(c))} / {_mm(float(d))}{note}")
    print(f"  ({FAILED}: the fit did not succeed: not converged, or implausible DH lengths)")
    (args.out / "mukca_tables.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    (args.out / "mukca_tables.json").write_text(json.dumps(results, indent=1) + "\n", "utf-8")
    figure(results, args.out, args.show)
    print(f"wrote mukca_tables.md, mukca_tables.json, mukca_held_out.png into {args.out}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

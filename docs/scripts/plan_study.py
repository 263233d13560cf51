"""The numbers behind ``docs/campaign.md``: planned campaigns, predicted and achieved accuracy.

Every campaign is simulated end to end: a "true" robot off the nominal URDF by about 1 mm /
0.15 deg (joint offsets 0.2 deg, :func:`kalibrot_pin.data.perturb_model`), the planned (or
random) configurations measured with Gaussian noise, :func:`kalibrot_pin.solvers.calibrate`
from the nominal model, and the calibrated model judged on 1,000 held-out configurations of
the working volume (uniform within the joint limits less 2 %, free of self-collision):

* **points** (a tracker 2 m away, unknown pose, marker (0.05, 0, 0.1) m on the tip): the
  test position RMS against noisy held-out measurements (what ``calibrate`` reports) and
  the model's own error (against the noise-free truth);
* **fixed points** (the ball seated in two sockets 0.2 m apart, their distance known to
  0.05 mm, seating noise 0.05 mm per coordinate): the calibrated model's error on the
  held-out tool points after the best rigid motion (the world the fixed points cannot place).

Part 1 compares the prediction of ``plan`` with the achieved held-out RMS on UR5, Panda and
Kinova (30 configurations, 5 seeds: pool, true robot and noise change with the seed). Part 2
draws the achieved RMS against the number of configurations for planned and uniformly
random designs (the same constraints: within the joint limits, no self-collision; for
fixed points, random configurations that seat the ball, by inverse kinematics from uniform
starts) and reads off how many random configurations give the planned accuracy.

Run ``python docs/scripts/plan_study.py`` (10 to 20 minutes on 2 cores); it prints Markdown
tables and writes ``docs/img/campaign-plan.png``. ``--quick`` runs fewer seeds and counts.
"""

from __future__ import annotations

import argparse
import math
import os
import time
import warnings
from pathlib import Path

import numpy as np

from kalibrot_pin.analysis import DEFAULT_MARKER, SelfCollision, plan_campaign, planning_limits
from kalibrot_pin.data import (
    MeasurementSet,
    perturb_model,
    random_configurations,
    reach_points,
    simulate_measurements,
)
from kalibrot_pin.geometry import kabsch, matrix_from_rpy, transform
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.solvers import calibrate
from kalibrot_pin.urdf import load_robot_chain

NOISE = 5e-5  # [m] per coordinate (tracker noise, seating noise)
DISTANCE_ACCURACY = 5e-5  # [m] of the known socket distance (calibrate's default)
FRAME = transform(matrix_from_rpy(np.array([0.1, -0.2, 2.5])), np.array([1.8, -0.4, 0.3]))
MARKER = np.array(DEFAULT_MARKER)
HELD_OUT = 1000
ROOT = Path(__file__).resolve().parents[2]


def held_out(chain, collision: SelfCollision, rng: np.random.Generator) -> np.ndarray:
    """Configurations of the working volume: uniform within the limits, no self-collision."""
    q = random_configurations(planning_limits(chain.model, 0.02), 2 * HELD_OUT, rng)
    return q[~collision.colliding(q)][:HELD_OUT]


def random_free(chain, collision: SelfCollision, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` uniformly random configurations within the joint limits, no self-collision."""
    q = random_configurations(planning_limits(chain.model, 0.02), 3 * n + 20, rng)
    return q[~collision.colliding(q)][:n]


# --------------------------------------------------------------------------- points
def points_trial(chain, q: np.ndarray, seed: int, collision: SelfCollision) -> tuple[float, float]:
    """Calibrate one simulated tracker campaign at ``q``; (test RMS vs noisy, model RMS) [m]."""
    rng = np.random.default_rng(1000 + seed)
    nominal = chain.model
    true = perturb_model(nominal, rng=rng)
    data = simulate_measurements(
        true, q, measurement_frame=FRAME, markers=[MARKER], noise_position=NOISE, rng=rng
    )
    qt = held_out(chain, collision, rng)
    noisy = simulate_measurements(
        true, qt, measurement_frame=FRAME, markers=[MARKER], noise_position=NOISE, rng=rng
    )
    clean = simulate_measurements(true, qt, measurement_frame=FRAME, markers=[MARKER])
    res = calibrate(nominal, data, test=noisy, rng=seed)
    return float(res.test_errors.position_rms), float(res.evaluate(clean).position_rms)


# --------------------------------------------------------------------------- fixed points
def socket_configurations(chain, sockets, labels, n, collision, rng) -> tuple[np.ndarray, list]:
    """``n`` random configurations seating the ball, split over the sockets.

    As ``plan`` accepts them: inverse kinematics from uniform starts, within the limits, no
    self-collision.
    """
    lim = planning_limits(chain.model, 0.02)
    rev = ~np.asarray(chain.model.is_prismatic)
    qs, labs = [], []
    for g, (lab, P) in enumerate(zip(labels, sockets, strict=True)):
        need = n // len(labels) + (1 if g < n % len(labels) else 0)
        found = np.zeros((0, chain.model.n_joints))
        while found.shape[0] < need:
            start = lim[:, 0] + rng.random((4 * need + 8, lim.shape[0])) * (lim[:, 1] - lim[:, 0])
            q, ok = reach_points(chain.model, start, np.tile(P, (start.shape[0], 1)), marker=MARKER)
            mid = 0.5 * (lim[rev, 0] + lim[rev, 1])
            q[:, rev] -= 2 * np.pi * np.round((q[:, rev] - mid) / (2 * np.pi))
            ok &= np.all((q >= lim[:, 0]) & (q <= lim[:, 1]), axis=1)
            q = q[ok]
            q = q[~collision.colliding(q)]
            found = np.vstack([found, q])
        qs.append(found[:need])
        labs += [lab] * need
    return np.vstack(qs), labs


def fixed_trial(chain, q, labels, sockets, seed, collision, distance_std) -> float:
    """Calibrate one simulated ball-in-socket campaign; the model's aligned error [m]."""
    rng = np.random.default_rng(2000 + seed)
    nominal = chain.model
    true = perturb_model(nominal, rng=rng)
    index = {lab: k for k, lab in enumerate(dict.fromkeys(labels))}
    target = np.array([sockets[index[lab]] for lab in labels])
    target = target + rng.normal(0.0, NOISE, size=target.shape)  # seating noise
    seated, ok = reach_points(true, q, target, marker=MARKER)  # the operator seats the ball
    assert np.all(ok), "the true robot cannot seat the ball at a planned configuration"
    names = list(index)
    # the fixture's error: one draw per seed, the same for every N and design
    fixture = np.random.default_rng(3000 + seed).normal(0.0, distance_std)
    d = float(np.linalg.norm(sockets[0] - sockets[1])) + fixture
    data = MeasurementSet(
        q=seated,
        joint_names=nominal.joint_names,
        points=np.zeros((len(labels), 0, 3)),
        labels={"point": tuple(labels)},
        distances=((names[0], names[1], d),),
    )
    res = calibrate(nominal, data, rng=seed)
    qt = held_out(chain, collision, rng)
    T_true = forward_kinematics(true, qt).transforms()
    p_true = T_true[:, :3, :3] @ MARKER + T_true[:, :3, 3]
    T_cal = forward_kinematics(res.model, qt).transforms()
    m_cal = np.asarray(res.markers[0])[:3, 3]
    p_cal = T_cal[:, :3, :3] @ m_cal + T_cal[:, :3, 3]
    T = kabsch(p_cal, p_true)
    aligned = p_cal @ T[:3, :3].T + T[:3, 3]
    return float(np.sqrt(np.mean(np.sum((aligned - p_true) ** 2, axis=1))))


# --------------------------------------------------------------------------- the study
def prediction_table(robots, n: int, seeds) -> list[str]:
    """Predicted against achieved held-out RMS per robot (Markdown rows)."""
    lines = [
        "| robot | identifiable | predicted held-out RMS [mm] | achieved [mm] | achieved / "
        "predicted | predicted model error [mm] | achieved [mm] | achieved / predicted |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in robots:
        chain = load_robot_chain(name)
        collision = SelfCollision(chain)
        pred, ach, pm, am = [], [], [], []
        for seed in seeds:
            plan = plan_campaign(chain, n, noise=NOISE, rng=seed)
            total, model = points_trial(chain, plan.q, seed, collision)
            pred.append(plan.predicted_rms)
            ach.append(total)
            pm.append(plan.predicted_model_rms**2)
            am.append(model**2)
            print(
                f"  {name} seed {seed}: predicted {plan.predicted_rms * 1e3:.4f} achieved "
                f"{total * 1e3:.4f} | model {plan.predicted_model_rms * 1e3:.4f} "
                f"{model * 1e3:.4f} mm",
                flush=True,
            )
        p, a = float(np.mean(pred)), float(np.mean(ach))
        p2, a2 = math.sqrt(np.mean(pm)), math.sqrt(np.mean(am))
        lines.append(
            f"| {name} | {len(plan.identifiable)} | {p * 1e3:.4f} | {a * 1e3:.4f} | {a / p:.3f} | "
            f"{p2 * 1e3:.4f} | {a2 * 1e3:.4f} | {a2 / p2:.3f} |"
        )
    return lines


def n_for(rms_target: float, counts, rms) -> float:
    """Configurations a design family needs for ``rms_target`` (NaN: not within its counts).

    Log-log interpolation of its curve ``rms(counts)``.
    """
    x, y, t = (
        np.log(np.asarray(counts, float)),
        np.log(np.asarray(rms, float)),
        math.log(rms_target),
    )
    if t >= y[0]:
        return float(counts[0])
    for k in range(1, len(x)):
        if t >= y[k]:
            f = (t - y[k - 1]) / (y[k] - y[k - 1])
            return float(math.exp(x[k - 1] + f * (x[k] - x[k - 1])))
    return math.nan


def curves(counts, seeds, *, kind: str, distance_std: float = DISTANCE_ACCURACY):
    """Achieved and predicted model error against N, planned and random (UR5)."""
    chain = load_robot_chain("ur5")
    collision = SelfCollision(chain)
    out = {"planned": [], "random": [], "predicted": [], "predicted_random": [], "total": []}
    sockets = None
    for n in counts:
        planned, rand, pred, pred_r, total = [], [], [], [], []
        for seed in seeds:
            rng = np.random.default_rng(500 + seed)
            if kind == "points":
                plan = plan_campaign(chain, n, noise=NOISE, rng=seed)
                t, m = points_trial(chain, plan.q, seed, collision)
                tr, mr = points_trial(chain, random_free(chain, collision, n, rng), seed, collision)
                total.append((t, tr))
            else:
                plan = plan_campaign(
                    chain,
                    n,
                    measure="fixed-points",
                    noise=NOISE,
                    distance_std=distance_std,
                    rng=seed,
                )
                sockets = np.array([plan.targets[k] for k in ("P1", "P2")])
                m = fixed_trial(
                    chain, plan.q, list(plan.labels), sockets, seed, collision, distance_std
                )
                qr, lr = socket_configurations(chain, sockets, ["P1", "P2"], n, collision, rng)
                mr = fixed_trial(chain, qr, lr, sockets, seed, collision, distance_std)
            planned.append(m**2)
            rand.append(mr**2)
            pred.append(plan.predicted_model_rms**2)
            pred_r.append(plan.random_model_rms**2)
        out["planned"].append(math.sqrt(np.mean(planned)))
        out["random"].append(math.sqrt(np.mean(rand)))
        out["predicted"].append(math.sqrt(np.mean(pred)))
        out["predicted_random"].append(math.sqrt(np.mean(pred_r)))
        if total:
            out["total"].append(tuple(float(np.mean(v)) for v in zip(*total, strict=True)))
        print(
            f"  {kind} N={n}: planned {out['planned'][-1] * 1e3:.4f} (predicted "
            f"{out['predicted'][-1] * 1e3:.4f}), random {out['random'][-1] * 1e3:.4f} "
            f"(predicted {out['predicted_random'][-1] * 1e3:.4f}) mm",
            flush=True,
        )
    return out


def curve_table(counts, c, kind: str) -> list[str]:
    """The curves as Markdown rows, with the random N that gives the planned accuracy."""
    head = "| N | planned: achieved model error [mm] | predicted [mm] | random: achieved [mm] | "
    head += "predicted [mm] | random N for the planned accuracy: achieved, predicted | "
    head += "N planned / N random: achieved, predicted |"
    if kind == "points":
        head += " test RMS planned / random [mm] |"
    lines = [head, "|" + " --- |" * (head.count("|") - 1)]
    for k, n in enumerate(counts):
        nr = n_for(c["planned"][k], counts, c["random"])
        npr = n_for(c["predicted"][k], counts, c["predicted_random"])

        def fmt(v: float, form: str) -> str:
            return form.format(v) if math.isfinite(v) else f"> {counts[-1]}"

        row = (
            f"| {n} | {c['planned'][k] * 1e3:.4f} | {c['predicted'][k] * 1e3:.4f} | "
            f"{c['random'][k] * 1e3:.4f} | {c['predicted_random'][k] * 1e3:.4f} | "
            f"{fmt(nr, '{:.1f}')}, {fmt(npr, '{:.1f}')} | "
            f"{fmt(n / nr, '{:.2f}')}, {fmt(n / npr, '{:.2f}')} |"
        )
        if kind == "points":
            t, tr = c["total"][k]
            row += f" {t * 1e3:.4f} / {tr * 1e3:.4f} |"
        lines.append(row)
    return lines


def figure(panels, path: Path) -> None:
    """One log-log panel per (counts, curves, title): achieved and predicted, planned and random."""
    from matplotlib.figure import Figure

    from kalibrot_pin.plots import save_figure

    fig = Figure(figsize=(5.4 * len(panels), 4.2), layout="constrained")
    for i, (counts, c, title) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        mm = 1e3
        ax.plot(counts, np.array(c["planned"]) * mm, "o-", color="C0", label="planned, achieved")
        ax.plot(counts, np.array(c["predicted"]) * mm, "--", color="C0", label="planned, predicted")
        ax.plot(counts, np.array(c["random"]) * mm, "s-", color="C1", label="random, achieved")
        ax.plot(
            counts, np.array(c["predicted_random"]) * mm, ":", color="C1", label="random, predicted"
        )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(counts, [str(n) for n in counts])
        values = np.concatenate([np.asarray(c[k]) * mm for k in ("planned", "random")])
        ticks = [t for t in (0.02, 0.03, 0.05, 0.07, 0.1, 0.15, 0.2, 0.3, 0.5, 1.0)]
        ticks = [t for t in ticks if values.min() / 1.2 <= t <= values.max() * 1.2]
        ax.set_yticks(ticks, [f"{t:g}" for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel("configurations N")
        ax.set_ylabel("model error over the working volume [mm]")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    save_figure(fig, path, formats=("png",))


def types_table() -> list[str]:
    """Predicted model error of D- and E-optimal plans and of random designs, per type."""
    lines = [
        "| robot | measure | D-optimal [mm] | E-optimal [mm] | random from the pool [mm] | "
        "D / random | plan time D [s] |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in ("ur5", "panda"):
        chain = load_robot_chain(name)
        for measure in ("points", "pose", "fixed-points", "plane"):
            t = time.perf_counter()
            d = plan_campaign(chain, 30, measure=measure, noise=NOISE, rng=0)
            td = time.perf_counter() - t
            e = plan_campaign(chain, 30, measure=measure, noise=NOISE, criterion="E", rng=0)
            lines.append(
                f"| {name} | {measure} | {d.predicted_model_rms * 1e3:.4f} | "
                f"{e.predicted_model_rms * 1e3:.4f} | {d.random_model_rms * 1e3:.4f} | "
                f"{d.predicted_model_rms / d.random_model_rms:.2f} | {td:.1f} |"
            )
    return lines


def main() -> None:
    """Run the study, print the tables, write the figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer seeds and counts")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "campaign-plan")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    seeds = range(2) if args.quick else range(5)
    t0 = time.perf_counter()
    print("## Prediction against calibration (points, 0.05 mm, N = 30)\n", flush=True)
    table = prediction_table(("ur5", "panda", "kinova"), 30, seeds)
    print("\n".join(table), flush=True)
    counts_p = [10, 15, 20, 30, 45, 60, 90] if not args.quick else [10, 20, 40]
    counts_f = [12, 15, 20, 30, 45, 60, 90] if not args.quick else [12, 20, 40]
    curve_seeds = range(2) if args.quick else range(6)
    fixed_seeds = range(2) if args.quick else range(12)
    print("\n## Points: planned against random (UR5)\n", flush=True)
    cp = curves(counts_p, curve_seeds, kind="points")
    print("\n".join(curve_table(counts_p, cp, "points")), flush=True)
    panels = [(counts_p, cp, "UR5, points in a tracker's frame (0.05 mm)")]
    for std in (DISTANCE_ACCURACY, DISTANCE_ACCURACY / 10):
        title = f"distance known to {std * 1e3:g} mm"
        print(f"\n## Fixed points: planned against random (UR5, {title})\n", flush=True)
        cf = curves(counts_f, fixed_seeds, kind="fixed", distance_std=std)
        print("\n".join(curve_table(counts_f, cf, "fixed")), flush=True)
        panels.append((counts_f, cf, f"UR5, ball in 2 sockets, {title}"))
    figure(panels, args.out)
    print("\n## Every measurement type: predicted, planned against random (N = 30)\n")
    print("\n".join(types_table()), flush=True)
    print(
        f"\nwrote {args.out}.png; {time.perf_counter() - t0:.0f} s, load average "
        f"{os.getloadavg()[0]:.1f}"
    )


if __name__ == "__main__":
    main()

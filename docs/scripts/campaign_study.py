"""The numbers behind ``docs/campaign.md``: how many configurations, which, what to measure.

A UR5 (example-robot-data, modified DH) off by ~1 mm / 0.15 deg is measured by a sensor of
unknown pose; for each setting, 5 seeds are calibrated and the held-out position RMS (200
random test configurations) and the observability of the identifiable subset are averaged.
Run ``python docs/scripts/campaign_study.py`` (about a minute); it prints Markdown tables.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
from kalibrot_pin.geometry import matrix_from_rpy, transform
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import calibrate
from kalibrot_pin.urdf import load_robot_chain

NOISE = 1e-4  # [m] per coordinate
FRAME = transform(matrix_from_rpy(np.array([0.02, -0.03, 2.4])), np.array([2.1, -0.6, 0.35]))
SEEDS = range(5)


def trial(
    m: int,
    seed: int,
    *,
    orientation: bool = False,
    marker=(0.01, -0.02, 0.1),
    estimate_markers: bool = True,
    limits_scale: float = 1.0,
    auto_weights: bool = False,
):
    """Calibrate one simulated campaign; (test RMS [m], log O1, O3, rank)."""
    chain = load_robot_chain("ur5", convention="modified")
    rng = np.random.default_rng(seed)
    true = perturb_model(chain.model, rng=rng)
    lim = np.array([[-np.pi, np.pi]] * chain.model.n_joints) * limits_scale
    q = random_configurations(lim, m, rng)
    qt = random_configurations(np.array([[-np.pi, np.pi]] * chain.model.n_joints), 200, rng)
    kw = dict(
        measurement_frame=FRAME,
        markers=[np.array(marker)],
        noise_position=NOISE,
        orientation=orientation,
        noise_orientation=math.radians(0.05) if orientation else 0,
    )
    train = simulate_measurements(true, q, rng=rng, **kw)
    test = simulate_measurements(true, qt, rng=rng, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = calibrate(
            chain.model,
            train,
            problem=ProblemOptions(markers="estimate" if estimate_markers else np.array([marker])),
            test=test,
            auto_weights=auto_weights,
        )
    return r.test_errors.position_rms, r.observability.log_o1, r.observability.o3, r.rank


def table(title, rows):
    """Print a Markdown table of the mean over seeds of each setting."""
    print(f"\n{title}\n")
    print("| setting | test position RMS [mm] | RMS / noise floor | log O1 | O3 | rank |")
    print("| --- | --- | --- | --- | --- | --- |")
    floor = NOISE * math.sqrt(3)
    for label, kw in rows:
        out = np.array([trial(seed=s, **kw) for s in SEEDS])
        rms, o1, o3, rank = out.mean(axis=0)
        print(
            f"| {label} | {rms * 1e3:.4f} | {rms / floor:.3f} | {o1:.1f} | {o3:.3g} | {rank:.0f} |"
        )


if __name__ == "__main__":
    table(
        "Number of configurations (positions, marker estimated)",
        [(f"M = {m}", dict(m=m)) for m in (15, 25, 50, 100, 200, 400)],
    )
    table(
        "Which configurations (M = 50)",
        [
            (f"joints within {s:.0%} of +-pi", dict(m=50, limits_scale=s))
            for s in (0.1, 0.25, 0.5, 1.0)
        ],
    )
    table(
        "Position only vs full pose (M = 50)",
        [
            ("positions", dict(m=50)),
            ("positions + orientation (0.05 deg)", dict(m=50, orientation=True)),
            (
                "positions + orientation (0.05 deg), `auto_weights=True`",
                dict(m=50, orientation=True, auto_weights=True),
            ),
        ],
    )
    table(
        "Marker offset (M = 50)",
        [
            ("marker known (fixed at its true offset)", dict(m=50, estimate_markers=False)),
            ("marker 10 cm off the flange, estimated", dict(m=50)),
            ("marker on the flange axis (0, 0, 0.1), estimated", dict(m=50, marker=(0, 0, 0.1))),
        ],
    )

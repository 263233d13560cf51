# /// script
# requires-python = ">=3.10"
# dependencies = ["kalibrot-pin"]
# ///
"""Reproduce the simulated experiments of the Kalibrot paper (Cursi et al., IROS 2021).

Step by step, for the planar 3R arm (Table Ia), the Stanford arm (Table Ib) and the
KUKA-size 7R arm of Kalibrot's tests:

1. take the paper's true and initial DH tables, bounds, estimated parameters and pose
   components (:func:`kalibrot_pin.data.paper.paper_3r`, :func:`~kalibrot_pin.data.paper.paper_stanford`,
   :func:`~kalibrot_pin.data.paper.paper_kuka`);
2. simulate the paper's protocol: 51 samples of a sinusoid for each of the 2^n - 1 subsets
   of moving joints, Gaussian noise of 0.1 m on x, y, z and 0.05 on every quaternion
   component (positions only for the 7R arm, as in Kalibrot's test);
3. calibrate with both solvers (``pinv``: damped least squares; ``qp``: box-constrained
   steps within the paper's bounds), with Kalibrot's quaternion residual and damping;
4. print the parameter errors against the truth, the iterations, what the data cannot
   identify (the paper finds a3 and d4 on the Stanford arm) and the errors of the
   calibrated model against the true one on noise-free poses;
5. save Figure 4-, 5- and 6-like plots (parameter errors, identification matrix,
   convergence) as PNG and SVG into ``--out``.

Run: ``python examples/reproduce_kalibrot_paper.py --out paper-out`` (about 10 s).
"""

from __future__ import annotations

import argparse
import math
import time
import warnings
from pathlib import Path

import numpy as np

from kalibrot_pin import plots
from kalibrot_pin.analysis import base_parameters
from kalibrot_pin.data import simulate_measurements
from kalibrot_pin.data.paper import COMPONENTS, paper_3r, paper_kuka, paper_stanford
from kalibrot_pin.model import forward_kinematics, pose_jacobian
from kalibrot_pin.problem import ProblemOptions
from kalibrot_pin.solvers import CheckOptions, SolverOptions, calibrate

NOISE_POSITION = 0.1  # [m], the paper's noise on x, y, z
NOISE_QUATERNION = 0.05  # on each quaternion component
CASES = {"3r": paper_3r, "stanford": paper_stanford, "kuka": paper_kuka}


def errors(estimate: np.ndarray, true: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """``estimate - true``, with angle differences wrapped to [-pi, pi)."""
    e = np.asarray(estimate - true, dtype=float)
    angle = np.array([not n.startswith(("d", "a")) or n.startswith("alpha") for n in names])
    e[angle] = (e[angle] + np.pi) % (2 * np.pi) - np.pi
    return e


def run_case(name: str, out: Path, seed: int) -> dict[str, object]:
    """Simulate one paper case, calibrate it with both solvers, plot and print the outcome."""
    case = CASES[name]()
    q = case.configurations()
    with_orientation = any(c.startswith("q") for c in case.components)
    data = simulate_measurements(
        case.true,
        q,
        orientation=with_orientation,
        noise_position=NOISE_POSITION,
        quaternion_noise=NOISE_QUATERNION if with_orientation else None,
        rng=np.random.default_rng(seed),
    )
    names = case.initial.parameter_names
    estimate = [n for n, e in zip(names, case.estimate, strict=True) if e]
    weights = {c: float(c in case.components) for c in COMPONENTS}
    if not with_orientation:
        weights = {c: weights[c] for c in ("x", "y", "z")}
    print(
        f"\n=== {name}: {case.true.n_joints} joints ({''.join(t[0] for t in case.true.joint_types)}), "
        f"{data.n_samples} configurations, components {', '.join(case.components)}"
    )
    print(
        f"    estimated: {len(estimate)} of {len(names)} DH parameters; "
        f"noise {NOISE_POSITION} m"
        + (f" / {NOISE_QUATERNION} per quaternion component" if with_orientation else "")
    )
    fk_true = forward_kinematics(case.true, q)
    results = {}
    for solver in ("pinv", "qp"):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the held parameters are printed below
            res = calibrate(
                case.initial,
                data,
                problem=ProblemOptions(
                    estimate=estimate,
                    bounds=(case.lower, case.upper),
                    weights=weights,
                    orientation="quaternion" if with_orientation else "none",
                    measurement_frame="identity",
                    markers=None,
                ),
                options=SolverOptions(damping=case.damping, max_iter=200),
                checks=CheckOptions(max_residual=1.0, max_rotation_residual=math.pi),
                solver=solver,
            )
        elapsed = time.perf_counter() - t0
        results[solver] = res
        fk = forward_kinematics(res.model, q)
        pos_rmse = math.sqrt(np.mean(np.sum((fk.positions - fk_true.positions) ** 2, axis=1)))
        rel = np.einsum("mji,mjk->mik", fk.rotations, fk_true.rotations)
        ang = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
        err = errors(res.model.vector, case.true.vector, names)
        moved = [i for i, n in enumerate(names) if n in res.estimated_names]
        worst = max(moved, key=lambda i: abs(err[i]))
        print(
            f"  {solver:<4} {res.message.split(':')[0]}: {res.nit} iterations, cost "
            f"{res.initial_cost:.5g} -> {res.cost:.5g} (2 cost / M, the form of Kalibrot's err "
            "on sign-aligned, renormalised quaternions: "
            f"{2 * res.initial_cost / data.n_samples:.4g} -> {2 * res.cost / data.n_samples:.4g}), "
            f"{elapsed:.2f} s"
        )
        print(
            f"       vs true model: position RMSE {pos_rmse * 1e3:.1f} mm"
            + (
                f", rotation RMS {math.degrees(math.sqrt(np.mean(ang**2))):.2f} deg"
                if with_orientation
                else ""
            )
            + f"; largest error of an estimated parameter: {names[worst]} {err[worst]:+.4f}"
        )
    res = results["pinv"]
    print("  parameter errors (estimate - true) [m or rad]:")
    print("    " + " ".join(f"{n:>8}" for n in ["", *estimate[:12]]))
    for solver, r in results.items():
        e = errors(r.model.vector, case.true.vector, names)
        row = [e[names.index(n)] for n in estimate[:12]]
        print("    " + f"{solver:>8} " + " ".join(f"{v:>8.4f}" for v in row))
    if name == "stanford":
        for solver, r in results.items():
            e = errors(r.model.vector, case.true.vector, names)
            t3, t4 = e[names.index("theta3")], e[names.index("theta4")]
            print(
                f"    {solver}: theta3 + theta4 error {t3 + t4:+.4f} rad (only the sum is "
                "identifiable: both rotate about the same axis while a3 = 0)"
            )
    if len(estimate) > 12:
        print(f"    ({len(estimate) - 12} more in {name}_parameter_errors_*.png)")
    # identifiability of the protocol itself, at the true model (the paper's Figure 5)
    J = pose_jacobian(
        case.true, q, orientation="angular" if with_orientation else "none", base_tool=False
    )
    rows = [
        i
        for i, c in enumerate(("x", "y", "z", "rx", "ry", "rz")[: J.shape[1]])
        if c in case.components
        or (c == "rz" and "qz" in case.components)
        or (c in ("rx", "ry") and name != "3r" and with_orientation)
    ]
    idx_est = [names.index(n) for n in estimate]
    bp = base_parameters(J[:, rows][:, :, idx_est], estimate)
    print(f"  identifiability of the protocol (true model): rank {bp.rank} of {len(estimate)}")
    if bp.dependent_names:
        print(
            f"    not identifiable separately: {', '.join(bp.dependent_names)}; "
            f"base parameters {', '.join(x for x in bp.expressions if ' ' in x)}"
        )
    print(f"  identifiability seen by calibrate(): rank {res.rank} of {len(estimate)} requested")
    if res.unidentifiable_names:
        combos = [x for x in res.base.expressions if " " in x]
        print(
            f"    not identifiable separately (held at the initial guess): "
            f"{', '.join(res.unidentifiable_names)}"
        )
        for c in combos:
            print(f"    base parameter: {c}")
    else:
        print("    every estimated parameter is identifiable on its own")
    # Figure 4: parameter errors; Figure 5: identification matrix; Figure 6: convergence
    idx = [names.index(n) for n in estimate]
    wrapped = {
        s: case.true.vector + errors(r.model.vector, case.true.vector, names)
        for s, r in results.items()
    }
    fig4 = plots.plot_parameter_errors(
        estimate,
        wrapped["pinv"][idx],
        case.true.vector[idx],
        initial=case.initial.vector[idx],
        title=f"{name}: parameter errors, pinv (Figure 4)",
    )
    ax_qp = plots.plot_parameter_errors(
        estimate,
        wrapped["qp"][idx],
        case.true.vector[idx],
        initial=case.initial.vector[idx],
        title=f"{name}: parameter errors, qp (Figure 4)",
    )
    fig5 = plots.plot_identification_matrix(
        res.base.K, res.base.names, title=f"{name}: identification matrix K (Figure 5)"
    )
    fig6 = plots.plot_convergence(
        {s: r.cost_history for s, r in results.items()}, title=f"{name}: convergence (Figure 6)"
    )
    written = []
    for stem, fig in (
        (f"{name}_parameter_errors_pinv", fig4),
        (f"{name}_parameter_errors_qp", ax_qp),
        (f"{name}_identification_matrix", fig5),
        (f"{name}_convergence", fig6),
    ):
        written += plots.save_figure(fig, out / stem)
    return {"results": results, "files": written}


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("kalibrot-paper-out"),
        metavar="DIR",
        help="folder for the figures (created)",
    )
    parser.add_argument(
        "--cases", default="3r,stanford,kuka", help="comma-separated cases among 3r, stanford, kuka"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated noise")
    parser.add_argument("--show", action="store_true", help="open the figures in a window")
    args = parser.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        parser.error(f"unknown case(s) {', '.join(unknown)}; choose among {', '.join(CASES)}")
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    files = []
    for name in cases:
        files += run_case(name, args.out, args.seed)["files"]
    print(f"\nwrote {len(files)} figure files into {args.out}/ in {time.perf_counter() - t0:.1f} s")
    if args.show:
        import matplotlib.image as mpimg
        import matplotlib.pyplot as plt

        for path in files:
            if path.suffix == ".png":
                plt.figure(path.stem)
                plt.imshow(mpimg.imread(path))
                plt.axis("off")
        plt.show()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

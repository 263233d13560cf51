# /// script
# requires-python = ">=3.10"
# dependencies = ["kalibrot-pin"]
# ///
"""What a calibration of a Kinova arm can identify, before measuring anything.

For the Kinova Jaco 6-DOF arm (example-robot-data ``kinova``), with standard DH and with
modified DH + Hayati's beta, the script builds the analytic calibration Jacobian at random
configurations (DH parameters plus the 6 + 6 base and tool increments) and prints:

* the rank and the number of base parameters, for position-only and full-pose data;
* the parameters that cannot be identified separately and the base parameters they
  form (the rows of the identification matrix K with several non-zeros);
* the observability indices O1 (as log), O2, O3, O4 of the identifiable subset, and
  how O1 and O3 grow with the number of configurations;
* the predicted standard deviation of each identifiable parameter for 0.05 mm noise.

It saves the identification matrix plot of each convention into ``--out``.

Run: ``python examples/identifiability_kinova.py --out kinova-out`` (a few seconds).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from kalibrot_pin import plots
from kalibrot_pin.analysis import base_parameters, observability_indices
from kalibrot_pin.data import random_configurations
from kalibrot_pin.model import BASE_TOOL_NAMES, pose_jacobian
from kalibrot_pin.urdf import load_robot_chain

SIGMA = 5e-5  # position noise per coordinate [m]


def is_length(name: str) -> bool:
    """Whether a parameter is a length [m] (d, a, base/tool x, y, z) rather than an angle."""
    return (
        name.startswith("d")
        or (name.startswith("a") and not name.startswith("alpha"))
        or name.endswith(("_x", "_y", "_z"))
    )


def analyse(convention: str, out: Path, m: int, seed: int) -> None:
    """Print the identifiability of the Kinova chain in one DH convention."""
    chain = load_robot_chain("kinova", convention=convention)
    model = chain.model
    names = (*model.parameter_names, *BASE_TOOL_NAMES)
    q = random_configurations(model, m, np.random.default_rng(seed))
    print(
        f"\n=== {convention} DH, Hayati links {list(chain.hayati_links)}: "
        f"{len(names)} parameters ({model.n_params} DH + 12 base/tool), {m} configurations"
    )
    for label, orientation in (("position only", "none"), ("full pose", "angular")):
        J = pose_jacobian(model, q, orientation=orientation)
        bp = base_parameters(J, names)
        print(
            f"  {label:<13}: rank {bp.rank} of {len(names)}; "
            f"{len(bp.dependent_names)} held: {', '.join(bp.dependent_names)}"
        )
        if label == "position only":
            combos = [x for x in bp.expressions if " " in x]
            print(f"    {len(combos)} base parameters are combinations, e.g.:")
            for c in combos[:4]:
                print(f"      {c}")
            Jr = J[:, :, bp.independent]
            o = observability_indices(Jr)
            print(
                f"    identifiable subset ({o.n_params} columns): log O1 {o.log_o1:.2f}, "
                f"O2 {o.o2:.4g}, O3 {o.o3:.4g}, O4 {o.o4:.4g}"
            )
            H = Jr.reshape(-1, Jr.shape[-1]).T @ Jr.reshape(-1, Jr.shape[-1])
            std = SIGMA * np.sqrt(np.diag(np.linalg.inv(H)))
            sub = [n for n, i in zip(names, bp.independent, strict=True) if i]
            lengths = [s for n, s in zip(sub, std, strict=True) if n[0] in "da" and n[1] != "l"]
            angles = [
                s for n, s in zip(sub, std, strict=True) if not (n[0] in "da" and n[1] != "l")
            ]
            print(
                f"    predicted std for {SIGMA * 1e3:.2f} mm noise: lengths up to "
                f"{max(lengths) * 1e3:.4f} mm, angles up to {np.degrees(max(angles)):.4f} deg"
            )
            K = bp.K
            ax = plots.plot_identification_matrix(
                K, names, title=f"Kinova, {convention} DH: identification matrix (positions)"
            )
            plots.save_figure(ax, out / f"kinova_{convention}_identification_matrix")
    print("  configurations -> log O1, O3 (position only, identifiable subset):")
    J = pose_jacobian(
        model,
        random_configurations(model, 300, np.random.default_rng(seed + 1)),
        orientation="none",
    )
    keep = base_parameters(J, names).independent
    for k in (10, 20, 50, 100, 300):
        o = observability_indices(J[:k][:, :, keep])
        print(f"    {k:>4}: log O1 {o.log_o1:8.2f}   O3 {o.o3:.4g}")


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("kinova-out"), metavar="DIR")
    parser.add_argument("--configurations", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--show", action="store_true", help="show the K plots in a window")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for convention in ("standard", "modified"):
        analyse(convention, args.out, args.configurations, args.seed)
    print(f"\nwrote the identification matrix plots into {args.out}/")
    if args.show:
        import matplotlib.image as mpimg
        import matplotlib.pyplot as plt

        for path in sorted(args.out.glob("kinova_*.png")):
            plt.figure(path.stem)
            plt.imshow(mpimg.imread(path))
            plt.axis("off")
        plt.show()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

# /// script
# requires-python = ">=3.10"
# dependencies = ["kalibrot-pin"]
# ///
"""Export a calibrated URDF, check it through Pinocchio, and write a static meshcat scene.

A UR5 (example-robot-data) is calibrated on simulated laser-tracker data (as in
``calibrate_ur5_tracker.py``, shorter). The calibrated DH model is written back into the
original URDF by patching only the joint ``<origin>`` elements (meshes, limits, inertias
and ``package://`` paths stay verbatim), plus a fixed ``marker_0`` link at the reflector.
The script then reloads the written file with ``pinocchio.buildModelFromUrdf`` and checks
that its tip poses equal the calibrated DH model's forward kinematics, and writes a
self-contained HTML page (works offline) showing the nominal robot (grey) and the
calibrated one (orange) with their meshes, stepping through the measured configurations.

Run: ``python examples/export_and_view_calibrated_urdf.py --out export-out`` then open
``export-out/scene.html`` in a browser.
"""

from __future__ import annotations

import argparse
import difflib
import warnings
from pathlib import Path

import numpy as np

from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.solvers import calibrate
from kalibrot_pin.urdf import dh_from_urdf, load_robot_chain, write_calibrated_urdf
from kalibrot_pin.viewer import write_static_html


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("export-out"), metavar="DIR")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--show", action="store_true", help="serve the scene live and open it")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)

    chain = load_robot_chain("ur5", convention="modified")
    true = perturb_model(chain.model, rng=rng)
    q = random_configurations(chain.model, 150, rng)
    data = simulate_measurements(
        true, q, markers=[np.array([0.01, -0.02, 0.1])], noise_position=5e-5, rng=rng
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the held parameters are listed in the summary
        result = calibrate(chain.model, data)
    print(result.summary().split("\n  parameter")[0])

    urdf_out = args.out / "ur5_calibrated.urdf"
    write_calibrated_urdf(chain, result.model, urdf_out, markers=list(result.markers), force=True)
    original = chain.urdf_text.splitlines()
    written = urdf_out.read_text(encoding="utf-8").splitlines()
    diff = [
        line
        for line in difflib.unified_diff(original, written, lineterm="", n=0)
        if line.startswith(("+", "-")) and not line.startswith(("+++", "---"))
    ]
    print(
        f"wrote {urdf_out}: {len(written)} lines, {sum(d.startswith('-') for d in diff)} "
        f"changed or removed, {sum(d.startswith('+') for d in diff)} added; e.g."
    )
    for line in [d for d in diff if "<origin" in d][:2]:
        print(f"  {line.strip()[:110]}")

    reloaded = dh_from_urdf(urdf_out, chain.tip, chain.base_link, package_dirs=chain.package_dirs)
    q_check = random_configurations(chain.model, 50, rng)
    T_pin = reloaded.pinocchio_tip_poses(q_check)
    T_dh = forward_kinematics(result.model, q_check).transforms()
    print(
        f"reloaded through Pinocchio: max tip position difference to the calibrated DH "
        f"model {np.abs(T_pin[:, :3, 3] - T_dh[:, :3, 3]).max():.2e} m, rotation "
        f"{np.abs(T_pin[:, :3, :3] - T_dh[:, :3, :3]).max():.2e}"
    )

    import pinocchio as pin

    def with_meshes(path: Path) -> tuple[object, object]:
        model = pin.buildModelFromUrdf(str(path))
        visual = pin.buildGeomFromUrdf(
            model, str(path), pin.GeometryType.VISUAL, package_dirs=list(chain.package_dirs)
        )
        return model, visual

    nominal = with_meshes(chain.urdf_path)
    calibrated = with_meshes(urdf_out)
    html = args.out / "scene.html"
    write_static_html(html, nominal, calibrated, q=q[:20], force=True)
    print(f"wrote {html} ({html.stat().st_size / 1e6:.1f} MB, self-contained)")
    if args.show:
        from kalibrot_pin.viewer import start_viewer

        live = start_viewer(nominal, calibrated, q=q[:20], open=True)
        input(f"meshcat at {live.url}; press Enter to stop ")
        live.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

# /// script
# requires-python = ">=3.10"
# dependencies = ["kalibrot-pin"]
# ///
"""A calibration engineer's day on a simulated Panda: plan, look, measure, calibrate, check, compensate.

Every step but the measurement is the ``kalibrot-pin`` command an engineer would type (run
here through ``kalibrot_pin.cli.main``, so the console shows exactly what the commands print):

1. ``plan`` 40 configurations for a laser tracker (positions of a reflector on the flange);
2. ``view`` the plan (the robot stepping through them, the reflector where the plan expects it);
3. measure: the "robot" is a Panda of example-robot-data off its URDF by about 1 mm and
   0.15 deg (its base height and joint 1's zero excepted: no tracker of unknown pose can see
   them), whose joints 2, 4 and 6 sag under gravity (stiffness 30-60 kN m/rad), seen by a
   tracker of unknown pose 2 m away with 0.05 mm noise; a second recording of 100 other
   configurations is the next day's check;
4. ``calibrate`` with no option (the model is chosen by cross-validation; the report);
5. ``evaluate`` the nominal and the calibrated robot on the next day's recording;
6. ``compensate`` 20 desired configurations of a job into commands for the reflector (its
   points: the calibrated reflector where the URDF puts it), and drive the simulated robot
   with them: how far the real reflector lands from the job's points, with and without;
7. ``view`` the calibration on the check recording.

Run: ``python examples/engineers_day.py --out day`` (about 30 s); ``docs/day.md`` shows its
transcript (re-run by ``docs/scripts/figures.py --check``).
"""

from __future__ import annotations

import argparse
import dataclasses
import warnings
from pathlib import Path

import numpy as np

from kalibrot_pin.cli import main as kalibrot_pin
from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
from kalibrot_pin.data.csv import read_configurations, write_measurements
from kalibrot_pin.geometry import matrix_from_rpy, transform
from kalibrot_pin.model import forward_kinematics
from kalibrot_pin.results import read_result
from kalibrot_pin.urdf import gravity_model, load_robot_chain

NOISE = 5e-5  # tracker noise per coordinate [m]
MARKER = np.array([0.05, 0.0, 0.1])  # the reflector in the flange frame [m] (plan's default)
TRACKER = transform(matrix_from_rpy(np.array([0.01, -0.02, 2.6])), np.array([1.8, 0.9, 0.4]))
STIFFNESS = np.array([np.inf, 40e3, np.inf, 30e3, np.inf, 60e3, np.inf])  # [N m / rad]


def run(*args: str) -> None:
    """One ``kalibrot-pin`` command, echoed as typed; stop the day if it fails."""
    print(f"\n$ kalibrot-pin {' '.join(args)}", flush=True)
    code = kalibrot_pin(list(args))
    if code != 0:
        raise SystemExit(f"kalibrot-pin {args[0]} exited {code}")


class Robot:
    """The simulated Panda: its true geometry, its joints' sag, and a tracker that sees it."""

    def __init__(self, seed: int) -> None:
        self.chain = load_robot_chain("panda")
        true = perturb_model(self.chain.model, rng=seed)
        # the base height d1 and joint 1's zero theta1 as in the URDF: a tracker of unknown
        # pose cannot see them (the calibration holds them), so the day's figures show what
        # the calibration can correct
        names, x, x0 = true.parameter_names, true.vector, self.chain.model.vector
        keep = [names.index("d1"), names.index("theta1")]
        x = x.copy()
        x[keep] = x0[keep]
        self.true = true.with_vector(x)
        self.gravity = gravity_model(self.chain)
        self.compliance = -1.0 / STIFFNESS  # a sag: c < 0 (rad per N m)
        self.rng = np.random.default_rng(seed + 1)

    def seen(self, q: np.ndarray) -> np.ndarray:
        """The joint values its geometry takes when commanded ``q`` (M, 7): q + c tau(q)."""
        return q + self.compliance * self.gravity.torques(q)

    def measure(self, q: np.ndarray, path: Path) -> None:
        """What the tracker reads at the commanded ``q``, written as a measurement CSV."""
        data = simulate_measurements(
            self.true, self.seen(q), measurement_frame=TRACKER, markers=[MARKER],
            noise_position=NOISE, rng=self.rng,
        )  # fmt: skip
        write_measurements(path, dataclasses.replace(data, q=q), force=True)

    def tool(self, q: np.ndarray) -> np.ndarray:
        """Where the reflector really is (M, 3) [m], in the robot's base frame."""
        fk = forward_kinematics(self.true, self.seen(q)).transforms()
        return fk[:, :3, :3] @ MARKER + fk[:, :3, 3]


def nominal_tool(chain: object, q: np.ndarray, marker: np.ndarray) -> np.ndarray:
    """Where the URDF puts ``marker`` (3,) [m, flange frame] at ``q``: (M, 3) [m]."""
    fk = forward_kinematics(chain.model, q).transforms()  # type: ignore[attr-defined]
    return fk[:, :3, :3] @ marker + fk[:, :3, 3]


def mm(errors: np.ndarray) -> str:
    """RMS and max of position errors (M, 3) [m], in mm."""
    d = np.linalg.norm(errors, axis=1)
    return f"RMS {1e3 * np.sqrt(np.mean(d**2)):.3f} mm, max {1e3 * d.max():.3f} mm"


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("day"), metavar="DIR")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--show", action="store_true", help="open the report in a browser")
    args = parser.parse_args(argv)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    warnings.simplefilter("ignore")  # the commands print their own warnings
    robot = Robot(args.seed)

    print("1. plan the campaign")
    run("plan", "--robot", "panda", "--count", "40", "--out", f"{out}/poses.csv",
        "--result", f"{out}/plan.json", "--force")  # fmt: skip
    print("\n2. look at it before driving the robot")
    run("view", "--robot", "panda", "--data", f"{out}/poses.csv", "--plan", f"{out}/plan.json",
        "--html", f"{out}/plan.html", "--force")  # fmt: skip

    print("\n3. measure (simulated): the planned configurations, and tomorrow 100 others")
    names = robot.chain.model.joint_names
    planned = read_configurations(out / "poses.csv", joint_names=names).q
    assert planned is not None
    robot.measure(planned, out / "measured.csv")
    robot.measure(
        random_configurations(robot.chain.model, 100, rng=args.seed + 2), out / "check.csv"
    )
    print(f"wrote {out}/measured.csv ({len(planned)} configurations) and {out}/check.csv (100)")

    print("\n4. calibrate, no option")
    run("calibrate", "--robot", "panda", "--data", f"{out}/measured.csv", "--out",
        f"{out}/panda_calibrated.urdf", "--result", f"{out}/result.json", "--report",
        f"{out}/report", "--force")  # fmt: skip

    print("\n5. did it help on new data?")
    run("evaluate", "--result", f"{out}/result.json", "--data", f"{out}/check.csv")

    print("\n6. compensate the commands of a job, and drive the robot with them")
    targets = random_configurations(robot.chain.model, 20, rng=args.seed + 3)
    lines = [",".join(names)] + [",".join(map(repr, q)) for q in targets.tolist()]
    (out / "targets.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    run("compensate", "--result", f"{out}/result.json", "--data", f"{out}/targets.csv",
        "--marker", "1", "--positions-only", "--out", f"{out}/commands.csv", "--force")  # fmt: skip
    commands = read_configurations(out / "commands.csv", joint_names=names).q
    assert commands is not None
    reflector = np.asarray(read_result(out / "result.json").markers[0], dtype=float)[:3, 3]
    wanted = nominal_tool(robot.chain, targets, reflector)  # the job's points
    print("the real reflector from the job's points (the calibrated reflector where the URDF "
          f"puts it at the 20 desired configurations): {mm(robot.tool(targets) - wanted)} "
          f"driven as the job says, {mm(robot.tool(commands) - wanted)} with the commands")  # fmt: skip

    print("\n7. the calibration on the check recording, in 3-D")
    run("view", "--robot", "panda", "--result", f"{out}/result.json", "--data",
        f"{out}/check.csv", "--html", f"{out}/scene.html", "--force")  # fmt: skip
    if args.show:
        import webbrowser

        webbrowser.open((out / "report" / "index.html").resolve().as_uri())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Calibration benchmarks W1-W3, each against baselines measured in the same run.

Workloads (measurement frame and marker estimated, both solvers):

* **W1** the Kalibrot paper's Stanford arm, paper protocol (63 joint combinations x 51
  points = 3,213 configurations), full pose (position + orientation of a tracked frame);
* **W2** Kalibrot scale: 63,500 position-only points of a perturbed Panda
  (example-robot-data, tip ``panda_hand_tcp``), 0.05 mm noise, 5,000 held-out points;
* **W3** 1,000,000 points of the same arm.

For each: wall time and peak resident memory of the whole ``kalibrot-pin calibrate``
process (measured from a fresh, small launcher process, see :data:`LAUNCHER`), iterations, time per iteration split into FK + Jacobian / normal equations / step /
bookkeeping (from RESULT.json), held-out RMS against the noise floor. Baselines measured in
the same run on the same file: ``numpy.loadtxt`` of the CSV plus a plain Pinocchio
``forwardKinematics`` loop over every row; and (W1) the same calibration with
finite-difference Jacobians. Also ``import kalibrot_pin`` and ``kalibrot-pin --help`` times.

Usage::

    python benchmarks/run.py                  # W1, W2 (best of 3) and W3 (about 3 minutes)
    python benchmarks/run.py --workloads W1 W2 --json benchmarks/results/latest.json

Data files are generated once into ``--workdir`` (default ``benchmarks/data``) and reused.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

NOISE = 5e-5
PANDA_TIP = "panda_hand_tcp"
FRAME = np.array(
    [[0.36, -0.93, 0.0, 1.8], [0.93, 0.36, 0.05, -0.4], [-0.02, -0.05, 1.0, 0.3], [0, 0, 0, 1]]
)
MARKER = np.array([0.01, -0.02, 0.1])


def _orthonormal(T: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(T[:3, :3])
    out = T.copy()
    out[:3, :3] = U @ Vt
    return out


# The peak memory of a process is measured from a fresh, small parent. On Linux a child's
# ``ru_maxrss`` starts at its parent's high-water mark (the forked copy of the parent's memory
# is counted until ``exec``), so a child of this harness, which holds the W3 data (~1 GB),
# would report the harness's peak. This launcher imports nothing but the standard library
# (-S: not even site), forks and execs the measured command, and reports the child's own
# ``ru_maxrss`` (os.wait4) and wall time; its own high-water mark (VmHWM, ~10 MB), which the
# child inherits, is reported beside it. Linux only (fork, /proc).
LAUNCHER = """
import os, sys, time
t0 = time.perf_counter()
pid = os.fork()
if pid == 0:
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    try:
        os.execv(sys.argv[1], sys.argv[1:])
    finally:
        os._exit(127)
_, status, usage = os.wait4(pid, 0)
wall = time.perf_counter() - t0
with open("/proc/self/status") as f:  # own high-water mark (ru_maxrss holds the harness's)
    own = next(line.split()[1] for line in f if line.startswith("VmHWM:"))
print(wall, usage.ru_maxrss, own, os.waitstatus_to_exitcode(status))
"""


def run_process(
    cmd: list[str], env: dict[str, str] | None = None, cwd: Path | None = None
) -> dict[str, float]:
    """Run a command from a fresh small launcher; wall time [s], peak RSS [MB], exit status.

    ``launcher_peak_rss_MB`` is the launcher's own peak: the floor below which the measured
    process's figure cannot go (what it inherits at fork). ``env`` and ``cwd`` are those of
    the measured process (default: this one's).
    """
    proc = subprocess.run(
        [sys.executable, "-S", "-c", LAUNCHER, *cmd],
        capture_output=True,
        text=True,
        check=False,
        env=env,
        cwd=cwd,
    )
    try:
        wall, child_kb, own_kb, code = proc.stdout.split()
    except ValueError as exc:
        raise RuntimeError(f"launcher failed on {' '.join(cmd)}:\n{proc.stderr}") from exc
    if int(code) not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} failed ({code}):\n{proc.stderr}")
    return {
        "wall_s": float(wall),
        "peak_rss_MB": int(child_kb) / 1024.0,
        "launcher_peak_rss_MB": int(own_kb) / 1024.0,
        "exit": int(code),
    }


def baseline_load_and_fk(csv: Path, joint_names: list[str]) -> dict[str, float]:
    """numpy.loadtxt of the CSV + a Pinocchio forwardKinematics loop over every row."""
    import pinocchio as pin

    from kalibrot_pin.urdf import load_robot_chain

    chain = load_robot_chain("panda", PANDA_TIP)
    model = chain.pinocchio_model()
    data = model.createData()
    fid = chain.tip_frame_id
    t0 = time.perf_counter()
    header = csv.open(encoding="utf-8").readline().strip().split(",")
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    t_load = time.perf_counter() - t0
    q = chain.pinocchio_configuration(table[:, [header.index(s) for s in joint_names]])
    t1 = time.perf_counter()
    for row in q:
        pin.forwardKinematics(model, data, row)
        pin.updateFramePlacement(model, data, fid)
    t_fk = time.perf_counter() - t1
    return {"load_s": t_load, "fk_sweep_s": t_fk, "total_s": t_load + t_fk}


BASELINE_SCRIPT = """
import sys, numpy as np, pinocchio as pin
from kalibrot_pin.urdf.robots import load_robot_chain
chain = load_robot_chain("panda", "panda_hand_tcp")
model = chain.pinocchio_model(); data = model.createData(); fid = chain.tip_frame_id
header = open(sys.argv[1], encoding="utf-8").readline().strip().split(",")
table = np.loadtxt(sys.argv[1], delimiter=",", skiprows=1)
q = chain.pinocchio_configuration(table[:, [header.index(s) for s in chain.joint_names]])
for row in q:
    pin.forwardKinematics(model, data, row)
    pin.updateFramePlacement(model, data, fid)
"""


def baseline_process(csv: Path) -> dict[str, float]:
    """The same baseline as a whole process (interpreter, imports, load, FK loop)."""
    return run_process([sys.executable, "-c", BASELINE_SCRIPT, str(csv)])


def iteration_cost(train: Path, joint_names: list[str]) -> dict[str, float]:
    """One full-data LM iteration, measured directly (best of 3).

    With the optimistic evaluation an iteration is one normal-equation pass at the trial
    point (FK + Jacobian + accumulation, which also gives the trial cost) plus the small
    damped solve; a rejected step costs a forward pass more.
    """
    import warnings

    from kalibrot_pin.data.csv import read_measurements
    from kalibrot_pin.problem import CalibrationProblem, ProblemOptions
    from kalibrot_pin.solvers._step import pinv_step
    from kalibrot_pin.solvers._threads import single_threaded_blas
    from kalibrot_pin.urdf import load_robot_chain

    chain = load_robot_chain("panda", PANDA_TIP)
    data = read_measurements(train, joint_names=joint_names)
    problem = CalibrationProblem.for_data(chain.model, data, ProblemOptions(orientation="none"))
    obs = problem.observations(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        state = problem.initial_state(obs)
    cols = np.flatnonzero(problem.estimate)
    best_ne = best_fk = np.inf
    with single_threaded_blas():
        zero = np.zeros(len(problem.parameter_names))
        for _ in range(3):
            st = state.retract(zero)  # a fresh state: a state keeps its last pass
            t0 = time.perf_counter()
            ne = problem.normal_equations(st, obs, cols)
            d = np.sqrt(np.diag(ne.H)) + 1e-300
            pinv_step(ne.H / np.outer(d, d), ne.g / d, 1e-3, d, d)
            best_ne = min(best_ne, time.perf_counter() - t0)
            t0 = time.perf_counter()
            problem.sq_norms(state, obs)
            best_fk = min(best_fk, time.perf_counter() - t0)
    return {"iteration_s": best_ne, "forward_pass_s": best_fk}


def make_panda_data(workdir: Path, m_train: int, tag: str) -> tuple[Path, Path, Path]:
    """Simulated Panda measurements (train + 5,000 test) from one perturbed true robot."""
    from kalibrot_pin.data import perturb_model, random_configurations, simulate_measurements
    from kalibrot_pin.data.csv import write_measurements
    from kalibrot_pin.urdf import load_robot_chain, write_calibrated_urdf

    train, test, true_urdf = (
        workdir / f"{tag}_train.csv",
        workdir / f"{tag}_test.csv",
        workdir / "panda_true.urdf",
    )
    if train.exists() and test.exists() and true_urdf.exists():
        return train, test, true_urdf
    rng = np.random.default_rng(2021)
    chain = load_robot_chain("panda", PANDA_TIP)
    true = perturb_model(chain.model, rng=rng)
    frame = _orthonormal(FRAME)
    for path, m in ((train, m_train), (test, 5000)):
        q = random_configurations(chain.model, m, rng)
        data = simulate_measurements(
            true, q, measurement_frame=frame, markers=[MARKER], noise_position=NOISE, rng=rng
        )
        write_measurements(path, data, force=True)
    write_calibrated_urdf(chain, true, true_urdf, force=True)
    return train, test, true_urdf


def make_stanford_data(workdir: Path) -> tuple[Path, Path]:
    """W1: the paper's Stanford arm, paper protocol, full pose of a tracked frame."""
    from kalibrot_pin.data import perturb_model, simulate_measurements
    from kalibrot_pin.data.csv import write_measurements
    from kalibrot_pin.data.model_file import write_dh_model
    from kalibrot_pin.data.paper import paper_stanford
    from kalibrot_pin.geometry import exp3, transform

    data_path, model_path = workdir / "w1_stanford.csv", workdir / "w1_stanford_nominal.json"
    if data_path.exists() and model_path.exists():
        return data_path, model_path
    rng = np.random.default_rng(21)
    case = paper_stanford()
    true = perturb_model(case.true, rng=rng)
    marker = transform(exp3(np.array([0.1, -0.2, 0.3])), np.array([0.02, 0.01, 0.08]))
    data = simulate_measurements(
        true,
        case.configurations(),
        measurement_frame=_orthonormal(FRAME),
        markers=[marker],
        orientation=True,
        noise_position=NOISE,
        noise_orientation=math.radians(0.01),
        rng=rng,
    )
    write_measurements(data_path, data, force=True)
    write_dh_model(model_path, case.true, force=True)
    return data_path, model_path


W4_CONFIGURATIONS = 20_000
W4_SOCKETS = 10
W4_SEATING_NOISE = 1e-4


def make_fixed_point_data() -> dict[str, object]:
    """W4: a ball-in-socket campaign and a tracker campaign of the same 20,000 configurations.

    The perturbed Panda of W2 (same seed), a ball at :data:`MARKER` in the tool frame seated
    in 10 sockets, 2,000 configurations each (0.1 mm seating noise), one known distance
    (the first two sockets); the same configurations seen by a tracker
    (:data:`FRAME`, 0.05 mm noise). The two sets share the joint values, so the two
    problems' kinematic passes are the same work. Simulated in memory (about 2 s).
    """
    import dataclasses

    from kalibrot_pin.data import perturb_model, simulate_fixed_points, simulate_measurements
    from kalibrot_pin.urdf import load_robot_chain

    rng = np.random.default_rng(2021)
    chain = load_robot_chain("panda", PANDA_TIP)
    true = perturb_model(chain.model, rng=rng)
    fixed = simulate_fixed_points(
        true,
        n_points=W4_SOCKETS,
        per_point=W4_CONFIGURATIONS // W4_SOCKETS,
        marker=MARKER,
        spread=0.4,
        seating_noise=W4_SEATING_NOISE,
        rng=rng,
    )
    fixed = dataclasses.replace(fixed, distances=fixed.distances[:1])
    seen = simulate_measurements(
        true,
        fixed.q,
        measurement_frame=_orthonormal(FRAME),
        markers=[MARKER],
        noise_position=NOISE,
        rng=rng,
    )
    return {"fixed_points": fixed, "points": seen}


def fixed_point_cost(repeat: int) -> dict[str, object]:
    """W4: time per residual row, fixed points against tracker points, same configurations.

    Per problem (default settings of :meth:`CalibrationProblem.for_data`, all requested
    parameters' columns): one normal-equation pass at the start point (best of ``repeat``,
    BLAS single-threaded as in the solver) divided by its residual rows, with its split
    (kinematics / accumulation); and one whole :func:`kalibrot_pin.solvers.calibrate`
    (default settings: noise-level weights; and unit weights: one round, divided also by its
    rows times its normal-equation passes). The two problems are measured alternately,
    ``repeat`` times. The whole calibrations run with BLAS held to one thread: the solver
    does so itself, but the noise-level weights' variance-component passes run outside it
    (see README, W2), and this figure compares the measurement types, not BLAS threads.
    """
    import warnings

    from kalibrot_pin.problem import CalibrationProblem, ProblemOptions
    from kalibrot_pin.solvers import calibrate
    from kalibrot_pin.solvers._threads import single_threaded_blas
    from kalibrot_pin.urdf import load_robot_chain

    chain = load_robot_chain("panda", PANDA_TIP)
    sets = make_fixed_point_data()
    out: dict[str, dict[str, float]] = {k: {} for k in sets}
    for _ in range(repeat):
        for kind, data in sets.items():
            problem = CalibrationProblem.for_data(chain.model, data)
            obs = problem.observations(data)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                state = problem.initial_state(obs)
            cols = np.flatnonzero(problem.estimate)
            with single_threaded_blas():
                t0 = time.perf_counter()
                ne = problem.normal_equations(state, obs, cols)
                t = time.perf_counter() - t0
            row = out[kind]
            if t < row.get("normal_equations_s", np.inf):
                row.update(
                    normal_equations_s=t,
                    kinematics_s=ne.kinematics_time,
                    accumulate_s=ne.accumulate_time,
                    residual_rows=ne.n_residuals,
                    columns=int(cols.size),
                    configurations=int(data.n_samples),
                    normal_equations_us_per_row=1e6 * t / ne.n_residuals,
                )
            for weights in (None, "unit"):
                tag = "calibrate" if weights is None else "calibrate_unit"
                with warnings.catch_warnings(), single_threaded_blas():
                    warnings.simplefilter("ignore")
                    t0 = time.perf_counter()
                    res = calibrate(chain.model, data, problem=ProblemOptions(weights=weights))
                    t = time.perf_counter() - t0
                if t < row.get(f"{tag}_s", np.inf):
                    vc = res.variance_components
                    row.update({
                        f"{tag}_s": t,
                        f"{tag}_iterations": res.nit,
                        f"{tag}_normal_equation_passes": res.njev,
                        f"{tag}_us_per_row": 1e6 * t / ne.n_residuals,
                        f"{tag}_train_rms_m": res.train_errors.position_rms,
                        f"{tag}_train_consistency_m": res.train_errors.consistency,
                    })  # fmt: skip
                    if weights is None:
                        rounds = vc.rounds if vc is not None else 1
                        row["calibrate_weight_rounds"] = rounds
                        row["calibrate_us_per_row_and_round"] = 1e6 * t / (ne.n_residuals * rounds)
                    else:  # one round: njev is every normal-equation pass
                        row["calibrate_unit_us_per_row_and_pass"] = (
                            1e6 * t / (ne.n_residuals * res.njev)
                        )
    fp, pt = out["fixed_points"], out["points"]
    return {
        **out,
        "ratio_normal_equations_per_row": fp["normal_equations_us_per_row"]
        / pt["normal_equations_us_per_row"],
        "ratio_calibrate_per_row": fp["calibrate_us_per_row"] / pt["calibrate_us_per_row"],
        "ratio_calibrate_per_row_and_round": fp["calibrate_us_per_row_and_round"]
        / pt["calibrate_us_per_row_and_round"],
        "ratio_calibrate_unit_per_row": fp["calibrate_unit_us_per_row"]
        / pt["calibrate_unit_us_per_row"],
        "ratio_calibrate_unit_per_row_and_pass": fp["calibrate_unit_us_per_row_and_pass"]
        / pt["calibrate_unit_us_per_row_and_pass"],
    }


def held_out_rms(result_json: Path) -> float | None:
    payload = json.loads(result_json.read_text(encoding="utf-8"))
    test = payload.get("test") or {}
    return test.get("position_rms")


def calibrate_cmd(
    robot_args: list[str], data: Path, out: Path, solver: str, test: Path | None
) -> list[str]:
    cmd = [sys.executable, "-m", "kalibrot_pin", "calibrate", *robot_args, "--data", str(data)]
    if test is not None:
        cmd += ["--test", str(test)]
    return cmd + ["--solver", solver, "--result", str(out), "--force", "--quiet"]


def summarise(result_json: Path) -> dict[str, float]:
    payload = json.loads(result_json.read_text(encoding="utf-8"))
    t = payload["timings"]
    nit = max(int(payload["iterations"]), 1)
    return {
        "iterations": payload["iterations"],
        "success": payload["success"],
        "message": payload["message"],
        "kinematics_per_iter_s": t["kinematics"] / nit,
        "normal_equations_per_iter_s": t["normal_equations"] / nit,
        "step_per_iter_s": t["step"] / nit,
        "bookkeeping_per_iter_s": t["bookkeeping"] / nit,
        "solve_s": t["total"],
        "train_rms_m": payload["train"]["position_rms"],
        "test_rms_m": (payload.get("test") or {}).get("position_rms"),
    }


def startup_times() -> dict[str, float]:
    def best(cmd: list[str]) -> float:
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            times.append(time.perf_counter() - t0)
        return min(times)

    return {
        "python_bare_s": best([sys.executable, "-c", "pass"]),
        "import_kalibrot_pin_s": best([sys.executable, "-c", "import kalibrot_pin"]),
        "cli_help_s": best([sys.executable, "-m", "kalibrot_pin", "--help"]),
    }


def fd_comparison(data_path: Path, model_path: Path) -> dict[str, float]:
    """W1 with analytic vs finite-difference Jacobians (library call, same options)."""
    from kalibrot_pin.data.csv import read_measurements
    from kalibrot_pin.data.model_file import read_dh_model
    from kalibrot_pin.problem import CalibrationProblem, ProblemOptions
    from kalibrot_pin.solvers import calibrate

    spec = read_dh_model(model_path)
    data = read_measurements(data_path, joint_names=spec.model.joint_names)
    out: dict[str, float] = {}
    results = {}
    for jac in ("analytic", "fd"):
        t0 = time.perf_counter()
        problem = CalibrationProblem.for_data(
            spec.model, data, ProblemOptions(orientation="log", jacobian_method=jac)
        )
        res = calibrate(problem, data)
        out[f"{jac}_s"] = time.perf_counter() - t0
        out[f"{jac}_iterations"] = res.nit
        out[f"{jac}_cost"] = res.cost
        results[jac] = res
    out["speedup_analytic_vs_fd"] = out["fd_s"] / out["analytic_s"]
    out["max_parameter_difference"] = float(
        np.max(np.abs(results["analytic"].model.vector - results["fd"].model.vector))
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--workloads",
        nargs="+",
        default=["W1", "W2", "W3", "W4"],
        choices=["W1", "W2", "W3", "W4"],
    )
    ap.add_argument("--workdir", type=Path, default=Path(__file__).resolve().parent / "data")
    ap.add_argument("--json", type=Path, help="write all figures to this JSON file")
    ap.add_argument(
        "--repeat", type=int, default=3, help="W2: best of this many runs of every measurement"
    )
    args = ap.parse_args()
    args.workdir.mkdir(parents=True, exist_ok=True)
    report: dict[str, object] = {"startup": startup_times()}
    print("startup:", {k: round(v, 3) for k, v in report["startup"].items()})  # type: ignore[union-attr]
    floor = math.sqrt(3.0) * NOISE
    w2_wall: dict[str, float] = {}
    from kalibrot_pin.urdf import load_robot_chain

    joint_names = list(load_robot_chain("panda", PANDA_TIP).joint_names)
    for w in args.workloads:
        rows: dict[str, object] = {}
        if w == "W1":
            data_path, model_path = make_stanford_data(args.workdir)
            robot = ["--dh", str(model_path)]
            for solver in ("pinv", "qp"):
                res = args.workdir / f"w1_{solver}.json"
                proc = run_process(calibrate_cmd(robot, data_path, res, solver, None))
                rows[solver] = {**proc, **summarise(res)}
            rows["finite_differences"] = fd_comparison(data_path, model_path)
        elif w == "W4":
            rows = fixed_point_cost(args.repeat)
        else:
            m = 63_500 if w == "W2" else 1_000_000
            train, test, _ = make_panda_data(args.workdir, m, w.lower())
            rep = args.repeat if w == "W2" else 1
            base = min(
                (baseline_load_and_fk(train, joint_names) for _ in range(rep)),
                key=lambda b: b["total_s"],
            )
            rows["baseline"] = base
            base_proc = min(
                (baseline_process(train) for _ in range(rep)), key=lambda b: b["wall_s"]
            )
            rows["baseline_process"] = base_proc
            it = iteration_cost(train, joint_names)
            it["iteration_in_fk_sweeps"] = it["iteration_s"] / base["fk_sweep_s"]
            it["rejected_iteration_in_fk_sweeps"] = (
                it["iteration_s"] + it["forward_pass_s"]
            ) / base["fk_sweep_s"]
            rows["iteration"] = it
            robot = ["--robot", "panda", "--tip", PANDA_TIP]
            for solver in ("pinv", "qp"):
                res = args.workdir / f"{w.lower()}_{solver}.json"
                cmd = calibrate_cmd(robot, train, res, solver, test)
                proc = min((run_process(cmd) for _ in range(rep)), key=lambda p: p["wall_s"])
                s = summarise(res)
                row = {
                    **proc,
                    **s,
                    "ratio_to_baseline": proc["wall_s"] / base["total_s"],
                    "ratio_to_baseline_process": proc["wall_s"] / base_proc["wall_s"],
                    "test_rms_over_noise_floor": (s["test_rms_m"] or float("nan")) / floor,
                }
                if w == "W2":
                    w2_wall[solver] = proc["wall_s"]
                elif solver in w2_wall:
                    row["scaling_vs_linear_from_W2"] = proc["wall_s"] / (
                        w2_wall[solver] * m / 63_500
                    )
                rows[solver] = row
        report[w] = rows
        print(f"== {w}")
        print(json.dumps(rows, indent=1, default=str))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1, default=str) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()

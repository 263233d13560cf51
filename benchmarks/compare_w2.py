"""W2 of two source trees in one session, alternating runs, each against the same-run baseline.

Issue 14 asks that W2 (63,500 simulated Panda points, the whole ``kalibrot-pin calibrate``
process, measurement frame and marker estimated; see ``run.py``) stay within 10 % of its
ratio before the redesign. A ratio measured on another day is not comparable on a shared
machine (the load changes the ratio too), so this script runs both trees in one session,
round after round, alternating the order (old, new / new, old, ...), so that the load
affects both alike. Each round measures the baseline of ``run.py`` (``numpy.loadtxt`` of
the CSV + a Pinocchio FK loop over every row, in this process) and then every variant;
a run's ratio is its wall time over that round's baseline.

Variants (each with both solvers):

* ``old``: the old tree, its defaults (unit weights);
* ``new``: this tree, its defaults (noise-level weights: one calibration and one
  variance-component estimate for position-only data);
* ``new_unit``: this tree with ``--unit-weights`` (the old defaults' problem);
* ``old_blas1`` / ``new_blas1``: the defaults with BLAS held to one thread for the whole
  process (``OPENBLAS_NUM_THREADS=1``): the solver already runs BLAS single-threaded, so
  this shows what the work *outside* the solver costs with a multi-threaded BLAS.

Also, per round and tree, one full-data iteration measured directly in a fresh process (the
normal-equation pass at a point, best of 3, BLAS single-threaded as in the solver; its
kinematics / accumulation split; and a forward pass without Jacobian).

Usage::

    git worktree add /tmp/old 2ac149b          # the commit before the redesign
    python benchmarks/compare_w2.py --old /tmp/old --rounds 6 --json benchmarks/results/w2_old_new.json

Both trees run with this interpreter (the dependencies did not change); each process gets
``PYTHONPATH=<tree>`` and runs in a neutral working directory, so that the tree asked for is
the one imported (the imported ``kalibrot_pin.__file__`` is checked once per tree). Both
trees are byte-compiled first (``compileall``): with ``PYTHONDONTWRITEBYTECODE`` set, as on
the development machine, every process would otherwise compile every module it imports
from source, which costs the tree with more modules more (0.4 s against 0.13 s per
process here) and is not what an installed package does.
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import run  # noqa: E402  (benchmarks/run.py: the W2 data, the launcher, the baseline)

ITERATION_SCRIPT = """
import json, sys, time, warnings
import numpy as np
try:
    from kalibrot_pin.data.csv import read_measurements
    from kalibrot_pin.solvers._threads import single_threaded_blas
    from kalibrot_pin.urdf import load_robot_chain
except ImportError:  # the layout before the redesign (2ac149b)
    from kalibrot_pin._threads import single_threaded_blas
    from kalibrot_pin.dataset import read_measurements
    from kalibrot_pin.robots import load_robot_chain
from kalibrot_pin.problem import CalibrationProblem
chain = load_robot_chain("panda", "panda_hand_tcp")
data = read_measurements(sys.argv[1], joint_names=chain.joint_names)
try:  # the problem built from its models (after issue 21)
    from kalibrot_pin.problem import ProblemOptions
    problem = CalibrationProblem.for_data(chain.model, data, ProblemOptions(orientation="none"))
except ImportError:
    problem = CalibrationProblem.create(chain.model, n_markers=data.n_markers, orientation="none")
obs = problem.observations(data)
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    state = problem.initial_state(obs)
cols = np.flatnonzero(problem.estimate)
best = {"normal_equations_s": np.inf, "forward_pass_s": np.inf}
zero = np.zeros(len(problem.parameter_names))
with single_threaded_blas():
    for _ in range(3):
        st = state.retract(zero)  # a fresh state each time: a state keeps its last pass
        t0 = time.perf_counter()
        ne = problem.normal_equations(st, obs, cols)
        t = time.perf_counter() - t0
        if t < best["normal_equations_s"]:
            best.update(normal_equations_s=t, kinematics_s=ne.kinematics_time,
                        accumulate_s=ne.accumulate_time)
        t0 = time.perf_counter()
        problem.sq_norms(st, obs)
        best["forward_pass_s"] = min(best["forward_pass_s"], time.perf_counter() - t0)
print(json.dumps(best))
"""

BLAS1 = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def tree_env(tree: Path, extra: dict[str, str] | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", *BLAS1)}
    env["PYTHONPATH"] = str(tree)
    env.update(extra or {})
    return env


def check_tree(tree: Path, cwd: Path) -> str:
    out = subprocess.run(
        [sys.executable, "-c", "import kalibrot_pin; print(kalibrot_pin.__file__)"],
        env=tree_env(tree),
        cwd=cwd,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    if not Path(out).resolve().is_relative_to(tree.resolve()):
        raise SystemExit(f"PYTHONPATH={tree} imports {out}, not that tree")
    return out


def spread(values: list[float]) -> dict[str, float]:
    return {
        "median": statistics.median(values),
        "min": min(values),
        "max": max(values),
        "n": len(values),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", type=Path, required=True, help="the old source tree (2ac149b)")
    ap.add_argument(
        "--new",
        type=Path,
        default=Path(__file__).resolve().parents[1],
        help="the new source tree (default: this repository)",
    )
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--workdir", type=Path, default=Path(__file__).resolve().parent / "data")
    ap.add_argument("--solvers", nargs="+", default=["pinv", "qp"])
    ap.add_argument("--json", type=Path, help="write all figures to this JSON file")
    args = ap.parse_args()
    args.workdir.mkdir(parents=True, exist_ok=True)
    train, test, _ = run.make_panda_data(args.workdir, 63_500, "w2")
    train, test = train.resolve(), test.resolve()
    neutral = Path(tempfile.mkdtemp(prefix="compare_w2_"))
    trees = {"old": args.old.resolve(), "new": args.new.resolve()}
    for tree in trees.values():
        compileall.compile_dir(tree / "kalibrot_pin", quiet=1)
    imported = {name: check_tree(tree, neutral) for name, tree in trees.items()}
    print("imports:", imported, flush=True)
    from kalibrot_pin.urdf import load_robot_chain

    joint_names = list(load_robot_chain("panda", run.PANDA_TIP).joint_names)
    variants = {
        "old": ("old", [], {}),
        "new": ("new", [], {}),
        "new_unit": ("new", ["--unit-weights"], {}),
        "old_blas1": ("old", [], BLAS1),
        "new_blas1": ("new", [], BLAS1),
    }
    robot = ["--robot", "panda", "--tip", run.PANDA_TIP]
    records: list[dict[str, object]] = []
    for rnd in range(args.rounds):
        base = run.baseline_load_and_fk(train, joint_names)
        order = list(variants) if rnd % 2 == 0 else list(reversed(variants))
        for solver in args.solvers:
            for name in order:
                tree, flags, extra = variants[name]
                out = neutral / f"{name}_{solver}.json"
                cmd = run.calibrate_cmd(robot, train, out, solver, test) + flags
                proc = run.run_process(cmd, env=tree_env(trees[tree], extra), cwd=neutral)
                s = run.summarise(out)
                rec = {
                    "round": rnd,
                    "variant": name,
                    "solver": solver,
                    "baseline_s": base["total_s"],
                    "wall_s": proc["wall_s"],
                    "peak_rss_MB": proc["peak_rss_MB"],
                    "ratio": proc["wall_s"] / base["total_s"],
                    "solve_s": s["solve_s"],
                    "outside_solve_s": proc["wall_s"] - s["solve_s"],
                    "iterations": s["iterations"],
                    "test_rms_m": s["test_rms_m"],
                    "kinematics_per_iter_s": s["kinematics_per_iter_s"],
                    "normal_equations_per_iter_s": s["normal_equations_per_iter_s"],
                }
                records.append(rec)
                print(
                    f"round {rnd} {solver:4s} {name:9s} {proc['wall_s']:6.2f} s "
                    f"ratio {rec['ratio']:5.2f} (solve {s['solve_s']:.2f} s, "
                    f"baseline {base['total_s']:.2f} s)",
                    flush=True,
                )
        for tree in order_trees(rnd):
            it = subprocess.run(
                [sys.executable, "-c", ITERATION_SCRIPT, str(train)],
                env=tree_env(trees[tree]),
                cwd=neutral,
                capture_output=True,
                text=True,
                check=True,
            )
            rec = {"round": rnd, "variant": f"{tree}_iteration", "baseline_s": base["fk_sweep_s"]}
            rec.update(json.loads(it.stdout))
            records.append(rec)
            print(f"round {rnd} iteration {tree}: {it.stdout.strip()}", flush=True)
    summary: dict[str, object] = {}
    for solver in args.solvers:
        for name in variants:
            rs = [r for r in records if r["variant"] == name and r.get("solver") == solver]
            summary[f"{name}/{solver}"] = {
                key: spread([float(r[key]) for r in rs])  # type: ignore[arg-type]
                for key in ("ratio", "wall_s", "solve_s", "outside_solve_s", "peak_rss_MB")
            }
        for name in variants:
            if name == "old":
                continue
            ref = "old_blas1" if name.endswith("blas1") else "old"
            if name == ref:
                continue
            per_round = []
            for rnd in range(args.rounds):
                (a,) = [
                    r["ratio"]
                    for r in records
                    if r["variant"] == name and r.get("solver") == solver and r["round"] == rnd
                ]
                (b,) = [
                    r["ratio"]
                    for r in records
                    if r["variant"] == ref and r.get("solver") == solver and r["round"] == rnd
                ]
                per_round.append(float(a) / float(b))  # type: ignore[arg-type]
            summary[f"{name}_over_{ref}/{solver}"] = spread(per_round)
    for tree in trees:
        rs = [r for r in records if r["variant"] == f"{tree}_iteration"]
        summary[f"{tree}_iteration"] = {
            key: spread([float(r[key]) for r in rs])  # type: ignore[arg-type]
            for key in ("normal_equations_s", "kinematics_s", "accumulate_s", "forward_pass_s")
        }
        summary[f"{tree}_iteration"]["in_fk_sweeps"] = spread(  # type: ignore[index]
            [float(r["normal_equations_s"]) / float(r["baseline_s"]) for r in rs]  # type: ignore[arg-type]
        )
    for key, figures in summary.items():
        if "ratio" in figures:  # type: ignore[operator]
            f = figures["ratio"]  # type: ignore[index]
        elif "median" in figures:  # type: ignore[operator]
            f = figures
        else:
            f = figures["normal_equations_s"]  # type: ignore[index]
        print(f"{key:28s} median {f['median']:.3f}  min {f['min']:.3f}  max {f['max']:.3f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        payload = {"trees": imported, "summary": summary, "records": records}
        args.json.write_text(json.dumps(payload, indent=1) + "\n", encoding="utf-8")


def order_trees(rnd: int) -> list[str]:
    return ["old", "new"] if rnd % 2 == 0 else ["new", "old"]


if __name__ == "__main__":
    main()

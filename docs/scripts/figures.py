"""Every figure the README and the docs quote from a run: regenerated, or checked against a run.

A page quotes a figure of a run in one of two ways:

* in prose or a table, the number (or a back-quoted word) followed by an invisible marker,
  ``4.021<!--fig:ur10e.default.kfold-->`` or ```offsets`<!--fig:ur10e.default.chosen-->``;
  the marker names a figure of :data:`FIGURES` (a run of :data:`RUNS` and what to read from
  its RESULT.json);
* an output block preceded by ``<!--output:RUN-->``: each line of the block (other than a
  ``$`` command or ``...``) is a line the command ``RUN`` prints.

Every run is a ``kalibrot-pin`` command (or an example script), run as the page shows it, in a scratch folder where
``tests/`` and ``examples/`` are the repository's (so that the paths it prints are the
page's). A number agrees with a fresh run when they differ by at most half a unit of its last
quoted digit plus 0.1 % (:data:`RELATIVE`: another BLAS or CPU moves the last digits of an
iterative fit); words and the text around numbers must be equal.

Usage (from the repository root)::

    python docs/scripts/figures.py            # run everything, rewrite the quoted figures
    python docs/scripts/figures.py --check    # run everything, exit 1 if a page disagrees
    python docs/scripts/figures.py --list     # the pages' figures and console blocks

``--check`` is run by ``tests/test_figures.py``. Figures of the longer studies
(``docs/scripts/plan_study.py``, ``campaign_study.py``, ``examples/mukca_sockets.py``:
resampling, seeds, many splits) are stated with their script and not re-run here.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
PAGES = (
    "README.md",
    "docs/figaroh.md",
    "docs/mukca.md",
    "docs/trees.md",
    "docs/campaign.md",
    "docs/day.md",
    "tests/data/figaroh-plus/README.md",
)
RELATIVE = 1e-3
FIG = re.compile(r"(`[^`\n]*`|-?\d+(?:\.\d+)?)<!--fig:([\w.-]+)-->")
OUTPUT = re.compile(r"<!--output:([\w.-]+)-->\n```[a-z]*\n(.*?)```", re.S)
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?")

FIGAROH = "tests/data/figaroh-plus"
MUKCA = "tests/data/mukca"
MUKCA_TRAIN = {"panda_1": "front", "panda_2": "front_center", "panda_3": "frontcenter"}


@dataclass(frozen=True)
class Run:
    """A ``kalibrot-pin`` command (its arguments) and the folder it runs in (``cwd``).

    ``result`` is the RESULT.json it writes (relative to ``cwd``), read by the figures;
    ``after``: it reads what another run writes (it runs once those are done).
    """

    args: tuple[str, ...]
    cwd: str = "."
    result: str | None = None
    after: bool = False


def _placements(robot: str) -> list[str]:
    folder = ROOT / MUKCA / robot
    train = MUKCA_TRAIN[robot]
    return sorted(
        f"{MUKCA}/{robot}/{p.name}" for p in folder.iterdir() if p.is_dir() and p.name != train
    )


def _calibrate(name: str, setup: str, *extra: str, cwd: str = ".", kfold: bool = True) -> Run:
    """``kalibrot-pin calibrate SETUP EXTRA [--kfold 5] --result NAME.json --force`` in ``cwd``.

    ``setup``: the robot and data options as the page writes them (split like a shell);
    ``extra``: the options that make this run what it is (kept whole: ``--estimate ""``).
    """
    tail = ("--kfold", "5") if kfold else ()
    args = ("calibrate", *shlex.split(setup), *extra, *tail, "--result", f"{name}.json", "--force")
    return Run(args, cwd=cwd, result=f"{name}.json")


UR10E = "--urdf robot.urdf --tip wrist_3_link --data calibration.csv"
TIAGO_MOCAP = (
    "--robot tiago --tip wrist_ft_tool_link --data qualysis_base_hand_calibration.csv "
    "--use-markers 1 --exclude-rows 11"
)
TIAGO_CAMERA = (
    f"--urdf {FIGAROH}/tiago_hey5.urdf --tip hand_tool_link --sensor xtion_rgb_optical_frame "
    f"--data {FIGAROH}/tiago_eye_hand_palhey5_401.csv"
)
SOCKETS = f"--urdf {MUKCA}/panda.urdf --tip ball_link --distance hole_0:hole_1=0.050"
README_SPLIT = f"--sockets {MUKCA}/panda_2/front_center --test-sockets {MUKCA}/panda_2/front_left"


def _mukca(robot: str, name: str, *extra: str) -> Run:
    """A MUKCa robot trained on its bar placement, tested on every other one."""
    split = f"--sockets {MUKCA}/{robot}/{MUKCA_TRAIN[robot]} --test-sockets " + " ".join(
        _placements(robot)
    )
    return _calibrate(name, f"{SOCKETS} {split} --inertias panda", *extra, kfold=False)


def _runs() -> dict[str, Run]:
    runs = {
        "demo": Run(("demo", "--out", "kalibrot-demo", "--force")),
        "day": Run(("examples/engineers_day.py", "--out", "day")),
        "plan.ur5": Run(
            tuple(
                shlex.split(
                    "plan --robot ur5 --count 30 --out poses.csv --result plan.json --force"
                )
            )
        ),
        "ur10e.nominal": _calibrate(
            "ur10_nominal", UR10E, "--estimate", "frame,markers", cwd=FIGAROH
        ),
        "ur10e.full": _calibrate("ur10_full", UR10E, "--estimate", "dh,frame,markers", cwd=FIGAROH),
        "ur10e.default": _calibrate("ur10_default", UR10E, cwd=FIGAROH),
        "tiago.nominal": _calibrate(
            "tiago_nominal", TIAGO_MOCAP, "--estimate", "frame,markers", cwd=FIGAROH
        ),
        "tiago.full": _calibrate(
            "tiago_full", TIAGO_MOCAP, "--estimate", "dh,frame,markers", cwd=FIGAROH
        ),
        "tiago.offsets": _calibrate(
            "tiago_offsets", TIAGO_MOCAP, "--estimate", "offsets,frame,markers", cwd=FIGAROH
        ),
        "tiago.default": _calibrate("tiago_default", TIAGO_MOCAP, cwd=FIGAROH),
        "tiago_camera.nominal": _calibrate(
            "tiago_cam_nominal",
            TIAGO_CAMERA,
            "--estimate",
            "frame,markers",
            "--max-residual",
            "0.05",
        ),
        "tiago_camera.default": _calibrate("tiago", TIAGO_CAMERA),
        "mukca.readme": _calibrate(
            "sockets", f"{SOCKETS} {README_SPLIT}", "--inertias", "panda", kfold=False
        ),
        "mukca.readme_nominal": _calibrate(
            "sockets_nominal", f"{SOCKETS} {README_SPLIT}", "--estimate", "", kfold=False
        ),
    }
    for robot in MUKCA_TRAIN:
        runs[f"mukca.{robot}.nominal"] = _mukca(robot, f"{robot}_nominal", "--estimate", "")
        runs[f"mukca.{robot}.geometry"] = _mukca(robot, f"{robot}_geometry", "--model", "geometry")
        runs[f"mukca.{robot}.compliance"] = _mukca(
            robot, f"{robot}_compliance", "--model", "compliance"
        )
        runs[f"mukca.{robot}.default"] = _mukca(
            robot, "front" if robot == "panda_1" else f"{robot}_default"
        )
    evaluate = f"evaluate --result front.json --sockets {MUKCA}/panda_1/right --distance hole_0:hole_1=0.050"
    runs["mukca.panda_1.evaluate"] = Run(tuple(shlex.split(evaluate)), after=True)
    return runs


RUNS = _runs()

# ----------------------------------------------------------------------------- figures
Reader = Callable[[dict[str, Any]], Any]


def _mm(*path: str) -> Reader:
    return lambda r: 1e3 * _get(r, path)


def _deg(*path: str) -> Reader:
    import math

    return lambda r: math.degrees(_get(r, path))


def _get(record: dict[str, Any], path: Iterable[str]) -> Any:
    value: Any = record
    for key in path:
        value = value[key]
    return value


def _candidate(name: str) -> Reader:
    def read(r: dict[str, Any]) -> float:
        for c in r["selection"]["candidates"]:
            if c["name"] == name:
                return 1e3 * c["score"]
        raise KeyError(f"no candidate {name!r} in the selection")

    return read


def _chosen(r: dict[str, Any]) -> str:
    return str(r["selection"]["chosen"])


def _nominal_kfold(r: dict[str, Any]) -> float:
    return 1e3 * r["kfold"]["reference"]["position_rms"]


def _mean(*figures: str) -> Reader:
    return lambda _r: sum(_value(f) for f in figures) / len(figures)


@dataclass(frozen=True)
class Figure:
    """A figure: the run (None for one computed from other figures) and its reader."""

    run: str | None
    read: Reader


def _figures() -> dict[str, Figure]:
    f: dict[str, Figure] = {}
    for fit in ("nominal", "full", "default"):
        run = f"ur10e.{fit}"
        f[f"{run}.train"] = Figure(run, _mm("train", "position_rms"))
        f[f"{run}.train_deg"] = Figure(run, _deg("train", "orientation_rms"))
        f[f"{run}.kfold"] = Figure(run, _mm("kfold", "position_rms"))
        f[f"{run}.kfold_deg"] = Figure(run, _deg("kfold", "orientation_rms"))
        f[f"{run}.rank"] = Figure(run, lambda r: r["rank"])
    f["ur10e.default.chosen"] = Figure("ur10e.default", _chosen)
    f["ur10e.default.nominal"] = Figure("ur10e.default", lambda r: 1e3 * r["selection"]["nominal"])
    for cand in ("geometry", "geometry + compliance"):
        key = cand.replace(" + ", "_")
        f[f"ur10e.default.{key}"] = Figure("ur10e.default", _candidate(cand))
    for fit in ("nominal", "full", "offsets", "default"):
        run = f"tiago.{fit}"
        f[f"{run}.train"] = Figure(run, _mm("train", "position_rms"))
        f[f"{run}.kfold"] = Figure(run, _mm("kfold", "position_rms"))
    f["tiago.full.rank"] = Figure("tiago.full", lambda r: r["rank"])
    f["tiago.full.nominal_kfold"] = Figure("tiago.full", _nominal_kfold)
    f["tiago.default.chosen"] = Figure("tiago.default", _chosen)
    for fit in ("nominal", "default"):
        run = f"tiago_camera.{fit}"
        f[f"{run}.kfold"] = Figure(run, _mm("kfold", "position_rms"))
        f[f"{run}.train"] = Figure(run, _mm("train", "position_rms"))
    f["tiago_camera.nominal.kfold_deg"] = Figure(
        "tiago_camera.nominal", _deg("kfold", "orientation_rms")
    )
    f["tiago_camera.default.chosen"] = Figure("tiago_camera.default", _chosen)
    f["tiago_camera.default.rank"] = Figure("tiago_camera.default", lambda r: r["rank"])
    f["mukca.readme.test"] = Figure("mukca.readme", _mm("test", "metrics", "consistency"))
    f["mukca.readme.chosen"] = Figure("mukca.readme", _chosen)
    f["mukca.readme.nominal"] = Figure(
        "mukca.readme_nominal", _mm("test", "metrics", "consistency")
    )
    for robot in MUKCA_TRAIN:
        for fit in ("nominal", "geometry", "compliance", "default"):
            run = f"mukca.{robot}.{fit}"
            f[f"{run}.test"] = Figure(run, _mm("test", "metrics", "consistency"))
            f[f"{run}.distance"] = Figure(run, _mm("test", "metrics", "distance_error"))
        f[f"mukca.{robot}.default.chosen"] = Figure(f"mukca.{robot}.default", _chosen)
    for fit in ("geometry", "compliance", "default"):
        f[f"mukca.mean.{fit}"] = Figure(
            None, _mean(*(f"mukca.{robot}.{fit}.test" for robot in MUKCA_TRAIN))
        )
    return f


FIGURES = _figures()
_RECORDS: dict[str, dict[str, Any]] = {}
_OUTPUTS: dict[str, str] = {}


def _value(name: str) -> Any:
    fig = FIGURES[name]
    return fig.read(_RECORDS[fig.run] if fig.run is not None else {})


# ----------------------------------------------------------------------------- running
def _scratch() -> Path:
    tmp = Path(tempfile.mkdtemp(prefix="kalibrot-figures-"))
    (tmp / "tests" / "data").mkdir(parents=True)
    # the data folders as copies: a command may write beside its inputs only in the scratch
    for sub in ("figaroh-plus", "mukca"):
        shutil.copytree(ROOT / "tests" / "data" / sub, tmp / "tests" / "data" / sub)
    return tmp


def run_one(name: str, scratch: Path) -> tuple[str, str, dict[str, Any] | None]:
    """Run one command of :data:`RUNS` in ``scratch``: its name, console output, RESULT.json."""
    run = RUNS[name]
    cwd = scratch / run.cwd
    env = dict(os.environ, PYTHONPATH=str(ROOT), COLUMNS="100")
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    script = run.args[0].endswith(".py")  # an example script, else a kalibrot-pin command
    head = (
        [sys.executable, str(ROOT / run.args[0])]
        if script
        else [sys.executable, "-m", "kalibrot_pin"]
    )
    res = subprocess.run(
        [*head, *(run.args[1:] if script else run.args)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if res.returncode != 0:
        raise RuntimeError(f"{name}: exit {res.returncode}\n{res.stderr[-2000:]}")
    record = None
    if run.result is not None:
        record = json.loads((cwd / run.result).read_text(encoding="utf-8"))
    return name, res.stdout + res.stderr, record


def run_all(names: Iterable[str], workers: int = 2) -> None:
    """Run the named commands (two at a time: this host has two cores) and keep their outputs."""
    scratch = _scratch()
    names = sorted(names)
    if any(RUNS[n].after for n in names):  # what the later runs read
        names = sorted(set(names) | {n for n in RUNS if not RUNS[n].after})
    try:
        for later in (False, True):
            batch = [n for n in names if RUNS[n].after is later]
            with ThreadPoolExecutor(max_workers=workers) as pool:
                for name, out, record in pool.map(lambda n: run_one(n, scratch), batch):
                    _OUTPUTS[name] = out
                    if record is not None:
                        _RECORDS[name] = record
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


# ----------------------------------------------------------------------------- pages
def _decimals(text: str) -> int:
    return len(text.split(".")[1]) if "." in text else 0


def _agrees(quoted: str, fresh: float) -> bool:
    value = float(quoted)
    return abs(value - fresh) <= 0.5 * 10 ** (-_decimals(quoted)) + RELATIVE * abs(fresh) + 1e-12


def _format(quoted: str, fresh: Any) -> str:
    if quoted.startswith("`"):
        return f"`{fresh}`"
    d = _decimals(quoted)
    return f"{fresh:.{d}f}" if d else str(round(fresh))


def _figure_problems(page: str, text: str) -> tuple[str, list[str]]:
    problems: list[str] = []

    def replace(m: re.Match[str]) -> str:
        quoted, name = m.group(1), m.group(2)
        if name not in FIGURES:
            problems.append(f"{page}: unknown figure {name!r}")
            return m.group(0)
        fresh = _value(name)
        ok = quoted.strip("`") == str(fresh) if quoted.startswith("`") else _agrees(quoted, fresh)
        if ok:
            return m.group(0)
        problems.append(
            f"{page}: {name} quoted {quoted}, a fresh run gives {_format(quoted, fresh)}"
        )
        return f"{_format(quoted, fresh)}<!--fig:{name}-->"

    return FIG.sub(replace, text), problems


def _shape(line: str) -> str:
    return NUMBER.sub("#", line.strip())


def _line_agrees(quoted: str, fresh: str) -> bool:
    if _shape(quoted) != _shape(fresh):
        return False
    return all(
        _agrees(a, float(b))
        if "e" not in a.lower()
        else abs(float(a) - float(b)) <= RELATIVE * abs(float(b)) + 1e-300
        for a, b in zip(NUMBER.findall(quoted.strip()), NUMBER.findall(fresh.strip()), strict=True)
    )


def _quoted_lines(block: str) -> list[str]:
    return [
        line
        for line in block.splitlines()
        if line.strip() and not line.startswith("$") and line.strip() != "..."
    ]


def _block_problems(page: str, text: str) -> tuple[str, list[str]]:
    problems: list[str] = []

    def replace(m: re.Match[str]) -> str:
        run, block = m.group(1), m.group(2)
        if run not in _OUTPUTS:
            problems.append(f"{page}: unknown run {run!r}")
            return m.group(0)
        fresh_lines = [line.rstrip() for line in _OUTPUTS[run].splitlines()]
        new_block = block
        for line in _quoted_lines(block):
            if any(_line_agrees(line, f) for f in fresh_lines):
                continue
            same_shape = [f for f in fresh_lines if _shape(f) == _shape(line)]
            if same_shape:
                problems.append(
                    f"{page} ({run}): {line.strip()!r} is now {same_shape[0].strip()!r}"
                )
                new_block = new_block.replace(line, same_shape[0], 1)
            else:
                problems.append(f"{page} ({run}): {line.strip()!r} is no longer printed")
        return m.group(0).replace(block, new_block)

    return OUTPUT.sub(replace, text), problems


def page_problems(write: bool) -> list[str]:
    """Compare every page with the fresh runs; with ``write`` rewrite what differs."""
    problems: list[str] = []
    for page in PAGES:
        path = ROOT / page
        text = path.read_text(encoding="utf-8")
        new, found = _figure_problems(page, text)
        new, found_blocks = _block_problems(page, new)
        problems += found + found_blocks
        if write and new != text:
            path.write_text(new, encoding="utf-8")
            print(f"wrote {page}")
    return problems


def quoted() -> tuple[set[str], set[str]]:
    """The figures and the console runs the pages quote."""
    figures: set[str] = set()
    runs: set[str] = set()
    for page in PAGES:
        text = (ROOT / page).read_text(encoding="utf-8")
        figures |= {m.group(2) for m in FIG.finditer(text)}
        runs |= {m.group(1) for m in OUTPUT.finditer(text)}
    return figures, runs


def needed_runs(figures: Iterable[str], runs: Iterable[str]) -> set[str]:
    """The runs behind the figures (through the figures computed from others) and blocks."""
    out = set(runs) & set(RUNS)
    for name in figures:
        fig = FIGURES.get(name)
        if fig is None:
            continue
        if fig.run is not None:
            out.add(fig.run)
        elif name.startswith("mukca.mean."):
            fit = name.rsplit(".", 1)[1]
            out |= {f"mukca.{robot}.{fit}" for robot in MUKCA_TRAIN}
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the commands behind the quoted figures, then rewrite or check the pages."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if a page disagrees")
    parser.add_argument("--list", action="store_true", help="list the quoted figures and runs")
    args = parser.parse_args(argv)
    figures, runs = quoted()
    if args.list:
        for name in sorted(figures):
            print(f"figure {name}")
        for name in sorted(runs):
            print(f"output {name}: kalibrot-pin {' '.join(RUNS[name].args)}")
        return 0
    run_all(needed_runs(figures, runs))
    problems = page_problems(write=not args.check)
    for p in problems:
        print(p, file=sys.stderr)
    if args.check:
        print(
            f"{len(figures)} figures and {len(runs)} console blocks checked: "
            f"{len(problems)} disagree",
            file=sys.stderr,
        )
        return 1 if problems else 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

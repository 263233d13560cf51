"""Every command's ``--help`` ends with example command lines, and they run as documented.

The examples of a command are the lines of its ``--help`` below ``examples:`` that start with
two spaces and ``kalibrot-pin ``. Each runs (through ``kalibrot_pin.cli.main``) in a folder
that holds a copy of what ``kalibrot-pin demo --out kalibrot-demo`` wrote (run once for the
module: ``kalibrot-demo/train.csv``, ``test.csv``, ``result.json``, ``ur5_calibrated.urdf``,
``ur5_true.urdf``); a command's examples run in order in one folder of their own, so a later
example may read what an earlier one wrote (``datasets check``'s first example generates the
folder the others check). An example exits 0 unless its comment says
otherwise (``# exits 4: ...``); the files it declares (``--out``, ``--result``, ``--report``,
``--html``, ``--true-out``) exist after a success and are not created by a failure.
"""

from __future__ import annotations

import argparse
import re
import shlex
import shutil
from pathlib import Path

import pytest

from kalibrot_pin import cli

ROOT = Path(__file__).resolve().parents[1]

# Commands finished by other helpers in their own branches, with examples in their epilogs
# (same format); here they have none yet. The lead removes this allowlist after merging.
EXPECTED_MISSING: frozenset[str] = frozenset()

OUTPUT_OPTIONS = ("--out", "--result", "--report", "--html", "--true-out")
"""Options whose value is a file or folder the example writes."""
EXIT_RE = re.compile(r"#.*?\bexits\s+(\d+)")


def _commands(parser: argparse.ArgumentParser, prefix: str = "") -> list[str]:
    """Every command and sub-subcommand (``datasets check``) registered in kalibrot_pin.cli."""
    out: list[str] = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.append(f"{prefix}{name}")
                out += _commands(sub, f"{prefix}{name} ")
    return out


COMMANDS = _commands(cli.get_argument_parser())


def help_text(command: str, capsys: pytest.CaptureFixture[str]) -> str:
    assert cli.main([*command.split(), "--help"]) == 0
    return capsys.readouterr().out


def example_lines(text: str) -> list[str]:
    """The example command lines of a ``--help`` text (below its ``examples:`` line)."""
    head, sep, tail = text.partition("\nexamples:\n")
    if not sep:
        return []
    return [line[2:] for line in tail.splitlines() if line.startswith("  kalibrot-pin ")]


def expected_exit(line: str) -> int:
    """0, or the N of a ``# exits N`` comment."""
    m = EXIT_RE.search(line)
    return int(m.group(1)) if m else 0


def declared_outputs(argv: list[str]) -> list[str]:
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a in OUTPUT_OPTIONS]


@pytest.fixture(scope="module")
def demo_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder where ``kalibrot-pin demo --out kalibrot-demo`` ran (once for the module)."""
    import contextlib
    import io
    import os

    root = tmp_path_factory.mktemp("demo")
    cwd = os.getcwd()
    os.chdir(root)
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            assert cli.main(["demo", "--out", "kalibrot-demo"]) == 0
    finally:
        os.chdir(cwd)
    for name in ("train.csv", "test.csv", "result.json", "ur5_calibrated.urdf", "ur5_true.urdf"):
        assert (root / "kalibrot-demo" / name).is_file()
    return root / "kalibrot-demo"


def test_the_examples_are_found() -> None:
    text = "usage: x\n\nexamples:\n  kalibrot-pin dh --robot ur5\n  kalibrot-pin demo  # exits 2\n"
    assert example_lines(text) == ["kalibrot-pin dh --robot ur5", "kalibrot-pin demo  # exits 2"]
    assert example_lines("usage: x\n  kalibrot-pin dh --robot ur5\n") == []  # no examples: line
    assert expected_exit("kalibrot-pin demo  # exits 2: the folder exists") == 2
    assert expected_exit("kalibrot-pin dh --robot ur5  # the positional form") == 0
    assert declared_outputs(["plan", "--out", "p.csv", "--result", "p.json"]) == ["p.csv", "p.json"]
    assert {"calibrate", "diff", "datasets", "datasets check", "datasets generate"} <= set(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_help_ends_with_examples_that_run_as_documented(
    command: str,
    demo_folder: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    text = help_text(command, capsys)
    lines = example_lines(text)
    if not lines and command in EXPECTED_MISSING:
        pytest.skip(f"{command}: its examples come with another helper's branch")
    assert 2 <= len(lines) <= 4, f"kalibrot-pin {command} --help: {len(lines)} example(s)"
    assert text.rstrip().endswith(lines[-1]), "the examples end the help"
    shutil.copytree(
        demo_folder, tmp_path / "kalibrot-demo", ignore=shutil.ignore_patterns("report")
    )
    (tmp_path / "examples").symlink_to(ROOT / "examples")  # the bundled example data
    monkeypatch.chdir(tmp_path)
    for line in lines:
        argv = shlex.split(line, comments=True)
        assert argv[0] == "kalibrot-pin", line
        if argv[1] == "view":  # a static scene: never a server that runs until interrupted
            assert "--html" in argv and "--open" not in argv, line
        outputs = declared_outputs(argv)
        before = {o for o in outputs if Path(o).exists()}
        code = cli.main(argv[1:])
        out, err = capsys.readouterr()
        assert code == expected_exit(line), f"{line}\n{err[-2000:]}"
        assert "Traceback" not in err, line
        if code == 0:
            missing = [o for o in outputs if not Path(o).exists()]
            assert not missing, f"{line}: did not write {missing}"
        else:
            assert any(s.startswith("kalibrot-pin: error: ") for s in err.splitlines()), line
            created = [o for o in outputs if Path(o).exists() and o not in before]
            assert not created, f"{line}: exit {code} but wrote {created}"


def test_the_allowlist_holds_only_commands_without_examples(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Once a command of EXPECTED_MISSING has examples, it is to leave the allowlist."""
    have = [c for c in EXPECTED_MISSING & set(COMMANDS) if example_lines(help_text(c, capsys))]
    assert not have, f"remove {have} from EXPECTED_MISSING: their examples now run"


def test_calibrate_help_groups_its_options(capsys: pytest.CaptureFixture[str]) -> None:
    from kalibrot_pin.cli._calibrate import GROUPS

    parser = cli.get_argument_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    cal = sub.choices["calibrate"]
    titles = [g.title for g in cal._action_groups if g._group_actions]
    expected = [
        "robot (one of --urdf, --robot, --dh, or --dataset)",
        *GROUPS.values(),
    ]
    assert titles[1:] == expected  # after argparse's own "options" (-h)
    by_group = {
        g.title: {s for a in g._group_actions for s in a.option_strings} for g in cal._action_groups
    }
    placed = {
        "--urdf": expected[0], "--tip": expected[0], "--dataset": expected[1],
        "--data": expected[1], "--exclude-rows": expected[1], "--distance": expected[2],
        "--prior": expected[2], "--model": expected[3], "--estimate": expected[3],
        "--fix": expected[3], "--solver": expected[4], "--loss": expected[4],
        "--weights": expected[4], "--max-iter": expected[4], "--kfold": expected[5],
        "--max-residual": expected[5], "--keep-worse": expected[5], "--out": expected[6],
        "--report": expected[6], "--quiet": expected[6],
    }  # fmt: skip
    for flag, title in placed.items():
        assert flag in by_group[title], (flag, title)
    # every option is in one of the titled groups (none left in the flat "options" list)
    flat = {s for a in cal._action_groups[1]._group_actions for s in a.option_strings}
    assert flat <= {"-h", "--help"}, flat
    text = help_text("calibrate", capsys)
    positions = [text.index(f"\n{t}:\n") for t in expected]
    assert positions == sorted(positions)

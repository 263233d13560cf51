"""The output transaction (kalibrot_pin.files): all or none, never over an input, race-free.

Failures are simulated without root-only tricks (the tests may run as root, who can write
into a read-only directory): a path under a regular file, ``os.open`` / ``os.mkdir`` /
``os.replace`` / ``os.rename`` patched to raise ``OSError`` (EROFS, ENOSPC) or
KeyboardInterrupt, threads and processes racing on one path, and a process killed by
SIGKILL in the middle of a run.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from kalibrot_pin.exceptions import OutputError
from kalibrot_pin.files import (
    MANIFEST,
    RESERVATION_MARKER,
    OutputTransaction,
    read_manifest,
    write_text_atomic,
)


def _tree(root: Path) -> dict[str, bytes | None]:
    """Every entry under ``root``: relative path -> content (None for a directory)."""
    out: dict[str, bytes | None] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            out[os.path.relpath(os.path.join(dirpath, d), root)] = None
        for f in filenames:
            p = os.path.join(dirpath, f)
            out[os.path.relpath(p, root)] = Path(p).read_bytes()
    return out


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _report(tx: OutputTransaction, path: Path, files: dict[str, str]) -> None:
    tmp = tx.temporary(path)
    for name, text in files.items():
        (tmp / name).write_text(text, encoding="utf-8")


# --------------------------------------------------------------------------- planning
def test_an_output_equal_to_an_input_is_refused_through_symlinks_and_hard_links(tmp_path):
    data = tmp_path / "d.csv"
    data.write_text("input")
    link = tmp_path / "link.csv"
    link.symlink_to(data)
    hard = tmp_path / "hard.csv"
    os.link(data, hard)
    (tmp_path / "sub").mkdir()
    for out in (data, link, hard, tmp_path / "sub" / ".." / "d.csv"):
        with OutputTransaction(inputs=[data], force=True) as tx:
            with pytest.raises(OutputError, match="is also an input file; choose another"):
                tx.add_file(out, label="--out")
    with OutputTransaction(force=True) as tx:  # inputs declared after the output
        tx.add_file(link, label="--html")
        with pytest.raises(OutputError, match=r"--html .*link\.csv is also an input file"):
            tx.add_inputs([data])
    assert data.read_text() == "input"


def test_two_outputs_on_one_path_or_one_inside_an_output_directory_are_refused(tmp_path):
    with OutputTransaction() as tx:
        tx.add_file(tmp_path / "x", label="--out")
        with pytest.raises(OutputError, match=r"--out .*x and --true-out .*x are the same path"):
            tx.add_file(tmp_path / "." / "x", label="--true-out")
        tx.add_directory(tmp_path / "rep", label="--report")
        with pytest.raises(OutputError, match=r"--result .*scene.html is inside --report"):
            tx.add_file(tmp_path / "rep" / "scene.html", label="--result")
    with OutputTransaction() as tx:  # the folder planned after the file
        tx.add_file(tmp_path / "rep" / "cal.urdf", label="--out")
        with pytest.raises(OutputError, match="is inside --report"):
            tx.add_directory(tmp_path / "rep", label="--report")
    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "d.csv").write_text("input")
    with OutputTransaction(inputs=[tmp_path / "rep" / "d.csv"], force=True) as tx:
        with pytest.raises(OutputError, match=r"--report .*rep contains the input file"):
            tx.add_directory(tmp_path / "rep", label="--report")
    assert sorted(_tree(tmp_path)) == ["rep", "rep/d.csv"]


def test_an_existing_file_needs_force_and_is_kept_without(tmp_path):
    out = tmp_path / "o.txt"
    out.write_text("previous")
    with OutputTransaction(hint="--force") as tx:
        tx.add_file(out, label="--out")
        with pytest.raises(OutputError, match=r"--out .*o\.txt exists; pass --force to replace"):
            tx.reserve()
    assert _tree(tmp_path) == {"o.txt": b"previous"}
    with OutputTransaction(force=True) as tx:
        tx.add_file(out)
        tx.write_text(out, "new")
        assert tx.commit() == [out]
    assert _tree(tmp_path) == {"o.txt": b"new"}


# --------------------------------------------------------------------------- reservation
def test_unwritable_folders_are_refused_at_reserve_and_nothing_is_left(tmp_path, monkeypatch):
    (tmp_path / "a file").write_text("x")
    before = _tree(tmp_path)
    cases = [
        (tmp_path / "a file" / "out.csv", "is not a directory"),
        (tmp_path / "missing" / "out.csv", "does not exist"),
    ]
    for path, message in cases:
        with OutputTransaction() as tx:
            tx.add_file(tmp_path / "ok.txt")
            tx.add_file(path, label="--result")
            with pytest.raises(OutputError, match=message):
                tx.reserve()
        assert _tree(tmp_path) == before
    ro = tmp_path / "read-only"
    ro.mkdir()
    before = _tree(tmp_path)
    real_open, real_mkdir = os.open, os.mkdir

    def refuse(path):
        if str(path).startswith(str(ro)):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))

    def ro_open(path, flags, *a, **k):
        if flags & os.O_CREAT:
            refuse(path)
        return real_open(path, flags, *a, **k)

    def ro_mkdir(path, *a, **k):
        refuse(path)
        return real_mkdir(path, *a, **k)

    monkeypatch.setattr(os, "open", ro_open)
    monkeypatch.setattr(os, "mkdir", ro_mkdir)
    for kind in ("add_file", "add_directory"):
        with OutputTransaction() as tx:
            tx.add_file(tmp_path / "ok.txt")
            getattr(tx, kind)(ro / "out", label="--report")
            with pytest.raises(OutputError, match=r"--report .*out: cannot be written \(Read-only"):
                tx.reserve()
        assert _tree(tmp_path) == before


def test_missing_parents_are_created_and_removed_again_on_failure(tmp_path):
    out = tmp_path / "a" / "b" / "f.txt"
    with pytest.raises(RuntimeError), OutputTransaction() as tx:
        tx.add_file(out, parents=True)
        tx.write_text(out, "x")
        assert (tmp_path / "a" / "b").is_dir()
        raise RuntimeError("the solve failed")
    assert _tree(tmp_path) == {}


@pytest.mark.parametrize("failure", [RuntimeError("boom"), KeyboardInterrupt()])
def test_a_failure_before_commit_removes_temporaries_and_reservations(tmp_path, failure):
    (tmp_path / "old.txt").write_text("previous")
    before = _tree(tmp_path)
    with pytest.raises(type(failure)), OutputTransaction(force=True) as tx:
        tx.add_file(tmp_path / "old.txt")
        tx.add_file(tmp_path / "new.txt")
        tx.add_directory(tmp_path / "rep")
        tx.reserve()
        tx.write_text(tmp_path / "old.txt", "half")
        _report(tx, tmp_path / "rep", {"index.html": "partial"})
        raise failure
    assert _tree(tmp_path) == before


def test_leaving_the_block_without_commit_writes_nothing(tmp_path):
    with OutputTransaction() as tx:
        tx.add_file(tmp_path / "f.txt")
        tx.write_text(tmp_path / "f.txt", "x")
    assert _tree(tmp_path) == {}


def test_a_full_disk_while_writing_names_the_path_and_leaves_nothing(tmp_path, monkeypatch):
    real_fdopen = os.fdopen

    def full(fd, *a, **k):
        fh = real_fdopen(fd, *a, **k)

        def write(data):
            raise OSError(errno.ENOSPC, "No space left on device")

        fh.write = write
        return fh

    with OutputTransaction(hint="--force") as tx:
        tx.add_file(tmp_path / "sim.csv", label="--out")
        monkeypatch.setattr(os, "fdopen", full)
        with pytest.raises(OutputError, match=r"--out .*sim\.csv: cannot be written \(No space"):
            tx.write_text(tmp_path / "sim.csv", "x" * 1000)
    assert _tree(tmp_path) == {}


# --------------------------------------------------------------------------- commit
def _commit_scene(tmp_path: Path) -> Path:
    """A previous run's outputs: a file, a report; and the user's file in the report."""
    root = tmp_path / "w"
    root.mkdir()
    (root / "a.txt").write_text("old a")
    with OutputTransaction() as tx:
        tx.add_directory(root / "old_report")
        _report(tx, root / "old_report", {"index.html": "old index", "fig.png": "old fig"})
        tx.commit()
    (root / "old_report" / "notes.txt").write_text("the user's notes")
    (root / "empty").mkdir()
    return root


def _commit_all(root: Path, arm=lambda: None) -> None:
    with OutputTransaction(force=True) as tx:
        tx.add_file(root / "a.txt")
        tx.add_file(root / "b.txt")
        tx.add_directory(root / "new_report")
        tx.add_directory(root / "empty")
        tx.add_directory(root / "old_report")
        tx.reserve()
        tx.write_text(root / "a.txt", "new a")
        tx.write_text(root / "b.txt", "new b")
        _report(tx, root / "new_report", {"index.html": "new"})
        _report(tx, root / "empty", {"index.html": "in empty"})
        _report(tx, root / "old_report", {"index.html": "new index"})
        arm()
        tx.commit()


@pytest.mark.parametrize(
    "exc", [OSError(errno.ENOSPC, "No space left on device"), KeyboardInterrupt()]
)
def test_a_failure_at_any_step_of_the_commit_restores_everything(tmp_path, monkeypatch, exc):
    import shutil

    root = _commit_scene(tmp_path)
    probe = tmp_path / "probe"
    shutil.copytree(root, probe)
    calls = {"n": 0, "fail_at": 0, "done_at": 0}
    real = {name: getattr(os, name) for name in ("replace", "rename", "link", "unlink", "mkdir")}

    def wrap(name):
        def f(*a, **k):
            calls["n"] += 1
            if calls["n"] == calls["fail_at"]:
                raise exc
            return real[name](*a, **k)

        return f

    for name in real:
        monkeypatch.setattr(os, name, wrap(name))
    real_finish = OutputTransaction._finish

    def finish(self, o):
        calls["done_at"] = calls["done_at"] or calls["n"]
        real_finish(self, o)

    monkeypatch.setattr(OutputTransaction, "_finish", finish)

    def arm(k):
        def f():
            calls.update(n=0, fail_at=k, done_at=0)

        return f

    _commit_all(probe, arm(0))  # count the file-system calls up to the last rename
    steps = calls["done_at"]
    assert steps >= 8
    expected = _tree(probe)
    before = _tree(root)
    failed = 0
    for k in range(1, steps + 1):
        work = tmp_path / f"run {k}"
        shutil.copytree(root, work, symlinks=True)
        try:
            _commit_all(work, arm(k))
        except (OutputError, KeyboardInterrupt):
            failed += 1
            assert _tree(work) == before, f"failure at call {k} of {steps}"
        else:  # the failing call had a fallback (a copy instead of a hard link)
            assert _tree(work) == expected, f"failure at call {k} of {steps}"
        calls["fail_at"] = 0
    assert failed >= steps - 2  # only the hard links of the carried-over files fall back
    after = expected
    assert after["a.txt"] == b"new a" and after["b.txt"] == b"new b"
    assert after["old_report/index.html"] == b"new index"
    assert after["old_report/notes.txt"] == b"the user's notes"  # kept
    assert "old_report/fig.png" not in after  # the old report's own file is gone
    assert after["empty/index.html"] == b"in empty"
    assert not [p for p in after if os.path.basename(p) == RESERVATION_MARKER]
    assert not [p for p in os.listdir(probe) if p.startswith(".")]


def test_a_file_created_at_a_reserved_path_during_the_run_is_not_replaced(tmp_path):
    out = tmp_path / "cal.urdf"
    with OutputTransaction(hint="--force") as tx:
        tx.add_file(out, label="--out")
        tx.reserve()
        out.write_text("written by another program")  # truncates the placeholder
        tx.write_text(out, "calibrated")
        with pytest.raises(OutputError, match=r"--out .*cal\.urdf was created or changed by"):
            tx.commit()
    assert _tree(tmp_path) == {"cal.urdf": b"written by another program"}
    other = tmp_path / "other"
    other.write_text("replaced by rename")
    out.unlink()
    with OutputTransaction() as tx:
        tx.add_file(out)
        tx.reserve()
        os.replace(other, out)  # a new file (inode) at the path
        tx.write_text(out, "calibrated")
        with pytest.raises(OutputError, match="was created or changed by another program"):
            tx.commit()
    assert _tree(tmp_path) == {"cal.urdf": b"replaced by rename"}
    rep = tmp_path / "rep"
    with OutputTransaction() as tx:
        tx.add_directory(rep)
        _report(tx, rep, {"index.html": "report"})
        (rep / "mine.txt").write_text("the user's")
        with pytest.raises(OutputError, match="was created or changed by another program"):
            tx.commit()
    assert _tree(rep) == {"mine.txt": b"the user's"}


# --------------------------------------------------------------------------- directories
def test_a_directory_output_never_writes_into_a_folder_kalibrot_pin_did_not_write(tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "convergence.png").write_text("my plot")
    (folder / "scene.html").write_text("my scene")
    before = _tree(tmp_path)
    for force in (False, True):
        with OutputTransaction(force=force, hint="--force") as tx:
            tx.add_directory(folder, label="--report")
            message = "did not write" if force else "exists; pass --force"
            with pytest.raises(OutputError, match=message):
                tx.reserve()
    assert _tree(tmp_path) == before
    with OutputTransaction() as tx:  # an empty folder is used as if new
        tx.add_directory(tmp_path / "empty", parents=True)
        tx.reserve()
    (tmp_path / "empty").mkdir()
    with OutputTransaction() as tx:
        tx.add_directory(tmp_path / "empty")
        _report(tx, tmp_path / "empty", {"index.html": "x"})
        tx.commit()
    assert read_manifest(tmp_path / "empty") == ["index.html"]
    assert (tmp_path / "empty" / MANIFEST).is_file()


def test_replacing_a_report_keeps_the_users_files_and_refuses_a_name_clash(tmp_path):
    rep = tmp_path / "rep"
    with OutputTransaction() as tx:
        tx.add_directory(rep)
        _report(tx, rep, {"index.html": "1", "residuals_test.png": "1"})
        tx.commit()
    (rep / "notes.txt").write_text("notes")
    (rep / "sub").mkdir()
    (rep / "sub" / "x").write_text("x")
    ino = os.stat(rep / "notes.txt").st_ino
    with OutputTransaction(force=True) as tx:
        tx.add_directory(rep)
        _report(tx, rep, {"index.html": "2"})
        tx.commit()
    assert _tree(rep) == {
        "index.html": b"2",
        "notes.txt": b"notes",
        "sub": None,
        "sub/x": b"x",
        MANIFEST: (rep / MANIFEST).read_bytes(),
    }
    assert os.stat(rep / "notes.txt").st_ino == ino  # the same file, not a copy
    assert json.loads((rep / MANIFEST).read_text())["files"] == ["index.html"]
    before = _tree(tmp_path)
    with OutputTransaction(force=True) as tx:
        tx.add_directory(rep, label="--report")
        _report(tx, rep, {"index.html": "3", "notes.txt": "the report's own notes"})
        with pytest.raises(OutputError, match=r"notes\.txt was not written by kalibrot-pin"):
            tx.commit()
    assert _tree(tmp_path) == before


def test_a_run_killed_between_the_renames_of_a_directory_commit_is_undone(tmp_path):
    rep = tmp_path / "rep"
    with OutputTransaction() as tx:
        tx.add_directory(rep)
        _report(tx, rep, {"index.html": "old"})
        tx.commit()
    aside = tmp_path / f".rep.kalibrot-old-{_dead_pid()}-0badcafe"
    os.rename(rep, aside)  # what a SIGKILL after the first rename leaves
    (tmp_path / f".rep.kalibrot-tmp-{_dead_pid()}-0badcafe").mkdir()
    with OutputTransaction() as tx:
        tx.add_directory(rep)
        with pytest.raises(OutputError, match="exists"):  # the old report is back
            tx.reserve()
    assert sorted(os.listdir(tmp_path)) == ["rep"]
    assert (rep / "index.html").read_text() == "old"


# --------------------------------------------------------------------------- races
@pytest.mark.parametrize("trial", range(40))
def test_of_threads_racing_on_one_path_exactly_one_wins(tmp_path, trial):
    """Exactly one wins, and every loser is told the path is being written (before the
    placeholder was written under a temporary name and linked, a loser could see it empty
    and be told to pass --force: 31 to 45 of 300 trials)."""
    n = 6
    out = tmp_path / "out.txt"
    start, reserved = threading.Barrier(n), threading.Barrier(n)
    results: list[str] = [""] * n

    def run(i):
        with OutputTransaction() as tx:
            tx.add_file(out)
            start.wait()
            try:
                tx.reserve()
            except OutputError as err:
                results[i] = f"refused: {err}"
                reserved.wait()
                return
            reserved.wait()  # the others try while this one holds the path
            tx.write_text(out, f"thread {i}")
            tx.commit()
            results[i] = "won"

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results.count("won") == 1, results
    winner = results.index("won")
    assert out.read_text() == f"thread {winner}"
    assert all("being written by another kalibrot-pin run" in r for r in results if r != "won")
    assert sorted(os.listdir(tmp_path)) == ["out.txt"]


_RACER = """
import sys
from kalibrot_pin.exceptions import OutputError
from kalibrot_pin.files import write_text_atomic
try:
    write_text_atomic(sys.argv[1], "process " + sys.argv[2])
except OutputError as err:
    print("refused", err)
else:
    print("won")
"""


def test_of_processes_racing_on_one_path_exactly_one_wins(tmp_path):
    out = tmp_path / "out.txt"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _RACER, str(out), str(i)], stdout=subprocess.PIPE, text=True
        )
        for i in range(4)
    ]
    lines = [p.communicate(timeout=120)[0].strip() for p in procs]
    assert sum(line == "won" for line in lines) == 1, lines
    assert all(line.startswith("refused") for line in lines if line != "won"), lines
    assert out.read_text() == f"process {lines.index('won')}"
    assert sorted(os.listdir(tmp_path)) == ["out.txt"]


_KILLED = """
import sys, time
from pathlib import Path
from kalibrot_pin.files import OutputTransaction
f, d = sys.argv[1], sys.argv[2]
tx = OutputTransaction()
tx.add_file(f)
tx.add_directory(d)
tx.reserve()
tx.write_text(f, "x" * 1_000_000)
(tx.temporary(d) / "index.html").write_text("partial")
print("ready", flush=True)
time.sleep(600)
"""


def test_a_sigkilled_run_is_refused_while_alive_and_cleaned_up_after(tmp_path):
    f, d = tmp_path / "sim.csv", tmp_path / "report"
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILLED, str(f), str(d)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        for add in ("add_file", "add_directory"):
            with OutputTransaction(force=True) as tx:
                getattr(tx, add)(f if add == "add_file" else d)
                with pytest.raises(
                    OutputError, match=rf"being written by .* run \(pid {proc.pid}\)"
                ):
                    tx.reserve()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    left = sorted(os.listdir(tmp_path))
    assert "sim.csv" in left and "report" in left
    assert any(n.startswith(f".sim.csv.kalibrot-tmp-{proc.pid}-") for n in left), left
    assert any(n.startswith(f".report.kalibrot-tmp-{proc.pid}-") for n in left), left
    assert os.listdir(d) == [RESERVATION_MARKER]
    with OutputTransaction() as tx:  # no --force needed: nothing of the killed run is kept
        tx.add_file(f)
        tx.add_directory(d)
        tx.write_text(f, "complete")
        _report(tx, d, {"index.html": "complete"})
        tx.commit()
    assert sorted(os.listdir(tmp_path)) == ["report", "sim.csv"]
    assert f.read_text() == "complete"
    assert sorted(os.listdir(d)) == [MANIFEST, "index.html"]


def test_stale_temporaries_of_live_processes_are_kept(tmp_path):
    mine = tmp_path / f".x.csv.kalibrot-tmp-{os.getpid()}-00000000"
    dead = tmp_path / f".x.csv.kalibrot-tmp-{_dead_pid()}-00000000"
    unrelated = tmp_path / ".x.csv.abc123.tmp"  # not ours: no PID to check
    for p in (mine, dead, unrelated):
        p.write_text("partial")
    write_text_atomic(tmp_path / "x.csv", "done")
    assert sorted(os.listdir(tmp_path)) == sorted([mine.name, unrelated.name, "x.csv"])


def _placeholder(path: Path, pid: int) -> None:
    """What a run with process ``pid`` leaves at a path it reserved (its lock is gone)."""
    path.write_bytes(
        f"kalibrot-pin reservation\npid {pid}\ntoken 0123456789abcdef\nA kalibrot-pin run "
        "is writing this path. If no kalibrot-pin run is active, delete this file.\n".encode()
    )


def test_a_placeholder_whose_lock_is_free_is_taken_over_whatever_pid_it_names(tmp_path):
    out = tmp_path / "cal.urdf"
    _placeholder(out, os.getpid())  # a PID that runs (ours): the free lock decides
    with OutputTransaction() as tx:  # no --force: nothing of the killed run is kept
        tx.add_file(out)
        tx.write_text(out, "calibrated")
        tx.commit()
    assert _tree(tmp_path) == {"cal.urdf": b"calibrated"}
    rep = tmp_path / "rep"
    rep.mkdir()
    _placeholder(rep / RESERVATION_MARKER, _dead_pid())
    (rep / "mine.txt").write_text("the user's")  # put in the reserved folder after the kill
    with OutputTransaction(hint="--force") as tx:
        tx.add_directory(rep, label="--report")
        with pytest.raises(OutputError, match=r"--report .*rep exists; pass --force"):
            tx.reserve()
    assert _tree(rep) == {"mine.txt": b"the user's"}  # the stale marker is gone, the file kept


def test_without_hard_links_the_placeholder_is_created_in_place(tmp_path, monkeypatch):
    """A file system without hard links (FAT, some SMB shares): os.link fails with EPERM."""

    def no_links(*a, **k):
        raise OSError(errno.EPERM, os.strerror(errno.EPERM))

    monkeypatch.setattr(os, "link", no_links)
    out = tmp_path / "sim.csv"
    (tmp_path / "old.csv").write_text("previous")
    with OutputTransaction(force=True) as tx:
        tx.add_file(out)
        tx.add_file(tmp_path / "old.csv")
        tx.reserve()
        assert out.read_bytes().startswith(b"kalibrot-pin reservation\npid ")
        with (
            OutputTransaction() as other,
            pytest.raises(
                OutputError,
                match=rf"being written by another kalibrot-pin run \(pid {os.getpid()}\)",
            ),
        ):
            other.add_file(out)
            other.reserve()
        tx.write_text(out, "simulated")
        tx.write_text(tmp_path / "old.csv", "new")
        tx.commit()  # the replaced file is copied aside instead of hard-linked
    assert _tree(tmp_path) == {"sim.csv": b"simulated", "old.csv": b"new"}

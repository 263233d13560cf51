"""Outputs as one transaction: all or none, never over an input, safe against a second run.

Every file and folder the package writes goes through an :class:`OutputTransaction`. A
command plans its outputs (files and directories) before any expensive work; a library
writer (``write_measurements``, ``write_report``, ...) is a transaction of one output, or
joins the caller's transaction (``transaction=``). The transaction

1. **plans**: it refuses an output that is one of the inputs (paths resolved, symlinks
   followed, hard links recognised), two outputs on one path, an output inside a planned
   output directory and an input inside one;
2. **reserves** (:meth:`OutputTransaction.reserve`, before the work): each output's directory
   must exist (or is created, for the library writers) and be writable: its temporary sibling
   ``.NAME.kalibrot-tmp-PID-RANDOM`` is created there. A path that does not exist is created
   exclusively (``O_EXCL``) as a small *placeholder* file, locked while the run lives (a
   directory: created, holding a locked ``.kalibrot-reservation`` file), so that a second run
   writing the same path is refused instead of silently replaced, and a file created at the
   path by another program during the run is noticed at commit. Without ``force`` an
   existing path is refused;
3. **commits**: it checks that every reservation is intact, then renames every temporary
   over its path. A failure anywhere (an exception, Ctrl-C, a full disk, a rename failing
   half way through the commit) undoes what was done: temporaries and reservations are
   removed, replaced files and folders put back;
4. **cleans up after a killed run**: temporaries (and the ``.NAME.kalibrot-old-PID-RANDOM``
   copies of a commit) whose PID no longer runs, and placeholders whose lock is free, are
   removed (or restored) the next time the path is planned.

A directory output (a report) is built in a temporary sibling directory and renamed into
place at commit. With ``force`` an existing directory is replaced only if it was written by
kalibrot-pin (it holds the manifest ``.kalibrot-output.json`` naming its files): those
files are replaced or removed, any other file in it is kept (carried over as a hard link);
the old directory is moved aside and removed only after the rename succeeded. A folder
that kalibrot-pin did not write is never replaced, even with ``force``; an existing empty
folder is used as if it were new.

Leaving the ``with`` block without :meth:`OutputTransaction.commit` rolls everything back.
Limits: a SIGKILL in the microseconds of the final renames can leave some outputs new and
others old; temporaries of a run on another machine sharing the folder (NFS) are recognised
by their PID only on the machine that wrote them.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import secrets
import shutil
import stat
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Literal

from kalibrot_pin.exceptions import OutputError

try:
    import fcntl as _fcntl
except ImportError:  # pragma: no cover - not POSIX: reservations are checked by PID only
    _fcntl = None  # type: ignore[assignment]

logger = logging.getLogger("kalibrot_pin.files")

PathLike = str | os.PathLike[str]


def _file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


FILE_MODE = _file_mode()
"""Permissions of written files (the usual umask ones)."""

RESERVATION_MARKER = ".kalibrot-reservation"
"""Name of the reservation file inside a reserved output directory."""

MANIFEST = ".kalibrot-output.json"
"""Name of the manifest a directory output carries: the files kalibrot-pin wrote there."""

MANIFEST_FORMAT = "kalibrot-pin/output@1"

_HEADER = b"kalibrot-pin reservation\n"
_MAX_PLACEHOLDER = 4096
_NAME_MAX = 180  # of NAME in .NAME.kalibrot-tmp-PID-RANDOM (file names are <= 255 bytes)
_O_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_O_BINARY = getattr(os, "O_BINARY", 0)


def _strerror(err: OSError) -> str:
    return err.strerror or str(err)


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (True when it cannot be known)."""
    if pid == os.getpid():
        return True
    if os.name != "posix" or pid <= 0:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. EPERM: it exists
        return True
    return True


def _stat_id(path: PathLike) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def _resolve(path: Path) -> Path:
    try:
        return path.resolve()
    except (OSError, RuntimeError):  # a symlink loop
        return Path(os.path.abspath(path))


def _temp_name(name: str, kind: str) -> str:
    return f".{name[:_NAME_MAX]}.kalibrot-{kind}-{os.getpid()}-{secrets.token_hex(4)}"


def _temp_pattern(name: str) -> re.Pattern[str]:
    return re.compile(rf"^\.{re.escape(name[:_NAME_MAX])}\.kalibrot-(tmp|old)-(\d+)-[0-9a-f]+$")


def _remove_tree(path: Path) -> None:
    """Remove a file, a symlink or a directory tree; missing is fine."""
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    except FileNotFoundError:
        pass


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        shutil.copy2(src, dst, follow_symlinks=False)


def _carry(src: Path, dst: Path) -> None:
    """Put ``src`` at ``dst`` without touching ``src`` (hard links where possible)."""
    if src.is_symlink():
        os.symlink(os.readlink(src), dst)
    elif src.is_dir():
        shutil.copytree(src, dst, symlinks=True, copy_function=_link_or_copy)
    else:
        _link_or_copy(str(src), str(dst))


def _fsync_path(path: Path) -> None:
    """Fsync every file of ``path`` (a file or a directory tree); best effort."""
    paths = [path]
    if path.is_dir():
        paths = [Path(root) / f for root, _, names in os.walk(path) for f in names]
    for p in paths:
        with contextlib.suppress(OSError):
            fd = os.open(p, os.O_RDONLY | _O_BINARY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)


def _fsync_dir(path: Path) -> None:
    if os.name != "posix":  # pragma: no cover
        return
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def read_manifest(directory: PathLike) -> list[str] | None:
    """The file names a kalibrot-pin directory output holds, from its manifest.

    Returns:
        The names (entries of ``directory``) listed in ``.kalibrot-output.json``, or None
        when the directory has no valid manifest (it was not written by kalibrot-pin).
    """
    try:
        text = (Path(directory) / MANIFEST).read_text(encoding="utf-8")
        data = json.loads(text)
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        return None
    names = data.get("files")
    if not isinstance(names, list) or not all(
        isinstance(n, str) and n and "/" not in n and "\\" not in n and n not in (".", "..")
        for n in names
    ):
        return None
    return list(names)


# --------------------------------------------------------------------------- reservations
@dataclass
class _Probe:
    kind: Literal["other", "live", "stale", "gone"]
    pid: int | None = None
    fd: int | None = None  # "stale": open, locked, ready to be taken over


def _placeholder_text(token: str) -> bytes:
    return _HEADER + (
        f"pid {os.getpid()}\ntoken {token}\n"
        "A kalibrot-pin run is writing this path. If no kalibrot-pin run is active, "
        "delete this file.\n"
    ).encode("ascii")


def _lock(fd: int) -> Literal["locked", "busy", "unsupported"]:
    """Take the exclusive lock of ``fd`` without waiting."""
    if _fcntl is None:  # pragma: no cover - not POSIX
        return "unsupported"
    try:
        _fcntl.flock(fd, _fcntl.LOCK_EX | _fcntl.LOCK_NB)
    except BlockingIOError:
        return "busy"
    except OSError:  # no locks on this file system: the PID decides
        return "unsupported"
    return "locked"


def _probe(path: Path) -> _Probe:
    """Is ``path`` a reservation placeholder, and is its run alive?"""
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):  # a symlink, a folder, a device
            return _Probe("other")
        fd = os.open(path, os.O_RDWR | _O_NOFOLLOW | _O_BINARY)
    except FileNotFoundError:
        return _Probe("gone")
    except OSError:  # a symlink, a directory, no permission: an ordinary existing path
        return _Probe("other")
    try:
        st = os.fstat(fd)
        if st.st_size > _MAX_PLACEHOLDER:
            os.close(fd)
            return _Probe("other")
        head = os.read(fd, _MAX_PLACEHOLDER)
    except OSError:
        os.close(fd)
        return _Probe("other")
    if not head.startswith(_HEADER):
        os.close(fd)
        return _Probe("other")
    m = re.search(rb"^pid (\d+)$", head, re.MULTILINE)
    pid = int(m.group(1)) if m else None
    lock = _lock(fd)
    if lock == "busy" or (lock == "unsupported" and (pid is None or _pid_alive(pid))):
        os.close(fd)
        return _Probe("live", pid)
    return _Probe("stale", pid, fd)


def _take_over(path: Path, probe: _Probe, token: str) -> tuple[int, tuple[int, int], bytes] | None:
    """Make a stale placeholder ours (it is locked by ``probe.fd``); None if it moved."""
    fd = probe.fd
    assert fd is not None
    try:
        st, now = os.fstat(fd), os.lstat(path)
        if (st.st_dev, st.st_ino) != (now.st_dev, now.st_ino):
            os.close(fd)
            return None
        text = _placeholder_text(token)
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, text)
    except OSError:
        os.close(fd)
        return None
    logger.info("took over the reservation of %s left by process %s", path, probe.pid)
    return fd, (st.st_dev, st.st_ino), text


def _create_placeholder(path: Path, token: str) -> tuple[int, tuple[int, int], bytes]:
    """Create ``path`` exclusively as a locked placeholder (raises FileExistsError).

    The placeholder is written and locked under a temporary name, then hard-linked to
    ``path`` (which fails if ``path`` exists): another run never sees ``path`` empty or
    half-written (it took a placeholder being written for a user's file). Where hard links
    are not supported, ``path`` is created directly (that short window remains there).
    """
    text = _placeholder_text(token)
    tmp = path.with_name(_temp_name(path.name, "tmp"))
    fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL | _O_BINARY, 0o666)
    try:
        _lock(fd)  # a new file: nobody else holds it yet
        os.write(fd, text)
        try:
            os.link(tmp, path, follow_symlinks=False)
        except FileExistsError:
            raise
        except OSError:  # no hard links here: create the path itself
            os.close(fd)
            fd = -1
            return _create_in_place(path, text)
        st = os.fstat(fd)
    except BaseException:
        if fd >= 0:
            os.close(fd)
        raise
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    return fd, (st.st_dev, st.st_ino), text


def _create_in_place(path: Path, text: bytes) -> tuple[int, tuple[int, int], bytes]:
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | _O_BINARY, 0o666)
    try:
        _lock(fd)
        os.write(fd, text)
        st = os.fstat(fd)
    except BaseException:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(path)
        raise
    return fd, (st.st_dev, st.st_ino), text


def _placeholder_intact(path: Path, ident: tuple[int, int], text: bytes) -> bool:
    try:
        st = os.lstat(path)
        if (st.st_dev, st.st_ino) != ident or st.st_size != len(text):
            return False
        with open(path, "rb") as f:
            return f.read(len(text) + 1) == text
    except OSError:
        return False


# --------------------------------------------------------------------------- the transaction
@dataclass(eq=False)
class _Output:
    """One planned output and what the transaction did for it."""

    path: Path  # as given (messages)
    abspath: Path  # absolute, symlinks not followed (where it is written)
    resolved: Path  # symlinks followed (comparisons)
    kind: Literal["file", "dir"]
    label: str
    force: bool
    parents: bool
    reserved: bool = False  # we hold a placeholder (file) or a reservation marker (dir)
    lock_fd: int | None = None
    ident: tuple[int, int] | None = None  # of the placeholder / marker
    text: bytes = b""
    created_dir: bool = False  # dir output: the directory at the path was made by us
    replacing: bool = False  # an existing path is replaced (force)
    tmp: Path | None = None
    written: bool = False
    created_parents: list[Path] = field(default_factory=list)
    # commit
    backup: Path | None = None  # the old file (hard link) or directory (moved aside)
    applied: bool = False

    @property
    def marker(self) -> Path:
        return self.abspath / RESERVATION_MARKER


class OutputTransaction:
    """The outputs of one command (or one library writer), written all or none.

    Use as a context manager: plan the outputs (:meth:`add_file`, :meth:`add_directory`),
    :meth:`reserve` them before the expensive work, write each to its temporary
    (:meth:`write_text`, :meth:`write_bytes`, or :meth:`temporary` for a path to write to
    yourself), then :meth:`commit`. Leaving the block without a commit, or with an
    exception (KeyboardInterrupt included), removes the temporaries and the reservations
    and leaves every existing file as it was.

    Example::

        with OutputTransaction(inputs=[data_csv], hint="--force") as tx:
            tx.add_file(out, label="--out", force=force)
            tx.add_directory(report, label="--report", force=force)
            tx.reserve()  # refused here, before the work, if an output cannot be written
            ...
            tx.write_text(out, text)
            write_report(report, result, transaction=tx)
            tx.commit()

    Args:
        inputs: Input files (and folders) of the command: no output may be one of them, and
            no output directory may contain one.
        force: Default of ``force`` for the outputs planned later.
        hint: How the user asks for ``force`` in error messages (``"--force"`` in the
            command line).
    """

    def __init__(
        self, *, inputs: Iterable[PathLike | None] = (), force: bool = False, hint: str = ""
    ) -> None:
        self.force = force
        self.hint = hint or "force=True"
        self._inputs: list[tuple[Path, Path, tuple[int, int] | None]] = []
        self._outputs: list[_Output] = []
        self._state: Literal["open", "committed", "aborted"] = "open"
        self.add_inputs(inputs)

    # ------------------------------------------------------------------ planning
    @property
    def outputs(self) -> list[Path]:
        """The planned output paths, in planning order (as given)."""
        return [o.path for o in self._outputs]

    def add_inputs(self, inputs: Iterable[PathLike | None]) -> None:
        """Declare input files or folders (checked against every output, planned or later).

        Raises:
            OutputError: A planned output is one of them or contains one.
        """
        for p in inputs:
            if p is None:
                continue
            path = Path(p)
            entry = (path, _resolve(path), _stat_id(path))
            if any(entry[1] == r for _, r, _ in self._inputs):
                continue
            self._inputs.append(entry)
            for o in self._outputs:
                self._check_input(o, entry)

    def add_file(
        self,
        path: PathLike | None,
        *,
        label: str = "output file",
        force: bool | None = None,
        parents: bool = False,
    ) -> Path | None:
        """Plan a file output.

        Args:
            path: The file (None: nothing planned, for optional outputs).
            label: Its name in messages (e.g. the option ``"--out"``).
            force: Replace an existing file (default: the transaction's ``force``).
            parents: Create its missing parent folders (removed again on failure); without
                it a missing folder is an error.

        Returns:
            ``path`` as a Path (None for None).

        Raises:
            OutputError: ``path`` is an input, another planned output, or inside a planned
                output directory.
        """
        return self._add(path, "file", label, force, parents)

    def add_directory(
        self,
        path: PathLike | None,
        *,
        label: str = "output directory",
        force: bool | None = None,
        parents: bool = False,
    ) -> Path | None:
        """Plan a directory output (built in a temporary sibling, renamed at commit).

        Without ``force`` the path must not exist or be an empty folder. With ``force`` an
        existing folder is replaced only if kalibrot-pin wrote it (its manifest): the files
        it lists are replaced or removed, every other file is kept.

        Args and Returns: as :meth:`add_file`.

        Raises:
            OutputError: as :meth:`add_file`, or the directory contains an input.
        """
        return self._add(path, "dir", label, force, parents)

    def ensure_file(
        self,
        path: PathLike,
        *,
        label: str = "output file",
        force: bool = False,
        parents: bool = False,
    ) -> Path:
        """The planned file output ``path``, planned now (as :meth:`add_file`) if it is not.

        A library writer joining a caller's transaction calls this: the caller's planning
        (label, ``force``) wins; a path planned here is replaced if ``force`` or the
        transaction's ``force`` says so.

        Raises:
            OutputError: as :meth:`add_file`, or ``path`` was written already in this
                transaction.
        """
        return self._ensure(path, "file", label, force, parents)

    def ensure_directory(
        self,
        path: PathLike,
        *,
        label: str = "output directory",
        force: bool = False,
        parents: bool = False,
    ) -> Path:
        """The planned directory output ``path``, planned now if it is not.

        See :meth:`ensure_file`.
        """
        return self._ensure(path, "dir", label, force, parents)

    def _ensure(self, path: PathLike, kind: str, label: str, force: bool, parents: bool) -> Path:
        o = self._find(path)
        if o is None:
            added = self._add(path, kind, label, force or self.force, parents)  # type: ignore[arg-type]
            assert added is not None
            return added
        if o.kind != kind:
            what = "a file" if o.kind == "file" else "a directory"
            raise OutputError(f"{o.label} {o.path} is planned as {what}")
        if o.written:
            raise OutputError(
                f"{o.label} {o.path} is written twice in one run; give different output paths"
            )
        return o.path

    def _find(self, path: PathLike) -> _Output | None:
        resolved = _resolve(Path(path))
        for o in self._outputs:
            if o.resolved == resolved:
                return o
        return None

    def _add(
        self,
        path: PathLike | None,
        kind: Literal["file", "dir"],
        label: str,
        force: bool | None,
        parents: bool,
    ) -> Path | None:
        if path is None:
            return None
        if self._state != "open":
            raise OutputError(f"{label} {path}: the output transaction is already {self._state}")
        p = Path(path)
        if p.name in ("", ".", ".."):
            p = Path(os.path.abspath(p))
        o = _Output(
            path=p,
            abspath=Path(os.path.abspath(p)),
            resolved=_resolve(p),
            kind=kind,
            label=label,
            force=self.force if force is None else force,
            parents=parents,
        )
        for entry in self._inputs:
            self._check_input(o, entry)
        ident = _stat_id(o.abspath)
        for other in self._outputs:
            if other.resolved == o.resolved or (
                ident is not None and ident == _stat_id(other.abspath)
            ):
                raise OutputError(
                    f"{other.label} {other.path} and {o.label} {o.path} are the same path; "
                    "give different output paths"
                )
            for inner, outer in ((o, other), (other, o)):
                if outer.kind == "dir" and inner.resolved.is_relative_to(outer.resolved):
                    raise OutputError(
                        f"{inner.label} {inner.path} is inside {outer.label} {outer.path}; "
                        "give an output path outside that folder"
                    )
        self._outputs.append(o)
        return p

    def _check_input(self, o: _Output, entry: tuple[Path, Path, tuple[int, int] | None]) -> None:
        path, resolved, ident = entry
        if resolved == o.resolved or (ident is not None and ident == _stat_id(o.abspath)):
            raise OutputError(
                f"{o.label} {o.path} is also an input file; choose another output path"
            )
        if o.kind == "dir" and resolved.is_relative_to(o.resolved):
            raise OutputError(
                f"{o.label} {o.path} contains the input file {path}; choose another folder"
            )

    # ------------------------------------------------------------------ reservation
    def reserve(self) -> None:
        """Check and reserve every planned output not reserved yet (call before the work).

        Raises:
            OutputError: An output exists (without ``force``), is being written by another
                run, is of the wrong kind, or its folder is missing or not writable. What
                this call reserved is released again.
        """
        self._require_open()
        todo = [o for o in self._outputs if o.tmp is None]
        try:
            for o in todo:
                self._reserve(o)
        except BaseException:
            for o in reversed(todo):
                self._release(o)
            raise

    def _reserve(self, o: _Output) -> None:
        parent = o.abspath.parent
        self._check_parent(o, parent)
        _remove_stale(parent, o.abspath.name)
        tmp = parent / _temp_name(o.abspath.name, "tmp")
        try:
            if o.kind == "file":
                os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _O_BINARY, 0o666))
            else:
                os.mkdir(tmp)
        except OSError as err:
            raise OutputError(f"{o.label} {o.path}: cannot be written ({_strerror(err)})") from err
        o.tmp = tmp
        if o.kind == "file":
            self._reserve_file(o)
        else:
            self._reserve_dir(o)

    def _check_parent(self, o: _Output, parent: Path) -> None:
        if parent.is_dir():
            return
        if parent.exists() or parent.is_symlink():
            raise OutputError(f"{o.label} {o.path}: {parent} is not a directory")
        if not o.parents:
            raise OutputError(f"{o.label} {o.path}: directory {parent} does not exist")
        missing = []
        p = parent
        while not p.exists() and not p.is_symlink() and p != p.parent:
            missing.append(p)
            p = p.parent
        if not p.is_dir():
            raise OutputError(f"{o.label} {o.path}: {p} is not a directory")
        for d in reversed(missing):
            try:
                os.mkdir(d)
            except FileExistsError:
                if not d.is_dir():
                    raise OutputError(f"{o.label} {o.path}: {d} is not a directory") from None
                continue
            except OSError as err:
                raise OutputError(
                    f"{o.label} {o.path}: cannot create the directory {d} ({_strerror(err)})"
                ) from err
            o.created_parents.append(d)

    def _busy(self, o: _Output, pid: int | None) -> OutputError:
        who = f" (pid {pid})" if pid is not None else ""
        return OutputError(
            f"{o.label} {o.path} is being written by another kalibrot-pin run{who}; "
            "wait for it to end or choose another path"
        )

    def _exists(self, o: _Output) -> OutputError:
        return OutputError(f"{o.label} {o.path} exists; pass {self.hint} to replace it")

    def _reserve_file(self, o: _Output) -> None:
        token = secrets.token_hex(8)
        for _ in range(5):
            if o.abspath.is_dir() and not o.abspath.is_symlink():
                raise OutputError(f"{o.label} {o.path} is a directory; give a file name")
            try:
                o.lock_fd, o.ident, o.text = _create_placeholder(o.abspath, token)
                o.reserved = True
                return
            except FileExistsError:
                pass
            except OSError as err:
                raise OutputError(
                    f"{o.label} {o.path}: cannot be written ({_strerror(err)})"
                ) from err
            probe = _probe(o.abspath)
            if probe.kind == "gone":
                continue
            if probe.kind == "live":
                raise self._busy(o, probe.pid)
            if probe.kind == "stale":
                taken = _take_over(o.abspath, probe, token)
                if taken is None:
                    continue
                o.lock_fd, o.ident, o.text = taken
                o.reserved = True
                return
            if o.abspath.is_dir() and not o.abspath.is_symlink():
                continue  # raised above
            if not o.force:
                raise self._exists(o)
            try:
                mode = os.lstat(o.abspath).st_mode
            except FileNotFoundError:
                continue
            if not (stat.S_ISREG(mode) or stat.S_ISLNK(mode)):
                raise OutputError(
                    f"{o.label} {o.path} is not a regular file (a device, a pipe or a "
                    "socket); give a file name"
                )
            o.replacing = True
            return
        raise self._busy(o, None)

    def _reserve_dir(self, o: _Output) -> None:
        token = secrets.token_hex(8)
        path = o.abspath
        for _ in range(5):
            if path.is_symlink():
                raise OutputError(
                    f"{o.label} {o.path} is a symbolic link; give the folder it points to"
                )
            if not path.exists():
                try:
                    os.mkdir(path)
                except FileExistsError:
                    continue
                except OSError as err:
                    raise OutputError(
                        f"{o.label} {o.path}: cannot be written ({_strerror(err)})"
                    ) from err
                o.created_dir = True
            if not path.is_dir():
                raise OutputError(f"{o.label} {o.path} is an existing file; give a folder")
            try:
                entries = set(os.listdir(path))
            except OSError as err:
                raise OutputError(f"{o.label} {o.path}: cannot be read ({_strerror(err)})") from err
            if RESERVATION_MARKER in entries:
                probe = _probe(o.marker)
                if probe.kind == "live":
                    raise self._busy(o, probe.pid)
                if probe.kind == "stale":
                    taken = _take_over(o.marker, probe, token)
                    if taken is None:
                        continue
                    if entries == {RESERVATION_MARKER}:  # the empty folder of a killed run
                        o.lock_fd, o.ident, o.text = taken
                        o.reserved = True
                        return
                    with contextlib.suppress(OSError):
                        os.unlink(o.marker)
                    os.close(taken[0])
                    continue
                if probe.kind == "gone":
                    continue
            if not entries:
                try:
                    o.lock_fd, o.ident, o.text = _create_placeholder(o.marker, token)
                except FileExistsError:
                    continue
                except OSError as err:
                    raise OutputError(
                        f"{o.label} {o.path}: cannot be written ({_strerror(err)})"
                    ) from err
                o.reserved = True
                return
            if not o.force:
                raise self._exists(o)
            if read_manifest(path) is None:
                raise self._not_ours(o)
            o.replacing = True
            return
        raise self._busy(o, None)

    def _not_ours(self, o: _Output) -> OutputError:
        return OutputError(
            f"{o.label} {o.path} holds files that kalibrot-pin did not write (no {MANIFEST}); "
            f"refusing to replace them, even with {self.hint}: choose a new or empty folder"
        )

    # ------------------------------------------------------------------ writing
    def describe(self, path: PathLike) -> str:
        """The planned output ``path`` as messages name it (``"--report out/rep"``)."""
        o = self._find(path)
        return f"output {path}" if o is None else f"{o.label} {o.path}"

    def _planned(self, path: PathLike) -> _Output:
        o = self._find(path)
        if o is None:
            raise OutputError(f"{path}: not a planned output of this transaction")
        return o

    def temporary(self, path: PathLike) -> Path:
        """The temporary file (or directory) to write the planned output ``path`` to.

        Reserves the output first if needed; the output counts as written.
        """
        self._require_open()
        o = self._planned(path)
        if o.tmp is None:
            self.reserve()
        assert o.tmp is not None
        o.written = True
        return o.tmp

    def write_bytes(self, path: PathLike, data: bytes) -> Path:
        """Write ``data`` to the temporary of the planned file ``path``; returns ``path``.

        Raises:
            OutputError: The write failed (e.g. a full disk), naming the path.
        """
        o = self._planned(path)
        if o.kind != "file":
            raise OutputError(f"{o.label} {o.path} is planned as a directory")
        tmp = self.temporary(path)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_TRUNC | _O_BINARY)
            try:
                f = os.fdopen(fd, "wb")
            except BaseException:
                os.close(fd)
                raise
            with f:
                f.write(data)
        except OSError as err:
            if isinstance(err, OutputError):
                raise
            raise OutputError(f"{o.label} {o.path}: cannot be written ({_strerror(err)})") from err
        return o.path

    def write_text(self, path: PathLike, text: str) -> Path:
        """Write UTF-8 ``text`` to the planned file ``path`` (see :meth:`write_bytes`)."""
        return self.write_bytes(path, text.encode("utf-8"))

    # ------------------------------------------------------------------ commit
    def commit(self) -> list[Path]:
        """Put every written output in place, all or none.

        Outputs planned but not written are released (nothing is written at their path).

        Returns:
            The paths written, in planning order.

        Raises:
            OutputError: A reservation was broken during the run (a file created or changed
                at the path by another program), a directory to replace is not a
                kalibrot-pin output any more, or a rename failed; nothing is changed then.
        """
        self._require_open()
        todo = [o for o in self._outputs if o.written]
        current: _Output | None = None
        try:
            for o in self._outputs:
                if not o.written:
                    self._release(o)
            for step in (self._verify, self._prepare, self._apply):
                for o in todo:
                    current = o
                    step(o)
        except BaseException as err:
            problems = self._undo(todo)
            self.abort()
            if problems:
                logger.error("could not restore %s", "; ".join(problems))
            if isinstance(err, OSError) and not isinstance(err, OutputError):
                where = f"{current.label} {current.path}" if current is not None else "output"
                raise OutputError(f"{where}: cannot be written ({_strerror(err)})") from err
            raise
        self._state = "committed"
        for o in todo:
            self._finish(o)
        for parent in {o.abspath.parent for o in todo}:
            _fsync_dir(parent)
        return [o.path for o in todo]

    def _verify(self, o: _Output) -> None:
        assert o.tmp is not None
        if o.kind == "file":
            if o.reserved and not _placeholder_intact(o.abspath, o.ident or (0, 0), o.text):
                raise self._changed(o)
            if o.abspath.is_dir() and not o.abspath.is_symlink():
                raise OutputError(f"{o.label} {o.path} is a directory; give a file name")
            return
        if o.reserved:
            try:
                entries = set(os.listdir(o.abspath))
            except OSError:
                entries = set()
            if entries != {RESERVATION_MARKER} or not _placeholder_intact(
                o.marker, o.ident or (0, 0), o.text
            ):
                raise self._changed(o)
        elif o.replacing and o.abspath.exists() and read_manifest(o.abspath) is None:
            raise self._not_ours(o)

    def _changed(self, o: _Output) -> OutputError:
        return OutputError(
            f"{o.label} {o.path} was created or changed by another program during the run; "
            f"nothing was written (run again with {self.hint} to replace it, or choose "
            "another path)"
        )

    def _prepare(self, o: _Output) -> None:
        """Make the temporary final: on disk, and for a directory its manifest.

        A directory replacing an earlier output gets the user's own files of that folder
        (those its manifest does not list), as hard links.
        """
        assert o.tmp is not None
        if o.kind == "dir":
            names = sorted(n for n in os.listdir(o.tmp) if n != MANIFEST)
            manifest = {"format": MANIFEST_FORMAT, "files": names}
            (o.tmp / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
            if o.replacing and o.abspath.is_dir():
                owned = set(read_manifest(o.abspath) or ()) | {MANIFEST, RESERVATION_MARKER}
                for name in sorted(set(os.listdir(o.abspath)) - owned):
                    if name in names:
                        raise OutputError(
                            f"{o.label} {o.path}: {o.abspath / name} was not written by "
                            "kalibrot-pin; move it away or choose another folder"
                        )
                    _carry(o.abspath / name, o.tmp / name)
        _fsync_path(o.tmp)

    def _apply(self, o: _Output) -> None:
        assert o.tmp is not None
        parent, name = o.abspath.parent, o.abspath.name
        if o.kind == "file":
            if o.replacing and os.path.lexists(o.abspath):
                backup = parent / _temp_name(name, "old")
                try:
                    os.link(o.abspath, backup, follow_symlinks=False)
                except OSError:
                    shutil.copy2(o.abspath, backup, follow_symlinks=False)
                o.backup = backup
            try:
                os.replace(o.tmp, o.abspath)
            except BaseException:
                if o.backup is not None:  # the old file is still in place
                    with contextlib.suppress(OSError):
                        os.unlink(o.backup)
                    o.backup = None
                raise
        else:
            if o.reserved:
                os.unlink(o.marker)
                o.reserved = False
                os.rename(o.tmp, o.abspath)  # over the empty reserved folder
            else:
                if os.path.lexists(o.abspath):
                    old = parent / _temp_name(name, "old")
                    os.rename(o.abspath, old)
                    o.backup = old
                try:
                    os.rename(o.tmp, o.abspath)
                except BaseException:
                    if o.backup is not None:
                        os.rename(o.backup, o.abspath)
                        o.backup = None
                    raise
        o.tmp = None
        o.applied = True

    def _undo(self, todo: Sequence[_Output]) -> list[str]:
        """Put back what the commit changed (in reverse); returns what could not be."""
        problems = []
        for o in reversed(todo):
            if not o.applied:
                continue
            try:
                if o.kind == "file":
                    if o.backup is not None:
                        os.replace(o.backup, o.abspath)
                        o.backup = None
                    else:
                        os.unlink(o.abspath)
                else:
                    aside = o.abspath.parent / _temp_name(o.abspath.name, "tmp")
                    os.rename(o.abspath, aside)
                    if o.backup is not None:
                        os.rename(o.backup, o.abspath)
                        o.backup = None
                    elif not o.created_dir:
                        os.mkdir(o.abspath)  # the empty folder that was there
                    _remove_tree(aside)
                o.applied = False
            except OSError as err:
                problems.append(f"{o.path} ({_strerror(err)})")
        return problems

    def _finish(self, o: _Output) -> None:
        if o.backup is not None:
            try:
                _remove_tree(o.backup)
            except OSError as err:
                logger.warning("could not remove %s: %s", o.backup, _strerror(err))
            o.backup = None
        if o.lock_fd is not None:
            with contextlib.suppress(OSError):
                os.close(o.lock_fd)
            o.lock_fd = None

    # ------------------------------------------------------------------ abort
    def abort(self) -> None:
        """Remove every temporary and reservation; existing files stay as they were."""
        if self._state != "open":
            return
        self._state = "aborted"
        for o in reversed(self._outputs):
            self._release(o)

    def _release(self, o: _Output) -> None:
        """Undo the reservation of one output (its temporary, placeholder, folders)."""
        if o.tmp is not None:
            with contextlib.suppress(OSError):
                _remove_tree(o.tmp)
            o.tmp = None
        if o.reserved:
            target = o.abspath if o.kind == "file" else o.marker
            if _placeholder_intact(target, o.ident or (0, 0), o.text):
                with contextlib.suppress(OSError):
                    os.unlink(target)
            o.reserved = False
        if o.kind == "dir" and o.created_dir:
            with contextlib.suppress(OSError):
                os.rmdir(o.abspath)  # only if still empty
            o.created_dir = False
        if o.lock_fd is not None:
            with contextlib.suppress(OSError):
                os.close(o.lock_fd)
            o.lock_fd = None
        for d in reversed(o.created_parents):
            with contextlib.suppress(OSError):
                os.rmdir(d)
        o.created_parents = []
        o.written = False

    def _require_open(self) -> None:
        if self._state != "open":
            raise OutputError(f"the output transaction is already {self._state}")

    def __enter__(self) -> OutputTransaction:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.abort()  # nothing if committed


def _remove_stale(parent: Path, name: str) -> None:
    """Remove the temporaries of ``parent / name`` left by runs that no longer exist.

    A ``.NAME.kalibrot-old-...`` left by a run killed between the two renames of a
    directory commit is put back when ``NAME`` is missing.
    """
    pattern = _temp_pattern(name)
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return
    target = parent / name
    for entry in entries:
        m = pattern.match(entry.name)
        if m is None or _pid_alive(int(m.group(2))):
            continue
        path = Path(entry.path)
        try:
            if m.group(1) == "old" and not os.path.lexists(target):
                os.rename(path, target)
                logger.warning("restored %s from %s (left by a killed run)", target, path)
            else:
                _remove_tree(path)
                logger.info("removed %s (left by a killed run)", path)
        except OSError as err:
            logger.warning("could not remove %s: %s", path, _strerror(err))


@contextlib.contextmanager
def joined(transaction: OutputTransaction | None) -> Iterator[OutputTransaction]:
    """``transaction``, or a new one committed at the end of the block (library writers).

    A writer called with the caller's transaction writes into it (the caller commits); a
    writer called alone is a transaction of its own: all or nothing, committed here.
    """
    if transaction is not None:
        yield transaction
        return
    with OutputTransaction() as tx:
        yield tx
        tx.commit()


# --------------------------------------------------------------------------- one-file helpers
def check_output(
    path: PathLike,
    *,
    force: bool = False,
    inputs: Sequence[PathLike] = (),
) -> Path:
    """Refuse an output path that is an input, a directory, or exists without ``force``.

    A quick check without reservation; :class:`OutputTransaction` is what writers use.

    Returns:
        The path.

    Raises:
        OutputError: with the path and what to do.
    """
    out = Path(path)
    resolved = _resolve(out)
    ident = _stat_id(out)
    for inp in inputs:
        if resolved == _resolve(Path(inp)) or (ident is not None and ident == _stat_id(inp)):
            raise OutputError(
                f"output file {out} is also an input file; choose another output path"
            )
    if out.is_dir():
        raise OutputError(f"output file {out} is a directory; give a file name")
    if out.exists() and not force:
        raise OutputError(f"output file {out} exists; pass force=True to replace it")
    return out


@contextlib.contextmanager
def atomic_output(
    path: PathLike,
    *,
    force: bool = False,
    inputs: Sequence[PathLike] = (),
) -> Iterator[tuple[int, Path]]:
    """Context manager: yields ``(fd, temporary path)``; on success the file replaces ``path``.

    A transaction of one file (see :class:`OutputTransaction`); the parent directory is
    created when missing. The caller writes through the open file descriptor
    (``os.fdopen``) or, after closing it, to the temporary path.

    Raises:
        OutputError: ``path`` is not a valid output or cannot be written.
    """
    with OutputTransaction(inputs=inputs, force=force) as tx:
        tx.add_file(path, parents=True)
        tmp = tx.temporary(path)
        fd = os.open(tmp, os.O_WRONLY | os.O_TRUNC | _O_BINARY)
        try:
            yield fd, tmp
        except BaseException:
            with contextlib.suppress(OSError):
                os.close(fd)
            raise
        tx.commit()


def write_bytes_atomic(
    path: PathLike,
    data: bytes,
    *,
    force: bool = False,
    inputs: Sequence[PathLike] = (),
    transaction: OutputTransaction | None = None,
) -> Path:
    """Write ``data`` to ``path`` as a transaction (temporary sibling, then rename).

    Args:
        path: Output file (its directory is created when missing).
        data: Content.
        force: Replace an existing file (otherwise :class:`OutputError`).
        inputs: Input files of the command: ``path`` must be none of them.
        transaction: Write within this :class:`OutputTransaction` (committed by its owner)
            instead of committing now.

    Returns:
        The path written.
    """
    with joined(transaction) as tx:
        tx.add_inputs(inputs)
        tx.ensure_file(path, force=force, parents=True)
        tx.write_bytes(path, data)
    return Path(path)


def write_text_atomic(
    path: PathLike,
    text: str,
    *,
    force: bool = False,
    inputs: Sequence[PathLike] = (),
    transaction: OutputTransaction | None = None,
) -> Path:
    """Write UTF-8 ``text`` atomically (see :func:`write_bytes_atomic`)."""
    return write_bytes_atomic(
        path, text.encode("utf-8"), force=force, inputs=inputs, transaction=transaction
    )


__all__ = [
    "FILE_MODE",
    "MANIFEST",
    "RESERVATION_MARKER",
    "OutputTransaction",
    "atomic_output",
    "check_output",
    "joined",
    "read_manifest",
    "write_bytes_atomic",
    "write_text_atomic",
]

"""Outputs as one transaction: all or none, never over an input, safe against a second run.

Every file and folder the package writes goes through an :class:`OutputTransaction`; a
library writer (``write_measurements``, ``write_report``, ...) is a transaction of one
output, or joins the caller's (``transaction=``). The protocol, and what each step rests on:

1. **Plan**: refuse an output that is an input (paths resolved, symlinks followed, hard
   links recognised by device and inode), two outputs on one path, and an output or an
   input inside a planned output directory.
2. **Reserve** (:meth:`OutputTransaction.reserve`, before the work). The folder must exist
   (the library writers create it, and remove it on failure) and take the output's
   temporary sibling ``.NAME.kalibrot-tmp-PID-RANDOM`` (``O_EXCL``). A new path is claimed
   with a *placeholder* (``kalibrot-pin reservation``, the PID, a token), written and
   ``flock``-ed under a temporary name and hard-linked to the path: ``os.link`` never
   replaces a path, so of two runs exactly one gets it, and none sees it half-written
   (without hard links it is created in place, ``O_EXCL``). A directory output is created
   (or an empty folder used) holding the placeholder ``.kalibrot-reservation``. The lock
   lives as long as the run: a second run finding it held is refused, naming the PID; one
   finding it free (the run was killed) takes the placeholder over. Without ``force`` an
   existing path is refused.
3. **Write**: only to the temporaries.
4. **Commit** (:meth:`OutputTransaction.commit`): every placeholder must still be ours
   (same inode and content): what another program created or changed at a path during the
   run is never replaced, the commit is refused. Each temporary is synced and renamed over
   its path (``os.replace``: the path is old or new, never partial); a file it replaces is
   first hard-linked to ``.NAME.kalibrot-old-PID-RANDOM``, a directory moved there. Any
   failure (an exception, Ctrl-C, a full disk, a rename failing half way) puts every path
   back from those and removes temporaries and placeholders: all outputs or none.
5. **After a killed run**, when the path is next reserved: its temporaries and ``old``
   copies (whose PID no longer runs) are removed, or a directory's copy put back if its
   path is missing, and its placeholders (lock free) taken over.

A directory output is built in its temporary directory, which gets the manifest
``.kalibrot-output.json`` naming its files. With ``force`` an existing directory is
replaced only if it holds that manifest: the files listed are replaced or removed, any
other file is carried over (hard link). A folder without it is never replaced.

Leaving the ``with`` block without :meth:`OutputTransaction.commit` rolls everything back.
Limits: a SIGKILL in the microseconds of the final renames can leave some outputs new and
others old; without ``flock`` a placeholder is judged by its PID, and a run on another
machine sharing the folder (NFS) by its PID only on the machine that wrote it.
"""

from __future__ import annotations

import contextlib
import itertools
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
from typing import ClassVar, Literal, TypeGuard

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
    if pid == os.getpid() or os.name != "posix" or pid <= 0:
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


def _fsync(paths: Iterable[Path]) -> None:
    """Flush each file (or directory entry list) to disk; best effort."""
    for p in paths:
        with contextlib.suppress(OSError):
            fd = os.open(p, os.O_RDONLY | _O_BINARY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)


def _files_of(path: Path) -> list[Path]:
    if not path.is_dir():
        return [path]
    return [Path(root) / f for root, _, names in os.walk(path) for f in names]


def _valid_names(names: object) -> TypeGuard[list[str]]:
    return isinstance(names, list) and all(
        isinstance(n, str) and n and "/" not in n and "\\" not in n and n not in (".", "..")
        for n in names
    )


def read_manifest(directory: PathLike) -> list[str] | None:
    """The file names a kalibrot-pin directory output holds, from its manifest.

    Returns:
        The names (entries of ``directory``) listed in ``.kalibrot-output.json``, or None
        when the directory has no valid manifest (it was not written by kalibrot-pin).
    """
    try:
        data = json.loads((Path(directory) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        return None
    names = data.get("files")
    return list(names) if _valid_names(names) else None


# --------------------------------------------------------------------------- placeholders
class _Busy(Exception):
    """A live run holds the placeholder (``args[0]``: the PID it names, or None)."""


@dataclass(eq=False)
class _Placeholder:
    """A placeholder this run holds: ``fd`` open and locked while the run lives."""

    path: Path
    fd: int
    text: bytes
    ident: tuple[int, int] = field(init=False)

    def __post_init__(self) -> None:
        st = os.fstat(self.fd)
        self.ident = (st.st_dev, st.st_ino)

    def intact(self) -> bool:
        """Whether the path still is this placeholder (same inode, same content)."""
        try:
            st = os.lstat(self.path)
            if (st.st_dev, st.st_ino) != self.ident or st.st_size != len(self.text):
                return False
            with open(self.path, "rb") as f:
                return f.read(len(self.text) + 1) == self.text
        except OSError:
            return False

    def close(self) -> None:
        """Give up the lock (the file stays)."""
        if self.fd >= 0:
            with contextlib.suppress(OSError):
                os.close(self.fd)
            self.fd = -1

    def remove(self) -> None:
        """Remove the placeholder if it still is ours, and give up the lock."""
        if self.intact():
            with contextlib.suppress(OSError):
                os.unlink(self.path)
        self.close()


def _placeholder_text() -> bytes:
    return _HEADER + (
        f"pid {os.getpid()}\ntoken {secrets.token_hex(8)}\n"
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


def _new_locked_file(path: Path, text: bytes) -> int:
    """Create ``path`` exclusively (FileExistsError), locked, holding ``text``."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | _O_BINARY, 0o666)
    try:
        _lock(fd)  # a new file: nobody else holds it yet
        os.write(fd, text)
    except BaseException:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(path)
        raise
    return fd


def _create_placeholder(path: Path, text: bytes) -> _Placeholder:
    """Create ``path`` as a locked placeholder; FileExistsError if it exists.

    Written and locked under a temporary name, then hard-linked to ``path``: another run
    never sees ``path`` empty or half-written (it would take it for a user's file). Where
    there are no hard links ``path`` is created in place (that short window remains there).
    """
    tmp = path.with_name(_temp_name(path.name, "tmp"))
    fd = _new_locked_file(tmp, text)
    try:
        os.link(tmp, path, follow_symlinks=False)  # never over an existing path
    except OSError as err:
        os.close(fd)
        if isinstance(err, FileExistsError):
            raise
        fd = _new_locked_file(path, text)  # no hard links here: the path itself
    except BaseException:
        os.close(fd)
        raise
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    return _Placeholder(path, fd, text)


def _open_placeholder(path: Path) -> tuple[int, int | None] | None:
    """``(fd, pid)`` of the placeholder at ``path``; None when ``path`` is something else.

    Raises:
        FileNotFoundError: Nothing is at ``path``.
    """
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):  # a symlink, a folder, a device
            return None
        fd = os.open(path, os.O_RDWR | _O_NOFOLLOW | _O_BINARY)
    except FileNotFoundError:
        raise
    except OSError:  # a symlink, a directory, no permission: an ordinary existing path
        return None
    try:
        small = os.fstat(fd).st_size <= _MAX_PLACEHOLDER
        head = os.read(fd, _MAX_PLACEHOLDER) if small else b""
    except OSError:
        head = b""
    if not head.startswith(_HEADER):
        os.close(fd)
        return None
    m = re.search(rb"^pid (\d+)$", head, re.MULTILINE)
    return fd, int(m.group(1)) if m else None


def _take_over(path: Path, fd: int, pid: int | None, text: bytes) -> _Placeholder | None:
    """Make the placeholder open as ``fd`` ours if its run is gone; None if it moved.

    Raises:
        _Busy: Its run is alive (the lock is held, or without locks, its PID runs).
    """
    lock = _lock(fd)
    if lock == "busy" or (lock == "unsupported" and (pid is None or _pid_alive(pid))):
        os.close(fd)
        raise _Busy(pid)
    try:
        st, now = os.fstat(fd), os.lstat(path)
        moved = (st.st_dev, st.st_ino) != (now.st_dev, now.st_ino)
        if not moved:
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, text)
    except OSError:
        moved = True
    if moved:
        os.close(fd)
        return None
    logger.info("took over the reservation of %s left by process %s", path, pid)
    return _Placeholder(path, fd, text)


def _claim(path: Path) -> _Placeholder | None:
    """Reserve ``path``: a new placeholder, or the placeholder of a killed run taken over.

    Returns:
        The placeholder, or None when ``path`` is an ordinary existing file or folder.

    Raises:
        _Busy: A live run holds ``path`` (or it kept changing).
        OSError: The placeholder cannot be created.
    """
    text = _placeholder_text()
    for _ in range(5):
        try:
            return _create_placeholder(path, text)
        except FileExistsError:
            pass
        try:
            found = _open_placeholder(path)
        except FileNotFoundError:
            continue
        if found is None:
            return None
        taken = _take_over(path, *found, text)
        if taken is not None:
            return taken
    raise _Busy(None)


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


# --------------------------------------------------------------------------- one output
@dataclass(eq=False)
class _Output:
    """One planned output and what the transaction did for it (a file or a directory)."""

    kind: ClassVar[Literal["file", "dir"]]
    path: Path  # as given (messages)
    abspath: Path  # absolute, symlinks not followed (where it is written)
    resolved: Path  # symlinks followed (comparisons)
    label: str
    force: bool
    parents: bool
    hint: str  # how the user asks for force, in messages
    placeholder: _Placeholder | None = None  # at the path (file) or inside it (directory)
    created_dir: bool = False  # directory output: the folder at the path was made by us
    replacing: bool = False  # an existing path is replaced (force)
    tmp: Path | None = None
    written: bool = False
    created_parents: list[Path] = field(default_factory=list)
    backup: Path | None = None  # commit: the old file (hard link) or directory (moved aside)
    applied: bool = False

    @property
    def name(self) -> str:
        return f"{self.label} {self.path}"

    def cannot(self, err: OSError, what: str = "written") -> OutputError:
        return OutputError(f"{self.name}: cannot be {what} ({_strerror(err)})")

    def busy(self, pid: int | None) -> OutputError:
        who = f" (pid {pid})" if pid is not None else ""
        return OutputError(
            f"{self.name} is being written by another kalibrot-pin run{who}; "
            "wait for it to end or choose another path"
        )

    def exists(self) -> OutputError:
        return OutputError(f"{self.name} exists; pass {self.hint} to replace it")

    def changed(self) -> OutputError:
        return OutputError(
            f"{self.name} was created or changed by another program during the run; "
            f"nothing was written (run again with {self.hint} to replace it, or choose "
            "another path)"
        )

    def check_input(self, entry: tuple[Path, Path, tuple[int, int] | None]) -> None:
        path, resolved, ident = entry
        if resolved == self.resolved or (ident is not None and ident == _stat_id(self.abspath)):
            raise OutputError(f"{self.name} is also an input file; choose another output path")
        if self.kind == "dir" and resolved.is_relative_to(self.resolved):
            raise OutputError(f"{self.name} contains the input file {path}; choose another folder")

    def check_apart(self, other: _Output) -> None:
        """Refuse two outputs on one path, or one inside the other (a directory)."""
        ident = _stat_id(self.abspath)
        if other.resolved == self.resolved or (
            ident is not None and ident == _stat_id(other.abspath)
        ):
            raise OutputError(
                f"{other.name} and {self.name} are the same path; give different output paths"
            )
        for inner, outer in ((self, other), (other, self)):
            if outer.kind == "dir" and inner.resolved.is_relative_to(outer.resolved):
                raise OutputError(
                    f"{inner.name} is inside {outer.name}; give an output path outside that folder"
                )

    # ---------------------------------------------------------------- reservation
    def reserve(self) -> None:
        """Check the folder, clean up after killed runs, make the temporary, claim the path."""
        self._make_parents()
        _remove_stale(self.abspath.parent, self.abspath.name)
        tmp = self.abspath.parent / _temp_name(self.abspath.name, "tmp")
        try:
            if self.kind == "file":
                os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _O_BINARY, 0o666))
            else:
                os.mkdir(tmp)
            self.tmp = tmp
            self._claim_path()
        except _Busy as busy:
            raise self.busy(busy.args[0]) from None
        except OutputError:
            raise
        except OSError as err:
            raise self.cannot(err) from err

    def _make_parents(self) -> None:
        parent = self.abspath.parent
        if parent.is_dir():
            return
        if os.path.lexists(parent):
            raise OutputError(f"{self.name}: {parent} is not a directory")
        if not self.parents:
            raise OutputError(f"{self.name}: directory {parent} does not exist")
        missing = list(itertools.takewhile(lambda p: not os.path.lexists(p), parent.parents))
        top = (missing[-1] if missing else parent).parent
        if not top.is_dir():
            raise OutputError(f"{self.name}: {top} is not a directory")
        for d in [*reversed(missing), parent]:
            self._mkdir_parent(d)

    def _mkdir_parent(self, d: Path) -> None:
        try:
            os.mkdir(d)
        except FileExistsError:
            if not d.is_dir():
                raise OutputError(f"{self.name}: {d} is not a directory") from None
            return
        except OSError as err:
            raise OutputError(
                f"{self.name}: cannot create the directory {d} ({_strerror(err)})"
            ) from err
        self.created_parents.append(d)

    def _claim_path(self) -> None:
        raise NotImplementedError

    # ---------------------------------------------------------------- commit
    def verify(self) -> None:
        """Refuse the commit if the path changed under us since it was reserved."""

    def prepare(self) -> None:
        """Make the temporary final (for a directory, its manifest), on disk."""
        assert self.tmp is not None
        _fsync(_files_of(self.tmp))

    def apply(self) -> None:
        """Rename the temporary over the path (keeping what it replaces for an undo)."""
        raise NotImplementedError

    def undo(self) -> None:
        """Put back what :meth:`apply` replaced."""
        raise NotImplementedError

    def release(self) -> None:
        """Remove the temporary, the placeholder and the folders the reservation made."""
        if self.tmp is not None:
            with contextlib.suppress(OSError):
                _remove_tree(self.tmp)
            self.tmp = None
        if self.placeholder is not None:
            self.placeholder.remove()
            self.placeholder = None
        if self.created_dir:
            with contextlib.suppress(OSError):
                os.rmdir(self.abspath)  # only if still empty
            self.created_dir = False
        for d in reversed(self.created_parents):
            with contextlib.suppress(OSError):
                os.rmdir(d)
        self.created_parents = []
        self.written = False


class _File(_Output):
    kind = "file"

    def _claim_path(self) -> None:
        for _ in range(5):
            self.placeholder = _claim(self.abspath)
            if self.placeholder is not None:
                return
            try:
                mode = os.lstat(self.abspath).st_mode
            except FileNotFoundError:
                continue
            if stat.S_ISDIR(mode):
                raise OutputError(f"{self.name} is a directory; give a file name")
            if not self.force:
                raise self.exists()
            if not (stat.S_ISREG(mode) or stat.S_ISLNK(mode)):
                raise OutputError(
                    f"{self.name} is not a regular file (a device, a pipe or a socket); "
                    "give a file name"
                )
            self.replacing = True
            return
        raise self.busy(None)

    def verify(self) -> None:
        if self.placeholder is not None and not self.placeholder.intact():
            raise self.changed()
        if self.abspath.is_dir() and not self.abspath.is_symlink():
            raise OutputError(f"{self.name} is a directory; give a file name")

    def apply(self) -> None:
        assert self.tmp is not None
        if self.replacing and os.path.lexists(self.abspath):
            backup = self.abspath.with_name(_temp_name(self.abspath.name, "old"))
            _link_or_copy(str(self.abspath), str(backup))
            self.backup = backup
        try:
            os.replace(self.tmp, self.abspath)
        except BaseException:
            if self.backup is not None:  # the old file is still in place
                with contextlib.suppress(OSError):
                    os.unlink(self.backup)
                self.backup = None
            raise
        self.tmp = None
        self.applied = True

    def undo(self) -> None:
        if self.backup is not None:
            os.replace(self.backup, self.abspath)
            self.backup = None
        else:
            os.unlink(self.abspath)
        self.applied = False


class _Directory(_Output):
    kind = "dir"

    @property
    def marker(self) -> Path:
        return self.abspath / RESERVATION_MARKER

    def not_ours(self) -> OutputError:
        return OutputError(
            f"{self.name} holds files that kalibrot-pin did not write (no {MANIFEST}); "
            f"refusing to replace them, even with {self.hint}: choose a new or empty folder"
        )

    def _claim_path(self) -> None:
        entries = self._entries()
        if RESERVATION_MARKER in entries or not entries:
            self.placeholder = _claim(self.marker)
            if self.placeholder is not None and entries <= {RESERVATION_MARKER}:
                return  # a new or empty folder (or the empty folder of a killed run)
            if self.placeholder is not None:  # a killed run's, in a folder that holds files
                self.placeholder.remove()
                self.placeholder = None
        if not self.force:
            raise self.exists()
        if read_manifest(self.abspath) is None:
            raise self.not_ours()
        self.replacing = True

    def _entries(self) -> set[str]:
        """The names in the folder at the path (made if missing)."""
        path = self.abspath
        if path.is_symlink():
            raise OutputError(f"{self.name} is a symbolic link; give the folder it points to")
        if not path.exists():
            with contextlib.suppress(FileExistsError):  # made meanwhile: listed below
                os.mkdir(path)
                self.created_dir = True
        if not path.is_dir():
            raise OutputError(f"{self.name} is an existing file; give a folder")
        try:
            return set(os.listdir(path))
        except OSError as err:
            raise self.cannot(err, "read") from err

    def verify(self) -> None:
        if self.placeholder is not None:
            try:
                entries = set(os.listdir(self.abspath))
            except OSError:
                entries = set()
            if entries != {RESERVATION_MARKER} or not self.placeholder.intact():
                raise self.changed()
        elif self.replacing and self.abspath.exists() and read_manifest(self.abspath) is None:
            raise self.not_ours()

    def prepare(self) -> None:
        """Write the manifest; carry over the user's files of the folder it replaces."""
        assert self.tmp is not None
        names = sorted(n for n in os.listdir(self.tmp) if n != MANIFEST)
        manifest = json.dumps({"format": MANIFEST_FORMAT, "files": names}, indent=1) + "\n"
        (self.tmp / MANIFEST).write_text(manifest, encoding="utf-8")
        if self.replacing and self.abspath.is_dir():
            owned = set(read_manifest(self.abspath) or ()) | {MANIFEST, RESERVATION_MARKER}
            for name in sorted(set(os.listdir(self.abspath)) - owned):
                if name in names:
                    raise OutputError(
                        f"{self.name}: {self.abspath / name} was not written by kalibrot-pin; "
                        "move it away or choose another folder"
                    )
                _carry(self.abspath / name, self.tmp / name)
        super().prepare()

    def apply(self) -> None:
        assert self.tmp is not None
        if self.placeholder is not None:  # rename over the empty reserved folder
            os.unlink(self.marker)
        elif os.path.lexists(self.abspath):
            backup = self.abspath.with_name(_temp_name(self.abspath.name, "old"))
            os.rename(self.abspath, backup)
            self.backup = backup
        try:
            os.rename(self.tmp, self.abspath)
        except BaseException:
            if self.backup is not None:
                os.rename(self.backup, self.abspath)
                self.backup = None
            raise
        self.tmp = None
        self.applied = True

    def undo(self) -> None:
        aside = self.abspath.with_name(_temp_name(self.abspath.name, "tmp"))
        os.rename(self.abspath, aside)
        if self.backup is not None:
            os.rename(self.backup, self.abspath)
            self.backup = None
        elif not self.created_dir:
            os.mkdir(self.abspath)  # the empty folder that was there
        _remove_tree(aside)
        self.applied = False


# --------------------------------------------------------------------------- the transaction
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
                o.check_input(entry)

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
        return self._add(path, _File, label, force, parents)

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
        return self._add(path, _Directory, label, force, parents)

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
        return self._ensure(path, _File, label, force, parents)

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
        return self._ensure(path, _Directory, label, force, parents)

    def _ensure(
        self, path: PathLike, cls: type[_Output], label: str, force: bool, parents: bool
    ) -> Path:
        o = self._find(path)
        if o is None:
            added = self._add(path, cls, label, force or self.force, parents)
            assert added is not None
            return added
        if o.kind != cls.kind:
            what = "a file" if o.kind == "file" else "a directory"
            raise OutputError(f"{o.name} is planned as {what}")
        if o.written:
            raise OutputError(f"{o.name} is written twice in one run; give different output paths")
        return o.path

    def _find(self, path: PathLike) -> _Output | None:
        resolved = _resolve(Path(path))
        return next((o for o in self._outputs if o.resolved == resolved), None)

    def _add(
        self,
        path: PathLike | None,
        cls: type[_Output],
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
        o = cls(
            path=p,
            abspath=Path(os.path.abspath(p)),
            resolved=_resolve(p),
            label=label,
            force=self.force if force is None else force,
            parents=parents,
            hint=self.hint,
        )
        for entry in self._inputs:
            o.check_input(entry)
        for other in self._outputs:
            o.check_apart(other)
        self._outputs.append(o)
        return p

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
                o.reserve()
        except BaseException:
            for o in reversed(todo):
                o.release()
            raise

    # ------------------------------------------------------------------ writing
    def describe(self, path: PathLike) -> str:
        """The planned output ``path`` as messages name it (``"--report out/rep"``)."""
        o = self._find(path)
        return f"output {path}" if o is None else o.name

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
            raise OutputError(f"{o.name} is planned as a directory")
        tmp = self.temporary(path)
        try:
            with os.fdopen(os.open(tmp, os.O_WRONLY | os.O_TRUNC | _O_BINARY), "wb") as f:
                f.write(data)
        except OSError as err:
            raise o.cannot(err) from err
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
        try:
            for o in self._outputs:
                if not o.written:
                    o.release()
            for step in ("verify", "prepare", "apply"):
                for o in todo:
                    _step(o, step)
        except BaseException:
            self._roll_back(todo)
            raise
        self._state = "committed"
        for o in todo:
            self._finish(o)
        return [o.path for o in todo]

    def _roll_back(self, todo: Sequence[_Output]) -> None:
        """Put back what the commit changed (in reverse), then abort."""
        problems = []
        for o in reversed(todo):
            if o.applied:
                try:
                    o.undo()
                except OSError as err:
                    problems.append(f"{o.path} ({_strerror(err)})")
        if problems:
            logger.error("could not restore %s", "; ".join(problems))
        self.abort()

    def _finish(self, o: _Output) -> None:
        """After the commit: remove what an undo would have needed, give up the lock."""
        if o.backup is not None:
            try:
                _remove_tree(o.backup)
            except OSError as err:
                logger.warning("could not remove %s: %s", o.backup, _strerror(err))
            o.backup = None
        if o.placeholder is not None:
            o.placeholder.close()
        _fsync([o.abspath.parent])  # the renames, on disk

    # ------------------------------------------------------------------ abort
    def abort(self) -> None:
        """Remove every temporary and reservation; existing files stay as they were."""
        if self._state != "open":
            return
        self._state = "aborted"
        for o in reversed(self._outputs):
            o.release()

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


def _step(o: _Output, step: str) -> None:
    """One step of the commit of ``o``; a file-system error names the output."""
    try:
        getattr(o, step)()
    except OutputError:
        raise
    except OSError as err:
        raise o.cannot(err) from err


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
    with OutputTransaction(inputs=inputs) as tx:  # "output file OUT is also an input file"
        tx.add_file(out)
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

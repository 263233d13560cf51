"""Private file helpers: atomic writes that never replace an input by accident.

Every output of the package goes through here: the content is written to a temporary file
in the destination directory, which is renamed over the destination only once complete, so a
failure (a full disk, an exception, Ctrl-C) never leaves a half-written file and never
damages the previous one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from kalibrot_pin.exceptions import OutputError


def _file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


FILE_MODE = _file_mode()
"""Permissions of written files (``mkstemp`` makes 0600 files; use the usual umask ones)."""


def check_output(
    path: str | os.PathLike[str],
    *,
    force: bool = False,
    inputs: Sequence[str | os.PathLike[str]] = (),
) -> Path:
    """Refuse an output path that is an input, a directory, or exists without ``force``.

    Returns:
        The path.

    Raises:
        OutputError: with the path and what to do.
    """
    out = Path(path)
    resolved = out.resolve()
    for inp in inputs:
        if resolved == Path(inp).resolve():
            raise OutputError(f"output {out} is also an input file; choose another output path")
    if out.is_dir():
        raise OutputError(f"output path {out} is a directory; expected a file name")
    if out.exists() and not force:
        raise OutputError(f"output file {out} exists; pass force=True (--force) to replace it")
    return out


@contextlib.contextmanager
def atomic_output(
    path: str | os.PathLike[str],
    *,
    force: bool = False,
    inputs: Sequence[str | os.PathLike[str]] = (),
) -> Iterator[tuple[int, Path]]:
    """Context manager: yields ``(fd, temporary path)``; on success the file replaces ``path``.

    The parent directory is created when missing. The caller writes through the open file
    descriptor (``os.fdopen``) or, after closing it, to the temporary path.

    Raises:
        OutputError: ``path`` is not a valid output (see :func:`check_output`) or cannot be
            written.
    """
    out = check_output(path, force=force, inputs=inputs)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    except OSError as err:
        raise OutputError(f"{out}: cannot be written ({err.strerror or err})") from err
    tmp = Path(name)
    try:
        yield fd, tmp
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, out)
    except BaseException as err:
        with contextlib.suppress(OSError):
            os.close(fd)
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(err, OSError) and not isinstance(err, OutputError):
            raise OutputError(f"{out}: cannot be written ({err.strerror or err})") from err
        raise


def write_bytes_atomic(
    path: str | os.PathLike[str],
    data: bytes,
    *,
    force: bool = False,
    inputs: Sequence[str | os.PathLike[str]] = (),
) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same directory + rename).

    Args:
        path: Output file (its directory is created when missing).
        data: Content.
        force: Replace an existing file (otherwise :class:`OutputError`).
        inputs: Input files of the command: ``path`` must be none of them.

    Returns:
        The path written.
    """
    with atomic_output(path, force=force, inputs=inputs) as (fd, _tmp), os.fdopen(fd, "wb") as f:
        f.write(data)
    return Path(path)


def write_text_atomic(
    path: str | os.PathLike[str],
    text: str,
    *,
    force: bool = False,
    inputs: Sequence[str | os.PathLike[str]] = (),
) -> Path:
    """Write UTF-8 ``text`` atomically (see :func:`write_bytes_atomic`)."""
    return write_bytes_atomic(path, text.encode("utf-8"), force=force, inputs=inputs)


__all__ = ["FILE_MODE", "atomic_output", "check_output", "write_bytes_atomic", "write_text_atomic"]

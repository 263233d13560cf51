"""Private file helpers: atomic writes that never replace an input by accident."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from kalibrot_pin.exceptions import OutputError


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes, *, force: bool = False) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same directory + rename.

    Args:
        path: Output file.
        data: Content.
        force: Replace an existing file (otherwise :class:`OutputError`).

    Returns:
        The path written.
    """
    out = Path(path)
    if out.is_dir():
        raise OutputError(f"output path {out} is a directory")
    if out.exists() and not force:
        raise OutputError(f"output file {out} exists; pass force=True (--force) to replace it")
    directory = out.resolve().parent
    if not directory.is_dir():
        raise OutputError(f"output directory {directory} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return out


def write_text_atomic(path: str | os.PathLike[str], text: str, *, force: bool = False) -> Path:
    """Write UTF-8 ``text`` atomically (see :func:`write_bytes_atomic`)."""
    return write_bytes_atomic(path, text.encode("utf-8"), force=force)

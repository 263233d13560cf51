"""The one strict JSON reader of the package: every JSON file goes through :func:`read_json`.

Python's :func:`json.loads` accepts what a hand-edited or hostile file may hold and turns it
into a silent wrong value or a traceback. This reader refuses, with one line naming the file
(and the line and column where it can):

* a key given twice in one object (``{"d": 0.3, "d": 5.0}`` would silently be 5.0);
* nesting deeper than :data:`JSON_MAX_DEPTH` (checked on the text before parsing, so that no
  ``RecursionError`` can arise);
* integer literals of more than :data:`JSON_MAX_INT_DIGITS` digits (Python refuses 4,300 digits
  with a traceback, and ``float()`` of a long one overflows);
* ``NaN``, ``Infinity``, ``-Infinity`` and number literals too large for a float
  (``1e999``): every number is finite;
* bytes that are not UTF-8 (a UTF-8 byte order mark is accepted), and an empty file.

The dataset description (``dataset.json``), the DH model file and ``RESULT.json`` (in
``kalibrot-pin evaluate``) are read with it; what the values mean is checked by their readers.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from kalibrot_pin.exceptions import DatasetError, KalibrotError

JSON_MAX_DEPTH = 64
"""Deepest accepted nesting of arrays and objects (the package's formats use at most 5)."""

JSON_MAX_INT_DIGITS = 25
"""Longest accepted integer literal, in digits (a JavaScript writer spells 1e21 in 22)."""

# a JSON string (escapes included), unrolled so that a long string is one linear scan
_STRING_RE = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.S)


class _Refused(ValueError):
    """Raised inside the parser's hooks; turned into the caller's error class."""

    def __init__(self, message: str, literal: str | None = None) -> None:
        super().__init__(message)
        self.literal = literal


def _mask_strings(text: str) -> str:
    """``text`` with the content of every JSON string blanked (same length, same lines)."""
    return _STRING_RE.sub(lambda m: '"' + " " * (len(m.group(0)) - 2) + '"', text)


def _line_col(text: str, pos: int) -> str:
    line = text.count("\n", 0, pos) + 1
    return f"line {line}, column {pos - (text.rfind(chr(10), 0, pos) + 1) + 1}"


def _check_depth(text: str, masked: str, source: str, error: type[KalibrotError]) -> None:
    """Refuse nesting deeper than :data:`JSON_MAX_DEPTH`, naming where it gets too deep."""
    if masked.count("[") + masked.count("{") <= JSON_MAX_DEPTH:
        return
    raw = masked.encode("utf-8", "surrogatepass")
    codes = np.frombuffer(raw, dtype=np.uint8)
    where = np.flatnonzero(np.isin(codes, np.frombuffer(b"[]{}", dtype=np.uint8)))
    step = np.where((codes[where] == ord("[")) | (codes[where] == ord("{")), 1, -1)
    too_deep = np.flatnonzero(np.cumsum(step) > JSON_MAX_DEPTH)
    if too_deep.size:
        pos = len(raw[: int(where[too_deep[0]])].decode("utf-8", "surrogatepass"))
        at = _line_col(text, pos)
        raise error(
            f"{source}: JSON nested more than {JSON_MAX_DEPTH} levels deep at {at}; "
            "expected the documented structure"
        )


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            shown = key if len(key) <= 60 else key[:57] + "..."
            raise _Refused(f"duplicate key {shown!r} in one JSON object; expected each key once")
        out[key] = value
    return out


def _int(literal: str) -> int:
    digits = len(literal.lstrip("-"))
    if digits > JSON_MAX_INT_DIGITS:
        raise _Refused(
            f"integer literal {literal[:20]}... has {digits} digits; expected at most "
            f"{JSON_MAX_INT_DIGITS}",
            literal,
        )
    return int(literal)


def _float(literal: str) -> float:
    value = float(literal)
    if not math.isfinite(value):
        shown = literal if len(literal) <= 30 else literal[:27] + "..."
        raise _Refused(
            f"number {shown} is too large for a float; expected a finite number", literal
        )
    return value


def _constant(name: str) -> float:
    raise _Refused(f"{name} is not valid JSON; expected a finite number", name)


def loads_json(text: str, source: str, *, error: type[KalibrotError] = DatasetError) -> Any:
    """Parse JSON text strictly (see the module docstring for what is refused).

    Args:
        text: The JSON text.
        source: Names the text in messages (a file name, or ``"--result r.json"``).
        error: The :class:`~kalibrot_pin.exceptions.KalibrotError` subclass raised.

    Returns:
        The parsed value (objects as ``dict``, arrays as ``list``, numbers as ``int`` or
        finite ``float``).

    Raises:
        KalibrotError: ``error``, one line naming ``source`` (and the line and column of
            invalid JSON, of a NaN and of a too deep nesting).
    """
    if not isinstance(text, str):
        raise error(f"{source}: expected JSON text, got {type(text).__name__}")
    if text.startswith("\ufeff"):
        text = text[1:]
    if not text.strip():
        raise error(f"{source}: the file is empty; expected a JSON document")
    masked = _mask_strings(text)
    _check_depth(text, masked, source, error)
    try:
        return json.loads(
            text,
            object_pairs_hook=_pairs,
            parse_int=_int,
            parse_float=_float,
            parse_constant=_constant,
        )
    except json.JSONDecodeError as err:
        raise error(
            f"{source}: invalid JSON at line {err.lineno}, column {err.colno}: {err.msg}"
        ) from None
    except _Refused as err:
        where = ""
        if err.literal is not None:
            pos = masked.find(err.literal)
            if pos >= 0:
                where = f" at {_line_col(text, pos)}"
        raise error(f"{source}: invalid JSON{where}: {err}") from None
    except RecursionError:  # pragma: no cover - the depth check comes first
        raise error(
            f"{source}: JSON nested too deeply; expected the documented structure"
        ) from None


def read_json(
    path: str | os.PathLike[str], what: str = "", *, error: type[KalibrotError] = DatasetError
) -> Any:
    """Read a JSON file strictly (UTF-8, a byte order mark accepted); see :func:`loads_json`.

    Args:
        path: The file.
        what: Named before the path in every message (e.g. ``"--result"``); empty: the
            path alone.
        error: The :class:`~kalibrot_pin.exceptions.KalibrotError` subclass raised.

    Returns:
        The parsed value.

    Raises:
        KalibrotError: ``error``: file not found or unreadable, not UTF-8 (naming the line
            and column), or anything :func:`loads_json` refuses.
    """
    p = Path(path)
    source = f"{what} {p}" if what else str(p)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise error(f"{source}: file not found") from None
    except IsADirectoryError:
        raise error(f"{source}: is a directory, expected a JSON file") from None
    except OSError as err:
        raise error(f"{source}: cannot be read ({err.strerror or err})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw.count(b"\n", 0, err.start) + 1
        col = err.start - (raw.rfind(b"\n", 0, err.start) + 1) + 1
        raise error(
            f"{source}, line {line}, column {col}: byte 0x{raw[err.start]:02x} is not valid "
            "UTF-8; expected a UTF-8 JSON text file"
        ) from None
    return loads_json(text, source, error=error)


__all__ = ["JSON_MAX_DEPTH", "JSON_MAX_INT_DIGITS", "loads_json", "read_json"]

"""Measurement CSV text to a validated numeric table: decoding, header, rows, values.

The first pass: bytes to UTF-8 text, the header row's column names, the numeric body
(``numpy.loadtxt``, with a row-by-row fallback that names the first bad row and column)
and the finite / magnitude checks. What the columns mean is decided in ``_columns``.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import DatasetError, DataWarning

FloatArray = NDArray[np.float64]

HUGE_VALUE = 1e6
"""Largest accepted magnitude of any value in a measurement file (1e6 m or rad)."""

_NUMBER_RE = re.compile(
    r"^\s*[-+]?(\d+\.?\d*([eE][-+]?\d+)?|\.\d+([eE][-+]?\d+)?|nan|inf)\s*$", re.I
)
# a value cell: plain ASCII decimal notation (what numpy.loadtxt reads), or nan / inf, which
# are refused afterwards as "not finite"; Python's float() also takes "1_0.5" and
# full-width or other Unicode digits, which are not numbers here
_VALUE_RE = re.compile(
    r"[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|nan|inf(?:inity)?)", re.I
)


def _decode(data: bytes, source: str) -> str:
    """UTF-8 text of a file's bytes (BOM dropped); errors name the line and byte."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        col = err.start - (data.rfind(b"\n", 0, err.start) + 1) + 1
        raise DatasetError(
            f"{source}, row {line}: byte 0x{data[err.start]:02x} at character {col} is not "
            "valid UTF-8; expected a UTF-8 (or ASCII) text file"
        ) from None
    return text[1:] if text.startswith("\ufeff") else text


LABEL_COLUMNS: tuple[str, ...] = ("point", "plane", "sensor")
"""Text columns of a measurement CSV: the row's fixed point, plane or sensor (may be empty)."""
CONTACT_COLUMNS: tuple[str, ...] = ("point", "plane")
"""Label columns whose rows hold no measured values (their measurement cells may be empty)."""


@dataclass(frozen=True)
class _Table:
    """A validated table: header names, values (M, C), file line numbers (M,), labels.

    ``header`` and ``values`` hold the numeric columns; ``labels`` the text columns of
    :data:`LABEL_COLUMNS` (column -> M labels, ``""`` where empty). Cells of a contact row
    (a row with a ``point`` or ``plane`` label) may be empty: they are NaN in ``values``.
    """

    header: tuple[str, ...]
    values: FloatArray
    rows: NDArray[np.int64]
    source: str
    labels: dict[str, tuple[str, ...]] | None = None


def _is_skipped(line: str) -> bool:
    s = line.strip()
    return not s or s.startswith("#")


def _looks_like_number(cell: str) -> bool:
    if _NUMBER_RE.match(cell):
        return True
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _parse_header(line: str, line_no: int, source: str) -> tuple[str, ...]:
    cells = [c.strip() for c in line.split(",")]
    cells = [c[1:-1].strip() if len(c) >= 2 and c[0] == c[-1] == '"' else c for c in cells]
    if len(cells) == 1 and (";" in cells[0] or "\t" in cells[0]):
        sep = "';'" if ";" in cells[0] else "a tab"
        raise DatasetError(
            f"{source}, row {line_no}: the header is one column separated by {sep}; "
            "expected comma-separated values"
        )
    for j, c in enumerate(cells):
        if not c:
            raise DatasetError(
                f"{source}, row {line_no}, column {j + 1}: empty column name in the header; "
                "expected a name for every column"
            )
        if _looks_like_number(c):
            raise DatasetError(
                f"{source}, row {line_no}, column {j + 1}: header cell {c!r} is a number; "
                "expected a header row of column names (e.g. q1,q2,x,y,z) before the data"
            )
        if any(ch in c for ch in "\"'\x00") or not c.isprintable():
            raise DatasetError(
                f"{source}, row {line_no}, column {j + 1}: column name {c!r} has quotes or "
                "control characters; expected a plain name"
            )
    seen: dict[str, int] = {}
    for j, c in enumerate(cells):
        if c in seen:
            raise DatasetError(
                f"{source}, row {line_no}: column name {c!r} appears twice (columns "
                f"{seen[c] + 1} and {j + 1}); expected unique names"
            )
        seen[c] = j
    return tuple(cells)


def _drop_trailing_empty_columns(lines: list[str], source: str, stacklevel: int) -> list[str]:
    """Drop empty columns at the end of every line (a trailing comma), with a warning.

    Only when the header's last cells are empty AND every data row's cells in those columns
    are empty; otherwise the lines are returned unchanged (an empty column name is then an
    error of :func:`_parse_header`).
    """
    header = next((ln for ln in lines if not _is_skipped(ln)), None)
    if header is None:
        return lines
    cells = header.split(",")
    k = 0
    while k < len(cells) - 1 and cells[-1 - k].strip() in ("", '""'):
        k += 1
    if k == 0 or not any(c.strip() for c in cells[:-k]):
        return lines
    keep = [i for i, ln in enumerate(lines) if not _is_skipped(ln)]  # only now: every line
    out = list(lines)
    for i in keep:
        parts = lines[i].rsplit(",", k)
        if len(parts) != k + 1 or any(c.strip() for c in parts[1:]):
            return lines
        out[i] = parts[0]
    warnings.warn(
        f"{source}: the header and every row end with {k} empty column(s) (a trailing comma "
        "on every line); ignored",
        DataWarning,
        stacklevel=stacklevel,
    )
    return out


def _scan_rows(
    lines: Sequence[str], line_nos: Sequence[int], header: tuple[str, ...], source: str
) -> FloatArray:
    """Slow row-by-row parse that names the first bad row and column (fallback path)."""
    ncol = len(header)
    out = np.empty((len(lines), ncol))
    for r, (line, ln) in enumerate(zip(lines, line_nos, strict=True)):
        cells = line.split(",")
        if len(cells) != ncol:
            hint = ""
            if len(cells) == 1 and (";" in line or "\t" in line):
                hint = "; expected comma-separated values"
            raise DatasetError(
                f"{source}, row {ln}: {len(cells)} field(s) but the header has {ncol} columns{hint}"
            )
        for j, cell in enumerate(cells):
            if not cell.strip():
                raise DatasetError(
                    f"{source}, row {ln}, column {header[j]!r}: empty cell; expected a number"
                )
            value = cell.strip()
            if not _VALUE_RE.fullmatch(value):
                raise DatasetError(
                    f"{source}, row {ln}, column {header[j]!r}: expected a number, got "
                    f"{value[:40]!r} (plain ASCII decimal notation, e.g. -0.25 or 1.5e-3)"
                )
            out[r, j] = float(value)
    return out


def _parse_table(text: str, source: str, stacklevel: int = 4) -> _Table:
    """Header + numeric body of a comma-separated text, fully validated.

    Empty columns at the end of every line (a trailing comma) are dropped with a
    :class:`~kalibrot_pin.exceptions.DataWarning` (``stacklevel`` points it at the caller).
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    if not text or text.isspace():
        raise DatasetError(f"{source}: the file is empty; expected a header row and data rows")
    if "\r" in text:
        text = text.replace("\r\n", "\n")
        if "\r" in text:
            line = text.count("\n", 0, text.index("\r")) + 1
            raise DatasetError(
                f"{source}, row {line}: carriage return without line feed (old Mac line "
                "endings?); expected LF or CRLF line endings"
            )
    lines = text.split("\n")
    while lines and not lines[-1].strip():
        lines.pop()
    lines = _drop_trailing_empty_columns(lines, source, stacklevel + 1)
    quick = "\n#" not in text and "\n\n" not in text and not re.match(r"\s*#", text)
    values: FloatArray | None = None
    hint: int | None = None
    n_body = -1
    for attempt in ("quick", "filtered") if quick else ("filtered",):
        if attempt == "quick":
            h = next(i for i, ln in enumerate(lines) if not _is_skipped(ln))
            body = lines[h + 1 :]
            rows = np.arange(h + 2, h + 2 + len(body), dtype=np.int64)
        else:
            keep = [i for i, ln in enumerate(lines) if not _is_skipped(ln)]
            if not keep:
                raise DatasetError(f"{source}: no header row (only comments or blank lines)")
            h = keep[0]
            body = [lines[i] for i in keep[1:]]
            rows = np.asarray(keep[1:], dtype=np.int64) + 1
            if len(body) == n_body:  # nothing was filtered: parsing again would fail again
                break
        header = _parse_header(lines[h], h + 1, source)
        if not body:
            raise DatasetError(f"{source}: the header has no data rows below it")
        n_body = len(body)
        if any(c in LABEL_COLUMNS for c in header):
            return _labelled_table(header, body, rows, source)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                parsed = np.loadtxt(body, delimiter=",", comments=None, ndmin=2, dtype=float)
            if parsed.shape == (len(body), len(header)):
                values = parsed
                break
        except (ValueError, TypeError, UserWarning, OverflowError) as err:
            m = re.search(r"at row (\d+)", str(err))
            hint = int(m.group(1)) if m else None
    if values is None:
        if hint is not None:  # look near the row numpy complained about first
            lo, hi = max(0, hint - 2), min(len(body), hint + 2)
            _scan_rows(body[lo:hi], rows[lo:hi].tolist(), header, source)
        values = _scan_rows(body, rows.tolist(), header, source)
    finite = np.isfinite(values)
    if not finite.all():
        r, j = np.argwhere(~finite)[0]
        raise DatasetError(
            f"{source}, row {rows[r]}, column {header[j]!r}: value {values[r, j]} is not "
            "finite; expected a finite number"
        )
    huge = np.abs(values) > HUGE_VALUE
    if huge.any():
        r, j = np.argwhere(huge)[0]
        raise DatasetError(
            f"{source}, row {rows[r]}, column {header[j]!r}: value {values[r, j]:.6g} is too "
            f"large (|value| > {HUGE_VALUE:g}); expected metres and radians (check the unit)"
        )
    return _Table(header, values, rows, source)


def _labelled_table(
    header: tuple[str, ...], body: list[str], rows: NDArray[np.int64], source: str
) -> _Table:
    """A table with text label columns: labels split off, empty cells of contact rows NaN."""
    lab_idx = [j for j, c in enumerate(header) if c in LABEL_COLUMNS]
    num_idx = [j for j in range(len(header)) if j not in lab_idx]
    contact = [j for j in lab_idx if header[j] in CONTACT_COLUMNS]
    ncol = len(header)
    labels: dict[str, list[str]] = {header[j]: [] for j in lab_idx}
    values = np.empty((len(body), len(num_idx)))
    absent = np.zeros_like(values, dtype=bool)
    for r, (line, ln) in enumerate(zip(body, rows.tolist(), strict=True)):
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != ncol:
            raise DatasetError(
                f"{source}, row {ln}: {len(cells)} field(s) but the header has {ncol} columns"
            )
        for j in lab_idx:
            text = cells[j]
            if '"' in text or "'" in text:
                raise DatasetError(
                    f"{source}, row {ln}, column {header[j]!r}: quotes in a label; expected "
                    "plain text (letters, digits, _ - . /)"
                )
            labels[header[j]].append(text)
        is_contact = any(cells[j] for j in contact)
        for k, j in enumerate(num_idx):
            cell = cells[j]
            if not cell:
                if is_contact:
                    values[r, k] = np.nan
                    absent[r, k] = True
                    continue
                raise DatasetError(
                    f"{source}, row {ln}, column {header[j]!r}: empty cell; expected a number"
                )
            if not _VALUE_RE.fullmatch(cell):
                raise DatasetError(
                    f"{source}, row {ln}, column {header[j]!r}: expected a number, got "
                    f"{cell[:40]!r} (plain ASCII decimal notation, e.g. -0.25 or 1.5e-3)"
                )
            values[r, k] = float(cell)
    numeric = tuple(header[j] for j in num_idx)
    finite = np.isfinite(values) | absent
    if not finite.all():
        r, k = np.argwhere(~finite)[0]
        raise DatasetError(
            f"{source}, row {rows[r]}, column {numeric[k]!r}: value {values[r, k]} is not "
            "finite; expected a finite number"
        )
    huge = np.abs(np.where(absent, 0.0, values)) > HUGE_VALUE
    if huge.any():
        r, k = np.argwhere(huge)[0]
        raise DatasetError(
            f"{source}, row {rows[r]}, column {numeric[k]!r}: value {values[r, k]:.6g} is too "
            f"large (|value| > {HUGE_VALUE:g}); expected metres and radians (check the unit)"
        )
    return _Table(numeric, values, rows, source, {k: tuple(v) for k, v in labels.items()})

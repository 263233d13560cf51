"""Measurement CSV text to a validated numeric table: decoding, header, rows, values.

The first pass: bytes to UTF-8 text, the header row's column names, the numeric body
(``numpy.loadtxt``, with a row-by-row fallback that names the first bad row and column)
and the finite / magnitude checks. What the columns mean is decided in ``_columns``.
"""

from __future__ import annotations

import math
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
NOTE_COLUMNS: tuple[str, ...] = ("reason",)
"""Text columns readers skip (``compensate``'s ``reason`` of a row it could not reach), so that
what the package writes can be read back."""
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


def _header_cells(line: str) -> list[str]:
    """The header line's cells, stripped, one pair of surrounding double quotes removed."""
    cells = [c.strip() for c in line.split(",")]
    return [c[1:-1].strip() if len(c) >= 2 and c[0] == c[-1] == '"' else c for c in cells]


def _check_header_cell(cell: str, j: int, line_no: int, source: str) -> None:
    """Refuse an empty, numeric, quoted or unprintable column name (``j`` from 0)."""
    if not cell:
        raise DatasetError(
            f"{source}, row {line_no}, column {j + 1}: empty column name in the header; "
            "expected a name for every column"
        )
    if _looks_like_number(cell):
        raise DatasetError(
            f"{source}, row {line_no}, column {j + 1}: header cell {cell!r} is a number; "
            "expected a header row of column names (e.g. q1,q2,x,y,z) before the data"
        )
    if any(ch in cell for ch in "\"'\x00") or not cell.isprintable():
        raise DatasetError(
            f"{source}, row {line_no}, column {j + 1}: column name {cell!r} has quotes or "
            "control characters; expected a plain name"
        )


def _check_unique_names(cells: list[str], line_no: int, source: str) -> None:
    """Refuse a column name given twice."""
    seen: dict[str, int] = {}
    for j, c in enumerate(cells):
        if c in seen:
            raise DatasetError(
                f"{source}, row {line_no}: column name {c!r} appears twice (columns "
                f"{seen[c] + 1} and {j + 1}); expected unique names"
            )
        seen[c] = j


def _parse_header(line: str, line_no: int, source: str) -> tuple[str, ...]:
    cells = _header_cells(line)
    if len(cells) == 1 and (";" in cells[0] or "\t" in cells[0]):
        sep = "';'" if ";" in cells[0] else "a tab"
        raise DatasetError(
            f"{source}, row {line_no}: the header is one column separated by {sep}; "
            "expected comma-separated values"
        )
    for j, c in enumerate(cells):
        _check_header_cell(c, j, line_no, source)
    _check_unique_names(cells, line_no, source)
    return tuple(cells)


def _droppable_columns(header: str) -> int:
    """How many empty cells end the header line (0 when none, or when it names nothing else)."""
    cells = header.split(",")
    k = 0
    while k < len(cells) - 1 and cells[-1 - k].strip() in ("", '""'):
        k += 1
    if k == 0 or not any(c.strip() for c in cells[:-k]):
        return 0
    return k


def _without_last_columns(lines: list[str], k: int) -> list[str] | None:
    """The lines without their ``k`` last cells, or None when a line has a value there."""
    out = list(lines)
    for i, line in enumerate(lines):
        if _is_skipped(line):
            continue
        parts = line.rsplit(",", k)
        if len(parts) != k + 1 or any(c.strip() for c in parts[1:]):
            return None
        out[i] = parts[0]
    return out


def _drop_trailing_empty_columns(lines: list[str], source: str, stacklevel: int) -> list[str]:
    """Drop empty columns at the end of every line (a trailing comma), with a warning.

    Only when the header's last cells are empty AND every data row's cells in those columns
    are empty; otherwise the lines are returned unchanged (an empty column name is then an
    error of :func:`_parse_header`).
    """
    header = next((ln for ln in lines if not _is_skipped(ln)), None)
    k = 0 if header is None else _droppable_columns(header)
    if k == 0:
        return lines
    out = _without_last_columns(lines, k)
    if out is None:
        return lines
    warnings.warn(
        f"{source}: the header and every row end with {k} empty column(s) (a trailing comma "
        "on every line); ignored",
        DataWarning,
        stacklevel=stacklevel,
    )
    return out


def _number(cell: str, column: str, line_no: int, source: str) -> float:
    """The value of a stripped numeric cell; an empty or malformed cell is an error."""
    if not cell:
        raise DatasetError(
            f"{source}, row {line_no}, column {column!r}: empty cell; expected a number"
        )
    if not _VALUE_RE.fullmatch(cell):
        raise DatasetError(
            f"{source}, row {line_no}, column {column!r}: expected a number, got "
            f"{cell[:40]!r} (plain ASCII decimal notation, e.g. -0.25 or 1.5e-3)"
        )
    return float(cell)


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
            out[r, j] = _number(cell.strip(), header[j], ln, source)
    return out


def _scan_near(
    body: list[str], rows: NDArray[np.int64], header: tuple[str, ...], source: str, hint: int | None
) -> FloatArray:
    """:func:`_scan_rows`, first near the row numpy complained about (``hint``, from 0)."""
    if hint is not None:
        lo, hi = max(0, hint - 2), min(len(body), hint + 2)
        _scan_rows(body[lo:hi], rows[lo:hi].tolist(), header, source)
    return _scan_rows(body, rows.tolist(), header, source)


def _check_values(
    values: FloatArray,
    rows: NDArray[np.int64],
    header: tuple[str, ...],
    source: str,
    absent: NDArray[np.bool_] | None = None,
) -> None:
    """Refuse non-finite or huge values, naming the first one's row and column.

    ``absent`` marks the empty cells of contact rows (NaN, accepted), or is None.
    """
    finite = np.isfinite(values) if absent is None else np.isfinite(values) | absent
    if not finite.all():
        r, j = np.argwhere(~finite)[0]
        raise DatasetError(
            f"{source}, row {rows[r]}, column {header[j]!r}: value {values[r, j]} is not "
            "finite; expected a finite number"
        )
    magnitude = np.abs(values) if absent is None else np.abs(np.where(absent, 0.0, values))
    huge = magnitude > HUGE_VALUE
    if huge.any():
        r, j = np.argwhere(huge)[0]
        raise DatasetError(
            f"{source}, row {rows[r]}, column {header[j]!r}: value {values[r, j]:.6g} is too "
            f"large (|value| > {HUGE_VALUE:g}); expected metres and radians (check the unit)"
        )


def _normalised_text(text: str, source: str) -> str:
    """The text without a BOM, with LF line endings; empty text and lone CRs are errors."""
    if text.startswith("\ufeff"):
        text = text[1:]
    if not text or text.isspace():
        raise DatasetError(f"{source}: the file is empty; expected a header row and data rows")
    if "\r" not in text:
        return text
    text = text.replace("\r\n", "\n")
    if "\r" in text:
        line = text.count("\n", 0, text.index("\r")) + 1
        raise DatasetError(
            f"{source}, row {line}: carriage return without line feed (old Mac line "
            "endings?); expected LF or CRLF line endings"
        )
    return text


def _text_lines(text: str) -> list[str]:
    """The text's lines, without the blank lines at the end."""
    lines = text.split("\n")
    while lines and not lines[-1].strip():
        lines.pop()
    return lines


_Body = tuple[int, list[str], NDArray[np.int64]]
"""Index of the header line, the data lines, their line numbers in the file."""


def _quick_body(lines: list[str]) -> _Body:
    """Every line below the header (the text has no comment and no blank line)."""
    h = next(i for i, ln in enumerate(lines) if not _is_skipped(ln))
    body = lines[h + 1 :]
    return h, body, np.arange(h + 2, h + 2 + len(body), dtype=np.int64)


def _filtered_body(lines: list[str], source: str) -> _Body:
    """The lines below the header that are not comments or blank."""
    keep = [i for i, ln in enumerate(lines) if not _is_skipped(ln)]
    if not keep:
        raise DatasetError(f"{source}: no header row (only comments or blank lines)")
    body = [lines[i] for i in keep[1:]]
    return keep[0], body, np.asarray(keep[1:], dtype=np.int64) + 1


def _loadtxt(body: list[str], ncol: int, hint: int | None) -> tuple[FloatArray | None, int | None]:
    """``numpy.loadtxt`` of the data lines: (values or None when it fails, hint).

    The hint is the row (from 0) numpy's error names (None when it names none); it is
    ``hint`` unchanged when numpy raised nothing.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            parsed = np.loadtxt(body, delimiter=",", comments=None, ndmin=2, dtype=float)
    except (ValueError, TypeError, UserWarning, OverflowError) as err:
        m = re.search(r"at row (\d+)", str(err))
        return None, (int(m.group(1)) if m else None)
    return (parsed if parsed.shape == (len(body), ncol) else None), hint


def _checked_table(
    header: tuple[str, ...], values: FloatArray, rows: NDArray[np.int64], source: str
) -> _Table:
    """The table of a numeric body, once its values are checked (:func:`_check_values`)."""
    _check_values(values, rows, header, source)
    return _Table(header, values, rows, source)


def _maybe_plain(text: str) -> bool:
    """Whether no line may be skipped: none starts with ``#``, none is empty.

    A cheap test on the text; a line of spaces is not seen here (``numpy.loadtxt`` then
    fails on it, and the lines are filtered).
    """
    return "\n#" not in text and "\n\n" not in text and not re.match(r"\s*#", text)


def _parse_table(text: str, source: str, stacklevel: int = 4) -> _Table:
    """Header + numeric body of a comma-separated text, fully validated.

    Empty columns at the end of every line (a trailing comma) are dropped with a
    :class:`~kalibrot_pin.exceptions.DataWarning` (``stacklevel`` points it at the caller).
    The body is read by ``numpy.loadtxt``: first every line below the header when the text
    has no comment or blank line, then without the skipped lines; when both fail, row by
    row to name the first bad cell.
    """
    text = _normalised_text(text, source)
    lines = _drop_trailing_empty_columns(_text_lines(text), source, stacklevel + 1)
    quick = _maybe_plain(text)
    hint: int | None = None
    n_body = -1
    for attempt in ("quick", "filtered") if quick else ("filtered",):
        h, body, rows = _quick_body(lines) if attempt == "quick" else _filtered_body(lines, source)
        if len(body) == n_body:  # nothing was filtered: parsing again would fail again
            break
        header = _parse_header(lines[h], h + 1, source)
        if not body:
            raise DatasetError(f"{source}: the header has no data rows below it")
        n_body = len(body)
        if any(c in LABEL_COLUMNS or c in NOTE_COLUMNS for c in header):
            return _labelled_table(header, body, rows, source)
        values, hint = _loadtxt(body, len(header), hint)
        if values is not None:
            return _checked_table(header, values, rows, source)
    return _checked_table(header, _scan_near(body, rows, header, source, hint), rows, source)


def _label(text: str, column: str, line_no: int, source: str) -> str:
    """A stripped label cell; quotes are refused."""
    if '"' in text or "'" in text:
        raise DatasetError(
            f"{source}, row {line_no}, column {column!r}: quotes in a label; expected "
            "plain text (letters, digits, _ - . /)"
        )
    return text


def _odd_cell(cell: str, column: str, line_no: int, source: str, is_contact: bool) -> float:
    """A numeric cell that is not a plain number: NaN when empty in a contact row.

    Any other such cell is an error (see :func:`_number`).
    """
    if is_contact and not cell:
        return math.nan
    return _number(cell, column, line_no, source)


def _label_columns(header: tuple[str, ...]) -> tuple[list[int], list[int], list[int]]:
    """Indices of the label columns, of the numeric columns, of the contact label columns."""
    lab_idx = [j for j, c in enumerate(header) if c in LABEL_COLUMNS or c in NOTE_COLUMNS]
    num_idx = [j for j in range(len(header)) if j not in lab_idx]
    contact = [j for j in lab_idx if header[j] in CONTACT_COLUMNS]
    return lab_idx, num_idx, contact


def _labelled_row(
    line: str,
    line_no: int,
    header: tuple[str, ...],
    columns: tuple[list[int], list[int], list[int]],
    source: str,
) -> tuple[list[str], list[float], list[bool]]:
    """One line of a labelled table: its labels, its values and which values are absent.

    ``columns`` are the indices of the label, the numeric and the contact label columns; a
    contact row's empty numeric cells are absent (NaN).
    """
    lab_idx, num_idx, contact = columns
    cells = [c.strip() for c in line.split(",")]
    if len(cells) != len(header):
        raise DatasetError(
            f"{source}, row {line_no}: {len(cells)} field(s) but the header has {len(header)} columns"
        )
    labels = [_label(cells[j], header[j], line_no, source) for j in lab_idx]
    is_contact = any(cells[j] for j in contact)
    values = [
        float(cells[j])
        if _VALUE_RE.fullmatch(cells[j])
        else _odd_cell(cells[j], header[j], line_no, source, is_contact)
        for j in num_idx
    ]
    gaps = [is_contact and not cells[j] for j in num_idx]
    return labels, values, gaps


def _labelled_table(
    header: tuple[str, ...], body: list[str], rows: NDArray[np.int64], source: str
) -> _Table:
    """A table with text label columns: labels split off, empty cells of contact rows NaN."""
    columns = _label_columns(header)
    lab_idx, num_idx, _ = columns
    labels: dict[str, list[str]] = {header[j]: [] for j in lab_idx}
    values = np.empty((len(body), len(num_idx)))
    absent = np.zeros_like(values, dtype=bool)
    for r, (line, ln) in enumerate(zip(body, rows.tolist(), strict=True)):
        texts, values[r], absent[r] = _labelled_row(line, ln, header, columns, source)
        for j, text in zip(lab_idx, texts, strict=True):
            labels[header[j]].append(text)
    numeric = tuple(header[j] for j in num_idx)
    _check_values(values, rows, numeric, source, absent)
    kept = {k: tuple(v) for k, v in labels.items() if k not in NOTE_COLUMNS}
    return _Table(numeric, values, rows, source, kept or None)

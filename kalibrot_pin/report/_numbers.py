"""Numbers as an engineer reads them: mm and degrees, rounded to what the std supports.

A value with a standard deviation is written with two significant digits of the std and the
value to the same decimal (``0.2718 ± 0.0030`` mm); a value without one with a fixed number
of decimals per unit; an error figure (an RMS) with three significant digits. ``-0.000`` is
never written.
"""

from __future__ import annotations

import html
import math
from typing import Any

STD_DIGITS = 2
"""Significant digits of a standard deviation (the value is rounded to the same decimal)."""
MAX_DECIMALS = 9
"""Most decimals a value is written with (a std of 1e-12 mm does not give 15)."""
DEFAULT_DECIMALS = {"mm": 3, "deg": 4, "": 4}
"""Decimals of a value without a std, per display unit."""
FINEST_DECIMALS = {"mm": 4, "deg": 5, "": 6}
"""Most decimals per display unit (0.1 um, 0.04 arc seconds): a std below that is written
as the value alone (e.g. a component the parameters cannot move: ``0``)."""

_UNITS = {"m": (1e3, "mm"), "rad": (180.0 / math.pi, "deg")}


def display_unit(unit: str) -> tuple[float, str]:
    """(scale, label) from an SI unit to the one shown: m -> mm, rad -> deg, else as is."""
    return _UNITS.get(unit, (1.0, unit))


def unit_of(name: str) -> str:
    """The SI unit of a parameter from its name when no layout says it (``m`` or ``rad``)."""
    base = name.rsplit("_", 1)[-1] if "_" in name else name
    if base.startswith(("theta", "alpha", "beta")) or base in ("rx", "ry", "rz"):
        return "rad"
    if name.startswith("marker_r"):
        return "rad"
    return "m"


def decimals_for(std: float | None, default: int = 3) -> int:
    """Decimals that keep :data:`STD_DIGITS` significant digits of ``std`` (in display units)."""
    if std is None or not math.isfinite(std) or std <= 0:
        return default
    return int(min(MAX_DECIMALS, max(0, STD_DIGITS - 1 - math.floor(math.log10(std)))))


def fixed(value: float, decimals: int) -> str:
    """``value`` with ``decimals`` decimals, never ``-0.0``."""
    text = f"{value:.{decimals}f}"
    if text.startswith("-") and not text.strip("-0."):
        text = text[1:]
    return text


def with_std(value: float | None, std: float | None, unit: str = "", *, sep: str = " ± ") -> str:
    """``value ± std`` in display units (already scaled), rounded to the std's precision.

    Two significant digits of the std, at most :data:`FINEST_DECIMALS` of ``unit``; a std
    below that gives the value alone. Without a finite std the value gets
    :data:`DEFAULT_DECIMALS` of its unit; without a value, an en dash.
    """
    if value is None or not math.isfinite(value):
        return "&ndash;"
    if std is None or not math.isfinite(std):
        return fixed(value, DEFAULT_DECIMALS.get(unit, 4))
    finest = FINEST_DECIMALS.get(unit, 6)
    d = min(decimals_for(std, finest), finest)
    if round(std, d) == 0:  # below the finest shown digit: the value alone
        return fixed(value, d) if round(value, d) != 0 else "0"
    return f"{fixed(value, d)}{sep}{fixed(std, d)}"


def significant(value: Any, digits: int = 3, scale: float = 1.0) -> str:
    """An error figure with ``digits`` significant digits (``0.0822``, ``4.17``, ``125``)."""
    if value is None:
        return "&ndash;"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int) and scale == 1.0:  # a count: as it is
        return str(value)
    try:
        x = float(value) * scale
    except (TypeError, ValueError):
        return html.escape(str(value))
    if not math.isfinite(x):
        return "&ndash;"
    if x == 0:
        return "0"
    d = max(0, digits - 1 - math.floor(math.log10(abs(x))))
    if d > MAX_DECIMALS:
        return f"{x:.{digits - 1}e}"
    return fixed(x, d)

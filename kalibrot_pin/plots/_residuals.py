""":func:`plot_residual_distributions`: the residuals before and after, readable at any size.

Before and after calibration, residuals often differ by a factor of ten to a hundred: on
shared linear bins the "after" histogram is one spike. So each unit (mm, deg, ...) gets a
row of two panels:

* left, the error of each configuration (the length of its residual vector, RMS over the
  markers) on a **log** axis, with log-spaced bins chosen from every set: before and after
  both show their shape, and the noise level the fit estimated is a line;
* right, the residual of each axis after calibration (training solid, held-out dashed) on
  bins chosen from the "after" values alone: whether it is narrow and centred on zero.

Counts are shares of each set [%], so that sets of different sizes compare. Fonts are at
least :data:`FONT_SIZE` points (at 100 dpi, the report's body text or larger).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import DatasetError

FloatArray = NDArray[np.float64]

FONT_SIZE = 11.0
"""Smallest font of the figure [pt] (15 px at 100 dpi; the report's body text is 14 px)."""
BINS = 40
"""Most bins of a panel (fewer for fewer values: :func:`_n_bins`)."""
AXIS_COLORS = {"x": "tab:red", "y": "tab:green", "z": "tab:blue"}
"""Colour of each axis in the per-axis panel (other components: the default cycle)."""
SETS = (
    ("before", "before (training)", {"color": "0.45", "fill": True, "alpha": 0.35}),
    ("after", "after (training)", {"color": "tab:orange", "linewidth": 2.0}),
    ("held-out", "after (held-out)", {"color": "tab:blue", "linewidth": 1.6, "linestyle": "--"}),
)
"""gid, legend words and style of each set in the per-configuration panel."""


def _groups(names: Sequence[str], units: Sequence[tuple[float, str]]) -> list[list[int]]:
    """The components by display unit, in their first appearance's order."""
    out: dict[str, list[int]] = {}
    for k, (_, unit) in enumerate(units):
        out.setdefault(unit, []).append(k)
    return list(out.values())


def _lengths(res: FloatArray, cols: Sequence[int]) -> FloatArray:
    """Per configuration, the length of its residual vector over ``cols`` (RMS over points)."""
    sub = res[:, list(cols)]
    points = len(cols) // 3 if len(cols) % 3 == 0 else 1
    return np.sqrt(np.sum(sub * sub, axis=1) / points)


def _axis_of(name: str) -> str:
    """The axis a component measures (``x1`` -> ``x``, ``ry`` -> ``y``), else its name."""
    if name[:1] in "xyz" and (name[1:].isdigit() or not name[1:]):
        return name[:1]
    if name in ("rx", "ry", "rz"):
        return name[1]
    return name


def _share(values: FloatArray, edges: FloatArray) -> FloatArray:
    """Histogram of the finite ``values`` on ``edges`` as a share of them [%]."""
    v = values[np.isfinite(values)]
    counts, _ = np.histogram(v, bins=edges)
    return 100.0 * counts / max(v.size, 1)


def _n_bins(n: int) -> int:
    """Bins for ``n`` values: about ``1.5 sqrt(n)``, from 12 to :data:`BINS`."""
    return int(np.clip(round(1.5 * math.sqrt(max(n, 1))), 12, BINS))


def _log_edges(sets: Sequence[FloatArray]) -> FloatArray | None:
    """Log-spaced bin edges covering the positive values of every set (None: none)."""
    pooled = np.concatenate([s[np.isfinite(s) & (s > 0)] for s in sets])
    if pooled.size == 0:
        return None
    lo, hi = float(pooled.min()), float(pooled.max())
    if hi <= lo * 1.0001:
        lo, hi = lo / 2.0, hi * 2.0
    n = max(s.size for s in sets)
    return np.geomspace(lo / 1.05, hi * 1.05, _n_bins(n) + 1)


def _plain_log_ticks(ax: Any) -> None:
    """Log-axis ticks at 1, 2, 5 per decade written as plain numbers (no minor labels)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.xaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0), numticks=15))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())


def _signed(value: float, rms: float) -> str:
    """``value`` to the decimals that give ``rms`` three significant digits (``+0.0003``)."""
    if not (math.isfinite(value) and math.isfinite(rms)) or rms <= 0:
        return f"{value:+.3g}"
    decimals = max(0, 2 - math.floor(math.log10(rms)))
    text = f"{value:+.{decimals}f}"
    return text.replace("-", "+", 1) if not text.strip("+-0.") else text


def _rms(values: FloatArray) -> float:
    v = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(v * v))) if v.size else math.nan


def _lengths_panel(
    ax: Any, sets: Mapping[str, FloatArray], unit: str, noise: float | None, fs: float
) -> None:
    """The error of each configuration per set, log-spaced shared bins, the noise line."""
    edges = _log_edges(list(sets.values()))
    if edges is None:  # nothing but zeros: nothing to draw on a log axis
        ax.text(0.5, 0.5, "all residuals are zero", transform=ax.transAxes, ha="center",
                fontsize=fs)  # fmt: skip
        return
    for gid, words, style in SETS:
        if gid in sets:
            label = f"{words}: RMS {_rms(sets[gid]):.3g} {unit}"
            ax.stairs(_share(sets[gid], edges), edges, gid=gid, label=label, **style)
    if noise is not None and math.isfinite(noise) and noise > 0:
        ax.axvline(noise, color="tab:green", linestyle=":", linewidth=1.8, gid="noise",
                   label=f"noise level √3σ ({noise:.3g} {unit})")  # fmt: skip
    ax.set_xscale("log")
    _plain_log_ticks(ax)
    ax.set_xlabel(f"error of a configuration [{unit}] (log scale)", fontsize=fs + 1)
    ax.set_ylabel("configurations [%]", fontsize=fs + 1)
    ax.set_title("Error per configuration, before and after", fontsize=fs + 1)
    ax.legend(fontsize=fs, loc="upper left", frameon=False)
    ax.set_ylim(bottom=0.0, top=ax.get_ylim()[1] * 1.45)  # room for the legend


def _axes_panel(
    ax: Any, after: FloatArray, held: FloatArray | None, names: Sequence[str], unit: str,
    fs: float,
) -> None:  # fmt: skip
    """Each axis' residual after calibration (training solid, held-out dashed)."""
    axes: dict[str, list[int]] = {}
    for k, name in enumerate(names):
        axes.setdefault(_axis_of(name), []).append(k)
    pooled = [after] + ([] if held is None else [held])
    values = np.concatenate([p[np.isfinite(p)] for p in pooled])
    half = float(np.percentile(np.abs(values), 99.5)) if values.size else 1.0
    half = half * 1.1 if half > 0 else 1.0
    edges = np.linspace(-half, half, _n_bins(after.shape[0]) + 1)
    for axis, cols in axes.items():
        color = AXIS_COLORS.get(axis)
        a = after[:, cols].reshape(-1)
        rms = _rms(a)
        ax.stairs(_share(a, edges), edges, color=color, linewidth=2.0, gid=f"after-{axis}",
                  label=f"{axis}: mean {_signed(float(np.nanmean(a)), rms)}, RMS {rms:.3g} "
                  f"{unit}")  # fmt: skip
        if held is not None:
            ax.stairs(_share(held[:, cols].reshape(-1), edges), edges, color=color,
                      linewidth=1.4, linestyle="--", gid=f"held-out-{axis}")  # fmt: skip
    ax.axvline(0.0, color="0.3", linewidth=0.8)
    ax.set_xlabel(f"residual after calibration [{unit}]", fontsize=fs + 1)
    ax.set_ylabel("residuals [%]", fontsize=fs + 1)
    more = ", held-out dashed" if held is not None else ""
    ax.set_title(f"After, per axis (training solid{more})", fontsize=fs + 1)
    ax.legend(fontsize=fs, loc="upper left", frameon=False)
    ax.set_ylim(bottom=0.0, top=ax.get_ylim()[1] * 1.45)


def _checked(arr: Any, label: str, c: int) -> FloatArray | None:
    """Residuals (M, c) as floats (None stays None)."""
    if arr is None:
        return None
    a = np.asarray(arr, dtype=float)
    if a.ndim != 2 or a.shape[1] != c:
        raise DatasetError(f"`{label}` has shape {a.shape} but there are {c} component names")
    return a


def plot_residual_distributions(
    before: ArrayLike,
    after: ArrayLike,
    component_names: Sequence[str],
    *,
    units: Sequence[tuple[float, str]] | None = None,
    held_out: ArrayLike | None = None,
    noise: Mapping[str, float] | None = None,
    fig: Any = None,
    title: str | None = "Residuals before and after calibration",
    font_size: float = FONT_SIZE,
) -> Any:
    """The residuals before and after calibration, one row of two panels per unit.

    See the module's docstring. Every set's histogram is a :class:`~matplotlib.patches.
    StepPatch` with a gid: ``before``, ``after``, ``held-out`` (left panels), ``after-x``,
    ``held-out-x``, ... (right panels); the noise line has gid ``noise``.

    Args:
        before: Residuals (measured - predicted) of the nominal model, (M, c) [SI].
        after: Residuals of the calibrated model on the same configurations, (M, c).
        component_names: The c components (``x``, ``y``, ``z``, ``x2``..., ``rx``...).
        units: Per component ``(scale, unit)`` from SI to the plotted unit (default
            ``(1e3, "mm")`` for every component).
        held_out: Residuals of the calibrated model on held-out data, (M'', c), or None.
        noise: The noise level per coordinate [SI] of each plotted unit (``{"mm": 5e-5}``),
            drawn as the RMS length of a 3-D error, ``sqrt(3) sigma``.
        fig: A matplotlib Figure to draw on (default: a new one, 11.6 in wide).
        title: Figure title.
        font_size: Smallest font [pt].

    Returns:
        The Figure.

    Raises:
        DatasetError: Residuals of another number of columns than ``component_names``.
    """
    names = [str(n) for n in component_names]
    c = len(names)
    b, a = _checked(before, "before", c), _checked(after, "after", c)
    h = _checked(held_out, "held_out", c)
    assert b is not None and a is not None
    per = [(1e3, "mm")] * c if units is None else [(float(s), str(u)) for s, u in units]
    if len(per) != c:
        raise DatasetError(f"`units` has {len(per)} entries for {c} components")
    groups = _groups(names, per)
    if fig is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(11.6, 3.9 * len(groups) + 0.5), dpi=100, layout="constrained")
    axes = fig.subplots(len(groups), 2, squeeze=False)
    for row, cols in zip(axes, groups, strict=True):
        _unit_row(row, (b, a, h), [names[k] for k in cols], cols, per[cols[0]], noise, font_size)
    if title:
        fig.suptitle(title, fontsize=font_size + 2)
    return fig


def _unit_row(
    row: Sequence[Any],
    residuals: tuple[FloatArray, FloatArray, FloatArray | None],
    names: Sequence[str],
    cols: Sequence[int],
    unit_scale: tuple[float, str],
    noise: Mapping[str, float] | None,
    fs: float,
) -> None:
    """One unit's two panels: the error per configuration, and each axis after."""
    b, a, h = residuals
    scale, unit = unit_scale
    sets = {"before": scale * _lengths(b, cols), "after": scale * _lengths(a, cols)}
    if h is not None:
        sets["held-out"] = scale * _lengths(h, cols)
    sigma = (noise or {}).get(unit)
    line = None if sigma is None else math.sqrt(3.0) * sigma * scale
    _lengths_panel(row[0], sets, unit, line, fs)
    _axes_panel(row[1], scale * a[:, cols], None if h is None else scale * h[:, cols], names,
                unit, fs)  # fmt: skip
    for ax in row:
        ax.tick_params(labelsize=fs)
        ax.grid(True, alpha=0.3)

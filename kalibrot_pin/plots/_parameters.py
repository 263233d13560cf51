"""The parameter figures: values and bounds, errors, and the identification matrix.

The paper's Figures 3a and 4 (parameters), 3c and 5 (identification matrix K).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.plots._figure import FloatArray, _new_axes, _vector

INITIAL_STYLE = {"color": "0.45", "marker": "o", "linestyle": "none", "markersize": 5}
FINAL_STYLE = {"color": "tab:orange", "marker": "x", "linestyle": "none", "markersize": 7}
TRUE_STYLE = {"color": "tab:green", "marker": "+", "linestyle": "none", "markersize": 9}
BOUND_COLOR = "tab:red"
_JOINT_RE = re.compile(r"^[A-Za-z_]*?(\d+)$")


def parameter_group(name: str) -> str:
    """The group (joint) of a parameter name: ``"theta3"`` -> ``"3"``, ``"base_x"`` -> ``"base"``."""
    m = _JOINT_RE.match(name)
    if m:
        return m.group(1)
    return name.split("_", 1)[0] if "_" in name else name


def _group_labels(names: Sequence[str], groups: Sequence[str] | None) -> list[str]:
    """The group label of each parameter: ``groups`` (one per name) or from the names."""
    labels = [parameter_group(s) for s in names] if groups is None else [str(g) for g in groups]
    if len(labels) != len(names):
        raise DatasetError(f"`groups` has {len(labels)} entries for {len(names)} parameters")
    return labels


def _group_separators(ax: Any, names: Sequence[str], groups: Sequence[str] | None = None) -> None:
    """Thin vertical lines between joints and the joint label above each group."""
    groups = _group_labels(names, groups)
    starts = [0] + [i for i in range(1, len(groups)) if groups[i] != groups[i - 1]]
    ends = [*starts[1:], len(groups)]
    for s in starts[1:]:
        ax.axvline(s - 0.5, color="0.85", linewidth=0.8, zorder=0, gid="joint-separator")
    trans = ax.get_xaxis_transform()
    for s, e in zip(starts, ends, strict=True):
        label = groups[s]
        text = f"joint {label}" if label.isdigit() else label
        ax.text(
            0.5 * (s + e - 1), 1.01, text, transform=trans, ha="center", va="bottom", fontsize=7
        )


def _name_ticks(ax: Any, names: Sequence[str], axis: str = "x") -> None:
    pos = np.arange(len(names))
    if axis == "x":
        ax.set_xticks(pos, list(names), rotation=90, fontsize=7)
        ax.set_xlim(-0.6, len(names) - 0.4)
    else:
        ax.set_yticks(pos, list(names), fontsize=7)


def plot_parameters(
    names: Sequence[str],
    initial: ArrayLike,
    final: ArrayLike,
    true: ArrayLike | None = None,
    lower: ArrayLike | None = None,
    upper: ArrayLike | None = None,
    *,
    relative: bool = False,
    groups: Sequence[str] | None = None,
    ax: Any = None,
    title: str | None = "Parameters: initial and calibrated",
) -> Any:
    """Initial and calibrated parameter values, one marker per parameter, grouped by joint.

    Args:
        names: Parameter names, length p (``d1, theta1, ...``); they label the x ticks.
        initial: Initial (nominal) values, shape (p,) [m or rad].
        final: Calibrated values, shape (p,).
        true: Optional true values (synthetic data), shape (p,).
        lower: Optional lower bounds, shape (p,) (``-inf`` where unbounded).
        upper: Optional upper bounds, shape (p,) (``+inf`` where unbounded).
        relative: Plot every series minus ``initial`` (the change from the nominal value),
            which makes small changes and tight bounds visible next to large values.
        groups: Group (joint) label of each parameter (default from the names:
            ``theta3`` -> joint 3, ``base_x`` -> base).
        ax: Axes to draw on (default: a new figure).
        title: Axes title (None for none).

    Returns:
        The matplotlib Axes. Bounds, when given, are vertical red segments from ``lower`` to
        ``upper`` (the paper's QP plots), with small caps; parameters unbounded on both sides
        get no segment.
    """
    names = [str(s) for s in names]
    p = len(names)
    init = _vector(initial, "initial", p)
    fin = _vector(final, "final", p)
    tru = _vector(true, "true", p)
    lo = _vector(lower, "lower", p)
    hi = _vector(upper, "upper", p)
    assert init is not None and fin is not None
    if relative:
        init, fin, tru, lo, hi = _shifted(init.copy(), init, fin, tru, lo, hi)
        assert init is not None and fin is not None
    ax = _new_axes(ax, figsize=(max(6.0, 0.28 * p + 2.0), 4.0))
    x = np.arange(p, dtype=float)
    if lo is not None or hi is not None:
        _draw_bounds(ax, x, lo, hi, init, fin)
    ax.plot(x, init, label="initial", gid="initial", **INITIAL_STYLE)
    ax.plot(x, fin, label="calibrated", gid="final", **FINAL_STYLE)
    if tru is not None:
        ax.plot(x, tru, label="true", gid="true", **TRUE_STYLE)
    ax.axhline(0.0, color="0.7", linewidth=0.6, zorder=0)
    _name_ticks(ax, names)
    _group_separators(ax, names, groups)
    ax.set_ylabel("change from initial [m or rad]" if relative else "value [m or rad]")
    if title:
        ax.set_title(title, pad=14)
    ax.legend(fontsize=8, loc="best")
    return ax


def _shifted(shift: FloatArray, *series: FloatArray | None) -> tuple[FloatArray | None, ...]:
    """Each series minus ``shift`` (None stays None)."""
    return tuple(None if v is None else v - shift for v in series)


def _draw_bounds(
    ax: Any,
    x: FloatArray,
    lo: FloatArray | None,
    hi: FloatArray | None,
    init: FloatArray,
    fin: FloatArray,
) -> None:
    """Red segments from lower to upper bound (capped where finite), gid ``"bounds"``.

    A one-sided bound's segment reaches the calibrated value plus or minus the span of the
    values; a parameter unbounded on both sides gets none.
    """
    p = x.size
    lo_ = np.full(p, -np.inf) if lo is None else lo
    hi_ = np.full(p, np.inf) if hi is None else hi
    finite = np.isfinite(lo_) | np.isfinite(hi_)
    ref = fin
    span = max(float(np.ptp(np.concatenate([init, fin]))), 1e-3)
    bottom = np.where(np.isfinite(lo_), lo_, ref - span)
    top = np.where(np.isfinite(hi_), hi_, ref + span)
    ax.vlines(
        x[finite], bottom[finite], top[finite], colors=BOUND_COLOR, linewidth=1.2,
        label="bounds", gid="bounds",
    )  # fmt: skip
    for vals, gid in ((lo_, "lower-caps"), (hi_, "upper-caps")):
        ok = np.isfinite(vals)
        ax.plot(x[ok], vals[ok], linestyle="none", marker="_", color=BOUND_COLOR, gid=gid)


def plot_parameter_errors(
    names: Sequence[str],
    final: ArrayLike,
    true: ArrayLike,
    *,
    initial: ArrayLike | None = None,
    ax: Any = None,
    title: str | None = "Parameter errors (estimate - true)",
) -> Any:
    """Bars of the parameter errors ``final - true`` (and ``initial - true`` when given).

    Args:
        names: Parameter names, length p.
        final: Calibrated values, shape (p,) [m or rad].
        true: True values, shape (p,).
        initial: Optional initial values: their error is drawn as grey bars beside.
        ax: Axes to draw on (default: a new figure).
        title: Axes title.

    Returns:
        The matplotlib Axes (one bar per parameter and per series).
    """
    names = [str(s) for s in names]
    p = len(names)
    fin = _vector(final, "final", p)
    tru = _vector(true, "true", p)
    init = _vector(initial, "initial", p)
    assert fin is not None and tru is not None
    ax = _new_axes(ax, figsize=(max(6.0, 0.28 * p + 2.0), 4.0))
    x = np.arange(p, dtype=float)
    width = 0.8 if init is None else 0.4
    if init is not None:
        ax.bar(x - 0.2, init - tru, width, color="0.6", label="initial - true", gid="initial")
    ax.bar(
        x + (0.0 if init is None else 0.2), fin - tru, width, color="tab:orange",
        label="calibrated - true", gid="final",
    )  # fmt: skip
    ax.axhline(0.0, color="0.3", linewidth=0.8)
    _name_ticks(ax, names)
    _group_separators(ax, names)
    ax.set_ylabel("error [m or rad]")
    if title:
        ax.set_title(title, pad=14)
    ax.legend(fontsize=8)
    return ax


def plot_identification_matrix(
    K: ArrayLike | Any,
    names: Sequence[str] | None = None,
    *,
    row_names: Sequence[str] | None = None,
    tol: float = 1e-8,
    ax: Any = None,
    title: str | None = "Identification matrix",
) -> Any:
    """The identification matrix as a binary map: a cell is black where ``|K_ij| > tol``.

    Args:
        K: Identification matrix, shape (r, p): row i tells which parameters the i-th
            identifiable combination involves (square p x p in Kalibrot's form); or a
            :class:`~kalibrot_pin.analysis.BaseParameters` (e.g. ``result.base``): its
            ``K_display`` (without the small cross-terms of a fitted geometry, as in its
            expressions; its raw ``K`` keeps them) and its names.
        names: Parameter names of the columns, length p (also the rows when ``K`` is square
            and ``row_names`` is None); taken from a ``BaseParameters`` when None.
        row_names: Names of the r rows (default: ``names`` if square, else ``1..r``).
        tol: Magnitude above which an entry counts as non-zero.
        ax: Axes to draw on (default: a new figure).
        title: Axes title.

    Returns:
        The matplotlib Axes; its image holds the 0/1 mask.
    """
    M, names = _identification_matrix(K, names)
    row_names = _row_names(M, names, row_names)
    mask = (np.abs(M) > tol).astype(float)
    size = 0.2 * max(M.shape) + 2.0
    ax = _new_axes(ax, figsize=(size, size))
    ax.imshow(mask, cmap="gray_r", vmin=0.0, vmax=1.0, interpolation="nearest", aspect="equal")
    ax.set_xticks(np.arange(M.shape[1]), names, rotation=90, fontsize=7)
    ax.set_yticks(np.arange(M.shape[0]), list(row_names), fontsize=7)
    ax.set_xticks(np.arange(M.shape[1] + 1) - 0.5, minor=True)
    ax.set_yticks(np.arange(M.shape[0] + 1) - 0.5, minor=True)
    ax.grid(which="minor", color="0.8", linewidth=0.4)
    ax.tick_params(which="minor", length=0)
    if title:
        ax.set_title(title)
    return ax


def _identification_matrix(K: Any, names: Sequence[str] | None) -> tuple[FloatArray, list[str]]:
    """The matrix (r, p) and its p column names, from a matrix and names or BaseParameters."""
    if hasattr(K, "K_display") and hasattr(K, "names"):  # BaseParameters
        if names is None:
            names = list(K.names)
        K = K.K_display
    if names is None:
        raise DatasetError("`names` are needed with a K matrix (or pass result.base)")
    try:
        M = np.asarray(K, dtype=float)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"`K` must be a numeric matrix: {err}") from err
    if M.ndim != 2:
        raise DatasetError(f"`K` must be a 2-D matrix, got shape {M.shape}")
    labels = [str(s) for s in names]
    if M.shape[1] != len(labels):
        raise DatasetError(f"`K` has {M.shape[1]} columns but there are {len(labels)} names")
    return M, labels


def _row_names(M: FloatArray, names: list[str], row_names: Sequence[str] | None) -> list[str]:
    """The names of the rows: given (one per row), else the column names if square, else 1..r."""
    if row_names is None:
        row_names = names if M.shape[0] == M.shape[1] else [str(i + 1) for i in range(M.shape[0])]
    if len(row_names) != M.shape[0]:
        raise DatasetError(f"`K` has {M.shape[0]} rows but there are {len(row_names)} row names")
    return list(row_names)


def plot_parameter_changes(
    names: Sequence[str],
    change: ArrayLike,
    std: ArrayLike | None,
    units: Sequence[str],
    *,
    at_bound: ArrayLike | None = None,
    groups: Sequence[str] | None = None,
    fig: Any = None,
    title: str | None = "Change of each estimated parameter",
    ylabel: str = "change",
) -> Any:
    """Parameter changes in their own units, one panel per unit, with +-2 sigma whiskers.

    Args:
        names: Parameter names, length p.
        change: Final minus initial value (p,), in the display units ``units`` (e.g. mm
            and deg: scale them first).
        std: 1-sigma standard deviations (p,) in the same units (NaN: none), or None.
        units: The unit of each parameter (p,), e.g. ``"mm"`` / ``"deg"``: one panel per
            distinct unit, in order of appearance.
        at_bound: Per parameter -1 / 0 / +1 (stopped at its lower / upper bound): such
            bars get a red triangle at their end (gid ``"at-bound"``); other bounds are not
            drawn (they do not bind).
        groups: Group (joint) label of each parameter (default from the names).
        fig: A matplotlib Figure to draw on (default: a new one).
        title: Figure title.
        ylabel: y label of each panel (the unit is appended).

    Returns:
        The Figure, one Axes per unit: bars (gid ``"change"``), whiskers ``+- 2 std``
        (gid ``"two-sigma"``, where a std is known).
    """
    names = [str(s) for s in names]
    p = len(names)
    ch = _vector(change, "change", p)
    sd = _vector(std, "std", p) if std is not None else np.full(p, np.nan)
    assert ch is not None and sd is not None
    units = _unit_labels(units, p)
    ab = _at_bound_flags(at_bound, p)
    groups = _group_labels(names, groups)
    panels = list(dict.fromkeys(units))
    if fig is None:
        fig = _changes_figure(units, panels)
    axes = fig.subplots(max(len(panels), 1), 1, squeeze=False)[:, 0]
    for ax, unit in zip(axes, panels, strict=False):
        idx = [i for i in range(p) if units[i] == unit]
        _draw_changes(ax, ch[idx], sd[idx], ab[idx])
        _label_panel(ax, names, groups, idx)
        ax.set_ylabel(f"{ylabel} [{unit}]")
        ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    return fig


def _label_panel(ax: Any, names: Sequence[str], groups: Sequence[str], idx: list[int]) -> None:
    """The names of the parameters ``idx`` as x ticks and their joint groups above them."""
    shown = [names[i] for i in idx]
    _name_ticks(ax, shown)
    _group_separators(ax, shown, [groups[i] for i in idx])


def _unit_labels(units: Sequence[str], p: int) -> list[str]:
    """The unit of each of the p parameters, as strings."""
    labels = [str(u) for u in units]
    if len(labels) != p:
        raise DatasetError(f"`units` has {len(labels)} entries for {p} parameters")
    return labels


def _at_bound_flags(at_bound: ArrayLike | None, p: int) -> FloatArray:
    """Per parameter -1 / 0 / +1 (at its lower / no / upper bound); zeros by default."""
    ab = np.zeros(p) if at_bound is None else _vector(at_bound, "at_bound", p)
    assert ab is not None
    return ab


def _changes_figure(units: Sequence[str], panels: Sequence[str]) -> Any:
    """A new figure sized for one panel per unit, as wide as the most parameters of a unit."""
    from matplotlib.figure import Figure

    widest = max((sum(1 for u in units if u == k) for k in panels), default=1)
    fig = Figure(figsize=(max(6.0, 0.3 * widest + 2.0), 2.8 * max(len(panels), 1) + 0.6))
    fig.set_layout_engine("constrained")
    return fig


def _draw_changes(ax: Any, y: FloatArray, s: FloatArray, at_bound: FloatArray) -> None:
    """Bars of the changes ``y``, whiskers ``+- 2 s`` where known, a triangle at a bound."""
    x = np.arange(y.size, dtype=float)
    ax.bar(x, y, 0.7, color="tab:orange", gid="change", label="change")
    known = np.isfinite(s)
    if known.any():
        ax.errorbar(
            x[known], y[known], yerr=2.0 * s[known], fmt="none", ecolor="0.2",
            elinewidth=1.0, capsize=2, gid="two-sigma", label="± 2 std",
        )  # fmt: skip
    bound = at_bound != 0
    if bound.any():
        ax.plot(x[bound], y[bound], linestyle="none", marker="v", color=BOUND_COLOR,
                markersize=7, gid="at-bound", label="at a bound")  # fmt: skip
    ax.axhline(0.0, color="0.5", linewidth=0.6, zorder=0)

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
from kalibrot_pin.plots._figure import _new_axes, _vector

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


def _group_separators(ax: Any, names: Sequence[str], groups: Sequence[str] | None = None) -> None:
    """Thin vertical lines between joints and the joint label above each group."""
    groups = [parameter_group(s) for s in names] if groups is None else [str(g) for g in groups]
    if len(groups) != len(names):
        raise DatasetError(f"`groups` has {len(groups)} entries for {len(names)} parameters")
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
        shift = init.copy()
        init, fin = init - shift, fin - shift
        tru = None if tru is None else tru - shift
        lo = None if lo is None else lo - shift
        hi = None if hi is None else hi - shift
    ax = _new_axes(ax, figsize=(max(6.0, 0.28 * p + 2.0), 4.0))
    x = np.arange(p, dtype=float)
    if lo is not None or hi is not None:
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
    names = [str(s) for s in names]
    if M.shape[1] != len(names):
        raise DatasetError(f"`K` has {M.shape[1]} columns but there are {len(names)} names")
    if row_names is None:
        row_names = names if M.shape[0] == M.shape[1] else [str(i + 1) for i in range(M.shape[0])]
    if len(row_names) != M.shape[0]:
        raise DatasetError(f"`K` has {M.shape[0]} rows but there are {len(row_names)} row names")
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
    units = [str(u) for u in units]
    if len(units) != p:
        raise DatasetError(f"`units` has {len(units)} entries for {p} parameters")
    ab = np.zeros(p) if at_bound is None else _vector(at_bound, "at_bound", p)
    assert ab is not None
    groups = [parameter_group(s) for s in names] if groups is None else [str(g) for g in groups]
    if len(groups) != p:
        raise DatasetError(f"`groups` has {len(groups)} entries for {p} parameters")
    panels = list(dict.fromkeys(units))
    if fig is None:
        from matplotlib.figure import Figure

        widest = max((sum(1 for u in units if u == k) for k in panels), default=1)
        fig = Figure(figsize=(max(6.0, 0.3 * widest + 2.0), 2.8 * max(len(panels), 1) + 0.6))
        fig.set_layout_engine("constrained")
    axes = fig.subplots(max(len(panels), 1), 1, squeeze=False)[:, 0]
    for ax, unit in zip(axes, panels, strict=False):
        idx = [i for i in range(p) if units[i] == unit]
        x = np.arange(len(idx), dtype=float)
        y, s = ch[idx], sd[idx]
        ax.bar(x, y, 0.7, color="tab:orange", gid="change", label="change")
        known = np.isfinite(s)
        if known.any():
            ax.errorbar(
                x[known], y[known], yerr=2.0 * s[known], fmt="none", ecolor="0.2",
                elinewidth=1.0, capsize=2, gid="two-sigma", label="± 2 std",
            )  # fmt: skip
        bound = ab[idx] != 0
        if bound.any():
            ax.plot(x[bound], y[bound], linestyle="none", marker="v", color=BOUND_COLOR,
                    markersize=7, gid="at-bound", label="at a bound")  # fmt: skip
        ax.axhline(0.0, color="0.5", linewidth=0.6, zorder=0)
        _name_ticks(ax, [names[i] for i in idx])
        _group_separators(ax, [names[i] for i in idx], [groups[i] for i in idx])
        ax.set_ylabel(f"{ylabel} [{unit}]")
        ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    return fig

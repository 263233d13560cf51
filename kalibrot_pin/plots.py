"""Matplotlib figures of a calibration (the paper's Figures 3 to 6).

Every function takes plain arrays (so it does not depend on the result type), draws on
an optional ``ax`` and returns it (or the :class:`~matplotlib.figure.Figure` for
multi-panel plots). Figures are created with :class:`matplotlib.figure.Figure`, not
through ``pyplot``: nothing is ever shown, no global state is touched and any backend
works headless. :func:`save_figure` writes PNG and SVG files atomically.

Units: parameters are plotted in their SI units (m for lengths, rad for angles); the
residual plots take a ``scale`` and ``unit`` (e.g. ``1e3`` and ``"mm"``).
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin._io import atomic_output
from kalibrot_pin.exceptions import DatasetError, OutputError

FloatArray = NDArray[np.float64]

INITIAL_STYLE = {"color": "0.45", "marker": "o", "linestyle": "none", "markersize": 5}
FINAL_STYLE = {"color": "tab:orange", "marker": "x", "linestyle": "none", "markersize": 7}
TRUE_STYLE = {"color": "tab:green", "marker": "+", "linestyle": "none", "markersize": 9}
BOUND_COLOR = "tab:red"
_JOINT_RE = re.compile(r"^[A-Za-z_]*?(\d+)$")


def _new_axes(ax: Any = None, *, figsize: tuple[float, float] = (8.0, 4.0), **kw: Any) -> Any:
    if ax is not None:
        return ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig.add_subplot(**kw)


def _vector(value: ArrayLike | None, name: str, n: int | None = None) -> FloatArray | None:
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"`{name}` must be a numeric vector: {err}") from err
    if n is not None and arr.shape != (n,):
        raise DatasetError(f"`{name}` has {arr.size} values but there are {n} parameter names")
    return arr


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
    K: ArrayLike,
    names: Sequence[str],
    *,
    row_names: Sequence[str] | None = None,
    tol: float = 1e-8,
    ax: Any = None,
    title: str | None = "Identification matrix",
) -> Any:
    """The identification matrix as a binary map: a cell is black where ``|K_ij| > tol``.

    Args:
        K: Identification matrix, shape (r, p): row i tells which parameters the i-th
            identifiable combination involves (square p x p in Kalibrot's form).
        names: Parameter names of the columns, length p (also the rows when ``K`` is square
            and ``row_names`` is None).
        row_names: Names of the r rows (default: ``names`` if square, else ``1..r``).
        tol: Magnitude above which an entry counts as non-zero.
        ax: Axes to draw on (default: a new figure).
        title: Axes title.

    Returns:
        The matplotlib Axes; its image holds the 0/1 mask.
    """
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


def _positive(values: ArrayLike, name: str) -> FloatArray:
    arr = _vector(values, name)
    assert arr is not None
    return np.where(arr > 0.0, arr, np.nan)  # log axes: non-positive values are not drawn


def plot_convergence(
    histories: Mapping[str, ArrayLike] | ArrayLike,
    *,
    ax: Any = None,
    ylabel: str = "cost",
    title: str | None = "Convergence",
) -> Any:
    """Cost per iteration, one line per solver, on a log y axis (the paper's Figure 6).

    Args:
        histories: ``{label: costs}`` with costs of shape (iterations + 1,) (the first being
            the initial cost), or one cost sequence.
        ax: Axes to draw on (default: a new figure).
        ylabel: Label of the y axis.
        title: Axes title.

    Returns:
        The matplotlib Axes (log-scaled y; non-positive costs are left out).
    """
    if not isinstance(histories, Mapping):
        histories = {"cost": histories}
    if not histories:
        raise DatasetError("`histories` is empty; expected {label: costs}")
    ax = _new_axes(ax, figsize=(6.0, 4.0))
    for label, costs in histories.items():
        y = _positive(costs, f"histories[{label!r}]")
        ax.plot(np.arange(y.size), y, marker=".", label=str(label))
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(fontsize=8)
    return ax


def _history_series(history: Any) -> dict[str, FloatArray]:
    """``{index name: values per iteration}`` from several history layouts."""
    if isinstance(history, Mapping):
        return {str(k): np.asarray(v, dtype=float).reshape(-1) for k, v in history.items()}
    items = list(history)
    if items and isinstance(items[0], Mapping):
        keys = [k for k in items[0] if all(k in it for it in items)]
        return {str(k): np.array([float(it[k]) for it in items]) for k in keys}
    return {"observability": np.asarray(items, dtype=float).reshape(-1)}


def plot_observability(
    history: Mapping[str, ArrayLike] | Sequence[Mapping[str, float]] | ArrayLike,
    *,
    ax: Any = None,
    log: bool = True,
    title: str | None = "Observability over iterations",
) -> Any:
    """Observability indices (O1 .. O5) per iteration, one line per index.

    Args:
        history: ``{"O1": values, ...}`` with values of shape (n_iterations,), or a sequence
            of per-iteration dicts ``[{"O1": .., "O2": ..}, ...]``, or one sequence of values
            (the indices are dimensionless ratios of singular values, O1 as a log).
        ax: Axes to draw on (default: a new figure).
        log: Log-scale the y axis (the indices span decades).
        title: Axes title.

    Returns:
        The matplotlib Axes.
    """
    series = _history_series(history)
    if not series:
        raise DatasetError("`history` holds no observability values")
    ax = _new_axes(ax, figsize=(6.0, 4.0))
    for name, y in series.items():
        ax.plot(np.arange(y.size), np.where(y > 0, y, np.nan) if log else y, marker=".", label=name)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("index value")
    ax.grid(True, which="both", alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(fontsize=8)
    return ax


def plot_residuals(
    before: ArrayLike,
    after: ArrayLike,
    component_names: Sequence[str],
    *,
    scale: float = 1.0,
    unit: str = "m",
    bins: int = 30,
    fig: Any = None,
    title: str | None = "Residuals before and after calibration",
) -> Any:
    """Histograms of each residual component before and after, and the per-sample norm.

    Args:
        before: Residuals (measured - predicted) with the nominal model, shape (M, c).
        after: Residuals with the calibrated model, shape (M', c) (e.g. another data set).
        component_names: Names of the c components (``"x", "y", "z"``, ...).
        scale: Factor applied to the values before plotting (``1e3`` for mm).
        unit: Unit label of the scaled values.
        bins: Number of histogram bins.
        fig: A matplotlib Figure to draw on (default: a new one).
        title: Figure title.

    Returns:
        The Figure: c histogram panels (two histograms each, ``before`` in grey, ``after``
        in orange), then a panel with the error norm per sample (one line each).
    """
    b = np.asarray(before, dtype=float)
    a = np.asarray(after, dtype=float)
    names = [str(s) for s in component_names]
    for arr, label in ((b, "before"), (a, "after")):
        if arr.ndim == 1:
            raise DatasetError(f"`{label}` must have shape (M, {len(names)}), got {arr.shape}")
        if arr.ndim != 2 or arr.shape[1] != len(names):
            raise DatasetError(
                f"`{label}` has shape {arr.shape} but there are {len(names)} component names"
            )
    if fig is None:
        from matplotlib.figure import Figure

        c = len(names)
        fig = Figure(figsize=(3.0 * min(c, 3) + 0.5, 2.6 * (int(np.ceil(c / 3)) + 1)))
        fig.set_layout_engine("constrained")
    c = len(names)
    ncols = min(c, 3)
    nrows = int(np.ceil(c / ncols)) + 1
    gs = fig.add_gridspec(nrows, ncols)
    for k, name in enumerate(names):
        ax = fig.add_subplot(gs[k // ncols, k % ncols])
        vb, va = scale * b[:, k], scale * a[:, k]
        both = np.concatenate([vb, va])
        both = both[np.isfinite(both)]
        edges = np.histogram_bin_edges(both if both.size else [0.0, 1.0], bins=bins)
        ax.hist(vb, bins=edges, color="0.6", alpha=0.7, label="before")
        ax.hist(va, bins=edges, color="tab:orange", alpha=0.7, label="after")
        ax.set_xlabel(f"{name} [{unit}]")
        ax.set_ylabel("count")
        if k == 0:
            ax.legend(fontsize=7)
    ax = fig.add_subplot(gs[nrows - 1, :])
    nb = scale * np.linalg.norm(b, axis=1)
    na = scale * np.linalg.norm(a, axis=1)
    ax.plot(np.arange(nb.size), nb, color="0.45", linewidth=0.9, label="before", gid="norm-before")
    ax.plot(
        np.arange(na.size), na, color="tab:orange", linewidth=0.9, label="after", gid="norm-after"
    )
    ax.set_xlabel("sample")
    ax.set_ylabel(f"error norm [{unit}]")
    ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return fig


def plot_robot(
    model: Any,
    q: ArrayLike | None = None,
    *,
    ax: Any = None,
    color: str = "tab:orange",
    label: str | None = None,
    triad_scale: float | None = None,
    triads: bool = True,
) -> Any:
    """The DH structure in 3-D at one configuration (the paper's Figure 3b).

    Links are lines between the origins of DH frames 0..n and the tool; each frame gets
    a small x/y/z triad (red, green, blue). Call it twice on the same ``ax`` to compare
    two models.

    Args:
        model: A :class:`~kalibrot_pin.dh.DHModel`.
        q: Joint values, shape (n,) [rad, m] (default zeros).
        ax: A 3-D Axes (default: a new figure with one).
        color: Colour of the links.
        label: Legend label of the links (default ``model.name``).
        triad_scale: Triad length [m] (default 8 % of the robot's reach).
        triads: Draw the frame triads.

    Returns:
        The 3-D Axes. The link line (gid ``"links"``) holds the n + 2 origins.
    """
    from kalibrot_pin.kinematics import as_configurations, forward_kinematics

    qq = np.zeros((1, model.n_joints)) if q is None else as_configurations(model, q)
    if qq.shape[0] != 1:
        raise DatasetError(f"`q` must be one configuration (n,), got shape {qq.shape}")
    fk = forward_kinematics(model, qq, frames=True)
    assert fk.frames is not None
    frames = np.concatenate([fk.frames[0], fk.transforms()[:1]], axis=0)  # (n + 2, 4, 4)
    origins = frames[:, :3, 3]
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(6.0, 6.0), layout="constrained")
        ax = fig.add_subplot(projection="3d")
    ax.plot(
        origins[:, 0], origins[:, 1], origins[:, 2], "-o", color=color, markersize=3,
        linewidth=2.0, label=label if label is not None else model.name, gid="links",
    )  # fmt: skip
    reach = float(np.max(np.linalg.norm(origins - origins[0], axis=1)))
    s = triad_scale if triad_scale is not None else max(0.08 * reach, 1e-3)
    if triads:
        for T in frames:
            for j, c in enumerate(("tab:red", "tab:green", "tab:blue")):
                end = T[:3, 3] + s * T[:3, j]
                ax.plot(*np.stack([T[:3, 3], end]).T, color=c, linewidth=1.0, gid="triad")
    _equal_3d(ax, origins)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(fontsize=8)
    return ax


def _equal_3d(ax: Any, points: FloatArray) -> None:
    """Equal scale on the three axes, covering ``points`` (and what the axes already show)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    if ax.has_data() and getattr(ax, "_kalibrot_box", None) is not None:
        plo, phi = ax._kalibrot_box
        lo, hi = np.minimum(lo, plo), np.maximum(hi, phi)
    ax._kalibrot_box = (lo, hi)
    center = 0.5 * (lo + hi)
    half = max(0.5 * float(np.max(hi - lo)), 1e-3) * 1.1
    ax.set_xlim(center[0] - half, center[0] + half)
    ax.set_ylim(center[1] - half, center[1] + half)
    ax.set_zlim(center[2] - half, center[2] + half)
    with contextlib.suppress(AttributeError):  # matplotlib < 3.3
        ax.set_box_aspect((1.0, 1.0, 1.0))


def save_figure(
    fig: Any,
    path_without_ext: str | os.PathLike[str],
    *,
    formats: Sequence[str] = ("png", "svg"),
    dpi: int = 120,
    force: bool = True,
) -> list[Path]:
    """Save a figure (or the figure of an Axes) as PNG and SVG, each written atomically.

    Args:
        fig: A matplotlib Figure, or an Axes (its figure is saved).
        path_without_ext: Output path without extension, e.g. ``"out/parameters"``.
        formats: File formats (extensions) to write.
        dpi: Resolution of raster formats.
        force: Overwrite existing files (False: raise :class:`OutputError`).

    Returns:
        The written paths, one per format.
    """
    figure = getattr(fig, "figure", None) if not hasattr(fig, "savefig") else fig
    if figure is None or not hasattr(figure, "savefig"):
        raise OutputError(f"`fig` must be a matplotlib Figure or Axes, got {type(fig).__name__}")
    base = Path(path_without_ext)
    if base.suffix.lower().lstrip(".") in {f.lower() for f in formats}:
        base = base.with_suffix("")
    targets = [base.with_name(f"{base.name}.{fmt}") for fmt in formats]
    if not force:
        existing = [str(t) for t in targets if t.exists()]
        if existing:
            raise OutputError(f"output file(s) exist: {existing}; pass force=True to overwrite")
    base.parent.mkdir(parents=True, exist_ok=True)
    written = []
    engine = figure.get_layout_engine()
    try:
        for fmt, target in zip(formats, targets, strict=True):
            with atomic_output(target, force=True) as (fd, tmp):
                os.close(fd)
                figure.savefig(tmp, format=fmt, dpi=dpi)
            written.append(target)
            if engine is not None:  # the layout is done: do not redo it for every format
                figure.set_layout_engine("none")
    finally:
        if engine is not None:
            figure.set_layout_engine(engine)
    return written


__all__ = [
    "parameter_group",
    "plot_convergence",
    "plot_identification_matrix",
    "plot_observability",
    "plot_parameter_errors",
    "plot_parameters",
    "plot_residuals",
    "plot_robot",
    "save_figure",
]

"""How the fit went: cost (the paper's Figure 6) and observability per iteration, residuals."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.plots._figure import FloatArray, _new_axes, _vector


def _integer_ticks(ax: Any) -> None:
    """Whole numbers only on the x axis (iterations)."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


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
    _integer_ticks(ax)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(fontsize=8)
    return ax


_OBSERVABILITY_KEYS: tuple[str, ...] = ("log_o1", "o2", "o3", "o4")
"""The indices drawn from a calibration's history (``ObservabilityIndices`` attributes)."""


def _history_series(history: Any) -> tuple[FloatArray | None, dict[str, FloatArray]]:
    """(x values or None, ``{index name: values per iteration}``) from several layouts."""
    if isinstance(history, Mapping):
        return None, {str(k): np.asarray(v, dtype=float).reshape(-1) for k, v in history.items()}
    items = list(history)
    if items and hasattr(items[0], "observability"):  # result.history: IterationRecord's
        return _record_series(items)
    if items and all(hasattr(it, "o3") for it in items):  # ObservabilityIndices
        return None, _index_series(items)
    if items and isinstance(items[0], Mapping):
        return None, _dict_series(items)
    return None, {"observability": np.asarray(items, dtype=float).reshape(-1)}


def _index_series(indices: Sequence[Any]) -> dict[str, FloatArray]:
    """``{key: values}`` of the drawn indices of a sequence of ``ObservabilityIndices``."""
    return {k: np.array([float(getattr(it, k)) for it in indices]) for k in _OBSERVABILITY_KEYS}


def _record_series(records: Sequence[Any]) -> tuple[FloatArray, dict[str, FloatArray]]:
    """Iteration numbers and indices of the ``IterationRecord``'s that have indices."""
    kept = [it for it in records if getattr(it, "observability", None) is not None]
    x = np.array([float(getattr(it, "iteration", k + 1)) for k, it in enumerate(kept)])
    return x, _index_series([it.observability for it in kept])


def _dict_series(items: Sequence[Mapping[Any, Any]]) -> dict[str, FloatArray]:
    """``{key: values}`` of per-iteration dicts, for the keys every dict has."""
    keys = [k for k in items[0] if all(k in it for it in items)]
    return {str(k): np.array([float(it[k]) for it in items]) for k in keys}


def plot_observability(
    history: Sequence[Any] | Mapping[str, ArrayLike] | Sequence[Mapping[str, float]] | ArrayLike,
    *,
    ax: Any = None,
    log: bool = True,
    title: str | None = "Observability over iterations",
) -> Any:
    """Observability indices (O1 .. O5) per iteration, one line per index.

    Args:
        history: A calibration's ``result.history`` (its ``IterationRecord``'s: the lines
            are ``log_o1``, ``o2``, ``o3``, ``o4`` over the iteration numbers; iterations
            without indices are left out), a sequence of ``ObservabilityIndices``,
            ``{"O1": values, ...}`` with values of shape (n_iterations,), a sequence of
            per-iteration dicts ``[{"O1": .., "O2": ..}, ...]``, or one sequence of values
            (the indices are dimensionless ratios of singular values, O1 as a log).
        ax: Axes to draw on (default: a new figure).
        log: Log-scale the y axis (the indices span decades; non-positive values, such as a
            negative ``log_o1``, are then not drawn).
        title: Axes title.

    Returns:
        The matplotlib Axes.

    Raises:
        DatasetError: ``history`` holds no observability values.
    """
    x, series = _history_series(history)
    if not series or all(y.size == 0 for y in series.values()):
        raise DatasetError("`history` holds no observability values")
    ax = _new_axes(ax, figsize=(6.0, 4.0))
    for name, y in series.items():
        xs = np.arange(y.size) if x is None else x
        drawn = np.isfinite(y) & (y > 0) if log else np.isfinite(y)  # o2 is inf at rank loss
        ax.plot(xs, np.where(drawn, y, np.nan), marker=".", label=name)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("iteration")
    _integer_ticks(ax)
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
    units: Sequence[tuple[float, str]] | None = None,
    held_out: ArrayLike | None = None,
    bins: int = 30,
    fig: Any = None,
    title: str | None = "Residuals before and after calibration",
) -> Any:
    """Histograms of each residual component before and after calibration, in its unit.

    Args:
        before: Residuals (measured - predicted) with the nominal model, shape (M, c).
        after: Residuals with the calibrated model, shape (M', c) (e.g. another data set).
        component_names: Names of the c components (``"x", "y", "z"``, ...).
        scale: Factor applied to every component before plotting (``1e3`` for mm).
        unit: Unit label of the scaled values.
        units: Per component ``(scale, unit)`` (c entries, e.g. ``(1e3, "mm")`` for ``x``
            and ``(57.3, "deg")`` for ``rx``), instead of ``scale`` and ``unit``.
        held_out: Optional residuals of the calibrated model on held-out data, shape
            (M'', c): a third histogram (blue outline, gid ``"held-out"``), scaled to the
            count of ``after`` so that the two shapes compare.
        bins: Number of histogram bins.
        fig: A matplotlib Figure to draw on (default: a new one).
        title: Figure title.

    Returns:
        The Figure: c panels, each with step histograms over the same bins (``before``
        in grey, gid ``"before"``; ``after`` in orange, gid ``"after"``; ``held_out``).
    """
    b = np.asarray(before, dtype=float)
    a = np.asarray(after, dtype=float)
    h = None if held_out is None else np.asarray(held_out, dtype=float)
    names = [str(s) for s in component_names]
    for arr, label in ((b, "before"), (a, "after"), (h, "held_out")):
        _check_residuals(arr, label, len(names))
    per = [(float(scale), str(unit))] * len(names) if units is None else list(units)
    if len(per) != len(names):
        raise DatasetError(f"`units` has {len(per)} entries for {len(names)} components")
    fig, gs, ncols = _panel_grid(fig, len(names))
    for k, name in enumerate(names):
        ax = fig.add_subplot(gs[k // ncols, k % ncols])
        f, u = per[k]
        _residual_histograms(ax, f * b[:, k], f * a[:, k], None if h is None else f * h[:, k], bins)
        ax.set_xlabel(f"{name} [{u}]")
        ax.set_ylabel("count")
        if k == 0:
            ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return fig


def _panel_grid(fig: Any, c: int) -> tuple[Any, Any, int]:
    """The figure (a new one when None), a grid for ``c`` panels three a row, its columns."""
    ncols = min(c, 3)
    nrows = int(np.ceil(c / ncols))
    if fig is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(3.0 * ncols + 0.5, 2.3 * nrows + 0.5))
        fig.set_layout_engine("constrained")
    return fig, fig.add_gridspec(nrows, ncols), ncols


def _check_residuals(arr: FloatArray | None, label: str, c: int) -> None:
    """Refuse residuals (when given) that are not of shape (M, c)."""
    if arr is None:
        return
    if arr.ndim == 1:
        raise DatasetError(f"`{label}` must have shape (M, {c}), got {arr.shape}")
    if arr.ndim != 2 or arr.shape[1] != c:
        raise DatasetError(f"`{label}` has shape {arr.shape} but there are {c} component names")


def _residual_histograms(
    ax: Any, vb: FloatArray, va: FloatArray, vh: FloatArray | None, bins: int
) -> None:
    """One component's step histograms over common bins: before, after, held-out.

    The held-out counts are scaled to the number of ``after`` values; non-finite values are
    left out.
    """
    both = np.concatenate([vb, va] + ([] if vh is None else [vh]))
    both = both[np.isfinite(both)]
    edges = np.histogram_bin_edges(both if both.size else [0.0, 1.0], bins=bins)
    hb, _ = np.histogram(vb[np.isfinite(vb)], bins=edges)
    ha, _ = np.histogram(va[np.isfinite(va)], bins=edges)
    ax.stairs(hb, edges, color="0.5", fill=True, alpha=0.5, label="before", gid="before")
    ax.stairs(ha, edges, color="tab:orange", linewidth=1.5, label="after", gid="after")
    if vh is not None:
        hh, _ = np.histogram(vh[np.isfinite(vh)], bins=edges)
        ratio = va.shape[0] / max(vh.shape[0], 1)
        ax.stairs(hh * ratio, edges, color="tab:blue", linewidth=1.0, linestyle="--",
                  label="held-out, after", gid="held-out")  # fmt: skip


def plot_configuration_errors(
    errors: ArrayLike,
    sigma: float | None = None,
    *,
    scale: float = 1e3,
    unit: str = "mm",
    dof: int = 3,
    ax: Any = None,
    xlabel: str = "held-out configuration",
    ylabel: str = "position error",
    title: str | None = "Error per held-out configuration against the noise level",
) -> Any:
    """The error of each configuration, against what the sensor's noise alone would give.

    With a noise level ``sigma`` per coordinate, a pure-noise error of ``dof`` coordinates
    has RMS ``sqrt(dof) sigma`` (solid line, gid ``"noise-rms"``) and stays below
    ``sigma sqrt(chi2_dof(0.95))`` in 95 % of the configurations (dashed, gid
    ``"noise-95"``); configurations above that line are drawn in red (gid ``"above"``).

    Args:
        errors: Error per configuration (M,) [m or rad], e.g. the distance between the
            measured and the predicted point.
        sigma: Noise level per coordinate [same unit] (None: no noise lines).
        scale: Factor to the plotted unit (``1e3``: m -> mm).
        unit: The plotted unit.
        dof: Coordinates per error (3 for a point; ``3 K`` for the RMS of K markers, which
            is then ``sqrt(chi2_3K / K)``-distributed: pass ``dof=3 * K`` and the RMS).
        ax: Axes to draw on (default: a new figure).
        xlabel: Label of the x axis.
        ylabel: Label of the y axis (the unit is appended).
        title: Axes title.

    Returns:
        The matplotlib Axes.
    """
    e = _vector(errors, "errors")
    assert e is not None
    ax = _new_axes(ax, figsize=(6.0, 3.2))
    x = np.arange(1, e.size + 1)
    y = scale * e
    above = np.zeros(e.size, dtype=bool)
    if sigma is not None and np.isfinite(sigma) and sigma > 0:
        per = 3 if dof % 3 == 0 else 1
        k = max(dof // per, 1)
        rms = scale * sigma * np.sqrt(per)
        if dof < 1:
            raise DatasetError(f"plot_configuration_errors needs dof >= 1, got dof={dof}")
        from scipy.stats import chi2  # here, not at the top: scipy.stats takes ~0.5 s to import

        q95 = scale * sigma * np.sqrt(float(chi2.ppf(0.95, dof)) / k)
        ax.axhline(rms, color="tab:green", linewidth=1.2, gid="noise-rms",
                   label=f"noise RMS ({rms:.3g} {unit})")  # fmt: skip
        ax.axhline(q95, color="tab:green", linestyle="--", linewidth=1.0, gid="noise-95",
                   label="95 % of pure noise below")  # fmt: skip
        above = y > q95
    ax.plot(x[~above], y[~above], ".", color="tab:orange", markersize=4, gid="below",
            label="configurations")  # fmt: skip
    if above.any():
        ax.plot(x[above], y[above], ".", color="tab:red", markersize=6, gid="above",
                label=f"{int(above.sum())} above the 95 % line")  # fmt: skip
    _integer_ticks(ax)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(f"{ylabel} [{unit}]")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(fontsize=7, loc="upper right")
    return ax


def plot_singular_values(
    values: ArrayLike,
    threshold: float | None = None,
    *,
    ax: Any = None,
    title: str | None = "What the data can see: singular values",
) -> Any:
    """Singular values of the column-scaled identification Jacobian as bars (log scale).

    One bar per direction in parameter space, largest first. Bars below ``threshold`` (the
    rank threshold) are directions the data cannot see (red, gid ``"unseen"``); the others
    are orange (gid ``"seen"``).

    Args:
        values: Singular values (N,) (dimensionless: each Jacobian column scaled to norm 1).
        threshold: Rank threshold (dashed line, gid ``"threshold"``), or None.
        ax: Axes to draw on (default: a new figure).
        title: Axes title.

    Returns:
        The matplotlib Axes.
    """
    s = _vector(values, "values")
    assert s is not None
    ax = _new_axes(ax, figsize=(6.0, 3.2))
    x = np.arange(1, s.size + 1)
    floor = max(float(np.min(s[s > 0])) * 0.3 if np.any(s > 0) else 1e-16, 1e-16)
    shown = np.maximum(s, floor)
    unseen = np.zeros(s.size, dtype=bool) if threshold is None else s <= threshold
    ax.bar(x[~unseen], shown[~unseen], color="tab:orange", gid="seen", label="seen")
    if unseen.any():
        ax.bar(x[unseen], shown[unseen], color="tab:red", gid="unseen",
               label=f"{int(unseen.sum())} not seen")  # fmt: skip
    if threshold is not None and threshold > 0:
        ax.axhline(threshold, color="0.3", linestyle="--", linewidth=1.0, gid="threshold",
                   label="rank threshold")  # fmt: skip
    ax.set_yscale("log")
    _integer_ticks(ax)
    ax.set_xlabel("direction in parameter space (largest first)")
    ax.set_ylabel("singular value (scaled)")
    ax.grid(True, axis="y", which="major", alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(fontsize=7)
    return ax

"""How the fit went: cost (the paper's Figure 6) and observability per iteration, residuals."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.plots._figure import FloatArray, _new_axes, _vector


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


_OBSERVABILITY_KEYS: tuple[str, ...] = ("log_o1", "o2", "o3", "o4")
"""The indices drawn from a calibration's history (``ObservabilityIndices`` attributes)."""


def _history_series(history: Any) -> tuple[FloatArray | None, dict[str, FloatArray]]:
    """(x values or None, ``{index name: values per iteration}``) from several layouts."""
    if isinstance(history, Mapping):
        return None, {str(k): np.asarray(v, dtype=float).reshape(-1) for k, v in history.items()}
    items = list(history)
    if items and hasattr(items[0], "observability"):  # result.history: IterationRecord's
        kept = [it for it in items if getattr(it, "observability", None) is not None]
        x = np.array([float(getattr(it, "iteration", k + 1)) for k, it in enumerate(kept)])
        return x, {
            k: np.array([float(getattr(it.observability, k)) for it in kept])
            for k in _OBSERVABILITY_KEYS
        }
    if items and all(hasattr(it, "o3") for it in items):  # ObservabilityIndices
        return None, {
            k: np.array([float(getattr(it, k)) for it in items]) for k in _OBSERVABILITY_KEYS
        }
    if items and isinstance(items[0], Mapping):
        keys = [k for k in items[0] if all(k in it for it in items)]
        return None, {str(k): np.array([float(it[k]) for it in items]) for k in keys}
    return None, {"observability": np.asarray(items, dtype=float).reshape(-1)}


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

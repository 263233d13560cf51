"""What every figure shares: a new headless Axes, checked input vectors, :func:`save_figure`."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import DatasetError, OutputError
from kalibrot_pin.files import OutputTransaction, joined

FloatArray = NDArray[np.float64]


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


def save_figure(
    fig: Any,
    path_without_ext: str | os.PathLike[str],
    *,
    formats: Sequence[str] = ("png", "svg"),
    dpi: int = 120,
    force: bool = True,
    transaction: OutputTransaction | None = None,
) -> list[Path]:
    """Save a figure (or the figure of an Axes) as PNG and SVG, all files or none.

    Args:
        fig: A matplotlib Figure, or an Axes (its figure is saved).
        path_without_ext: Output path without extension, e.g. ``"out/parameters"`` (its
            folder is created when missing).
        formats: File formats (extensions) to write.
        dpi: Resolution of raster formats.
        force: Overwrite existing files (False: raise :class:`OutputError`).
        transaction: Write within this :class:`~kalibrot_pin.files.OutputTransaction`
            (committed by its owner) instead of on its own.

    Returns:
        The written paths, one per format.

    Raises:
        OutputError: A file exists (without ``force``), is being written by another run, or
            cannot be written.
    """
    figure = _figure_of(fig)
    targets = _targets(Path(path_without_ext), formats)
    with joined(transaction) as tx:
        for target in targets:
            tx.ensure_file(target, force=force, parents=True)
        tx.reserve()
        _write_formats(tx, figure, formats, targets, dpi)
    return targets


def _figure_of(fig: Any) -> Any:
    """The matplotlib Figure itself, or the figure of an Axes."""
    figure = getattr(fig, "figure", None) if not hasattr(fig, "savefig") else fig
    if figure is None or not hasattr(figure, "savefig"):
        raise OutputError(f"`fig` must be a matplotlib Figure or Axes, got {type(fig).__name__}")
    return figure


def _targets(base: Path, formats: Sequence[str]) -> list[Path]:
    """One path per format: ``base`` with the extension (a given one of them dropped first)."""
    if base.suffix.lower().lstrip(".") in {f.lower() for f in formats}:
        base = base.with_suffix("")
    return [base.with_name(f"{base.name}.{fmt}") for fmt in formats]


def _write_formats(
    tx: OutputTransaction, figure: Any, formats: Sequence[str], targets: Sequence[Path], dpi: int
) -> None:
    """Save the figure in each format to the transaction's temporary of its target.

    The layout is computed once: the layout engine is switched off after the first format
    and restored at the end.
    """
    engine = figure.get_layout_engine()
    try:
        for fmt, target in zip(formats, targets, strict=True):
            tmp = tx.temporary(target)
            try:
                figure.savefig(tmp, format=fmt, dpi=dpi)
            except OSError as err:
                raise OutputError(
                    f"output file {target}: cannot be written ({err.strerror or err})"
                ) from err
            if engine is not None:  # the layout is done: do not redo it for every format
                figure.set_layout_engine("none")
    finally:
        if engine is not None:
            figure.set_layout_engine(engine)

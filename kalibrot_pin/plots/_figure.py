"""What every figure shares: a new headless Axes, checked input vectors, :func:`save_figure`."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import DatasetError, OutputError
from kalibrot_pin.files import atomic_output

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

"""The in-memory form of a DH model file: :class:`DHModelSpec`, and the format's name.

A spec is a :class:`~kalibrot_pin.model.dh.DHModel` plus the optional per-parameter bounds and
"estimate" mask of ``kalibrot-pin/dh-model@1`` (the format is described in
:mod:`kalibrot_pin.data.model_file`); :mod:`kalibrot_pin.data.model_file._read` builds one from JSON,
:mod:`kalibrot_pin.data.model_file._write` turns one back into JSON.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import ModelError
from kalibrot_pin.model import DHModel

FloatArray = NDArray[np.float64]
FORMAT = "kalibrot-pin/dh-model@1"


@dataclass(frozen=True, eq=False)
class DHModelSpec:
    """A DH model with optional calibration bounds and estimate mask (from a model file).

    Attributes:
        model: The robot model (SI units).
        lower: Lower bounds of the DH parameters, shape (4 n,), order of ``model.vector``
            (``-inf`` where unbounded), or None when the file gives no bounds.
        upper: Upper bounds, shape (4 n,) (``+inf`` where unbounded), or None.
        estimate: Per DH parameter whether it is estimated (length 4 n), or None when the
            file says nothing (the caller's default applies).
        source: The file the spec came from, for messages (or None).
    """

    model: DHModel
    lower: FloatArray | None = None
    upper: FloatArray | None = None
    estimate: tuple[bool, ...] | None = None
    source: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.model, DHModel):
            raise ModelError(f"`model` must be a DHModel, got {type(self.model).__name__}")
        N = self.model.n_params
        names = self.model.parameter_names
        lo = _bound_vector(self.lower, "lower", N, -math.inf)
        hi = _bound_vector(self.upper, "upper", N, math.inf)
        if lo is not None and hi is not None:
            bad = np.flatnonzero(lo > hi)
            if bad.size:
                k = int(bad[0])
                raise ModelError(f"bound of {names[k]}: lower {lo[k]} is above upper {hi[k]}")
        est = None
        if self.estimate is not None:
            est = tuple(bool(e) for e in np.asarray(self.estimate).reshape(-1))
            if len(est) != N:
                raise ModelError(f"`estimate` must have {N} entries (4 per joint), got {len(est)}")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        object.__setattr__(self, "estimate", est)

    def __repr__(self) -> str:
        extra = []
        if self.lower is not None or self.upper is not None:
            extra.append("bounds")
        if self.estimate is not None:
            extra.append(f"{sum(self.estimate)}/{len(self.estimate)} estimated")
        tail = ", " + ", ".join(extra) if extra else ""
        return f"DHModelSpec({self.model!r}{tail})"


def _bound_vector(value: ArrayLike | None, name: str, N: int, fill: float) -> FloatArray | None:
    if value is None:
        return None
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as err:
        raise ModelError(f"`{name}` bounds must be numeric, got {value!r}") from err
    if arr.shape != (N,):
        raise ModelError(f"`{name}` bounds must have shape ({N},), got {arr.shape}")
    if np.any(np.isnan(arr)):
        raise ModelError(f"`{name}` bounds contain NaN")
    arr = np.where(np.isfinite(arr), arr, np.where(arr > 0, math.inf, -math.inf))
    arr.setflags(write=False)
    return arr


def _joint_param_names(hayati: bool) -> tuple[str, str, str, str]:
    return ("beta" if hayati else "d", "theta", "a", "alpha")

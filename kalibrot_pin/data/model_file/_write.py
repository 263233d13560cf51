"""Writing the DH model JSON: :class:`DHModelSpec` -> JSON object -> file (atomically).

The output is in metres and radians, without NaN or Infinity (open bounds are ``null``);
the format is described in :mod:`kalibrot_pin.data.model_file`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.data.model_file._spec import FORMAT, DHModelSpec, _joint_param_names
from kalibrot_pin.files import OutputTransaction, joined
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel

FloatArray = NDArray[np.float64]


def _json_number(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def _frame_dict(T: FloatArray) -> dict[str, list[float]] | None:
    if np.array_equal(T, np.eye(4)):
        return None
    out: dict[str, list[float]] = {"xyz": [float(v) for v in T[:3, 3]]}
    if abs(T[2, 0]) > 0.999:  # near gimbal lock: rpy loses precision, use a quaternion
        out["quat_xyzw"] = [float(v) for v in se3.quat_from_matrix(T[:3, :3])]
    else:
        out["rpy"] = [float(v) for v in se3.rpy_from_matrix(T[:3, :3])]
    return out


def _bound_arrays(spec: DHModelSpec) -> tuple[FloatArray, FloatArray] | None:
    """The (lower, upper) bounds (4 n,), open where not given; None without any bounds."""
    if spec.lower is None and spec.upper is None:
        return None
    N = spec.model.n_params
    lo = spec.lower if spec.lower is not None else np.full(N, -math.inf)
    hi = spec.upper if spec.upper is not None else np.full(N, math.inf)
    return lo, hi


def _bounds_entry(
    bounds: tuple[FloatArray, FloatArray], i: int, pnames: Sequence[str]
) -> dict[str, list[float | None]]:
    """Joint ``i``'s ``bounds`` object: ``[lo, hi]`` (``null`` when open) per bounded key."""
    lo, hi = bounds
    return {
        key: [_json_number(lo[4 * i + c]), _json_number(hi[4 * i + c])]
        for c, key in enumerate(pnames)
        if math.isfinite(lo[4 * i + c]) or math.isfinite(hi[4 * i + c])
    }


def _estimate_entry(flags: Sequence[bool], pnames: Sequence[str]) -> bool | list[str]:
    """A joint's ``estimate``: true / false when its four flags agree, else the names."""
    if all(flags) or not any(flags):
        return all(flags)
    return [k for k, f in zip(pnames, flags, strict=True) if f]


def _joint_dict(
    model: DHModel,
    i: int,
    bounds: tuple[FloatArray, FloatArray] | None,
    estimate: tuple[bool, ...] | None,
) -> dict[str, Any]:
    """The JSON object of joint ``i`` (metres, radians)."""
    pnames = _joint_param_names(model.hayati[i])
    j: dict[str, Any] = {"name": model.joint_names[i], "type": model.joint_types[i]}
    if model.hayati[i]:
        j["hayati"] = True
    for c, key in enumerate(pnames):
        j[key] = float(model.params[i, c])
    if model.joint_limits is not None:
        j["limits"] = [_json_number(v) for v in model.joint_limits[i]]
    entry = None if bounds is None else _bounds_entry(bounds, i, pnames)
    if entry:
        j["bounds"] = entry
    if estimate is not None:
        j["estimate"] = _estimate_entry(estimate[4 * i : 4 * i + 4], pnames)
    return j


def dh_model_to_dict(
    model: DHModel,
    lower: ArrayLike | None = None,
    upper: ArrayLike | None = None,
    estimate: Sequence[bool] | ArrayLike | None = None,
) -> dict[str, Any]:
    """The JSON object (metres, radians) describing ``model`` and optional bounds / mask.

    Args:
        model: The robot model.
        lower: Lower bounds (4 n,) in ``model.vector`` order, ``-inf`` = none, or None.
        upper: Upper bounds (4 n,), ``+inf`` = none, or None.
        estimate: Estimate mask (4 n,) or None.

    Returns:
        A dict ready for ``json.dump`` (no NaN / Infinity: open bounds are ``null``).
    """
    spec = DHModelSpec(
        model=model,
        lower=lower,  # type: ignore[arg-type]  # validated and converted in __post_init__
        upper=upper,  # type: ignore[arg-type]
        estimate=estimate,  # type: ignore[arg-type]
    )
    bounds = _bound_arrays(spec)
    joints = [_joint_dict(model, i, bounds, spec.estimate) for i in range(model.n_joints)]
    out: dict[str, Any] = {
        "format": FORMAT,
        "name": model.name,
        "convention": model.convention,
        "units": {"length": "m", "angle": "rad"},
    }
    base, tool = _frame_dict(model.base), _frame_dict(model.tool)
    if base is not None:
        out["base"] = base
    if tool is not None:
        out["tool"] = tool
    out["joints"] = joints
    return out


def write_dh_model(
    path: str | os.PathLike[str],
    model: DHModel | DHModelSpec,
    lower: ArrayLike | None = None,
    upper: ArrayLike | None = None,
    estimate: Sequence[bool] | ArrayLike | None = None,
    force: bool = False,
    transaction: OutputTransaction | None = None,
) -> Path:
    """Write a DH model file (atomically; refuses to overwrite without ``force``).

    Args:
        path: Output JSON file.
        model: The model, or a :class:`DHModelSpec` (its bounds and mask are used unless
            given here).
        lower: Lower bounds of the DH parameters, shape (4 n,), in metres and radians (the
            order of ``model.vector``), or None.
        upper: Upper bounds, shape (4 n,), metres and radians, or None.
        estimate: Estimate mask, shape (4 n,) of bools, or None.
        force: Overwrite an existing file (never the spec's own source file).
        transaction: Write within this :class:`~kalibrot_pin.files.OutputTransaction`
            (committed by its owner with the other outputs) instead of on its own.

    Returns:
        The path written.

    Raises:
        OutputError: The file exists without ``force``, is the input, is being written by
            another run, or cannot be written.
        ModelError: Bounds or mask of the wrong length.
    """
    out = Path(path)
    source = None
    if isinstance(model, DHModelSpec):
        source = model.source or None
        lower = model.lower if lower is None else lower
        upper = model.upper if upper is None else upper
        estimate = model.estimate if estimate is None else estimate
        model = model.model
    data = dh_model_to_dict(model, lower, upper, estimate)
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    with joined(transaction) as tx:
        tx.add_inputs([source])
        tx.ensure_file(out, force=force, parents=True)
        tx.write_text(out, text)
    return out

"""Reading the DH model JSON: text or a parsed object -> :class:`DHModelSpec`.

Every entry is checked before the model is built; unknown keys are errors (with a "did you
mean" hint) and every message names the file, the joint (index and name) and the key. The
format is described in :mod:`kalibrot_pin.data.model_file`.
"""

from __future__ import annotations

import difflib
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.data.json_file import loads_json, read_json
from kalibrot_pin.data.model_file._spec import FORMAT, DHModelSpec, _joint_param_names
from kalibrot_pin.exceptions import ModelError
from kalibrot_pin.geometry import se3
from kalibrot_pin.model import DHModel, parse_joint_types

FloatArray = NDArray[np.float64]
_FORMAT_PREFIX = "kalibrot-pin/dh-model@"
_LENGTHS = {"m": 1.0, "mm": 1e-3}
_ANGLES = {"rad": 1.0, "deg": math.pi / 180.0}
_TOP_KEYS = ("format", "name", "convention", "units", "base", "tool", "joints", "description")
_JOINT_KEYS = (
    "name", "type", "hayati", "d", "beta", "theta", "a", "alpha", "limits", "bounds", "estimate",
)  # fmt: skip
_FRAME_KEYS = ("xyz", "rpy", "quat_xyzw")
_LENGTH_PARAMS = ("d", "a")


class _Ctx:
    """Error-message prefix builder: ``file: joints[2] ('elbow'): 'alpha' ...``."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, message: str) -> ModelError:
        sep = ": " if where else ""
        return ModelError(f"{self.source}: {where}{sep}{message}")


def _describe(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _unknown_keys(ctx: _Ctx, where: str, obj: Mapping[str, Any], allowed: Sequence[str]) -> None:
    unknown = [k for k in obj if k not in allowed]
    if unknown:
        hints = []
        for k in unknown:
            close = difflib.get_close_matches(str(k), allowed, n=1)
            hints.append(f"{k!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        raise ctx.fail(
            where, f"unknown key(s) {', '.join(hints)}; allowed keys: {', '.join(allowed)}"
        )


def _number(ctx: _Ctx, where: str, key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ctx.fail(where, f"{key!r} must be a number, got {_describe(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise ctx.fail(where, f"{key!r} must be finite, got {value!r}")
    return v


def _numbers(
    ctx: _Ctx, where: str, key: str, value: object, n: int, allow_null: bool = False
) -> list[float | None]:
    if not isinstance(value, list) or len(value) != n:
        raise ctx.fail(where, f"{key!r} must be a list of {n} numbers, got {_describe(value)}")
    out: list[float | None] = []
    for i, v in enumerate(value):
        if v is None and allow_null:
            out.append(None)
        else:
            out.append(_number(ctx, where, f"{key}[{i}]", v))
    return out


def _frame(ctx: _Ctx, key: str, value: object, length: float, angle: float) -> FloatArray:
    if value is None:
        return np.eye(4)
    if not isinstance(value, dict):
        raise ctx.fail(
            key, f"must be an object {{'xyz': [...], 'rpy': [...]}} or null, got {_describe(value)}"
        )
    _unknown_keys(ctx, key, value, _FRAME_KEYS)
    if "rpy" in value and "quat_xyzw" in value:
        raise ctx.fail(key, "give either 'rpy' or 'quat_xyzw', not both")
    xyz = np.array(_numbers(ctx, key, "xyz", value.get("xyz", [0, 0, 0]), 3), dtype=float)
    T = np.eye(4)
    T[:3, 3] = xyz * length
    if "quat_xyzw" in value:
        quat = np.array(_numbers(ctx, key, "quat_xyzw", value["quat_xyzw"], 4), dtype=float)
        norm = math.hypot(*quat.tolist())
        if abs(norm - 1.0) > 1e-6:
            raise ctx.fail(key, f"'quat_xyzw' must be a unit quaternion, got norm {norm:.9g}")
        T[:3, :3] = se3.matrix_from_quat(quat)
    elif "rpy" in value:
        rpy = np.array(_numbers(ctx, key, "rpy", value["rpy"], 3), dtype=float)
        T[:3, :3] = se3.matrix_from_rpy(rpy * angle)
    return T


def _units(ctx: _Ctx, value: object) -> tuple[float, float]:
    if value is None:
        return 1.0, 1.0
    if not isinstance(value, dict):
        raise ctx.fail(
            "units",
            f"must be an object like {{'length': 'm', 'angle': 'rad'}}, got {_describe(value)}",
        )
    _unknown_keys(ctx, "units", value, ("length", "angle"))
    length = value.get("length", "m")
    angle = value.get("angle", "rad")
    if not isinstance(length, str) or length not in _LENGTHS:
        raise ctx.fail(
            "units", f"'length' must be one of {tuple(_LENGTHS)}, got {_describe(length)}"
        )
    if not isinstance(angle, str) or angle not in _ANGLES:
        raise ctx.fail("units", f"'angle' must be one of {tuple(_ANGLES)}, got {_describe(angle)}")
    return _LENGTHS[length], _ANGLES[angle]


def _check_format(ctx: _Ctx, fmt: object) -> None:
    """Refuse a ``format`` other than :data:`FORMAT` (naming an unknown version)."""
    if fmt == FORMAT:
        return
    if isinstance(fmt, str) and fmt.startswith(_FORMAT_PREFIX):
        raise ctx.fail("format", f"unsupported version {fmt!r}; this reader knows {FORMAT!r}")
    raise ctx.fail("format", f"expected {FORMAT!r}, got {_describe(fmt)}")


def _model_name(ctx: _Ctx, data: Mapping[str, Any]) -> str:
    """The model's ``name`` (``"robot"`` by default); ``description`` must be a string."""
    name = data.get("name", "robot")
    if not isinstance(name, str) or not name:
        raise ctx.fail("name", f"must be a non-empty string, got {_describe(name)}")
    if "description" in data and not isinstance(data["description"], str):
        raise ctx.fail("description", f"must be a string, got {_describe(data['description'])}")
    return name


def _convention(ctx: _Ctx, value: object) -> str:
    """The DH convention: ``"standard"`` or ``"modified"``."""
    if value not in ("standard", "modified"):
        raise ctx.fail("convention", f"must be 'standard' or 'modified', got {_describe(value)}")
    return str(value)


@dataclass(frozen=True)
class _Joint:
    """One checked entry of ``joints``, in SI units."""

    name: str
    type: str
    hayati: bool
    params: list[float]
    """The four DH parameters in :func:`_joint_param_names` order."""
    limits: tuple[float, float] | None
    bounds: dict[int, tuple[float, float]]
    """Parameter index (0..3) -> (lower, upper) bounds, for the bounded parameters."""
    estimate: list[bool] | None


def _joint_name(ctx: _Ctx, where: str, value: object, i: int, names: list[str]) -> str:
    """The joint's name (``q{i + 1}`` by default), unique among ``names`` (the previous ones)."""
    if value is None:
        value = f"q{i + 1}"
    if not isinstance(value, str) or not value.strip():
        raise ctx.fail(where, f"'name' must be a non-empty string, got {_describe(value)}")
    if value in names:
        raise ctx.fail(where, f"'name' {value!r} is already used by joints[{names.index(value)}]")
    return value


def _joint_type(ctx: _Ctx, where: str, value: object) -> str:
    """``"revolute"`` or ``"prismatic"`` (the spellings :func:`parse_joint_types` accepts)."""
    try:
        jtype = parse_joint_types([value])[0] if isinstance(value, str) else ""
    except ModelError:
        jtype = ""
    if not jtype:
        raise ctx.fail(where, f"'type' must be 'revolute' or 'prismatic', got {_describe(value)}")
    return jtype


def _hayati(ctx: _Ctx, where: str, value: object, jtype: str) -> bool:
    """Whether the link is a Hayati link (revolute joints only)."""
    if not isinstance(value, bool):
        raise ctx.fail(where, f"'hayati' must be true or false, got {_describe(value)}")
    if value and jtype != "revolute":
        raise ctx.fail(where, "'hayati': true needs a revolute joint")
    return value


def _scale(key: str, length: float, angle: float) -> float:
    """The unit factor of DH parameter ``key``: a length (``d``, ``a``) or an angle."""
    return length if key in _LENGTH_PARAMS else angle


def _dh_params(
    ctx: _Ctx, where: str, joint: Mapping[str, Any], hayati: bool, length: float, angle: float
) -> list[float]:
    """The joint's four DH parameters in SI units (``d`` or, for Hayati, ``beta`` first)."""
    pnames = _joint_param_names(hayati)
    wrong = "d" if hayati else "beta"
    if wrong in joint:
        why = "a Hayati link has 'beta' instead of 'd'" if hayati else "'beta' needs 'hayati': true"
        raise ctx.fail(where, f"unexpected key {wrong!r}: {why}")
    params = []
    for key in pnames:
        if key not in joint:
            raise ctx.fail(where, f"missing key {key!r} (expected {', '.join(pnames)})")
        params.append(_number(ctx, where, key, joint[key]) * _scale(key, length, angle))
    return params


def _interval(pair: list[float | None], scale: float) -> tuple[float, float]:
    """(lower, upper) of a ``[lo, hi]`` pair in SI units; ``null`` is open."""
    lo = -math.inf if pair[0] is None else pair[0] * scale
    hi = math.inf if pair[1] is None else pair[1] * scale
    return lo, hi


def _limits(ctx: _Ctx, where: str, value: object, scale: float) -> tuple[float, float] | None:
    """The joint's ``limits`` in SI units, or None when not given."""
    if value is None:
        return None
    lim = _numbers(ctx, where, "limits", value, 2, allow_null=True)
    lo, hi = _interval(lim, scale)
    if lo > hi:
        raise ctx.fail(where, f"'limits' lower {lim[0]} is above upper {lim[1]}")
    return lo, hi


def _bounds(
    ctx: _Ctx, where: str, value: object, pnames: Sequence[str], length: float, angle: float
) -> dict[int, tuple[float, float]]:
    """The joint's parameter ``bounds`` in SI units, by parameter index (empty: none)."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ctx.fail(
            where, f"'bounds' must be an object like {{'a': [lo, hi]}}, got {_describe(value)}"
        )
    _unknown_keys(ctx, f"{where}: 'bounds'", value, pnames)
    out = {}
    for key, b in value.items():
        pair = _numbers(ctx, where, f"bounds.{key}", b, 2, allow_null=True)
        lo, hi = _interval(pair, _scale(key, length, angle))
        if lo > hi:
            raise ctx.fail(where, f"'bounds.{key}' lower {pair[0]} is above upper {pair[1]}")
        out[pnames.index(key)] = (lo, hi)
    return out


def _estimate(ctx: _Ctx, where: str, value: object, pnames: Sequence[str]) -> list[bool] | None:
    """The joint's ``estimate`` flags (4), or None when not given."""
    if value is None:
        return None
    if isinstance(value, bool):
        return [value] * 4
    if isinstance(value, list) and all(isinstance(k, str) for k in value):
        _unknown_keys(ctx, f"{where}: 'estimate'", {k: None for k in value}, pnames)
        if len(set(value)) != len(value):
            raise ctx.fail(where, f"'estimate' repeats a name: {value}")
        return [k in value for k in pnames]
    raise ctx.fail(
        where,
        f"'estimate' must be true, false or a list of parameter names from "
        f"{list(pnames)}, got {_describe(value)}",
    )


def _joint(
    ctx: _Ctx, i: int, joint: object, names: list[str], length: float, angle: float
) -> _Joint:
    """Entry ``i`` of ``joints``, checked (``names``: the names of the previous entries)."""
    jname = joint.get("name") if isinstance(joint, dict) else None
    where = f"joints[{i}]" + (f" ({jname!r})" if isinstance(jname, str) else "")
    if not isinstance(joint, dict):
        raise ctx.fail(where, f"must be an object, got {_describe(joint)}")
    _unknown_keys(ctx, where, joint, _JOINT_KEYS)
    name = _joint_name(ctx, where, jname, i, names)
    jtype = _joint_type(ctx, where, joint.get("type", "revolute"))
    hay = _hayati(ctx, where, joint.get("hayati", False), jtype)
    pnames = _joint_param_names(hay)
    params = _dh_params(ctx, where, joint, hay, length, angle)
    jscale = length if jtype == "prismatic" else angle
    return _Joint(
        name=name,
        type=jtype,
        hayati=hay,
        params=params,
        limits=_limits(ctx, where, joint.get("limits"), jscale),
        bounds=_bounds(ctx, where, joint.get("bounds"), pnames, length, angle),
        estimate=_estimate(ctx, where, joint.get("estimate"), pnames),
    )


def _joints(ctx: _Ctx, value: object, length: float, angle: float) -> list[_Joint]:
    """The checked entries of ``joints`` (a non-empty list, unique names)."""
    if not isinstance(value, list) or not value:
        raise ctx.fail(
            "joints", f"must be a non-empty list of joint objects, got {_describe(value)}"
        )
    out: list[_Joint] = []
    names: list[str] = []
    for i, joint in enumerate(value):
        out.append(_joint(ctx, i, joint, names, length, angle))
        names.append(out[-1].name)
    return out


def _joint_limits(joints: Sequence[_Joint]) -> FloatArray | None:
    """The joint limits (n, 2), open where a joint gives none; None when no joint does."""
    if all(j.limits is None for j in joints):
        return None
    return np.array([(-math.inf, math.inf) if j.limits is None else j.limits for j in joints])


def _parameter_bounds(joints: Sequence[_Joint]) -> tuple[FloatArray, FloatArray] | None:
    """The (lower, upper) bounds (4 n,) of the DH parameters; None when no joint has any."""
    if not any(j.bounds for j in joints):
        return None
    lower = np.full(4 * len(joints), -math.inf)
    upper = np.full(4 * len(joints), math.inf)
    for i, j in enumerate(joints):
        for c, (lo, hi) in j.bounds.items():
            lower[4 * i + c], upper[4 * i + c] = lo, hi
    return lower, upper


def _estimate_mask(joints: Sequence[_Joint]) -> tuple[bool, ...] | None:
    """The estimate mask (4 n,), True where a joint says nothing; None when none does."""
    if all(j.estimate is None for j in joints):
        return None
    return tuple(f for j in joints for f in (j.estimate or [True] * 4))


def dh_model_from_dict(data: object, source: str = "<dict>") -> DHModelSpec:
    """Build a :class:`DHModelSpec` from the parsed JSON of a model file.

    Args:
        data: The decoded JSON object (a dict, see the module docstring).
        source: Name used in error messages.

    Returns:
        The model (SI units) with its bounds and estimate mask (None when absent).

    Raises:
        ModelError: Any malformed or unknown entry, naming the source, joint and key.
    """
    ctx = _Ctx(source)
    if not isinstance(data, dict):
        raise ctx.fail("", f"expected a JSON object at the top level, got {type(data).__name__}")
    _unknown_keys(ctx, "", data, _TOP_KEYS)
    _check_format(ctx, data.get("format"))
    name = _model_name(ctx, data)
    convention = _convention(ctx, data.get("convention", "standard"))
    length, angle = _units(ctx, data.get("units"))
    joints = _joints(ctx, data.get("joints"), length, angle)
    base = _frame(ctx, "base", data.get("base"), length, angle)
    tool = _frame(ctx, "tool", data.get("tool"), length, angle)
    bounds = _parameter_bounds(joints)
    try:
        model = DHModel(
            params=np.array([j.params for j in joints]),
            joint_types=tuple(j.type for j in joints),
            convention=convention,
            hayati=tuple(j.hayati for j in joints),
            base=base,
            tool=tool,
            joint_names=tuple(j.name for j in joints),
            joint_limits=_joint_limits(joints),
            name=name,
        )
        return DHModelSpec(
            model=model,
            lower=None if bounds is None else bounds[0],
            upper=None if bounds is None else bounds[1],
            estimate=_estimate_mask(joints),
            source=source,
        )
    except ModelError as err:
        raise ModelError(f"{source}: {err}") from err


def read_dh_model(path: str | os.PathLike[str]) -> DHModelSpec:
    """Read a DH model file (``kalibrot-pin/dh-model@1`` JSON).

    Args:
        path: The JSON file.

    Returns:
        The model with its optional bounds and estimate mask, in SI units.

    Raises:
        ModelError: Unreadable file, invalid JSON (with line and column), a key given
            twice, NaN/Infinity or out-of-range number literals, nesting deeper than
            :data:`~kalibrot_pin.data.json_file.JSON_MAX_DEPTH`, or any malformed entry (naming
            the joint and the key).
    """
    p = Path(path)
    data = read_json(p, error=ModelError)  # strict: duplicate keys, NaN, depth, huge integers
    return dh_model_from_dict(data, str(p))


def _loads(text: str, source: str) -> DHModelSpec:
    return dh_model_from_dict(loads_json(text, source, error=ModelError), source)


def loads_dh_model(text: str, source: str = "<string>") -> DHModelSpec:
    """Parse model JSON text (see :func:`read_dh_model`)."""
    if not isinstance(text, str):
        raise ModelError(f"{source}: expected text, got {type(text).__name__}")
    return _loads(text, source)

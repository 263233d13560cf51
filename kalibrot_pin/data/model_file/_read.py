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
    fmt = data.get("format")
    if fmt != FORMAT:
        if isinstance(fmt, str) and fmt.startswith(_FORMAT_PREFIX):
            raise ctx.fail("format", f"unsupported version {fmt!r}; this reader knows {FORMAT!r}")
        raise ctx.fail("format", f"expected {FORMAT!r}, got {_describe(fmt)}")
    name = data.get("name", "robot")
    if not isinstance(name, str) or not name:
        raise ctx.fail("name", f"must be a non-empty string, got {_describe(name)}")
    if "description" in data and not isinstance(data["description"], str):
        raise ctx.fail("description", f"must be a string, got {_describe(data['description'])}")
    convention = data.get("convention", "standard")
    if convention not in ("standard", "modified"):
        raise ctx.fail(
            "convention", f"must be 'standard' or 'modified', got {_describe(convention)}"
        )
    length, angle = _units(ctx, data.get("units"))
    joints = data.get("joints")
    if not isinstance(joints, list) or not joints:
        raise ctx.fail(
            "joints", f"must be a non-empty list of joint objects, got {_describe(joints)}"
        )
    n = len(joints)
    params = np.zeros((n, 4))
    types: list[str] = []
    hayati: list[bool] = []
    names: list[str] = []
    limits = np.full((n, 2), np.nan)
    any_limits = False
    lower = np.full(4 * n, -math.inf)
    upper = np.full(4 * n, math.inf)
    any_bounds = False
    estimate = [True] * (4 * n)
    any_estimate = False
    for i, joint in enumerate(joints):
        jname = joint.get("name") if isinstance(joint, dict) else None
        where = f"joints[{i}]" + (f" ({jname!r})" if isinstance(jname, str) else "")
        if not isinstance(joint, dict):
            raise ctx.fail(where, f"must be an object, got {_describe(joint)}")
        _unknown_keys(ctx, where, joint, _JOINT_KEYS)
        if jname is None:
            jname = f"q{i + 1}"
        if not isinstance(jname, str) or not jname.strip():
            raise ctx.fail(where, f"'name' must be a non-empty string, got {_describe(jname)}")
        if jname in names:
            raise ctx.fail(
                where, f"'name' {jname!r} is already used by joints[{names.index(jname)}]"
            )
        names.append(jname)
        jtype = joint.get("type", "revolute")
        try:
            types.append(parse_joint_types([jtype])[0] if isinstance(jtype, str) else "")
        except ModelError:
            types.append("")
        if not types[-1]:
            raise ctx.fail(
                where, f"'type' must be 'revolute' or 'prismatic', got {_describe(jtype)}"
            )
        hay = joint.get("hayati", False)
        if not isinstance(hay, bool):
            raise ctx.fail(where, f"'hayati' must be true or false, got {_describe(hay)}")
        if hay and types[-1] != "revolute":
            raise ctx.fail(where, "'hayati': true needs a revolute joint")
        hayati.append(hay)
        pnames = _joint_param_names(hay)
        wrong = "d" if hay else "beta"
        if wrong in joint:
            why = (
                "a Hayati link has 'beta' instead of 'd'" if hay else "'beta' needs 'hayati': true"
            )
            raise ctx.fail(where, f"unexpected key {wrong!r}: {why}")
        for c, key in enumerate(pnames):
            if key not in joint:
                raise ctx.fail(where, f"missing key {key!r} (expected {', '.join(pnames)})")
            scale = length if key in _LENGTH_PARAMS else angle
            params[i, c] = _number(ctx, where, key, joint[key]) * scale
        jscale = length if types[-1] == "prismatic" else angle
        if "limits" in joint and joint["limits"] is not None:
            lim = _numbers(ctx, where, "limits", joint["limits"], 2, allow_null=True)
            lo = -math.inf if lim[0] is None else lim[0] * jscale
            hi = math.inf if lim[1] is None else lim[1] * jscale
            if lo > hi:
                raise ctx.fail(where, f"'limits' lower {lim[0]} is above upper {lim[1]}")
            limits[i] = (lo, hi)
            any_limits = True
        if "bounds" in joint and joint["bounds"] is not None:
            bounds = joint["bounds"]
            if not isinstance(bounds, dict):
                raise ctx.fail(
                    where,
                    f"'bounds' must be an object like {{'a': [lo, hi]}}, got {_describe(bounds)}",
                )
            _unknown_keys(ctx, f"{where}: 'bounds'", bounds, pnames)
            for key, b in bounds.items():
                c = pnames.index(key)
                scale = length if key in _LENGTH_PARAMS else angle
                pair = _numbers(ctx, where, f"bounds.{key}", b, 2, allow_null=True)
                lo = -math.inf if pair[0] is None else pair[0] * scale
                hi = math.inf if pair[1] is None else pair[1] * scale
                if lo > hi:
                    raise ctx.fail(
                        where, f"'bounds.{key}' lower {pair[0]} is above upper {pair[1]}"
                    )
                lower[4 * i + c], upper[4 * i + c] = lo, hi
                any_bounds = True
        if "estimate" in joint and joint["estimate"] is not None:
            est = joint["estimate"]
            any_estimate = True
            if isinstance(est, bool):
                flags = [est] * 4
            elif isinstance(est, list) and all(isinstance(k, str) for k in est):
                _unknown_keys(ctx, f"{where}: 'estimate'", {k: None for k in est}, pnames)
                if len(set(est)) != len(est):
                    raise ctx.fail(where, f"'estimate' repeats a name: {est}")
                flags = [k in est for k in pnames]
            else:
                raise ctx.fail(
                    where,
                    f"'estimate' must be true, false or a list of parameter names from "
                    f"{list(pnames)}, got {_describe(est)}",
                )
            estimate[4 * i : 4 * i + 4] = flags
    base = _frame(ctx, "base", data.get("base"), length, angle)
    tool = _frame(ctx, "tool", data.get("tool"), length, angle)
    if any_limits:
        default = np.array([[-math.inf, math.inf]] * n)
        limits = np.where(np.isnan(limits), default, limits)
    try:
        model = DHModel(
            params=params,
            joint_types=tuple(types),
            convention=convention,
            hayati=tuple(hayati),
            base=base,
            tool=tool,
            joint_names=tuple(names),
            joint_limits=limits if any_limits else None,
            name=name,
        )
        return DHModelSpec(
            model=model,
            lower=lower if any_bounds else None,
            upper=upper if any_bounds else None,
            estimate=tuple(estimate) if any_estimate else None,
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

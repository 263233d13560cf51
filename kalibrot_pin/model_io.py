"""The DH model JSON format ``kalibrot-pin/dh-model@1`` (read, write, dict conversion).

A file holds one :class:`~kalibrot_pin.dh.DHModel` plus, optionally, per-parameter bounds
and an "estimate" mask for calibration. The format is specified in ``docs/formats.md``::

    {
      "format": "kalibrot-pin/dh-model@1",
      "name": "planar_3r",
      "convention": "standard",
      "units": {"length": "m", "angle": "rad"},
      "base": {"xyz": [0, 0, 0], "rpy": [0, 0, 0]},
      "tool": {"xyz": [0, 0, 0.1], "quat_xyzw": [0, 0, 0, 1]},
      "joints": [
        {"name": "q1", "type": "revolute", "d": 0, "theta": 0, "a": 1, "alpha": 0,
         "limits": [-3.14, 3.14], "bounds": {"a": [0.9, 1.1]}, "estimate": ["theta", "a"]},
        {"name": "q2", "type": "revolute", "hayati": true,
         "beta": 0, "theta": 0, "a": 0.5, "alpha": 0}
      ]
    }

Lengths are in ``units.length`` (``m`` or ``mm``), angles in ``units.angle`` (``rad`` or
``deg``); they are converted to metres and radians on reading. Unknown keys are errors (a
typo must not pass silently); every error names the file, the joint (index and name) and the
key.
"""

from __future__ import annotations

import difflib
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin import _se3
from kalibrot_pin._io import write_text_atomic
from kalibrot_pin.dh import DHModel, parse_joint_types
from kalibrot_pin.exceptions import ModelError, OutputError

__all__ = [
    "FORMAT",
    "DHModelSpec",
    "dh_model_from_dict",
    "dh_model_to_dict",
    "loads_dh_model",
    "read_dh_model",
    "write_dh_model",
]

FloatArray = NDArray[np.float64]
FORMAT = "kalibrot-pin/dh-model@1"
_FORMAT_PREFIX = "kalibrot-pin/dh-model@"
_LENGTHS = {"m": 1.0, "mm": 1e-3}
_ANGLES = {"rad": 1.0, "deg": math.pi / 180.0}
_TOP_KEYS = ("format", "name", "convention", "units", "base", "tool", "joints", "description")
_JOINT_KEYS = (
    "name", "type", "hayati", "d", "beta", "theta", "a", "alpha", "limits", "bounds", "estimate",
)  # fmt: skip
_FRAME_KEYS = ("xyz", "rpy", "quat_xyzw")
_LENGTH_PARAMS = ("d", "a")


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


# --------------------------------------------------------------------------- reading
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
        T[:3, :3] = _se3.matrix_from_quat(quat)
    elif "rpy" in value:
        rpy = np.array(_numbers(ctx, key, "rpy", value["rpy"], 3), dtype=float)
        T[:3, :3] = _se3.matrix_from_rpy(rpy * angle)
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


def _joint_param_names(hayati: bool) -> tuple[str, str, str, str]:
    return ("beta" if hayati else "d", "theta", "a", "alpha")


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
        ModelError: Unreadable file, invalid JSON (with line and column), NaN/Infinity
            literals, or any malformed entry (naming the joint and the key).
    """
    p = Path(path)
    source = str(p)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ModelError(f"{source}: file not found") from None
    except OSError as err:
        raise ModelError(f"{source}: cannot be read ({err.strerror or err})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise ModelError(
            f"{source}: byte {err.start} is not valid UTF-8; expected a JSON text file"
        ) from None
    return _loads(text, source)


def _reject_constant(name: str) -> None:
    raise ValueError(f"{name} is not valid JSON (numbers must be finite)")


def _loads(text: str, source: str) -> DHModelSpec:
    if not text.strip():
        raise ModelError(f"{source}: the file is empty; expected a JSON object")
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as err:
        raise ModelError(
            f"{source}: invalid JSON at line {err.lineno}, column {err.colno}: {err.msg}"
        ) from None
    except (ValueError, RecursionError) as err:
        where = ""
        for const in ("NaN", "-Infinity", "Infinity"):
            pos = text.find(const)
            if pos >= 0 and str(err).startswith(const):
                line = text.count("\n", 0, pos) + 1
                where = f" at line {line}, column {pos - (text.rfind(chr(10), 0, pos) + 1) + 1}"
                break
        raise ModelError(f"{source}: invalid JSON{where}: {err}") from None
    return dh_model_from_dict(data, source)


# --------------------------------------------------------------------------- writing
def _json_number(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def _frame_dict(T: FloatArray) -> dict[str, list[float]] | None:
    if np.array_equal(T, np.eye(4)):
        return None
    out: dict[str, list[float]] = {"xyz": [float(v) for v in T[:3, 3]]}
    if abs(T[2, 0]) > 0.999:  # near gimbal lock: rpy loses precision, use a quaternion
        out["quat_xyzw"] = [float(v) for v in _se3.quat_from_matrix(T[:3, :3])]
    else:
        out["rpy"] = [float(v) for v in _se3.rpy_from_matrix(T[:3, :3])]
    return out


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
    joints = []
    for i in range(model.n_joints):
        pnames = _joint_param_names(model.hayati[i])
        j: dict[str, Any] = {"name": model.joint_names[i], "type": model.joint_types[i]}
        if model.hayati[i]:
            j["hayati"] = True
        for c, key in enumerate(pnames):
            j[key] = float(model.params[i, c])
        if model.joint_limits is not None:
            j["limits"] = [_json_number(v) for v in model.joint_limits[i]]
        if spec.lower is not None or spec.upper is not None:
            lo = spec.lower if spec.lower is not None else np.full(model.n_params, -math.inf)
            hi = spec.upper if spec.upper is not None else np.full(model.n_params, math.inf)
            b = {
                key: [_json_number(lo[4 * i + c]), _json_number(hi[4 * i + c])]
                for c, key in enumerate(pnames)
                if math.isfinite(lo[4 * i + c]) or math.isfinite(hi[4 * i + c])
            }
            if b:
                j["bounds"] = b
        if spec.estimate is not None:
            flags = spec.estimate[4 * i : 4 * i + 4]
            if all(flags) or not any(flags):
                j["estimate"] = all(flags)
            else:
                j["estimate"] = [k for k, f in zip(pnames, flags, strict=True) if f]
        joints.append(j)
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

    Returns:
        The path written.

    Raises:
        OutputError: The file exists without ``force``, is the input, or cannot be written.
        ModelError: Bounds or mask of the wrong length.
    """
    out = Path(path)
    if isinstance(model, DHModelSpec):
        if model.source and Path(model.source).exists() and out.exists():
            if out.resolve() == Path(model.source).resolve():
                raise OutputError(f"{out}: refusing to overwrite the input model file")
        lower = model.lower if lower is None else lower
        upper = model.upper if upper is None else upper
        estimate = model.estimate if estimate is None else estimate
        model = model.model
    data = dh_model_to_dict(model, lower, upper, estimate)
    if out.exists() and not force:
        raise OutputError(f"{out}: file exists; pass force=True to overwrite it")
    if out.is_dir():
        raise OutputError(f"{out}: is a directory")
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    return write_text_atomic(out, text, force=True)


def loads_dh_model(text: str, source: str = "<string>") -> DHModelSpec:
    """Parse model JSON text (see :func:`read_dh_model`)."""
    if not isinstance(text, str):
        raise ModelError(f"{source}: expected text, got {type(text).__name__}")
    return _loads(text, source)

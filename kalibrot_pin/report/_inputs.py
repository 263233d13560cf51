"""What the report reads from a result: parameters in mm and deg, errors, what was held.

The result's dictionary, the parameter rows in engineering units, residuals and errors
before and after, what was held and why (in words), and the singular values of the
identification problem.

Everything here works from ``result.to_dict()`` (or RESULT.json); the result object adds
the residuals before calibration, the covariance (the std of the URDF changes) and the
singular values.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import OutputError
from kalibrot_pin.report._numbers import display_unit, significant, unit_of

FloatArray = NDArray[np.float64]
logger = logging.getLogger("kalibrot_pin.report")  # one logger for the package, as before

BOUND_TOL = 1e-9
"""A parameter within this [m or rad] of a bound is at it (the bound binds)."""
CHANGE_TOL = 1e-15
"""A parameter not estimated that moved by less than this [m or rad] did not move."""
_TERM_RE = re.compile(r"\s([+-])\s(\S+)\s(\S+)")


def result_dict(result: Any) -> dict[str, Any]:
    """The plain dictionary of a result: ``result.to_dict()``, or ``result`` if a mapping."""
    if isinstance(result, Mapping):
        return dict(result)
    if hasattr(result, "to_dict"):
        return {**result.to_dict(), **_compliance_record(result)}
    raise OutputError(
        f"`result` must be a CalibrationResult or its to_dict() mapping, got {type(result).__name__}"
    )


def _compliance_record(result: Any) -> dict[str, Any]:
    """RESULT.json's ``compliance`` and ``payload`` of a result with joint compliance.

    ``to_dict()`` has the compliances as parameters only; :func:`~kalibrot_pin.results.
    result_record` adds the inertial model and the payload, which the page shows. Empty for
    a result without compliance (or of another layout).
    """
    from kalibrot_pin.problem import COMPLIANCE_BLOCK

    layout = getattr(getattr(result, "problem", None), "layout", None)
    if layout is None or COMPLIANCE_BLOCK not in layout:
        return {}
    from kalibrot_pin.results import result_record

    try:
        record = result_record(result)
    except Exception as err:  # a result of another layout: the parameters only
        logger.warning("the compliances' inertial model is not available for the report: %s", err)
        return {}
    return {k: record[k] for k in ("compliance", "payload") if k in record}


# ----------------------------------------------------------------------------- metrics
_WORDS: dict[str, str] = {"consistency": "fixed-point consistency"}
"""Metric key -> the page's words where they differ from the type's ``metric_labels``.

The errors table has always said "fixed-point consistency" where the fixed-point type's
label (shared with the k-fold line) says "consistency"."""


def metric_words() -> dict[str, str]:
    """Per metric key of the registered measurement types, its words on the page.

    The keys and words of :attr:`~kalibrot_pin.problem.MeasurementModel.metric_labels` over
    :func:`~kalibrot_pin.problem.measurement_types` (in the types' order): the figures of
    ``ErrorReport.metrics`` [m] a new measurement type brings appear without a change here.
    """
    from kalibrot_pin.problem import measurement_types

    labels = {k: v for cls in measurement_types() for k, v in cls.metric_labels.items()}
    return {key: _WORDS.get(key, words) for key, words in labels.items()}


# ----------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class ParameterView:
    """One parameter in display units (mm, deg).

    Attributes:
        name, joint: As in the result's table. unit: display unit (``mm``, ``deg``).
        scale: SI -> display factor. initial, final, change, std: display units (std None
        when not estimated). estimated, identifiable: the table's flags. lower, upper:
        bounds (display units, None when unbounded). at_bound: ``-1`` / ``0`` / ``+1``.
        stands_for: the base-parameter expression an estimated, not separately identifiable
        parameter stands for (``frame_z + d1``), else None. structural: not estimated, not
        requested, and unchanged (a row that is always zero). kind: the block's kind
        (``dh``, ``pose``, ``rotation``, ``point``, ``plane``; empty when unknown).
        nuisance: a parameter of the set-up, not of the robot, its sensor or its markers
        (the block's role ``nuisance``: where the sockets and the planes are).
    """

    name: str
    joint: str
    unit: str
    scale: float
    initial: float
    final: float
    std: float | None
    estimated: bool
    identifiable: bool
    lower: float | None
    upper: float | None
    at_bound: int
    stands_for: str | None
    structural: bool
    kind: str = ""
    nuisance: bool = False

    @property
    def change(self) -> float:
        """Final minus initial [display unit]."""
        return self.final - self.initial


def _units(result: Any, names: Sequence[str]) -> list[str]:
    layout = getattr(getattr(result, "problem", None), "layout", None)
    units = list(getattr(layout, "units", ()) or ())
    layout_names = list(getattr(layout, "names", ()) or ())
    if layout_names == list(names) and len(units) == len(names):
        return [str(u) for u in units]
    return [unit_of(n) for n in names]


def _opt(v: Any, scale: float) -> float | None:
    if v is None:
        return None
    x = float(v)
    return x * scale if math.isfinite(x) else None


def _requested(result: Any, summary: Mapping[str, Any]) -> set[str]:
    """The parameters the calibration was asked to estimate (or could not, or held by gauge)."""
    requested = set(summary.get("unidentifiable") or []) | set(summary.get("gauge") or {})
    problem = getattr(result, "problem", None)
    if problem is not None:
        requested |= set(getattr(problem, "estimated_names", ()) or ())
    return requested


def _blocks(
    result: Any, summary: Mapping[str, Any], names: Sequence[str]
) -> list[tuple[str, bool]]:
    """Per parameter, its block's kind and whether it is a nuisance of the set-up.

    From the problem's layout; without it (a result's dictionary), the parameters of the
    fixed points and planes it lists (``points``, ``planes``, by the owner of each row).
    """
    layout = getattr(getattr(result, "problem", None), "layout", None)
    if layout is not None and list(layout.names) == list(names):
        return [(str(b.kind), b.role == "nuisance") for b in layout.blocks for _ in range(b.size)]
    return _listed_blocks(summary, names)


def _listed_blocks(summary: Mapping[str, Any], names: Sequence[str]) -> list[tuple[str, bool]]:
    """:func:`_blocks` of a dictionary: by the fixed points and planes it lists.

    ``("point", True)`` for a parameter of a fixed point, ``("plane", True)`` for a plane's,
    ``("", False)`` for the others.
    """
    owner = _owners(summary)
    targets = {o: "point" for o in summary.get("points") or {}}
    targets.update({o: "plane" for o in summary.get("planes") or {}})
    kinds = [targets.get(owner.get(n, "")) for n in names]
    return [("", False) if k is None else (k, True) for k in kinds]


def _active_bounds(result: Any) -> dict[str, int]:
    """Parameter -> the bound the solver found active (-1, 0, +1); empty if it says none."""
    active = getattr(result, "active_mask", None)
    names = getattr(result, "parameter_names", ())
    if active is None or len(active) != len(names):
        return {}
    return {n: int(a) for n, a in zip(names, active, strict=True)}


def _at_bound(
    name: str,
    estimated: bool,
    final: float,
    bounds: tuple[float | None, float | None],
    active: Mapping[str, int],
) -> int:
    """-1 / +1 at the lower / upper bound, else 0.

    The solver's active set when it gives one; else, for an estimated parameter, whether
    ``final`` is within :data:`BOUND_TOL` of a bound.
    """
    lower, upper = bounds
    if active or not estimated:
        return active.get(name, 0)
    if lower is not None and abs(final - lower) <= BOUND_TOL:
        return -1
    if upper is not None and abs(final - upper) <= BOUND_TOL:
        return 1
    return 0


@dataclass(frozen=True)
class _Context:
    """What every row of the parameter table needs besides its own entry."""

    requested: set[str]
    stands: dict[str, str]
    active: dict[str, int]


def _view(p: Mapping[str, Any], unit: str, block: tuple[str, bool], ctx: _Context) -> ParameterView:
    """One row of the result's parameter table in display units."""
    scale, label = display_unit(unit)
    name = str(p.get("name"))
    ini, fin = float(p.get("initial") or 0.0), float(p.get("final") or 0.0)
    lo, hi = _opt(p.get("lower"), 1.0), _opt(p.get("upper"), 1.0)
    est = bool(p.get("estimated"))
    return ParameterView(
        name=name,
        joint=str(p.get("joint") or ""),
        unit=label,
        scale=scale,
        initial=ini * scale,
        final=fin * scale,
        std=_opt(p.get("std"), scale) if est else None,
        estimated=est,
        identifiable=bool(p.get("identifiable")),
        lower=_opt(lo, scale),
        upper=_opt(hi, scale),
        at_bound=_at_bound(name, est, fin, (lo, hi), ctx.active),
        stands_for=ctx.stands.get(name) if est and not p.get("identifiable") else None,
        structural=not est and name not in ctx.requested and abs(fin - ini) <= CHANGE_TOL,
        kind=block[0],
        nuisance=block[1],
    )


def parameter_views(result: Any, summary: Mapping[str, Any]) -> list[ParameterView]:
    """The parameter table of ``summary`` in display units, with its flags."""
    rows = list(summary.get("parameters") or [])
    names = [str(p.get("name")) for p in rows]
    ctx = _Context(_requested(result, summary), _stands_for(summary), _active_bounds(result))
    units, blocks = _units(result, names), _blocks(result, summary, names)
    return [_view(p, u, b, ctx) for p, u, b in zip(rows, units, blocks, strict=True)]


# ----------------------------------------------------------------------------- held
def _terms(expression: str) -> tuple[str, list[tuple[float, str]]]:
    """``"frame_z + 1 d1"`` -> ("frame_z", [(1.0, "d1")])."""
    head, _, rest = expression.strip().partition(" ")
    terms = []
    for sign, coef, name in _TERM_RE.findall(" " + rest):
        try:
            c = float(coef)
        except ValueError:
            continue
        terms.append((-c if sign == "-" else c, name))
    return head, terms


def _expression_text(head: str, terms: Sequence[tuple[float, str]]) -> str:
    out = head
    for c, name in terms:
        mag = abs(c)
        coef = "" if abs(mag - 1.0) < 1e-9 else f"{significant(mag)} "
        out += f" {'-' if c < 0 else '+'} {coef}{name}"
    return out


def _stands_for(summary: Mapping[str, Any]) -> dict[str, str]:
    out = {}
    for e in summary.get("base_parameters") or []:
        head, terms = _terms(str(e))
        if terms:
            out[head] = _expression_text(head, terms)
    return out


def _owner_words(owner: str) -> str:
    if owner == "measurement_frame" or owner.startswith("measurement_frame"):
        return "the measurement frame"
    m = re.fullmatch(r"marker(\d+)", owner)
    if m:
        return f"marker {m.group(1)}"
    if owner in ("base", "tool"):
        return f"the {owner} pose"
    return f"joint {owner}" if owner else "another parameter"


def _names(names: Sequence[str]) -> str:
    return ", ".join(f"`{n}`" for n in names)


def _owners(summary: Mapping[str, Any]) -> dict[str, str]:
    """Parameter -> the joint or object it belongs to (the table's ``joint``)."""
    return {str(p.get("name")): str(p.get("joint") or "") for p in summary.get("parameters") or []}


def _absorbed(
    summary: Mapping[str, Any], held: Sequence[str], owner: Mapping[str, str]
) -> tuple[dict[str, list[str]], set[str]]:
    """The base parameters that absorb held ones, by the owner of the absorbing parameter.

    Returns ``({owner: [expression, ...]}, the held parameters they explain)``.
    """
    absorbed: dict[str, list[str]] = {}
    explained: set[str] = set()
    for e in summary.get("base_parameters") or []:
        head, terms = _terms(str(e))
        deps = [n for _, n in terms if n in held]
        if deps:
            absorbed.setdefault(owner.get(head, ""), []).append(_expression_text(head, terms))
            explained.update(deps)
    return absorbed, explained


def _absorbed_sentence(
    who: str, exprs: Sequence[str], held: Sequence[str], owner: Mapping[str, str]
) -> str:
    """Which held parameters the expressions hold, and whose change absorbs them."""
    deps = [n for n in held if any(re.search(rf"\b{re.escape(n)}\b", x) for x in exprs)]
    held_owner = {owner.get(n, "") for n in deps}
    whose = f" ({_owner_words(held_owner.pop())})" if len(held_owner) == 1 else ""
    its, values, it = ("its", "value", "it") if len(deps) == 1 else ("their", "values", "them")
    return (
        f"{_names(deps)}{whose} held at {its} nominal {values}: the data see {it} only in "
        f"{_names(exprs)}, the same effect as a change of {_owner_words(who)}, which absorbs "
        f"{it}."
    )


def _no_effect_sentences(rest: Sequence[str]) -> list[str]:
    """The held parameters no combination explains (none: no sentence)."""
    if not rest:
        return []
    return [
        f"{_names(rest)} held at nominal: no effect on these measurements (or none the "
        "other parameters cannot make)."
    ]


def _gauge_sentences(gauge: Mapping[str, Any]) -> list[str]:
    """One sentence per reason the set-up holds parameters (the result's ``gauge``)."""
    reasons: dict[str, list[str]] = {}
    for n, why in gauge.items():
        reasons.setdefault(str(why), []).append(n)
    return [f"{_names(names)} held by the set-up: {why}." for why, names in reasons.items()]


def _bound_sentences(bounded: Sequence[str]) -> list[str]:
    """The parameters that stopped on their default bound (none: no sentence)."""
    if not bounded:
        return []
    its = "its" if len(bounded) == 1 else "their"
    return [
        f"{_names(bounded)} stopped on {its} default bound (nominal ± 0.1 m / 0.3 rad): the "
        "data pull further; check the nominal model."
    ]


def held_in_words(summary: Mapping[str, Any]) -> list[str]:
    """What the fit held at its initial value and why, one sentence per cause.

    Names are in backticks. From the result's ``base_parameters`` (``frame_z + 1 d1``: the
    data determine only that sum), ``unidentifiable``, ``gauge`` and ``at_default_bounds``.
    """
    owner = _owners(summary)
    held = [str(n) for n in summary.get("unidentifiable") or []]
    gauge = dict(summary.get("gauge") or {})
    absorbed, explained = _absorbed(summary, held, owner)
    out = [_absorbed_sentence(who, exprs, held, owner) for who, exprs in absorbed.items()]
    out += _no_effect_sentences([n for n in held if n not in explained and n not in gauge])
    out += _gauge_sentences(gauge)
    out += _bound_sentences(list(summary.get("at_default_bounds") or []))
    return out


# ----------------------------------------------------------------------------- residuals
def _nominal_state(result: Any, data: Any) -> Any:
    problem = result.problem
    return problem.initial_state(problem.observations(data))


def errors_before(result: Any, data: Any, test: Any) -> dict[str, Any]:
    """Error reports (``ErrorReport.to_dict()``) of the nominal model on train and test."""
    from kalibrot_pin.results import compute_errors, evaluation_setup

    out: dict[str, Any] = {}
    if data is None or getattr(result, "problem", None) is None:
        return out
    try:
        state0 = _nominal_state(result, data)
        for key, ds in (("train", data), ("test", test)):
            if ds is not None:
                out[key] = compute_errors(*evaluation_setup(result.problem, state0, ds)).to_dict()
    except Exception as err:  # a result of another layout: leave the column empty
        logger.warning("errors before calibration not available for the report: %s", err)
    return out


def residual_pair(
    result: Any, data: Any, state0: Any = None
) -> tuple[FloatArray, FloatArray] | None:
    """(before, after) sensor residuals (M, c) of the nominal and calibrated models on ``data``."""
    problem = getattr(result, "problem", None)
    if data is None or problem is None or getattr(problem, "sensor", None) is None:
        return None
    try:
        from kalibrot_pin.results import evaluation_setup

        if state0 is None:
            state0 = _nominal_state(result, data)
        p0, s0, obs0 = evaluation_setup(problem, state0, data)
        before = p0.residuals(s0, obs0)
        after = result.residuals(data)
    except Exception as err:  # a result of another layout: leave the figure out
        logger.warning("residuals not available for the report: %s", err)
        return None
    if np.shape(before) != np.shape(after):
        return None
    return np.asarray(before, dtype=float), np.asarray(after, dtype=float)


def component_names(result: Any, c: int) -> list[str]:
    """Names of the c residual columns of the result's sensor (``x1, y1, ...`` per marker)."""
    sensor = getattr(getattr(result, "problem", None), "sensor", None)
    names = list(getattr(sensor, "row_components", ()) or ())
    if len(names) == c:
        k = int(getattr(sensor, "n_markers", 1) or 1)
        if k > 1:
            pos = [f"{a}{i + 1}" for i in range(k) for a in "xyz"]
            return pos + names[3 * k :]
        return names
    names = list(getattr(getattr(result, "problem", None), "component_names", ()) or ())
    if len(names) == c:
        return names
    return [f"r{k + 1}" for k in range(c)]


def error_stats(res: FloatArray, names: Sequence[str]) -> dict[str, float | None]:
    """Position RMS / max [m] and orientation RMS [rad] from residuals (M, c)."""
    pos_cols = [k for k, s in enumerate(names) if s[:1] in "xyz" and (s[1:].isdigit() or not s[1:])]
    out: dict[str, float | None] = {"position_rms": None, "max_position_error": None}
    if pos_cols and len(pos_cols) % 3 == 0:
        P = res[:, pos_cols].reshape(res.shape[0], -1, 3)
        d = np.linalg.norm(P, axis=2)
        out["position_rms"] = float(np.sqrt(np.mean(d**2)))
        out["max_position_error"] = float(d.max())
    rot = [k for k, s in enumerate(names) if s in ("rx", "ry", "rz")]
    out["orientation_rms"] = (
        float(np.sqrt(np.mean(np.sum(res[:, rot] ** 2, axis=1)))) if len(rot) == 3 else None
    )
    return out


def configuration_errors(res: FloatArray, names: Sequence[str]) -> dict[str, FloatArray]:
    """Per configuration: position error [m] (RMS over the markers), rotation angle [rad]."""
    out: dict[str, FloatArray] = {}
    pos_cols = [k for k, s in enumerate(names) if s[:1] in "xyz" and (s[1:].isdigit() or not s[1:])]
    if pos_cols and len(pos_cols) % 3 == 0:
        P = res[:, pos_cols].reshape(res.shape[0], -1, 3)
        out["position"] = np.sqrt(np.mean(np.sum(P * P, axis=2), axis=1))
    rot = [k for k, s in enumerate(names) if s in ("rx", "ry", "rz")]
    if len(rot) == 3:
        out["orientation"] = np.linalg.norm(res[:, rot], axis=1)  # small-angle: the angle
    return out


def fixed_point_errors(result: Any, data: Any) -> FloatArray | None:
    """Per configuration of fixed-point ``data``: the distance [m] from its socket's point.

    The socket's point of a held-out placement is the mean of its predictions. None without
    fixed points.
    """
    problem = getattr(result, "problem", None)
    if data is None or problem is None or getattr(result, "state", None) is None:
        return None
    try:
        from kalibrot_pin.results import evaluation_setup

        p, s, obs = evaluation_setup(problem, result.state, data)
        by_model = p.residuals_by_model(s, obs)
        parts = [
            np.linalg.norm(np.asarray(by_model[m.name], dtype=float), axis=1)
            for m in p.measurements
            if getattr(m, "kind", "") == "fixed_point" and m.name in by_model
        ]
    except Exception as err:  # a result of another layout: leave the figure out
        logger.warning("fixed-point errors not available for the report: %s", err)
        return None
    return np.concatenate(parts) if parts else None


# ----------------------------------------------------------------------------- observability
@dataclass(frozen=True)
class SingularValues:
    """Singular values (descending) of the column-scaled Jacobian of the requested parameters.

    Attributes:
        values: (N,) dimensionless (each column scaled to unit norm).
        threshold: Rank threshold ``rank_tol * s_max``; values below it are directions the
            data cannot see.
        names: The requested parameters (the columns).
    """

    values: FloatArray
    threshold: float
    names: tuple[str, ...] = field(default_factory=tuple)


def singular_values(result: Any, data: Any) -> SingularValues | None:
    """The singular values of the result's requested parameters on its training ``data``."""
    problem = getattr(result, "problem", None)
    if problem is None or data is None or getattr(result, "state", None) is None:
        return None
    try:
        cols = np.flatnonzero(np.asarray(problem.estimate, dtype=bool))
        if cols.size == 0:
            return None
        obs = problem.observations(data)
        ne = problem.normal_equations(result.state, obs, cols)
        H = np.asarray(ne.H, dtype=float)
    except Exception as err:  # a result of another layout: leave the figure out
        logger.warning("singular values not available for the report: %s", err)
        return None
    d = np.sqrt(np.clip(np.diag(H), 0.0, None))
    live = d > 1e-12 * max(float(d.max()), 1e-300)
    Hs = np.zeros_like(H)
    Hs[np.ix_(live, live)] = H[np.ix_(live, live)] / np.outer(d[live], d[live])
    s = np.sqrt(np.clip(np.linalg.eigvalsh(Hs), 0.0, None))[::-1]
    tol = float(getattr(problem, "rank_tol", 1e-7))
    names = tuple(problem.parameter_names[j] for j in cols)
    return SingularValues(s, tol * float(s[0]) if s.size else 0.0, names)

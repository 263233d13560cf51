"""The report's verdict: did it work, and how good is the model against the sensor's noise.

The noise level is the one the fit estimated from its training residuals (the variance
components, :class:`~kalibrot_pin.analysis.VarianceComponents`: ``sigma`` per coordinate
and group). A held-out figure is compared with what pure noise of that level would give:

* points: the held-out 3-D RMS against ``sqrt(3) sigma_position`` (the RMS length of a
  3-D error with ``sigma`` per coordinate);
* orientations (rotation-vector residual): the held-out RMS rotation angle against
  ``sqrt(3) sigma_orientation``;
* fixed points: the held-out consistency (mean distance of the predicted points from their
  mean) against ``sqrt(8 / pi) sigma_fixed_point`` (the mean length of such an error).

The ratio is judged in bands (:data:`BANDS`). With a right model and enough data the
ratio is about ``sqrt(1 + n / E)`` (``n`` parameters, ``E`` equations), i.e. close to 1.
The noise level comes from the same fit: a model error that looks like noise on the
training and the test data alike is counted as noise, so compare ``sigma`` with the
sensor's own specification too (the page shows it).

Warnings: the held-out and training errors disagree by more than :data:`DISAGREE` once the
parameters' share is accounted for (``test / train`` against ``sqrt((E + n) / (E - n))``),
and the k-fold check of ``calibrate --kfold`` fires (the calibrated model predicts held-out
folds worse than the nominal one), and the model selection found that even its chosen model
predicts held-out configurations worse than the nominal robot (the verdict is then ``poor``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from kalibrot_pin.report._numbers import significant

AT_NOISE = 1.2
"""Ratio up to which a held-out error is at the noise level."""
CLOSE_TO_NOISE = 2.0
"""Ratio up to which it is close to the noise level (above: the model is worse)."""
DISAGREE = 1.5
"""Factor between the held-out and the training error (after the parameters' share) above
which (or below whose inverse) the report warns that train and test disagree."""
BANDS: tuple[tuple[float, str, str], ...] = (
    (
        AT_NOISE,
        "good",
        "at the noise level: the model is as good as the sensor allows",
    ),
    (
        CLOSE_TO_NOISE,
        "close",
        "close to the noise level: a small model error remains, or the held-out "
        "configurations reach where the training ones did not",
    ),
    (
        math.inf,
        "poor",
        "the model explains the data worse than the sensor's noise: look at the errors per "
        "held-out configuration (a few bad rows?), at what was held (a parameter the model "
        "needs?) and at the tip, marker and joint columns",
    ),
)
"""(upper ratio, level, judgement in plain words)."""

_POINT_RMS = math.sqrt(3.0)  # RMS length of a 3-D error with unit std per coordinate
_POINT_MEAN = math.sqrt(8.0 / math.pi)  # mean length of the same (Maxwell distribution)


@dataclass(frozen=True)
class Verdict:
    """What the first line of the report says.

    Attributes:
        level: ``"good"``, ``"close"``, ``"poor"`` (by the worst ratio), ``"unknown"``
            (nothing held out or no noise level) or ``"failed"`` (not converged).
        text: The verdict line (plain text).
        ratios: Held-out figure / what noise gives, per group (``position``,
            ``orientation``, ``fixed_point``).
        warnings: Plain-text warnings (train and test disagree, the k-fold check fired).
        notes: Plain-text notes (where the noise level comes from).
    """

    level: str
    text: str
    ratios: dict[str, float]
    warnings: tuple[str, ...]
    notes: tuple[str, ...]


def noise_levels(summary: Mapping[str, Any]) -> dict[str, float]:
    """``{group: sigma}`` [m or rad per coordinate] of the result's variance components."""
    vc = summary.get("variance_components")
    if not isinstance(vc, Mapping):
        return {}
    out = {}
    for g, s in zip(vc.get("groups") or [], vc.get("sigma") or [], strict=False):
        if s is not None and math.isfinite(float(s)) and float(s) > 0:
            out[str(g)] = float(s)
    return out


def band(ratio: float) -> tuple[str, str]:
    """(level, judgement) of a ratio (see :data:`BANDS`)."""
    for upper, level, words in BANDS:
        if ratio <= upper:
            return level, words
    return BANDS[-1][1], BANDS[-1][2]  # pragma: no cover - the last band is unbounded


def _log_orientation(summary: Mapping[str, Any]) -> bool:
    return "rx" in list(summary.get("weight_components") or [])


def _held_out(summary: Mapping[str, Any], kfold: Mapping[str, Any] | None) -> tuple[dict, str]:
    test = summary.get("test")
    if isinstance(test, Mapping) and test:
        return dict(test), "held-out"
    if isinstance(kfold, Mapping) and kfold.get("position_rms") is not None:
        return {
            "position_rms": kfold.get("position_rms"),
            "orientation_rms": kfold.get("orientation_rms"),
        }, f"{kfold.get('k')}-fold held-out"
    return _selection_held_out(summary.get("selection"))


def _selection_held_out(selection: Any) -> tuple[dict, str]:
    """The chosen candidate's k-fold figure of the model selection (its folds held out)."""
    if not isinstance(selection, Mapping):
        return {}, ""
    chosen = [
        c for c in selection.get("candidates") or () if isinstance(c, Mapping) and c.get("chosen")
    ]
    score = chosen[0].get("score") if chosen else None
    metric = selection.get("metric")
    if score is None or metric not in ("position_rms", "consistency"):
        return {}, ""
    held = {"position_rms": score} if metric == "position_rms" else {"metrics": {metric: score}}
    return held, f"{selection.get('k')}-fold held-out (the model selection's)"


@dataclass(frozen=True)
class _Ratio:
    """A held-out figure against what noise gives: its group, the ratio and its words."""

    group: str
    value: float
    part: str  # the held-out figure and its ratio, in words
    sigma: str  # the noise level, in words


def _position_ratio(
    held: Mapping[str, Any], noise: Mapping[str, float], which: str, summary: Mapping[str, Any]
) -> _Ratio | None:
    """Held-out 3-D RMS against ``sqrt(3) sigma_position``."""
    pos, sp = held.get("position_rms"), noise.get("position")
    if pos is None or sp is None:
        return None
    r = float(pos) / (_POINT_RMS * sp)
    return _Ratio(
        "position",
        r,
        f"{which.capitalize()} position RMS {significant(pos, scale=1e3)} mm = "
        f"{r:.2f} × the noise level",
        f"{significant(sp, scale=1e3)} mm",
    )


def _orientation_ratio(
    held: Mapping[str, Any], noise: Mapping[str, float], which: str, summary: Mapping[str, Any]
) -> _Ratio | None:
    """Held-out RMS rotation angle against ``sqrt(3) sigma_orientation`` (rotation vectors)."""
    ori, so = held.get("orientation_rms"), noise.get("orientation")
    if ori is None or so is None or not _log_orientation(summary):
        return None
    r = float(ori) / (_POINT_RMS * so)
    return _Ratio(
        "orientation",
        r,
        f"rotation RMS {significant(math.degrees(float(ori)))} deg = {r:.2f} ×",
        f"{significant(math.degrees(so))} deg",
    )


def _fixed_point_ratio(
    held: Mapping[str, Any], noise: Mapping[str, float], which: str, summary: Mapping[str, Any]
) -> _Ratio | None:
    """Held-out fixed-point consistency against ``sqrt(8 / pi) sigma_fixed_point``."""
    cons, sf = (held.get("metrics") or {}).get("consistency"), noise.get("fixed_point")
    if cons is None or sf is None:
        return None
    r = float(cons) / (_POINT_MEAN * sf)
    return _Ratio(
        "fixed_point",
        r,
        f"{which.capitalize()} fixed-point consistency {significant(cons, scale=1e3)} mm = "
        f"{r:.2f} × the noise level",
        f"fixed points {significant(sf, scale=1e3)} mm",
    )


_RATIOS = (_position_ratio, _orientation_ratio, _fixed_point_ratio)
"""The held-out figures judged against the noise level, in the verdict's order."""

_NOISE_NOTE = (
    "σ is the noise level the fit estimated from its training residuals; compare it "
    "with your sensor's specification: a model error that looks like noise counts as "
    "noise here."
)


def _verdict_line(head: str, found: Sequence[_Ratio], held: Mapping[str, Any]) -> tuple[str, str]:
    """(level, text) of the verdict before the convergence is looked at."""
    if found:
        level, words = band(max(r.value for r in found))
        parts = "; ".join(r.part for r in found)
        sigmas = ", ".join(r.sigma for r in found)
        return level, f"{head} {parts} (σ {sigmas} per coordinate): {words}."
    if not held:
        return "unknown", (
            f"{head} No held-out data: training errors always look better than new "
            "configurations will; hold some configurations out (--test or --test-fraction, "
            "or --kfold) to judge the model against the sensor's noise."
        )
    return "unknown", (
        f"{head} No noise level was estimated (weights='unit'): the held-out errors are below."
    )


def judge(
    summary: Mapping[str, Any],
    *,
    kfold: Mapping[str, Any] | None = None,
    n_equations: int | None = None,
    n_parameters: int | None = None,
) -> Verdict:
    """The verdict of a result dictionary (``CalibrationResult.to_dict()`` or RESULT.json).

    Args:
        summary: The result's dictionary.
        kfold: The ``kfold`` part of RESULT.json (``calibrate --kfold``), if any.
        n_equations: Training residual equations E (default from the variance components).
        n_parameters: Estimated parameters n (default: the table's estimated rows).

    Returns:
        A :class:`Verdict`.
    """
    ok = summary.get("success")
    message = " ".join(str(summary.get("message") or "").split())
    head = "Converged." if ok else ("Not converged: " + message if ok is not None else "")
    noise = noise_levels(summary)
    held, which = _held_out(summary, kfold)
    found = [r for f in _RATIOS if (r := f(held, noise, which, summary)) is not None]
    level, text = _verdict_line(head, found, held)
    worse = _worse_than_nominal(summary)
    level = _final_level(level, ok, bool(worse))
    warnings = worse + _disagreement(summary, held, which, n_equations, n_parameters)
    warnings += _kfold_warning(kfold)
    return Verdict(
        level,
        " ".join(text.split()),
        {r.group: r.value for r in found},
        tuple(warnings),
        (_NOISE_NOTE,) if found else (),
    )


def _train_and_held(train: Mapping[str, Any], held: Mapping[str, Any]) -> tuple[Any, Any, str]:
    """(training, held-out) figure and its name: the position RMS, else the consistency."""
    tr, te = train.get("position_rms"), held.get("position_rms")
    if tr is not None and te is not None:
        return tr, te, "RMS"
    # fixed points: their consistency
    tr = (train.get("metrics") or {}).get("consistency")
    te = (held.get("metrics") or {}).get("consistency")
    return tr, te, "consistency"


def _n_estimated(summary: Mapping[str, Any]) -> int:
    """Estimated parameters n: the table's estimated rows."""
    return sum(1 for p in summary.get("parameters") or [] if p.get("estimated"))


def _n_equations(summary: Mapping[str, Any], train: Mapping[str, Any]) -> int:
    """Training equations E: the variance components' rows, else 3 per training sample."""
    vc = summary.get("variance_components")
    rows = list((vc or {}).get("n_rows") or []) if isinstance(vc, Mapping) else []
    return int(sum(rows)) if rows else 3 * int(train.get("n_samples") or 0)


def _disagreement_words(r: float, shown: str) -> list[str]:
    """The warning when ``r`` (held-out / training, after the parameters' share) is off."""
    if r > DISAGREE:
        return [
            f"Train and test disagree: the held-out configurations are predicted {r:.2g} times "
            f"worse than the training ones ({shown}): overfitting (see the standard deviations), "
            "held-out configurations outside the training workspace, or the robot or sensor "
            "changed between the two sets."
        ]
    if r < 1.0 / DISAGREE:
        return [
            f"Train and test disagree: the held-out configurations are predicted {1 / r:.2g} "
            f"times better than the training ones ({shown}): the training data may hold bad "
            "rows (see the outliers)."
        ]
    return []


def _disagreement(
    summary: Mapping[str, Any],
    held: Mapping[str, Any],
    which: str,
    E: int | None,
    n: int | None,
) -> list[str]:
    train = summary.get("train") if isinstance(summary.get("train"), Mapping) else {}
    train = train or {}
    if which != "held-out":
        return []
    tr, te, what = _train_and_held(train, held)
    if tr is None or te is None or float(tr) <= 0:
        return []
    n = _n_estimated(summary) if n is None else n
    E = _n_equations(summary, train) if E is None else E
    if E <= n:
        return []
    expected = math.sqrt((E + n) / (E - n))
    r = float(te) / float(tr) / expected
    shown = (
        f"held-out {significant(te, scale=1e3)} mm against training {significant(tr, scale=1e3)} "
        f"mm {what}, where fitting {n} parameters to {E} equations explains a factor "
        f"{expected:.3f}"
    )
    return _disagreement_words(r, shown)


def _final_level(level: str, ok: Any, worse: bool) -> str:
    """``failed`` when not converged; ``poor`` at best when the nominal robot predicts better."""
    if ok is False:
        return "failed"
    return "poor" if worse else level


def _worse_than_nominal(summary: Mapping[str, Any]) -> list[str]:
    """The warning when even the model the selection kept predicts worse than the nominal one."""
    sel = summary.get("selection")
    if not isinstance(sel, Mapping) or not sel.get("worse_than_nominal"):
        return []
    score = next((c.get("score") for c in sel.get("candidates") or []
                  if isinstance(c, Mapping) and c.get("chosen")), None)  # fmt: skip
    return [
        f"Worse than nominal: in {sel.get('k')}-fold cross-validation even the chosen model "
        f"({sel.get('chosen')}) predicts held-out configurations worse than the nominal robot "
        f"({significant(score, 4, scale=1e3)} mm against "
        f"{significant(sel.get('nominal'), 4, scale=1e3)} mm): the data do not support a "
        "calibration; it was written because --keep-worse asked for it."
    ]


def _kfold_warning(kfold: Mapping[str, Any] | None) -> list[str]:
    if not isinstance(kfold, Mapping):
        return []
    ref = kfold.get("reference")
    cal = kfold.get("position_rms")
    if not isinstance(ref, Mapping) or cal is None or ref.get("position_rms") is None:
        return []
    nom = float(ref["position_rms"])
    if float(cal) <= nom:
        return []
    return [
        f"The k-fold check fired: in {kfold.get('k')}-fold cross-validation the calibrated "
        f"model predicts held-out configurations worse than the nominal one "
        f"({significant(cal, scale=1e3)} mm vs {significant(nom, scale=1e3)} mm RMS, "
        f"{ref.get('estimated', 'frame and markers fitted')} for the nominal): see the likely "
        "causes calibrate printed."
    ]

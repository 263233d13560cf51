"""The model a calibration estimates, chosen by cross-validation (its held-out error).

On small data the full geometry may predict configurations it never saw worse than fewer
parameters; joint compliance may or may not explain what the geometry cannot; orientations
weighted by their estimated noise may pull a small fit. :func:`select_model` cross-validates
the candidates of :func:`model_candidates` on the training data (folds across whole
placements for fixed points when there are enough of them, across rows otherwise) and keeps,
among the candidates in order of complexity, the **simplest one whose held-out error is within
one standard error of the best** (the paired standard error of the difference over the
folds: the "one-standard-error rule"), so that a candidate is taken for what the data show,
not for a difference the fold assignment could reverse. The nominal model (only the sensor
frames and markers fitted) is scored on the same folds: when even the chosen candidate
predicts worse than it, the data do not support a calibration (:attr:`ModelSelection.worse_than_nominal`).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.model import DHModel, KinematicTree
from kalibrot_pin.problem import CalibrationProblem, MeasurementModel, ProblemOptions
from kalibrot_pin.solvers.calibration import calibrate
from kalibrot_pin.solvers.options import CheckOptions, SolverOptions

SELECT_MAX_SAMPLES = 5000
"""Configurations up to which the command line selects the model by default (above: one
fit of the full geometry, as without selection; ``--select cv`` selects anyway)."""
NUMERICAL_TIE = 1e-9
"""[m] Held-out figures closer than this are equal (rounding, not a difference)."""
PRIOR_WIDTHS: tuple[tuple[float, float], ...] = ((2e-3, 2e-3),)
"""The widths (length [m], angle [rad]) of the prior of the regularised candidates."""
SELECT_FOLDS = 5
SELECT_MIN_SAMPLES = 4 * SELECT_FOLDS
"""Configurations from which the command line selects by default (fewer cannot be folded into
training sets that still determine the model: one fit, judged by itself)."""
"""Folds of the selection's cross-validation."""
METRICS: tuple[str, ...] = ("position_rms", "consistency", "point_error", "flatness")
"""The held-out figure a selection compares, the first the data have (positions measured by a
sensor, else the fixed points' consistency, known points' error, planes' flatness, else the
first figure of the measurement types that use rows, :attr:`MeasurementModel.metric_labels`)."""


@dataclass(frozen=True)
class Candidate:
    """One model a calibration may estimate (immutable).

    Attributes:
        name: Short name (``offsets``, ``geometry``, ``geometry + compliance``,
            ``geometry, positions only``...).
        options: The :class:`~kalibrot_pin.problem.ProblemOptions` that define it.
        complexity: Its rank in the order of complexity (lower: simpler); the one-standard-
            error rule prefers lower ranks.
        description: What it estimates, in words.
    """

    name: str
    options: ProblemOptions
    complexity: int
    description: str = ""


@dataclass(frozen=True)
class CandidateScore:
    """A candidate's cross-validated held-out error (immutable).

    Attributes:
        name: The candidate's name. description: What it estimates.
        score: The pooled held-out figure (:attr:`ModelSelection.metric`) [m], or None if a
            fold failed.
        folds: The figure per fold [m] (NaN for a failed fold).
        chosen: Whether the selection kept it.
    """

    name: str
    description: str
    score: float | None
    folds: tuple[float, ...]
    chosen: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {
            "name": self.name,
            "description": self.description,
            "score": self.score,
            "folds": [None if not math.isfinite(v) else float(v) for v in self.folds],
            "chosen": self.chosen,
        }


@dataclass(frozen=True)
class ModelSelection:
    """The outcome of :func:`select_model` (immutable).

    Attributes:
        metric: The held-out figure compared (one of :data:`METRICS`).
        k: Folds. seed: Seed of the fold assignment. folds_by: ``"placements"`` or ``"rows"``.
        candidates: Every candidate's score, in order of complexity.
        chosen: The name of the candidate kept.
        reason: Why it was kept, in words.
        nominal: The nominal model's score on the same folds (sensor frames and markers
            fitted, the robot nominal), or None.
        options: The kept candidate's :class:`~kalibrot_pin.problem.ProblemOptions` (what
            to calibrate with).
    """

    metric: str
    k: int
    seed: int
    folds_by: str
    candidates: tuple[CandidateScore, ...]
    chosen: str
    reason: str
    nominal: float | None = None
    options: ProblemOptions | None = field(default=None, compare=False, repr=False)

    @property
    def chosen_score(self) -> float | None:
        """The kept candidate's held-out figure [m]."""
        return next(c.score for c in self.candidates if c.name == self.chosen)

    @property
    def worse_than_nominal(self) -> bool:
        """Whether even the kept candidate predicts held-out data worse than the nominal model.

        By more than :data:`NUMERICAL_TIE` (data the nominal robot predicts exactly).
        """
        s = self.chosen_score
        return s is not None and self.nominal is not None and s > self.nominal + NUMERICAL_TIE

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (RESULT.json ``selection``)."""
        return {
            "metric": self.metric,
            "k": self.k,
            "seed": self.seed,
            "folds_by": self.folds_by,
            "candidates": [c.to_dict() for c in self.candidates],
            "chosen": self.chosen,
            "reason": self.reason,
            "nominal": self.nominal,
            "worse_than_nominal": self.worse_than_nominal,
        }

    def table(self) -> list[str]:
        """The table as text lines: candidate, k-fold held-out figure, chosen."""
        what = self.metric.replace("_", " ")
        lines = [f"  model selection ({self.k}-fold by {self.folds_by}, held-out {what}):"]
        for c in self.candidates:
            score = "failed" if c.score is None else f"{c.score * 1e3:.4g} mm"
            mark = "  <- chosen" if c.chosen else ""
            lines.append(f"    {c.name:<34} {score}{mark}")
        if self.nominal is not None:
            lines.append(
                f"    {'nominal (frame and markers fitted)':<34} {self.nominal * 1e3:.4g} mm"
            )
        lines.append(f"    {self.reason}")
        return lines


# --------------------------------------------------------------------------- candidates
def model_candidates(
    robot: DHModel | KinematicTree,
    data: MeasurementSet,
    base: ProblemOptions | None = None,
    *,
    gravity: Any = None,
    priors: Sequence[tuple[float, float]] = PRIOR_WIDTHS,
) -> tuple[Candidate, ...]:
    """The candidate models for ``data``, in order of complexity.

    * ``offsets``: the joint zero offsets only (with the sensor frames, markers, fixed
      points and planes the problem estimates anyway);
    * ``geometry``: every DH parameter the set-up can determine (the default);
    * ``geometry, prior W``: the same, each held near its nominal value by a prior of width
      W (lengths [m], angles [rad]; one candidate per width of ``priors``, unless ``base``
      has a prior of its own): after the geometry, so that it is kept only when it predicts
      better by more than a standard error (the geometry alone overfits or fails);
    * ``geometry + compliance``: and the joints' compliances, when ``gravity`` (an inertial
      model) is given and the robot is one chain;
    * with measured orientations, ``positions only``: the simplest of the above that
      :func:`select_model` keeps, with the orientation columns left out of the cost.

    Args:
        robot: The nominal robot.
        data: The training measurements.
        base: The options every candidate starts from (the measurement options, the frame,
            the markers...); its ``estimate``, ``compliance`` and ``gravity`` are replaced.
        gravity: The inertial model for the compliance candidate, or None.
        priors: The prior widths ``(length [m], angle [rad])`` of the regularised candidates.
    """
    opts = ProblemOptions() if base is None else base
    opts = opts.replace(estimate=None, compliance=False, gravity=None)
    structures = [("offsets", opts.replace(estimate=_offsets_estimate(robot, data, opts)),
                   "the joint zero offsets")]  # fmt: skip
    structures.append(("geometry", opts, "every DH parameter the set-up determines"))
    if "prior" not in opts.measurements or opts.measurements["prior"] is None:
        for length, angle in priors:
            with_prior = {**opts.measurements, "prior": (float(length), float(angle))}
            structures.append((
                f"geometry, prior {length * 1e3:g} mm / {angle * 1e3:g} mrad",
                opts.replace(measurements=with_prior),
                "every DH parameter, each held near its nominal value by a prior",
            ))  # fmt: skip
    if gravity is not None and not KinematicTree.of(robot).chains:
        structures.append((
            "geometry + compliance", opts.replace(compliance=True, gravity=gravity),
            "the geometry and the joints' compliances (gravity torques)",
        ))  # fmt: skip
    return tuple(Candidate(n, o, i, d) for i, (n, o, d) in enumerate(structures))


def positions_only(candidate: Candidate) -> Candidate:
    """``candidate`` with the orientation columns left out of the cost."""
    return Candidate(
        f"{candidate.name}, positions only",
        candidate.options.replace(orientation="none"),
        candidate.complexity + 1000,
        f"{candidate.description}, orientations left out",
    )


def _offsets_estimate(
    robot: DHModel | KinematicTree, data: MeasurementSet, opts: ProblemOptions
) -> list[str]:
    """The default estimate with, of the DH parameters, only the main chain's joint offsets.

    The fixed points and planes are left out of the list (they are estimated anyway, per
    data set: a fold without a placement has none of its points).
    """
    probe = CalibrationProblem.for_data(robot, data, opts)
    dh = probe.layout.mask(kinds=["dh"])
    own = probe.layout.mask(roles=["nuisance"])
    offsets = set(probe.model.joint_offset_names)
    return [
        n
        for n, e, d, o in zip(probe.parameter_names, probe.estimate, dh, own, strict=True)
        if e and not o and (not d or n in offsets)
    ]


# --------------------------------------------------------------------------- selection
def select_model(
    robot: DHModel | KinematicTree,
    data: MeasurementSet,
    candidates: Sequence[Candidate],
    *,
    k: int = SELECT_FOLDS,
    seed: int = 0,
    solver: str = "pinv",
    measurements: Sequence[MeasurementModel] = (),
    options: SolverOptions | None = None,
    checks: CheckOptions | None = None,
    auto_weights: bool | None = None,
) -> ModelSelection:
    """Cross-validate ``candidates`` on ``data`` and keep one (see the module's docstring).

    Args:
        robot: The nominal robot.
        data: The training measurements (the held-out set, if any, is not used).
        candidates: The models to compare (:func:`model_candidates`), in any order.
        k: Folds (>= 2): whole placements of fixed points when there are at least ``k``,
            rows otherwise.
        seed: Seed of the fold assignment (the same folds for every candidate).
        solver: As for :func:`~kalibrot_pin.solvers.calibrate`, for every fold.
        measurements: Measurement models besides those found in the data.
        options: The solver's options (``verbose`` is ignored: the folds print nothing).
        checks: The checks around the solver; the data checks run once on ``data`` (a
            slip raises), not on every fold.
        auto_weights: Noise-level weights (as for :func:`~kalibrot_pin.solvers.calibrate`).

    Raises:
        ProblemError: No candidate. DatasetError: Fewer configurations than folds.

    Returns:
        The :class:`ModelSelection`.
    """
    if not candidates:
        raise ProblemError("select_model: no candidate model")
    ordered = sorted(candidates, key=lambda c: c.complexity)
    groups = _fold_groups(data, k)
    run = _fold_run(solver, measurements, options, checks, auto_weights)
    if checks is None or checks.check_data:
        _check_once(robot, data, ordered[0].options, measurements)
    folds = data.kfold(k, rng=seed, groups=groups)
    metric = _metric(robot, data, ordered[0].options)
    scores = [_scores(robot, folds, c.options, run, metric) for c in ordered]
    chosen, reason = _one_standard_error(ordered, scores)
    if _has_orientations(robot, data, ordered[chosen].options):
        chosen, reason = _positions_stage(
            robot, folds, ordered, scores, chosen, reason, run, metric
        )
    nominal = _nominal_score(robot, data, folds, ordered[0].options, run, metric)
    sizes = [test.n_samples for _, test in folds]
    table = tuple(
        CandidateScore(
            c.name, c.description, _pooled(s, metric, sizes), tuple(s), chosen=(i == chosen)
        )
        for i, (c, s) in enumerate(zip(ordered, scores, strict=True))
    )
    return ModelSelection(
        metric, k, seed, "rows" if groups is None else "placements", table,
        ordered[chosen].name, reason,
        _pooled(nominal, metric, sizes) if nominal is not None else None,
        ordered[chosen].options,
    )  # fmt: skip


def _fold_run(
    solver: str,
    measurements: Sequence[MeasurementModel],
    options: SolverOptions | None,
    checks: CheckOptions | None,
    auto_weights: bool | None,
) -> dict[str, Any]:
    """The arguments of every fold's calibration: quiet, without the per-fold data checks."""
    quiet = SolverOptions() if options is None else dataclasses.replace(options, verbose=0)
    # the data checks (unit slips, swapped joints) judge the whole set, not each fold
    fold_checks = dataclasses.replace(checks or CheckOptions(), check_data=False)
    return {
        "solver": solver, "measurements": measurements, "options": quiet,
        "checks": fold_checks, "auto_weights": auto_weights,
    }  # fmt: skip


def _positions_stage(
    robot: DHModel | KinematicTree,
    folds: list[tuple[MeasurementSet, MeasurementSet]],
    ordered: list[Candidate],
    scores: list[list[float]],
    chosen: int,
    reason: str,
    run: dict[str, Any],
    metric: str,
) -> tuple[int, str]:
    """The kept model with positions only, taken if better by more than a standard error.

    Appends the candidate and its scores to ``ordered`` and ``scores``.
    """
    alt = positions_only(ordered[chosen])
    ordered.append(alt)
    scores.append(_scores(robot, folds, alt.options, run, metric))
    better, why = _one_standard_error([ordered[chosen], alt], [scores[chosen], scores[-1]])
    return (len(ordered) - 1, why) if better == 1 else (chosen, reason)


def _check_once(
    robot: DHModel | KinematicTree,
    data: MeasurementSet,
    opts: ProblemOptions,
    measurements: Sequence[MeasurementModel],
) -> None:
    """The data checks of :func:`~kalibrot_pin.solvers.calibrate`, once on the whole set.

    A slip (unit, quaternion order, swapped joints) raises; the warnings are left to the
    calibration that follows (the folds run without the checks).
    """
    from kalibrot_pin.analysis import check_data

    problem = CalibrationProblem.for_data(robot, data, opts, measurements)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_data(problem, data)


def _has_orientations(
    robot: DHModel | KinematicTree, data: MeasurementSet, opts: ProblemOptions
) -> bool:
    """Whether the problem of ``opts`` on ``data`` has orientation rows in its cost."""
    if data.rotations is None or opts.orientation == "none":
        return False
    return CalibrationProblem.for_data(robot, data, opts).orientation != "none"


def _fold_groups(data: MeasurementSet, k: int) -> list[str] | None:
    """Whole placements when there are at least ``k`` of them, else None (rows).

    Raises:
        DatasetError: Fewer configurations than folds.
    """
    if k < 2 or k > data.n_samples:
        raise DatasetError(
            f"model selection: {k} folds need at least {k} configurations (the data have "
            f"{data.n_samples})"
        )
    placements = data.placements()
    if placements is None or len(set(placements.tolist())) < k:
        return None
    return [str(g) for g in placements]


def _metric(robot: DHModel | KinematicTree, data: MeasurementSet, opts: ProblemOptions) -> str:
    """The first of :data:`METRICS` the data's measurement models give."""
    probe = CalibrationProblem.for_data(robot, data, opts)
    if probe.sensors and probe.n_markers:
        return "position_rms"
    keys = [key for m in probe.measurements if m.uses_rows for key in m.metric_labels]
    for key in METRICS[1:]:
        if key in keys:
            return key
    if keys:  # a measurement type of its own: its first figure
        return keys[0]
    raise ProblemError(
        "model selection: the data give no held-out figure to compare (positions, fixed "
        "points, known points or planes)"
    )


def _scores(
    robot: DHModel | KinematicTree,
    folds: list[tuple[MeasurementSet, MeasurementSet]],
    opts: ProblemOptions,
    run: dict[str, Any],
    metric: str,
    *,
    calibration: bool = True,
) -> list[float]:
    """The held-out figure of each fold [m] (NaN where the fit failed or has no figure).

    ``calibration``: a fit that is not a calibration counts as failed (the nominal model's
    folds, which fit no robot parameter by design, are scored anyway).
    """
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for train, test in folds:
            try:
                res = calibrate(robot, train, test=test, problem=opts, **run)
            except DatasetError:  # a fold too small for a candidate: it cannot be scored
                out.append(math.nan)
                continue
            out.append(_figure(res, metric) if res.success or not calibration else math.nan)
    return out


def _figure(res: Any, metric: str) -> float:
    """A result's held-out figure [m]."""
    err = res.test_errors
    value = err.position_rms if metric == "position_rms" else err.metrics.get(metric)
    return math.nan if value is None else float(value)


def _pooled(values: Sequence[float], metric: str, sizes: Sequence[int]) -> float | None:
    """The folds' figure pooled as :func:`~kalibrot_pin.solvers.cross_validate` pools it.

    The position RMS over every held-out configuration (the folds' squares weighted by
    their sizes), the mean of the other figures over the folds.
    """
    v = np.asarray(values, dtype=float)
    if v.size == 0 or not np.all(np.isfinite(v)):
        return None
    if metric == "position_rms":
        n = np.asarray(sizes, dtype=float)
        return float(np.sqrt(np.sum(n * v**2) / np.sum(n)))
    return float(np.mean(v))


def _one_standard_error(
    ordered: Sequence[Candidate], scores: Sequence[Sequence[float]]
) -> tuple[int, str]:
    """The simplest candidate within one paired standard error of the best, and why."""
    arr = np.array(scores, dtype=float)  # (candidates, folds)
    valid = np.all(np.isfinite(arr), axis=1)
    if not np.any(valid):  # the default model: its own fit says what is wrong
        default = [i for i, c in enumerate(ordered) if c.name == "geometry"]
        return (default or [0])[0], "no candidate could be scored on every fold"
    means = np.where(valid, np.nanmean(np.where(valid[:, None], arr, np.nan), axis=1), np.inf)
    best = int(np.argmin(means))
    k = arr.shape[1]
    for i in range(len(ordered)):
        if not valid[i]:
            continue
        d = arr[i] - arr[best]
        se = float(np.std(d, ddof=1) / math.sqrt(k)) if k > 1 else 0.0
        if means[i] <= means[best] + se:
            if i == best:
                return i, f"{ordered[i].name}: the best held-out figure"
            return i, (
                f"{ordered[i].name}: within one standard error ({se * 1e3:.3g} mm) of the best, "
                f"{ordered[best].name}, and simpler"
            )
    return best, f"{ordered[best].name}: the best held-out figure"  # pragma: no cover


def _nominal_score(
    robot: DHModel | KinematicTree,
    data: MeasurementSet,
    folds: list[tuple[MeasurementSet, MeasurementSet]],
    opts: ProblemOptions,
    run: dict[str, Any],
    metric: str,
) -> list[float] | None:
    """The nominal robot's held-out figures (its sensor frames and markers fitted), or None."""
    probe = CalibrationProblem.for_data(robot, data, opts)
    pose = probe.layout.mask(roles=["sensor", "marker"]) & probe.estimate
    names = [n for n, e in zip(probe.parameter_names, pose, strict=True) if e]
    if not names and not probe.layout.mask(roles=["nuisance"]).any():
        return None
    return _scores(robot, folds, opts.replace(estimate=names), run, metric, calibration=False)


__all__ = [
    "METRICS",
    "PRIOR_WIDTHS",
    "NUMERICAL_TIE",
    "SELECT_FOLDS",
    "SELECT_MAX_SAMPLES",
    "SELECT_MIN_SAMPLES",
    "Candidate",
    "CandidateScore",
    "ModelSelection",
    "model_candidates",
    "positions_only",
    "select_model",
]

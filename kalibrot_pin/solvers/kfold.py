"""K-fold cross-validation: how well a calibration predicts configurations it never saw.

:func:`cross_validate` fits the problem on k - 1 folds and predicts the k-th, for each fold,
and pools the held-out errors (positions, orientations, and every measurement type's own
figures: consistency and distance error of fixed points, flatness of planes...). Fixed
points are held out by whole placements (the folds are :meth:`MeasurementSet.placements`),
other data by rows. When DH parameters are estimated, the same folds are also fitted with
the DH model held at its nominal values (only the sensor frames and markers estimated):
the **reference**. A calibrated model that predicts the held-out configurations worse than
that reference overfits, and :func:`overfit_warning` says why, most likely cause first.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kalibrot_pin.data import MeasurementSet
from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.model import DHModel, KinematicTree
from kalibrot_pin.problem import MeasurementModel, ProblemOptions, measurement_types
from kalibrot_pin.results import CalibrationResult
from kalibrot_pin.solvers.calibration import calibrate
from kalibrot_pin.solvers.options import CheckOptions, SolverOptions

FEW_EQUATIONS_PER_PARAMETER = 5
"""Fewer residual equations per estimated parameter than this support "too few
configurations" (the noise fitted into the parameters inflates held-out errors by
``sqrt((r + 1) / (r - 1))``, 22 % at r = 5)."""
NOISY_RESIDUAL = 0.01
"""A training RMS corrected for the fitted parameters (``train * sqrt(E / (E - n))``, the
noise estimate of a right model) above this [m] is more than the sensors used for
calibration measure (tracker 0.01-0.1 mm, motion capture about 1 mm, a camera a few mm):
the data hold errors other than noise."""
CORRUPT_FACTOR = 2.0
"""A held-out RMS above this times what fitting the noise explains (``train * sqrt((E_f + n)
/ (E_f - n))``, E_f equations of a fold's training part, n parameters) points at corrupt
data; judged only with at least :data:`FEW_EQUATIONS_PER_PARAMETER` equations per parameter
in a fold (with fewer, held-out errors of an ill-conditioned fit are not predictable)."""


@dataclass(frozen=True)
class CrossValidation:
    """Held-out errors of k fits, each on k - 1 folds (immutable).

    Attributes:
        k: Number of folds. seed: The seed of the fold assignment.
        position_rms: Pooled held-out position RMS [m] (None without points).
        orientation_rms: Pooled held-out rotation RMS [rad] (None without orientations).
        metrics: The measurement types' held-out figures [m], each the mean over the folds
            that have it (``consistency``, ``distance_error``, ``flatness``...).
        folds: Per fold, a JSON-ready dictionary (``fold``, ``train_samples``, ``test_rows``,
            ``train_position_rms``, ``test_position_rms``, ``test_orientation_rms``,
            ``success``; by placement: ``test_placements`` and ``test_<metric>``).
        reference: The same folds with the DH model held nominal (``estimated``: what was
            fitted, ``position_rms``, ``orientation_rms``), or None.
    """

    k: int
    seed: Any
    position_rms: float | None
    orientation_rms: float | None
    metrics: dict[str, float] = field(default_factory=dict)
    folds: tuple[dict[str, Any], ...] = ()
    reference: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (RESULT.json ``kfold``)."""
        out: dict[str, Any] = {
            "k": self.k,
            "seed": self.seed,
            "position_rms": self.position_rms,
            "orientation_rms": self.orientation_rms,
            "consistency": self.metrics.get("consistency"),
            "distance_error": self.metrics.get("distance_error"),
            "metrics": dict(self.metrics),
            "folds": [dict(f) for f in self.folds],
        }
        if self.reference is not None:
            out["reference"] = dict(self.reference)
        return out

    def summary(self) -> str:
        """One line: the held-out figures it has, and the reference's."""
        parts = (
            [] if self.position_rms is None else [f"position RMS {self.position_rms * 1e3:.4g} mm"]
        )
        labels = _metric_labels()
        for key, value in self.metrics.items():
            what = labels.get(key, key.replace("_", " "))
            parts.append(
                f"{what} {value * 1e3:.4g} mm" + (" (by placement)" if key == "consistency" else "")
            )
        if self.orientation_rms is not None:
            parts.append(f"rotation RMS {math.degrees(self.orientation_rms):.4g} deg")
        line = f"  {self.k}-fold held-out: " + ", ".join(parts)
        ref = self.reference
        if ref is not None and ref["position_rms"] is not None:
            line += f"; nominal model ({ref['estimated']}): {ref['position_rms'] * 1e3:.4g} mm"
        return line


def _metric_labels() -> dict[str, str]:
    return {k: v for cls in measurement_types() for k, v in cls.metric_labels.items()}


def cross_validate(
    model: DHModel | KinematicTree,
    data: MeasurementSet,
    k: int,
    *,
    solver: str = "pinv",
    problem: ProblemOptions | None = None,
    measurements: Sequence[MeasurementModel] = (),
    options: SolverOptions | None = None,
    checks: CheckOptions | None = None,
    auto_weights: bool | None = None,
    seed: int = 0,
    result: CalibrationResult | None = None,
) -> CrossValidation:
    """K-fold cross-validation of :func:`~kalibrot_pin.solvers.calibrate` on ``data``.

    Every fold is calibrated as :func:`~kalibrot_pin.solvers.calibrate` would with the same
    arguments; the folds print nothing (``options.verbose`` is ignored).

    Args:
        model: The nominal robot (a DH model or a kinematic tree).
        data: The measurements to fold.
        solver: ``"pinv"`` or ``"qp"``.
        problem: The problem options.
        measurements: Measurement models besides those found in the data.
        options: The solver's options.
        checks: The checks around the solver.
        auto_weights: As for :func:`~kalibrot_pin.solvers.calibrate`.
        k: Number of folds (>= 2): whole placements of fixed points, rows otherwise.
        seed: Seed of the fold assignment.
        result: The calibration on all of ``data``, if known: when it estimates DH
            parameters, the reference folds are fitted too and, if the calibrated model
            predicts worse than the reference, :func:`overfit_warning` is issued.

    Raises:
        DatasetError: More folds than configurations (or placements).

    Returns:
        The :class:`CrossValidation`.
    """
    _check_fold_count(data, k)
    quiet = SolverOptions() if options is None else _quiet(options)
    run = {
        "solver": solver, "problem": problem, "measurements": measurements, "options": quiet,
        "checks": checks, "auto_weights": auto_weights,
    }  # fmt: skip
    out = _folds(model, data, k, seed, run)
    if result is None:
        return out
    reference = _reference(result, model, data, k, seed, run)
    if reference is None:
        return out
    out = CrossValidation(out.k, out.seed, out.position_rms, out.orientation_rms, out.metrics,
                          out.folds, reference)  # fmt: skip
    cal, nom = out.position_rms, reference["position_rms"]
    if cal is not None and nom is not None and cal > nom:
        warnings.warn(overfit_warning(result, data, out, nom, reference["estimated"]), stacklevel=2)
    return out


def _check_fold_count(data: MeasurementSet, k: int) -> None:
    """Raise :class:`DatasetError` if ``data`` have fewer configurations (placements) than k."""
    groups = data.placements()
    if groups is None and k > data.n_samples:
        raise DatasetError(f"--kfold {k}: the data have only {data.n_samples} configurations")
    if groups is not None and k > len(set(groups.tolist())):
        raise DatasetError(
            f"--kfold {k}: the data have only {len(set(groups.tolist()))} placements (the folds "
            "hold out whole placements)"
        )


def _quiet(options: SolverOptions) -> SolverOptions:
    import dataclasses

    return dataclasses.replace(options, verbose=0, callback=None)


def _reference(
    result: CalibrationResult,
    model: DHModel | KinematicTree,
    data: MeasurementSet,
    k: int,
    seed: int,
    run: dict[str, Any],
) -> dict[str, Any] | None:
    """The reference folds (DH model nominal), when the calibration estimates DH parameters."""
    problem = result.problem
    layout = problem.layout
    est = np.asarray(problem.estimate, dtype=bool)
    if not np.any(est & layout.mask(blocks=["dh"])):
        return None
    pose = [
        n
        for n, e in zip(
            problem.parameter_names, est & layout.mask(roles=["sensor", "marker"]), strict=True
        )
        if e
    ]
    base = run["problem"] or ProblemOptions()
    if pose:
        ref_run = dict(run, problem=base.replace(estimate=pose))
    else:
        import dataclasses

        ref_run = dict(run, options=dataclasses.replace(run["options"], max_iter=0))
    ref = _folds(model, data, k, seed, ref_run)
    return {
        "estimated": "frame and markers fitted" if pose else "nothing fitted",
        "position_rms": ref.position_rms,
        "orientation_rms": ref.orientation_rms,
    }


def _folds(
    model: DHModel | KinematicTree, data: MeasurementSet, k: int, seed: int, run: dict[str, Any]
) -> CrossValidation:
    """Fit on k - 1 folds, predict the k-th; per-fold and pooled held-out errors."""
    folds = []
    pool = _Pool()
    placements = data.placements()
    groups = None if placements is None else [str(g) for g in placements]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i, (train, test) in enumerate(data.kfold(k, rng=seed, groups=groups)):
            res = calibrate(model, train, test=test, **run)
            err = res.test_errors
            assert err is not None  # a test set was given
            fold = _fold_record(i, train, test, res, by_placement=groups is not None)
            pool.add(fold["test_metrics"], err, test.n_samples)
            folds.append(fold)
    return CrossValidation(
        k=k,
        seed=seed,
        position_rms=pool.rms(pool.pos2, pool.n_pos),
        orientation_rms=pool.rms(pool.ori2, pool.n_ori),
        metrics={key: float(np.mean(v)) for key, v in pool.metrics.items()},
        folds=tuple(folds),
    )


def _fold_record(
    i: int,
    train: MeasurementSet,
    test: MeasurementSet,
    res: CalibrationResult,
    *,
    by_placement: bool,
) -> dict[str, Any]:
    """The JSON-ready dictionary of fold ``i`` (see :attr:`CrossValidation.folds`)."""
    err = res.test_errors
    assert err is not None
    fold: dict[str, Any] = {
        "fold": i + 1,
        "train_samples": train.n_samples,
        "test_rows": [int(r) for r in test.rows] if test.rows is not None else None,
        "train_position_rms": res.train_errors.position_rms,
        "test_position_rms": err.position_rms,
        "test_orientation_rms": err.orientation_rms,
        "success": bool(res.success),
    }
    figures = {key: v for key, v in err.metrics.items() if ":" not in key}
    if by_placement:
        held = test.placements()
        fold["test_placements"] = [] if held is None else sorted(set(held.tolist()))
        fold["test_consistency"] = figures.get("consistency")
        fold["test_distance_error"] = figures.get("distance_error")
    fold["test_metrics"] = figures
    return fold


@dataclass
class _Pool:
    """The held-out errors pooled over the folds: sums of squares and counts."""

    pos2: float = 0.0
    ori2: float = 0.0
    n_pos: int = 0
    n_ori: int = 0
    metrics: dict[str, list[float]] = field(default_factory=dict)

    def add(self, figures: dict[str, float], err: Any, n: int) -> None:
        """Add one fold's figures (maxima left out) and errors over its ``n`` configurations."""
        for key, v in figures.items():
            if not key.endswith("_max"):
                self.metrics.setdefault(key, []).append(v)
        if err.position_rms is not None:
            self.pos2 += err.position_rms**2 * n
            self.n_pos += n
        if err.orientation_rms is not None:
            self.ori2 += err.orientation_rms**2 * n
            self.n_ori += n

    @staticmethod
    def rms(sum2: float, n: int) -> float | None:
        """The pooled RMS (None without any configuration)."""
        return float(np.sqrt(sum2 / n)) if n else None


def overfit_warning(
    result: CalibrationResult, data: MeasurementSet, cv: CrossValidation, nom: float, what: str
) -> str:
    """What is known when the calibrated model predicts held-out data worse than the nominal.

    The held-out and training figures, then the likely causes, most likely first: corrupt or
    mislabelled data (when configurations lie more than twice the outlier threshold off, one
    fold predicts far worse than the others, the training residual corrected for the fitted
    parameters exceeds :data:`NOISY_RESIDUAL`, or the held-out error is more than
    :data:`CORRUPT_FACTOR` times what fitting the noise into the parameters explains), too
    few configurations (only when there are fewer than :data:`FEW_EQUATIONS_PER_PARAMETER`
    residual equations per estimated parameter), and overfitting.
    """
    cal, k = cv.position_rms, cv.k
    assert cal is not None
    problem = result.problem
    E = int(problem.sample_dofs(problem.observations(data)).sum())
    n, M = len(result.estimated_names), data.n_samples
    train = result.train_errors.position_rms
    known = (
        f"the calibrated model predicts held-out configurations worse than the nominal one "
        f"({cal * 1e3:.4g} mm vs {nom * 1e3:.4g} mm RMS, {k}-fold, {what} for the nominal)"
    )
    if train is not None:
        known += f"; it fits its training data to {train * 1e3:.4g} mm"
    known += f" with {n} parameters from {M} configurations ({E} equations)"
    evidence = _corruption_evidence(result, cv, train, E, n)
    causes = []
    if evidence:
        named = any(e.startswith(("fold", "1 ", "2 ")) or "configuration(s)" in e for e in evidence)
        causes.append(
            "corrupt or mislabelled data: "
            + "; ".join(evidence)
            + ("; check those rows (--exclude-rows)" if named else "; check the marker labels")
            + " or try --loss huber"
        )
    if E < FEW_EQUATIONS_PER_PARAMETER * n:
        causes.append(
            f"too few configurations: {E / max(n, 1):.3g} equations per parameter (fewer than "
            f"{FEW_EQUATIONS_PER_PARAMETER}); measure more configurations or estimate fewer "
            "(--estimate, --fix)"
        )
    causes.append(
        "overfitting: some estimated parameters are poorly excited by these configurations "
        "(see their standard deviations in the result); estimate fewer (--estimate, --fix) or "
        "spread the configurations over the workspace"
    )
    listed = "; ".join(f"({i}) {c}" for i, c in enumerate(causes, 1))
    return f"{known}. Likely causes, most likely first: {listed}"


def _corruption_evidence(
    result: CalibrationResult, cv: CrossValidation, train: float | None, E: int, n: int
) -> list[str]:
    """The signs of corrupt data: gross outliers, one bad fold, a noisy or far residual."""
    evidence = _gross_outliers(result) + _bad_fold(cv)
    cal = cv.position_rms
    if train is not None and cal is not None and E > n:
        evidence += _residual_evidence(train, cal, cv.k, E, n)
    return evidence


def _gross_outliers(result: CalibrationResult) -> list[str]:
    """Configurations twice the outlier threshold (6 robust sigmas) off: not noise of an overfit."""
    gross = [o for o in result.outliers if o.position_error > 2.0 * result.outlier_threshold]
    if not gross:
        return []
    listed = ", ".join(str(o.row) for o in gross[:8])
    more = ", ..." if len(gross) > 8 else ""
    return [
        f"{len(gross)} configuration(s) more than twice the outlier threshold "
        f"({result.outlier_threshold * 1e3:.3g} mm) off, at CSV lines {listed}{more}"
    ]


def _bad_fold(cv: CrossValidation) -> list[str]:
    """One fold (of at least 3) predicted more than 3 times worse than the others' median."""
    folds = [f for f in cv.folds if f["test_position_rms"] is not None]
    if len(folds) < 3:
        return []
    errs = np.array([f["test_position_rms"] for f in folds])
    worst = int(np.argmax(errs))
    rest = float(np.median(np.delete(errs, worst)))
    if not errs[worst] > 3.0 * rest:
        return []
    f = folds[worst]
    rows_of = "" if f["test_rows"] is None else f" (CSV lines {_rows(f['test_rows'])})"
    return [
        f"fold {f['fold']}{rows_of} is predicted to {errs[worst] * 1e3:.4g} mm, the "
        f"others to {rest * 1e3:.4g} mm (median)"
    ]


def _residual_evidence(train: float, cal: float, k: int, E: int, n: int) -> list[str]:
    """A training residual above a sensor's noise; a held-out error beyond fitted noise."""
    evidence = []
    sigma = train * math.sqrt(E / (E - n))
    if sigma > NOISY_RESIDUAL:
        evidence.append(
            f"the training residual, {sigma * 1e3:.4g} mm once corrected for the {n} "
            f"fitted parameters, is more than a sensor's noise (> {NOISY_RESIDUAL * 1e3:g} mm)"
        )
    E_fold = E * (k - 1) / k
    expected = train * math.sqrt((E_fold + n) / max(E_fold - n, 1e-300))
    if E_fold >= FEW_EQUATIONS_PER_PARAMETER * n and cal > CORRUPT_FACTOR * expected:
        evidence.append(
            f"the held-out error is {cal / expected:.3g} times what fitting the noise into "
            f"{n} parameters explains ({expected * 1e3:.4g} mm)"
        )
    return evidence


def _rows(rows: list[int]) -> str:
    shown = ", ".join(str(r) for r in rows[:8])
    return shown + (", ..." if len(rows) > 8 else "")


__all__ = [
    "CORRUPT_FACTOR",
    "FEW_EQUATIONS_PER_PARAMETER",
    "NOISY_RESIDUAL",
    "CrossValidation",
    "cross_validate",
    "overfit_warning",
]

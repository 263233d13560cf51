"""``calibrate``'s model choice: ``--model``, ``--select``, ``--inertias`` (joint compliance).

By default on small data (at most :data:`~kalibrot_pin.solvers.SELECT_MAX_SAMPLES`
configurations) and without an option that already says what to estimate, the model is
chosen by cross-validation among the candidates of
:func:`~kalibrot_pin.solvers.model_candidates` (:func:`~kalibrot_pin.solvers.select_model`);
``--model`` forces one, ``--select cv`` selects on large data too, ``--select off`` fits the
geometry as before. Joint compliance is a candidate when an inertial model is known: the
calibration URDF's own ``<inertial>`` tags, or ``--inertias SOURCE``.
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import _Robot
from kalibrot_pin.exceptions import DataWarning, ProblemError, URDFError

MODELS = ("auto", "offsets", "geometry", "compliance")
"""``--model`` choices."""
EXPLICIT = (
    ("--estimate", "estimate"),
    ("--fix", "fix"),
    ("--positions-only", "positions_only"),
    ("--components", "components"),
    ("--weights", "weights"),
    ("--all-parameters", "all_parameters"),
    ("--unit-weights", "unit_weights"),
    ("--auto-weights", "auto_weights"),
)
"""Options that already say what is estimated or weighted: no selection by default."""


def add_model_choice(g: argparse._ArgumentGroup) -> None:
    """``--model``, ``--select``, ``--inertias`` and ``--payload``, in the group ``g``."""
    g.add_argument(
        "--model",
        choices=MODELS,
        help="what to estimate: 'auto' (default: chosen by cross-validation on small data, "
        "else the geometry), 'offsets' (joint zero offsets), 'geometry' (every DH parameter the "
        "set-up determines), 'compliance' (the geometry and the joints' compliances)",
    )
    g.add_argument(
        "--select",
        choices=("auto", "cv", "off"),
        help="the cross-validated choice: 'auto' (default: up to 5000 configurations and no "
        "--estimate/--fix/--positions-only/--weights/--components), 'cv' (always), 'off'",
    )
    g.add_argument(
        "--inertias",
        metavar="SOURCE",
        help="the robot's inertial model for joint compliance when the URDF has no <inertial> "
        "tags: a URDF file or an example-robot-data robot with the same joints and axes (e.g. "
        "panda)",
    )
    g.add_argument(
        "--payload",
        metavar="KG,X,Y,Z",
        help="a payload at the tip for the compliance's gravity torques: its mass [kg] and "
        "centre of mass in the tip frame (in --length-unit)",
    )


def add_keep_worse(g: argparse._ArgumentGroup) -> None:
    """``--keep-worse``: write a calibration the cross-validated choice finds worse (exit 5)."""
    g.add_argument(
        "--keep-worse",
        action="store_true",
        help="write the calibration even when it predicts held-out configurations worse than "
        "the nominal model (exit 5 otherwise, nothing written)",
    )


def gravity_of(args: argparse.Namespace, robot: _Robot) -> Any:
    """The inertial model for joint compliance (a GravityModel), or None.

    ``--inertias`` (its errors are the user's), else the calibration URDF's own inertias
    when it has them (a URDF without ``<inertial>`` tags, a DH model or a tree: None).

    Raises:
        URDFError: ``--inertias`` that cannot be read, lacks a joint or turns about another
            axis.
        ProblemError: ``--inertias`` without a URDF chain, or with a tree.
    """
    from kalibrot_pin.urdf import gravity_model

    source = getattr(args, "inertias", None)
    single = robot.chain is not None and robot.sensor_chain is None and not robot.branches
    if source is not None:
        if not single:
            raise ProblemError(
                "--inertias: joint compliance is modelled on one URDF chain (not a DH model, "
                "a sensor on the robot or several tips)"
            )
        src: str | Path = Path(source) if Path(source).is_file() else source
        gravity = gravity_model(robot.chain, src)
        _warn_gap(gravity)
        return _with_payload(args, gravity)
    if not single:
        if getattr(args, "payload", None) is not None:
            raise ProblemError("--payload: joint compliance is modelled on one URDF chain")
        return None
    try:
        return _with_payload(args, gravity_model(robot.chain))
    except URDFError:  # no <inertial> tags: compliance is not a candidate
        if getattr(args, "payload", None) is not None:
            raise ProblemError(
                "--payload needs the robot's inertias: its URDF has no <inertial> tags; give "
                "--inertias"
            ) from None
        return None


def _with_payload(args: argparse.Namespace, gravity: Any) -> Any:
    """``gravity`` with ``--payload KG,X,Y,Z`` at the tip (unchanged without it)."""
    from kalibrot_pin.cli._common import number
    from kalibrot_pin.data.csv import LENGTH_UNITS

    text = getattr(args, "payload", None)
    if text is None:
        return gravity
    try:
        values = [number(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 4 or not values[0] >= 0:
        raise ProblemError(
            f"--payload: expected KG,X,Y,Z (a mass >= 0 and the centre of mass in the tip "
            f"frame), got {text!r}"
        )
    scale = LENGTH_UNITS[getattr(args, "length_unit", None) or "m"]
    return gravity.with_payload(values[0], [v * scale for v in values[1:]], gravity.tip_link)


def _warn_gap(gravity: Any) -> None:
    """Say how far the inertial model's joint origins are from the calibration URDF's."""
    if gravity.origin_gap > 1e-3:
        warnings.warn(
            f"--inertias {gravity.source}: its joint origins are up to "
            f"{gravity.origin_gap * 1e3:.3g} mm from the calibration URDF's (the torques change "
            "by about that fraction of the arm's length)",
            DataWarning,
            stacklevel=3,
        )


def selection_wanted(args: argparse.Namespace, robot: _Robot, data: Any) -> bool:
    """Whether the model is chosen by cross-validation (see the module's docstring)."""
    from kalibrot_pin.solvers import SELECT_MAX_SAMPLES, SELECT_MIN_SAMPLES

    select = _asked_selection(args)
    if select is not None:
        return select
    if data.n_samples < SELECT_MIN_SAMPLES:  # too few to fold: one fit, judged by itself
        return False
    masked = robot.spec is not None and robot.spec.estimate is not None  # the DH file says
    if masked or any(_given(args, a) for _, a in EXPLICIT):
        return False
    return bool(data.n_samples <= SELECT_MAX_SAMPLES)


def _asked_selection(args: argparse.Namespace) -> bool | None:
    """What --select / --model say of the selection: on, off, or None (the default decides)."""
    select = getattr(args, "select", None) or "auto"
    model = getattr(args, "model", None) or "auto"
    if select == "cv" and model != "auto":
        raise ProblemError(f"--select cv and --model {model}: give one of them")
    if select == "off" or model != "auto":
        return False
    return True if select == "cv" else None


def _given(args: argparse.Namespace, attr: str) -> bool:
    """Whether an option was given (an empty ``--estimate ""`` is given)."""
    return getattr(args, attr, None) not in (None, False)


def forced_options(args: argparse.Namespace, robot: _Robot, data: Any, problem: Any) -> Any:
    """``problem`` as ``--model offsets / geometry / compliance`` says (``auto``: unchanged).

    Raises:
        ProblemError: ``--model compliance`` without an inertial model, or with options
            that say what to estimate.
    """
    model = getattr(args, "model", None) or "auto"
    if model in ("auto", "geometry"):
        return problem
    given = [o for o, a in EXPLICIT[:2] if _given(args, a)]
    if given:
        raise ProblemError(f"--model {model} and {given[0]}: give one of them")
    from kalibrot_pin.solvers import model_candidates

    gravity = gravity_of(args, robot)
    if model == "compliance" and gravity is None:
        raise ProblemError(
            "--model compliance needs the robot's inertias: its URDF has no <inertial> tags; "
            "give --inertias (a URDF file or an example-robot-data robot of the same robot)"
        )
    name = {"offsets": "offsets", "compliance": "geometry + compliance"}[model]
    cands = model_candidates(robot.tree, data, problem, gravity=gravity)
    return next(c for c in cands if c.name == name).options


def choose(
    args: argparse.Namespace, robot: _Robot, data: Any, settings: dict[str, Any], progress: Any
) -> tuple[dict[str, Any], Any]:
    """(the calibration's settings with the chosen model, the ModelSelection or None).

    ``progress``: the command's progress reporter (a step while the candidates are fitted).
    """
    problem = forced_options(args, robot, data, settings["problem"])
    if problem is not settings["problem"] or not selection_wanted(args, robot, data):
        return dict(settings, problem=problem), None
    from kalibrot_pin.problem import CalibrationProblem
    from kalibrot_pin.solvers import model_candidates, select_model

    # the data's own refusals first (too few seatings, a plane touched twice...): as without
    # selection, not from a fold
    CalibrationProblem.for_data(robot.tree, data, problem).observations(data)
    gravity = gravity_of(args, robot)
    cands = model_candidates(robot.tree, data, problem, gravity=gravity)
    run = {k: settings[k] for k in ("solver", "options", "checks", "auto_weights")}
    with progress.step("choosing the model by cross-validation"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        selection = select_model(robot.tree, data, cands, seed=args.seed or 0, **run)
    return dict(settings, problem=selection.options), selection


__all__ = [
    "EXPLICIT",
    "MODELS",
    "add_keep_worse",
    "add_model_choice",
    "choose",
    "forced_options",
    "gravity_of",
    "selection_wanted",
]

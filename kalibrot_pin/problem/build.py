"""Building a calibration problem from a robot and measurement models (the one factory).

:func:`models_for_data` asks every registered measurement type
(:func:`~kalibrot_pin.problem.measurements.measurement_types`) for its models on some data
and options; :func:`problem_fields` turns a robot (a
:class:`~kalibrot_pin.model.KinematicTree`), models and :class:`ProblemOptions` into the
fields of a :class:`~kalibrot_pin.problem.CalibrationProblem`: the parameter layout (the
robot's chains, then the blocks the models declare and bring), the initial values, the
estimate mask, what the set-up cannot determine (the gauge), the weights and the bounds.
Nothing here asks which kind a model is: every decision is a model's answer to the
contract of :class:`~kalibrot_pin.problem.measurements.MeasurementModel`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.model import SENSOR_CHAIN, DHModel, KinematicTree
from kalibrot_pin.problem.blocks import ComplianceBlock, DHBlock, ParameterBlock, PoseBlock
from kalibrot_pin.problem.compliance import COMPLIANCE_BLOCK
from kalibrot_pin.problem.layout import ParameterLayout
from kalibrot_pin.problem.measurements import (
    SCALE,
    WORLD,
    MeasurementModel,
    ModelContext,
    measurement_options,
    measurement_types,
)
from kalibrot_pin.problem.options import (
    KNOWN_NOISE_WEIGHT,
    ProblemOptions,
    bounds_option,
    markers_option,
    mask_from,
    measurement_frame_option,
    weights_option,
)
from kalibrot_pin.problem.rigid import rigid_parameters
from kalibrot_pin.problem.state import (
    BASE_BLOCK,
    DH_BLOCK,
    MARKER_ROTATION_BLOCK,
    TOOL_BLOCK,
    CalibrationState,
    base_block,
    dh_block,
    marker_block,
    tool_block,
)

BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- models
def models_for_data(
    robot: DHModel | KinematicTree,
    data: Any,
    options: ProblemOptions | None = None,
    extra: Sequence[MeasurementModel] = (),
) -> tuple[MeasurementModel, ...]:
    """The measurement models of ``data``: ``extra``, then every registered type's.

    Each type's :meth:`~MeasurementModel.from_data` runs in the registry's order with the
    labels the models before it claimed (a known point's label is not also a free socket).

    Raises:
        ProblemError: An unknown measurement option, or a type's own refusal.
    """
    tree = KinematicTree.of(robot)
    opts = ProblemOptions() if options is None else options
    known = {o.name for o in measurement_options()}
    unknown = sorted(set(opts.measurements) - known)
    if unknown:
        raise ProblemError(
            f"unknown measurement option(s) {unknown}; the registered measurement types read "
            f"{sorted(known)}"
        )
    claimed = frozenset().union(*(m.claims() for m in extra))
    context = ModelContext(tree, opts.orientation, opts.measurements, claimed)
    models = list(extra)
    for cls in measurement_types():
        new = cls.from_data(data, context)
        models += new
        claimed = claimed.union(*(m.claims() for m in new))
        context = dataclasses.replace(context, claimed=claimed)
    return tuple(models)


def check_models(models: Sequence[MeasurementModel]) -> None:
    """At least one measuring model, distinct names, each kind's own checks.

    Raises:
        ProblemError: No model, no model that measures data, duplicate names, or a kind's
            refusal (a distance given twice...).
    """
    if not models:
        raise ProblemError("a problem needs at least one measurement model")
    for m in models:
        if not isinstance(m, MeasurementModel):
            raise ProblemError(
                f"measurement models must be MeasurementModel objects, got {type(m).__name__}"
            )
    for cls in dict.fromkeys(type(m) for m in models):
        cls.check_models(models)
    _check_names(models)
    if not any(m.uses_rows for m in models):
        raise ProblemError(
            "a problem needs measured points, orientations, fixed points or plane contacts "
            f"(its models {[m.name for m in models]} measure nothing)"
        )


def _check_names(models: Sequence[MeasurementModel]) -> None:
    """Every model of a problem needs its own name.

    Raises:
        ProblemError: Two models of one name (naming both kinds).
    """
    seen: dict[str, MeasurementModel] = {}
    for m in models:
        if m.name in seen:
            raise ProblemError(
                f"two measurement models are named {m.name!r} ({seen[m.name].kind} and "
                f"{m.kind}); each model of a problem needs its own name"
            )
        seen[m.name] = m


# --------------------------------------------------------------------------- blocks
def robot_blocks(tree: KinematicTree) -> list[ParameterBlock]:
    """DH, base and tool of the main chain, then of each extra chain.

    The sensor chain's tool (the sensor mount) is a ``sensor`` role block.
    """
    blocks: list[ParameterBlock] = [
        DHBlock.of(tree.main),
        PoseBlock(name=BASE_BLOCK, role="robot", owner="base", prefix="base"),
        PoseBlock(name=TOOL_BLOCK, role="robot", owner="tool", prefix="tool"),
    ]
    for c, cm in tree.chains.items():
        mount = c == SENSOR_CHAIN
        blocks += [
            DHBlock.of(cm, name=dh_block(c), prefix=f"{c}_"),
            PoseBlock(name=base_block(c), role="robot", owner=f"{c}_base", prefix=f"{c}_base"),
            PoseBlock(
                name=tool_block(c),
                role="sensor" if mount else "robot",
                owner="sensor_mount" if mount else f"{c}_tool",
                prefix="mount" if mount else f"{c}_tool",
            ),
        ]
    return blocks


def compliance_blocks(tree: KinematicTree, options: ProblemOptions) -> list[ParameterBlock]:
    """The main chain's joint compliances when ``options.compliance`` asks for them.

    Raises:
        ProblemError: Compliance on a robot of several chains, joint names not of the
            chain, or torques of other joints.
    """
    if options.compliance is False:
        return []
    main = tree.main
    if tree.chains:
        raise ProblemError(
            "`compliance`: joint compliance is modelled on one chain (the torques of a tree's "
            "joints depend on every branch); calibrate without it, or chain by chain"
        )
    if not isinstance(options.compliance, bool):
        unknown = [j for j in options.compliance if j not in main.joint_names]
        if unknown:
            raise ProblemError(
                f"`compliance`: unknown joint(s) {unknown}; the chain's joints are "
                f"{list(main.joint_names)}"
            )
    missing = [j for j in main.joint_names if j not in tuple(options.gravity.joint_names)]
    if missing:
        raise ProblemError(
            f"`gravity` gives the torques of {list(options.gravity.joint_names)}, not of the "
            f"chain's joint(s) {missing}"
        )
    return [ComplianceBlock.of(main.joint_names, main.joint_types, name=COMPLIANCE_BLOCK)]


def compliance_mask(layout: ParameterLayout, options: ProblemOptions) -> BoolArray:
    """The compliances ``options.compliance`` estimates (all of the block with True)."""
    mask = layout.mask(blocks=[COMPLIANCE_BLOCK]) if COMPLIANCE_BLOCK in layout else None
    if mask is None:
        return np.zeros(layout.size, dtype=bool)
    if not isinstance(options.compliance, bool):
        names = np.array(layout.names)
        mask &= np.isin(names, [f"compliance_{j}" for j in options.compliance])
    return mask


def model_blocks(models: Sequence[MeasurementModel]) -> list[ParameterBlock]:
    """The blocks the models declare (one per name) and bring (one per model).

    Raises:
        ProblemError: Two models declare different blocks of one name, or bring one twice.
    """
    declared: dict[str, ParameterBlock] = {}
    for m in models:
        for b in m.declared_blocks():
            first = declared.setdefault(b.name, b)
            if first != b:
                raise ProblemError(
                    f"measurement {m.name!r} declares the block {b.name!r} as {b!r}, another "
                    f"model as {first!r}"
                )
    own: dict[str, ParameterBlock] = {}
    for m in models:
        for b in m.new_blocks():
            if b.name in own or b.name in declared:
                raise ProblemError(f"measurement {m.name!r} brings the block {b.name!r} again")
            own[b.name] = b
    return [*declared.values(), *own.values()]


def _marker_count(layout: ParameterLayout) -> int:
    """Number of marker point blocks, which must be ``marker1 .. markerK``."""
    names = [b.name for b in layout if b.role == "marker" and b.kind == "point"]
    K = len(names)
    if sorted(names) != sorted(marker_block(k + 1) for k in range(K)):
        raise ProblemError(f"the markers must be marker1 .. marker{K}, got {names}")
    return K


def initial_values(
    tree: KinematicTree,
    layout: ParameterLayout,
    models: Sequence[MeasurementModel],
    frame: FloatArray,
    options: ProblemOptions,
) -> tuple[dict[str, Any], bool]:
    """The value of every block before any data, and whether the markers are estimated.

    The robot's chains at their nominal values; every sensor frame (a ``sensor`` role pose
    that is not a chain's mount) at ``frame``; the markers and the tracked frame's rotation
    from ``options.markers``; each model's own blocks at its
    :meth:`~MeasurementModel.initial_values` (else the block's neutral value).
    """
    values = _chain_values(tree)
    if COMPLIANCE_BLOCK in layout:  # rigid joints until the data say otherwise
        values[COMPLIANCE_BLOCK] = np.zeros(tree.main.n_joints)
    K = _marker_count(layout)
    mk, R_X, est_markers = markers_option(options.markers, K)
    for b in layout:
        if b.name not in values:
            values.update(_set_up_value(b, frame, mk, R_X))
    for m in models:
        values.update(m.initial_values())
    missing = [b.name for b in layout if b.name not in values]
    if missing:
        raise ProblemError(f"no initial value for the block(s) {missing}")
    return values, est_markers


def _chain_values(tree: KinematicTree) -> dict[str, Any]:
    """The DH table, base and tool of every chain of ``tree``, at their nominal values."""
    values: dict[str, Any] = {
        DH_BLOCK: tree.main.params,
        BASE_BLOCK: tree.main.base,
        TOOL_BLOCK: tree.main.tool,
    }
    for c, cm in tree.chains.items():
        values.update({dh_block(c): cm.params, base_block(c): cm.base, tool_block(c): cm.tool})
    return values


def _set_up_value(
    b: ParameterBlock, frame: FloatArray, mk: FloatArray, R_X: FloatArray
) -> dict[str, Any]:
    """The value of a set-up block from the options: a sensor frame, a marker, ``R_X``.

    ``{}`` for any other block (a model's own: :meth:`~MeasurementModel.initial_values`).
    """
    if b.role == "sensor" and b.kind == "pose":
        return {b.name: frame}
    if b.name == MARKER_ROTATION_BLOCK:
        return {b.name: R_X}
    if b.role == "marker" and b.kind == "point":
        return {b.name: mk[int(b.name[len("marker") :]) - 1]}
    return {}


# --------------------------------------------------------------------------- estimate
def default_estimate(
    tree: KinematicTree,
    layout: ParameterLayout,
    models: Sequence[MeasurementModel],
    est_frame: bool,
    est_markers: bool,
    fixed_mount: bool,
) -> BoolArray:
    """The parameters estimated by default (before the gauge is taken out).

    Every chain's DH parameters; the sensor frames (and a sensor chain's mount) when they
    are estimated; the markers the models use when they are estimated; each branch's base
    (its mount on the trunk) and, with a sensor on the robot, the main chain's base; every
    model's own blocks (fixed points, planes).
    """
    used = {b for m in models for b in m.blocks}
    mask = layout.mask(kinds=["dh"])
    if est_frame:
        mask |= layout.mask(roles=["sensor"])
    if est_markers:
        mask |= layout.mask(roles=["marker"], blocks=used)
    mask |= layout.mask(blocks=[base_block(b) for b in tree.branches])
    if tree.sensor_chain is not None:
        mask |= layout.mask(blocks=[BASE_BLOCK])
        if fixed_mount:
            mask &= ~layout.mask(blocks=[tool_block(SENSOR_CHAIN)])
    mask |= layout.mask(roles=["nuisance"])
    return mask


def gauge(
    model: DHModel, layout: ParameterLayout, models: Sequence[MeasurementModel], mask: BoolArray
) -> dict[str, str]:
    """Parameters the set-up cannot determine by construction, with the reason.

    When no model fixes the robot's pose in the world (:data:`WORLD`: a sensor of known
    frame, known points), the DH parameters that move the robot rigidly; when none fixes the
    scale (:data:`SCALE`: a sensor, a known distance or point), the longest DH length.
    """

    def estimated(block: str) -> bool:
        return block in layout and bool(np.any(mask & layout.mask(blocks=[block])))

    fixed: frozenset[str] = frozenset().union(*(m.fixes(estimated) for m in models))
    out: dict[str, str] = {}
    if WORLD not in fixed:
        reasons = "; ".join(
            dict.fromkeys(m.gauge_reason() for m in models if m.uses_rows and not m.regularizer)
        )
        out.update({n: reasons for n in rigid_parameters(model)})
    if SCALE not in fixed:
        out.update(_scale_gauge(model, out))
    return out


def _scale_gauge(model: DHModel, held: Mapping[str, str]) -> dict[str, str]:
    """The longest DH length not ``held`` already, which fixes the scale (``{}``: none > 0)."""
    units = DHBlock.of(model).units
    lengths = [
        (abs(float(v)), n)
        for n, u, v in zip(model.parameter_names, units, model.vector, strict=True)
        if u == "m" and n not in held
    ]
    if not (lengths and max(lengths)[0] > 0):
        return {}
    name = max(lengths)[1]
    return {
        name: "no known distance: the overall scale is not identifiable; it is fixed by "
        f"the nominal {name}"
    }


# --------------------------------------------------------------------------- problem
def _frame_option(
    tree: KinematicTree, options: ProblemOptions
) -> tuple[FloatArray, bool, bool, bool]:
    """(initial frame, register it?, estimate it?, fixed sensor mount?)."""
    value = options.measurement_frame
    if tree.sensor_chain is None:
        return (*measurement_frame_option(value), False)
    if isinstance(value, str) and value == "identity":
        return np.eye(4), False, False, True
    if isinstance(value, str) and value == "estimate":
        return np.eye(4), True, True, False
    raise ProblemError(
        "with a sensor on the robot the measurements are in the sensor's frame: "
        "`measurement_frame` must be 'estimate' (the mount is estimated) or 'identity' (the "
        "nominal mount is kept)"
    )


def problem_fields(
    robot: DHModel | KinematicTree,
    models: Sequence[MeasurementModel],
    options: ProblemOptions | None = None,
) -> dict[str, Any]:
    """The fields of a :class:`~kalibrot_pin.problem.CalibrationProblem`.

    Raises:
        ProblemError: Inconsistent models or options (see :func:`check_models`).
    """
    tree = KinematicTree.of(robot)
    opts = ProblemOptions() if options is None else options
    models = tuple(models)
    check_models(models)
    blocks = robot_blocks(tree) + compliance_blocks(tree, opts) + model_blocks(models)
    layout = ParameterLayout(tuple(blocks))
    _check_blocks(models, layout)
    frame, register, est_frame, fixed_mount = _frame_option(tree, opts)
    values, est_markers = initial_values(tree, layout, models, frame, opts)
    initial = CalibrationState(layout, values)
    given = tuple(dict.fromkeys(b for m in models for b in m.given_blocks()))
    mask = default_estimate(tree, layout, models, est_frame, est_markers, fixed_mount)
    mask |= compliance_mask(layout, opts)
    set_up = gauge(tree.main, layout, models, mask)
    mask = _estimate_mask(opts, layout, mask, set_up, given)
    weights = _weights(opts, models)
    lower, upper = layout.default_bounds(initial)
    names = layout.names
    lower, upper, defaulted = bounds_option(opts.bounds, names, tree.main.n_params, lower, upper)
    registered = _registered(models) if register else ()
    return {
        "model": tree.main,
        "layout": layout,
        "measurements": models,
        "initial": initial,
        "estimate": mask,
        "weights": weights,
        "lower": lower,
        "upper": upper,
        "register": registered,
        "given": given,
        "loss": opts.loss,
        "loss_scale": opts.loss_scale,
        "identifiable_only": opts.identifiable_only,
        "rank_tol": opts.rank_tol,
        "chunk_size": opts.chunk_size,
        "jacobian_method": opts.jacobian_method,
        "default_bounded": defaulted,
        "gauge": set_up,
        "options": opts,
    }


def _check_blocks(models: Sequence[MeasurementModel], layout: ParameterLayout) -> None:
    """Every block a model needs must be in the layout.

    Raises:
        ProblemError: A block no model brings (naming the model and the blocks).
    """
    for m in models:
        missing = [b for b in m.blocks if b not in layout]
        if missing:
            raise ProblemError(
                f"measurement {m.name!r} needs {', '.join(missing)}, which no measurement of the "
                "problem brings (a fixed point is a point label of the data, a marker a point "
                "column of a sensor or the marker of a fixed point)"
            )


def _estimate_mask(
    opts: ProblemOptions,
    layout: ParameterLayout,
    mask: BoolArray,
    set_up: Mapping[str, str],
    given: tuple[str, ...],
) -> BoolArray:
    """What is estimated: the default ``mask`` less the gauge, or ``opts.estimate``.

    The unknown fixed points and planes are always estimated; the ``given`` blocks never.
    """
    names = layout.names
    if opts.estimate is None:
        mask &= ~np.isin(np.array(names), list(set_up))
    else:  # the unknown fixed points and planes are always estimated
        mask = mask_from(opts.estimate, names, "estimate") | layout.mask(roles=["nuisance"])
    if given:
        mask &= ~layout.mask(blocks=given)
    return mask


def _weights(opts: ProblemOptions, models: Sequence[MeasurementModel]) -> FloatArray:
    """The weights over the models' components (:func:`weights_option`).

    Components of rows normalised by a given accuracy start at :data:`KNOWN_NOISE_WEIGHT`;
    a sensor's pose components are selectable (a mapping leaving them out sets them to 0).
    """
    comps = tuple(dict.fromkeys(c for m in models for c in m.weight_components))
    known = {c: KNOWN_NOISE_WEIGHT for m in models if m.known_noise for c in m.weight_components}
    selectable = tuple(dict.fromkeys(c for m in models for c in m.selectable_components))
    return weights_option(opts.weights, comps, selectable, known)


def _registered(models: Sequence[MeasurementModel]) -> tuple[str, ...]:
    """The blocks the models start by registration, once each, in order."""
    return tuple(dict.fromkeys(m.registered_block for m in models if m.registered_block))


__all__ = [
    "check_models",
    "compliance_blocks",
    "compliance_mask",
    "default_estimate",
    "gauge",
    "initial_values",
    "model_blocks",
    "models_for_data",
    "problem_fields",
    "robot_blocks",
]

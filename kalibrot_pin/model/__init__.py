"""The robot model: DH tables (standard, modified, Hayati links) and their kinematics.

:class:`DHModel` is the frozen value type; :func:`forward_kinematics` and
:func:`pose_jacobian` are batched over configurations (numpy only, one pass for all of
them); :class:`KinematicTree` names the chains of a robot measured through several of
them (a sensor on its head, two arms); :func:`to_pinocchio_model` builds the equivalent Pinocchio model (the oracle the
tests check the analytic Jacobian against; Pinocchio is imported inside the functions).
"""

from __future__ import annotations

from kalibrot_pin.model.dh import (
    BASE_TOOL_NAMES,
    CONVENTIONS,
    JOINT_TYPES,
    DHModel,
    LinkStructure,
    elementary_matrix,
    link_structure,
    link_transform,
    parse_joint_types,
    split_link,
)
from kalibrot_pin.model.kinematics import (
    ORIENTATIONS,
    ChainPass,
    FKResult,
    as_configurations,
    chain_pass,
    forward_kinematics,
    joint_columns,
    model_quaternions,
    orientation_rows,
    pose_jacobian,
    split_table,
)
from kalibrot_pin.model.pin_model import (
    TOOL_FRAME,
    parameter_configuration,
    pinocchio_tool_poses,
    to_pinocchio_model,
    to_pinocchio_parameter_model,
)
from kalibrot_pin.model.tree import SENSOR_CHAIN, KinematicTree

__all__ = [
    "BASE_TOOL_NAMES",
    "CONVENTIONS",
    "JOINT_TYPES",
    "ORIENTATIONS",
    "SENSOR_CHAIN",
    "TOOL_FRAME",
    "ChainPass",
    "DHModel",
    "FKResult",
    "KinematicTree",
    "LinkStructure",
    "as_configurations",
    "chain_pass",
    "elementary_matrix",
    "forward_kinematics",
    "link_structure",
    "link_transform",
    "model_quaternions",
    "orientation_rows",
    "parameter_configuration",
    "parse_joint_types",
    "pinocchio_tool_poses",
    "pose_jacobian",
    "split_link",
    "joint_columns",
    "split_table",
    "to_pinocchio_model",
    "to_pinocchio_parameter_model",
]

"""Parameter blocks: each named group of estimated parameters, and how to handle it.

:class:`ParameterBlock` is the extension family (names, units, manifold, default bounds,
coordinates, retraction); the registry :data:`BLOCK_TYPES` maps each block kind to its
class. A new kind of parameter (joint compliance, a camera's intrinsics...) is one new
module with a subclass plus an entry here.
"""

from __future__ import annotations

from kalibrot_pin.problem.blocks.base import (
    ANGLE,
    DEFAULT_ANGLE_BOUND,
    DEFAULT_LENGTH_BOUND,
    LENGTH,
    ROLES,
    UNITS,
    ParameterBlock,
)
from kalibrot_pin.problem.blocks.compliance import (
    COMPLIANCE_BOUND,
    COMPLIANCE_SCALE,
    PRISMATIC_COMPLIANCE,
    REVOLUTE_COMPLIANCE,
    ComplianceBlock,
)
from kalibrot_pin.problem.blocks.dh import DHBlock
from kalibrot_pin.problem.blocks.plane import PlaneBlock, fit_plane, plane_frame, tilt_vector
from kalibrot_pin.problem.blocks.point import PointBlock
from kalibrot_pin.problem.blocks.pose import AXES, PoseBlock
from kalibrot_pin.problem.blocks.rotation import RotationBlock

BLOCK_TYPES: dict[str, type[ParameterBlock]] = {
    cls.kind: cls
    for cls in (DHBlock, PoseBlock, RotationBlock, PointBlock, PlaneBlock, ComplianceBlock)
}
"""Block kind -> class."""

__all__ = [
    "ANGLE",
    "AXES",
    "BLOCK_TYPES",
    "COMPLIANCE_BOUND",
    "COMPLIANCE_SCALE",
    "DEFAULT_ANGLE_BOUND",
    "DEFAULT_LENGTH_BOUND",
    "LENGTH",
    "PRISMATIC_COMPLIANCE",
    "REVOLUTE_COMPLIANCE",
    "ROLES",
    "UNITS",
    "ComplianceBlock",
    "DHBlock",
    "ParameterBlock",
    "PlaneBlock",
    "PointBlock",
    "PoseBlock",
    "RotationBlock",
    "fit_plane",
    "plane_frame",
    "tilt_vector",
]

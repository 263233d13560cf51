"""Joint compliance as a block: how far each joint gives under the torque it carries.

The value is a (n,) array of compliances ``c_i``: the joint value the geometry sees is
``q_i + c_i tau_i(q)``, with ``tau_i`` the torque joint ``i`` carries at the configuration
(the gravity torque of the robot's inertial model, or a measured one). ``c_i`` is in
rad/(N·m) for a revolute joint and m/N for a prismatic one; steps add to it. With
``tau`` the torque a motor applies to hold the arm (Pinocchio's generalised gravity), a
joint that sags under the load has ``c_i < 0``: its stiffness is ``-1 / c_i``.

No URDF tag holds a compliance: the calibrated URDF stays geometric, and the compliances are
reported in RESULT.json (``compliance_<joint>``) and applied by the library's predictions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from kalibrot_pin.problem.blocks.base import BoolArray, FloatArray, ParameterBlock

REVOLUTE_COMPLIANCE = "rad/(N m)"
"""Unit of a revolute joint's compliance."""
PRISMATIC_COMPLIANCE = "m/N"
"""Unit of a prismatic joint's compliance."""
COMPLIANCE_BOUND = 1e-3
"""Half-width of the default bounds of a compliance [rad/(N·m) or m/N] around zero: a joint
stiffer than 1 kN·m/rad (1 kN/m); real arms are 10 to 1000 times stiffer."""
COMPLIANCE_SCALE = 1e-4
"""Plausible range [rad/(N·m)] of a compliance where no bound is given (stiffness 10 kN·m/rad)."""


@dataclass(frozen=True)
class ComplianceBlock(ParameterBlock):
    """The compliances of a chain's joints (additive, bounded by default).

    Attributes:
        joints: The chain's joint names, in its order.
        prismatic: Per joint, whether it is prismatic (its compliance in m/N).
    """

    joints: tuple[str, ...] = ()
    prismatic: tuple[bool, ...] = ()

    kind: ClassVar[str] = "compliance"
    manifold: ClassVar[str] = "euclidean"
    additive: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if len(self.prismatic) != len(self.joints):
            object.__setattr__(self, "prismatic", (False,) * len(self.joints))

    @classmethod
    def of(
        cls, joint_names: tuple[str, ...], joint_types: tuple[str, ...], name: str = "compliance"
    ) -> ComplianceBlock:
        """The compliance block of a chain with these joints (``"revolute"``/``"prismatic"``)."""
        return cls(
            name=name,
            role="robot",
            owner="compliance",
            joints=tuple(joint_names),
            prismatic=tuple(t == "prismatic" for t in joint_types),
        )

    @property
    def names(self) -> tuple[str, ...]:
        """``compliance_<joint>`` per joint."""
        return tuple(f"compliance_{j}" for j in self.joints)

    @property
    def units(self) -> tuple[str, ...]:
        """rad/(N·m) (revolute) or m/N (prismatic) per joint."""
        return tuple(PRISMATIC_COMPLIANCE if p else REVOLUTE_COMPLIANCE for p in self.prismatic)

    def owners(self) -> tuple[str, ...]:
        """The joint of each compliance."""
        return self.joints

    def coordinates(self, value: Any) -> FloatArray:
        """The compliances (n,)."""
        return np.asarray(value, dtype=float).reshape(-1).copy()

    def retract(self, value: Any, delta: FloatArray) -> Any:
        """``c + delta``."""
        if not np.any(delta):
            return value
        return np.asarray(value, dtype=float).reshape(-1) + delta

    def from_coordinates(self, value: Any, coords: FloatArray, which: BoolArray) -> Any:
        """The compliances with some entries replaced."""
        c = self.coordinates(value)
        c[which] = coords[which]
        return c

    def default_bounds(self, value: Any) -> tuple[FloatArray, FloatArray]:
        """``+- COMPLIANCE_BOUND`` around zero."""
        half = np.full(self.size, COMPLIANCE_BOUND)
        return -half, half

    def scales(self) -> FloatArray:
        """:data:`COMPLIANCE_SCALE` per joint."""
        return np.full(self.size, COMPLIANCE_SCALE)

    def describe(self, value: Any) -> dict[str, Any]:
        """``{"<joint>": c}`` per joint [rad/(N·m) or m/N]."""
        return {j: float(v) for j, v in zip(self.joints, self.coordinates(value), strict=True)}


__all__ = [
    "COMPLIANCE_BOUND",
    "COMPLIANCE_SCALE",
    "PRISMATIC_COMPLIANCE",
    "REVOLUTE_COMPLIANCE",
    "ComplianceBlock",
]

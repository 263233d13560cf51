"""A robot as a tree of serial DH chains: a main chain, a sensor chain, branches.

Most calibrations measure one serial chain (:class:`~kalibrot_pin.model.DHModel`) from the
robot's root to the tip that carries the markers. Some measure a tree: a camera on the
robot's head watches its hand (a **sensor chain** from the main chain's world frame, the
common ancestor, to the camera's optical frame: its ``tool`` is the camera mount), or a
motion-capture system sees both hands of a humanoid (**branches**: chains from the main
chain's tool, the trunk's end, to each tip). :class:`KinematicTree` names those chains;
the measurement models refer to them by name (``""`` is the main chain, ``"sensor"`` the
sensor chain, a branch by its own name).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from kalibrot_pin.exceptions import ModelError
from kalibrot_pin.model.dh import DHModel

SENSOR_CHAIN = "sensor"
"""Name of the chain from the main chain's world to a sensor on the robot (its tool is the
sensor mount; its parameters are ``sensor_d1, ...``, the mount ``mount_x ... mount_rz``)."""


@dataclass(frozen=True)
class KinematicTree:
    """The serial chains of a robot that a calibration measures through (immutable).

    Attributes:
        main: The main chain (a sole arm, or the trunk of several branches, or the arm seen
            by a camera on the robot); its world frame is the URDF root (or the common
            ancestor of the sensor and the tip).
        sensor_chain: The chain from ``main``'s world frame to a sensor on the robot (its
            ``tool`` is the sensor mount), or None (an external sensor).
        branches: Name -> the chain from ``main``'s tool (the trunk's end) to that tip, in
            the order of the data's marker columns (column ``k`` on branch ``k``).
    """

    main: DHModel
    sensor_chain: DHModel | None = None
    branches: Mapping[str, DHModel] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for what, m in (("main", self.main), ("sensor_chain", self.sensor_chain)):
            if m is not None and not isinstance(m, DHModel):
                raise ModelError(f"`{what}` must be a DHModel, got {type(m).__name__}")
        branches = dict(self.branches or {})
        for name, m in branches.items():
            _check_branch(name, m)
        object.__setattr__(self, "branches", branches)

    @classmethod
    def of(cls, robot: DHModel | KinematicTree) -> KinematicTree:
        """``robot`` itself, or a tree of one chain."""
        if isinstance(robot, KinematicTree):
            return robot
        if isinstance(robot, DHModel):
            return cls(robot)
        raise ModelError(f"expected a DHModel or a KinematicTree, got {type(robot).__name__}")

    @property
    def is_tree(self) -> bool:
        """Whether the measurements run through more than the main chain."""
        return self.sensor_chain is not None or bool(self.branches)

    @property
    def chains(self) -> dict[str, DHModel]:
        """The extra chains by name (the sensor chain, then the branches)."""
        out: dict[str, DHModel] = {}
        if self.sensor_chain is not None:
            out[SENSOR_CHAIN] = self.sensor_chain
        out.update(self.branches)
        return out


def _check_branch(name: object, m: object) -> None:
    """Raise ModelError unless ``name`` is a valid branch name and ``m`` a DHModel."""
    if not isinstance(name, str) or not name or ":" in name or name == SENSOR_CHAIN:
        raise ModelError(
            f"`branches`: names must be non-empty strings without ':', not "
            f"{SENSOR_CHAIN!r}; got {name!r}"
        )
    if not isinstance(m, DHModel):
        raise ModelError(f"`branches[{name!r}]` must be a DHModel, got {type(m).__name__}")


__all__ = ["SENSOR_CHAIN", "KinematicTree"]

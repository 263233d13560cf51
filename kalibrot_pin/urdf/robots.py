"""Robots of example-robot-data by name: URDF path, package dirs and a sensible serial chain.

example-robot-data 6.x ships only robot files (no Python loaders), under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots``. This module finds that
directory from the installed distribution and maps short names (``"ur5"``, ``"panda"``,
...) to a URDF file, the directories that resolve its ``package://example-robot-data/...``
mesh paths, and a default tip frame and base link for calibration.

Example:
    >>> from kalibrot_pin.urdf.robots import load_robot_chain
    >>> load_robot_chain("ur5").hayati_links
    (2, 3)
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from kalibrot_pin.exceptions import FrameNotFound, URDFError

ROBOTS_SUBDIR = Path("cmeel.prefix", "share", "example-robot-data", "robots")


@dataclass(frozen=True)
class _Entry:
    file: str  # relative to the robots directory
    tip: str
    base: str | None  # None: the URDF root link


_ROBOTS: dict[str, _Entry] = {
    "ur3": _Entry("ur_description/urdf/ur3_robot.urdf", "tool0", "base_link"),
    "ur5": _Entry("ur_description/urdf/ur5_robot.urdf", "tool0", "base_link"),
    "ur10": _Entry("ur_description/urdf/ur10_robot.urdf", "tool0", "base_link"),
    "panda": _Entry("panda_description/urdf/panda.urdf", "panda_hand_tcp", "panda_link0"),
    "kinova": _Entry(
        "kinova_description/robots/kinova.urdf", "j2s6s200_end_effector", "j2s6s200_link_base"
    ),
    "xarm7": _Entry("xarm_description/urdf/xarm7.urdf", "link_eef", "link_base"),
    "z1": _Entry("z1_description/urdf/z1.urdf", "gripperStator", "link00"),
    "talos_arm": _Entry(
        "talos_data/robots/talos_left_arm.urdf", "wrist_left_ft_tool_link", "arm_left_1_link"
    ),
    "talos": _Entry("talos_data/robots/talos_reduced.urdf", "gripper_left_base_link", "base_link"),
    "tiago": _Entry("tiago_description/robots/tiago.urdf", "arm_tool_link", "base_footprint"),
    "tiago_pro": _Entry(
        "tiago_pro_description/robots/tiago_pro.urdf", "arm_left_tool_link", "base_footprint"
    ),
    "iiwa": _Entry("iiwa_description/urdf/iiwa.urdf", "iiwa_link_ee", "iiwa_link_0"),
    "so100": _Entry("so_arm_description/urdf/so100.urdf", "gripper", "base"),
    "so101": _Entry("so_arm_description/urdf/so101.urdf", "gripper_frame_link", "base_link"),
    "baxter": _Entry("baxter_description/urdf/baxter.urdf", "left_gripper_base_link", "torso"),
}


class RobotDescription(NamedTuple):
    """Where a robot's files are and which chain to calibrate by default.

    Attributes:
        urdf_path: The URDF file.
        package_dirs: Directories resolving its ``package://`` mesh paths.
        default_tip: Default tip frame (link or joint name).
        default_base: Default base link (None: the root link).
    """

    urdf_path: Path
    package_dirs: tuple[str, ...]
    default_tip: str
    default_base: str | None


def robots_directory() -> Path:
    """The installed example-robot-data ``robots`` directory.

    Raises:
        URDFError: example-robot-data is not installed (``pip install example-robot-data``).
    """
    # site-packages first (cheap); the installed distribution's record only if needed
    candidates = [Path(p) / ROBOTS_SUBDIR for p in sys.path if p]
    candidates.append(Path(sys.prefix, "share", "example-robot-data", "robots"))
    for c in candidates:
        if c.is_dir():
            return c
    import importlib.metadata

    try:
        dist = importlib.metadata.distribution("example-robot-data")
        located = Path(str(dist.locate_file(ROBOTS_SUBDIR)))
        if located.is_dir():
            return located
    except importlib.metadata.PackageNotFoundError:
        pass
    raise URDFError(
        "example-robot-data robots directory not found (looked for "
        f"{ROBOTS_SUBDIR} in site-packages); install it with `pip install example-robot-data`"
    )


def available_robots() -> tuple[str, ...]:
    """Names of the known robots whose URDF is installed, sorted."""
    try:
        root = robots_directory()
    except URDFError:
        return ()
    return tuple(sorted(k for k, e in _ROBOTS.items() if (root / e.file).is_file()))


def load_robot_description(name: str) -> RobotDescription:
    """URDF path, package dirs, default tip and default base of an example-robot-data robot.

    Args:
        name: Short robot name, e.g. ``"ur5"``, ``"panda"``, ``"kinova"``
            (see :func:`available_robots`).

    Raises:
        FrameNotFound: Unknown or not installed robot (lists the available names).
    """
    key = str(name).strip().lower()
    available = available_robots()
    if key not in available:
        raise FrameNotFound(str(name), available, kind="robot")
    entry = _ROBOTS[key]
    root = robots_directory()
    share = root.parent.parent  # .../share: package://example-robot-data/robots/... resolves
    return RobotDescription(
        urdf_path=root / entry.file,
        package_dirs=(str(share),),
        default_tip=entry.tip,
        default_base=entry.base,
    )


def load_robot_chain(
    name: str, tip: str | None = None, base: str | None = None, **kwargs: Any
) -> Any:
    """:func:`~kalibrot_pin.urdf.dh_from_urdf` of a named robot (default tip and base).

    Args:
        name: Short robot name (see :func:`available_robots`).
        tip: Tip frame (default: the robot's default tip).
        base: Base link (default: the robot's default base).
        **kwargs: Passed to :func:`~kalibrot_pin.urdf.dh_from_urdf` (``convention``, ...).

    Returns:
        A :class:`~kalibrot_pin.urdf.URDFChain`.
    """
    from kalibrot_pin.urdf.chain import dh_from_urdf

    desc = load_robot_description(name)
    return dh_from_urdf(
        desc.urdf_path,
        tip if tip is not None else desc.default_tip,
        base if base is not None else desc.default_base,
        package_dirs=desc.package_dirs,
        **kwargs,
    )


__all__ = [
    "RobotDescription",
    "available_robots",
    "load_robot_chain",
    "load_robot_description",
    "robots_directory",
]

"""The fleet folder: ``FLEET/<robot id>/<campaign>/``, each campaign a dataset folder.

A *fleet* is a folder with one sub-folder per robot, named by the robot's id, and in it one
sub-folder per measurement campaign, each a dataset folder as ``kalibrot-pin datasets``
knows it (``dataset.json`` + CSV files, ``docs/datasets.md``). The campaigns of a robot sort
by name: ISO dates (``2026-03-01``) sort in time. Files at the top of the fleet or of a
robot folder (a README, the simulator's ``simulation.json``) and hidden entries (``.x``)
are not robots or campaigns.

* :func:`read_fleet` lists the campaigns (the layout checked: names, no ``dataset.json``
  outside a campaign folder); it reads no ``dataset.json``, so that a broken campaign fails
  alone when it is calibrated;
* :func:`check_fleet` also loads every campaign as ``kalibrot-pin datasets`` does (its
  robot and measurements) and checks that the campaigns of a robot describe the same robot
  (the same robot source, chain and joints): ``kalibrot-pin fleet check FLEET``.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kalibrot_pin.data.datasets import DATASET_FILE, describe_dataset, load_dataset
from kalibrot_pin.exceptions import DatasetError, KalibrotError

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*\Z")
"""Robot ids and campaign names: a letter or digit, then letters, digits, ``. _ + -``."""
MAX_NAME = 120
"""Longest robot id or campaign name (characters)."""


@dataclass(frozen=True)
class Campaign:
    """One measurement campaign of one robot: a dataset folder.

    Attributes:
        robot: The robot's id (its folder's name).
        name: The campaign's name (its folder's name; campaigns sort by it).
        folder: The campaign's dataset folder.
    """

    robot: str
    name: str
    folder: Path

    @property
    def key(self) -> str:
        """``<robot>/<campaign>``: the campaign's id in the fleet."""
        return f"{self.robot}/{self.name}"


@dataclass(frozen=True)
class Fleet:
    """The campaigns of a fleet folder, by robot then campaign name (see :func:`read_fleet`).

    Attributes:
        root: The fleet folder.
        campaigns: Every campaign, sorted by robot id, then campaign name.
        empty_robots: Robot folders without any campaign folder.
    """

    root: Path
    campaigns: tuple[Campaign, ...]
    empty_robots: tuple[str, ...] = ()

    @property
    def robots(self) -> tuple[str, ...]:
        """The robot ids that have campaigns, sorted."""
        return tuple(sorted({c.robot for c in self.campaigns}))

    def of(self, robot: str) -> tuple[Campaign, ...]:
        """The campaigns of ``robot``, in order."""
        return tuple(c for c in self.campaigns if c.robot == robot)


def _check_name(path: Path, what: str) -> None:
    """A robot id or campaign name must be a plain, portable folder name."""
    name = path.name
    if len(name) > MAX_NAME or not NAME_PATTERN.match(name):
        raise DatasetError(
            f"{path}: {what} {name!r} is not a valid name (expected a letter or digit, then "
            f"letters, digits, '.', '_', '+' or '-', at most {MAX_NAME} characters)"
        )


def _subfolders(folder: Path) -> list[Path]:
    """The visible sub-folders of ``folder``, sorted by name."""
    try:
        entries = sorted(folder.iterdir(), key=lambda p: p.name)
    except OSError as err:
        raise DatasetError(f"{folder}: cannot list the folder ({err.strerror or err})") from err
    return [p for p in entries if not p.name.startswith(".") and p.is_dir()]


def read_fleet(root: str | os.PathLike[str]) -> Fleet:
    """The campaigns of the fleet folder ``root`` (``root/<robot>/<campaign>/``).

    Every visible sub-folder of a robot folder is a campaign, whether or not it holds a
    ``dataset.json`` (one without fails when calibrated, with that message).

    Args:
        root: The fleet folder.

    Returns:
        The :class:`Fleet`.

    Raises:
        DatasetError: ``root`` is not a folder, or is itself a dataset folder; a robot
            folder holds a ``dataset.json`` (a campaign needs its own folder); a robot id
            or campaign name is not a valid name; there is no campaign at all.
    """
    top = Path(root)
    if not top.is_dir():
        raise DatasetError(f"{top}: fleet folder not found")
    if (top / DATASET_FILE).is_file():
        raise DatasetError(
            f"{top}: this is a dataset folder, not a fleet; a fleet holds one folder per robot "
            f"and in it one dataset folder per campaign: FLEET/<robot>/<campaign>/{DATASET_FILE}"
        )
    campaigns: list[Campaign] = []
    empty: list[str] = []
    for robot in _subfolders(top):
        _check_name(robot, "robot id")
        if (robot / DATASET_FILE).is_file():
            raise DatasetError(
                f"{robot / DATASET_FILE}: a robot folder holds campaign folders, not a dataset; "
                f"move it into a campaign folder, e.g. {robot.name}/2026-01-01/{DATASET_FILE}"
            )
        found = _subfolders(robot)
        if not found:
            empty.append(robot.name)
        for folder in found:
            _check_name(folder, "campaign name")
            campaigns.append(Campaign(robot.name, folder.name, folder))
    if not campaigns:
        raise DatasetError(
            f"{top}: no campaign found (expected FLEET/<robot>/<campaign>/{DATASET_FILE})"
        )
    return Fleet(top, tuple(campaigns), tuple(empty))


@dataclass(frozen=True)
class CampaignCheck:
    """What :func:`check_fleet` found about one campaign.

    Attributes:
        campaign: The campaign.
        valid: Whether it loads as a dataset and agrees with its robot's other campaigns.
        error: Why not (one line), or None.
        description: :func:`~kalibrot_pin.data.datasets.describe_dataset` of a campaign that
            loads, or None.
    """

    campaign: Campaign
    valid: bool
    error: str | None = None
    description: dict[str, Any] | None = field(default=None, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        out: dict[str, Any] = {
            "robot": self.campaign.robot,
            "campaign": self.campaign.name,
            "folder": str(self.campaign.folder),
            "valid": self.valid,
            "error": self.error,
        }
        if self.description is not None:
            d = self.description
            out.update(robot_model=d["robot"], tip=d["tip"], joints=d["joints"])
            out.update(samples=d["train"]["samples"], warnings=d["warnings"])
        return out


def _load(campaign: Campaign) -> CampaignCheck:
    """Load one campaign as ``kalibrot-pin datasets`` does."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            info = describe_dataset(load_dataset(campaign.folder))
    except KalibrotError as err:
        return CampaignCheck(campaign, False, " ".join(str(err).split()))
    return CampaignCheck(campaign, True, None, info)


def _robot_signature(check: CampaignCheck) -> tuple[Any, ...]:
    """What the campaigns of one robot must share: robot source, chain and joints."""
    d = check.description or {}
    return (d.get("robot"), d.get("base"), d.get("tip"), tuple(d.get("joints", ())))


def _agree(checks: list[CampaignCheck]) -> list[CampaignCheck]:
    """Mark the campaigns of one robot that describe another robot than the first valid one."""
    valid = [c for c in checks if c.valid]
    if not valid:
        return checks
    ref = valid[0]
    sig = _robot_signature(ref)
    out = []
    for c in checks:
        if c.valid and _robot_signature(c) != sig:
            d = c.description or {}
            c = CampaignCheck(
                c.campaign,
                False,
                f"describes another robot ({d.get('robot')}, tip {d.get('tip')}, "
                f"{len(d.get('joints', ()))} joints) than campaign {ref.campaign.name} of "
                f"the same robot ({sig[0]}, tip {sig[2]}, {len(sig[3])} joints)",
                c.description,
            )
        out.append(c)
    return out


def check_fleet(root: str | os.PathLike[str]) -> tuple[CampaignCheck, ...]:
    """Validate a fleet folder: its layout, every campaign, and each robot's campaigns agree.

    Each campaign is loaded in full (robot chain and measurements, as
    ``kalibrot-pin datasets``); a campaign describing another robot (source, chain or
    joints) than the first valid campaign of its robot is invalid. The data themselves are
    judged when calibrated (unit slips, swapped columns, another robot of the same joints).

    Args:
        root: The fleet folder.

    Returns:
        One :class:`CampaignCheck` per campaign, in the fleet's order.

    Raises:
        DatasetError: The layout is wrong (see :func:`read_fleet`).
    """
    fleet = read_fleet(root)
    out: list[CampaignCheck] = []
    for robot in fleet.robots:
        out.extend(_agree([_load(c) for c in fleet.of(robot)]))
    return tuple(out)


__all__ = [
    "MAX_NAME",
    "NAME_PATTERN",
    "Campaign",
    "CampaignCheck",
    "Fleet",
    "check_fleet",
    "read_fleet",
]

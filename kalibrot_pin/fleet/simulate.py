"""A simulated fleet: robots perturbed each on its own, campaigns, corruptions and drifts.

:func:`simulate_fleet` writes ``FLEET/<robot id>/<campaign>/`` (``dataset.json`` +
``measurements.csv``) for example-robot-data arms (UR5, Panda, Kinova by default): each
robot is its nominal model with its own Gaussian DH errors
(:func:`~kalibrot_pin.data.perturb_model`: about 1 mm and 0.15 deg); each campaign measures
``points`` random configurations with a laser tracker of ``noise`` [m] per coordinate, set
up anew (a random sensor frame a few metres away, a new marker on the tool). Optionally:

* ``corrupt``: a fraction of the campaigns corrupted as the package refuses them
  (:data:`CORRUPTIONS`): positions written in millimetres but declared metres (a unit
  slip), two joint columns swapped, or the data of another robot (the same joints, every
  DH length 1.4 times as long, as a UR10 against a UR5);
* ``drift``: a fraction of the robots whose geometry changes before their last campaign:
  one DH length ``a`` of a middle link by 0.2 to 1 mm (the next joint's origin moves), or
  one middle joint's zero offset ``theta`` by 0.02 to 0.1 deg (:data:`DRIFT_LENGTHS`,
  :data:`DRIFT_OFFSETS`, in turn). The first and last links are left alone: with an
  estimated sensor frame and marker, their changes are not robot changes the data can see
  (the first joint's mount moves the whole robot, the last link's the marker).

The truth (robot types, corruptions, drifts) is written to ``FLEET/simulation.json``
(format ``kalibrot-pin/fleet-simulation@1``), which is not a robot folder.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from datetime import date, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.files import OutputTransaction

SIMULATION_FORMAT = "kalibrot-pin/fleet-simulation@1"
SIMULATION_FILE = "simulation.json"
ROBOT_TYPES = ("ur5", "panda", "kinova")
CORRUPTIONS = ("unit slip", "swapped columns", "another robot")
DRIFT_LENGTHS = (0.2e-3, 0.4e-3, 0.6e-3, 0.8e-3, 1.0e-3)
"""Injected length drifts [m]."""
DRIFT_OFFSETS = tuple(math.radians(d) for d in (0.02, 0.04, 0.06, 0.08, 0.1))
"""Injected zero-offset drifts [rad]."""
ANOTHER_ROBOT_SCALE = 1.4
"""How much longer every DH length of "another robot" is."""


@dataclass(frozen=True)
class SimulatedDrift:
    """A drift injected into one robot.

    Attributes:
        robot: The robot id. campaign: The first campaign measured after it.
        parameter: The DH parameter changed (``a3``, ``theta4``).
        joint: The joint of that DH link. kind: ``"length"`` or ``"offset"``.
        size: The change [m or rad].
    """

    robot: str
    campaign: str
    parameter: str
    joint: str
    kind: str
    size: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (SI units)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class FleetSimulation:
    """What :func:`simulate_fleet` wrote: the truth of a simulated fleet.

    Attributes:
        root: The fleet folder. robots: Robot id -> robot type.
        campaigns: The campaign names (the same for every robot).
        corrupted: ``robot/campaign`` -> corruption (:data:`CORRUPTIONS`).
        drifts: Robot id -> its :class:`SimulatedDrift`.
        points: Configurations per campaign. noise: Position noise std [m]. seed: The seed.
    """

    root: Path
    robots: dict[str, str]
    campaigns: tuple[str, ...]
    corrupted: dict[str, str] = field(default_factory=dict)
    drifts: dict[str, SimulatedDrift] = field(default_factory=dict)
    points: int = 100
    noise: float = 5e-5
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        """``simulation.json`` (format ``kalibrot-pin/fleet-simulation@1``)."""
        return {
            "format": SIMULATION_FORMAT,
            "seed": self.seed,
            "points": self.points,
            "noise": self.noise,
            "campaigns": list(self.campaigns),
            "robots": {
                r: {"type": t, "drift": d.to_dict() if (d := self.drifts.get(r)) else None}
                for r, t in self.robots.items()
            },
            "corrupted": dict(self.corrupted),
        }


def read_simulation(root: str | os.PathLike[str]) -> FleetSimulation:
    """Read ``FLEET/simulation.json`` back.

    Raises:
        ProblemError: No such file, or not a simulation record.
    """
    from kalibrot_pin.data import read_json

    path = Path(root) / SIMULATION_FILE
    data = read_json(path, error=ProblemError)
    if not isinstance(data, dict) or data.get("format") != SIMULATION_FORMAT:
        raise ProblemError(f"{path}: expected a {SIMULATION_FORMAT!r} file")
    robots = {r: v["type"] for r, v in data["robots"].items()}
    drifts = {r: SimulatedDrift(**v["drift"]) for r, v in data["robots"].items() if v["drift"]}
    return FleetSimulation(
        Path(root), robots, tuple(data["campaigns"]), dict(data["corrupted"]), drifts,
        int(data["points"]), float(data["noise"]), int(data["seed"]),
    )  # fmt: skip


def _check(robots: int, campaigns: int, points: int, corrupt: float, drift: float) -> None:
    for name, value, low in (("robots", robots, 1), ("campaigns", campaigns, 1),
                             ("points", points, 20)):  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ProblemError(f"--{name}: expected an integer >= {low}, got {value!r}")
    for name, frac in (("corrupt", corrupt), ("drift", drift)):
        if not (isinstance(frac, (int, float)) and 0.0 <= frac <= 1.0):
            raise ProblemError(f"--{name}: expected a fraction in [0, 1], got {frac!r}")
    if drift > 0 and campaigns < 2:
        raise ProblemError("--drift needs at least 2 campaigns (the drift is before the last)")


def _campaign_names(n: int, start: date, every: int) -> tuple[str, ...]:
    return tuple((start + timedelta(days=every * k)).isoformat() for k in range(n))


def _plan_drifts(
    rng: np.random.Generator, robots: dict[str, str], models: dict[str, Any], fraction: float,
    last: str,
) -> dict[str, SimulatedDrift]:  # fmt: skip
    """The robots that drift before their ``last`` campaign, and how."""
    ids = sorted(robots)
    chosen = sorted(rng.choice(len(ids), size=round(fraction * len(ids)), replace=False))
    out = {}
    for k, i in enumerate(chosen):
        rid = ids[int(i)]
        model = models[robots[rid]]
        link = int(rng.integers(2, model.n_joints))  # 2 .. n-1 (1-based): a middle link
        kind = "length" if k % 2 == 0 else "offset"
        sizes = DRIFT_LENGTHS if kind == "length" else DRIFT_OFFSETS
        size = sizes[(k // 2) % len(sizes)] * (1 if rng.random() < 0.5 else -1)
        name = f"{'a' if kind == 'length' else 'theta'}{link}"
        out[rid] = SimulatedDrift(rid, last, name, model.joint_names[link - 1], kind, size)
    return out


def _plan_corruptions(
    rng: np.random.Generator, keys: list[str], fraction: float, protected: set[str]
) -> dict[str, str]:
    """``robot/campaign`` -> corruption, for a fraction of the campaigns not ``protected``."""
    pool = [k for k in keys if k not in protected]
    n = min(round(fraction * len(keys)), len(pool))
    chosen = sorted(rng.choice(len(pool), size=n, replace=False))
    return {pool[int(i)]: CORRUPTIONS[k % len(CORRUPTIONS)] for k, i in enumerate(chosen)}


def _drifted(model: Any, drift: SimulatedDrift) -> Any:
    """``model`` with the drift applied."""
    x = model.vector.copy()
    x[model.parameter_names.index(drift.parameter)] += drift.size
    return model.with_vector(x)


def _setup(rng: np.random.Generator) -> tuple[Any, Any]:
    """A tracker set up anew: its frame (``T_sensor_world``) and the marker on the tool [m]."""
    from kalibrot_pin.geometry import se3

    direction = rng.normal(size=3)
    translation = direction / np.linalg.norm(direction) * rng.uniform(1.5, 3.0)
    frame = se3.transform(se3.exp3(rng.normal(size=3)), translation)
    return frame, rng.normal(scale=0.03, size=3)


def _campaign_data(
    true: Any, points: int, noise: float, corruption: str | None, rng: np.random.Generator
) -> tuple[Any, str]:
    """The measurements of one campaign (corrupted as asked) and the CSV's length unit."""
    from kalibrot_pin.data import random_configurations, simulate_measurements

    model = true
    if corruption == "another robot":
        p = true.params.copy()
        p[:, 2] *= ANOTHER_ROBOT_SCALE  # every a; every d but Hayati's (there: beta)
        p[~np.array(true.hayati, dtype=bool), 0] *= ANOTHER_ROBOT_SCALE
        model = dataclasses.replace(true, params=p)
    q = random_configurations(true, points, rng)
    frame, marker = _setup(rng)
    data = simulate_measurements(
        model, q, measurement_frame=frame, markers=[marker], noise_position=noise, rng=rng
    )
    if corruption == "swapped columns":
        qq = data.q.copy()
        qq[:, [1, 2]] = qq[:, [2, 1]]
        data = dataclasses.replace(data, q=qq)
    return data, "mm" if corruption == "unit slip" else "m"


def _dataset_json(robot_type: str, rid: str, campaign: str, noise: float) -> str:
    doc = {
        "format": "kalibrot-pin/dataset@1",
        "name": f"{rid} {campaign}",
        "description": f"Simulated tracker campaign of {rid} ({robot_type}).",
        "robot": {"example_robot_data": robot_type},
        "measurements": {"train": "measurements.csv", "length_unit": "m"},
        "sensor": {"type": "simulated laser tracker", "noise_m": noise},
        "notes": "written by kalibrot-pin fleet simulate",
    }
    return json.dumps(doc, indent=1) + "\n"


def simulate_fleet(
    root: str | os.PathLike[str],
    *,
    robots: int = 3,
    campaigns: int = 2,
    points: int = 100,
    noise: float = 5e-5,
    corrupt: float = 0.0,
    drift: float = 0.0,
    types: tuple[str, ...] = ROBOT_TYPES,
    start: date = date(2026, 1, 5),
    every_days: int = 7,
    seed: int = 0,
    force: bool = False,
) -> FleetSimulation:
    """Write a simulated fleet folder (see the module's docstring); one transaction.

    Args:
        root: The fleet folder to write (missing or empty; with ``force``, one this
            function wrote before).
        robots: Number of robots; their ids are ``<type>-<nnn>``, the types in turn.
        campaigns: Campaigns per robot, named by ISO date from ``start``, every
            ``every_days`` days.
        points: Configurations per campaign.
        noise: Position noise std [m] per coordinate.
        corrupt: Fraction of the campaigns corrupted (:data:`CORRUPTIONS`, in turn).
        drift: Fraction of the robots that drift before their last campaign.
        types: example-robot-data robot names.
        start: The date of the first campaign.
        every_days: Days between two campaigns.
        seed: Seed of everything random.
        force: Replace a fleet folder this function wrote.

    Returns:
        The :class:`FleetSimulation` (also in ``root/simulation.json``).

    Raises:
        ProblemError: An argument out of range.
        OutputError: ``root`` exists (without ``force``) or cannot be written.
    """
    from kalibrot_pin.data import perturb_model
    from kalibrot_pin.urdf import load_robot_chain

    _check(robots, campaigns, points, corrupt, drift)
    rng = np.random.default_rng(seed)
    models = {t: load_robot_chain(t).model for t in dict.fromkeys(types)}
    ids = {f"{types[k % len(types)]}-{k:03d}": types[k % len(types)] for k in range(robots)}
    names = _campaign_names(campaigns, start, every_days)
    drifts = _plan_drifts(rng, ids, models, drift, names[-1]) if drift else {}
    keys = [f"{r}/{c}" for r in ids for c in names]
    corrupted = _plan_corruptions(rng, keys, corrupt, {f"{r}/{names[-1]}" for r in drifts})
    sim = FleetSimulation(Path(root), ids, names, corrupted, drifts, points, noise, seed)
    with OutputTransaction(force=force, hint="--force") as tx:
        tx.add_directory(root, label="FLEET", parents=True)
        tmp = tx.temporary(root)
        for rid, rtype in ids.items():
            _write_robot(tmp, sim, rid, perturb_model(models[rtype], rng=rng), rng)
        (tmp / SIMULATION_FILE).write_text(json.dumps(sim.to_dict(), indent=1) + "\n")
        tx.commit()
    return sim


def _write_robot(
    tmp: Path, sim: FleetSimulation, rid: str, true: Any, rng: np.random.Generator
) -> None:
    """One robot's campaign folders (its drift applied from its campaign on)."""
    from kalibrot_pin.data.csv import write_measurements

    drift = sim.drifts.get(rid)
    for c in sim.campaigns:
        folder = tmp / rid / c
        folder.mkdir(parents=True)
        model = _drifted(true, drift) if drift is not None and c >= drift.campaign else true
        data, unit = _campaign_data(
            model, sim.points, sim.noise, sim.corrupted.get(f"{rid}/{c}"), rng
        )
        write_measurements(folder / "measurements.csv", data, length_unit=unit)
        (folder / "dataset.json").write_text(_dataset_json(sim.robots[rid], rid, c, sim.noise))


__all__ = [
    "ANOTHER_ROBOT_SCALE",
    "CORRUPTIONS",
    "DRIFT_LENGTHS",
    "DRIFT_OFFSETS",
    "ROBOT_TYPES",
    "SIMULATION_FILE",
    "SIMULATION_FORMAT",
    "FleetSimulation",
    "SimulatedDrift",
    "read_simulation",
    "simulate_fleet",
]

"""Calibrate a fleet: every campaign once, resumable, on local processes or a Dask cluster.

:func:`calibrate_fleet` plans the run (the campaigns whose inputs changed since their
record, or all with ``force``), runs them on an engine (``_engines``: Dask's local cluster
by default, a process pool without Dask, or the cluster of a Dask scheduler), each
campaign one transaction in ``RESULTS/<robot>/<campaign>/`` (:func:`run_campaign`), and
writes the summary ``RESULTS/fleet.json`` (format ``kalibrot-pin/fleet@1``) at the end.

A run killed half-way loses only the campaigns that were running: the next run finds the
records of those done, with the hash of the inputs they were computed from, and computes
the rest. ``RESULTS/fleet.json`` is reserved for the whole run (a second run on the same
RESULTS is refused while the first runs) and written last.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.files import OutputTransaction
from kalibrot_pin.fleet._engines import check_engine, open_engine
from kalibrot_pin.fleet.campaign import (
    CALIBRATE_OPTIONS,
    CAMPAIGN_STATUSES,
    CalibrateCommand,
    CampaignJob,
    CampaignRecord,
    finite,
    input_hash,
    package_version,
    read_record,
)
from kalibrot_pin.fleet.layout import Fleet, read_fleet

FLEET_FORMAT = "kalibrot-pin/fleet@1"
SUMMARY_FILE = "fleet.json"
"""The summary of a run, in RESULTS."""


@dataclass(frozen=True)
class FleetProgress:
    """Where a run stands (what the progress callback receives after every campaign).

    Attributes:
        done: Campaigns finished in this run (any status). failed: Of them, not ``ok``.
        remaining: Campaigns still to run. skipped: Campaigns whose record was kept.
        elapsed: Seconds since the engine started. last: The record just finished, or None.
    """

    done: int
    failed: int
    remaining: int
    skipped: int
    elapsed: float
    last: CampaignRecord | None = None

    @property
    def rate(self) -> float:
        """Campaigns per second so far (0 before the first)."""
        return self.done / self.elapsed if self.elapsed > 0 else 0.0


@dataclass(frozen=True)
class FleetRun:
    """The outcome of :func:`calibrate_fleet` (what ``fleet.json`` holds).

    Attributes:
        fleet: The fleet folder. results: The RESULTS folder.
        records: One record per campaign, in the fleet's order.
        computed: The keys (``robot/campaign``) computed by this run; the others were kept.
        engine: ``serial``, ``processes``, ``dask`` or ``none`` (nothing to compute).
        workers: Their number.
        scheduler: The Dask scheduler's address, or None.
        wall_time: Seconds for the whole run. started: When it started (Unix time).
    """

    fleet: Path
    results: Path
    records: tuple[CampaignRecord, ...]
    computed: frozenset[str] = field(default_factory=frozenset)
    engine: str = "serial"
    workers: int = 1
    scheduler: str | None = None
    wall_time: float = 0.0
    started: float = 0.0

    def counts(self) -> dict[str, int]:
        """Campaigns per status (``ok``, ``refused``, ``failed``)."""
        return {s: sum(r.status == s for r in self.records) for s in CAMPAIGN_STATUSES}

    @property
    def all_ok(self) -> bool:
        """Whether every campaign was calibrated."""
        return all(r.status == "ok" for r in self.records)

    def to_dict(self) -> dict[str, Any]:
        """``fleet.json``: format ``kalibrot-pin/fleet@1`` (SI units)."""
        return {
            "format": FLEET_FORMAT,
            "kalibrot_pin": package_version(),
            "fleet": str(self.fleet),
            "results": str(self.results),
            "calibrate_options": list(CALIBRATE_OPTIONS),
            "engine": self.engine,
            "workers": self.workers,
            "scheduler": self.scheduler,
            "started": self.started,
            "wall_time": self.wall_time,
            "computed": len(self.computed),
            "skipped": len(self.records) - len(self.computed),
            "counts": self.counts(),
            "campaigns": [dict(r.summary(), computed=r.key in self.computed) for r in self.records],
        }


def _check_apart(fleet: Path, results: Path) -> None:
    """RESULTS may not be inside the fleet, nor the fleet inside RESULTS."""
    a, b = fleet.resolve(), results.resolve()
    if a == b or a in b.parents or b in a.parents:
        raise ProblemError(
            f"--out {results}: the results folder and the fleet folder {fleet} must be apart "
            "(neither inside the other)"
        )


def plan_fleet(
    fleet: Fleet, results: Path, *, calibrate: CalibrateCommand | None = None, force: bool = False
) -> tuple[list[CampaignJob], dict[str, CampaignRecord]]:
    """The jobs to run and the records to keep.

    A campaign is kept when its RESULTS folder holds a record computed from the same
    inputs (:func:`input_hash`) that is not a failure to retry; ``force`` keeps none.

    Returns:
        ``(jobs, kept records by key)``.
    """
    jobs: list[CampaignJob] = []
    kept: dict[str, CampaignRecord] = {}
    for c in fleet.campaigns:
        digest = input_hash(c.folder)
        out = results / c.robot / c.name
        old = None if force else read_record(out)
        if old is not None and old.input_hash == digest and not old.retry:
            kept[c.key] = old
            continue
        jobs.append(
            CampaignJob(c.robot, c.name, str(c.folder.resolve()), str(out.resolve()), digest,
                        calibrate)
        )  # fmt: skip
    return jobs, kept


def calibrate_fleet(
    fleet: str | os.PathLike[str] | Fleet,
    results: str | os.PathLike[str],
    *,
    calibrate: CalibrateCommand | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    engine: str = "auto",
    force: bool = False,
    progress: Callable[[FleetProgress], None] | None = None,
) -> FleetRun:
    """Calibrate every campaign of a fleet, as ``kalibrot-pin calibrate --dataset`` would.

    Campaigns run on ``workers`` local processes (Dask's ``LocalCluster`` when Dask is
    installed, else a process pool) or, with ``scheduler``, on a Dask cluster; the same
    inputs give the same numbers either way. Each campaign's outputs are one transaction
    in ``results/<robot>/<campaign>/`` (``calibrated.urdf``, ``result.json``,
    ``calibrate.log``, ``campaign.json``); a campaign that fails or is refused fails alone,
    its message in its record. A campaign whose inputs (files, options, package version)
    did not change since its record is not computed again, unless ``force``.

    Args:
        fleet: The fleet folder (or a :class:`Fleet` from :func:`read_fleet`).
        results: The RESULTS folder (created if missing); apart from the fleet.
        calibrate: The calibrate command (None: :func:`calibrate_command`,
            ``kalibrot-pin calibrate`` in a child process per campaign); a picklable callable
            for process and Dask workers.
        workers: Local workers (default: the CPUs this process may use).
        scheduler: A Dask scheduler's address, ``tcp://HOST:PORT`` (its workers must see
            the fleet and RESULTS folders at the same paths).
        engine: ``"auto"``, ``"dask"``, ``"processes"`` or ``"serial"`` (this process).
        force: Compute every campaign again.
        progress: Called after each campaign with a :class:`FleetProgress`.

    Returns:
        The :class:`FleetRun` (also written to ``results/fleet.json``).

    Raises:
        DatasetError: The fleet's layout (:func:`read_fleet`).
        ProblemError: Bad options, the folders overlap, Dask missing for ``scheduler``.
        OutputError: RESULTS cannot be written, or another run is writing it.
    """
    t0, started = time.perf_counter(), time.time()
    check_engine(engine, workers, scheduler)
    fl = fleet if isinstance(fleet, Fleet) else read_fleet(fleet)
    out = Path(results)
    _check_apart(fl.root, out)
    with OutputTransaction(force=True, hint="--force") as tx:
        summary = out / SUMMARY_FILE
        tx.add_file(summary, label=f"--out {out}: {SUMMARY_FILE}", parents=True)
        tx.reserve()  # the run's lock on RESULTS, before any work
        jobs, kept = plan_fleet(fl, out, calibrate=calibrate, force=force)
        done, name, n = _execute(jobs, out, len(kept), (engine, workers, scheduler), progress)
        run = FleetRun(
            fleet=fl.root, results=out,
            records=tuple(done.get(c.key) or kept[c.key] for c in fl.campaigns),
            computed=frozenset(done), engine=name, workers=n, scheduler=scheduler,
            wall_time=time.perf_counter() - t0, started=started,
        )  # fmt: skip
        tx.write_text(summary, json.dumps(finite(run.to_dict()), indent=1, allow_nan=False) + "\n")
        tx.commit()
    return run


def _execute(
    jobs: Sequence[CampaignJob],
    out: Path,
    kept: int,
    how: tuple[str, int | None, str | None],
    progress: Callable[[FleetProgress], None] | None,
) -> tuple[dict[str, CampaignRecord], str, int]:
    """Run ``jobs`` on the engine ``how`` (engine, workers, scheduler).

    Returns ``(records by key, engine name, workers)``; no engine is started when there is
    nothing to run.
    """
    if not jobs:
        return {}, "none", 0
    eng = open_engine(*how)
    try:
        for robot in sorted({j.robot for j in jobs}):
            (out / robot).mkdir(exist_ok=True)  # before the workers: they never create it
        return dict(_run(eng.run(jobs), len(jobs), kept, progress)), eng.name, eng.workers
    finally:
        eng.close()


def _run(
    records: Iterable[CampaignRecord],
    total: int,
    skipped: int,
    progress: Callable[[FleetProgress], None] | None,
) -> Iterable[tuple[str, CampaignRecord]]:
    """``(key, record)`` as the engine completes them, reporting progress."""
    t0 = time.perf_counter()
    done = failed = 0
    if progress is not None:
        progress(FleetProgress(0, 0, total, skipped, 0.0))
    for rec in records:
        done += 1
        failed += rec.status != "ok"
        if progress is not None:
            progress(FleetProgress(done, failed, total - done, skipped,
                                   time.perf_counter() - t0, rec))  # fmt: skip
        yield rec.key, rec


def read_summary(results: str | os.PathLike[str]) -> dict[str, Any]:
    """``RESULTS/fleet.json``, checked for its format.

    Raises:
        ProblemError: No such file, or not a ``kalibrot-pin/fleet@1`` file.
    """
    from kalibrot_pin.data import read_json

    path = Path(results) / SUMMARY_FILE
    if not path.is_file():
        raise ProblemError(f"{path}: not found (run kalibrot-pin fleet calibrate first)")
    data = read_json(path, error=ProblemError)
    if not isinstance(data, dict) or data.get("format") != FLEET_FORMAT:
        raise ProblemError(f"{path}: expected a {FLEET_FORMAT!r} file")
    return data


def statuses(records: Sequence[CampaignRecord]) -> dict[str, list[str]]:
    """The keys of the campaigns per status."""
    return {s: [r.key for r in records if r.status == s] for s in CAMPAIGN_STATUSES}


__all__ = [
    "FLEET_FORMAT",
    "SUMMARY_FILE",
    "FleetProgress",
    "FleetRun",
    "calibrate_fleet",
    "plan_fleet",
    "read_summary",
    "statuses",
]

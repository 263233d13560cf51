"""One campaign of a fleet: its calibration, as one transaction, and its record.

A campaign is calibrated exactly as ``kalibrot-pin calibrate --dataset FOLDER --out
calibrated.urdf --result result.json`` would calibrate it (the same numbers, the same
refusals and messages): :func:`run_campaign` runs a *calibrate command* (a picklable
callable, by default :func:`calibrate_command`: that command in a child process; the
``fleet`` command passes one that runs it in the worker's own process) into the temporary
folder of one :class:`~kalibrot_pin.files.OutputTransaction`, writes the log and the
record ``campaign.json`` beside its outputs and renames the folder into place: a campaign's
folder in RESULTS is complete or absent, never half-written.

The record (:class:`CampaignRecord`, format ``kalibrot-pin/fleet-campaign@1``) holds the
hash of the inputs (:func:`input_hash`: every file of the campaign folder, the options and
the package version), the outcome (``status`` ``"ok"``, ``"refused"`` or ``"failed"``,
the command's exit code and its error line), the figures (training RMS, the held-out or
k-fold RMS and its ratio to the noise level) and the joint-origin changes against the
nominal URDF with their 1-sigma std (from the calibration's covariance), which
``fleet drift`` compares from campaign to campaign.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import socket
import subprocess
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kalibrot_pin.exceptions import KalibrotError, ProblemError
from kalibrot_pin.files import OutputTransaction

CAMPAIGN_FORMAT = "kalibrot-pin/fleet-campaign@1"
CAMPAIGN_FILE = "campaign.json"
"""The record of a campaign, in its RESULTS folder."""
URDF_FILE = "calibrated.urdf"
RESULT_FILE = "result.json"
LOG_FILE = "calibrate.log"
"""The command's output (stdout and stderr) and exit code."""
CALIBRATE_OPTIONS: tuple[str, ...] = ()
"""The options given to every campaign's ``calibrate`` beyond ``--dataset``, ``--out`` and
``--result`` (none: the defaults; part of the input hash)."""
CAMPAIGN_STATUSES = ("ok", "refused", "failed")
"""``ok``: calibrated; ``refused``: the fit is not a calibration (exit 3, 4, 5) or did not
converge (exit 1, outputs written); ``failed``: bad data or options (exit 2) or a crash."""
REFUSED_EXITS = (1, 3, 4, 5)
"""The ``calibrate`` exit codes that are refusals."""
RETRIED_EXITS = (None,)
"""Exit codes of failures that a second run retries: a crash has no exit code."""

CalibrateCommand = Callable[[str, str, str], tuple[int, str]]
"""``(dataset folder, calibrated URDF path, RESULT.json path) -> (exit code, log text)``."""


def calibrate_arguments(folder: str, urdf: str, result: str) -> list[str]:
    """The ``kalibrot-pin`` arguments that calibrate one campaign (after the program name)."""
    return ["calibrate", "--dataset", folder, "--out", urdf, "--result", result, *CALIBRATE_OPTIONS]


def calibrate_command(folder: str, urdf: str, result: str) -> tuple[int, str]:
    """Run ``kalibrot-pin calibrate`` on one campaign in a child process.

    The default calibrate command of :func:`~kalibrot_pin.fleet.calibrate_fleet`
    (``python -m kalibrot_pin calibrate --dataset FOLDER --out URDF --result RESULT``): one
    interpreter start per campaign, and nothing the campaign does can hurt the caller.

    Args:
        folder: The campaign's dataset folder.
        urdf: Where to write the calibrated URDF.
        result: Where to write RESULT.json.

    Returns:
        ``(exit code, the command's stdout then stderr)``.
    """
    argv = [sys.executable, "-m", "kalibrot_pin", *calibrate_arguments(folder, urdf, result)]
    proc = subprocess.run(argv, capture_output=True, text=True, check=False)
    return proc.returncode, proc.stdout + proc.stderr


def package_version() -> str:
    """The installed kalibrot-pin's version (package metadata), or ``"unknown"``."""
    from importlib import metadata

    try:
        return metadata.version("kalibrot-pin")
    except metadata.PackageNotFoundError:  # pragma: no cover - run from a source tree
        return "unknown"


def input_hash(folder: str | os.PathLike[str], options: tuple[str, ...] = CALIBRATE_OPTIONS) -> str:
    """SHA-256 of what a campaign's calibration depends on (hex).

    Every file below ``folder`` (by relative path and content; a symbolic link by its
    target's name, the target being hashed where it is inside the folder), the calibrate
    options and the package version.
    """
    root = Path(folder)
    head = f"kalibrot-pin {package_version()}\n{json.dumps(list(options))}\n"
    h = hashlib.sha256(head.encode())
    for path in sorted(root.rglob("*"), key=lambda p: p.relative_to(root).as_posix()):
        rel = path.relative_to(root).as_posix()
        if path.is_symlink():
            h.update(f"link {rel} -> {os.readlink(path)}\n".encode())
        elif path.is_file():
            h.update(f"file {rel} {_file_digest(path)}\n".encode())
    return h.hexdigest()


def _file_digest(path: Path) -> str:
    d = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            d.update(block)
    return d.hexdigest()


@dataclass(frozen=True)
class CampaignRecord:
    """The outcome of one campaign's calibration (its ``campaign.json``).

    Attributes:
        robot: The robot id. campaign: The campaign name.
        status: ``"ok"``, ``"refused"`` or ``"failed"`` (:data:`CAMPAIGN_STATUSES`).
        exit: The ``calibrate`` exit code (None: it crashed or never ran).
        message: Why it was refused or failed (the error line), or None.
        input_hash: :func:`input_hash` of the inputs it was computed from.
        outputs: The files written in its RESULTS folder.
        n_samples: Training configurations, or None.
        train_rms: Training position RMS [m], or None.
        held_out: ``{"kind": "test" | "kfold", "position_rms": [m], "noise": [m],
            "ratio": ...}``: the held-out (test set) or k-fold (the model selection's)
            3-D position RMS, what the noise alone gives (``sqrt(3) sigma``, sigma the
            noise level the fit estimated) and their ratio; None when not known.
        model: The model the calibration estimated (the selection's choice), or None.
        origins: The joint-origin changes against the nominal URDF with their std
            (:meth:`~kalibrot_pin.urdf.OriginChange.to_dict`, SI units), one per joint of
            the chain; empty when not calibrated or for a DH-model robot.
        seconds: Wall time of the campaign [s]. cpu_seconds: Its CPU time [s] (this
            process's and its children's: the calibrate command's).
        worker: Where it ran (``host:pid``). max_rss: The worker's peak memory [bytes]
            after it (None where unknown).
    """

    robot: str
    campaign: str
    status: str
    exit: int | None
    message: str | None
    input_hash: str
    outputs: tuple[str, ...] = ()
    n_samples: int | None = None
    train_rms: float | None = None
    held_out: Mapping[str, Any] | None = None
    model: str | None = None
    origins: tuple[Mapping[str, Any], ...] = field(default=(), repr=False)
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    worker: str = ""
    max_rss: int | None = None

    @property
    def key(self) -> str:
        """``<robot>/<campaign>``."""
        return f"{self.robot}/{self.campaign}"

    @property
    def retry(self) -> bool:
        """Whether a second run computes it again although its inputs did not change."""
        return self.status == "failed" and self.exit in RETRIED_EXITS

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (format ``kalibrot-pin/fleet-campaign@1``)."""
        return {
            "format": CAMPAIGN_FORMAT,
            "robot": self.robot,
            "campaign": self.campaign,
            "status": self.status,
            "exit": self.exit,
            "message": self.message,
            "input_hash": self.input_hash,
            "outputs": list(self.outputs),
            "n_samples": self.n_samples,
            "train_rms": self.train_rms,
            "held_out": None if self.held_out is None else dict(self.held_out),
            "model": self.model,
            "origins": [dict(o) for o in self.origins],
            "seconds": self.seconds,
            "cpu_seconds": self.cpu_seconds,
            "worker": self.worker,
            "max_rss": self.max_rss,
        }

    def summary(self) -> dict[str, Any]:
        """The entry of ``fleet.json``'s ``campaigns`` list (without the origins)."""
        out = self.to_dict()
        del out["format"], out["origins"]
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "campaign.json") -> CampaignRecord:
        """Read a record back (:meth:`to_dict`'s output).

        Raises:
            ProblemError: Not such a record (the message names ``source``).
        """
        if not isinstance(data, Mapping) or data.get("format") != CAMPAIGN_FORMAT:
            raise ProblemError(f"{source}: expected a {CAMPAIGN_FORMAT!r} record")
        try:
            return cls(
                robot=str(data["robot"]), campaign=str(data["campaign"]),
                status=_choice(data["status"], CAMPAIGN_STATUSES, source),
                exit=_int_or_none(data["exit"], source),
                message=data["message"], input_hash=str(data["input_hash"]),
                outputs=tuple(data["outputs"]), n_samples=data["n_samples"],
                train_rms=data["train_rms"], held_out=data["held_out"], model=data["model"],
                origins=tuple(data["origins"]), seconds=float(data["seconds"]),
                cpu_seconds=float(data.get("cpu_seconds", 0.0)),
                worker=str(data["worker"]), max_rss=data["max_rss"],
            )  # fmt: skip
        except (KeyError, TypeError, ValueError) as err:  # a missing key, a non-number
            raise ProblemError(f"{source}: malformed record ({type(err).__name__}: {err})") from err


def _choice(value: Any, choices: tuple[str, ...], source: str) -> str:
    if value not in choices:
        raise ProblemError(f"{source}: status: expected one of {', '.join(choices)}, got {value!r}")
    return str(value)


def _int_or_none(value: Any, source: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProblemError(f"{source}: exit: expected an integer or null, got {value!r}")
    return value


def read_record(folder: str | os.PathLike[str]) -> CampaignRecord | None:
    """The record in a campaign's RESULTS folder, or None if it has none or it is unreadable."""
    path = Path(folder) / CAMPAIGN_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return CampaignRecord.from_dict(data, str(path))
    except (OSError, ValueError, KalibrotError):
        return None


@dataclass(frozen=True)
class CampaignJob:
    """One campaign to calibrate (what a worker receives; picklable).

    Attributes:
        robot, campaign: Its ids.
        folder: The campaign's dataset folder (absolute).
        out_dir: Its RESULTS folder (absolute), whose parent exists.
        input_hash: :func:`input_hash` of the folder.
        calibrate: The calibrate command (:data:`CalibrateCommand`); None:
            :func:`calibrate_command`.
    """

    robot: str
    campaign: str
    folder: str
    out_dir: str
    input_hash: str
    calibrate: CalibrateCommand | None = None

    @property
    def key(self) -> str:
        """``<robot>/<campaign>``."""
        return f"{self.robot}/{self.campaign}"


def run_campaign(job: CampaignJob) -> CampaignRecord:
    """Calibrate one campaign into its RESULTS folder, as one transaction.

    The calibrate command writes ``calibrated.urdf`` and ``result.json`` into the folder's
    temporary sibling; the log (the command line, its output and exit code) and
    ``campaign.json`` join them and the folder is renamed into place (replacing an older
    one that kalibrot-pin wrote). A refused or failed campaign gets its folder too, with the
    log and the record. An exception of the command (a crash) is recorded as ``failed``
    with its last line (the traceback in the log), and retried by the next run.

    Args:
        job: The campaign.

    Returns:
        Its :class:`CampaignRecord`.

    Raises:
        OutputError: The RESULTS folder cannot be written (or another run is writing it).
    """
    t0, c0 = time.perf_counter(), _cpu()
    out = Path(job.out_dir)
    with OutputTransaction(inputs=[job.folder], force=True, hint="--force") as tx:
        tx.add_directory(out, label=f"campaign {job.key}")
        tx.reserve()
        tmp = tx.temporary(out)
        urdf, result = tmp / URDF_FILE, tmp / RESULT_FILE
        try:
            code: int | None
            command = job.calibrate or calibrate_command
            code, log = command(job.folder, str(urdf), str(result))
        except Exception as err:  # a crash of the command: this campaign fails alone
            code, log = None, traceback.format_exc() + f"\n{type(err).__name__}: {err}\n"
        record = _record(job, code, log, tmp, time.perf_counter() - t0, _cpu() - c0)
        line = " ".join(["kalibrot-pin", *calibrate_arguments(job.folder, URDF_FILE, RESULT_FILE)])
        (tmp / LOG_FILE).write_text(f"$ {line}\n{log}\nexit {code}\n", encoding="utf-8")
        text = json.dumps(finite(record.to_dict()), indent=1, allow_nan=False) + "\n"
        (tmp / CAMPAIGN_FILE).write_text(text, encoding="utf-8")
        tx.commit()
    return record


def finite(value: Any) -> Any:
    """``value`` (nested dicts, lists, numbers) with every non-finite float as None (JSON null)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


def failed_record(job: CampaignJob, message: str, seconds: float = 0.0) -> CampaignRecord:
    """The record of a campaign whose run never finished (a worker lost, a refused folder)."""
    return CampaignRecord(
        job.robot, job.campaign, "failed", None, " ".join(message.split()), job.input_hash,
        seconds=seconds,
    )  # fmt: skip


def _status(code: int | None) -> str:
    if code == 0:
        return "ok"
    return "refused" if code in REFUSED_EXITS else "failed"


def _error_line(log: str, code: int | None) -> str | None:
    """The command's ``kalibrot-pin: error:`` line (without the prefix), or its last line."""
    if code == 0:
        return None
    lines = [s.strip() for s in log.splitlines() if s.strip()]
    prefix = "kalibrot-pin: error: "
    errors = [s.removeprefix(prefix) for s in lines if s.startswith(prefix)]
    if errors:
        return errors[-1]
    return lines[-1] if lines else f"exit {code} without a message"


def _cpu() -> float:
    """CPU seconds of this process and of its children that ended."""
    t = time.process_time()
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return t
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return t + kids.ru_utime + kids.ru_stime


def _record(
    job: CampaignJob, code: int | None, log: str, tmp: Path, seconds: float, cpu: float
) -> CampaignRecord:
    """The campaign's record from the command's exit code, log and outputs."""
    message = _error_line(log, code)
    outputs = [n for n in (URDF_FILE, RESULT_FILE) if (tmp / n).is_file()]
    fields: dict[str, Any] = {}
    if RESULT_FILE in outputs:
        fields = _figures(tmp / RESULT_FILE, job.folder, tmp / URDF_FILE)
        if code == 1:
            message = f"not converged: {fields.pop('solver_message', '')}".strip()
    fields.pop("solver_message", None)
    return CampaignRecord(
        robot=job.robot, campaign=job.campaign, status=_status(code), exit=code,
        message=message, input_hash=job.input_hash,
        outputs=(*outputs, LOG_FILE, CAMPAIGN_FILE), seconds=seconds, cpu_seconds=cpu,
        worker=f"{socket.gethostname()}:{os.getpid()}", max_rss=_max_rss(), **fields,
    )  # fmt: skip


def _max_rss() -> int | None:
    """This process's peak resident memory [bytes], or None where unknown.

    Linux: ``VmHWM`` of ``/proc/self/status`` (reset by ``exec``, unlike ``ru_maxrss``, which
    keeps the forked parent's high-water mark); elsewhere ``ru_maxrss``.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return None
    peak = int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    return peak if sys.platform == "darwin" else peak * 1024


def _figures(result_path: Path, folder: str, urdf: Path) -> dict[str, Any]:
    """The record's figures from RESULT.json, and the joint-origin changes with their std."""
    from kalibrot_pin.results import read_result

    saved = read_result(result_path)
    payload = saved.payload
    train = payload.get("train") or {}
    selection = payload.get("selection") or {}
    out: dict[str, Any] = {
        "n_samples": train.get("n_samples"),
        "train_rms": train.get("position_rms"),
        "held_out": held_out_figures(payload),
        "model": selection.get("chosen"),
        "solver_message": payload.get("message"),
        "origins": tuple(_origins(saved, folder)) if urdf.is_file() else (),
    }
    return out


def held_out_figures(payload: Mapping[str, Any]) -> dict[str, Any] | None:
    """The held-out (or k-fold) position RMS of a RESULT.json and its ratio to the noise.

    The test set's 3-D position RMS when the campaign has one, else the k-fold one of the
    model the selection chose (``selection``); the noise level is what pure noise of the
    estimated level gives, ``sqrt(3) sigma_position`` (as the report's verdict).

    Returns:
        ``{"kind", "position_rms", "noise", "ratio"}`` [m] or None when not known.
    """
    test = payload.get("test") or {}
    rms, kind = test.get("position_rms"), "test"
    selection = payload.get("selection") or {}
    if rms is None and selection.get("metric") == "position_rms":
        chosen = [c for c in selection.get("candidates", []) if c.get("chosen")]
        rms, kind = (chosen[0].get("score") if chosen else None), "kfold"
    if rms is None:
        return None
    noise = _noise(payload)
    ratio = rms / noise if noise else None
    return {"kind": kind, "position_rms": rms, "noise": noise, "ratio": ratio}


def _noise(payload: Mapping[str, Any]) -> float | None:
    """``sqrt(3) sigma_position`` of a RESULT.json's variance components [m], or None."""
    vc = payload.get("variance_components") or {}
    for group, sigma in zip(vc.get("groups", []), vc.get("sigma", []), strict=False):
        if group == "position" and sigma is not None:
            return math.sqrt(3.0) * float(sigma)
    return None


def _origins(saved: Any, folder: str) -> list[dict[str, Any]]:
    """Every chain joint's origin change against the nominal URDF, with its std (SI)."""
    from kalibrot_pin.data.datasets import load_dataset
    from kalibrot_pin.urdf import calibration_origin_changes

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_dataset(folder)
    if ds.chain is None or saved.covariance is None:
        return []
    changes = calibration_origin_changes(
        ds.chain,
        saved.model,
        covariance=saved.covariance,
        covariance_names=saved.covariance_names,
        tol=-1.0,  # every joint, changed or not
    )
    return [c.to_dict() for c in changes]


__all__ = [
    "CALIBRATE_OPTIONS",
    "CAMPAIGN_FILE",
    "CAMPAIGN_FORMAT",
    "LOG_FILE",
    "REFUSED_EXITS",
    "RESULT_FILE",
    "RETRIED_EXITS",
    "CAMPAIGN_STATUSES",
    "URDF_FILE",
    "CalibrateCommand",
    "CampaignJob",
    "CampaignRecord",
    "calibrate_arguments",
    "calibrate_command",
    "failed_record",
    "finite",
    "held_out_figures",
    "input_hash",
    "package_version",
    "read_record",
    "run_campaign",
]

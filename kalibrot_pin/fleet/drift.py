"""Which robots drift: each robot's calibrations compared campaign to campaign.

For each robot of a RESULTS folder (``fleet calibrate``'s), its calibrated campaigns
(status ``ok``) are compared in order, each with the previous one (:class:`CampaignChange`):

* **the joints** (:class:`JointChange`): the change of every chain joint's origin from
  one calibrated URDF to the next (``dx dy dz`` [m] in the parent link's frame, the axis
  tilt and the zero offset [rad], as ``kalibrot-pin diff A.urdf B.urdf`` lists them) with
  a 1-sigma std ``sqrt(s_A^2 + s_B^2)`` from the two calibrations' own std of each number
  (each from its full covariance; the campaigns are independent measurements);
* **the tip** (:class:`TipChange`): the tip positions the two calibrated models predict at
  a fixed reference set of configurations (:data:`REFERENCE_CONFIGURATIONS` drawn once per
  robot, seed :data:`REFERENCE_SEED`), the second rigidly aligned onto the first (Kabsch),
  their largest and RMS distance, and the RMS that the two covariances alone explain;
* **one test** (:class:`ParameterTest`): the chi-square statistic
  ``T = d^T (C_A + C_B)^-1 d`` of the changes ``d`` of every robot parameter the two
  calibrations estimated (DH parameters, joint compliances; never the sensor frame or the
  markers, which move between campaigns; nor the parameters held as not identifiable or
  by the set-up, nor those only a prior determines), ``C_A``, ``C_B`` the two
  calibrations' covariances of those parameters (the marginal blocks: the sensor frame's
  and markers' uncertainty included). Without drift ``T`` follows a chi-square law of
  ``k`` degrees of freedom, so ``T`` above its ``1 - false_alarm`` quantile flags the pair
  at that false-alarm rate per robot and campaign pair, whatever ``k``. The parameters
  compared are identifiable combinations in one gauge (the same ones held at the same
  nominal values in both). When one calibration estimated more robot parameters than the
  other (the model selection added the joint compliances in one campaign), the parameters
  both estimated are compared, with their marginal covariances (which assumes the extra
  ones at the nominal value the other held them at); when neither holds the other's set
  (``offsets`` against ``geometry``) the gauges differ and the test is not made, and says why.

A pair is ``drifted`` when the test rejects, or when the tip's largest change exceeds
``tolerance``; a robot is ``drifted`` when one of its pairs is.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import KalibrotError, ProblemError
from kalibrot_pin.fleet.campaign import (
    CAMPAIGN_FILE,
    RESULT_FILE,
    URDF_FILE,
    CampaignRecord,
    finite,
    read_record,
)

FloatArray = NDArray[np.float64]

DRIFT_FORMAT = "kalibrot-pin/fleet-drift@1"
FALSE_ALARM = 0.01
"""Default false-alarm rate of the test, per robot and campaign pair."""
REFERENCE_CONFIGURATIONS = 100
"""Configurations of the reference set of the tip comparison."""
REFERENCE_SEED = 0
"""Seed of the reference set (uniform in the joint ranges, [-pi, pi] for revolute joints)."""
TIP_FD_STEP = 1e-6
"""Central-difference step [m, rad] of the tip positions' derivative (the expected RMS)."""
STD_FLOOR = 1e-9
"""A joint's number whose std is below this [m, rad] does not count in its ``z``."""
EIGEN_TOL = 1e-12
"""Relative eigenvalue of ``C_A + C_B`` below which a direction is not tested."""


# ----------------------------------------------------------------------------- one campaign
@dataclass(frozen=True, eq=False)
class CalibratedCampaign:
    """What the drift reads of one calibrated campaign in RESULTS.

    Attributes:
        robot, campaign: Its ids. folder: Its RESULTS folder.
        record: Its ``campaign.json``. saved: Its RESULT.json (``read_result``).
    """

    robot: str
    campaign: str
    folder: Path
    record: CampaignRecord
    saved: Any

    def values(self) -> dict[str, float]:
        """Every parameter's final value by name."""
        return {p["name"]: p["final"] for p in self.saved.payload.get("parameters", [])}

    def robot_parameters(self) -> list[str]:
        """The estimated robot parameters this campaign can be compared on (see the module)."""
        model = self.saved.model
        names = set(model.parameter_names)
        joints = {f"compliance_{j}" for j in model.joint_names}
        prior = set(self.saved.payload.get("prior_determined") or ())
        return [
            n for n in self.saved.covariance_names if (n in names or n in joints) and n not in prior
        ]


def load_campaign(folder: str | os.PathLike[str]) -> CalibratedCampaign | None:
    """A calibrated campaign's record and result, or None when it is not ``ok``.

    Raises:
        ProblemError: An ``ok`` record whose RESULT.json is missing, malformed or has no
            covariance (written before it was recorded: calibrate it again with --force).
    """
    from kalibrot_pin.results import read_result

    path = Path(folder)
    record = read_record(path)
    if record is None or record.status != "ok":
        return None
    saved = read_result(path / RESULT_FILE, "result")
    if saved.covariance is None:
        raise ProblemError(
            f"{path / RESULT_FILE}: no covariance (an older result file); calibrate the "
            "fleet again with --force"
        )
    return CalibratedCampaign(record.robot, record.campaign, path, record, saved)


# ----------------------------------------------------------------------------- the test
@dataclass(frozen=True)
class ParameterTest:
    """The chi-square test of one campaign pair (see the module's docstring).

    Attributes:
        compared: Whether the test was made. reason: Why not, or None.
        names: The parameters compared. changes: Their changes (k,) [m, rad].
        std: The std of each change (k,), ``sqrt(C_A,ii + C_B,ii)``.
        statistic: ``T``. dof: Its degrees of freedom (the directions tested).
        p_value: ``P(chi2_dof > T)``. threshold: The ``1 - false_alarm`` quantile.
        false_alarm: The test's false-alarm rate.
        note: How the parameters compared were chosen when the two models differ (one
            estimated more, e.g. joint compliances), or None.
    """

    compared: bool
    reason: str | None = None
    names: tuple[str, ...] = ()
    changes: FloatArray = field(default_factory=lambda: np.zeros(0))
    std: FloatArray = field(default_factory=lambda: np.zeros(0))
    statistic: float = math.nan
    dof: int = 0
    p_value: float = math.nan
    threshold: float = math.nan
    false_alarm: float = FALSE_ALARM
    note: str | None = None

    @property
    def rejects(self) -> bool:
        """Whether the pair is beyond what the two calibrations' covariances allow."""
        return self.compared and self.statistic > self.threshold

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (SI units)."""
        return {
            "compared": self.compared,
            "reason": self.reason,
            "note": self.note,
            "statistic": self.statistic,
            "dof": self.dof,
            "p_value": self.p_value,
            "threshold": self.threshold,
            "false_alarm": self.false_alarm,
            "rejects": self.rejects,
            "parameters": [
                {"name": n, "change": float(d), "std": float(s)}
                for n, d, s in zip(self.names, self.changes, self.std, strict=True)
            ],
        }


def _block(c: CalibratedCampaign, names: Sequence[str]) -> FloatArray:
    idx = [c.saved.covariance_names.index(n) for n in names]
    return np.asarray(c.saved.covariance, dtype=float)[np.ix_(idx, idx)]


def _compared(a: CalibratedCampaign, b: CalibratedCampaign) -> tuple[list[str], str | None]:
    """The robot parameters to compare and a note, or ``([], why not)``."""
    if a.saved.model.joint_names != b.saved.model.joint_names:
        return [], "the two calibrations are of different robots (joints)"
    na, nb = a.robot_parameters(), b.robot_parameters()
    only_a, only_b = sorted(set(na) - set(nb)), sorted(set(nb) - set(na))
    if only_a and only_b:  # neither model holds the other: their gauges differ
        return [], (
            f"the two calibrations estimated different robot parameters (models "
            f"{a.record.model!r} and {b.record.model!r}; only in {a.campaign}: "
            f"{', '.join(only_a)}; only in {b.campaign}: {', '.join(only_b)})"
        )
    if not (only_a or only_b):
        return na, None if na else "no robot parameter was estimated"
    more, extra = (a, only_a) if only_a else (b, only_b)  # nested: those both estimated
    common = [n for n in na if n in nb]
    note = (
        f"compared on the {len(common)} parameters both estimated; {more.campaign} also "
        f"estimated {', '.join(extra)} (model {more.record.model!r}), which the other held "
        "at nominal"
    )
    return common, note


def parameter_test(
    a: CalibratedCampaign, b: CalibratedCampaign, false_alarm: float = FALSE_ALARM
) -> ParameterTest:
    """The chi-square test of the robot parameters between two calibrations of one robot.

    ``T = d^T (C_A + C_B)^-1 d`` over the directions of ``C_A + C_B`` whose eigenvalue is
    above :data:`EIGEN_TOL` times the largest (all of them for two well-posed
    calibrations), compared with the chi-square quantile of that many degrees of freedom.
    """
    from scipy import stats

    names, note = _compared(a, b)
    if not names:
        return ParameterTest(False, note, false_alarm=false_alarm)
    va, vb = a.values(), b.values()
    d = np.array([vb[n] - va[n] for n in names])
    C = _block(a, names) + _block(b, names)
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    keep = w > EIGEN_TOL * max(float(w.max()), 0.0)
    proj = V[:, keep].T @ d
    T = float(np.sum(proj**2 / w[keep]))
    k = int(keep.sum())
    return ParameterTest(
        True, None, tuple(names), d, np.sqrt(np.clip(np.diag(C), 0.0, None)), T, k,
        float(stats.chi2.sf(T, k)), float(stats.chi2.isf(false_alarm, k)), false_alarm, note,
    )  # fmt: skip


# ----------------------------------------------------------------------------- the tip
@dataclass(frozen=True)
class TipChange:
    """The change of the predicted tip position over the reference configurations.

    Attributes:
        max: Largest distance [m] after the rigid alignment. rms: RMS distance [m].
        expected_rms: The RMS the two calibrations' covariances alone explain [m] (what
            the change is without drift, on average), or NaN.
        configurations: Size of the reference set.
    """

    max: float
    rms: float
    expected_rms: float
    configurations: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (SI units)."""
        return {
            "max": self.max,
            "rms": self.rms,
            "expected_rms": self.expected_rms,
            "configurations": self.configurations,
        }


def reference_configurations(model: Any, m: int = REFERENCE_CONFIGURATIONS) -> FloatArray:
    """The fixed reference set of a robot: ``m`` configurations, seed :data:`REFERENCE_SEED`."""
    from kalibrot_pin.data import random_configurations

    return random_configurations(model, m, REFERENCE_SEED)


def _tips(model: Any, q: FloatArray) -> FloatArray:
    from kalibrot_pin.model import forward_kinematics

    return np.asarray(forward_kinematics(model, q).positions, dtype=float)


def _tip_jacobian(model: Any, q: FloatArray, names: Sequence[str]) -> FloatArray:
    """(3M, k) derivative of the tip positions by the DH parameters ``names`` (central)."""
    x = model.vector
    J = np.zeros((3 * len(q), len(names)))
    for j, name in enumerate(names):
        i = model.parameter_names.index(name)
        plus, minus = x.copy(), x.copy()
        plus[i] += TIP_FD_STEP
        minus[i] -= TIP_FD_STEP
        J[:, j] = (_tips(model.with_vector(plus), q) - _tips(model.with_vector(minus), q)).ravel()
    return J / (2.0 * TIP_FD_STEP)


def _rigid_projector(p: FloatArray) -> FloatArray:
    """(3M, 3M) projector removing the small rigid motions of the points ``p`` (M, 3)."""
    c = p - p.mean(axis=0)
    G = np.zeros((3 * len(p), 6))
    for axis in range(3):
        G[axis::3, axis] = 1.0
        e = np.zeros(3)
        e[axis] = 1.0
        G[:, 3 + axis] = np.cross(e, c).ravel()
    Q, _ = np.linalg.qr(G)
    return np.eye(3 * len(p)) - Q @ Q.T


def _expected_rms(c: CalibratedCampaign, q: FloatArray, P: FloatArray) -> float:
    """``trace(P J C J^T P) / M`` of one calibration (its share of the expected square)."""
    dh = [n for n in c.robot_parameters() if n in c.saved.model.parameter_names]
    if not dh:
        return 0.0
    J = P @ _tip_jacobian(c.saved.model, q, dh)
    return float(np.einsum("ij,jk,ik->", J, _block(c, dh), J)) / len(q)


def tip_change(a: CalibratedCampaign, b: CalibratedCampaign, q: FloatArray) -> TipChange:
    """The tip change from ``a`` to ``b`` over the reference configurations (see the module).

    Args:
        a: The earlier calibration.
        b: The later one.
        q: The reference configurations, shape (M, n) [rad, m for prismatic joints].

    Returns:
        The :class:`TipChange` (distances [m], tip frame origins in the DH world frame).
    """
    from kalibrot_pin.geometry import kabsch

    pa, pb = _tips(a.saved.model, q), _tips(b.saved.model, q)
    T = kabsch(pb, pa)
    dist = np.linalg.norm(pb @ T[:3, :3].T + T[:3, 3] - pa, axis=1)
    P = _rigid_projector(pa)
    expected = math.sqrt(_expected_rms(a, q, P) + _expected_rms(b, q, P))
    return TipChange(float(dist.max()), float(np.sqrt(np.mean(dist**2))), expected, len(q))


# ----------------------------------------------------------------------------- the joints
@dataclass(frozen=True)
class JointChange:
    """How one joint's origin changed between two calibrations, with its std.

    Attributes:
        joint: The joint. type: Its URDF type.
        translation: ``dx dy dz`` (3,) [m], parent link frame. translation_std: (3,) or None.
        rotation: The angle [rad] of the rotation change without the zero offset (the axis
            tilt of a revolute joint). rotation_std: Its std or None.
        zero_offset: The zero offset's change [rad, m for a prismatic joint], or None.
        zero_offset_std: Its std or None.
    """

    joint: str
    type: str
    translation: FloatArray
    rotation: float
    zero_offset: float | None
    translation_std: FloatArray | None = None
    rotation_std: float | None = None
    zero_offset_std: float | None = None

    @property
    def z(self) -> float:
        """The largest ``|change| / std`` of its numbers (0 when no std is known).

        A number whose std is below :data:`STD_FLOOR` is one the calibrated parameters do
        not move (held by the structure): it is left out.
        """
        pairs = [(float(v), s) for v, s in zip(self.translation, self._tstd(), strict=True)]
        pairs += [
            (self.rotation, self.rotation_std),
            (self.zero_offset or 0.0, self.zero_offset_std),
        ]
        return max([abs(v) / s for v, s in pairs if s and s > STD_FLOOR], default=0.0)

    def numbers(self) -> list[tuple[str, float, float | None, str]]:
        """Its numbers for display: ``(label, change, std, unit)`` in mm and degrees."""
        deg = 180.0 / math.pi
        out = [
            (label, float(v) * 1e3, None if s is None else s * 1e3, "mm")
            for label, v, s in zip(("dx", "dy", "dz"), self.translation, self._tstd(), strict=True)
        ]
        out.append(("tilt", self.rotation * deg,
                    None if self.rotation_std is None else self.rotation_std * deg, "deg"))  # fmt: skip
        if self.zero_offset is not None:
            scale, unit = (1e3, "mm") if self.type == "prismatic" else (deg, "deg")
            std = None if self.zero_offset_std is None else self.zero_offset_std * scale
            out.append(("zero offset", self.zero_offset * scale, std, unit))
        return out

    def worst(self) -> str:
        """Its number of largest ``|change| / std``, e.g. ``dz +0.398 ± 0.006 mm``."""
        best = max(
            self.numbers(),
            key=lambda n: abs(n[1]) / n[2] if n[2] and n[2] > STD_FLOOR * 1e3 else 0.0,
        )
        std = "" if best[2] is None else f" ± {best[2]:.3g}"
        return f"{best[0]} {best[1]:+.3g}{std} {best[3]}"

    def _tstd(self) -> list[float | None]:
        return (
            [None] * 3 if self.translation_std is None else [float(s) for s in self.translation_std]
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (SI units)."""
        return {
            "joint": self.joint,
            "type": self.type,
            "translation": [float(v) for v in self.translation],
            "translation_std": None
            if self.translation_std is None
            else [float(v) for v in self.translation_std],
            "rotation": self.rotation,
            "rotation_std": self.rotation_std,
            "zero_offset": self.zero_offset,
            "zero_offset_std": self.zero_offset_std,
            "z": self.z,
        }


def _both(x: Any, y: Any) -> Any:
    """``sqrt(x^2 + y^2)`` (element-wise), or None when either is unknown."""
    if x is None or y is None:
        return None
    return np.sqrt(np.asarray(x, dtype=float) ** 2 + np.asarray(y, dtype=float) ** 2)


def joint_changes(a: CalibratedCampaign, b: CalibratedCampaign) -> tuple[JointChange, ...]:
    """Every chain joint's origin change from ``a``'s calibrated URDF to ``b``'s, with std.

    The joints are those of ``a``'s record (its chain and the ``<tip>_calibrated`` link);
    a joint that did not move between the two has zero change.
    """
    from kalibrot_pin.urdf import urdf_origin_changes

    origins_a = {o["joint"]: o for o in a.record.origins}
    origins_b = {o["joint"]: o for o in b.record.origins}
    if not origins_a:
        return ()
    diff = {c.joint: c for c in urdf_origin_changes(a.folder / URDF_FILE, b.folder / URDF_FILE)}
    return tuple(
        _joint_change(name, oa, origins_b[name], diff.get(name))
        for name, oa in origins_a.items()
        if name in origins_b
    )


def _joint_change(name: str, oa: Mapping[str, Any], ob: Mapping[str, Any], c: Any) -> JointChange:
    """One joint's change (``c``: its OriginChange between the URDFs, None if unmoved)."""
    offset = None if oa.get("zero_offset") is None else 0.0
    if c is not None and c.zero_offset is not None and offset is not None:
        offset = float(c.zero_offset)
    return JointChange(
        name, oa["type"],
        np.zeros(3) if c is None else np.asarray(c.translation, dtype=float),
        0.0 if c is None else c.rotation_angle,
        offset,
        _both(oa.get("translation_std"), ob.get("translation_std")),
        _maybe(_both(oa.get("rotation_std"), ob.get("rotation_std"))),
        _maybe(_both(oa.get("zero_offset_std"), ob.get("zero_offset_std"))),
    )  # fmt: skip


def _maybe(value: Any) -> float | None:
    return None if value is None else float(value)


# ----------------------------------------------------------------------------- a pair, a robot
@dataclass(frozen=True)
class CampaignChange:
    """One robot's change from one calibrated campaign to the next.

    Attributes:
        robot: The robot id. before, after: The two campaigns.
        drifted: Whether it is flagged. reasons: Why (plain text), empty when not.
        test: The :class:`ParameterTest`. tip: The :class:`TipChange`.
        joints: The :class:`JointChange` of every joint, in chain order.
        models: The models the two calibrations estimated.
    """

    robot: str
    before: str
    after: str
    drifted: bool
    reasons: tuple[str, ...]
    test: ParameterTest
    tip: TipChange
    joints: tuple[JointChange, ...] = ()
    models: tuple[str | None, str | None] = (None, None)

    def worst_joints(self, n: int = 3) -> list[JointChange]:
        """The ``n`` joints whose change is largest against its std."""
        return sorted(self.joints, key=lambda j: -j.z)[:n]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (SI units)."""
        return {
            "before": self.before,
            "after": self.after,
            "drifted": self.drifted,
            "reasons": list(self.reasons),
            "models": list(self.models),
            "test": self.test.to_dict(),
            "tip": self.tip.to_dict(),
            "joints": [j.to_dict() for j in self.joints],
        }


def compare_campaigns(
    a: CalibratedCampaign,
    b: CalibratedCampaign,
    q: FloatArray,
    *,
    false_alarm: float = FALSE_ALARM,
    tolerance: float | None = None,
) -> CampaignChange:
    """Compare two calibrations of one robot (``a`` before ``b``); see the module.

    Args:
        a: The earlier calibration.
        b: The later one.
        q: The robot's reference configurations, shape (M, n) [rad, m for prismatic joints].
        false_alarm: The test's false-alarm rate.
        tolerance: Flag a largest tip change above this [m] (None: no tolerance).
    """
    test = parameter_test(a, b, false_alarm)
    tip = tip_change(a, b, q)
    reasons = []
    if test.rejects:
        reasons.append(
            f"parameters: chi-square {test.statistic:.4g} over {test.dof} degrees of freedom "
            f"(p = {test.p_value:.2g}) beyond its {100 * (1 - false_alarm):g} % quantile "
            f"{test.threshold:.4g}"
        )
    if tolerance is not None and tip.max > tolerance:
        reasons.append(
            f"tip: largest change {tip.max * 1e3:.4g} mm over the reference configurations "
            f"> tolerance {tolerance * 1e3:.4g} mm"
        )
    return CampaignChange(
        a.robot, a.campaign, b.campaign, bool(reasons), tuple(reasons), test, tip,
        joint_changes(a, b), (a.record.model, b.record.model),
    )  # fmt: skip


@dataclass(frozen=True)
class RobotDrift:
    """One robot's history.

    Attributes:
        robot: The robot id. campaigns: Its campaigns in order, with their status.
        changes: One :class:`CampaignChange` per consecutive pair of calibrated campaigns.
    """

    robot: str
    campaigns: tuple[tuple[str, str], ...]
    changes: tuple[CampaignChange, ...] = ()

    @property
    def drifted(self) -> bool:
        """Whether any pair is flagged."""
        return any(c.drifted for c in self.changes)

    @property
    def drifted_at(self) -> list[str]:
        """The campaigns measured after a flagged change."""
        return [c.after for c in self.changes if c.drifted]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (SI units)."""
        return {
            "drifted": self.drifted,
            "drifted_at": self.drifted_at,
            "campaigns": [{"campaign": c, "status": s} for c, s in self.campaigns],
            "changes": [c.to_dict() for c in self.changes],
        }


@dataclass(frozen=True)
class FleetDrift:
    """The drift of every robot of a RESULTS folder (see :func:`fleet_drift`).

    Attributes:
        results: The RESULTS folder. robots: Robot id -> :class:`RobotDrift`.
        false_alarm: The test's false-alarm rate. tolerance: The tip tolerance [m] or None.
    """

    results: Path
    robots: Mapping[str, RobotDrift]
    false_alarm: float = FALSE_ALARM
    tolerance: float | None = None

    @property
    def drifted(self) -> list[str]:
        """The robots flagged."""
        return [r for r, d in self.robots.items() if d.drifted]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (format ``kalibrot-pin/fleet-drift@1``, SI units)."""
        return finite(
            {
                "format": DRIFT_FORMAT,
                "results": str(self.results),
                "false_alarm": self.false_alarm,
                "tolerance": self.tolerance,
                "reference_configurations": REFERENCE_CONFIGURATIONS,
                "drifted": self.drifted,
                "robots": {r: d.to_dict() for r, d in self.robots.items()},
            }
        )


def _campaign_folders(results: Path) -> dict[str, list[Path]]:
    """RESULTS/<robot>/<campaign>/ folders holding a record, by robot, in order."""
    out: dict[str, list[Path]] = {}
    for robot in sorted(p for p in results.iterdir() if p.is_dir() and not p.name.startswith(".")):
        folders = sorted(p for p in robot.iterdir() if p.is_dir() and (p / CAMPAIGN_FILE).is_file())
        if folders:
            out[robot.name] = folders
    return out


def robot_drift(
    robot: str,
    folders: Sequence[Path],
    *,
    false_alarm: float = FALSE_ALARM,
    tolerance: float | None = None,
) -> RobotDrift:
    """One robot's :class:`RobotDrift` from its campaigns' RESULTS folders (in order)."""
    statuses = []
    calibrated: list[CalibratedCampaign] = []
    for folder in folders:
        record = read_record(folder)
        statuses.append((folder.name, "unreadable" if record is None else record.status))
        c = load_campaign(folder)
        if c is not None:
            calibrated.append(c)
    if len(calibrated) < 2:
        return RobotDrift(robot, tuple(statuses))
    q = reference_configurations(calibrated[0].saved.model)
    changes = tuple(
        compare_campaigns(a, b, q, false_alarm=false_alarm, tolerance=tolerance)
        for a, b in zip(calibrated[:-1], calibrated[1:], strict=True)
    )
    return RobotDrift(robot, tuple(statuses), changes)


def fleet_drift(
    results: str | os.PathLike[str],
    *,
    false_alarm: float = FALSE_ALARM,
    tolerance: float | None = None,
) -> FleetDrift:
    """Compare every robot's calibrations campaign to campaign (see the module's docstring).

    Args:
        results: The RESULTS folder of ``fleet calibrate``.
        false_alarm: False-alarm rate of the test per robot and campaign pair, in (0, 1).
        tolerance: Flag a pair whose predicted tip changes by more than this [m] at some
            reference configuration (None: no tolerance).

    Returns:
        The :class:`FleetDrift`.

    Raises:
        ProblemError: ``results`` holds no campaign record, an argument is out of range,
            or an ``ok`` campaign's RESULT.json cannot be read.
    """
    if not (isinstance(false_alarm, float | int) and 0 < false_alarm < 1):
        raise ProblemError(f"false_alarm: expected a number in (0, 1), got {false_alarm!r}")
    if tolerance is not None and not (math.isfinite(tolerance) and tolerance > 0):
        raise ProblemError(f"--tolerance: expected a number > 0, got {tolerance!r}")
    root = Path(results)
    if not root.is_dir():
        raise ProblemError(f"{root}: results folder not found")
    found = _campaign_folders(root)
    if not found:
        raise ProblemError(
            f"{root}: no campaign record (RESULTS/<robot>/<campaign>/{CAMPAIGN_FILE}); run "
            "kalibrot-pin fleet calibrate first"
        )
    robots = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the URDFs' own warnings: read again and again
        for robot, folders in found.items():
            try:
                robots[robot] = robot_drift(
                    robot, folders, false_alarm=false_alarm, tolerance=tolerance
                )
            except KalibrotError as err:
                raise ProblemError(f"{robot}: {err}") from err
    return FleetDrift(root, robots, false_alarm, tolerance)


def _pair_line(c: CampaignChange) -> str:
    """One pair's line: the test, the tip and the worst joint."""
    t = c.test
    test = (
        f"chi-square {t.statistic:.4g} / {t.dof} (p {t.p_value:.2g})"
        if t.compared
        else f"not tested: {t.reason}"
    )
    if t.note:
        test += " on the parameters both models estimated"
    tip = (
        f"tip max {c.tip.max * 1e3:.3g} mm, RMS {c.tip.rms * 1e3:.3g} mm "
        f"(noise alone {c.tip.expected_rms * 1e3:.2g} mm)"
    )
    worst = c.worst_joints(1)
    joint = f"; worst {worst[0].joint} {worst[0].worst()} ({worst[0].z:.3g} sigma)" if worst else ""
    flag = "DRIFTED" if c.drifted else "ok"
    return f"  {flag:<7} {c.before} -> {c.after}: {test}; {tip}{joint}"


def format_drift(drift: FleetDrift) -> str:
    """The drift as text (what ``kalibrot-pin fleet drift`` prints): a block per robot."""
    tol = "" if drift.tolerance is None else f"; tolerance {drift.tolerance * 1e3:g} mm"
    lines = [
        f"fleet drift of {drift.results}: {len(drift.robots)} robot(s), "
        f"{len(drift.drifted)} drifted (false-alarm rate {100 * drift.false_alarm:g} % per "
        f"robot and campaign pair{tol})"
    ]
    for robot, d in drift.robots.items():
        bad = [f"{c} {s}" for c, s in d.campaigns if s != "ok"]
        note = f" ({', '.join(bad)})" if bad else ""
        if not d.changes:
            lines.append(f"-       {robot}: nothing to compare (fewer than 2 calibrated "
                         f"campaigns){note}")  # fmt: skip
            continue
        lines.append(f"{'DRIFTED' if d.drifted else 'ok':<7} {robot}{note}")
        lines.extend(_pair_line(c) for c in d.changes)
    return "\n".join(lines)


__all__ = [
    "DRIFT_FORMAT",
    "EIGEN_TOL",
    "FALSE_ALARM",
    "REFERENCE_CONFIGURATIONS",
    "REFERENCE_SEED",
    "STD_FLOOR",
    "TIP_FD_STEP",
    "CalibratedCampaign",
    "CampaignChange",
    "FleetDrift",
    "JointChange",
    "ParameterTest",
    "RobotDrift",
    "TipChange",
    "compare_campaigns",
    "fleet_drift",
    "format_drift",
    "joint_changes",
    "load_campaign",
    "parameter_test",
    "reference_configurations",
    "robot_drift",
    "tip_change",
]

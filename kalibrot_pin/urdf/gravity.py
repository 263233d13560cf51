"""Gravity torques of a chain's joints, from an inertial model (a URDF's ``<inertial>`` tags).

Joint compliance (``kalibrot_pin.problem.blocks.ComplianceBlock``) models the deflection of
each joint under the torque it carries: the angle the geometry sees is ``q_i + c_i tau_i(q)``.
The torque of a robot at rest is the gravity torque of its links (and of a payload), which
Pinocchio computes (``computeGeneralizedGravity``) from the links' masses and centres of
mass. The nominal geometry is enough for it: a calibration moves joint origins by
millimetres, which change the torques by a fraction of a per cent.

:func:`gravity_model` takes the inertias from the calibration URDF itself, or from another
URDF with the same joints and joint axes (MUKCa's ``panda.urdf`` has no inertials;
example-robot-data's Panda has them and the same joint placements), and says how far that
model's joint origins are from the calibration chain's.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import URDFError

if TYPE_CHECKING:
    from kalibrot_pin.urdf.chain import URDFChain

FloatArray = NDArray[np.float64]

GRAVITY = np.array([0.0, 0.0, -9.81])
"""Gravity [m/s^2] in the URDF root frame (Pinocchio's default)."""
AXIS_TOLERANCE = 1e-3
"""Largest angle [rad] between a joint's axis in the calibration chain and in the inertial
model (at the zero configuration, in the root frame) for the two to be the same joint."""
MIN_MASS = 1e-6
"""[kg] Links lighter than this carry no gravity torque: a URDF without ``<inertial>``."""


@dataclass(frozen=True, eq=False)
class GravityModel:
    """The gravity torques of a chain's joints at its configurations (immutable).

    Attributes:
        joint_names: The chain's joints, in its order.
        source: Where the inertias come from (a file, ``robot:<name>``, the chain's URDF).
        urdf_text: The inertial model's URDF.
        origin_gap: Largest distance [m] between a joint origin of the calibration chain and
            the same joint's origin in the inertial model (at the zero configuration).
        mass: Total mass [kg] the chain's joints carry (of the links after the first joint).
        payload_mass: Mass [kg] of a payload at the tip (0: none).
        payload_com: Its centre of mass (3,) [m] in the tip link's frame.
        tip_link: The link the payload is on.
        tip_in_joint: The tip frame in the chain's last joint frame (4, 4), from the
            calibration URDF (the inertial model may not have the tip link: a ball or a tool
            added for the calibration), or None (the tip link of the inertial model).
    """

    joint_names: tuple[str, ...]
    source: str
    urdf_text: str = field(repr=False)
    origin_gap: float = 0.0
    mass: float = 0.0
    payload_mass: float = 0.0
    payload_com: FloatArray = field(default_factory=lambda: np.zeros(3))
    tip_link: str = ""
    tip_in_joint: FloatArray | None = None

    @cached_property
    def _model(self) -> tuple[Any, list[tuple[int, int, int]]]:
        import pinocchio as pin

        pm = pin.buildModelFromXML(self.urdf_text)
        if self.payload_mass > 0:
            joint, com = self._payload_in_joint(pm)
            pm.inertias[joint] = pm.inertias[joint] + pin.Inertia(
                float(self.payload_mass), com, np.zeros((3, 3))
            )
        index = []
        for name in self.joint_names:
            joint = pm.joints[pm.getJointId(name)]
            index.append((int(joint.idx_q), int(joint.nq), int(joint.idx_v)))
        return pm, index

    def _payload_in_joint(self, pm: Any) -> tuple[int, FloatArray]:
        """The joint carrying the payload and its centre of mass (3,) [m] in that joint's frame."""
        c = np.asarray(self.payload_com, dtype=float)
        if self.tip_in_joint is not None:
            T = np.asarray(self.tip_in_joint, dtype=float)
            return int(pm.getJointId(self.joint_names[-1])), T[:3, :3] @ c + T[:3, 3]
        if not pm.existFrame(self.tip_link):
            raise URDFError(
                f"payload: the inertial model ({self.source}) has no link {self.tip_link!r} to "
                "put the payload on"
            )
        frame = pm.frames[pm.getFrameId(self.tip_link)]
        return int(frame.parentJoint), frame.placement.act(c)

    def torques(self, q: ArrayLike) -> FloatArray:
        """Gravity torques (M, n) [N·m, N for prismatic joints] at the chain's joint values.

        Args:
            q: Joint values (M, n) [rad, m] in the order of :attr:`joint_names`; the joints
                of the model off the chain are at their neutral value.
        """
        import pinocchio as pin

        qq = np.atleast_2d(np.asarray(q, dtype=float))
        pm, index = self._model
        data = pm.createData()
        full = pin.neutral(pm)
        out = np.empty((qq.shape[0], len(index)))
        for m in range(qq.shape[0]):  # once per data set, not per iteration
            for c, (iq, nq, _) in enumerate(index):
                if nq == 2:
                    full[iq], full[iq + 1] = math.cos(qq[m, c]), math.sin(qq[m, c])
                else:
                    full[iq] = qq[m, c]
            tau = pin.computeGeneralizedGravity(pm, data, full)
            out[m] = [tau[iv] for _, _, iv in index]
        return out

    def record(self) -> dict[str, Any]:
        """What RESULT.json keeps of it: enough to rebuild it (:func:`gravity_from_record`).

        ``source`` (``robot:<name>`` or the inertial URDF's absolute path), ``joints``,
        ``origin_gap`` [m], ``mass`` [kg], and ``payload`` (``mass`` [kg], ``com`` [m] in
        ``link``, ``tip_in_joint``: that link's frame in the chain's last joint frame (4, 4)) or
        None.
        """
        source = self.source
        if not source.startswith("robot:") and Path(source).is_file():
            source = str(Path(source).resolve())
        payload = None
        if self.payload_mass > 0:
            payload = {
                "mass": float(self.payload_mass),
                "com": [float(v) for v in self.payload_com],
                "link": self.tip_link,
                "tip_in_joint": (
                    None if self.tip_in_joint is None else np.asarray(self.tip_in_joint).tolist()
                ),
            }
        return {
            "source": source,
            "joints": list(self.joint_names),
            "origin_gap": float(self.origin_gap),
            "mass": float(self.mass),
            "payload": payload,
        }

    def with_payload(self, mass: float, com: ArrayLike, tip_link: str) -> GravityModel:
        """The same model with a payload ``mass`` [kg] at ``com`` (3,) [m] in ``tip_link``."""
        if not (math.isfinite(mass) and mass >= 0):
            raise URDFError(f"payload: the mass must be a number >= 0 [kg], got {mass!r}")
        c = np.asarray(com, dtype=float).reshape(3)
        if not np.all(np.isfinite(c)):
            raise URDFError(f"payload: the centre of mass must be finite, got {com!r}")
        return GravityModel(
            self.joint_names, self.source, self.urdf_text, self.origin_gap, self.mass,
            float(mass), c, tip_link, self.tip_in_joint,
        )  # fmt: skip


def gravity_model(chain: URDFChain, source: str | Path | None = None) -> GravityModel:
    """The gravity torques of ``chain``'s joints, from its URDF's inertias or ``source``'s.

    Args:
        chain: The calibration chain (:class:`~kalibrot_pin.urdf.URDFChain`).
        source: None (the chain's own URDF), a URDF file, or an example-robot-data robot
            name: its joints must include the chain's, with the same axes.

    Raises:
        URDFError: The inertial model lacks a joint of the chain, a joint's axis differs,
            or its links carry no mass (a URDF without ``<inertial>``: give ``source``).
    """
    import pinocchio as pin

    text, where = _inertial_text(chain, source)
    try:
        inertial = pin.buildModelFromXML(text)
    except (RuntimeError, ValueError) as err:
        raise URDFError(f"{where}: cannot read the inertial model: {err}") from err
    calibration = chain.pinocchio_model()
    gap = 0.0
    for name in chain.joint_names:
        if not inertial.existJointName(name):
            raise URDFError(
                f"{where}: the inertial model has no joint {name!r} of the chain "
                f"{chain.base_link!r} -> {chain.tip!r} (its joints must include the chain's)"
            )
        a, pa = _axis(calibration, name)
        b, pb = _axis(inertial, name)
        angle = float(np.arccos(np.clip(a @ b, -1.0, 1.0)))
        if angle > AXIS_TOLERANCE:
            raise URDFError(
                f"{where}: joint {name!r} turns about another axis than in the calibration "
                f"URDF ({math.degrees(angle):.3g} deg apart); the inertias must be of the same "
                "robot"
            )
        gap = max(gap, float(np.linalg.norm(pa - pb)))
    first = inertial.getJointId(chain.joint_names[0])
    mass = float(sum(inertial.inertias[j].mass for j in range(first, inertial.njoints)))
    if mass < MIN_MASS:
        raise URDFError(
            f"{where}: the links of the chain carry no mass (no <inertial> tags): gravity "
            "torques need an inertial model; give --inertias with a URDF of the same robot "
            "that has them, or an example-robot-data name (e.g. panda)"
        )
    return GravityModel(
        tuple(chain.joint_names), where, text, gap, mass, tip_link=chain.tip_link,
        tip_in_joint=_tip_in_joint(calibration, chain),
    )  # fmt: skip


def _tip_in_joint(calibration: Any, chain: URDFChain) -> FloatArray | None:
    """The tip frame in the chain's last joint frame (4, 4), from the calibration URDF."""
    if not calibration.existFrame(chain.tip_link):
        return None
    frame = calibration.frames[calibration.getFrameId(chain.tip_link)]
    if frame.parentJoint != calibration.getJointId(chain.joint_names[-1]):
        return None
    return np.asarray(frame.placement.homogeneous, dtype=float)


def gravity_from_record(record: Any, where: str = "RESULT.json") -> GravityModel:
    """The gravity model a RESULT.json ``compliance.inertias`` record describes.

    Args:
        record: :meth:`GravityModel.record`'s dictionary.
        where: The file, for messages.

    Raises:
        URDFError: A malformed record, an inertial model that cannot be found again (a file
            moved: give its new place), or one that lacks the recorded joints.
    """
    joints = _recorded_joints(record, where)
    source = record["source"]
    text = _recorded_text(source, joints, where)
    model = GravityModel(
        tuple(joints), source, text, float(record.get("origin_gap", 0.0)),
        float(record.get("mass", 0.0)),
    )  # fmt: skip
    payload = record.get("payload")
    if payload is None:
        return model
    if not isinstance(payload, dict):
        raise URDFError(f"{where}: compliance.inertias.payload: expected an object or null")
    model = dataclasses.replace(model, tip_in_joint=_recorded_tip(payload, where))
    return model.with_payload(
        float(payload.get("mass", 0.0)), payload.get("com", [0, 0, 0]), str(payload.get("link", ""))
    )


def _recorded_joints(record: Any, where: str) -> list[str]:
    """The joints of a ``compliance.inertias`` record (checked with its source)."""
    if not isinstance(record, dict) or not isinstance(record.get("source"), str):
        raise URDFError(f"{where}: compliance.inertias: expected an object with a source")
    joints = record.get("joints")
    if not isinstance(joints, list) or not joints or not all(isinstance(j, str) for j in joints):
        raise URDFError(f"{where}: compliance.inertias.joints: expected the chain's joint names")
    return joints


def _recorded_text(source: str, joints: list[str], where: str) -> str:
    """The inertial URDF a record names, found again and holding its joints."""
    import pinocchio as pin

    if source.startswith("robot:"):
        text, _ = _inertial_text(None, source.removeprefix("robot:"))  # type: ignore[arg-type]
    elif Path(source).is_file():
        text = Path(source).read_text(encoding="utf-8")
    else:
        raise URDFError(
            f"{where}: compliance.inertias.source: the inertial model {source} is not there any "
            "more; give it again (--inertias FILE)"
        )
    inertial = pin.buildModelFromXML(text)
    missing = [j for j in joints if not inertial.existJointName(j)]
    if missing:
        raise URDFError(f"{where}: the inertial model {source} has no joint(s) {missing}")
    return text


def _recorded_tip(payload: dict[str, Any], where: str) -> FloatArray | None:
    """``payload.tip_in_joint`` of a record (4, 4), or None (an older RESULT.json)."""
    value = payload.get("tip_in_joint")
    if value is None:
        return None
    T = np.asarray(value, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise URDFError(f"{where}: compliance.inertias.payload.tip_in_joint: expected a 4x4 matrix")
    return T


def _inertial_text(chain: URDFChain, source: str | Path | None) -> tuple[str, str]:
    """(URDF text, what to call it) of the inertial model."""
    if source is None:
        return chain.urdf_text, chain.source
    path = Path(source)
    if path.is_file():
        return path.read_text(encoding="utf-8"), str(path)
    from kalibrot_pin.urdf.robots import available_robots, load_robot_description

    name = str(source)
    if name not in available_robots():
        raise URDFError(
            f"--inertias {name}: neither a URDF file nor an example-robot-data robot "
            f"(robots: {', '.join(available_robots())})"
        )
    desc = load_robot_description(name)
    return Path(desc.urdf_path).read_text(encoding="utf-8"), f"robot:{name}"


def _axis(model: Any, joint: str) -> tuple[FloatArray, FloatArray]:
    """Unit axis and origin (3,) of ``joint`` in the root frame at the neutral configuration."""
    import pinocchio as pin

    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    jid = model.getJointId(joint)
    M = data.oMi[jid]
    S = model.joints[jid].shortname()
    local = {"X": [1.0, 0.0, 0.0], "Y": [0.0, 1.0, 0.0], "Z": [0.0, 0.0, 1.0]}
    axis = next((v for k, v in local.items() if S.endswith(k)), None)
    if axis is None:  # an arbitrary axis (JointModelRevoluteUnaligned, ...)
        axis = list(getattr(model.joints[jid], "axis", [0.0, 0.0, 1.0]))
    a = M.rotation @ np.asarray(axis, dtype=float)
    return a / np.linalg.norm(a), np.asarray(M.translation, dtype=float)


__all__ = ["AXIS_TOLERANCE", "GRAVITY", "GravityModel", "gravity_from_record", "gravity_model"]

"""Bridge from a :class:`DHModel` to Pinocchio models.

:func:`to_pinocchio_model` builds a ``pinocchio.Model`` whose forward kinematics equals
the DH model's for every convention and joint type: DH link ``i`` is split as
``pre_i · J(q_i) · post_i`` (constant parts around the joint's elementary motion), joint
``i`` is placed at ``post_{i-1} · pre_i`` (``base · pre_1`` for the first) and the tool
is an operational frame ``"tool"`` at ``post_n · tool`` on the last joint.

:func:`to_pinocchio_parameter_model` builds the *augmented* model used as an independent
oracle for the analytic Jacobian: one Pinocchio joint per DH parameter (and 6 per base
and tool increment), so that ``computeFrameJacobian`` differentiates with respect to
the parameters.

Pinocchio is imported inside the functions, so importing this module is cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.model.dh import DHModel, link_structure, split_link

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio

FloatArray = NDArray[np.float64]
TOOL_FRAME = "tool"


def _se3(T: FloatArray) -> Any:
    import pinocchio as pin

    return pin.SE3(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def _joint_model(kind: str, axis: int) -> Any:
    import pinocchio as pin

    if kind == "R":
        return (pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)[axis]()
    return (pin.JointModelPX, pin.JointModelPY, pin.JointModelPZ)[axis]()


def _add_body(model: Any, parent: int, joint: Any, placement: FloatArray, name: str) -> int:
    import pinocchio as pin

    jid = model.addJoint(parent, joint, _se3(placement), name)
    model.appendBodyToJoint(jid, pin.Inertia.Zero(), pin.SE3.Identity())
    model.addFrame(pin.Frame(name + "_body", jid, 0, pin.SE3.Identity(), pin.FrameType.BODY))
    return jid


def to_pinocchio_model(model: DHModel) -> pinocchio.Model:
    """Build a ``pinocchio.Model`` with the same forward kinematics as ``model``.

    Args:
        model: The DH model.

    Returns:
        A Pinocchio model with one 1-DOF joint per DH joint (``RZ``/``PZ`` joints named after
        :attr:`DHModel.joint_names`; ``RX``/``RY``... never occur since every DH joint moves
        about or along its frame's z axis), the world frame being the DH model's world frame,
        and an ``OP_FRAME`` named ``"tool"`` at the tool pose. ``model.nq == n``.
    """
    import pinocchio as pin

    pm = pin.Model()
    pm.name = model.name
    parent = 0
    placement = np.array(model.base)
    for i in range(model.n_joints):
        pre, kind, axis, post = split_link(model, i)
        jm = _joint_model(kind, axis)
        parent = _add_body(pm, parent, jm, placement @ pre, model.joint_names[i])
        if model.joint_limits is not None:
            pm.lowerPositionLimit[pm.joints[parent].idx_q] = model.joint_limits[i, 0]
            pm.upperPositionLimit[pm.joints[parent].idx_q] = model.joint_limits[i, 1]
        placement = post
    pm.addFrame(
        pin.Frame(TOOL_FRAME, parent, 0, _se3(placement @ model.tool), pin.FrameType.OP_FRAME)
    )
    return pm


def to_pinocchio_parameter_model(model: DHModel) -> tuple[pinocchio.Model, FloatArray]:
    """Augmented Pinocchio model: one joint per geometric parameter (a Jacobian oracle).

    The chain is: 6 base joints (PX, PY, PZ, RX, RY, RZ) after the base placement, then for
    every link its elementary motions as joints (the joint variable gets its own joint on
    the same axis, right after the parameter's), then 6 tool joints. At configuration
    :func:`parameter_configuration` the tool frame ``"tool"`` is at the DH model's tool pose,
    and ``computeFrameJacobian`` columns are derivatives with respect to the parameters.

    Args:
        model: The DH model.

    Returns:
        ``(pin_model, param_index)``: the model and an int array (4 n + 12,) giving the
        velocity index of each parameter (DH parameters, then base, then tool).
    """
    import pinocchio as pin

    pm = pin.Model()
    parent = 0
    index = np.zeros(model.n_params + 12, dtype=int)
    placement = np.array(model.base)
    base_names = ("x", "y", "z", "rx", "ry", "rz")
    for j in range(6):
        kind, axis = ("T", j) if j < 3 else ("R", j - 3)
        parent = _add_body(pm, parent, _joint_model(kind, axis), placement, f"base_{base_names[j]}")
        index[model.n_params + j] = pm.joints[parent].idx_v
        placement = np.eye(4)
    for i in range(model.n_joints):
        st = link_structure(model.convention, model.joint_types[i], model.hayati[i])
        for k, (kind, axis, col) in enumerate(st.elements):
            parent = _add_body(pm, parent, _joint_model(kind, axis), placement, f"p{i}_{col}")
            index[4 * i + col] = pm.joints[parent].idx_v
            placement = np.eye(4)
            if k == st.joint_at:
                parent = _add_body(pm, parent, _joint_model(kind, axis), placement, f"q{i}")
    placement = np.array(model.tool)
    for j in range(6):
        kind, axis = ("T", j) if j < 3 else ("R", j - 3)
        parent = _add_body(pm, parent, _joint_model(kind, axis), placement, f"tool_{base_names[j]}")
        index[model.n_params + 6 + j] = pm.joints[parent].idx_v
        placement = np.eye(4)
    pm.addFrame(pin.Frame(TOOL_FRAME, parent, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    return pm, index


def parameter_configuration(model: DHModel, q: ArrayLike) -> FloatArray:
    """Configuration of :func:`to_pinocchio_parameter_model` for joint values ``q`` (n,)."""
    q = np.asarray(q, dtype=float)
    values: list[float] = [0.0] * 6
    for i in range(model.n_joints):
        st = link_structure(model.convention, model.joint_types[i], model.hayati[i])
        for k, (_kind, _axis, col) in enumerate(st.elements):
            values.append(float(model.params[i, col]))
            if k == st.joint_at:
                values.append(float(q[i]))
    values += [0.0] * 6
    return np.array(values)


def pinocchio_tool_poses(pin_model: Any, q: ArrayLike, frame: str = TOOL_FRAME) -> FloatArray:
    """Reference loop: Pinocchio forward kinematics of ``frame`` for each row of ``q`` (M, nq).

    Returns:
        World poses of the frame, shape (M, 4, 4).
    """
    import pinocchio as pin

    q = np.atleast_2d(np.asarray(q, dtype=float))
    data = pin_model.createData()
    fid = pin_model.getFrameId(frame)
    out = np.empty((q.shape[0], 4, 4))
    for m in range(q.shape[0]):
        pin.framesForwardKinematics(pin_model, data, q[m])
        out[m] = data.oMf[fid].homogeneous
    return out


__all__ = [
    "TOOL_FRAME",
    "parameter_configuration",
    "pinocchio_tool_poses",
    "to_pinocchio_model",
    "to_pinocchio_parameter_model",
]

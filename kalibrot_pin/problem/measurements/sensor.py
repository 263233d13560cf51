"""Points, and the orientation of one tracked frame, measured in a sensor's frame.

A laser tracker, a motion-capture system or a camera in the world reports, per
configuration ``q``, the positions of K markers on the robot and optionally the orientation
of one tracked frame (the frame of marker 1), in its own frame::

    p_k   = T_sensor_world · base · L_1(q_1) ··· L_n(q_n) · tool · m_k       (k = 1..K)
    R_obs = R_sensor_tool · R_X

``T_sensor_world`` is the sensor's **frame** block, ``m_k`` the **marker** blocks (tool
frame), ``R_X`` the tracked frame's rotation block. Orientation residuals come in two forms:
``"log"``, the rotation-vector error ``r = -log(R_meas^T R_pred)`` (exact Jacobian through
the inverse right Jacobian of SO(3)), and ``"quaternion"``, Kalibrot's 4 rows
``r = q_meas - q_pred`` with the model quaternion's sign aligned to the measured one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.geometry import adjoint, inverse, log3, quat_from_matrix
from kalibrot_pin.model import ChainPass, chain_pass, orientation_rows
from kalibrot_pin.problem.measurements._blocks import (
    marker_point_block,
    marker_rotation_block,
    sensor_frame_block,
)
from kalibrot_pin.problem.measurements.base import (
    SCALE,
    WORLD,
    Evaluation,
    IntArray,
    MeasurementModel,
    ModelContext,
)
from kalibrot_pin.problem.state import (
    BASE_BLOCK,
    DH_BLOCK,
    MARKER_ROTATION_BLOCK,
    TOOL_BLOCK,
    CalibrationState,
    Observations,
    frame_block,
    marker_block,
)

if TYPE_CHECKING:
    from kalibrot_pin.data import MeasurementSet
    from kalibrot_pin.problem.blocks import ParameterBlock

POSITION_COMPONENTS: tuple[str, ...] = ("x", "y", "z")
ORIENTATION_COMPONENTS: dict[str, tuple[str, ...]] = {
    "log": ("rx", "ry", "rz"),
    "quaternion": ("qx", "qy", "qz", "qw"),
    "none": (),
}
ORIENTATION_FORMS: tuple[str, ...] = tuple(ORIENTATION_COMPONENTS)


@dataclass(frozen=True)
class SensorMeasurement(MeasurementModel):
    """K points (and one orientation) per configuration, in a sensor's frame.

    Attributes:
        sensor: Sensor label (``""``: the default sensor); its frame block is
            :func:`~kalibrot_pin.problem.state.frame_block` of it.
        n_markers: Points per configuration K (>= 0).
        orientation: ``"log"``, ``"quaternion"`` or ``"none"``.
    """

    sensor: str = ""
    n_markers: int = 1
    orientation: str = "none"

    kind: ClassVar[str] = "sensor"
    joint_driven: ClassVar[bool] = True
    priority: ClassVar[int] = 10

    def __post_init__(self) -> None:
        if self.orientation not in ORIENTATION_FORMS:
            raise ProblemError(
                f"unknown orientation form {self.orientation!r}; expected one of "
                f"{ORIENTATION_FORMS}"
            )
        if self.n_markers < 0:
            raise ProblemError(f"`n_markers` must be >= 0, got {self.n_markers}")

    @classmethod
    def from_data(cls, data: MeasurementSet, context: ModelContext) -> tuple[MeasurementModel, ...]:
        """One model per sensor (the ``sensor`` label column) measuring points or orientations.

        None on a tree (:class:`~kalibrot_pin.problem.measurements.TreeSensorMeasurement`
        measures through its chains) or when no row measures anything.
        """
        if context.tree.is_tree:
            return ()
        found = sensors_of(data, context)
        if found is None:
            return ()
        labels, K, orientation = found
        return tuple(
            cls(name="sensor" if not s else f"sensor:{s}", sensor=s, n_markers=K,
                orientation=orientation)
            for s in labels
        )  # fmt: skip

    def declared_blocks(self) -> tuple[ParameterBlock, ...]:
        """The sensor's frame, the markers it measures and the tracked frame's rotation."""
        return (
            sensor_frame_block(self.sensor),
            *(marker_point_block(c + 1) for c in self.columns),
            marker_rotation_block(),
        )

    @property
    def absorber(self) -> str:
        """The estimated block that takes up a rigid move of the robot (the frame)."""
        return self.frame

    def fixes(self, estimated: Callable[[str], bool]) -> frozenset[str]:
        """The scale always; the robot's world pose when the frame is not estimated."""
        return frozenset({SCALE} if estimated(self.absorber) else {SCALE, WORLD})

    def gauge_reason(self) -> str:
        """The estimated frame absorbs a rigid move of the robot."""
        return "the estimated sensor frame absorbs them: they move the whole robot rigidly"

    @property
    def selectable_components(self) -> tuple[str, ...]:
        """The pose components: a weights mapping that leaves one out does not use it."""
        return self.weight_components

    @property
    def frame(self) -> str:
        """Name of this sensor's frame block."""
        return frame_block(self.sensor)

    @property
    def blocks(self) -> tuple[str, ...]:
        """DH, base, tool, the frame, the markers and (with orientations) ``marker_rot``."""
        out = [DH_BLOCK, BASE_BLOCK, TOOL_BLOCK, self.frame]
        out += [marker_block(k + 1) for k in range(self.n_markers)]
        if self.orientation != "none":
            out.append(MARKER_ROTATION_BLOCK)
        return tuple(out)

    @property
    def orientation_components(self) -> tuple[str, ...]:
        """``rx, ry, rz`` (log), ``qx, qy, qz, qw`` (quaternion) or nothing."""
        return ORIENTATION_COMPONENTS[self.orientation]

    @property
    def row_components(self) -> tuple[str, ...]:
        """``x, y, z`` per marker, then the orientation components."""
        return POSITION_COMPONENTS * self.n_markers + self.orientation_components

    @property
    def weight_components(self) -> tuple[str, ...]:
        """``x, y, z`` (also without markers) and the orientation components."""
        return POSITION_COMPONENTS + self.orientation_components

    @property
    def row_groups(self) -> tuple[str, ...]:
        """``position`` rows, then ``orientation`` rows."""
        o = len(self.orientation_components)
        return ("position",) * (3 * self.n_markers) + ("orientation",) * o

    @property
    def row_units(self) -> tuple[str, ...]:
        """Metres, then radians (log) or quaternion units."""
        o = len(self.orientation_components)
        unit = "rad" if self.orientation == "log" else "1"
        return ("m",) * (3 * self.n_markers) + (unit,) * o

    def sample_rows(self, obs: Observations) -> IntArray:
        """Rows of this sensor with all its points (:attr:`columns`) and orientation measured."""
        M = obs.n_samples
        mine = np.ones(M, dtype=bool)
        labels = obs.labels.get("sensor")
        if labels is not None:
            mine &= labels == self.sensor
        elif self.sensor:
            mine[:] = False
        cols = list(self.columns)
        if cols:
            mine &= np.all(np.isfinite(obs.points[:, cols].reshape(M, -1)), axis=1)
        if self.orientation != "none":
            if obs.rotations is None:
                mine[:] = False
            else:
                mine &= np.all(np.isfinite(obs.rotations.reshape(M, 9)), axis=1)
        return np.flatnonzero(mine).astype(np.int64)

    @property
    def columns(self) -> tuple[int, ...]:
        """The data's point columns this model measures (0-based): ``0 .. K - 1``."""
        return tuple(range(self.n_markers))

    @property
    def registered_block(self) -> str:
        """The block started by registration: this sensor's frame."""
        return self.frame

    def predict_rows(
        self, state: CalibrationState, obs: Observations, idx: IntArray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Predicted points (Mc, K, 3) [m] and rotations (Mc, 3, 3) on rows ``idx`` of ``obs``."""
        return self.predict(state, obs.q[idx])

    def reference_tool(
        self, state: CalibrationState, obs: Observations, idx: IntArray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Tool poses (p (Mc, 3), R (Mc, 3, 3)) in the world, which the frame maps to the sensor."""
        cp = chain_pass(state.model, obs.q[idx], jacobian=False)
        return cp.position.T, np.moveaxis(cp.rotation, -1, 0)

    def registration_frame(self, state: CalibrationState) -> np.ndarray:
        """The transform the registration estimates (world -> sensor): the frame."""
        return np.asarray(state.values[self.frame], dtype=float)

    def registration_values(self, T: np.ndarray) -> dict[str, np.ndarray]:
        """Block values for a registered ``T``: the frame."""
        return {self.frame: T}

    def predict(self, state: CalibrationState, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predicted points (M, K, 3) [m] and tracked-frame rotations (M, 3, 3), sensor frame."""
        cp = chain_pass(state.sensor_model(self.sensor), q, jacobian=False)
        mk = state.markers[: self.n_markers]
        pts = cp.position.T[:, None, :] + np.einsum("ijm,kj->mki", cp.rotation, mk)
        R = np.einsum("ijm,jk->mik", cp.rotation, state.marker_rotation)
        return pts, R

    def evaluate(
        self, state: CalibrationState, obs: Observations, idx: IntArray | None, jacobian: bool
    ) -> Evaluation:
        """Residuals (3 K + o, Mc) and the Jacobians of the predictions."""
        assert idx is not None
        K = self.n_markers
        q = obs.q[idx]
        model = state.sensor_model(self.sensor)
        o_rows = len(self.orientation_components)
        Mc = q.shape[0]
        R = 3 * K + o_rows
        # with the Jacobian, every block is rows of one array: frame, markers, marker
        # rotation, then the chain's DH, base and tool rows (written there by the chain
        # pass when there are no orientation rows), so that the blocks usually estimated
        # together (frame, markers, DH) are one run of rows (see assembly._merged)
        lead = 6 + 3 * K + (3 if o_rows else 0)
        n_chain = model.n_params + 12
        buf = np.empty((lead + n_chain, R, Mc)) if jacobian else None
        cp = chain_pass(
            model,
            q,
            jacobian=jacobian,
            points=state.markers[:K],
            angular=o_rows > 0,
            out=buf[lead:] if buf is not None and not o_rows else None,
        )
        res = np.empty((3 * K + o_rows, Mc))
        points = obs.points[idx]
        for k in range(K):
            res[3 * k : 3 * k + 3] = points[:, k, :].T - cp.points[k]
        orient = None
        if o_rows:
            orient = _orientation_residuals(
                self.orientation, obs, idx, cp.rotation, state.marker_rotation, res[3 * K :]
            )
        if not jacobian:
            return Evaluation(res)
        assert buf is not None
        return Evaluation(res, self._jacobians(state, cp, buf, lead, orient))

    def _jacobians(
        self,
        state: CalibrationState,
        cp: ChainPass,
        buf: np.ndarray,
        lead: int,
        orient: _Orientation | None,
    ) -> dict[str, np.ndarray]:
        """The Jacobian of the predictions per block, rows of ``buf`` (see :meth:`evaluate`).

        ``buf[lead:]`` holds the chain's rows (the chain pass wrote its point rows there
        when there are no orientation rows), ``buf[:lead]`` gets the frame, the markers
        and the tracked frame's rotation; ``orient`` is None without orientation rows.
        """
        assert cp.jacobian_points is not None
        K = self.n_markers
        n4 = state.model.n_params
        chain = buf[lead:]
        if orient is not None:
            assert cp.jacobian_angular is not None
            chain[:, : 3 * K] = cp.jacobian_points
            chain[:, 3 * K :] = orientation_rows(
                cp.jacobian_angular, orient.R_pred, self.orientation, orient.reference
            )
        base = chain[n4 : n4 + 6]
        # a frame increment is the chain's base increment through Ad(base^-1)
        Ad = adjoint(inverse(state.model.base))
        np.matmul(Ad.T, base.reshape(6, -1), out=buf[:6].reshape(6, -1))
        jac = {
            DH_BLOCK: chain[:n4],
            BASE_BLOCK: base,
            TOOL_BLOCK: chain[n4 + 6 : n4 + 12],
            self.frame: buf[:6],
        }
        buf[6:lead] = 0.0
        R_tool = cp.rotation  # (3, 3, Mc), in the sensor frame
        for k in range(K):  # marker k moves point k only, along the tool axes
            jac[marker_block(k + 1)] = _marker_rows(buf[6 + 3 * k : 9 + 3 * k], k, R_tool)
        if orient is not None:
            E = buf[lead - 3 : lead]
            _rotation_rows(E, 3 * K, R_tool, state.marker_rotation, self.orientation, orient)
            jac[MARKER_ROTATION_BLOCK] = E
        return jac


@dataclass(frozen=True)
class _Orientation:
    """A chunk's predicted tracked-frame rotations and what their residuals refer to.

    Attributes:
        R_pred: Predicted rotations (3, 3, Mc) in the sensor frame.
        reference: The measured rotations (Mc, 3, 3) (``"log"``) or quaternions (Mc, 4)
            (``"quaternion"``) of the chunk.
    """

    R_pred: np.ndarray
    reference: np.ndarray


def _orientation_residuals(
    form: str,
    obs: Observations,
    idx: IntArray,
    R_tool: np.ndarray,
    R_X: np.ndarray,
    out: np.ndarray,
) -> _Orientation:
    """Write the orientation residuals (o, Mc) of rows ``idx`` into ``out``.

    ``R_tool`` (3, 3, Mc) is the tool's rotation in the sensor frame, ``R_X`` (3, 3) the
    tracked frame's. ``"log"``: ``-log(R_meas^T R_pred)``; ``"quaternion"``: the measured
    quaternion minus the predicted one, its sign aligned to the measured one.
    """
    R_pred = np.einsum("ijm,jk->ikm", R_tool, R_X)
    if form == "log":
        assert obs.rotations is not None
        rotations = obs.rotations[idx]
        err = log3(np.einsum("mji,jkm->mik", rotations, R_pred))
        out[...] = -err.T
        return _Orientation(R_pred, rotations)
    assert obs.quaternions is not None
    quaternions = obs.quaternions[idx]
    qm = quat_from_matrix(np.moveaxis(R_pred, -1, 0))
    flip = np.einsum("mi,mi->m", qm, quaternions) < 0.0
    qm[flip] = -qm[flip]
    out[...] = (quaternions - qm).T
    return _Orientation(R_pred, quaternions)


def _marker_rows(E: np.ndarray, k: int, R_tool: np.ndarray) -> np.ndarray:
    """Marker ``k``'s rows ``E`` (3, R, Mc), zero but point k's: along the tool axes.

    ``R_tool`` (3, 3, Mc) is the tool's rotation in the sensor frame; returns ``E``.
    """
    for a in range(3):
        E[a, 3 * k : 3 * k + 3] = R_tool[:, a]
    return E


def _rotation_rows(
    E: np.ndarray,
    first: int,
    R_tool: np.ndarray,
    R_X: np.ndarray,
    form: str,
    orient: _Orientation,
) -> None:
    """The tracked-frame rotation's rows ``E`` (3, R, Mc) from row ``first`` on.

    Its angular velocity ``R_tool R_X e_j`` (sensor frame) as orientation rows of ``form``;
    the rows above ``first`` (the points') are left as they are (zero).
    """
    w = np.einsum("ijm,jk->kim", R_tool, R_X)  # (3, 3, Mc)
    E[:, first:] = orientation_rows(w, orient.R_pred, form, orient.reference)


def sensors_of(data: MeasurementSet, context: ModelContext) -> tuple[list[str], int, str] | None:
    """(sensor labels, markers K, orientation form) of ``data``, or None if nothing is measured.

    Raises:
        ProblemError: The rows name sensors but measure nothing in their frames.
    """
    sensor_rows = np.asarray(data.sensor_rows, dtype=bool)
    label = data.label("sensor")
    measured = bool(np.any(sensor_rows))
    K = data.n_markers if measured else 0
    orientation = context.orientation if data.rotations is not None and measured else "none"
    if not (K or orientation != "none"):
        if label is not None and any(str(s) for s in label):
            raise ProblemError("sensors are given but nothing is measured in their frames")
        return None
    return _sensor_labels(label, sensor_rows), K, orientation


def _sensor_labels(label: np.ndarray | None, sensor_rows: np.ndarray) -> list[str]:
    """The sensors named on the measuring rows, sorted (``[""]``: no ``sensor`` column)."""
    if label is None:
        return [""]
    return sorted({str(s) for s, r in zip(label, sensor_rows, strict=True) if r})


__all__ = [
    "ORIENTATION_COMPONENTS",
    "ORIENTATION_FORMS",
    "POSITION_COMPONENTS",
    "SensorMeasurement",
    "sensors_of",
]

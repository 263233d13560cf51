"""Points (and one orientation) in a sensor's frame, on a kinematic tree of several chains.

A robot often measures itself: a camera on its head watches a board in its hand, or a
motion-capture system sees both hands of a humanoid whose arms share a torso. The
measurement then runs through several serial chains of one kinematic tree, each a
:class:`~kalibrot_pin.model.DHModel` with its own blocks (:func:`dh_block`,
:func:`base_block`, :func:`tool_block` of its name; ``""`` is the problem's main chain).

A **path** is a sequence of chains from the world (the frame the first chain's base is
expressed in) down to a frame: the tip path ``T_tip(q) = A_1(q_1) ··· A_L(q_L)`` ends at
the tool that carries the markers; the sensor path ``S(q) = B_1 ··· B_J`` ends at the
sensor's frame (a camera's optical frame: the last chain's tool is the camera mount). Then::

    p_k   = inv(S(q)) · T_tip(q) · m_k             (sensor on the robot)
    p_k   = T_sensor_world · T_tip(q) · m_k        (external sensor: no sensor path)
    R_obs = R_S^T · R_tip · R_X

The Jacobian is exact: each chain's pass gives the twist of its tool (origin velocity and
angular velocity, per parameter), carried to the world through the chains above it; a point
moving with the tip moves by ``v + w x (p - o)``. A chain on both paths (a torso above a
head and an arm) cancels exactly, as it must.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.geometry import inverse
from kalibrot_pin.model import SENSOR_CHAIN, chain_pass, orientation_rows
from kalibrot_pin.problem.measurements._blocks import (
    marker_point_block,
    marker_rotation_block,
    sensor_frame_block,
)
from kalibrot_pin.problem.measurements.base import (
    Evaluation,
    IntArray,
    MeasurementModel,
    ModelContext,
)
from kalibrot_pin.problem.measurements.sensor import (
    SensorMeasurement,
    _marker_rows,
    _Orientation,
    _orientation_residuals,
    _rotation_rows,
    sensors_of,
)
from kalibrot_pin.problem.state import (
    MARKER_ROTATION_BLOCK,
    CalibrationState,
    Observations,
    base_block,
    dh_block,
    marker_block,
    tool_block,
)

if TYPE_CHECKING:
    from kalibrot_pin.data import MeasurementSet
    from kalibrot_pin.model import KinematicTree
    from kalibrot_pin.problem.blocks import ParameterBlock

FloatArray = np.ndarray


@dataclass(frozen=True)
class _Link:
    """One chain's share of a path: its block Jacobians as twists in the path's world."""

    chain: str
    n4: int
    Jv: FloatArray | None  # (4 n + 12, 3, M): velocity of the chain's tool origin
    Jw: FloatArray | None  # (4 n + 12, 3, M): angular velocity
    origin: FloatArray  # (3, M): the chain's tool origin in the path's world


@dataclass(frozen=True)
class _Path:
    rotation: FloatArray  # (3, 3, M) of the path's last tool, in the world
    position: FloatArray  # (3, M)
    links: tuple[_Link, ...]


@dataclass(frozen=True)
class _TreePass:
    """A chunk's kinematics through a tree: both paths and the markers."""

    tip: _Path  # the tip path
    spath: _Path | None  # the sensor path (a sensor on the robot), or None
    Rs: FloatArray  # (3, 3, M) rotation of T_sensor_world
    P: FloatArray  # (K, 3, M) the markers in the world
    y: FloatArray  # (K, 3, M) the markers in the sensor frame
    R_tool: FloatArray  # (3, 3, M) the tool's rotation in the sensor frame


def _path(
    state: CalibrationState, obs: Observations, idx: IntArray, chains: tuple[str, ...], jac: bool
) -> _Path:
    """The pose of the frame at the end of ``chains`` and each chain's twist Jacobian."""
    M = idx.size
    R = np.broadcast_to(np.eye(3)[:, :, None], (3, 3, M))
    p = np.zeros((3, M))
    links = []
    for c in chains:
        model = state.chain_model(c)
        cp = chain_pass(model, obs.q_of(c)[idx], jacobian=jac)
        Jv = Jw = None
        if jac:
            assert cp.jacobian_points is not None and cp.jacobian_angular is not None
            Jv = np.einsum("ijm,cjm->cim", R, cp.jacobian_points)
            Jw = np.einsum("ijm,cjm->cim", R, cp.jacobian_angular)
        p = p + np.einsum("ijm,jm->im", R, cp.position)
        R = np.einsum("ijm,jkm->ikm", R, cp.rotation)
        links.append(_Link(c, model.n_params, Jv, Jw, p))
    return _Path(R, p, tuple(links))


def _point_rows(link: _Link, P: FloatArray) -> FloatArray:
    """Derivatives (4 n + 12, 3, M) of world points ``P`` (3, M) moving with the link's tool."""
    assert link.Jv is not None and link.Jw is not None
    return link.Jv + np.cross(link.Jw, (P - link.origin)[None], axisa=1, axisb=1, axisc=1)


def _tip_paths(tree: KinematicTree, K: int) -> list[tuple[tuple[str, ...], tuple[int, ...]]]:
    """The tip paths of a tree and the marker columns each measures.

    One per branch (the main chain then the branch, marker column ``k`` on branch ``k``),
    or the main chain with every column.

    Raises:
        ProblemError: Branches, but not one marker column per branch.
    """
    names_b = tuple(tree.branches)
    if names_b and K != len(names_b):
        raise ProblemError(
            f"{len(names_b)} branches {list(names_b)} but {K} points per configuration; "
            "expected one marker column per branch, in the order of `branches`"
        )
    return [(("", b), (k,)) for k, b in enumerate(names_b)] or [(("",), tuple(range(K)))]


@dataclass(frozen=True)
class TreeSensorMeasurement(SensorMeasurement):
    """K points (and one orientation) per configuration, through chains of a tree.

    Attributes:
        sensor: Sensor label (``""``: the default sensor).
        n_markers: Points per configuration K this model measures.
        orientation: ``"log"``, ``"quaternion"`` or ``"none"`` (needs marker column 0).
        tip_chains: The chains from the world to the tool carrying the markers.
        sensor_chains: The chains from the world to the sensor's frame (its last chain's
            tool is the sensor mount); ``()``: an external sensor with a frame block.
        marker_columns: The data's point columns (0-based) this model measures, one per
            marker; marker ``k`` of the data is the block ``marker<k + 1>``. Default
            ``0 .. K - 1``.
    """

    tip_chains: tuple[str, ...] = ("",)
    sensor_chains: tuple[str, ...] = ()
    marker_columns: tuple[int, ...] = ()

    kind: ClassVar[str] = "tree_sensor"
    priority: ClassVar[int] = 10
    joint_driven: ClassVar[bool] = False  # through several chains (compliance: main chain only)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.marker_columns:
            object.__setattr__(self, "marker_columns", tuple(range(self.n_markers)))
        if len(self.marker_columns) != self.n_markers:
            raise ProblemError("`marker_columns` must hold one column per marker")
        if not self.tip_chains:
            raise ProblemError("`tip_chains` must name at least one chain")

    @classmethod
    def from_data(cls, data: MeasurementSet, context: ModelContext) -> tuple[MeasurementModel, ...]:
        """On a tree: one model per tip path (per branch, or the main chain), one sensor.

        Marker column ``k`` of the data is measured on branch ``k`` (in the tree's order);
        with a sensor chain the points are in the sensor's frame on the robot.

        Raises:
            ProblemError: Several sensors, or not one marker column per branch.
        """
        tree = context.tree
        if not tree.is_tree:
            return ()
        found = sensors_of(data, context)
        if found is None:
            return ()
        labels, K, orientation = found
        if len(labels) > 1:
            raise ProblemError(
                "several sensors with a sensor on the robot or several branches are not "
                f"supported; got sensors {labels}"
            )
        on = (SENSOR_CHAIN,) if tree.sensor_chain is not None else ()
        paths = _tip_paths(tree, K)
        return tuple(
            cls(
                name=f"sensor:{tip[-1]}" if tip[-1] else "sensor",
                sensor=s,
                n_markers=len(cols),
                orientation=orientation if 0 in cols else "none",
                tip_chains=tip,
                sensor_chains=on,
                marker_columns=cols,
            )
            for s in labels
            for tip, cols in paths
        )

    def declared_blocks(self) -> tuple[ParameterBlock, ...]:
        """The frame (an external sensor), the markers it measures, the tracked rotation."""
        frame = () if self.on_robot else (sensor_frame_block(self.sensor),)
        markers = tuple(marker_point_block(c + 1) for c in self.marker_columns)
        return (*frame, *markers, marker_rotation_block())

    @property
    def absorber(self) -> str:
        """The estimated block that takes up a rigid move of the main chain.

        An external sensor's frame; for a sensor on the robot, the main chain's base (the
        tip branch relative to the sensor branch).
        """
        return base_block("") if self.on_robot else self.frame

    def gauge_reason(self) -> str:
        """The estimated frame or main base absorbs a rigid move of the main chain."""
        if self.on_robot:
            return (
                "the estimated base of the main chain (the tip branch relative to the sensor "
                "branch) absorbs them: they move the whole chain rigidly"
            )
        return super().gauge_reason()

    # ------------------------------------------------------------------ structure
    @property
    def columns(self) -> tuple[int, ...]:
        """The data's point columns this model measures."""
        return self.marker_columns

    @property
    def on_robot(self) -> bool:
        """Whether the sensor sits on the robot (a sensor path) rather than in the world."""
        return bool(self.sensor_chains)

    @property
    def mount(self) -> str:
        """The block registered at the start: the sensor mount or the sensor's frame."""
        return tool_block(self.sensor_chains[-1]) if self.on_robot else self.frame

    @property
    def registered_block(self) -> str:
        """The block started by registration (the mount or the frame)."""
        return self.mount

    def _chain_blocks(self) -> list[str]:
        out: list[str] = []
        for c in dict.fromkeys(self.tip_chains + self.sensor_chains):
            out += [dh_block(c), base_block(c), tool_block(c)]
        return out

    @property
    def blocks(self) -> tuple[str, ...]:
        """The blocks of every chain on both paths, the frame, the markers, ``marker_rot``."""
        out = self._chain_blocks()
        if not self.on_robot:
            out.append(self.frame)
        out += [marker_block(c + 1) for c in self.marker_columns]
        if self.orientation != "none":
            out.append(MARKER_ROTATION_BLOCK)
        return tuple(out)

    # ------------------------------------------------------------------ kinematics
    def _sensor_pose(
        self, state: CalibrationState, obs: Observations, idx: IntArray, jac: bool
    ) -> tuple[FloatArray, FloatArray, _Path | None]:
        """``T_sensor_world`` as (R (3, 3, M), t (3, M)), and the sensor path if any."""
        M = idx.size
        if not self.on_robot:
            F = np.asarray(state.values[self.frame], dtype=float)
            R = np.broadcast_to(F[:3, :3, None], (3, 3, M))
            return R, np.broadcast_to(F[:3, 3:4], (3, M)), None
        S = _path(state, obs, idx, self.sensor_chains, jac)
        Rt = np.swapaxes(S.rotation, 0, 1)
        return Rt, -np.einsum("ijm,jm->im", Rt, S.position), S

    def predict_rows(
        self, state: CalibrationState, obs: Observations, idx: IntArray
    ) -> tuple[FloatArray, FloatArray]:
        """Predicted points (Mc, K, 3) [m] and tracked-frame rotations (Mc, 3, 3), sensor frame."""
        tip = _path(state, obs, idx, self.tip_chains, False)
        Rs, ts, _ = self._sensor_pose(state, obs, idx, False)
        mk = np.array([state.values[marker_block(c + 1)] for c in self.marker_columns])
        mk = mk.reshape(-1, 3)
        P = tip.position[None] + np.einsum("ijm,kj->kim", tip.rotation, mk)  # (K, 3, M)
        y = np.einsum("ijm,kjm->mki", Rs, P) + ts.T[:, None, :]
        R = np.einsum("ijm,jkm,kl->mil", Rs, tip.rotation, state.marker_rotation)
        return y, R

    def predict(self, state: CalibrationState, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Not available: the prediction needs every chain's joints (use :meth:`predict_rows`)."""
        raise NotImplementedError(
            "a sensor on a tree needs the joints of every chain: use predict_rows(state, obs, rows)"
        )

    def evaluate(
        self, state: CalibrationState, obs: Observations, idx: IntArray | None, jacobian: bool
    ) -> Evaluation:
        """Residuals (3 K + o, Mc) and the Jacobians of the predictions."""
        assert idx is not None
        K = self.n_markers
        Mc = idx.size
        kin = self._kinematics(state, obs, idx, jacobian)
        o_rows = len(self.orientation_components)
        res = np.empty((3 * K + o_rows, Mc))
        points = obs.points[idx]
        for k, c in enumerate(self.marker_columns):
            res[3 * k : 3 * k + 3] = points[:, c, :].T - kin.y[k]
        orient = None
        if o_rows:
            orient = _orientation_residuals(
                self.orientation, obs, idx, kin.R_tool, state.marker_rotation, res[3 * K :]
            )
        if not jacobian:
            return Evaluation(res)
        return Evaluation(res, self._path_jacobians(state, kin, orient))

    def _kinematics(
        self, state: CalibrationState, obs: Observations, idx: IntArray, jac: bool
    ) -> _TreePass:
        """Both paths on rows ``idx``, the markers in the world and in the sensor frame."""
        tip = _path(state, obs, idx, self.tip_chains, jac)
        Rs, ts, spath = self._sensor_pose(state, obs, idx, jac)
        mk = np.array([state.values[marker_block(c + 1)] for c in self.marker_columns])
        mk = mk.reshape(-1, 3)
        P = tip.position[None] + np.einsum("ijm,kj->kim", tip.rotation, mk)  # (K, 3, M) world
        y = np.einsum("ijm,kjm->kim", Rs, P) + ts[None]  # (K, 3, M) sensor frame
        R_tool = np.einsum("ijm,jkm->ikm", Rs, tip.rotation)  # tool in the sensor frame
        return _TreePass(tip, spath, Rs, P, y, R_tool)

    def _path_jacobians(
        self, state: CalibrationState, kin: _TreePass, orient: _Orientation | None
    ) -> dict[str, FloatArray]:
        """The Jacobian of the predictions per block (``orient``: None without orientations)."""
        K = self.n_markers
        rows, Mc = 3 * K + len(self.orientation_components), kin.y.shape[2]
        per_chain = self._chain_rows(kin, orient)
        jac: dict[str, FloatArray] = {}
        if kin.spath is None:
            jac[self.frame] = self._frame_rows(kin, orient)
        for chain, J in per_chain.items():
            n4 = state.chain_model(chain).n_params
            jac[dh_block(chain)] = J[:n4]
            jac[base_block(chain)] = J[n4 : n4 + 6]
            jac[tool_block(chain)] = J[n4 + 6 : n4 + 12]
        for k, c in enumerate(self.marker_columns):  # along the tool axes, point k only
            jac[marker_block(c + 1)] = _marker_rows(np.zeros((3, rows, Mc)), k, kin.R_tool)
        if orient is not None:  # tracked-frame rotation: angular velocity R_tool R_X e_j
            E = np.zeros((3, rows, Mc))
            _rotation_rows(E, 3 * K, kin.R_tool, state.marker_rotation, self.orientation, orient)
            jac[MARKER_ROTATION_BLOCK] = E
        return jac

    def _sensor_rows(
        self, kin: _TreePass, orient: _Orientation | None, dP: list[FloatArray], w: FloatArray
    ) -> FloatArray:
        """Rows (n, R, Mc) in the sensor frame from world derivatives.

        ``dP`` holds per marker the derivatives (n, 3, Mc) of its world position, ``w`` the
        world angular rows (n, 3, Mc).
        """
        K = self.n_markers
        Rs = kin.Rs
        rows, Mc = 3 * K + len(self.orientation_components), kin.y.shape[2]
        out = np.empty((w.shape[0], rows, Mc))
        for k in range(K):
            out[:, 3 * k : 3 * k + 3] = np.einsum("ijm,cjm->cim", Rs, dP[k])
        if orient is not None:
            ws = np.einsum("ijm,cjm->cim", Rs, w)
            out[:, 3 * K :] = orientation_rows(
                ws, orient.R_pred, self.orientation, orient.reference
            )
        return out

    def _chain_rows(self, kin: _TreePass, orient: _Orientation | None) -> dict[str, FloatArray]:
        """Per chain, the rows (4 n + 12, R, Mc) of its blocks.

        The tip path's rows less the sensor path's (the sensor moves: the points move the
        other way); a chain on both paths cancels.
        """
        per_chain: dict[str, FloatArray] = {}
        for link in kin.tip.links:
            per_chain[link.chain] = per_chain.get(link.chain, 0.0) + self._link_rows(
                kin, orient, link
            )
        if kin.spath is not None:
            for link in kin.spath.links:
                per_chain[link.chain] = per_chain.get(link.chain, 0.0) - self._link_rows(
                    kin, orient, link
                )
        return per_chain

    def _link_rows(self, kin: _TreePass, orient: _Orientation | None, link: _Link) -> FloatArray:
        """The rows (4 n + 12, R, Mc) of one chain's blocks on one path, in the sensor frame."""
        assert link.Jw is not None
        dP = [_point_rows(link, kin.P[k]) for k in range(self.n_markers)]
        return self._sensor_rows(kin, orient, dP, link.Jw)

    def _frame_rows(self, kin: _TreePass, orient: _Orientation | None) -> FloatArray:
        """An external sensor's frame rows: ``dy = R_F (v + w x P)``; angular ``R_F w``."""
        Mc = kin.y.shape[2]
        eye = np.eye(3)
        Jf: list[FloatArray] = []
        for k in range(self.n_markers):
            D = np.empty((6, 3, Mc))
            D[:3] = eye[:, :, None]
            D[3:] = np.cross(eye[:, :, None], kin.P[k][None], axisa=1, axisb=1, axisc=1)
            Jf.append(D)
        W = np.zeros((6, 3, Mc))
        W[3:] = eye[:, :, None]
        return self._sensor_rows(kin, orient, Jf, W)

    # ------------------------------------------------------------------ registration
    def reference_tool(
        self, state: CalibrationState, obs: Observations, idx: IntArray
    ) -> tuple[FloatArray, FloatArray]:
        """The tool pose (p (M, 3), R (M, 3, 3)) in the frame the registration maps from.

        External sensor: the world. Sensor on the robot: the last sensor chain's DH frame
        before its tool (the mount ``tool`` maps the sensor frame into it).
        """
        tip = _path(state, obs, idx, self.tip_chains, False)
        p, R = tip.position, tip.rotation
        if self.on_robot:
            S = _path(state, obs, idx, self.sensor_chains, False)
            mount = np.asarray(state.values[self.mount], dtype=float)
            S0R = np.einsum("ijm,kj->ikm", S.rotation, mount[:3, :3])  # R_S · R_mount^T
            S0p = S.position - np.einsum("ijm,j->im", S0R, mount[:3, 3])
            Rt = np.swapaxes(S0R, 0, 1)
            p = np.einsum("ijm,jm->im", Rt, p - S0p)
            R = np.einsum("ijm,jkm->ikm", Rt, R)
        return p.T, np.moveaxis(R, -1, 0)

    def registration_frame(self, state: CalibrationState) -> FloatArray:
        """The transform the registration estimates: reference frame -> sensor frame."""
        T = np.asarray(state.values[self.mount], dtype=float)
        return inverse(T) if self.on_robot else T

    def registration_values(self, T: FloatArray) -> dict[str, FloatArray]:
        """Block values for a registered ``T`` (reference -> sensor frame)."""
        return {self.mount: inverse(T) if self.on_robot else T}


__all__ = ["TreeSensorMeasurement"]

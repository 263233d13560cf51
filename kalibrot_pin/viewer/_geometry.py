"""Robot geometry for the scene: DH link frames and Pinocchio (URDF) meshes, with poses.

A :class:`~kalibrot_pin.model.dh.DHModel` is drawn as cylinders between its frame origins, a
cylinder per revolute joint axis and a box per prismatic joint; a Pinocchio visual model as
its meshes (triangle soups, so that each robot gets its own colour).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import DatasetError, ModelError
from kalibrot_pin.model import DHModel, as_configurations, forward_kinematics
from kalibrot_pin.viewer._meshes import mesh_geometry, simplified
from kalibrot_pin.viewer._style import RGBA, _import_meshcat, _material

FloatArray = NDArray[np.float64]
logger = logging.getLogger("kalibrot_pin.viewer")  # one logger for the package, as before


def _segment_transforms(p0: FloatArray, p1: FloatArray) -> FloatArray:
    """(M, 4, 4) transforms mapping a unit three.js cylinder (along y) onto segments p0->p1."""
    d = p1 - p0
    length = np.linalg.norm(d, axis=1)
    short = length < 1e-9
    u = np.where(short[:, None], [0.0, 0.0, 1.0], d / np.where(short, 1.0, length)[:, None])
    ref = np.where((np.abs(u[:, 2]) < 0.9)[:, None], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    x = np.cross(u, ref)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    z = np.cross(x, u)
    T = np.zeros((p0.shape[0], 4, 4))
    T[:, :3, 0] = x
    T[:, :3, 1] = u * np.where(short, 1e-6, length)[:, None]
    T[:, :3, 2] = z
    T[:, :3, 3] = 0.5 * (p0 + p1)
    T[:, 3, 3] = 1.0
    return T


MIN_MESH_FACES = 64
"""Fewest triangles a simplified mesh keeps (a small part of a robot stays recognisable)."""

_Y_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


@dataclass
class _Drawing:
    """Objects of one robot (relative path -> meshcat object) and their world poses.

    ``simplified``: whether some of its meshes were simplified (``max_triangles``).
    """

    objects: dict[str, Any] = field(default_factory=dict)
    poses: dict[str, FloatArray] = field(default_factory=dict)  # path -> (M, 4, 4)
    simplified: bool = False


def _dh_drawing(model: DHModel, q: FloatArray, rgba: RGBA, *, triads: bool) -> _Drawing:
    """Cylinders between DH frame origins, joint cylinders/boxes, tool and base triads."""
    mg = _import_meshcat().geometry
    fk = forward_kinematics(model, q, frames=True)
    frames = fk.frames
    assert frames is not None
    tool = fk.transforms()
    origins = np.concatenate([frames[:, :, :3, 3], tool[:, None, :3, 3]], axis=1)  # (M, n+2, 3)
    reach = float(np.max(np.linalg.norm(origins[0] - origins[0, :1], axis=1)))
    size = min(max(0.025 * reach, 0.004), 0.05)
    mat = _material(rgba)
    out = _Drawing()
    n = model.n_joints
    for k in range(n + 1):
        path = f"links/link{k + 1}" if k < n else "links/tool"
        out.objects[path] = mg.Mesh(mg.Cylinder(1.0, 0.6 * size), mat)
        out.poses[path] = _segment_transforms(origins[:, k], origins[:, k + 1])
    axis_frame = 0 if model.convention == "standard" else 1
    for i in range(n):
        path = f"joints/{model.joint_names[i]}"
        if model.joint_types[i] == "prismatic":
            geom = mg.Box((1.6 * size, 1.6 * size, 3.0 * size))
            pose = frames[:, i + axis_frame]
        else:
            geom = mg.Cylinder(3.0 * size, 1.2 * size)
            pose = frames[:, i + axis_frame] @ _Y_TO_Z
        out.objects[path] = mg.Mesh(geom, mat)
        out.poses[path] = pose
    if triads:
        scale = max(4.0 * size, 0.05)
        for name, pose in (("frames/base", frames[:, 0]), ("frames/tool", tool)):
            out.objects[name] = mg.triad(scale)
            out.poses[name] = pose
    return out


@dataclass(frozen=True, eq=False)
class DHTree:
    """Several DH chains of one robot drawn together (a head and an arm, two arms).

    Attributes:
        chains: ``(name, model, parent)`` per chain: ``parent`` None for a chain whose world
            is the robot's (the main chain, a sensor branch), else the name of the chain
            whose tool it hangs from (a branch on a trunk). The columns of ``q`` hold the
            chains' joints in this order.
    """

    chains: tuple[tuple[str, DHModel, str | None], ...]

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Every chain's joints, in the order of :attr:`chains`."""
        return tuple(n for _, m, _ in self.chains for n in m.joint_names)


def _tree_drawing(tree: DHTree, q: FloatArray | None, rgba: RGBA, *, triads: bool) -> _Drawing:
    """Each chain's cylinders, moved by the tool of the chain it hangs from."""
    M = 1 if q is None else q.shape[0]
    out = _Drawing()
    tools: dict[str, FloatArray] = {}
    start = 0
    for name, model, parent in tree.chains:
        n = model.n_joints
        qq = np.zeros((M, n)) if q is None else as_configurations(model, q[:, start : start + n])
        start += n
        prefix = tools.get(parent) if parent is not None else None
        drawing = _dh_drawing(model, qq, rgba, triads=triads)
        tool = forward_kinematics(model, qq).transforms()
        if prefix is not None:
            tool = prefix @ tool
        tools[name] = tool
        for path, obj in drawing.objects.items():
            key = f"{name or 'main'}/{path}"
            out.objects[key] = obj
            poses = drawing.poses[path]
            out.poses[key] = poses if prefix is None else prefix @ poses
    return out


def _bvh_mesh(geom: Any, max_faces: int | None = None) -> Any:
    """Triangle mesh (meshcat) of a coal BVH model, simplified to ``max_faces`` if given."""
    vertices = np.asarray(geom.vertices(), dtype=np.float64)
    tri = geom.tri_indices
    faces = np.array([[t[0], t[1], t[2]] for t in map(tri, range(geom.num_tris))], dtype=np.int64)
    if max_faces is not None:
        vertices, faces = simplified(vertices, faces, max_faces)
    return mesh_geometry(vertices, faces)


def _n_triangles(obj: Any) -> int:
    """The triangles of a GeometryObject's mesh (0 for a primitive)."""
    return int(getattr(obj.geometry, "num_tris", 0) or 0)


def _face_budgets(objs: Sequence[Any], max_triangles: int | None) -> list[int | None]:
    """Per geometry, its share of ``max_triangles`` (by its triangle count); None: as it is."""
    counts = [_n_triangles(o) for o in objs]
    total = sum(counts)
    if max_triangles is None or total <= max_triangles:
        return [None] * len(objs)
    return [max(MIN_MESH_FACES, int(max_triangles * n / total)) if n else None for n in counts]


def _geometry_of(obj: Any, max_faces: int | None = None) -> Any | None:
    """The meshcat geometry of a Pinocchio GeometryObject, or None (with a log line).

    ``max_faces``: a mesh is simplified to at most that many triangles.
    """
    mg = _import_meshcat().geometry
    try:
        import coal
    except ImportError:  # pragma: no cover - pin ships coal
        coal = None
    g = obj.geometry
    if coal is not None:
        if isinstance(g, coal.BVHModelBase):
            return _bvh_mesh(g, max_faces)
        if isinstance(g, coal.Box):
            return mg.Box(tuple(2.0 * np.asarray(g.halfSide)))
        if isinstance(g, coal.Sphere):
            return mg.Sphere(float(g.radius))
        if isinstance(g, (coal.Cylinder, coal.Capsule)):
            return _RotatedCylinder(2.0 * float(g.halfLength), float(g.radius))
    mesh_path = str(getattr(obj, "meshPath", ""))
    if mesh_path.lower().endswith(".stl"):
        return mg.StlMeshGeometry.from_file(mesh_path)
    if mesh_path.lower().endswith(".obj"):
        return mg.ObjMeshGeometry.from_file(mesh_path)
    logger.warning("geometry %r (%s) cannot be drawn; skipped", obj.name, type(g).__name__)
    return None


def _rotated_cylinder_class() -> Any:
    mg = _import_meshcat().geometry

    class RotatedCylinder(mg.Cylinder):  # type: ignore[misc, name-defined]
        """A cylinder along z (coal's convention) instead of three.js's y."""

        def intrinsic_transform(self) -> FloatArray:
            return _Y_TO_Z

    return RotatedCylinder


def _RotatedCylinder(height: float, radius: float) -> Any:  # noqa: N802 - a factory
    return _rotated_cylinder_class()(height, radius)


@dataclass(frozen=True, eq=False)
class SceneRobot:
    """A robot with its meshes, for a scene.

    A Pinocchio model, its visual geometry, and the joints of the calibrated chain.

    Attributes:
        model: The ``pinocchio.Model`` of the whole URDF (world = the URDF root).
        visual_model: Its visual ``pinocchio.GeometryModel``.
        joint_names: The URDF joints that the columns of ``q`` hold, in order (the chain's
            moving joints); the model's other joints stay at their neutral values.
        source: Where the robot came from, for messages.
    """

    model: Any
    visual_model: Any
    joint_names: tuple[str, ...]
    source: str = ""


def _pin_configurations(
    pin_model: Any, q: FloatArray, label: str, joint_names: Sequence[str] | None = None
) -> FloatArray:
    """(M, nq) Pinocchio configurations of joint values ``q`` (M, n).

    With ``joint_names`` the columns of ``q`` are those joints (continuous ones written as
    ``(cos q, sin q)``, as :meth:`~kalibrot_pin.urdf.URDFChain.pinocchio_configuration`
    does); without, a ``q`` of ``nq`` columns is a configuration as it stands, and a shorter
    one holds the values of the model's first joints, in order. Other joints are neutral.
    """
    import pinocchio as pin

    nq = int(pin_model.nq)
    full = np.tile(pin.neutral(pin_model), (q.shape[0], 1))
    if joint_names is None:
        if q.shape[1] == nq:
            return q.copy()
        joint_names = [str(pin_model.names[j]) for j in range(1, pin_model.njoints)]
        joint_names = joint_names[: q.shape[1]]
    names = list(joint_names)
    if len(names) != q.shape[1]:
        raise DatasetError(
            f"`q` has {q.shape[1]} columns but the {label} robot names {len(names)} joints"
        )
    for c, name in enumerate(names):
        if not pin_model.existJointName(name):
            raise ModelError(f"joint {name!r} of `q` is not a joint of the {label} Pinocchio model")
        joint = pin_model.joints[pin_model.getJointId(name)]
        iq, jnq, jnv = int(joint.idx_q), int(joint.nq), int(joint.nv)
        if jnq == 1:
            full[:, iq] = q[:, c]
        elif jnq == 2 and jnv == 1:  # continuous (revolute unbounded): cos, sin
            full[:, iq] = np.cos(q[:, c])
            full[:, iq + 1] = np.sin(q[:, c])
        else:
            raise ModelError(
                f"joint {name!r} of the {label} Pinocchio model has {jnq} configuration "
                "values; only 1-DOF joints can take a column of `q`"
            )
    return full


def _mesh_key(geom_model: Any, j: int, obj: Any) -> tuple[Any, ...]:
    """Cache key of a geometry's drawing: its mesh file and scale, else the object."""
    path = str(getattr(obj, "meshPath", ""))
    if path and path != "BOX" and not path.startswith("SPHERE") and "." in path:
        return (path, tuple(float(v) for v in np.asarray(obj.meshScale).reshape(-1)))
    return (id(geom_model), j)


def _pin_objects(
    out: _Drawing,
    geom_model: Any,
    rgba: RGBA,
    cache: dict[tuple[Any, ...], Any],
    max_triangles: int | None,
) -> list[str | None]:
    """The meshcat objects of a visual model into ``out``; per geometry its path (or None).

    A geometry is built once per mesh file, scale and triangle budget (``cache``).
    """
    mg = _import_meshcat().geometry
    mat = _material(rgba)
    objs = list(geom_model.geometryObjects)
    budgets = _face_budgets(objs, max_triangles)
    out.simplified = any(b is not None for b in budgets)
    paths: list[str | None] = []
    for j, obj in enumerate(objs):
        key = (*_mesh_key(geom_model, j, obj), budgets[j])  # geom_model outlives the call
        geom = cache.get(key)
        if geom is None:
            geom = _geometry_of(obj, budgets[j])
            cache[key] = geom
        path = f"visuals/{obj.name}"
        paths.append(path if geom is not None else None)
        if geom is not None:
            out.objects[path] = mg.Mesh(geom, mat)
    return paths


def _pin_drawing(
    pin_model: Any,
    geom_model: Any,
    q: FloatArray,
    rgba: RGBA,
    label: str,
    cache: dict[tuple[Any, ...], Any],
    joint_names: Sequence[str] | None = None,
    max_triangles: int | None = None,
) -> _Drawing:
    """Meshes of a Pinocchio visual model at each configuration (one FK per configuration).

    ``max_triangles``: the robot's meshes simplified to about that many triangles in all.
    """
    import pinocchio as pin

    qq = _pin_configurations(pin_model, q, label, joint_names)
    data = pin_model.createData()
    gdata = pin.GeometryData(geom_model)
    out = _Drawing()
    objs = list(geom_model.geometryObjects)
    paths = _pin_objects(out, geom_model, rgba, cache, max_triangles)
    scales = [np.asarray(obj.meshScale, dtype=float) for obj in objs]
    poses = np.zeros((len(objs), qq.shape[0], 4, 4))
    for m in range(qq.shape[0]):  # Pinocchio has no batched FK; M is small (frames shown)
        pin.forwardKinematics(pin_model, data, qq[m])
        pin.updateGeometryPlacements(pin_model, data, geom_model, gdata)
        for j in range(len(objs)):
            poses[j, m] = gdata.oMg[j].homogeneous
    for j, node in enumerate(paths):
        if node is not None:
            P = poses[j].copy()
            P[:, :3, :3] = P[:, :3, :3] * scales[j][None, None, :]
            out.poses[node] = P
    return out


def _robot_drawing(
    robot: Any,
    q: FloatArray | None,
    rgba: RGBA,
    label: str,
    *,
    triads: bool,
    cache: dict[tuple[Any, ...], Any],
    joint_names: Sequence[str] | None = None,
    max_triangles: int | None = None,
) -> _Drawing:
    """The drawing of one robot.

    ``joint_names`` name the columns of ``q`` (a :class:`SceneRobot` names them itself);
    ``max_triangles`` simplifies a robot's meshes to about that many triangles.
    """
    if isinstance(robot, DHModel):
        qq = np.zeros((1, robot.n_joints)) if q is None else as_configurations(robot, q)
        return _dh_drawing(robot, qq, rgba, triads=triads)
    if isinstance(robot, DHTree):
        qa = None if q is None else np.atleast_2d(np.asarray(q, dtype=float))
        return _tree_drawing(robot, qa, rgba, triads=triads)
    pair = _as_pinocchio_pair(robot, label)
    names = _pin_joint_names(robot, pair[0], joint_names)
    qa = _pin_joint_values(q, names, int(pair[0].nq), label)
    return _pin_drawing(pair[0], pair[1], qa, rgba, label, cache, names, max_triangles)


def _pin_joint_names(
    robot: Any, model: Any, joint_names: Sequence[str] | None
) -> Sequence[str] | None:
    """The joints the columns of ``q`` are (None: the columns by position).

    A :class:`SceneRobot`'s own; the data's ``joint_names`` when the Pinocchio model has
    them all.
    """
    if isinstance(robot, SceneRobot):
        return robot.joint_names
    if joint_names is not None and not all(model.existJointName(n) for n in joint_names):
        return None  # the data's names are not this model's: columns by position
    return joint_names


def _pin_joint_values(
    q: FloatArray | None, joint_names: Sequence[str] | None, nq: int, label: str
) -> FloatArray:
    """The joint values (M, n) for a Pinocchio robot, checked (None: one zero configuration)."""
    if q is None:
        return np.zeros((1, len(joint_names))) if joint_names is not None else np.zeros((1, 0))
    qa = np.atleast_2d(np.asarray(q, dtype=float))
    if qa.ndim != 2 or not np.all(np.isfinite(qa)):
        raise DatasetError(f"`q` must be a finite (M, nq) array, got shape {qa.shape}")
    if joint_names is None and qa.shape[1] > nq:
        raise DatasetError(
            f"`q` has {qa.shape[1]} columns but the {label} Pinocchio model has nq = {nq}"
        )
    return qa


def _as_pinocchio_pair(robot: Any, label: str) -> tuple[Any, Any]:
    if isinstance(robot, tuple) and len(robot) == 2:
        pair = robot
    elif hasattr(robot, "model") and hasattr(robot, "visual_model"):
        pair = (robot.model, robot.visual_model)
    else:
        raise ModelError(
            f"`{label}` must be a DHModel, a SceneRobot, a (pinocchio.Model, "
            "pinocchio.GeometryModel) pair or an object with `model` and `visual_model` "
            f"attributes, got {type(robot).__name__}"
        )
    if not hasattr(pair[0], "nq") or not hasattr(pair[1], "geometryObjects"):
        raise ModelError(
            f"`{label}` pair must be (pinocchio.Model, pinocchio.GeometryModel), got "
            f"({type(pair[0]).__name__}, {type(pair[1]).__name__})"
        )
    return pair


def _scene_robot(
    chain: Any, loader: Any, dirs: Sequence[str], joints: Sequence[str] = ()
) -> SceneRobot:
    """The :class:`SceneRobot` of a URDF chain (meshes through the shared ``loader``)."""
    import pinocchio as pin

    from kalibrot_pin.exceptions import URDFError

    source = chain.source
    try:
        model = pin.buildModelFromXML(chain.urdf_text)
        search = [*dict.fromkeys([*chain.package_dirs, *dirs])]
        if chain.urdf_path is not None:
            search.append(str(chain.urdf_path.parent))
        visual = pin.buildGeomFromUrdfString(
            model,
            chain.urdf_text,
            pin.GeometryType.VISUAL,
            package_dirs=search,
            mesh_loader=loader,
        )
    except (RuntimeError, ValueError) as err:
        raise URDFError(f"{source}: cannot load the visual geometry: {err}") from err
    if not len(visual.geometryObjects):
        raise URDFError(f"{source} has no visual geometry")
    return SceneRobot(model, visual, tuple(chain.joint_names) + tuple(joints), source)


def urdf_scene_robots(
    chain: Any,
    calibrated: Any | None = None,
    *,
    package_dirs: Sequence[str] = (),
    others: Sequence[tuple[Any, ...]] = (),
    meshes: bool = True,
) -> tuple[Any, Any]:
    """The nominal and the calibrated robot of a URDF chain, with their meshes, for a scene.

    Args:
        chain: The :class:`~kalibrot_pin.urdf.URDFChain` the calibration started from.
        calibrated: The calibrated DH model (``chain.model``'s parametrisation), the
            :class:`~kalibrot_pin.urdf.URDFChain` of a calibrated URDF file, or None (the
            nominal robot only: the second robot returned is None).
        package_dirs: More directories resolving ``package://`` mesh paths (the chains'
            own and their URDFs' folders are searched too).
        others: The other chains of a tree and their calibrated models, ``(chain, model)``
            each, as :func:`~kalibrot_pin.urdf.calibrated_urdf_text` takes them (a head
            camera's branch, the arms on a torso): patched into the calibrated robot, and
            their joints are columns of ``q`` after the chain's.
        meshes: False: the DH cylinders (of every chain) without trying the meshes.

    Returns:
        Two :class:`SceneRobot`: the original URDF and the calibrated one (for a DH model,
        :func:`~kalibrot_pin.urdf.export.calibrated_urdf_text`, built from text: nothing is
        written); the meshes are loaded once for both. When the URDF has no visual
        geometry or its meshes cannot be found, the two DH models instead (drawn as
        cylinders), with a :class:`~kalibrot_pin.exceptions.KalibrotWarning` that says so.
    """
    import dataclasses
    import warnings

    from kalibrot_pin.exceptions import KalibrotWarning, URDFError
    from kalibrot_pin.urdf import calibrated_urdf_text

    if calibrated is None or isinstance(calibrated, DHModel):
        cal_model, cal_chain = calibrated, None
    else:
        cal_model, cal_chain = calibrated.model, calibrated
    if not meshes:
        return _cylinders(chain, cal_model, others)
    try:
        if cal_chain is None and cal_model is not None:
            text = calibrated_urdf_text(chain, cal_model, others=[o[:2] for o in others])
            cal_chain = dataclasses.replace(chain, urdf_text=text)
        robots = _mesh_robots(chain, cal_chain, package_dirs, others)
    except (ImportError, URDFError, OSError, RuntimeError, ValueError) as err:
        warnings.warn(
            f"meshes unavailable, drawing the robots as cylinders: {err}",
            KalibrotWarning,
            stacklevel=2,
        )
        return _cylinders(chain, cal_model, others)
    return robots


def _mesh_robots(
    chain: Any, cal_chain: Any, package_dirs: Sequence[str], others: Sequence[tuple[Any, ...]]
) -> tuple[SceneRobot, SceneRobot | None]:
    """The :class:`SceneRobot` of the nominal and the calibrated URDF (meshes loaded once)."""
    import coal

    loader = coal.CachedMeshLoader()
    dirs = [str(d) for d in package_dirs]
    joints = [n for o in others for n in o[0].joint_names]
    nominal = _scene_robot(chain, loader, dirs, joints)
    return nominal, None if cal_chain is None else _scene_robot(cal_chain, loader, dirs, joints)


def _cylinders(chain: Any, cal_model: Any, others: Sequence[tuple[Any, ...]]) -> tuple[Any, Any]:
    """The DH models (a :class:`DHTree` with ``others``) of the nominal and calibrated robot."""
    if not others:
        return chain.model, cal_model
    return _dh_tree(chain, chain.model, [(o[0], o[0].model) for o in others]), (
        None if cal_model is None else _dh_tree(chain, cal_model, [(o[0], o[1]) for o in others])
    )


def _dh_tree(main: Any, model: DHModel, others: Sequence[tuple[Any, DHModel]]) -> DHTree:
    """The cylinders of a tree: branches whose world is the main tip hang from its tool."""
    chains: list[tuple[str, DHModel, str | None]] = [("", model, None)]
    for other, m in others:
        hangs = other.root_link == main.tip_link and other.base_link == main.tip_link
        chains.append((other.tip, m, "" if hangs else None))
    return DHTree(tuple(chains))

"""3-D view of a calibration in meshcat: nominal and calibrated robots, measured points.

A scene holds two robots under two root nodes, ``/meshcat/nominal`` (grey,
semi-transparent) and ``/meshcat/calibrated`` (solid orange), plus, under
``/meshcat/measurements``, the measured points (green), the points the calibrated model
predicts (purple), red error segments between them and a triad for the measurement
frame. With several configurations the robots step through them as a meshcat
animation (the "Animations" folder of the page's controls plays it or scrubs through it).

A robot is either a :class:`~kalibrot_pin.dh.DHModel`, drawn with simple geometry
(cylinders between the DH frame origins, one cylinder per revolute joint axis, a box
per prismatic joint), or a ``(pinocchio.Model, pinocchio.GeometryModel)`` pair, e.g.
from ``pinocchio.buildModelsFromUrdf(path, package_dirs=..., geometry_types=VISUAL)``;
any object with ``model`` and ``visual_model`` attributes (a ``RobotWrapper``) works too.
Meshes are sent as triangle soups (the collision BVH Pinocchio loaded), because meshcat
ignores the colour of a ``.dae`` file: that is how both robots get their own colour.

The scene is built in process, without a server: :meth:`CalibrationScene.html` writes a
self-contained page (three.js and the meshes inlined, works offline), and
:meth:`CalibrationScene.serve` starts a meshcat server and replays the scene into it.

Frames: the robots' world frame is the scene frame. Measured and predicted points are
given in the **measurement frame**, whose pose in the world frame is
``measurement_frame`` (``T_world_measurement``, identity by default, i.e. when the
models' base transforms are already expressed in the measurement frame).
"""

from __future__ import annotations

import base64
import contextlib
import html as html_lib
import io
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin import _se3
from kalibrot_pin._io import write_text_atomic
from kalibrot_pin.dh import DHModel
from kalibrot_pin.exceptions import DatasetError, ModelError, OutputError
from kalibrot_pin.kinematics import as_configurations, forward_kinematics

FloatArray = NDArray[np.float64]
RGBA = tuple[float, float, float, float]
logger = logging.getLogger(__name__)

NOMINAL_COLOR: RGBA = (0.62, 0.64, 0.68, 0.45)
CALIBRATED_COLOR: RGBA = (1.0, 0.5, 0.05, 1.0)
MEASURED_COLOR: RGBA = (0.1, 0.7, 0.2, 1.0)
PREDICTED_COLOR: RGBA = (0.6, 0.2, 0.8, 1.0)
ERROR_COLOR: RGBA = (0.85, 0.1, 0.1, 1.0)
ROOT = ("meshcat",)
MAX_SPHERES = 5000
_INSTALL_HINT = "the 3-D view needs meshcat: pip install 'meshcat>=0.3.2'"


def _import_meshcat() -> Any:
    try:
        import meshcat
        import meshcat.geometry  # noqa: F401
    except ImportError as err:  # pragma: no cover - meshcat is a core dependency
        raise ImportError(_INSTALL_HINT) from err
    return meshcat


def _hex(rgba: Sequence[float]) -> int:
    r, g, b = (int(round(255 * min(max(float(c), 0.0), 1.0))) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


def _material(rgba: Sequence[float], kind: str = "phong") -> Any:
    mg = _import_meshcat().geometry
    opts: dict[str, Any] = {"color": _hex(rgba)}
    if len(rgba) > 3 and float(rgba[3]) < 1.0:
        opts.update(transparent=True, opacity=float(rgba[3]))
    if kind == "line":
        return mg.LineBasicMaterial(**opts, linewidth=2)
    return mg.MeshPhongMaterial(**opts)


def _check_rgba(value: Sequence[float], name: str) -> RGBA:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 3:
        arr = np.append(arr, 1.0)
    if arr.size != 4 or np.any(arr < 0.0) or np.any(arr > 1.0):
        raise ModelError(
            f"`{name}` must be an RGB or RGBA tuple of values in [0, 1], got {value!r}"
        )
    return (float(arr[0]), float(arr[1]), float(arr[2]), float(arr[3]))


# --------------------------------------------------------------------------- geometry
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


_Y_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


@dataclass
class _Drawing:
    """Objects of one robot (relative path -> meshcat object) and their world poses."""

    objects: dict[str, Any] = field(default_factory=dict)
    poses: dict[str, FloatArray] = field(default_factory=dict)  # path -> (M, 4, 4)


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


def _vertex_normals(vertices: NDArray[Any], faces: NDArray[np.uint32]) -> NDArray[np.float32]:
    """Area-weighted unit vertex normals (V, 3) of a triangle mesh."""
    v = vertices.astype(np.float64)
    face_n = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    normals = np.zeros_like(v)
    for k in range(3):
        np.add.at(normals, faces[:, k], face_n)
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    return (normals / np.where(norm > 0, norm, 1.0)).astype(np.float32)


def _mesh_geometry(vertices: NDArray[Any], faces: NDArray[np.uint32]) -> Any:
    """A meshcat BufferGeometry with positions, vertex normals (for shading) and an index."""
    mg = _import_meshcat().geometry

    class ShadedMesh(mg.TriangularMeshGeometry):  # type: ignore[misc, name-defined]
        """Triangle mesh that also sends vertex normals (meshcat's sends none: flat black)."""

        def lower(self, object_data: Any) -> dict[str, Any]:
            out = super().lower(object_data)
            normals = _vertex_normals(self.vertices, self.faces)
            out["data"]["attributes"]["normal"] = mg.pack_numpy_array(normals.T)
            return out

    return ShadedMesh(vertices, faces)


def _unit_sphere(n_lon: int = 10, n_lat: int = 6) -> tuple[FloatArray, NDArray[np.uint32]]:
    """A low-poly UV sphere of radius 1: vertices (V, 3) and faces (F, 3)."""
    lat = np.linspace(0.0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0.0, 2.0 * np.pi, n_lon, endpoint=False)
    ring = np.stack(
        [np.outer(np.sin(lat), np.cos(lon)), np.outer(np.sin(lat), np.sin(lon))], axis=-1
    )
    z = np.repeat(np.cos(lat)[:, None], n_lon, axis=1)
    body = np.concatenate([ring, z[..., None]], axis=-1).reshape(-1, 3)
    vertices = np.vstack([[0.0, 0.0, 1.0], body, [0.0, 0.0, -1.0]])
    faces = []
    last = len(vertices) - 1
    for j in range(n_lon):
        k = (j + 1) % n_lon
        faces.append([0, 1 + j, 1 + k])
        base = 1 + (n_lat - 2) * n_lon
        faces.append([last, base + k, base + j])
        for i in range(n_lat - 2):
            a, b = 1 + i * n_lon + j, 1 + i * n_lon + k
            c, d = a + n_lon, b + n_lon
            faces += [[a, c, b], [b, c, d]]
    return vertices, np.array(faces, dtype=np.uint32)


def _spheres_mesh(centers: FloatArray, radius: float) -> Any:
    """One triangle mesh holding a small sphere [m] at each of ``centers`` (N, 3)."""
    v, f = _unit_sphere()
    verts = (centers[:, None, :] + radius * v[None]).reshape(-1, 3)
    faces = f[None] + (len(v) * np.arange(len(centers), dtype=np.uint32))[:, None, None]
    return _mesh_geometry(verts.astype(np.float32), faces.reshape(-1, 3).astype(np.uint32))


def _bvh_mesh(geom: Any) -> Any:
    """Triangle mesh (meshcat) of a coal BVH model (vertices float32, faces uint32)."""
    vertices = np.asarray(geom.vertices(), dtype=np.float32)
    tri = geom.tri_indices
    faces = np.array([[t[0], t[1], t[2]] for t in map(tri, range(geom.num_tris))], dtype=np.uint32)
    return _mesh_geometry(vertices, faces)


def _geometry_of(obj: Any) -> Any | None:
    """The meshcat geometry of a Pinocchio GeometryObject, or None (with a log line)."""
    mg = _import_meshcat().geometry
    try:
        import coal
    except ImportError:  # pragma: no cover - pin ships coal
        coal = None
    g = obj.geometry
    if coal is not None:
        if isinstance(g, coal.BVHModelBase):
            return _bvh_mesh(g)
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


def _pin_configurations(pin_model: Any, q: FloatArray, label: str) -> FloatArray:
    """(M, nq) configurations; a q with fewer columns fills the first ones (rest neutral)."""
    import pinocchio as pin

    nq = int(pin_model.nq)
    if q.shape[1] > nq:
        raise DatasetError(
            f"`q` has {q.shape[1]} columns but the {label} Pinocchio model has nq = {nq}"
        )
    full = np.tile(pin.neutral(pin_model), (q.shape[0], 1))
    full[:, : q.shape[1]] = q
    return full


def _pin_drawing(
    pin_model: Any,
    geom_model: Any,
    q: FloatArray,
    rgba: RGBA,
    label: str,
    cache: dict[tuple[int, int], Any],
) -> _Drawing:
    """Meshes of a Pinocchio visual model at each configuration (one FK per configuration)."""
    import pinocchio as pin

    qq = _pin_configurations(pin_model, q, label)
    data = pin_model.createData()
    gdata = pin.GeometryData(geom_model)
    mg = _import_meshcat().geometry
    mat = _material(rgba)
    out = _Drawing()
    objs = list(geom_model.geometryObjects)
    paths: list[str | None] = []
    for j, obj in enumerate(objs):
        key = (id(geom_model), j)  # geom_model outlives the call; obj.geometry ids do not
        geom = cache.get(key)
        if geom is None:
            geom = _geometry_of(obj)
            cache[key] = geom
        path = f"visuals/{obj.name}"
        paths.append(path if geom is not None else None)
        if geom is not None:
            out.objects[path] = mg.Mesh(geom, mat)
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
    cache: dict[tuple[int, int], Any],
) -> _Drawing:
    if isinstance(robot, DHModel):
        qq = np.zeros((1, robot.n_joints)) if q is None else as_configurations(robot, q)
        return _dh_drawing(robot, qq, rgba, triads=triads)
    pair = _as_pinocchio_pair(robot, label)
    qa = np.zeros((1, 0)) if q is None else np.atleast_2d(np.asarray(q, dtype=float))
    if qa.ndim != 2 or not np.all(np.isfinite(qa)):
        raise DatasetError(f"`q` must be a finite (M, nq) array, got shape {qa.shape}")
    return _pin_drawing(pair[0], pair[1], qa, rgba, label, cache)


def _as_pinocchio_pair(robot: Any, label: str) -> tuple[Any, Any]:
    if isinstance(robot, tuple) and len(robot) == 2:
        pair = robot
    elif hasattr(robot, "model") and hasattr(robot, "visual_model"):
        pair = (robot.model, robot.visual_model)
    else:
        raise ModelError(
            f"`{label}` must be a DHModel, a (pinocchio.Model, pinocchio.GeometryModel) pair or "
            f"an object with `model` and `visual_model` attributes, got {type(robot).__name__}"
        )
    if not hasattr(pair[0], "nq") or not hasattr(pair[1], "geometryObjects"):
        raise ModelError(
            f"`{label}` pair must be (pinocchio.Model, pinocchio.GeometryModel), got "
            f"({type(pair[0]).__name__}, {type(pair[1]).__name__})"
        )
    return pair


# --------------------------------------------------------------------------- points
def _as_points(value: Any, name: str) -> FloatArray | None:
    if value is None:
        return None
    pts = getattr(value, "points", value)
    try:
        arr = np.array(pts, dtype=float)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"`{name}` must be a numeric (M, K, 3) or (M, 3) array: {err}") from err
    if arr.ndim == 2 and arr.shape[1] == 3:
        arr = arr[:, None, :]
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise DatasetError(f"`{name}` must have shape (M, K, 3) or (M, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        r = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise DatasetError(f"`{name}` sample {r}: point is not finite")
    return arr


def _check_frame(T: ArrayLike | None, name: str) -> FloatArray:
    if T is None:
        return np.eye(4)
    arr = np.array(T, dtype=float)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise ModelError(f"`{name}` must be a finite (4, 4) transform, got shape {arr.shape}")
    R = arr[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or not np.allclose(arr[3], [0, 0, 0, 1]):
        raise ModelError(f"`{name}` is not a rigid transform")
    return arr


def _pose_keys(T: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Position (M, 3), quaternion (M, 4) xyzw and scale (M, 3) of (M, 4, 4) transforms."""
    scale = np.linalg.norm(T[:, :3, :3], axis=1)
    R = T[:, :3, :3] / np.where(scale > 0, scale, 1.0)[:, None, :]
    return T[:, :3, 3], _se3.quat_from_matrix(R), scale


# --------------------------------------------------------------------------- the scene
@dataclass
class _Command:
    kind: str
    path: str
    data: bytes


def _pack(command: dict[str, Any]) -> _Command:
    import umsgpack

    return _Command(command["type"], command["path"], umsgpack.packb(command))


_HTML = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; font-family: sans-serif; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#kalibrot-legend {{ position: absolute; left: 10px; top: 10px; background: rgba(255,255,255,0.85);
  padding: 6px 10px; border-radius: 4px; font-size: 13px; line-height: 1.5; }}
#kalibrot-legend span {{ display: inline-block; width: 12px; height: 12px; margin-right: 6px;
  vertical-align: middle; border: 1px solid #555; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="kalibrot-legend"><b>{title}</b><br>{legend}</div>
<script>
{mainjs}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var kalibrotCommands = [
{commands}
];
kalibrotCommands.forEach(function (b64) {{
  var raw = atob(b64);
  var bytes = new Uint8Array(raw.length);
  for (var i = 0; i < raw.length; i++) {{ bytes[i] = raw.charCodeAt(i); }}
  viewer.handle_command_bytearray(bytes);
}});
document.body.setAttribute("data-kalibrot-commands", String(kalibrotCommands.length));
</script>
</body>
</html>
"""


@dataclass
class CalibrationScene:
    """A recorded meshcat scene: replay it into a live viewer or write it as a static page.

    Build it with :func:`show_calibration`. ``commands`` are the meshcat commands in order
    (msgpack-encoded as the meshcat server stores them); ``legend`` maps labels to RGBA
    colours for the page's legend; ``n_frames`` is the number of configurations shown.
    """

    commands: list[_Command]
    legend: dict[str, RGBA]
    n_frames: int
    title: str = "kalibrot-pin calibration"

    def html(self) -> str:
        """A self-contained HTML page (three.js and meshes inlined; works offline)."""
        from meshcat.servers.zmqserver import VIEWER_ROOT

        mainjs = Path(VIEWER_ROOT, "main.min.js").read_text(encoding="utf-8")
        commands = ",\n".join(
            '"' + base64.b64encode(c.data).decode("ascii") + '"' for c in self.commands
        )
        legend = "<br>".join(
            f'<span style="background:#{_hex(rgba):06x};opacity:{max(rgba[3], 0.5):.2f}">'
            f"</span>{html_lib.escape(label)}"
            for label, rgba in self.legend.items()
        )
        return _HTML.format(
            title=html_lib.escape(self.title), legend=legend, mainjs=mainjs, commands=commands
        )

    def write_html(self, path: str | os.PathLike[str], *, force: bool = False) -> Path:
        """Write :meth:`html` atomically to ``path`` (refuses to overwrite unless ``force``)."""
        return write_text_atomic(path, self.html(), force=force)

    def replay(self, visualizer: Any) -> None:
        """Send every command to a connected ``meshcat.Visualizer`` (its window's zmq socket)."""
        sock = visualizer.window.zmq_socket
        for c in self.commands:
            sock.send_multipart([c.kind.encode("utf-8"), c.path.encode("utf-8"), c.data])
            sock.recv()

    def serve(self, *, open: bool = False, zmq_url: str | None = None) -> LiveViewer:  # noqa: A002
        """Start a meshcat server (or connect to ``zmq_url``) and show the scene there.

        Args:
            open: Open the page in the default web browser (False: only return the URL).
            zmq_url: Connect to a running ``meshcat-server`` instead of starting one.

        Returns:
            A :class:`LiveViewer` (``.url``; call ``.close()`` or use it as a context manager).
        """
        meshcat = _import_meshcat()
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL
            vis = meshcat.Visualizer(zmq_url=zmq_url)
        viewer = LiveViewer(visualizer=vis, url=str(vis.url()))
        try:
            self.replay(vis)
        except BaseException:
            viewer.close()
            raise
        if open:
            vis.open()
        return viewer


@dataclass
class LiveViewer:
    """A running meshcat viewer: ``url`` to open in a browser, ``close()`` to stop the server."""

    visualizer: Any
    url: str

    def close(self) -> None:
        """Close the zmq socket and stop the server subprocess this process started (if any)."""
        window = self.visualizer.window
        with contextlib.suppress(Exception):
            window.zmq_socket.close(linger=0)
        proc = getattr(window, "server_proc", None)
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except Exception:  # pragma: no cover - a stuck server
                proc.kill()
                proc.wait(timeout=5)
        if proc is not None:
            for stream in (proc.stdout, proc.stderr):
                if stream is not None:
                    stream.close()

    def __enter__(self) -> LiveViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def show_calibration(
    nominal: Any,
    calibrated: Any | None = None,
    *,
    q: ArrayLike | None = None,
    measured: Any | None = None,
    predicted: ArrayLike | None = None,
    measurement_frame: ArrayLike | None = None,
    nominal_color: Sequence[float] = NOMINAL_COLOR,
    calibrated_color: Sequence[float] = CALIBRATED_COLOR,
    max_frames: int = 60,
    fps: float = 2.0,
    play: bool = False,
    frame_triads: bool = True,
    background: Sequence[float] | None = (1.0, 1.0, 1.0),
    camera: ArrayLike | None = None,
    center_view: bool = True,
    grid: bool = False,
    title: str = "kalibrot-pin calibration",
) -> CalibrationScene:
    """Build the scene of a calibration: two robots, measured and predicted points.

    Args:
        nominal: The nominal robot: a :class:`DHModel`, a ``(pinocchio.Model,
            pinocchio.GeometryModel)`` pair or an object with ``model`` / ``visual_model``.
        calibrated: The calibrated robot (same kinds), or None to show only ``nominal``.
        q: Joint values, shape (M, n) or (n,) [rad, m]. For a Pinocchio model with more
            configuration entries (``nq``, e.g. Panda's fingers) the missing trailing ones
            take their neutral values. Default: ``measured.q`` if ``measured`` is a
            :class:`~kalibrot_pin.measurements.MeasurementSet`, else the zero configuration.
        measured: Measured points in the measurement frame, shape (M, K, 3) or (M, 3) [m],
            or a ``MeasurementSet`` (its ``points``).
        predicted: Points the calibrated model predicts, same shape as ``measured`` [m], in
            the measurement frame; red segments join each measured point to its prediction.
        measurement_frame: ``T_world_measurement`` (4, 4): pose of the measurement frame in
            the robots' world frame, drawn as a triad. Default identity.
        nominal_color: RGBA in [0, 1] of the nominal robot (default grey, alpha 0.45).
        calibrated_color: RGBA of the calibrated robot (default solid orange).
        max_frames: At most this many configurations are animated (evenly sub-sampled).
        fps: Configurations per second of the animation.
        play: Start the animation when the page opens (otherwise scrub it in the controls).
        frame_triads: Draw base and tool triads of DH robots.
        background: RGB of the page background (None: meshcat's default gradient).
        camera: Camera position [m] relative to the view centre (meshcat 0.3 orbits about
            the origin). Default: in front of and above the scene, framing it.
        center_view: Shift the whole scene (robots, points and grid, by one transform on
            ``/meshcat``) so that the middle of its bounding box is at the orbit centre.
        grid: Show meshcat's ground grid (hidden by default: it renders poorly on white).
        title: Title of the page and of its legend.

    Returns:
        A :class:`CalibrationScene` (``.html()``, ``.write_html(path)``, ``.serve()``).

    Raises:
        ModelError: A robot of an unknown kind, a bad colour or measurement frame.
        DatasetError: Joint values or points of the wrong shape, or not finite.
    """
    ncol = _check_rgba(nominal_color, "nominal_color")
    ccol = _check_rgba(calibrated_color, "calibrated_color")
    Tm = _check_frame(measurement_frame, "measurement_frame")
    if max_frames < 1:
        raise ModelError(f"`max_frames` must be >= 1, got {max_frames}")
    if not fps > 0:
        raise ModelError(f"`fps` must be positive, got {fps}")
    if q is None and measured is not None and hasattr(measured, "q"):
        q = measured.q
    meas = _as_points(measured, "measured")
    pred = _as_points(predicted, "predicted")
    qa = None if q is None else np.atleast_2d(np.asarray(q, dtype=float))
    M = 1 if qa is None else qa.shape[0]
    for arr, name in ((meas, "measured"), (pred, "predicted")):
        if arr is not None and qa is not None and arr.shape[0] != M:
            raise DatasetError(f"`{name}` has {arr.shape[0]} samples but `q` has {M} rows")
    if meas is not None and pred is not None and meas.shape != pred.shape:
        raise DatasetError(
            f"`predicted` has shape {pred.shape} but `measured` has shape {meas.shape}"
        )
    frames_idx = np.unique(np.linspace(0, M - 1, min(M, max_frames)).round().astype(int))
    q_shown = None if qa is None else qa[frames_idx]

    cache: dict[tuple[int, int], Any] = {}
    robots = [("nominal", nominal, ncol)]
    if calibrated is not None:
        robots.append(("calibrated", calibrated, ccol))
    commands: list[_Command] = []
    tracks: dict[str, FloatArray] = {}
    all_poses: list[FloatArray] = []
    mcat = _import_meshcat()
    mg = mcat.geometry
    from meshcat.commands import SetObject, SetProperty, SetTransform
    from meshcat.path import Path as MPath

    def mpath(rel: str) -> Any:
        return MPath((*ROOT, *rel.split("/")))

    for root, robot, rgba in robots:
        drawing = _robot_drawing(robot, q_shown, rgba, root, triads=frame_triads, cache=cache)
        for rel, obj in drawing.objects.items():
            commands.append(_pack(SetObject(obj, path=mpath(f"{root}/{rel}")).lower()))
        for rel, poses in drawing.poses.items():
            all_poses.append(poses)
            p = mpath(f"{root}/{rel}")
            commands.append(_pack(SetTransform(poses[0], p).lower()))
            if poses.shape[0] > 1:
                tracks[p.lower()] = poses

    legend: dict[str, RGBA] = {"nominal": ncol}
    if calibrated is not None:
        legend["calibrated"] = ccol
    scale = 0.01
    if meas is not None or pred is not None:
        ref = meas if meas is not None else pred
        assert ref is not None
        world = ref @ Tm[:3, :3].T + Tm[:3, 3]
        extent = float(np.ptp(world.reshape(-1, 3), axis=0).max()) if world.size else 1.0
        scale = min(max(0.02 * extent, 0.006), 0.04)
    for arr, name, rgba in (
        (meas, "measured", MEASURED_COLOR),
        (pred, "predicted", PREDICTED_COLOR),
    ):
        if arr is None:
            continue
        world = arr.reshape(-1, 3) @ Tm[:3, :3].T + Tm[:3, 3]
        if world.shape[0] <= MAX_SPHERES:
            obj = mg.Mesh(_spheres_mesh(world, 0.5 * scale), _material(rgba))
        else:  # too many for meshes: screen-facing squares
            colors = np.tile(np.array(rgba[:3], dtype=np.float32), (world.shape[0], 1))
            obj = mg.Points(
                mg.PointsGeometry(world.astype(np.float32).T, color=colors.T),
                mg.PointsMaterial(size=scale, color=0xFFFFFF),
            )
        commands.append(_pack(SetObject(obj, path=mpath(f"measurements/{name}")).lower()))
        legend[f"{name} points"] = rgba
    if meas is not None and pred is not None:
        seg = np.stack([meas.reshape(-1, 3), pred.reshape(-1, 3)], axis=1).reshape(-1, 3)
        seg = (seg @ Tm[:3, :3].T + Tm[:3, 3]).astype(np.float32)
        obj = mg.LineSegments(mg.PointsGeometry(seg.T), _material(ERROR_COLOR, "line"))
        commands.append(_pack(SetObject(obj, path=mpath("measurements/errors")).lower()))
        legend["error segments"] = ERROR_COLOR
    if meas is not None and len(frames_idx) > 1:
        current = meas[frames_idx, 0]
        T = np.tile(np.eye(4), (len(frames_idx), 1, 1))
        T[:, :3, 3] = current @ Tm[:3, :3].T + Tm[:3, 3]
        p = mpath("measurements/current")
        commands.append(
            _pack(SetObject(mg.Sphere(1.6 * scale), _material(MEASURED_COLOR), p).lower())
        )
        commands.append(_pack(SetTransform(T[0], p).lower()))
        tracks[p.lower()] = T
    if measurement_frame is not None or meas is not None:
        p = mpath("measurements/frame")
        commands.append(_pack(SetObject(mg.triad(0.15), path=p).lower()))
        commands.append(_pack(SetTransform(Tm, p).lower()))
    positions = [P[:, :3, 3] for P in all_poses]
    if meas is not None:
        positions.append(meas.reshape(-1, 3) @ Tm[:3, :3].T + Tm[:3, 3])
    pts = np.concatenate(positions)
    # meshcat 0.3 orbits about the world origin: shift the scene (and the grid) so that
    # the middle of what is drawn sits there. `scene_shift` is reported in the docs.
    center = np.zeros(3)
    if center_view and pts.size:
        center = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    shift = np.eye(4)
    shift[:3, 3] = -center
    for node in (ROOT, ("Grid",), ("Axes",)):
        commands.append(_pack(SetTransform(shift, MPath(node)).lower()))
    if not grid:
        commands.append(_pack(SetProperty("visible", False, MPath(("Grid",))).lower()))
    if camera is not None:
        cam = np.asarray(camera, dtype=float).reshape(-1)
        if cam.shape != (3,) or not np.all(np.isfinite(cam)):
            raise ModelError(f"`camera` must be a finite position (3,) [m], got {camera!r}")
    else:
        cam = _default_camera(pts - center)
    cam_path = MPath(("Cameras", "default", "rotated", "<object>"))
    # three.js frame of the rotated camera group: (x, z_up, -y) of the scene
    cam3 = [float(cam[0]), float(cam[2]), float(-cam[1])]
    commands.append(_pack(SetProperty("position", cam3, cam_path).lower()))
    if background is not None:
        bg = list(_check_rgba(background, "background")[:3])
        for key in ("top_color", "bottom_color"):
            commands.append(_pack(SetProperty(key, bg, MPath(("Background",))).lower()))
    if tracks:
        commands.append(_pack(_animation_command(tracks, fps=fps, play=play)))
    logger.debug("scene: %d commands, %d animated nodes", len(commands), len(tracks))
    return CalibrationScene(commands=commands, legend=legend, n_frames=len(frames_idx), title=title)


def _default_camera(points: FloatArray) -> FloatArray:
    """A camera position [m] that frames ``points`` (N, 3), looking at the origin."""
    radius = float(np.max(np.linalg.norm(points, axis=1))) if points.size else 1.0
    radius = max(radius, 0.1)
    direction = np.array([1.0, -0.8, 0.5])
    return 1.9 * radius * direction / np.linalg.norm(direction)


def _animation_command(tracks: dict[str, FloatArray], *, fps: float, play: bool) -> dict[str, Any]:
    """A meshcat ``set_animation`` command: per node, position / quaternion / scale keys."""
    animations = []
    for path, T in tracks.items():
        pos, quat, scl = _pose_keys(T)
        keys = range(T.shape[0])
        clip_tracks = [
            {
                "name": f".{name}",
                "type": jstype,
                "keys": [{"time": k, "value": [float(v) for v in values[k]]} for k in keys],
            }
            for name, jstype, values in (
                ("position", "vector3", pos),
                ("quaternion", "quaternion", quat),
                ("scale", "vector3", scl),
            )
        ]
        animations.append(
            {"path": path, "clip": {"fps": float(fps), "name": "default", "tracks": clip_tracks}}
        )
    return {
        "type": "set_animation",
        "animations": animations,
        "options": {"play": bool(play), "repetitions": 1},
        "path": "",
    }


def static_html(nominal: Any, calibrated: Any | None = None, **options: Any) -> str:
    """Self-contained HTML of :func:`show_calibration` (same arguments); works offline."""
    return show_calibration(nominal, calibrated, **options).html()


def write_static_html(
    path: str | os.PathLike[str],
    nominal: Any,
    calibrated: Any | None = None,
    *,
    force: bool = False,
    **options: Any,
) -> Path:
    """Write :func:`static_html` to ``path`` atomically (``force`` to overwrite); returns it."""
    out = Path(path)
    if out.exists() and not force:  # fail before the (costly) scene is built
        raise OutputError(f"output file {out} exists; pass force=True to overwrite it")
    return show_calibration(nominal, calibrated, **options).write_html(out, force=force)


def start_viewer(
    nominal: Any,
    calibrated: Any | None = None,
    *,
    open: bool = False,  # noqa: A002
    zmq_url: str | None = None,
    **options: Any,
) -> LiveViewer:
    """Show :func:`show_calibration`'s scene (same options) in a live meshcat server.

    Never opens a browser unless ``open`` is True. Returns a :class:`LiveViewer`: its
    ``url`` to visit, and ``close()`` (or a ``with`` block) to stop the server subprocess.
    """
    return show_calibration(nominal, calibrated, **options).serve(open=open, zmq_url=zmq_url)


__all__ = [
    "CALIBRATED_COLOR",
    "NOMINAL_COLOR",
    "CalibrationScene",
    "LiveViewer",
    "show_calibration",
    "start_viewer",
    "static_html",
    "write_static_html",
]


def urdf_scene_robots(chain: Any, calibrated: DHModel) -> tuple[Any, Any]:
    """The nominal and the calibrated robot of a URDF chain, with their meshes, for a scene.

    Args:
        chain: The :class:`~kalibrot_pin.urdf.URDFChain` the calibration started from.
        calibrated: The calibrated DH model (``chain.model``'s parametrisation).

    Returns:
        Two ``(pinocchio.Model, visual GeometryModel)`` pairs: the original URDF and the
        calibrated URDF (:func:`~kalibrot_pin.urdf_export.calibrated_urdf_text`), both built
        from text (nothing is written). When the meshes cannot be loaded, the two DH models
        instead (drawn as simple link geometry).
    """
    import dataclasses

    from kalibrot_pin.exceptions import URDFError
    from kalibrot_pin.urdf_export import calibrated_urdf_text

    try:
        cal_chain = dataclasses.replace(chain, urdf_text=calibrated_urdf_text(chain, calibrated))
        pairs = []
        for c in (chain, cal_chain):
            model = c.pinocchio_model()
            pairs.append((model, c.pinocchio_geometry(model)))
    except (URDFError, OSError, RuntimeError, ValueError) as err:
        logger.info("meshes unavailable (%s): drawing the DH models", err)
        return chain.model, calibrated
    return pairs[0], pairs[1]

"""Triangle meshes and point sprites for the scene, packed small.

A mesh is sent as positions (float32), vertex normals (int8, normalised: three.js reads
them as ``value / 127``) and an index (uint16 when it can, else uint32): about half of what
meshcat's own packing takes (float32 normals, uint32 index). :func:`simplified` reduces a
mesh to a number of triangles by vertex clustering (the vertices in one cell of a grid are
merged into their mean; the cell is chosen by bisection), vectorised, for pages that must
stay small. Many points are drawn as shaded round sprites (``dots``: a point and a small
texture each, 12 bytes a point) rather than as spheres (a mesh each).
"""

from __future__ import annotations

import functools
import math
import struct
import zlib
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.viewer._style import RGBA, _hex, _import_meshcat

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.int64]

SIMPLIFY_ROUNDS = 24
"""Bisection steps on the cell size of :func:`simplified` (each halves the bracket's log)."""
SPRITE_PIXELS = 32
"""Side of the dots' texture [px]."""
DOT_SIZE = 2.6
"""A dot's size over the radius of the sphere it stands for (three.js's perspective
``size`` is about 0.77 of the drawn diameter at meshcat's 75-degree field of view)."""


def _ext(code: int, typename: str, arr: NDArray[Any], item: int, normalized: bool = False) -> Any:
    """A three.js buffer attribute of ``arr`` (its C-order bytes) as msgpack extension ``code``."""
    import umsgpack

    return {
        "itemSize": item,
        "type": typename,
        "array": umsgpack.Ext(code, np.ascontiguousarray(arr).tobytes()),
        "normalized": normalized,
    }


def vertex_normals(vertices: NDArray[Any], faces: NDArray[Any]) -> FloatArray:
    """Area-weighted unit vertex normals (V, 3) of a triangle mesh (zero for a lone vertex)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    face_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    normals = np.zeros_like(v)
    for k in range(3):
        np.add.at(normals, f[:, k], face_n)
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    return normals / np.where(norm > 0, norm, 1.0)


def packed_mesh(vertices: NDArray[Any], faces: NDArray[Any]) -> dict[str, Any]:
    """The three.js ``BufferGeometry`` data of a mesh: positions, int8 normals, an index."""
    v = np.asarray(vertices, dtype=np.float32).reshape(-1, 3)
    f = np.asarray(faces).reshape(-1, 3)
    normals = np.round(127.0 * vertex_normals(v, f)).astype(np.int8)
    index = (
        _ext(0x14, "Uint16Array", f.astype(np.uint16), 1)
        if v.shape[0] <= 65535
        else _ext(0x16, "Uint32Array", f.astype(np.uint32), 1)
    )
    return {
        "attributes": {
            "position": _ext(0x17, "Float32Array", v, 3),
            "normal": _ext(0x11, "Int8Array", normals, 3, normalized=True),
        },
        "index": index,
    }


def mesh_geometry(vertices: NDArray[Any], faces: NDArray[Any]) -> Any:
    """A meshcat geometry of a triangle mesh, vertices (V, 3) [m] and faces (F, 3)."""
    mg = _import_meshcat().geometry

    class PackedMesh(mg.Geometry):  # type: ignore[misc, name-defined]
        """A triangle mesh with vertex normals (meshcat's own sends none: flat black)."""

        def __init__(self, v: NDArray[Any], f: NDArray[Any]) -> None:
            super().__init__()
            self.vertices, self.faces = v, f

        def lower(self, object_data: Any) -> dict[str, Any]:
            return {
                "uuid": self.uuid,
                "type": "BufferGeometry",
                "data": packed_mesh(self.vertices, self.faces),
            }

    return PackedMesh(np.asarray(vertices, dtype=np.float32), np.asarray(faces))


# ----------------------------------------------------------------------------- simplify
def _clustered(
    v: FloatArray, faces: IndexArray, cell: float, lo: FloatArray
) -> tuple[FloatArray, IndexArray]:
    """The mesh with the vertices of each grid cell [m] merged into their mean."""
    keys = np.floor((v - lo) / cell).astype(np.int64)
    dims = keys.max(axis=0) + 1
    flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    _, inverse = np.unique(flat, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse)
    sums = np.stack([np.bincount(inverse, weights=v[:, k]) for k in range(3)], axis=1)
    mean = sums / counts[:, None].astype(np.float64)
    f = inverse[faces]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    if f.shape[0]:  # one copy of each triangle (the same three vertices, any order)
        _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
        f = f[np.sort(first)]
    used, compact = np.unique(f, return_inverse=True)
    return mean[used], compact.reshape(-1, 3)


def simplified(
    vertices: NDArray[Any], faces: NDArray[Any], max_faces: int
) -> tuple[FloatArray, IndexArray]:
    """A mesh of at most ``max_faces`` triangles that looks like ``(vertices, faces)``.

    Vertex clustering: the vertices in one cubic cell merge into their mean and the
    triangles that collapse are dropped; the largest cell count within the budget is found
    by bisection on the cell size (:data:`SIMPLIFY_ROUNDS` steps). A mesh within the budget
    is returned as it is.

    Args:
        vertices: The mesh's vertices (V, 3) [m].
        faces: Its triangles (F, 3), vertex indices.
        max_faces: The budget (>= 1).
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if f.shape[0] <= max_faces:
        return v, f
    lo = v.min(axis=0)
    extent = float(np.ptp(v, axis=0).max()) or 1.0
    small, large = extent * 1e-6, 2.0 * extent  # too many triangles / within the budget
    best = _clustered(v, f, large, lo)
    for _ in range(SIMPLIFY_ROUNDS):
        cell = math.sqrt(small * large)
        vv, ff = _clustered(v, f, cell, lo)
        if ff.shape[0] > max_faces:
            small = cell
        else:
            large, best = cell, (vv, ff)
            if ff.shape[0] >= 0.9 * max_faces:
                break
    return best


# ----------------------------------------------------------------------------- spheres
def _unit_sphere(n_lon: int = 10, n_lat: int = 6) -> tuple[FloatArray, IndexArray]:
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
    return vertices, np.array(faces, dtype=np.int64)


def spheres_mesh(centers: FloatArray, radius: float) -> Any:
    """One triangle mesh holding a small sphere [m] at each of ``centers`` (N, 3)."""
    v, f = _unit_sphere()
    verts = (centers[:, None, :] + radius * v[None]).reshape(-1, 3)
    faces = f[None] + (len(v) * np.arange(len(centers), dtype=np.int64))[:, None, None]
    return mesh_geometry(verts, faces.reshape(-1, 3))


def planes_mesh(planes: Sequence[tuple[FloatArray, FloatArray, float]]) -> Any:
    """One triangle mesh of square patches: (centre (3,), unit normal (3,), half side) [m]."""
    verts, faces = [], []
    for k, (c, n, h) in enumerate(planes):
        ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(n, ref)
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        verts += [c + h * (a * u + b * w) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        faces += [[4 * k, 4 * k + 1, 4 * k + 2], [4 * k, 4 * k + 2, 4 * k + 3]]
    return mesh_geometry(np.array(verts), np.array(faces, dtype=np.int64).reshape(-1, 3))


# ----------------------------------------------------------------------------- dots
def _png(rgba: NDArray[np.uint8]) -> bytes:
    """A PNG file of an RGBA image (H, W, 4) (no imaging library needed)."""
    h, w, _ = rgba.shape
    raw = b"".join(b"\x00" + rgba[r].tobytes() for r in range(h))

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    header = struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
            + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))  # fmt: skip


@functools.lru_cache(maxsize=1)
def dot_png() -> bytes:
    """A white disc shaded as a sphere lit from the upper left, transparent around it."""
    n = SPRITE_PIXELS
    y, x = (np.mgrid[0:n, 0:n] + 0.5) / n * 2.0 - 1.0
    r2 = x * x + y * y
    z = np.sqrt(np.clip(1.0 - r2, 0.0, 1.0))
    light = np.clip(0.35 + 0.65 * (-0.4 * x - 0.5 * y + 0.77 * z), 0.0, 1.0)
    img = np.zeros((n, n, 4), dtype=np.uint8)
    img[..., :3] = np.round(255.0 * light)[..., None].astype(np.uint8)
    img[..., 3] = np.where(r2 <= 1.0, 255, 0).astype(np.uint8)
    return _png(img)


def dots_object(points: FloatArray, rgba: RGBA, radius: float) -> Any:
    """Shaded round sprites at ``points`` (N, 3) [m], each as large as a sphere of ``radius``."""
    mg = _import_meshcat().geometry

    class Positions(mg.Geometry):  # type: ignore[misc, name-defined]
        """The points' positions only (one colour: the material's)."""

        def lower(self, object_data: Any) -> dict[str, Any]:
            pos = _ext(0x17, "Float32Array", points.astype(np.float32), 3)
            return {"uuid": self.uuid, "type": "BufferGeometry",
                    "data": {"attributes": {"position": pos}}}  # fmt: skip

    class Dots(mg.Material):  # type: ignore[misc, name-defined]
        """Points with a round shaded sprite, their size in the scene's units."""

        def __init__(self) -> None:
            super().__init__()
            self.texture = mg.ImageTexture(mg.PngImage(dot_png()))

        def lower(self, object_data: Any) -> dict[str, Any]:
            return {
                "uuid": self.uuid, "type": "PointsMaterial", "color": _hex(rgba),
                "size": DOT_SIZE * radius, "sizeAttenuation": True, "alphaTest": 0.5,
                "map": self.texture.lower_in_object(object_data), "vertexColors": False,
            }  # fmt: skip

    return mg.Points(Positions(), Dots())

"""Visibility, computed once: which triangle each pixel centre sees, with float64 barycentric
weights and the facing GL's rasteriser would give it. Geometry and camera stay fixed while
lighting is fitted, so this is all the rasterisation a fit needs."""

import dataclasses
import hashlib

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh
from jaxtyping import Bool, Float, Int

from ._cache import LRUCache
from ._camera import Camera
from ._geometry import eye_positions


@dataclasses.dataclass(frozen=True)
class Visibility:
    """Per pixel (row-major, row 0 at the top) that a triangle covers: the pixel, the object,
    the triangle's vertex ids within that object, barycentric weights (w0, w1, w2) of the hit
    point, the eye-space hit point, and whether the triangle is wound clockwise in window space."""

    pixel: Int[np.ndarray, " P"]
    object: Int[np.ndarray, " P"]
    vertices: Int[np.ndarray, "P 3"]
    barycentric: Float[np.ndarray, "P 3"]
    point: Float[np.ndarray, "P 3"]
    clockwise: Bool[np.ndarray, " P"]


def trace(camera: Camera, meshes: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> Visibility:
    """First hit of one ray per pixel centre over all meshes (vertices, faces, modelview), each
    mesh's vertices in its own frame and placed in eye space by its modelview.

    Rays start on the near plane and hits beyond the far plane are dropped, as GL clips. Only
    the pixels of a mesh's `_window` cast rays at it: the others cannot meet it. Embree finds
    each mesh's triangle in the mesh's own frame (`_first_hits`); its float32 barycentrics can be
    off by 3e-3 at grazing angles, so the hit is recomputed in float64 (Möller–Trumbore) on that
    triangle in eye space, and a pixel that meets several meshes takes the nearest of them.
    """
    eye = [eye_positions(mv, np.asarray(v)) for v, _, mv in meshes]
    offsets = np.cumsum([0] + [len(v) for v in eye])
    vertices = np.concatenate(eye) if meshes else np.zeros((0, 3))
    faces = np.concatenate([f + o for (_, f, _), o in zip(meshes, offsets)]) if meshes else np.zeros((0, 3), int)
    face_offsets = np.cumsum([0] + [len(f) for _, f, _ in meshes])
    face_object = np.repeat(np.arange(len(meshes)), [len(f) for _, f, _ in meshes])
    hits = [_hits(camera, mesh, v) for mesh, v in zip(meshes, eye)]
    pixel, face, directions = (
        [np.concatenate(x) for x in zip(*hits)] if hits else (np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)))
    )
    face = face + np.repeat(face_offsets[:-1], [len(h[0]) for h in hits])
    origins = camera.near * directions
    corners = vertices[faces[face]]
    t, barycentric = _moller_trumbore(origins, directions, corners)
    if len(meshes) > 1:  # a pixel may meet several meshes: the nearest, in raster order
        order = np.lexsort((face_object[face], t, pixel))
        nearest = order[np.diff(pixel[order], prepend=-1) != 0]
        pixel, face, origins, directions, corners, t, barycentric = (
            x[nearest] for x in (pixel, face, origins, directions, corners, t, barycentric)
        )
    point = origins + t[:, None] * directions
    keep = -point[:, 2] <= camera.far
    v0, v1, v2 = corners[:, 0], corners[:, 1], corners[:, 2]
    clockwise = np.einsum("ij,ij->i", v0, np.cross(v1 - v0, v2 - v0)) > 0
    obj = face_object[face]
    return Visibility(
        pixel=pixel[keep],
        object=obj[keep],
        vertices=(faces[face] - offsets[obj][:, None])[keep],
        barycentric=barycentric[keep],
        point=point[keep],
        clockwise=clockwise[keep],
    )


def _hits(camera: Camera, mesh, eye: Float[np.ndarray, "V 3"]):
    """The pixels whose rays meet the mesh (vertices, faces, modelview), the face each meets
    first and the ray's eye-space direction; `eye`: the mesh's vertices in eye space."""
    vertices, faces, modelview = mesh
    rows, columns = _window(camera, eye[faces].reshape(-1, 3))
    directions = camera.ray_directions(rows, columns).reshape(-1, 3)
    pixel = (np.arange(camera.height)[rows, None] * camera.width + np.arange(camera.width)[columns]).ravel()
    face = _first_hits(np.asarray(vertices), np.asarray(faces), modelview, camera.near * directions, directions)
    hit = face >= 0
    return pixel[hit], face[hit], directions[hit]


def _window(camera: Camera, corners: Float[np.ndarray, "N 3"]) -> tuple[slice, slice]:
    """The rows and columns of pixels whose rays can meet the triangles with these corners:
    those whose centres lie within a pixel of the corners' bounding box on the screen, since a
    triangle in front of the eye projects inside its corners' projections. Every pixel when a
    corner is not in front of the eye; none without triangles."""
    if not len(corners):
        return slice(0), slice(0)
    depth = -corners[:, 2]
    if (depth <= 0).any():
        return slice(None), slice(None)
    t = np.tan(np.radians(camera.fovy) / 2.0)
    # the inverses of ray_directions' pixel centres: column j at x/depth, row i at y/depth
    column = (corners[:, 0] / depth / (camera.aspect * t) + 1.0) * camera.width / 2.0 - 0.5
    row = (1.0 - corners[:, 1] / depth / t) * camera.height / 2.0 - 0.5
    return _span(row, camera.height), _span(column, camera.width)


def _span(at: Float[np.ndarray, " N"], size: int) -> slice:
    """The indices in [0, size) within one of [min(at), max(at)]."""
    low, high = np.clip([np.floor(at.min()) - 1.0, np.ceil(at.max()) + 2.0], 0, size)
    return slice(int(low), int(high))


def _first_hits(vertices, faces, modelview, origins, directions) -> Int[np.ndarray, " R"]:
    """The first face each eye-space ray hits (−1 for none), by Embree in float32 in the mesh's
    own frame, the rays taken there by the modelview's inverse: so the mesh's Embree scene is
    built once (`_embree_scene`) however its modelview changes, as a trackball turns it."""
    if not (len(faces) and len(origins)):
        return np.full(len(origins), -1)
    scene, low, scale = _SCENES.get(_mesh_key(vertices, faces), lambda: _embree_scene(vertices, faces))
    inverse = np.linalg.inv(modelview)
    # einsum, not @: OpenBLAS's threads make an (R, 3) by (3, 3) product 8x slower on a busy machine
    origins = np.einsum("rj,ij->ri", origins, inverse[:3, :3]) + inverse[:3, 3]
    directions = np.einsum("rj,ij->ri", directions, inverse[:3, :3])
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    origins = (origins.astype(np.float32).astype(np.float64) - low) * scale
    return scene.run(origins.astype(np.float32), unit.astype(np.float32))


KEPT_SCENES = 8
_SCENES = LRUCache(KEPT_SCENES)


def _mesh_key(vertices, faces) -> bytes:
    digest = hashlib.blake2b()
    for array in (vertices, faces):
        array = np.ascontiguousarray(array)
        digest.update(f"{array.dtype.str}{array.shape}".encode() + array.tobytes())
    return digest.digest()


def _embree_scene(vertices, faces):
    """Embree's scene of the mesh, moved to the origin and scaled to a diagonal of 100 as
    trimesh's embreex wrapper does (for its precision at any scale), with that move and scale;
    embreex directly, since importing trimesh takes longer than a whole warm fit. Committed here,
    by a first cast, so that threads share it built."""
    used = vertices[faces].reshape(-1, 3)
    low = vertices.min(axis=0)
    scale = 100.0 / max(float(np.linalg.norm(np.ptp(used, axis=0))), np.finfo(float).tiny)
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene=scene, vertices=((vertices - low) * scale).astype(np.float32), indices=faces.astype(np.int32))
    scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))
    return scene, low, scale


def _moller_trumbore(
    origin: Float[np.ndarray, "P 3"], direction: Float[np.ndarray, "P 3"], corners: Float[np.ndarray, "P 3 3"]
) -> tuple[Float[np.ndarray, " P"], Float[np.ndarray, "P 3"]]:
    """Ray parameter t and barycentric weights of o + t·d on each triangle, in float64, clipped
    to the triangle (a hit Embree placed on an edge may fall a rounding error outside)."""
    e1 = corners[:, 1] - corners[:, 0]
    e2 = corners[:, 2] - corners[:, 0]
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    s = origin - corners[:, 0]
    q = np.cross(s, e1)
    inv = 1.0 / det
    b1 = np.einsum("ij,ij->i", s, p) * inv
    b2 = np.einsum("ij,ij->i", direction, q) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    weights = np.clip(np.stack([1.0 - b1 - b2, b1, b2], axis=1), 0.0, None)
    return t, weights / weights.sum(axis=1, keepdims=True)

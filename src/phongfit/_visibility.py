"""Visibility, computed once: which triangle each pixel centre sees, with float64 barycentric
weights and the facing GL's rasteriser would give it. Geometry and camera stay fixed while
lighting is fitted, so this is all the rasterisation a fit needs."""

import dataclasses

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh
from jaxtyping import Bool, Float, Int

from ._camera import Camera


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


def trace(camera: Camera, meshes: list[tuple[np.ndarray, np.ndarray]]) -> Visibility:
    """First hit of one ray per pixel centre over all eye-space meshes (vertices, faces).

    Rays start on the near plane and hits beyond the far plane are dropped, as GL clips. Only
    the pixels of `_window` cast rays: the others cannot meet a triangle. Embree finds the
    triangle; its float32 barycentrics can be off by 3e-3 at grazing angles, so the hit is
    recomputed in float64 (Möller–Trumbore) on that triangle.
    """
    vertices = np.concatenate([v for v, _ in meshes]) if meshes else np.zeros((0, 3))
    offsets = np.cumsum([0] + [len(v) for v, _ in meshes])
    faces = np.concatenate([f + o for (_, f), o in zip(meshes, offsets)]) if meshes else np.zeros((0, 3), int)
    face_object = np.repeat(np.arange(len(meshes)), [len(f) for _, f in meshes])

    rows, columns = _window(camera, vertices[faces].reshape(-1, 3))
    directions = camera.ray_directions(rows, columns).reshape(-1, 3)
    ray_pixel = (np.arange(camera.height)[rows, None] * camera.width + np.arange(camera.width)[columns]).ravel()
    origins = camera.near * directions
    if len(directions):
        face = _first_hits(vertices, faces, origins, directions / np.linalg.norm(directions, axis=1, keepdims=True))
    else:
        face = np.full(len(directions), -1)
    ray = np.flatnonzero(face >= 0)
    face = face[ray]
    corners = vertices[faces[face]]
    t, barycentric = _moller_trumbore(origins[ray], directions[ray], corners)
    point = origins[ray] + t[:, None] * directions[ray]
    keep = -point[:, 2] <= camera.far
    v0, v1, v2 = corners[:, 0], corners[:, 1], corners[:, 2]
    clockwise = np.einsum("ij,ij->i", v0, np.cross(v1 - v0, v2 - v0)) > 0
    obj = face_object[face]
    return Visibility(
        pixel=ray_pixel[ray][keep],
        object=obj[keep],
        vertices=(faces[face] - offsets[obj][:, None])[keep],
        barycentric=barycentric[keep],
        point=point[keep],
        clockwise=clockwise[keep],
    )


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


def _first_hits(vertices, faces, origins, unit) -> Int[np.ndarray, " R"]:
    """The first face each ray hits (−1 for none), by Embree in float32, on the mesh moved to
    the origin and scaled to a diagonal of 100 as trimesh's embreex wrapper does (for its
    precision at any scale); embreex directly, since importing trimesh takes longer than a
    whole warm fit."""
    used = vertices[faces].reshape(-1, 3)
    low = vertices.min(axis=0)
    scale = 100.0 / max(float(np.linalg.norm(np.ptp(used, axis=0))), np.finfo(float).tiny)
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene=scene, vertices=((vertices - low) * scale).astype(np.float32), indices=faces.astype(np.int32))
    origins = (origins.astype(np.float32).astype(np.float64) - low) * scale
    return scene.run(origins.astype(np.float32), unit.astype(np.float32))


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

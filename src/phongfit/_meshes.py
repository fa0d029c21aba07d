"""Meshes: the lecture's cylinder, trimesh's primitives, mesh files and inline arrays."""

import dataclasses
import pathlib

import numpy as np
from jaxtyping import Float, Int


@dataclasses.dataclass(frozen=True)
class Mesh:
    """Triangles with one normal per vertex, in object coordinates.

    A face's last vertex is its provoking vertex: GL_FLAT shading takes the colour lit there.
    Normals are kept exactly as given (not normalised), since GL lights them as delivered.
    `colors`, where the mesh has them, are its vertex colours (glColorPointer's), RGB or RGBA
    in [0, 1].
    """

    vertices: Float[np.ndarray, "V 3"]
    normals: Float[np.ndarray, "V 3"]
    faces: Int[np.ndarray, "F 3"]
    colors: Float[np.ndarray, "V C"] | None = None


def cylinder(strips: int) -> Mesh:
    """The lecture's drawCylinder: `strips` quads around the y axis, y from −1 to 1.

    Edge k sits at θ_k = 2πk/strips, at (cos θ, y, −sin θ) with the normal (cos θ, 0, −sin θ).
    Quad k is drawn (bottom k, bottom k+1, top k+1, top k), counter-clockwise seen from outside,
    and split as GL splits a quad, into (0, 1, 3) and (1, 2, 3), so that both triangles keep the
    quad's provoking vertex (its fourth) last.
    """
    theta = 2.0 * np.pi * np.arange(strips) / strips
    ring = np.stack([np.cos(theta), np.zeros(strips), -np.sin(theta)], axis=1)
    vertices = np.concatenate([ring + [0.0, -1.0, 0.0], ring + [0.0, 1.0, 0.0]])
    normals = np.concatenate([ring, ring])
    k = np.arange(strips)
    quad = np.stack([k, (k + 1) % strips, (k + 1) % strips + strips, k + strips], axis=1)
    faces = np.concatenate([quad[:, [0, 1, 3]], quad[:, [1, 2, 3]]])
    return Mesh(vertices, normals, faces)


def plane(size: tuple[float, float], subdivisions: int = 1) -> Mesh:
    """A rectangle in the z = 0 plane, centred on the origin, facing +z (trimesh has none), each
    side cut into `subdivisions` equal parts: (s + 1)² vertices on a grid, row by row from
    (−x, −y), each cell a quad split as `cylinder`'s are. GL lights per vertex, so a light whose
    effect peaks inside a cell (a spot's cone, a close light) is seen only through vertices."""
    n = subdivisions
    x, y = np.meshgrid(
        np.linspace(-size[0] / 2.0, size[0] / 2.0, n + 1), np.linspace(-size[1] / 2.0, size[1] / 2.0, n + 1)
    )
    vertices = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (x.size, 1))
    corner = (np.arange(n)[None, :] + (n + 1) * np.arange(n)[:, None]).ravel()
    quad = np.stack([corner, corner + 1, corner + n + 2, corner + n + 1], axis=1)
    return Mesh(vertices, normals, np.concatenate([quad[:, [0, 1, 3]], quad[:, [1, 2, 3]]]))


def from_trimesh(mesh) -> Mesh:
    """A trimesh mesh, with the normals its file carried, or trimesh's vertex normals, and the
    vertex colours it carried (8-bit, as trimesh holds them, over 255): RGB where every alpha is
    opaque, else RGBA."""
    colors = None
    if mesh.visual.kind == "vertex":
        colors = np.asarray(mesh.visual.vertex_colors, dtype=np.float64) / 255.0
        colors = colors[:, :3] if np.all(colors[:, 3] == 1.0) else colors
    return Mesh(
        np.asarray(mesh.vertices, dtype=np.float64),
        np.asarray(mesh.vertex_normals, dtype=np.float64),
        np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3),
        colors,
    )


def _trimesh():
    """trimesh, imported when a mesh needs it: its import (scipy.spatial with it) takes longer
    than a warm fit of a scene it has no part in."""
    import trimesh

    return trimesh


def vertex_normals(vertices: Float[np.ndarray, "V 3"], faces: Int[np.ndarray, "F 3"]) -> Float[np.ndarray, "V 3"]:
    """trimesh's vertex normals of a mesh given without normals."""
    return from_trimesh(_trimesh().Trimesh(vertices, faces, process=False)).normals


PRIMITIVES = {
    # name: (defaults, builder, (vertex count, face count) it will make, checked before building)
    "cylinder": ({"strips": 10}, lambda p: cylinder(p["strips"]), lambda p: (2 * p["strips"], 2 * p["strips"])),
    "sphere": (
        {"radius": 1.0, "subdivisions": 3},
        lambda p: from_trimesh(_trimesh().creation.icosphere(p["subdivisions"], p["radius"])),
        lambda p: (10 * 4 ** p["subdivisions"] + 2, 20 * 4 ** p["subdivisions"]),
    ),
    "torus": (
        {"major_radius": 1.0, "minor_radius": 0.3, "major_sections": 32, "minor_sections": 16},
        lambda p: from_trimesh(
            _trimesh().creation.torus(p["major_radius"], p["minor_radius"], p["major_sections"], p["minor_sections"])
        ),
        lambda p: (p["major_sections"] * p["minor_sections"], 2 * p["major_sections"] * p["minor_sections"]),
    ),
    "box": (
        {"extents": [2.0, 2.0, 2.0]},
        lambda p: from_trimesh(_trimesh().creation.box(p["extents"])),
        lambda p: (8, 12),
    ),
    "plane": (
        {"size": [2.0, 2.0], "subdivisions": 1},
        lambda p: plane(p["size"], p["subdivisions"]),
        lambda p: ((p["subdivisions"] + 1) ** 2, 2 * p["subdivisions"] ** 2),
    ),
}

# mesh files read, by suffix: formats that hold only data (no archives, nothing trimesh would
# unpickle or fetch)
MESH_FORMATS = (".obj", ".off", ".ply", ".stl", ".glb", ".gltf")


def load_mesh_file(path: pathlib.Path) -> Mesh:
    """A mesh file through trimesh (one of `MESH_FORMATS`), vertex order kept."""
    trimesh = _trimesh()
    loaded = trimesh.load(str(path), force="mesh", process=False)
    if not isinstance(loaded, trimesh.Trimesh):
        raise ValueError("holds no triangle mesh")
    return from_trimesh(loaded)

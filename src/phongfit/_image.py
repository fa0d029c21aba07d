"""Image formation without a rasteriser: lit colours gathered through the fixed visibility."""

import dataclasses
import hashlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from . import _safe
from ._cache import LRUCache
from ._geometry import mesh_in_eye_space, modelview, normalized
from ._lighting import ShadingPoints, shade_objects
from ._scene import Scene
from ._state import Lighting, to_jax
from ._visibility import Visibility, trace


class Renderer(eqx.Module):
    """`renderer(lighting) -> (H, W, 4)` for one scene's fixed geometry, camera and visibility.

    Each pixel gathers the clamped colours of its triangle's three vertices with perspective-
    correct barycentric weights (GL_SMOOTH), or takes the triangle's last vertex (GL_FLAT); a
    clockwise triangle gives the back colour under TWO_SIDE. Objects with `lighting = "pixel"`
    are lit at each pixel's own point and interpolated normal instead. Calling it again with
    other lighting values re-uses all of this: nothing is re-traced or re-cast.
    """

    view: Float[Array, "4 4"]
    points: tuple[ShadingPoints, ...]
    pixel: Int[Array, " P"]
    gather: Int[Array, "P 3"]
    weights: Float[Array, "P 3"]
    clear_color: Float[Array, "4"]
    light_slots: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    shape: tuple[int, int] = eqx.field(static=True)

    def __call__(self, lighting: Lighting) -> Float[Array, "H W 4"]:
        height, width = self.shape
        # `pixel` is sorted and unique (one first hit per pixel, in raster order): saying so spares
        # JAX's scatter the bookkeeping for repeated indices, which made a JVP 8x the forward pass
        image = (
            jnp.broadcast_to(self.clear(lighting), (height * width, 4))
            .at[self.pixel]
            .set(self.colours(lighting), indices_are_sorted=True, unique_indices=True)
        )
        return image.reshape(height, width, 4)

    def covered(self) -> Bool[np.ndarray, "H W"]:
        """Which pixels a triangle covers (those `pixel` lists)."""
        covered = np.zeros(self.shape[0] * self.shape[1], bool)
        covered[np.asarray(self.pixel)] = True
        return covered.reshape(self.shape)

    def shown_objects(self) -> Int[np.ndarray, "H W"]:
        """Which object each pixel shows (its position in the scene's objects), -1 where none."""
        starts = np.cumsum([0] + [len(p.position) for p in self.points])
        front = np.asarray(self.gather)[:, 0] % starts[-1]  # a back colour reads the table's second half
        shown = np.full(self.shape[0] * self.shape[1], -1)
        shown[np.asarray(self.pixel)] = np.searchsorted(starts, front, side="right") - 1
        return shown.reshape(self.shape)

    def clear(self, lighting: Lighting) -> Float[Array, "4"]:
        """The clear colour as the image holds it: times the camera's exposure, as every pixel."""
        return self.clear_color * lighting.camera.gain()

    def colours(self, lighting: Lighting) -> Float[Array, "P 4"]:
        """The colours of the covered pixels (`pixel`) alone: what a fit compares, without
        the scatter into the whole image; GL's clamped colours times the camera's exposure."""
        shaded = shade_objects(lighting, self.view, self.light_slots, self.points)
        fronts, backs = [front for front, _ in shaded], [back for _, back in shaded]
        tables = fronts + backs if any(b is not f for f, b in zip(fronts, backs)) else fronts
        lights = max(map(len, self.light_slots), default=0)
        return _safe.clamp_rounding(_gathered(tables, self.gather, self.weights, lights)) * lighting.camera.gain()

    def read_points(self, rows) -> Int[np.ndarray, " K"]:
        """The shading points (indices into the objects' points, one object after another) whose
        colours the covered pixels `rows` (indices into `pixel`) gather."""
        total = sum(len(p.position) for p in self.points)
        return np.unique(np.asarray(self.gather)[np.asarray(rows)] % total)

    def restricted(self, rows, points) -> "Renderer":
        """The renderer of the covered pixels `rows` (sorted indices into `pixel`) alone, lighting
        only the shading `points` (sorted, as `read_points` numbers them), which must hold every
        point those pixels read: the same colours at those pixels, at the cost of those points."""
        rows, points = np.asarray(rows), np.asarray(points)
        sizes = [len(p.position) for p in self.points]
        starts = np.cumsum([0] + sizes)
        gather = np.asarray(self.gather)[rows]
        back = gather >= starts[-1]  # a back colour: the table's second half
        gather = np.searchsorted(points, gather - back * starts[-1]) + back * len(points)
        bounds = np.searchsorted(points, starts)
        own = [points[bounds[k] : bounds[k + 1]] - starts[k] for k in range(len(sizes))]
        kept = tuple(_kept(p, k) for p, k in zip(self.points, own))
        host = lambda x, k: np.asarray(x)[k]
        return to_jax(
            dataclasses.replace(
                self, points=kept, pixel=host(self.pixel, rows), gather=gather, weights=host(self.weights, rows)
            )
        )


def _kept(points: ShadingPoints, k: Int[np.ndarray, " K"]) -> ShadingPoints:
    """The shading points `k` of `points`, each still reading the colours of its own vertices."""
    if points.vertices is None:
        vertices, weights = np.repeat(k[:, None], 3, axis=1), np.tile([1.0, 0.0, 0.0], (len(k), 1))
    else:
        vertices, weights = np.asarray(points.vertices)[k], np.asarray(points.weights)[k]
    return ShadingPoints(np.asarray(points.position)[k], np.asarray(points.normal)[k], vertices, weights)


def _gathered(
    tables: list[Float[Array, "N 4"]], gather: Int[Array, "P 3"], weights: Float[Array, "P 3"], lights: int
) -> Float[Array, "P 4"]:
    """c = Σ_k w_k·table[gather_k], `gather` numbering the rows of the `tables` (lit by up to
    `lights` lights) one after another, gathered channel by channel: XLA on CPU gathers rows of
    a computed (N, 4) table element by element, about 8x slower than from its columns.

    Several tables are concatenated into one where that is cheaper than gathering from each on
    its own and masking the pixels that read another: XLA on CPU evaluates the lighting inside
    the concatenation at several times its cost per row and light, where each further table
    costs a gather of every pixel, of about the same cost (docs/performance.md)."""
    if len(tables) > 1 and sum(map(len, tables)) * lights < len(gather) * (len(tables) - 1):
        tables = [jnp.concatenate(tables)]
    colour, start = jnp.zeros((len(gather), 4), weights.dtype), 0
    for table in tables:
        local = gather - start
        mine = (local >= 0) & (local < len(table))
        index = jnp.where(mine, local, 0)
        part = jnp.stack([sum(weights[:, k] * table[:, c][index[:, k]] for k in range(3)) for c in range(4)], axis=-1)
        colour = part if len(tables) == 1 else colour + jnp.where(mine[:, :1], part, 0.0)
        start += len(table)
    return colour


def vertex_points(scene: Scene) -> list[ShadingPoints]:
    """Each object's vertices in eye space, as numpy, with the normals GL lights with."""
    view = scene.camera.view_matrix()
    return [ShadingPoints(*mesh_in_eye_space(view, o.model_matrix, o.mesh, o.normalize)) for o in scene.objects]


def prepare(scene: Scene) -> Renderer:
    """Trace the scene's visibility once and build its `Renderer`.

    A Renderer depends on the camera, the objects' geometry and shading modes, two-sided
    lighting and which lights each object uses, never on the lighting values or a light's frame.
    So it is kept for the last few geometries: the views of a fitting problem (its targets and
    its fit), the hypotheses of a frame choice and the repeated explains of the quiz cast their
    rays once."""
    return _RENDERERS.get(_geometry_key(scene), lambda: build_renderer(scene))


KEPT_RENDERERS = 8
_RENDERERS = LRUCache(KEPT_RENDERERS)


def _geometry_key(scene: Scene) -> bytes:
    """A digest of everything `prepare` reads from `scene`, and of the float dtype its arrays
    are made in (float32, or float64 under x64)."""
    digest = hashlib.blake2b(repr(jnp.result_type(float)).encode())

    def add(*values):
        for v in values:
            if isinstance(v, (np.ndarray, jax.Array)):  # by value: repr elides large arrays
                v = np.ascontiguousarray(v)
                digest.update(f"{v.dtype.str}{v.shape}".encode() + v.tobytes())
            else:
                digest.update(repr(v).encode())

    c = scene.camera
    add(
        c.eye,
        c.center,
        c.up,
        c.fovy,
        c.near,
        c.far,
        c.width,
        c.height,
        c.aspect,
        c.clear_color,
        scene.light_model.two_side,
    )
    for o in scene.objects:
        add(
            o.model_matrix,
            o.mesh.vertices,
            o.mesh.normals,
            o.mesh.faces,
            o.normalize,
            o.shade_model,
            o.lighting,
            scene.light_slots(o),
        )
    return digest.digest()


def build_renderer(scene: Scene) -> Renderer:
    """`prepare` without its cache: the scene's visibility traced now."""
    vertices = vertex_points(scene)
    view = scene.camera.view_matrix()
    visibility = trace(
        scene.camera, [(o.mesh.vertices, o.mesh.faces, modelview(view, o.model_matrix)) for o in scene.objects]
    )
    points = []
    gather = np.zeros((len(visibility.pixel), 3), np.int64)
    weights = visibility.barycentric.copy()
    flat = np.array([o.shade_model == "flat" for o in scene.objects], bool)[visibility.object]
    weights[flat] = [0.0, 0.0, 1.0]
    offset = 0
    for k, (obj, vertex) in enumerate(zip(scene.objects, vertices)):
        mine = visibility.object == k
        if obj.lighting == "pixel":
            points.append(_pixel_points(obj.normalize, vertex, visibility, mine, weights[mine]))
            gather[mine] = offset + np.arange(mine.sum())[:, None]
            weights[mine] = [1.0, 0.0, 0.0]
        else:
            points.append(vertex)
            gather[mine] = offset + visibility.vertices[mine]
        offset += len(points[-1].position)
    back = visibility.clockwise & scene.light_model.two_side
    gather[back] += offset
    renderer = Renderer(
        view=scene.camera.view_matrix(),
        points=tuple(points),
        pixel=visibility.pixel,
        gather=gather,
        weights=weights,
        clear_color=scene.camera.clear_color,
        light_slots=tuple(scene.light_slots(o) for o in scene.objects),
        shape=(scene.camera.height, scene.camera.width),
    )
    return to_jax(renderer)


def _pixel_points(
    normalize, vertex: ShadingPoints, visibility: Visibility, mine: Bool[np.ndarray, " P"], weights
) -> ShadingPoints:
    """An object's covered pixels as shading points: the hit point, and the normal and vertex
    colour interpolated with the same weights as lit colours (the normal renormalised under
    GL_NORMALIZE)."""
    corners = visibility.vertices[mine]
    normal = np.einsum("pk,pkc->pc", weights, vertex.normal[corners])
    if normalize is True:
        normal = normalized(normal)
    return ShadingPoints(visibility.point[mine], normal, corners, weights)

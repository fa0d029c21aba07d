"""`phongfit bench`'s big-mesh rows: a grid of one vertex per pixel, its whole image against the
lighting of its vertices alone (the Renderer, and parametrize's model under jit, jvp, vjp and
jacfwd), and against Mesa's llvmpipe drawing the same lit triangles."""

import jax
import jax.numpy as jnp
import numpy as np

from .._state import to_jax
from .bench_common import AMBIENT, MATERIAL, best_time, log, point_lights


def grid_scene(size: int, lights: int = 8):
    """A plane cut into a size x size grid of vertices, one per pixel of a size² view, lit by
    `lights` attenuated point lights (eye frame) with the benchmark's material."""
    from .._scene import load_scene

    return load_scene(
        {
            "camera": {"eye": [0.0, 0.0, 10.0], "fovy": 30.0, "width": size, "height": size},
            "light_model": {"ambient": AMBIENT},
            "lights": [{"index": i, **light} for i, light in enumerate(point_lights(lights))],
            "objects": [
                {
                    "name": "grid",
                    "mesh": {"primitive": "plane", "size": [5.4, 5.4], "subdivisions": size - 1},
                    "material": MATERIAL,
                }
            ],
        }
    )


BIG_MESH_FREE = [f"lights.{i}.position" for i in range(8)] + [
    f"objects.grid.material.{key}" for key in ("diffuse", "specular", "shininess")
]


def big_mesh(size: int, seconds: float, transforms=("forward", "jvp", "vjp", "jacfwd")) -> dict:
    """A big mesh's whole image against the lighting of its vertices alone, both jitted with the
    arrays as arguments: the Renderer, and parametrize's model with every light position and the
    material free under each of `transforms`; and llvmpipe drawing the same lit triangles."""
    from .._image import build_renderer, vertex_points
    from .._lighting import shade_objects
    from .._params import parametrize
    from . import bench_gl

    scene = grid_scene(size)
    renderer, lighting = build_renderer(scene), to_jax(scene.lighting)
    row = {"size": size, "V": len(renderer.points[0].position), "L": len(scene.lights), "pixels": size * size}
    image = jax.jit(lambda r, t: r(t))
    vertices = jax.jit(lambda r, t: shade_objects(t, r.view, r.light_slots, r.points))
    row["image_s"] = best_time(lambda: image(renderer, lighting).block_until_ready(), seconds)
    row["lighting_s"] = best_time(lambda: jax.block_until_ready(vertices(renderer, lighting)), seconds)
    row["image_vs_lighting"] = row["image_s"] / row["lighting_s"]
    params, render_fn = parametrize(scene, BIG_MESH_FREE)
    model = render_fn.model

    def lit(m, p):
        return shade_objects(m.with_params(p), m.renderer.view, m.renderer.light_slots, m.renderer.points)

    row["params"] = int(sum(np.size(v) for v in params.values()))
    for name in transforms:
        of_image, of_lighting = (
            _transformed(lambda m, p: m(p), name, model, params),
            _transformed(lit, name, model, params),
        )
        row[f"render_fn_{name}_s"] = best_time(lambda f=of_image: jax.block_until_ready(f()), seconds)
        lighting_s = best_time(lambda f=of_lighting: jax.block_until_ready(f()), seconds)
        row[f"render_fn_{name}_vs_lighting"] = row[f"render_fn_{name}_s"] / lighting_s
    gl_reason = bench_gl.available()
    if gl_reason is None:
        eye = vertex_points(scene)[0]
        draw = bench_gl.TrianglesDraw(
            eye.position,
            eye.normal,
            scene.objects[0].mesh.faces,
            point_lights(len(scene.lights)),
            MATERIAL,
            AMBIENT,
            scene.camera.projection_matrix(),
            size,
        )
        row["gl_s"] = best_time(draw, seconds)
        ours = np.round(255 * np.asarray(image(renderer, lighting))[..., :3]).astype(int)
        row["gl_max_diff_8bit"] = int(np.max(np.abs(draw.image()[..., :3].astype(int) - ours)))
        draw.close()
        row["vs_gl"] = row["gl_s"] / row["image_s"]
    else:
        row["gl"] = f"skipped: {gl_reason}"
    log(
        f"  big mesh {size}² (V={row['V']}, L={row['L']}): image {row['image_s'] * 1e3:.1f} ms, "
        f"{row['image_vs_lighting']:.2f}x its lighting" + (f", {row['vs_gl']:.2f}x llvmpipe" if "vs_gl" in row else "")
    )
    return row


def _transformed(f, name: str, model, params):
    """`() -> the transform name of f(model, params)`, jitted with both as arguments; jacfwd and
    jvp along every value at once, vjp of a cotangent of ones."""
    tangent = jax.tree_util.tree_map(jnp.ones_like, params)
    cotangent = jax.tree_util.tree_map(jnp.ones_like, jax.eval_shape(f, model, params))
    g = {
        "forward": f,
        "jvp": lambda m, p: jax.jvp(lambda q: f(m, q), (p,), (tangent,))[1],
        "vjp": lambda m, p: jax.vjp(lambda q: f(m, q), p)[1](cotangent),
        "jacfwd": lambda m, p: jax.jacfwd(lambda q: f(m, q))(p),
    }[name]
    compiled = jax.jit(g)
    return lambda: compiled(model, params)

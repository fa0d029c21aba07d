"""`phongfit bench`: phongfit's speed measured side by side, in one process and one run, against
a plain NumPy implementation of the same equation and against Mesa's llvmpipe (OpenGL's own
software pipeline, through OSMesa). A benchmark, not a test: it prints what it measured and the
ratios, and which of its speed targets they meet; it never fails because of them.

Rows: forward lighting throughput (vertex-lights per second, V × L), the cost of a JVP, a VJP
and a full Jacobian relative to one forward pass, image formation (one-time visibility and the
per-evaluation gather), a big mesh's image against its vertices' lighting under each transform
and against llvmpipe drawing the same lit triangles, compile times cold and warm (JAX's
persistent cache, in subprocesses), `phongfit fit` as a user types it, cold and warm, the
ShadedCylinder fit against scipy's finite-difference least squares, the peak memory of a
1024² fit (a subprocess's peak RSS less its peak after imports), batched fitting against a
loop, and the fitted exponents of cost against V·L and against pixels. The big mesh's rows are
in bench_big_mesh, the fitting rows in bench_fit.
"""

import json
import os
import pathlib
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from .._lighting import ShadingPoints, shade
from .._state import to_jax
from .bench_common import AMBIENT, FREE, MATERIAL, best_time, cylinder, log, point_lights
from .bench_report import report, targets

# -- the lighting equation three ways ------------------------------------------------------------


def points(count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Eye-space positions in a box 10 units in front of the eye, and unit normals."""
    rng = np.random.default_rng(seed)
    position = rng.uniform(-1.0, 1.0, (count, 3)).astype(np.float32)
    position[:, 2] -= 10.0
    normal = rng.normal(size=(count, 3)).astype(np.float32)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return position, normal


def numpy_shade(position, normal, lights, material=MATERIAL, ambient=AMBIENT) -> np.ndarray:
    """The same equation in plain NumPy, float32, for point lights and an infinite viewer:
    c = e + a·a_s + Σ att·[a·a_l + (n ⊙ L)·d·d_l + [n·L > 0]·(n ⊙ h)^s·s·s_l], clamped."""
    m = {k: np.asarray(v, np.float32) for k, v in material.items()}
    colour = np.broadcast_to(m["emission"][:3] + m["ambient"][:3] * np.float32(ambient[:3]), position.shape).copy()
    for light in lights:
        to_light = np.float32(light["position"][:3]) - position
        distance = np.sqrt(np.einsum("ij,ij->i", to_light, to_light))
        direction = to_light / distance[:, None]
        att = 1.0 / (
            np.float32(light["constant_attenuation"])
            + np.float32(light["linear_attenuation"]) * distance
            + np.float32(light["quadratic_attenuation"]) * distance * distance
        )
        n_dot_l = np.einsum("ij,ij->i", normal, direction)
        half = direction + np.float32([0.0, 0.0, 1.0])
        half /= np.linalg.norm(half, axis=1, keepdims=True)
        n_dot_h = np.maximum(np.einsum("ij,ij->i", normal, half), np.float32(0.0))
        specular = np.where(n_dot_l > 0, n_dot_h ** m["shininess"], np.float32(0.0))
        colour += att[:, None] * (
            m["ambient"][:3] * np.float32(light["ambient"][:3])
            + np.maximum(n_dot_l, 0)[:, None] * (m["diffuse"][:3] * np.float32(light["diffuse"][:3]))
            + specular[:, None] * (m["specular"][:3] * np.float32(light["specular"][:3]))
        )
    alpha = np.full((len(position), 1), m["diffuse"][3], np.float32)
    return np.clip(np.concatenate([colour, alpha], axis=1), 0.0, 1.0)


def phongfit_shader(lights: list[dict], material=MATERIAL, ambient=AMBIENT):
    """`shade(points) -> (V, 4)`: phongfit's evaluator, jitted, for these lights (eye frame)."""
    from .._scene import load_scene

    scene = load_scene(
        {
            "light_model": {"ambient": ambient},
            "lights": [{"index": i, **light} for i, light in enumerate(lights)],
            "objects": [{"mesh": {"primitive": "plane"}, "material": material}],
        }
    )
    lighting = to_jax(scene.lighting)
    # the lighting is an argument, as in a render or a fit, not constants folded into the program
    evaluate = jax.jit(
        lambda t, p: shade(
            t.light_model, [light.in_eye_space(jnp.eye(4)) for light in t.lights], t.materials[0], t.materials[0], p
        )[0]
    )
    return lambda position, normal: evaluate(lighting, ShadingPoints(position, normal))


def forward(vertex_counts, light_counts, seconds: float) -> list[dict]:
    from . import bench_gl

    gl_reason = bench_gl.available()
    rows = []
    for count in light_counts:
        lights = point_lights(count)
        evaluate = phongfit_shader(lights)
        for v in vertex_counts:
            position, normal = points(v)
            p, n = jnp.asarray(position), jnp.asarray(normal)
            ours = np.asarray(evaluate(p, n))
            row = {"V": v, "L": count, "vertex_lights": v * count}
            row["phongfit_s"] = best_time(lambda f=evaluate, p=p, n=n: f(p, n).block_until_ready(), seconds)
            last = {}  # the colours of the timed NumPy runs, compared below without another run
            row["numpy_s"] = best_time(
                lambda x=position, n=normal, l=lights, out=last: out.update(c=numpy_shade(x, n, l)), seconds, repeats=1
            )
            row["numpy_max_diff"] = float(np.max(np.abs(last["c"] - ours)))
            if gl_reason is None:
                draw = bench_gl.PointsDraw(position, normal, lights, MATERIAL, AMBIENT)
                row["gl_s"] = best_time(draw, seconds)
                k = min(v, 4096)
                row["gl_max_diff"] = float(np.max(np.abs(draw.colours(k) - ours[:k])))
                draw.close()
            else:
                row["gl"] = f"skipped: {gl_reason}"
            for key in ("phongfit", "numpy", "gl"):
                if f"{key}_s" in row:
                    row[f"{key}_vertex_lights_per_s"] = v * count / row[f"{key}_s"]
            row["vs_numpy"] = row["numpy_s"] / row["phongfit_s"]
            if "gl_s" in row:
                row["vs_gl"] = row["gl_s"] / row["phongfit_s"]
            log(
                f"  forward V={v:.0e} L={count}: {row['phongfit_vertex_lights_per_s'] / 1e6:.1f} M vertex-lights/s, "
                f"{row['vs_numpy']:.1f}x NumPy" + (f", {row['vs_gl']:.2f}x llvmpipe" if "vs_gl" in row else "")
            )
            rows.append(row)
    return rows


# -- derivatives and images ------------------------------------------------------------------------


def derivatives(size: int, frees: list[list[str]], seconds: float) -> list[dict]:
    """Forward pass, JVP (one direction), VJP (one cotangent) and jacfwd through render_fn."""
    from .._params import parametrize

    rows = []
    for free in frees:
        params, render_fn = parametrize(cylinder(size), free)
        tangent = jax.tree_util.tree_map(jnp.ones_like, params)
        cotangent = jnp.ones((size, size, 4))
        fns = {
            "forward": jax.jit(render_fn),
            "jvp": jax.jit(lambda p, t, f=render_fn: jax.jvp(f, (p,), (t,))[1]),
            "vjp": jax.jit(lambda p, c, f=render_fn: jax.vjp(f, p)[1](c)),
            "jacfwd": jax.jit(jax.jacfwd(render_fn)),
        }
        args = {"forward": (params,), "jvp": (params, tangent), "vjp": (params, cotangent), "jacfwd": (params,)}
        row = {"size": size, "free": free, "P": int(sum(np.size(v) for v in params.values()))}
        for name, f in fns.items():
            row[f"{name}_s"] = best_time(lambda f=f, a=args[name]: jax.block_until_ready(f(*a)), seconds)
        for name in ("jvp", "vjp", "jacfwd"):
            row[f"{name}_vs_forward"] = row[f"{name}_s"] / row["forward_s"]
        log(
            f"  derivatives P={row['P']}: JVP {row['jvp_vs_forward']:.2f}x, VJP {row['vjp_vs_forward']:.2f}x, "
            f"jacfwd {row['jacfwd_vs_forward']:.2f}x forward"
        )
        rows.append(row)
    return rows


def images(sizes, seconds: float) -> list[dict]:
    """prepare (visibility, once; traced afresh, not taken from prepare's cache of recent
    geometries) and one evaluation: all of it, and the vertex shading alone; the gather is the
    difference."""
    from .._image import build_renderer
    from .._lighting import shade_objects

    rows = []
    for size in sizes:
        scene = cylinder(size)
        t0 = time.perf_counter()
        renderer = build_renderer(scene)
        prepare_s = time.perf_counter() - t0
        lighting = to_jax(scene.lighting)
        image = jax.jit(lambda r, t: r(t))
        vertices = jax.jit(lambda r, t: shade_objects(t, r.view, r.light_slots, r.points))
        row = {
            "size": size,
            "pixels": size * size,
            "prepare_s": prepare_s,
            "evaluate_s": best_time(lambda f=image, a=(renderer, lighting): f(*a).block_until_ready(), seconds),
            "shade_vertices_s": best_time(
                lambda f=vertices, a=(renderer, lighting): jax.block_until_ready(f(*a)), seconds
            ),
        }
        row["gather_s"] = max(row["evaluate_s"] - row["shade_vertices_s"], 0.0)
        log(f"  image {size}²: prepare {prepare_s * 1e3:.1f} ms, evaluation {row['evaluate_s'] * 1e3:.2f} ms")
        rows.append(row)
    return rows


def exponent(x, y) -> float:
    """The slope of log y against log x (least squares)."""
    return float(np.polyfit(np.log(np.asarray(x, float)), np.log(np.asarray(y, float)), 1)[0])


# -- the whole run ---------------------------------------------------------------------------------


def machine() -> dict:
    try:
        with open("/proc/cpuinfo") as info:
            cpu = next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))
    except (OSError, StopIteration):
        cpu = platform.processor() or platform.machine()
    from . import bench_gl

    return {
        "cpu": cpu,
        "nproc": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "gl": bench_gl.renderer() if bench_gl.available() is None else f"skipped: {bench_gl.available()}",
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }


def run(quick: bool = False) -> dict:
    """Every row; `quick`: a small subset that takes seconds (for the tests)."""
    seconds = 0.02 if quick else 0.5
    skipped = "skipped: --quick"
    results = {"machine": machine(), "quick": quick}
    log("forward lighting")
    results["forward"] = forward(
        [1000, 10000] if quick else [1000, 10000, 100000, 1000000], [1, 8] if quick else [1, 4, 8], seconds
    )
    log("derivatives")
    results["derivatives"] = derivatives(
        32 if quick else 256,
        [FREE] if quick else [FREE, FREE + ["objects.cylinder.material.diffuse", "objects.cylinder.material.specular"]],
        seconds,
    )
    log("images")
    results["images"] = images([32, 64] if quick else [64, 128, 256, 512, 1024], seconds)
    from .bench_big_mesh import big_mesh
    from .bench_fit import batched, cold_and_warm, command, fitting, memory, spot_command

    results["big_mesh"] = [big_mesh(32, seconds, ("forward",))] if quick else [big_mesh(n, seconds) for n in (64, 384)]
    log("fitting")
    results["fit"] = skipped if quick else fitting(256)
    results["compile"] = skipped if quick else cold_and_warm(256)
    results["command"] = skipped if quick else command(256)
    results["spot"] = skipped if quick else spot_command()
    results["memory"] = skipped if quick else memory(1024)
    results["batched"] = skipped if quick else batched(64, 32)
    large = max(r["V"] for r in results["forward"]) // 10  # smaller V measures fixed costs
    forward_rows = [r for r in results["forward"] if r["V"] >= large]
    # below 256² an evaluation's dispatch, not its pixels, is most of its time, and the gather (a
    # difference of two such times) can read 0
    image_rows = [r for r in results["images"] if r["pixels"] >= max(x["pixels"] for x in results["images"]) // 16]
    results["exponents"] = {
        "time_vs_vertex_lights": exponent(
            [r["vertex_lights"] for r in forward_rows], [r["phongfit_s"] for r in forward_rows]
        ),
        "evaluation_vs_pixels": exponent([r["pixels"] for r in image_rows], [r["evaluate_s"] for r in image_rows]),
        "gather_vs_pixels": exponent([r["pixels"] for r in image_rows], [max(r["gather_s"], 1e-7) for r in image_rows]),
    }
    results["targets"] = targets(results)
    return results


def main(quick: bool, json_path: str | None, force: bool) -> None:
    from .._io import atomic_write_text

    if json_path and pathlib.Path(json_path).exists() and not force:
        raise FileExistsError(f"{json_path}: exists; pass --force to replace it")
    from jax.experimental.compilation_cache import compilation_cache

    # the compile times measured here are compilations: not loads from the cache the command turned on
    jax.config.update("jax_compilation_cache_dir", None)
    compilation_cache.reset_cache()
    results = run(quick)
    print(report(results))
    if json_path:
        text = json.dumps(results, indent=2) + "\n"
        print(f"wrote {atomic_write_text(json_path, text, force=force).resolve()}")

"""`phongfit bench`: phongfit's speed measured side by side, in one process and one run, against
a plain NumPy implementation of the same equation and against Mesa's llvmpipe (OpenGL's own
software pipeline, through OSMesa). A benchmark, not a test: it prints what it measured and the
ratios, and which of issues 6's and 16's targets they meet; it never fails because of them.

Rows: forward lighting throughput (vertex-lights per second, V × L), the cost of a JVP, a VJP
and a full Jacobian relative to one forward pass, image formation (one-time visibility and the
per-evaluation gather), a big mesh's image against its vertices' lighting under each transform
and against llvmpipe drawing the same lit triangles, compile times cold and warm (JAX's
persistent cache, in subprocesses), `phongfit fit` as a user types it, cold and warm, the
ShadedCylinder fit against scipy's finite-difference least squares, the peak memory of a
1024² fit (a subprocess's peak RSS less its peak after imports), batched fitting against a
loop, and the fitted exponents of cost against V·L and against pixels.
"""

import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

from .._io import read_image
from .._lighting import ShadingPoints, shade
from .._state import to_jax
from .bench_report import report, targets

FREE = ["lights.0.position", "objects.cylinder.material.shininess"]
TRUTH = {"lights.0.position": [40.0, 80.0, 50.0], "objects.cylinder.material.shininess": 25.0}
MATERIAL = {
    "ambient": [0.2, 0.2, 0.2, 1.0],
    "diffuse": [0.6, 0.5, 0.4, 1.0],
    "specular": [0.5, 0.5, 0.5, 1.0],
    "emission": [0.02, 0.0, 0.01, 1.0],
    "shininess": 20.0,
}
AMBIENT = [0.2, 0.2, 0.2, 1.0]


def _log(*args) -> None:
    print(*args, file=sys.stderr, flush=True)


def best_time(f, seconds: float = 0.5, repeats: int = 3) -> float:
    """The least wall time of `f()` over at least `repeats` calls and about `seconds` (after one
    untimed call): the least is the run least disturbed by other work on a shared machine."""
    f()
    times, start = [], time.perf_counter()
    while len(times) < repeats or time.perf_counter() - start < seconds:
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
        if len(times) >= 1000:
            break
    return min(times)


# -- the lighting equation three ways ------------------------------------------------------------


def point_lights(count: int, seed: int = 0) -> list[dict]:
    """`count` attenuated point lights around the points, in eye space."""
    rng = np.random.default_rng(seed)
    return [
        {
            "position": [*rng.uniform(-5.0, 5.0, 2), rng.uniform(-8.0, 2.0), 1.0],
            "ambient": [0.05, 0.05, 0.05, 1.0],
            "diffuse": [*rng.uniform(0.1, 0.4, 3), 1.0],
            "specular": [*rng.uniform(0.1, 0.3, 3), 1.0],
            "constant_attenuation": 1.0,
            "linear_attenuation": 0.05,
            "quadratic_attenuation": 0.01,
        }
        for _ in range(count)
    ]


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
            _log(
                f"  forward V={v:.0e} L={count}: {row['phongfit_vertex_lights_per_s'] / 1e6:.1f} M vertex-lights/s, "
                f"{row['vs_numpy']:.1f}x NumPy" + (f", {row['vs_gl']:.2f}x llvmpipe" if "vs_gl" in row else "")
            )
            rows.append(row)
    return rows


# -- derivatives and images ------------------------------------------------------------------------


def cylinder(size: int):
    from .._scene import default_scene, with_camera

    return with_camera(default_scene(), {"width": size, "height": size})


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
        _log(
            f"  derivatives P={row['P']}: JVP {row['jvp_vs_forward']:.2f}x, VJP {row['vjp_vs_forward']:.2f}x, "
            f"jacfwd {row['jacfwd_vs_forward']:.2f}x forward"
        )
        rows.append(row)
    return rows


def images(sizes, seconds: float) -> list[dict]:
    """prepare (visibility, once; traced afresh, not taken from prepare's cache of recent
    geometries) and one evaluation: all of it, and the vertex shading alone; the gather is the
    difference."""
    from .._image import _prepare
    from .._lighting import shade_objects

    rows = []
    for size in sizes:
        scene = cylinder(size)
        t0 = time.perf_counter()
        renderer = _prepare(scene)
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
        _log(f"  image {size}²: prepare {prepare_s * 1e3:.1f} ms, evaluation {row['evaluate_s'] * 1e3:.2f} ms")
        rows.append(row)
    return rows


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
    from .._image import _prepare, vertex_points
    from .._lighting import shade_objects
    from .._params import parametrize
    from . import bench_gl

    scene = grid_scene(size)
    renderer, lighting = _prepare(scene), to_jax(scene.lighting)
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
    _log(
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


# -- fitting ---------------------------------------------------------------------------------------


def _target(size: int):
    from .._params import parametrize

    scene = cylinder(size)
    _, render_fn = parametrize(scene, FREE)
    return scene, np.asarray(jax.jit(render_fn)({k: np.asarray(v, np.float32) for k, v in TRUTH.items()}))


def _compiles(f) -> tuple[object, int]:
    """f() and how many XLA compilations it started."""
    count = [0]

    def listen(event, duration, **kwargs):
        count[0] += event.endswith("backend_compile_duration")

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        return f(), count[0]
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)


def fitting(size: int) -> dict:
    """phongfit.fit (LM, one start) twice, the default fit (its multi-start exploration, then
    the best start's solve) beside it, then scipy's least_squares (trf, 2-point) on the same
    jitted render_fn's residuals over the covered pixels, from the same start."""
    from .._fit import fit
    from .._params import parametrize

    scene, target = _target(size)
    first = fit(scene, target, FREE, starts=1)
    second, compiles = _compiles(lambda: fit(scene, target, FREE, starts=1))
    runs = [second.run_time] + [fit(scene, target, FREE, starts=1).run_time for _ in range(2)]
    default = fit(scene, target, FREE)
    defaults = [fit(scene, target, FREE).run_time for _ in range(3)]
    row = {
        "size": size,
        "steps": first.num_steps,
        "compile_s": first.compile_time,
        "run_s": min(runs),
        "second_fit_compile_s": second.compile_time,
        "second_fit_compilations": compiles,
        "error": _error(first.values),
        "default_starts": default.starts,
        "default_s": min(defaults),
        "default_error": _error(default.values),
    }
    row["default_vs_single"] = row["default_s"] / row["run_s"]
    try:
        import scipy.optimize
    except ImportError as error:
        row["scipy"] = f"skipped: {error}"
        return row
    params, render_fn = parametrize(scene, FREE)
    pixels = np.asarray(render_fn.model.renderer.pixel)
    want = jnp.asarray(target.reshape(-1, 4)[pixels, :3])
    residual = jax.jit(lambda x: (render_fn({FREE[0]: x[:3], FREE[1]: x[3]}).reshape(-1, 4)[pixels, :3] - want).ravel())
    x0 = np.concatenate([np.ravel(params[p]) for p in FREE]).astype(np.float64)
    residual(jnp.asarray(x0, jnp.float32)).block_until_ready()
    calls = [0]

    def fun(x):
        calls[0] += 1
        return np.asarray(residual(jnp.asarray(x, jnp.float32)))

    t0 = time.perf_counter()
    result = scipy.optimize.least_squares(
        fun, x0, jac="2-point", method="trf", x_scale="jac", bounds=([-np.inf] * 3 + [0.0], [np.inf] * 3 + [128.0])
    )
    row.update(
        scipy_s=time.perf_counter() - t0,
        scipy_evals=calls[0],
        scipy_error=_error({FREE[0]: result.x[:3], FREE[1]: result.x[3]}),
    )
    row["vs_scipy"] = row["scipy_s"] / row["run_s"]
    _log(
        f"  fit {size}²: {row['run_s'] * 1e3:.1f} ms after a {row['compile_s']:.1f} s compile; scipy "
        f"{row['scipy_s'] * 1e3:.0f} ms ({row['vs_scipy']:.1f}x); {compiles} compilations in a second fit"
    )
    return row


def _error(values) -> float:
    fitted = np.concatenate([np.ravel(np.asarray(values[p], np.float64)) for p in FREE])
    truth = np.concatenate([np.ravel(TRUTH[p]) for p in FREE])
    return float(np.max(np.abs(fitted - truth)) / np.max(np.abs(truth)))


_CHILD = """
import time, resource, json, sys
t0 = time.perf_counter()
def peak_kib():  # VmHWM, reset below: ru_maxrss would keep the forking parent's peak
    try:
        return next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM"))
    except (OSError, StopIteration):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    open("/proc/self/clear_refs", "w").write("5")
except OSError:
    pass
scene, target, free, cache = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), sys.argv[4]
import jax
if cache:
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
import phongfit
imported = time.perf_counter() - t0
baseline = peak_kib()
t1 = time.perf_counter()
result = phongfit.fit(scene, target, free, starts=1)
print(json.dumps({"total_s": time.perf_counter() - t0, "import_s": imported, "fit_s": time.perf_counter() - t1,
                  "compile_s": result.compile_time, "run_s": result.run_time, "baseline_maxrss_kib": baseline,
                  "maxrss_kib": peak_kib()}))
"""


def fit_files(size: int, folder: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """The ShadedCylinder at size² as a scene file and its target, rendered at TRUTH, as an EXR
    float image in `folder`: what `phongfit fit SCENE --target IMG --free ...` reads."""
    from .._io import write_image
    from .._scene import save_scene

    scene, target = _target(size)
    return save_scene(scene, folder / "scene.json"), write_image(folder / "target.exr", target)


def _child(files: tuple[pathlib.Path, pathlib.Path], cache: str) -> dict:
    """A fresh interpreter that imports phongfit and fits the scene file to the target file
    (cold): its times for the imports, the whole fit, the solve's compilation and its run."""
    scene, target = files
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, str(scene), str(target), json.dumps(FREE), cache],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def cold_and_warm(size: int) -> dict:
    """The whole fit in fresh processes, from files written once here: without a cache, then
    twice with JAX's persistent compilation cache in a new directory (the first fills it, the
    second is warm)."""
    with tempfile.TemporaryDirectory() as folder:
        files, cache = fit_files(size, pathlib.Path(folder)), str(pathlib.Path(folder) / "cache")
        row = {
            "size": size,
            "cold": _child(files, ""),
            "cache_fill": _child(files, cache),
            "warm": _child(files, cache),
        }
    _log(f"  cold fit {size}²: {row['cold']['total_s']:.1f} s in all; warm cache {row['warm']['total_s']:.1f} s")
    return row


_IMPORTS = """
import time, json
t0 = time.perf_counter()
import phongfit
t1 = time.perf_counter()
phongfit.fit  # its first use imports JAX, equinox and optimistix
print(json.dumps({"import_s": t1 - t0, "first_use_s": time.perf_counter() - t1}))
"""


def command(size: int) -> dict:
    """`phongfit fit SCENE --target PNG --free ...` as a user types it (default options), in
    fresh processes: with an empty compilation cache, then with the one it filled; and what
    `import phongfit` and its first use cost in another."""
    from .._io import write_image

    with tempfile.TemporaryDirectory() as folder:
        scene, target = fit_files(size, pathlib.Path(folder))
        png = write_image(pathlib.Path(folder) / "target.png", read_image(target))
        argv = [sys.executable, "-m", "phongfit", "fit", str(scene), "--target", str(png), "--free", *FREE]
        env = {**os.environ, "PHONGFIT_CACHE_DIR": str(pathlib.Path(folder) / "cache")}
        row = {"size": size}
        for name in ("cold", "warm"):
            t0 = time.perf_counter()
            subprocess.run(argv, env=env, capture_output=True, check=True, cwd=folder)
            row[f"{name}_s"] = time.perf_counter() - t0
    out = subprocess.run([sys.executable, "-c", _IMPORTS], capture_output=True, text=True, check=True)
    row.update(json.loads(out.stdout.strip().splitlines()[-1]))
    _log(f"  phongfit fit {size}², default options: cold {row['cold_s']:.1f} s, warm {row['warm_s']:.1f} s")
    return row


def memory(size: int) -> dict:
    with tempfile.TemporaryDirectory() as folder:
        child = _child(fit_files(size, pathlib.Path(folder)), "")
    peak = (child["maxrss_kib"] - child["baseline_maxrss_kib"]) / 1024
    _log(f"  memory {size}² fit: {peak:.0f} MiB over the {child['baseline_maxrss_kib'] / 1024:.0f} MiB after imports")
    return {
        "size": size,
        "peak_mib": child["maxrss_kib"] / 1024,
        "after_imports_mib": child["baseline_maxrss_kib"] / 1024,
        "fit_mib": peak,
        "how": "a subprocess's peak RSS (VmHWM) after the fit less its peak after imports",
    }


def batched(count: int, size: int) -> dict:
    """`count` fits of the cylinder's light position and shininess to targets rendered at
    different values: phongfit.fit_many against a loop of phongfit.fit (both after compiling)."""
    import phongfit

    from .._params import parametrize

    if not hasattr(phongfit, "fit_many"):
        return {"status": "not available: phongfit.fit_many does not exist"}
    scene = cylinder(size)
    _, render_fn = parametrize(scene, FREE)
    render = jax.jit(render_fn)
    rng = np.random.default_rng(1)
    targets = [
        np.asarray(
            render(
                {
                    FREE[0]: np.float32([40.0, 80.0, 50.0]) * rng.uniform(0.8, 1.2, 3).astype(np.float32),
                    FREE[1]: np.float32(rng.uniform(10.0, 40.0)),
                }
            )
        )
        for _ in range(count)
    ]
    phongfit.fit(scene, targets[0], FREE, starts=1)
    phongfit.fit_many(scene, targets, FREE, starts=1)
    t0 = time.perf_counter()
    loop = [phongfit.fit(scene, t, FREE, starts=1) for t in targets]
    loop_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    many = phongfit.fit_many(scene, targets, FREE, starts=1)
    many_s = time.perf_counter() - t0
    agree = max(
        float(np.max(np.abs(a.values[p] - b.values[p]) / (1 + np.abs(b.values[p]))))
        for a, b in zip(many, loop)
        for p in FREE
    )
    row = {
        "fits": count,
        "size": size,
        "loop_s": loop_s,
        "fit_many_s": many_s,
        "speedup": loop_s / many_s,
        "max_relative_difference": agree,
    }
    _log(
        f"  batched: {count} fits at {size}², fit_many {many_s:.2f} s vs a loop {loop_s:.2f} s ({row['speedup']:.1f}x)"
    )
    return row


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
    _log("forward lighting")
    results["forward"] = forward(
        [1000, 10000] if quick else [1000, 10000, 100000, 1000000], [1, 8] if quick else [1, 4, 8], seconds
    )
    _log("derivatives")
    results["derivatives"] = derivatives(
        32 if quick else 256,
        [FREE] if quick else [FREE, FREE + ["objects.cylinder.material.diffuse", "objects.cylinder.material.specular"]],
        seconds,
    )
    _log("images")
    results["images"] = images([32, 64] if quick else [64, 128, 256, 512, 1024], seconds)
    results["big_mesh"] = [big_mesh(32, seconds, ("forward",))] if quick else [big_mesh(n, seconds) for n in (64, 384)]
    _log("fitting")
    results["fit"] = skipped if quick else fitting(256)
    results["compile"] = skipped if quick else cold_and_warm(256)
    results["command"] = skipped if quick else command(256)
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

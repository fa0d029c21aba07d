"""`phongfit bench`'s fitting rows: the ShadedCylinder fit against scipy's finite-difference
least squares, compile times cold and warm (fresh processes, JAX's persistent cache), `phongfit
fit` as a user types it, the peak memory of a fit, and fit_many against a loop of fits."""

import dataclasses
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

from .bench_common import FREE, TRUTH, cylinder, log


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
    log(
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


def fit_files(size: int, folder: pathlib.Path, image: str = "target.exr") -> tuple[pathlib.Path, pathlib.Path]:
    """The ShadedCylinder at size² as a scene file and its target, rendered at TRUTH, in `folder`
    as the `image` file (an EXR float image by default, a PNG as a user's 8-bit one): what
    `phongfit fit SCENE --target IMG --free ...` reads."""
    from .._io import write_image
    from .._scene import save_scene

    scene, target = _target(size)
    return save_scene(scene, folder / "scene.json"), write_image(folder / image, target)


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
    log(f"  cold fit {size}²: {row['cold']['total_s']:.1f} s in all; warm cache {row['warm']['total_s']:.1f} s")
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
    with tempfile.TemporaryDirectory() as folder:
        scene, png = fit_files(size, pathlib.Path(folder), "target.png")
        argv = [sys.executable, "-m", "phongfit", "fit", str(scene), "--target", str(png), "--free", *FREE]
        env = {**os.environ, "PHONGFIT_CACHE_DIR": str(pathlib.Path(folder) / "cache")}
        row = {"size": size}
        for name in ("cold", "warm"):
            t0 = time.perf_counter()
            subprocess.run(argv, env=env, capture_output=True, check=True, cwd=folder)
            row[f"{name}_s"] = time.perf_counter() - t0
    out = subprocess.run([sys.executable, "-c", _IMPORTS], capture_output=True, text=True, check=True)
    row.update(json.loads(out.stdout.strip().splitlines()[-1]))
    log(f"  phongfit fit {size}², default options: cold {row['cold_s']:.1f} s, warm {row['warm_s']:.1f} s")
    return row


def memory(size: int) -> dict:
    with tempfile.TemporaryDirectory() as folder:
        child = _child(fit_files(size, pathlib.Path(folder)), "")
    peak = (child["maxrss_kib"] - child["baseline_maxrss_kib"]) / 1024
    log(f"  memory {size}² fit: {peak:.0f} MiB over the {child['baseline_maxrss_kib'] / 1024:.0f} MiB after imports")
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
    log(f"  batched: {count} fits at {size}², fit_many {many_s:.2f} s vs a loop {loop_s:.2f} s ({row['speedup']:.1f}x)")
    return row


SPOT_PROBLEM = pathlib.Path(__file__).resolve().parents[3] / "fitting" / "torus_spot_floor.toml"  # a checkout's
SPOT_SIZE = (128, 96)


def import_time(env: dict | None = None) -> float:
    """I: the wall time of `python -c "import jax, equinox, optimistix"` in a fresh process."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import jax, equinox, optimistix"], env=env, check=True)
    return time.perf_counter() - t0


def spot_files(folder: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path, list[str]]:
    """The spot fit a user brings, in `folder`: fitting/torus_spot_floor.toml's scene at 128×96
    as a scene file, its target rendered at the problem's truth as an 8-bit PNG, and its free
    paths (a point light's position and linear attenuation, a spot's cutoff, the torus's
    shininess)."""
    from .._io import write_image
    from .._problems import load_problem
    from .._scene import save_scene, with_camera

    problem = load_problem(SPOT_PROBLEM)
    scene = with_camera(problem.views[0][0], dict(zip(("width", "height"), SPOT_SIZE)))
    target = dataclasses.replace(problem, views=((scene, None),)).targets()[0]
    return save_scene(scene, folder / "scene.toml"), write_image(folder / "target.png", target), list(problem.free)


def spot_command(env: dict | None = None) -> dict | str:
    """`phongfit fit` of the spot fit (`spot_files`) as a user types it, in fresh processes: I
    first (`import_time`), then the fit with an empty compilation cache, then with the one it
    filled; each in seconds and in multiples of I. `env`: the processes' environment."""
    if not SPOT_PROBLEM.is_file():
        return f"skipped: needs the repository's fitting/{SPOT_PROBLEM.name}"
    with tempfile.TemporaryDirectory() as folder:
        i = import_time(env)
        scene, png, free = spot_files(pathlib.Path(folder))
        argv = [sys.executable, "-m", "phongfit", "fit", str(scene), "--target", str(png), "--free", *free]
        env = {**(env or os.environ), "PHONGFIT_CACHE_DIR": str(pathlib.Path(folder) / "cache")}
        row = {"size": list(SPOT_SIZE), "free": free, "import_s": i}
        for name in ("cold", "warm"):
            t0 = time.perf_counter()
            out = subprocess.run(argv, env=env, capture_output=True, text=True, check=True, cwd=folder).stdout
            row[f"{name}_s"] = time.perf_counter() - t0
            row[f"{name}_vs_import"] = row[f"{name}_s"] / i
            row[f"{name}_report"] = next((line for line in out.splitlines() if line.startswith("solver:")), "")
    log(
        f"  spot fit {SPOT_SIZE[0]}×{SPOT_SIZE[1]}: cold {row['cold_s']:.1f} s ({row['cold_vs_import']:.1f}x I), "
        f"warm {row['warm_s']:.1f} s ({row['warm_vs_import']:.1f}x I); I = {i:.2f} s"
    )
    return row

"""phongfit's side of the peers benchmark: the task's sphere as a phongfit scene (a sphere
primitive, one world-frame point light with 1/d² falloff, a Blinn–Phong highlight of shininess
30), fitted as its documentation does it: `phongfit.fit(scene, target, free)` with the default
options, or with `--starts 1`.

    python phongfit_peer.py target OUT.npy [--size N]
    python phongfit_peer.py fit TARGET.npy [--size N] [--starts K] [--repeats R] [--cache DIR]

`fit` reports (a `@@ ` JSON line, task.py) the first fit's steps and error, the epoch time at
its end (the runner's cold time), the median of R more fits in the same process (warm) and of a
warm render of the image. `--cache DIR` keeps the compiled programs in JAX's persistent cache
there (`phongfit.enable_compilation_cache`), as the `phongfit` command does.
"""

import argparse
import time

start = time.perf_counter()

import jax  # noqa: E402
import numpy as np  # noqa: E402

import phongfit  # noqa: E402

imported = time.perf_counter() - start
import task  # noqa: E402

SHININESS = 30.0
FREE = ["lights.0.position", "objects.sphere.material.shininess"]


def scene(size: int, position, shininess: float) -> phongfit.Scene:
    light = [task.LIGHT, task.LIGHT, task.LIGHT, 1.0]
    return phongfit.load_scene(
        {
            "camera": {"eye": task.EYE, "fovy": task.FOVY, "width": size, "height": size},
            "light_model": {"ambient": [0.0, 0.0, 0.0, 1.0]},
            "lights": [
                {
                    "index": 0,
                    "position": [*map(float, position), 1.0],
                    "diffuse": light,
                    "specular": light,
                    "constant_attenuation": 0.0,
                    "quadratic_attenuation": 1.0,
                }
            ],
            "objects": [
                {
                    "name": "sphere",
                    "mesh": {"primitive": "sphere", "radius": task.RADIUS, "subdivisions": 4},
                    "material": {
                        "ambient": [0.0, 0.0, 0.0, 1.0],
                        "diffuse": [*task.DIFFUSE, 1.0],
                        "specular": [0.4, 0.4, 0.4, 1.0],
                        "shininess": shininess,
                    },
                }
            ],
        }
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["target", "fit"])
    parser.add_argument("path", help="the target's .npy file: written by `target`, read by `fit`")
    parser.add_argument("--size", type=int, default=task.SIZE, help="the image's width and height")
    parser.add_argument("--starts", type=int, help="fit's starts (default: phongfit's)")
    parser.add_argument("--repeats", type=int, default=3, help="warm fits after the first (0: none)")
    parser.add_argument("--cache", help="JAX's persistent compilation cache folder (default: none)")
    args = parser.parse_args()
    if args.what == "target":
        np.save(args.path, phongfit.render(scene(args.size, task.POSITION, SHININESS)))
        return
    if args.cache:
        phongfit.enable_compilation_cache(args.cache)
    initial = scene(args.size, task.START * task.POSITION, task.START * SHININESS)
    target = np.load(args.path)
    fitted = phongfit.fit(initial, target, FREE, starts=args.starts)
    cold_end = time.time()
    row = {
        "import_s": imported,
        "first_fit_s": time.perf_counter() - start - imported,
        "cold_end": cold_end,
        "compile_s": fitted.compile_time,
        "steps": fitted.num_steps,
        "error": task.relative_error(fitted.values[FREE[0]], fitted.values[FREE[1]], SHININESS),
        "versions": f"jax {jax.__version__} ({jax.default_backend()})",
    }
    if args.repeats:
        row["warm_s"] = task.median_time(lambda: phongfit.fit(initial, target, FREE, starts=args.starts), args.repeats)
        params, render_fn = phongfit.parametrize(initial, FREE)
        render = jax.jit(render_fn)
        render(params).block_until_ready()
        row["forward_s"] = task.median_time(lambda: render(params).block_until_ready(), 10)
    task.report(**row)


if __name__ == "__main__":
    main()

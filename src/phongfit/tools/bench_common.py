"""What the bench's modules share: the ShadedCylinder fit's free values and truths, the
material and lights of the lighting rows, the spot fit's goal, and how they time and log."""

import sys
import time

import numpy as np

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
SPOT_GOAL = 15  # the spot fit's cold time at most, in multiples of I (`bench_fit.spot_command`)


def log(*args) -> None:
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


def cylinder(size: int):
    """The built-in ShadedCylinder drawn at size × size."""
    from .._scene import default_scene, with_camera

    return with_camera(default_scene(), {"width": size, "height": size})

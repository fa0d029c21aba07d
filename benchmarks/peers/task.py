"""The task every peer does, and the line each reports: recover a point light's position and a
material's roughness (Mitsuba) or shininess (phongfit) from a render of a sphere, each peer's
target its own render at the truth, from a start 20% off (every value times 1.2).

The scene, the same in both renderers: a sphere of radius 1.5 at the origin seen from
(0, 0, 8) with a 30° vertical field of view, square images, one point light at (3, 4, 10) with
1/d² falloff, a reddish diffuse colour and a grey highlight.
"""

import json
import time

import numpy as np

EYE = [0.0, 0.0, 8.0]
FOVY = 30.0
RADIUS = 1.5
DIFFUSE = [0.6, 0.3, 0.2]  # the material's diffuse colour (Mitsuba: its diffuse reflectance)
LIGHT = 100.0  # GL's light diffuse and specular; Mitsuba's point light intensity is π times this
POSITION = np.array([3.0, 4.0, 10.0])  # the light's true position
START = 1.2  # the start: every true value times this
TOLERANCE = 1e-3  # the relative error a fit must reach
SIZE = 256


def relative_error(position, value, true_value: float) -> float:
    """The larger of the position's (max |Δ| / max |truth|) and the material value's relative errors."""
    position_error = np.abs(np.asarray(position, dtype=float) - POSITION).max() / np.abs(POSITION).max()
    return float(max(position_error, abs(float(value) - true_value) / true_value))


def median_time(function, repeats: int) -> float:
    """The median wall time of `repeats` calls of `function`."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def report(**row) -> None:
    """The one line the runner reads: `@@ ` and the row as JSON."""
    print("@@ " + json.dumps(row), flush=True)

"""The lab's hidden change: one group of the shown scene's values, as `explain` groups them (any
light's position, colours, attenuation or spot; any object's colours or shininess; the light
model's ambient), changed at random by enough to see and within GL's ranges, for the page to
name and fit."""

import numpy as np

import phongfit

from ..._explain import candidate_groups
from ..._scene import Scene

TRIES = 20  # groups drawn before giving up on a change that shows
VISIBLE = 0.05  # the least change of some pixel's colour that counts as seen


def hidden_change(scene: Scene, rng: np.random.Generator) -> tuple[str, dict[str, np.ndarray], np.ndarray]:
    """(the group's name, its changed values by path, the changed scene's (H, W, 4) render)."""
    groups = [g for g in candidate_groups(scene) if g.paths]
    for _ in range(TRIES):
        group = groups[rng.integers(len(groups))]
        start, render = phongfit.parametrize(scene, list(group.paths))
        start = {p: np.asarray(v, np.float64) for p, v in start.items()}
        values = {p: np.asarray(_changed(scene, p, v, rng), np.float32) for p, v in start.items()}
        image = np.asarray(render(values))
        if np.abs(image - np.asarray(render({p: v.astype(np.float32) for p, v in start.items()}))).max() > VISIBLE:
            return group.name, values, image
    raise ValueError("no change of this scene's values shows in its image")


def _changed(scene: Scene, path: str, value: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """`value` at `path` changed by its kind of value: a position moved by up to half its
    distance, colours dimmed (a light's and the model's ambient, and emission, kept), the
    linear attenuation raised, a spot turned and its exponent drawn anew, a shininess drawn."""
    key = path.rsplit(".", 1)[1]
    if key == "position":
        return value + rng.uniform(-0.5, 0.5, 3) * np.maximum(np.abs(value), 5.0)
    if key in ("diffuse", "specular") or path == "light_model.ambient":
        return np.clip(value * rng.uniform(0.4, 0.9, 3), 0.0, 1.0)
    if key == "linear_attenuation":
        return value + rng.uniform(0.3, 1.0) / _distance(scene, path)
    if key == "spot_direction":
        turned = value / np.linalg.norm(value) + rng.uniform(-0.15, 0.15, 3)
        return turned / np.linalg.norm(turned)
    if key == "spot_exponent":
        return np.float64(rng.uniform(0.0, 30.0))
    if key == "shininess":
        return np.float64(rng.uniform(5.0, 60.0))
    return value


def _distance(scene: Scene, path: str) -> float:
    """How far the light of `path` is from the point the camera looks at."""
    light = scene.lights[scene.light_position(int(path.split(".")[1]))]
    return max(float(np.linalg.norm(np.asarray(light.position) / light.w - scene.camera.center)), 1.0)

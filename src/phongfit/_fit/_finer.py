"""The model's own discretisation, as an error of the fit on a target the model did not make.

phongfit draws tessellated primitives, lights them per vertex (or per pixel) and samples each
pixel at its centre. Another renderer, or a camera, shows the smooth surface lit at every point
and averaged over each pixel's area. That difference is smooth and systematic: the fit absorbs
it into its values as a bias, which no spread of the residuals reveals. Its size is estimated
from the model itself: the scene drawn finer (every object lit per pixel, its primitive
tessellated finer, 2×2 samples averaged per pixel) at the fitted values changes the render by
Δ, and a Gauss–Newton fit to that render would move the unknowns by δ = J⁺·Δ (rows weighted as
the residuals). δδᵀ is added to their covariance where the target shows a model mismatch."""

import numpy as np

from .._render import render
from .._scene import Scene, load_scene, scene_to_dict
from .._state import Lighting
from ._problem import Problem

SAMPLES = 2  # per pixel side: the finer render's pixels are averaged in SAMPLES×SAMPLES blocks
FINER = {  # each primitive's tessellation, finer (a sphere of 6 subdivisions and more is kept)
    "sphere": {"subdivisions": lambda n: max(n, min(n + 2, 6))},
    "cylinder": {"strips": lambda n: 4 * n},
    "torus": {"major_sections": lambda n: 2 * n, "minor_sections": lambda n: 2 * n},
}


def finer(scene: Scene) -> Scene:
    """`scene` drawn finer: every object lit per pixel, its primitive tessellated finer (mesh
    files and the flat primitives as they are) and the image SAMPLES times wider and higher."""
    data = scene_to_dict(scene)
    data["camera"]["width"] *= SAMPLES
    data["camera"]["height"] *= SAMPLES
    for obj in data["objects"]:
        obj["lighting"] = "pixel"
        for key, grow in FINER.get(obj["mesh"].get("primitive"), {}).items():
            obj["mesh"][key] = grow(obj["mesh"][key])
    return load_scene(data)


def averaged(image: np.ndarray) -> np.ndarray:
    """A finer render's SAMPLES×SAMPLES blocks averaged: (H·S, W·S, C) -> (H, W, C)."""
    height, width = image.shape[0] // SAMPLES, image.shape[1] // SAMPLES
    return image.reshape(height, SAMPLES, width, SAMPLES, -1).mean(axis=(1, 3))


def discretisation_shift(
    problem: Problem,
    scenes: list[Scene],
    lighting: Lighting,
    renders: list[np.ndarray],
    jacobian: np.ndarray,
    hold: np.ndarray,
) -> np.ndarray | None:
    """δ = J⁺·Δ (see the module), over the unknowns that are not held, from the model's own
    `renders` of each view's fitted pixels at the solution; None where the finer render does not
    fit the targets better than the model's own: then the mismatch is not the model's
    discretisation, and this is no estimate of it."""
    change, coarse_cost, fine_cost = [], 0.0, 0.0
    views = zip(scenes, renders, problem.targets, problem.pixels, problem.weights)
    for scene, coarse, target, pixels, weights in views:
        pixels, weights, target = np.asarray(pixels), np.asarray(weights)[:, None], np.asarray(target)
        coarse = np.asarray(coarse, np.float64)
        fine = averaged(np.asarray(render(finer(scene).with_lighting(lighting)), np.float64)).reshape(-1, 4)
        fine = fine[pixels, :3]
        change.append((weights * (fine - coarse)).ravel())
        coarse_cost += float(np.sum((weights * (coarse - target)) ** 2))
        fine_cost += float(np.sum((weights * (fine - target)) ** 2))
    if fine_cost >= coarse_cost:
        return None
    free = jacobian * (hold == 0)
    return np.linalg.lstsq(free, np.concatenate(change), rcond=None)[0]

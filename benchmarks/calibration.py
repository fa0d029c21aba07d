"""How calibrated the fit's standard errors are: the RMS of z = (fitted − truth)/stderr over
in-model 8-bit targets, noise-free or noisy, of three scenes, each fitted from its scene's own
values in one `fit_many` batch, the truths drawn at random around them:

- cylinder: the ShadedCylinder, the light's position and the shininess (4 values a fit);
- sphere: a shiny sphere under a point light, the light's position and the shininess (4);
- torus: a torus over a floor, a point light with linear attenuation: the light's position, its
  linear attenuation and the torus's shininess (5).

An RMS near 1 is calibrated; under 1 the errors are too large, over 1 too small.

    python benchmarks/calibration.py SCENE [--fits 16] [--noise 0] [--size 64] [--seed 2]
"""

import argparse
import copy
import time

import numpy as np

import phongfit

SPHERE = {
    "camera": {"eye": [0.0, 0.0, 8.0], "fovy": 30.0},
    "light_model": {"ambient": [0.2, 0.2, 0.2, 1.0]},
    "lights": [{"position": [3.0, 4.0, 10.0, 1.0]}],
    "objects": [
        {
            "name": "sphere",
            "mesh": {"primitive": "sphere", "radius": 1.5, "subdivisions": 4},
            "material": {"ambient_and_diffuse": [0.3, 0.15, 0.1, 1.0], "specular": [1, 1, 1, 1], "shininess": 10.0},
        }
    ],
}
TORUS = {
    "camera": {"eye": [0.0, -6.0, 5.0], "center": [0, 0, 0], "up": [0, 0, 1], "fovy": 40.0},
    "light_model": {"ambient": [0.1, 0.1, 0.1, 1.0]},
    "lights": [{"position": [1.0, -1.0, 3.0, 1.0], "linear_attenuation": 0.3, "frame": "world"}],
    "objects": [
        {
            "name": "torus",
            "mesh": {
                "primitive": "torus",
                "major_radius": 1.0,
                "minor_radius": 0.4,
                "major_sections": 24,
                "minor_sections": 12,
            },
            "model_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.5], [0, 0, 0, 1]],
            "material": {"ambient_and_diffuse": [0.3, 0.5, 0.8, 1], "specular": [0.8, 0.8, 0.8, 1], "shininess": 20.0},
        },
        {
            "name": "floor",
            "mesh": {"primitive": "plane", "size": [6.0, 6.0]},
            "material": {"ambient_and_diffuse": [0.6, 0.6, 0.6, 1]},
        },
    ],
}


def problem(name: str, size: int, rng: np.random.Generator, count: int):
    """The start scene, the free paths and `count` truths (path → value) of scene `name`."""
    if name == "cylinder":
        scene = phongfit.scene_to_dict(phongfit.default_scene())
        free = ["lights.0.position", "objects.cylinder.material.shininess"]
        draw = lambda: {free[0]: np.r_[50.0, 100.0, 30.0] + rng.uniform(-15, 15, 3), free[1]: rng.uniform(5, 30)}
    elif name == "sphere":
        scene, free = copy.deepcopy(SPHERE), ["lights.0.position", "objects.sphere.material.shininess"]
        draw = lambda: {free[0]: np.r_[3.0, 4.0, 10.0] + rng.uniform(-1.5, 1.5, 3), free[1]: rng.uniform(6, 40)}
    else:
        scene = copy.deepcopy(TORUS)
        free = ["lights.0.position", "lights.0.linear_attenuation", "objects.torus.material.shininess"]
        draw = lambda: {
            free[0]: np.r_[1.0, -1.0, 3.0] + rng.uniform(-0.7, 0.7, 3),
            free[1]: rng.uniform(0.1, 0.5),
            free[2]: rng.uniform(8, 40),
        }
    scene["camera"].update(width=size, height=size)
    return phongfit.load_scene(scene), free, [draw() for _ in range(count)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scene", choices=["cylinder", "sphere", "torus"])
    parser.add_argument("--fits", type=int, default=16)
    parser.add_argument("--noise", type=float, default=0.0, help="σ of Gaussian noise added before the rounding")
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--seed", type=int, default=2)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    scene, free, truths = problem(args.scene, args.size, rng, args.fits)
    _, render_fn = phongfit.parametrize(scene, free)
    targets = []
    for truth in truths:
        image = np.asarray(render_fn({p: np.float32(v) for p, v in truth.items()}))[..., :3]
        image = image + rng.normal(0.0, args.noise, image.shape) * (args.noise > 0)
        targets.append(np.round(255 * np.clip(image, 0, 1)).astype(np.uint8))
    t0 = time.perf_counter()
    results = phongfit.fit_many(scene, targets, free)
    flat = lambda values: np.concatenate([np.ravel(values[p]) for p in free])
    z = np.array([(flat(r.values) - flat(t)) / flat(r.stderr) for r, t in zip(results, truths)])
    print(
        f"{args.scene} {args.size}px, noise {args.noise:g}: {z.size} values over {len(results)} fits "
        f"({time.perf_counter() - t0:.0f} s): RMS z {np.sqrt(np.mean(z**2)):.2f} (per value "
        f"{np.round(np.sqrt(np.mean(z**2, axis=0)), 2).tolist()}), largest |z| {np.abs(z).max():.2f}, "
        f"within 3: {np.mean(np.abs(z) <= 3):.0%}; widened at most {max(r.mismatch.widened for r in results):.2f}x"
    )


if __name__ == "__main__":
    main()

"""Autodiff against central finite differences, in float64, through `parametrize`'s render_fn:
every free path the fitter accepts, under each light kind (directional, point, spot), both viewer
modes, both specular models, one- and two-sided lighting, GL_NORMALIZE on and off, and smooth,
flat and per-pixel lighting; `jax.test_util.check_grads` in both modes; ⟨u, J v⟩ = ⟨Jᵀu, v⟩;
and `phongfit check-grads`.

The scenes keep clear of the equation's kinks, and a test checks that they do: every shading
point is away from n·L = 0 and from the spot cone's edge, and every lit colour from the clamp at
0 and 1, by margins far above what a step moves them."""

import functools
import json
from typing import NamedTuple

import jax
import jax.numpy as jnp
import jax.test_util
import numpy as np
import pytest
from helpers import COUNTED, one_vertex_scene

import phongfit
from phongfit.internals import DEFAULT_STEP, finite_difference_steps, main

SIZE = 24


class Config(NamedTuple):
    """One scene's choices: the light's kind, the viewer, the specular model, TWO_SIDE,
    GL_NORMALIZE, the shading, and whether ambient and diffuse are one free value."""

    kind: str
    local_viewer: bool
    specular: str
    two_side: bool
    normalize: bool
    shading: str
    tied: bool

    def __str__(self):
        return "-".join(
            [
                self.kind,
                "local" if self.local_viewer else "infinite",
                self.specular,
                "two_side" if self.two_side else "one_side",
                "normalize" if self.normalize else "unnormalized",
                self.shading,
            ]
            + ["ambient_and_diffuse"] * self.tied
        )


# each choice of each factor at least twice; each light kind with both viewers and both specular
# models, and every pairing of viewer and specular model
CONFIGS = [
    Config("directional", False, "blinn", False, True, "smooth", False),
    Config("point", True, "phong", True, False, "flat", True),
    Config("spot", False, "phong", True, True, "pixel", False),
    Config("directional", True, "phong", True, False, "pixel", True),
    Config("point", False, "blinn", False, True, "flat", False),
    Config("spot", True, "blinn", False, False, "smooth", True),
]

LIGHTS = {
    "directional": {"position": [0.4, 0.5, 1.1, 0.0]},
    "point": {
        "frame": "world",
        "position": [2.0, 2.5, 6.0, 1.0],
        "constant_attenuation": 0.8,
        "linear_attenuation": 0.05,
        "quadratic_attenuation": 0.01,
    },
    "spot": {
        "position": [-1.0, 1.5, -3.0, 1.0],
        "spot_direction": [1.1, -1.45, -7.0],
        "spot_cutoff": 35.0,
        "spot_exponent": 4.0,
        "constant_attenuation": 1.0,
        "linear_attenuation": 0.02,
        "quadratic_attenuation": 0.004,
    },
}


def _patch(centre, *, facing_camera: bool, n: int = 4, half: float = 0.9, bump: float = 0.15):
    """A bumpy n×n grid z = b·sin 2x·cos 2y about `centre`, its normals of length 0.8-0.95 (so
    GL_NORMALIZE matters); facing away from the camera (back faces in view, lit from the camera
    side under TWO_SIDE), or towards it."""
    u = np.linspace(-half, half, n)
    x, y = (a.ravel() for a in np.meshgrid(u, u))
    z = bump * np.sin(2 * x) * np.cos(2 * y)
    normal = np.stack(
        [-2 * bump * np.cos(2 * x) * np.cos(2 * y), 2 * bump * np.sin(2 * x) * np.sin(2 * y), np.ones_like(x)], 1
    )
    normal *= np.linspace(0.8, 0.95, n * n)[:, None] / np.linalg.norm(normal, axis=1, keepdims=True)
    cells = [
        (i * n + j, i * n + j + 1, (i + 1) * n + j + 1, (i + 1) * n + j) for i in range(n - 1) for j in range(n - 1)
    ]
    faces = [f for a, b, c, d in cells for f in ((a, b, c), (a, c, d))]
    if not facing_camera:
        normal, faces = -normal, [f[::-1] for f in faces]
    return np.stack([x, y, z], 1) + centre, normal, np.asarray(faces)


def _mesh() -> dict:
    """Two patches: one facing the camera above, one facing away below."""
    parts = [_patch([0.0, 1.0, 0.0], facing_camera=True), _patch([0.0, -1.0, 0.0], facing_camera=False)]
    offsets = np.cumsum([0] + [len(v) for v, _, _ in parts])
    return {
        "vertices": np.concatenate([v for v, _, _ in parts]).tolist(),
        "normals": np.concatenate([n for _, n, _ in parts]).tolist(),
        "faces": np.concatenate([f + o for (_, _, f), o in zip(parts, offsets)]).tolist(),
    }


def _material(back: bool, tied: bool) -> dict:
    tint = np.array([1.0, 0.85, 0.7])[:: -1 if back else 1]
    material = {
        "ambient": [*(0.3 * tint), 1.0],
        "diffuse": [*(0.55 * tint), 0.8],
        "specular": [*(0.45 * tint), 1.0],
        "emission": [*(0.06 * tint), 1.0],
        "shininess": 6.0 if back else 5.0,
    }
    if tied:
        material["ambient_and_diffuse"] = material.pop("diffuse")
        del material["ambient"]
    return material


def gradient_scene(config: Config) -> dict:
    """One light of `config.kind` on one object of two patches, as `config` says."""
    light = {
        "index": 0,
        "ambient": [0.05, 0.04, 0.03, 1.0],
        "diffuse": [0.6, 0.5, 0.7, 1.0],
        "specular": [0.5, 0.6, 0.55, 1.0],
        **LIGHTS[config.kind],
    }
    obj = {
        "name": "patches",
        "mesh": _mesh(),
        "material": _material(False, config.tied),
        "shade_model": "flat" if config.shading == "flat" else "smooth",
        "lighting": "pixel" if config.shading == "pixel" else "vertex",
        "normalize": config.normalize,
    }
    if config.two_side:
        obj["back_material"] = _material(True, config.tied)
    return {
        "camera": {
            "eye": [0.0, 0.0, 10.0],
            "center": [0.0, 0.0, 0.0],
            "width": SIZE,
            "height": SIZE,
            "clear_color": [0.1, 0.2, 0.3, 1.0],
        },
        "light_model": {
            "ambient": [0.1, 0.12, 0.08, 1.0],
            "local_viewer": config.local_viewer,
            "two_side": config.two_side,
            "specular": config.specular,
        },
        "lights": [light],
        "objects": [obj],
    }


def free_paths(scene: dict) -> list[str]:
    """Every path the fitter accepts for this scene."""
    paths = ["light_model.ambient"]
    for light in scene["lights"]:
        keys = ["position", "ambient", "diffuse", "specular"]
        if light["position"][3] != 0:
            keys += ["constant_attenuation", "linear_attenuation", "quadratic_attenuation"]
        if "spot_cutoff" in light:
            keys += ["spot_direction", "spot_cutoff", "spot_exponent"]
        paths += [f"lights.{light['index']}.{key}" for key in keys]
    sides = ["material", "back_material"] if scene["light_model"]["two_side"] else ["material"]
    for obj in scene["objects"]:
        for side in sides:
            paths += [f"objects.{obj['name']}.{side}.{key}" for key in obj[side]]
    return paths


CASES = [(config, path) for config in CONFIGS for path in free_paths(gradient_scene(config))]


def margins(scene, render_fn, image) -> dict[str, float]:
    """How far the scene's shading points are from each kink, in numpy, over both sides:
    |n·L|/|n| (the diffuse max(0, ·) and the specular's step f_i), s − cos(cutoff) (every point
    inside the cone), and the lit RGB, of vertices and of pixels, from 0 and from 1. (The lobe
    max(0, n·h)^s, s ≥ 5 here, has s − 1 continuous derivatives at n·h = 0.)"""
    view = scene.camera.view_matrix()
    worst = {"n_dot_L": np.inf, "spot_edge": np.inf}
    for points, obj in zip(render_fn.model.renderer.points, scene.objects):
        vertex, normal = np.asarray(points.position), np.asarray(points.normal)
        for light in (scene.lights[s] for s in scene.light_slots(obj)):
            m = (view if light.frame == "world" else np.eye(4)) @ light.model_matrix
            p = m @ light.homogeneous
            direction = np.broadcast_to(p[:3], vertex.shape) if p[3] == 0 else p[:3] / p[3] - vertex
            direction = direction / np.linalg.norm(direction, axis=1, keepdims=True)
            cosine = np.sum(normal * direction, 1) / np.linalg.norm(normal, axis=1)
            worst["n_dot_L"] = min(worst["n_dot_L"], float(np.min(np.abs(cosine))))
            if light.spot:
                axis = m[:3, :3] @ light.spot_direction
                s = -direction @ (axis / np.linalg.norm(axis))
                worst["spot_edge"] = min(worst["spot_edge"], float(np.min(s - np.cos(np.radians(light.spot_cutoff)))))
    pixels = image.reshape(-1, 4)[np.asarray(render_fn.model.renderer.pixel), :3]
    vertices = [colour[:, :3] for pair in phongfit.shade_vertices(scene) for colour in pair]
    rgb = np.concatenate([pixels, *vertices])
    worst["colour_from_0"], worst["colour_from_1"] = float(rgb.min()), float(1 - rgb.max())
    return worst


@functools.cache
def jacobians(config):
    """(analytic, numeric, column ranges per path, steps, margins, render_fn, params) for one scene
    with every path free: the Jacobian of the image by forward mode, and by central differences with the checker's
    steps, from one compiled program: JVPs along e_i at x0, at x0 + h_i e_i and at x0 − h_i e_i,
    whose primal outputs are the differences' images."""
    scene = phongfit.load_scene(gradient_scene(config))
    free = free_paths(gradient_scene(config))
    with jax.enable_x64(True):
        params, render_fn = phongfit.parametrize(scene, free)
        shapes = [np.shape(params[p]) for p in free]
        sizes = [int(np.prod(s)) for s in shapes]
        x0 = np.concatenate([np.ravel(params[p]) for p in free])

        def image(x):
            parts = jnp.split(x, np.cumsum(sizes)[:-1])
            return jnp.ravel(render_fn({p: v.reshape(s) for p, v, s in zip(free, parts, shapes)}))

        steps = finite_difference_steps(scene, free, params, DEFAULT_STEP)
        eye = np.eye(len(x0))
        points = np.concatenate([x0 + 0 * eye, x0 + steps[:, None] * eye, x0 - steps[:, None] * eye])
        primal, tangent = jax.jit(jax.vmap(lambda x, t: jax.jvp(image, (x,), (t,))))(points, np.tile(eye, (3, 1)))
        n = len(x0)
        analytic = np.asarray(tangent[:n]).T
        numeric = (np.asarray(primal[n : 2 * n]) - np.asarray(primal[2 * n :])).T / (2 * steps)
        kinks = margins(scene, render_fn, np.asarray(primal[0]))
    ends = np.cumsum([0] + sizes)
    return analytic, numeric, {p: (a, b) for p, a, b in zip(free, ends[:-1], ends[1:])}, steps, kinks, render_fn, params


TALLY = {"components": 0, "passed": 0, "paths": 0}


@pytest.fixture(autouse=True)
def summary():
    """The running tally after each test: the last one printed is the file's count."""
    yield
    if TALLY["paths"]:
        print(
            f"{COUNTED}gradient checks: {TALLY['paths']} paths in {len(CONFIGS)} scenes, "
            f"{TALLY['components']} components tried, {TALLY['passed']} within 1e-6"
        )


@pytest.mark.parametrize("config", CONFIGS, ids=str)
def test_scenes_keep_clear_of_kinks(config):
    kinks = jacobians(config)[4]
    assert kinks["n_dot_L"] > 0.05 and kinks["spot_edge"] > 0.02, kinks
    assert kinks["colour_from_0"] > 0.01 and kinks["colour_from_1"] > 0.01, kinks


@pytest.mark.parametrize("config,path", CASES, ids=[f"{c}-{p}" for c, p in CASES])
def test_autodiff_matches_central_differences(config, path):
    analytic, numeric, columns, steps, *_ = jacobians(config)
    a, b = columns[path]
    TALLY["paths"] += 1
    for column in range(a, b):
        TALLY["components"] += 1
        exact, approx = analytic[:, column], numeric[:, column]
        if path.endswith("spot_cutoff"):  # a vertex is in the cone or not: no derivative but zero
            assert np.all(exact == 0) and np.all(approx == 0)
        else:
            # pixels are in [0, 1]: a difference quotient's own rounding error is about ε/h
            scale, rounding = np.max(np.abs(approx)), 1e2 * np.finfo(np.float64).eps / steps[column]
            assert scale > 1e3 * rounding, f"{path}[{column - a}] does not change the image"
            error = np.max(np.abs(exact - approx)) / scale
            assert error <= 1e-6 + rounding / scale, f"{path}[{column - a}]: relative error {error:.2e}"
        TALLY["passed"] += 1


def test_check_grads_forward_and_reverse():
    scene = phongfit.load_scene(gradient_scene(CONFIGS[0]))
    free = ["lights.0.position", "lights.0.specular", "objects.patches.material.shininess", "light_model.ambient"]
    with jax.enable_x64(True):
        params, render_fn = phongfit.parametrize(scene, free)
        jax.test_util.check_grads(jax.jit(render_fn), (params,), order=1, modes=("fwd", "rev"), eps=1e-5)


@pytest.mark.parametrize("config", [CONFIGS[4]], ids=str)
def test_vjp_agrees_with_the_forward_mode_jacobian(config):
    """⟨u, J v⟩ = ⟨Jᵀu, v⟩ for random u and v: J from forward mode, Jᵀu from reverse mode."""
    analytic, _, _, _, _, render_fn, params = jacobians(config)
    free = list(params)
    rng = np.random.default_rng(1)
    u, v = rng.standard_normal(analytic.shape[0]), rng.standard_normal(analytic.shape[1])
    with jax.enable_x64(True):
        (pulled,) = jax.jit(lambda p, u: jax.vjp(render_fn, p)[1](u.reshape(SIZE, SIZE, 4)))(params, u)
    right = float(np.dot(np.concatenate([np.ravel(pulled[p]) for p in free]), v))
    left = float(u @ (analytic @ v))
    assert abs(left) > 1e-2
    assert left == pytest.approx(right, rel=1e-12)


def test_check_gradients_passes_a_smooth_scene_and_flags_a_kink():
    scene = phongfit.load_scene(gradient_scene(CONFIGS[3]))
    checks = phongfit.check_gradients(scene, ["lights.0.position", "objects.patches.back_material.shininess"])
    assert [(c.path, c.component) for c in checks] == [("lights.0.position", k) for k in range(3)] + [
        ("objects.patches.back_material.shininess", 0)
    ]
    assert not any(c.flagged for c in checks), checks
    assert all(c.relative_error < 1e-6 and abs(c.analytic) > 1e-5 for c in checks)
    # a vertex on the cone's edge: its image jumps as the cutoff moves by a step
    edge = phongfit.load_scene(kink_scene())
    (check,) = phongfit.check_gradients(edge, ["lights.0.spot_cutoff"])
    assert check.flagged and check.analytic == 0 and abs(check.numeric) > 1e3


def kink_scene() -> dict:
    """One vertex straight ahead of a spot at the eye, on its 40° cone's edge."""
    angle = np.radians(40.0)
    light = {
        "position": [0.0, 0.0, 0.0, 1.0],
        "spot_direction": [float(np.sin(angle)), 0.0, float(-np.cos(angle))],
        "spot_cutoff": 40.0,
    }
    return one_vertex_scene(lights=[light])


def test_cli_check_grads_exit_codes(tmp_path, capsys):
    smooth = tmp_path / "smooth.json"
    smooth.write_text(json.dumps(gradient_scene(CONFIGS[3])))
    free = ["lights.0.position", "objects.patches.back_material.shininess"]  # as above: compiled once
    assert main(["check-grads", str(smooth), "--free", *free]) == 0
    out = capsys.readouterr().out
    assert "0 of 4 components over the tolerance 1e-06" in out
    assert out.count("lights.0.position") == 4 and "over tolerance" not in out.replace("over the tolerance", "")

    edge = tmp_path / "edge.json"
    edge.write_text(json.dumps(kink_scene()))
    assert main(["check-grads", str(edge), "--free", "lights.0.spot_cutoff"]) == 1
    out = capsys.readouterr().out
    assert "<-- over tolerance" in out and "1 of 1 components" in out

    assert main(["check-grads", str(smooth), "--free", "lights.7.position"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "GL_LIGHT7" in err and "Traceback" not in err
    assert main(["check-grads", str(smooth), "--free", "lights.0.diffuse", "--step", "0"]) == 2

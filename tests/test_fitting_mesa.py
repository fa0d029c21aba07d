"""Fitting against Mesa: 8-bit targets rendered by a real GL (OSMesa, llvmpipe) from the true
scene, fitted from perturbed starts. The requirement checked: on such targets the truth lies within
3 reported standard errors for at least 95% of the fitted values over 40 seeds, and every fit
recovers the truth (within 5 standard errors and a few per cent).

Problems (from fitting/: those whose values the images determine and that GL can draw), and
seeds for the noise-free / the noisy test (fewer noisy seeds on the slower problems, for time):

    highlight_shininess_specular  sphere 96x96: shininess, specular RGB          40 / 40 seeds
    two_objects_two_lights        two spheres 128x96: two materials, 10 values   40 / 20 seeds
    shaded_cylinder_light         ShadedCylinder 256x256: the light's position   40 / 20 seeds
    near_light_attenuation        skipped: its floor is lit per pixel, which GL cannot do

A seed picks the truth (seed 0: the file's; the others move every free value by up to ±10%), the
start (every value up to ±40% from that truth; a light position up to ±20% per coordinate) and
the target. The truth varies because the rounding error of one 8-bit render is one fixed draw: with
a single truth, all seeds would share it and 40 seeds would test it once.

- noise-free test: Mesa's own 8-bit render (glReadPixels of an RGBA8 buffer). Rounding is the
  only error; the fit's quantisation model (errors fully correlated within each region of equal
  8-bit value) is all that stands behind the standard errors.
- noisy test: Mesa's float render (an OSMesa GL_FLOAT buffer, same GL state and draw calls) plus
  Gaussian noise, σ 0.005 on even seeds and 0.01 on odd ones, rounded to 8 bits once, as a camera
  would. Noise is not added to Mesa's 8-bit image: re-rounding it keeps the first rounding's
  correlated error but breaks up the equal-value regions the fit detects it by. On the cylinder
  that gave rms z 1.32 and 3 of 80 seeds outside 3 standard errors at σ 0.005 (0.87 and none with
  one rounding; 1.08 vs 0.94 at σ 0.01).

Only inner pixels are fitted (`mask`): those whose 3x3 neighbourhood is the same object in Mesa's
id render, since rasterisers may differ at silhouettes (see test_mesa_conformance.py).

Light-position starts lie on one lattice sphere (coordinates in 1/16 units with one integer sum of
squares), so that every seed's start is exactly as far from the origin: the position's
reparameterisation scale is taken from the start's distance, and each new scale compiles a new
solver (~10 s on 256x256).

Run with -s to see, per problem, Mesa against phongfit at the truth, the coverage counts, rms and
worst z-scores, and how often the solver reported convergence.
"""

import os
import sys
import time

import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import gl_reference as gl  # noqa: E402
from helpers import COUNTED

import phongfit  # noqa: E402
from phongfit import load_problem  # noqa: E402

pytestmark = [pytest.mark.mesa, pytest.mark.skipif(not gl.AVAILABLE, reason=gl.REASON or "OSMesa unavailable")]

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# name: (seeds without noise, seeds with noise, relative accuracy every fit must reach on every value)
PROBLEMS = {
    "highlight_shininess_specular": (40, 40, 0.01),
    "two_objects_two_lights": (40, 20, 0.03),
    "shaded_cylinder_light": (40, 20, 0.10),
    "near_light_attenuation": (40, 40, 0.05),
}
NOISE = (0.005, 0.01)  # σ of the Gaussian noise on even / odd seeds
SLOW_8BIT = ("two_objects_two_lights", "shaded_cylinder_light")  # their 40 noise-free seeds: over ~20 s
COVERAGE = 0.95  # fraction of values whose truth must lie within 3 standard errors
Z_COVER, Z_MAX = 3.0, 5.0
TRUTH_SPREAD = 0.1
COLOUR_SPREAD, POSITION_SPREAD = 0.4, 0.2


_FLOAT_BUFFERS: dict = {}


def _gl_render_float(scene) -> np.ndarray:
    """Mesa's (H, W, 4) image of the scene from a float32 colour buffer (OSMesa with GL_FLOAT),
    row 0 at the top: the same GL state and draw calls as gl_reference.gl_render_uint8, but before
    any rounding to 8 bits. Uses gl_reference's context and state helpers; the buffer is kept
    alive for the life of the process, as gl_reference keeps its own."""
    camera = scene.camera
    key = (int(camera.width), int(camera.height))
    if key not in _FLOAT_BUFFERS:
        _FLOAT_BUFFERS[key] = gl.arrays.GLfloatArray.zeros((key[1], key[0], 4))
        gl._KEEP_ALIVE.append(_FLOAT_BUFFERS[key])
    if not gl.osmesa.OSMesaMakeCurrent(gl._CONTEXT, _FLOAT_BUFFERS[key], gl.GL.GL_FLOAT, *key):
        raise RuntimeError("OSMesaMakeCurrent refused a GL_FLOAT colour buffer")
    GL = gl.GL
    gl._reset_state()
    GL.glViewport(0, 0, *key)
    GL.glMatrixMode(GL.GL_PROJECTION)
    GL.glLoadMatrixd(gl._gl_matrix(camera.projection_matrix()))
    GL.glMatrixMode(GL.GL_MODELVIEW)
    GL.glLoadIdentity()
    GL.glEnable(GL.GL_DEPTH_TEST)
    GL.glDepthFunc(GL.GL_LESS)
    GL.glClearDepth(1.0)
    gl._set_lighting(scene)
    GL.glClearColor(*map(float, np.asarray(camera.clear_color, dtype=np.float64)))
    GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)
    GL.glEnable(GL.GL_LIGHTING)
    for obj in scene.objects:
        gl._set_object_state(scene, obj)
        GL.glShadeModel(GL.GL_FLAT if obj.shade_model == "flat" else GL.GL_SMOOTH)
        gl._draw_faces(obj)
    GL.glFinish()
    data = GL.glReadPixels(0, 0, key[0], key[1], GL.GL_RGBA, GL.GL_FLOAT)
    image = np.asarray(data, dtype=np.float32).reshape(key[1], key[0], 4)[::-1].astype(np.float64)
    GL.glMatrixMode(GL.GL_MODELVIEW)
    GL.glLoadIdentity()
    return image


_SETUPS: dict = {}


def _setup(name: str) -> dict:
    """The problem, its start scene and image model, and the inner-pixel mask from Mesa's id
    render; built once per problem, with a line comparing Mesa's renders of the file's truth to
    phongfit's."""
    if name in _SETUPS:
        return _SETUPS[name]
    problem = load_problem(os.path.join(ROOT, "fitting", f"{name}.toml"))
    assert len(problem.views) == 1 and problem.views[0][1] is None, "one synthesised view expected"
    assert not problem.entangled, "only problems whose values the images determine"
    scene = problem.views[0][0]
    _, render_fn = phongfit.parametrize(scene, problem.free)
    setup = {"problem": problem, "scene": scene, "model": render_fn.model}
    true_scene = _true_scene(setup, problem.truth)
    ids, _ = gl.gl_triangle_ids(true_scene)
    setup["mask"] = mask = gl.interior_pixels(ids)
    edge = (ids >= 0) & ~mask
    ours = np.asarray(phongfit.render(true_scene))[..., :3]
    mesa8 = gl.gl_render_uint8(true_scene)[..., :3].astype(int)
    steps = np.abs(np.round(255.0 * ours).astype(int) - mesa8).max(axis=-1)
    try:
        mesa_float = _gl_render_float(true_scene)[..., :3]
        own = int((np.round(255.0 * mesa_float).astype(int) != mesa8).any(axis=-1).sum())
        float_text = (
            f"Mesa's float render vs phongfit's: max {np.abs(mesa_float - ours)[ids >= 0].max():.1e}; "
            f"Mesa's 8-bit vs its float rounded: {own} pixels differ"
        )
    except RuntimeError as error:
        float_text = f"no float render ({error})"
    print(
        f"\n[{name}] {scene.camera.width}x{scene.camera.height}: {int(mask.sum())} inner pixels fitted "
        f"({int(edge.sum())} edge pixels left out). At the file's truth, Mesa's 8-bit render vs phongfit's "
        f"rounded: {int((steps[mask] > 0).sum())} inner and {int((steps[edge] > 0).sum())} edge pixels differ "
        f"(max {int(steps[ids >= 0].max(initial=0))} steps); {float_text}"
    )
    _SETUPS[name] = setup
    return setup


def _true_scene(setup: dict, truth: dict):
    return setup["scene"].with_lighting(
        setup["model"].with_params({k: jnp.asarray(v, jnp.float32) for k, v in truth.items()})
    )


def _lattice_sphere(centre: np.ndarray, radius: float, spread: float, subdivision: int = 16) -> np.ndarray:
    """Points p = k/subdivision (k integer) with one fixed |k|² ≈ (subdivision·radius)², each
    coordinate within ±spread (relative) of `centre` scaled onto that sphere. All have bit-identical
    float64 norms (sums of squares of small integers are exact), so all give the same scale."""
    n2 = int(round((subdivision * radius) ** 2))
    n2 += (1 - n2) % 8  # ≡ 1 (mod 8): many representations as a sum of three squares
    aim = centre * np.sqrt(n2) / np.linalg.norm(centre)  # in lattice units
    lows, highs = np.minimum(aim * (1 - spread), aim * (1 + spread)), np.maximum(aim * (1 - spread), aim * (1 + spread))
    x = np.arange(np.ceil(lows[0]), np.floor(highs[0]) + 1, dtype=np.int64)[:, None]
    y = np.arange(np.ceil(lows[1]), np.floor(highs[1]) + 1, dtype=np.int64)[None, :]
    rest = n2 - x * x - y * y
    z = np.round(np.sqrt(np.maximum(rest, 0))).astype(np.int64) * np.sign(aim[2]).astype(np.int64)
    ok = (rest >= 0) & (z * z == rest) & (z >= np.ceil(lows[2])) & (z <= np.floor(highs[2]))
    i, j = np.nonzero(ok)
    points = np.stack([x[i, 0], y[0, j], z[i, j]], axis=1) / subdivision
    assert len(points) >= 20, f"only {len(points)} lattice starts"
    assert len({float(np.linalg.norm(p)) for p in points}) == 1
    return points


def _perturbed(
    setup: dict, centre: dict, rng: np.random.Generator, spread: float, position_spread: float, lattice: bool
) -> dict[str, np.ndarray]:
    """Every free value moved randomly around `centre`, within GL's ranges; light positions on
    the lattice sphere (starts) or by up to ±position_spread per coordinate (truths)."""
    problem, scene = setup["problem"], setup["scene"]
    out = {}
    for path in problem.free:
        value = np.asarray(centre[path], dtype=np.float64)
        if path.endswith(".position"):
            if lattice:
                light = next(l for l in scene.lights if str(l.index) == path.split(".")[1])
                assert light.w == 1.0, "a positional light with w = 1 expected"
                # on the sphere through the problem's own start, around the direction of `centre`
                points = _lattice_sphere(value, float(np.linalg.norm(light.position)), position_spread)
                out[path] = points[rng.integers(len(points))]
            else:
                out[path] = value * (1 + rng.uniform(-position_spread, position_spread, value.shape))
        elif path.endswith(("shininess", "spot_exponent")):
            out[path] = np.clip(value * (1 + rng.uniform(-spread, spread)), 1.0, 127.0)
        else:  # colours, attenuation: non-negative
            out[path] = value * (1 + rng.uniform(-spread, spread, value.shape))
    return out


def _draw(setup: dict, seed: int) -> tuple[dict, dict]:
    """(truth, start) for one seed: seed 0 keeps the file's truth; the others move it by up to
    ±TRUTH_SPREAD, so that each seed's Mesa render rounds differently. The start is perturbed
    around that truth."""
    rng = np.random.default_rng(seed)
    truth = {k: np.asarray(v, dtype=np.float64) for k, v in setup["problem"].truth.items()}
    if seed:
        truth = _perturbed(setup, truth, rng, TRUTH_SPREAD, TRUTH_SPREAD, lattice=False)
    return truth, _perturbed(setup, truth, rng, COLOUR_SPREAD, POSITION_SPREAD, lattice=True)


def _mesa_target(setup: dict, truth: dict, noise: float | None, rng: np.random.Generator) -> np.ndarray:
    """Mesa's render of the scene at `truth` as an 8-bit target (RGB, floats k/255): its own
    8-bit render (noise None), or its float render plus Gaussian noise, rounded to 8 bits once
    as a camera would."""
    scene = _true_scene(setup, truth)
    if noise is None:
        return gl.gl_render_uint8(scene)[..., :3].astype(np.float64) / 255.0
    try:
        image = _gl_render_float(scene)[..., :3]
    except RuntimeError as error:
        pytest.skip(f"Mesa's float render is needed for noise before rounding: {error}")
    return _eight_bit(image + rng.normal(0.0, noise, image.shape))


def _fit(setup: dict, start: dict, target: np.ndarray):
    start_scene = setup["scene"].with_lighting(
        setup["model"].with_params({k: jnp.asarray(v, jnp.float32) for k, v in start.items()})
    )
    return phongfit.fit(start_scene, target, list(setup["problem"].free), starts=1, mask=setup["mask"])


def _eight_bit(image: np.ndarray) -> np.ndarray:
    return np.round(255.0 * np.clip(image, 0.0, 1.0)) / 255.0


def _skip_unless_gl_can_draw(setup_name: str) -> None:
    problem = load_problem(os.path.join(ROOT, "fitting", f"{setup_name}.toml"))
    pixel_lit = [o.name for s, _ in problem.views for o in s.objects if o.lighting == "pixel"]
    if pixel_lit:
        pytest.skip(
            f'{setup_name}: {", ".join(pixel_lit)} lit per pixel (lighting = "pixel"), which GL\'s '
            "fixed-function pipeline cannot do, so Mesa cannot render its target"
        )


def _check_fit(setup: dict, result, truth: dict, rel_tol: float, label: str) -> tuple[list, list[str]]:
    """(path, component, z, relative error) per fitted value, and what this fit gets wrong
    beyond coverage: not recognised as 8-bit, reported as undetermined, or not recovered."""
    records, failures = [], []
    if not result.eight_bit:
        failures.append(f"{label}: the 8-bit target was not recognised as 8-bit")
    if result.entangled:
        failures.append(f"{label}: reported as not determined: {result.entangled}")
    for path in setup["problem"].free:
        value, stderr = np.ravel(result.values[path]), np.ravel(result.stderr[path])
        true = np.ravel(truth[path])
        z = np.abs(value - true) / stderr
        relative = np.abs(value - true) / np.maximum(np.abs(true), 1e-12)
        records += [(path, i, float(z[i]), float(relative[i])) for i in range(z.size)]
        if not np.all(np.isfinite(stderr) & (stderr > 0)):
            failures.append(f"{label}: {path} stderr {stderr}")
        if np.any(z > Z_MAX) or np.any(relative > rel_tol):
            failures.append(
                f"{label}: {path} fitted {np.round(value, 5)} vs true {np.round(true, 5)} (z "
                f"{np.round(z, 2)}, relative error {np.round(relative, 4)}; limits z <= {Z_MAX:g}, "
                f"relative <= {rel_tol:g})"
            )
    return records, failures


def _summary(records: list) -> tuple[int, int, str]:
    """records: (seed, path, component, z, relative error). Counts and a printable line."""
    z = np.array([r[3] for r in records])
    covered, total = int(np.sum(z <= Z_COVER)), len(z)
    seeds_out = len({r[0] for r in records if r[3] > Z_COVER})
    worst = sorted(records, key=lambda r: -r[3])[:4]
    worst_text = ", ".join(f"{r[3]:.2f} (seed {r[0]}, {r[1].split('.', 1)[1]}[{r[2]}])" for r in worst)
    line = (
        f"truth within {Z_COVER:g} standard errors: {covered} of {total} values ({100 * covered / total:.1f}%; "
        f"seeds with a value outside: {seeds_out}); rms z {float(np.sqrt(np.mean(z**2))):.2f}; worst z "
        f"{worst_text}; largest relative error {max(r[4] for r in records):.2e}"
    )
    return covered, total, line


def _run_seeds(name: str, seeds: range, noise) -> tuple[list, list[str], str]:
    """Fit every seed's target from its start: Mesa's 8-bit render (noise None), or its float
    render plus noise of σ noise[seed % len(noise)], rounded to 8 bits."""
    _skip_unless_gl_can_draw(name)
    setup = _setup(name)
    *_, rel_tol = PROBLEMS[name]
    records, failures, converged, steps, t0 = [], [], 0, [], time.perf_counter()
    for seed in seeds:
        truth, start = _draw(setup, seed)
        sigma = None if noise is None else noise[seed % len(noise)]
        target = _mesa_target(setup, truth, sigma, np.random.default_rng(10_000 + seed))
        label = f"seed {seed}" + ("" if sigma is None else f" (noise {sigma:g})")
        result = _fit(setup, start, target)
        fit_records, wrong = _check_fit(setup, result, truth, rel_tol, label)
        records += [(seed, *r) for r in fit_records]
        failures += wrong
        converged += int(result.converged)
        steps.append(result.num_steps)
    solver = (
        f"solver reports convergence on {converged} of {len(seeds)} (steps {min(steps)}-{max(steps)}); "
        f"{time.perf_counter() - t0:.1f} s"
    )
    return records, failures, solver


def _assert_coverage(name: str, seeds: int, noise, label: str) -> None:
    records, failures, solver = _run_seeds(name, range(seeds), noise=noise)
    covered, total, line = _summary(records)
    print(f"\n{COUNTED}{label}, {name}, {seeds} seeds: {line}; {solver}")
    assert not failures, "fits that do not recover the truth:\n" + "\n".join(failures)
    assert covered >= COVERAGE * total, line


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow if n in SLOW_8BIT else ()) for n in PROBLEMS])
def test_standard_errors_cover_the_truth_on_mesa_8bit_targets(name):
    """Mesa's own 8-bit render of each seed's true scene, no noise: the rounding is the only
    error, and the quantisation model (errors correlated within regions of equal value) the only
    thing behind the standard errors."""
    _assert_coverage(name, PROBLEMS[name][0], None, "Mesa 8-bit targets")


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_standard_errors_cover_the_truth_on_noisy_mesa_8bit_targets(name):
    """Mesa's float render plus Gaussian noise (σ 0.005 / 0.01 on even / odd seeds), rounded to
    8 bits once, as a camera would."""
    _assert_coverage(name, PROBLEMS[name][1], NOISE, f"noisy Mesa 8-bit targets, σ {NOISE}")

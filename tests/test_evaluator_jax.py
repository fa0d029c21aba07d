"""The evaluator is a pure JAX function of the lighting pytree: jit, grad, vmap and jacfwd go
through it; float32 by default, float64 under jax_enable_x64; finite at degenerate points."""

import dataclasses
import os
import pathlib
import subprocess
import sys
import textwrap
import tomllib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import one_vertex_scene

import phongfit
from phongfit import internals


@pytest.fixture(scope="module")
def cylinder():
    scene = phongfit.default_scene()
    return scene, phongfit.prepare(scene), phongfit.to_jax(scene.lighting)


def light_position(lighting):
    return lighting.lights[0].position


def test_float32_by_default(cylinder):
    _, renderer, lighting = cylinder
    assert renderer(lighting).dtype == jnp.float32


def test_vmap_over_lightings_matches_one_by_one(cylinder):
    _, renderer, lighting = cylinder
    shininess = jnp.array([2.0, 10.0, 60.0])
    batch = jax.vmap(lambda s: renderer(eqx.tree_at(lambda t: t.materials[0].shininess, lighting, s)))(shininess)
    for k, s in enumerate(shininess):
        one = renderer(eqx.tree_at(lambda t: t.materials[0].shininess, lighting, s))
        assert np.allclose(batch[k], one, atol=1e-6)
    assert not np.allclose(batch[0], batch[2])


def test_jacfwd_and_grad_agree_and_are_finite(cylinder):
    _, renderer, lighting = cylinder

    def image_of(p):
        return renderer(eqx.tree_at(light_position, lighting, p))

    p0 = light_position(lighting)
    jacobian = jax.jit(jax.jacfwd(image_of))(p0)
    assert jacobian.shape == (256, 256, 4, 3)
    assert np.all(np.isfinite(jacobian))
    weights = jax.random.uniform(jax.random.PRNGKey(0), (256, 256, 4))
    grad = jax.grad(lambda p: jnp.sum(weights * image_of(p)))(p0)
    assert np.allclose(grad, jnp.einsum("hwc,hwcp->p", weights, jacobian), rtol=1e-4, atol=1e-7)
    assert np.abs(grad).max() > 0


X64_SCRIPT = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np, equinox as eqx
    import phongfit
    path = phongfit.__file__.replace("__init__.py", "scenes/shaded_cylinder.toml")
    scene = phongfit.load_scene({**__import__("tomllib").loads(open(path).read()),
                                "camera": {"eye": [0.0, 0.0, 10.0], "width": 32, "height": 32}})
    renderer = phongfit.prepare(scene)
    lighting = phongfit.to_jax(scene.lighting)
    assert renderer(lighting).dtype == jnp.float64
    # d(sum of the image)/d(each free quantity), autodiff against central differences
    # (leaf, components): a colour's alpha of 1 sits on the clamp's kink, so only RGB vary
    paths = {
        "position": (lambda t: t.lights[0].position, range(3)),
        "shininess": (lambda t: t.materials[0].shininess, range(1)),
        "diffuse": (lambda t: t.materials[0].diffuse, range(3)),
        "light_specular": (lambda t: t.lights[0].specular, range(3)),
        "linear_attenuation": (lambda t: t.lights[0].linear_attenuation, range(1)),
    }
    worst = 0.0
    for name, (where, components) in paths.items():
        x0 = where(lighting)
        f = lambda x: jnp.sum(renderer(eqx.tree_at(where, lighting, x)) ** 2)
        g = np.ravel(jax.grad(f)(x0))
        flat = np.ravel(np.asarray(x0))
        for i in components:
            h = 1e-6 * max(1.0, abs(flat[i]))
            e = np.zeros(flat.size); e[i] = h
            up = f(jnp.asarray((flat + e).reshape(np.shape(x0))))
            down = f(jnp.asarray((flat - e).reshape(np.shape(x0))))
            numeric = (up - down) / (2 * h)
            if abs(numeric) > 1e-9:
                worst = max(worst, abs(g[i] - numeric) / abs(numeric))
    print("worst relative error", worst)
    assert worst < 1e-6, worst
    """
)


def test_float64_under_x64_and_gradients_match_central_differences(tmp_path):
    script = tmp_path / "x64.py"
    script.write_text(X64_SCRIPT)
    env = dict(os.environ, JAX_ENABLE_X64="1")
    result = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "worst relative error" in result.stdout


@pytest.mark.parametrize(
    "case",
    [
        dict(
            vertex=(0.0, 0.0, 8.0), lights=[{"position": [0.0, 0.0, 8.0, 1.0], "frame": "world"}]
        ),  # light on the vertex
        dict(normal=(0.0, 0.0, 0.0), lights=[{}], normalize=True),  # zero normal, GL_NORMALIZE on
        dict(lights=[{"position": [0.0, 0.0, -1.0, 0.0]}], light_model={"specular": "phong"}),  # L = −v: h = 0
        dict(lights=[{"position": [1.0, 0.0, 0.0, 0.0]}]),  # n·L = 0, n·h > 0
        dict(vertex=(0.0, 0.0, 10.0), lights=[{}], light_model={"local_viewer": True}),  # viewer at the vertex
        dict(lights=[{"position": [0.0, 0.0, 2.0, 1.0], "spot_cutoff": 90.0, "spot_direction": [1.0, 0.0, 0.0]}]),
    ],
    ids=["light_on_vertex", "zero_normal", "zero_half_vector", "grazing", "viewer_at_vertex", "spot_edge"],
)
def test_degenerate_points_give_finite_values_and_gradients(case):
    material = {"specular": [1.0, 1.0, 1.0, 1.0], "shininess": 0.0}
    scene = phongfit.load_scene(one_vertex_scene(material=material, **case))
    points = phongfit.to_jax(internals.vertex_points(scene))
    lighting = phongfit.to_jax(scene.lighting)
    view = jnp.asarray(scene.camera.view_matrix(), jnp.float32)

    def total(lighting):
        shaded = internals.shade_objects(lighting, view, ((0,),) if scene.lights else ((),), points)
        return sum(jnp.sum(front) + jnp.sum(back) for front, back in shaded)

    value, grads = jax.value_and_grad(total)(lighting)
    assert np.isfinite(value)
    assert all(np.all(np.isfinite(g)) for g in jax.tree_util.tree_leaves(grads))


def test_with_lighting_puts_new_values_back_into_the_scene(cylinder):
    scene, renderer, lighting = cylinder
    moved = eqx.tree_at(light_position, lighting, jnp.array([-30.0, 60.0, 40.0]))
    updated = scene.with_lighting(moved)
    assert updated.lights[0].homogeneous.tolist() == [-30.0, 60.0, 40.0, 1.0]
    assert scene.lights[0].homogeneous.tolist() == [50.0, 100.0, 30.0, 1.0]
    assert np.allclose(phongfit.render(updated), renderer(moved), atol=1e-6)


def test_specular_lobes_loop_for_many_points_equals_the_per_light_evaluation(monkeypatch):
    # above LOOP_MIN_POINTS the lobes are computed in a lax.map over the lights: same values and JVPs

    scene = phongfit.load_scene(
        {
            "camera": {"width": 8, "height": 8},
            "light_model": {"local_viewer": True, "ambient": [0.1, 0.1, 0.1, 1.0]},
            "lights": [
                {"index": 0, "position": [1.0, 2.0, 3.0, 0.0]},
                {
                    "index": 1,
                    "position": [-2.0, 1.0, 4.0, 1.0],
                    "specular": [0.5, 0.7, 0.9, 1.0],
                    "linear_attenuation": 0.2,
                },
                {
                    "index": 2,
                    "position": [0.0, 0.0, 5.0, 1.0],
                    "spot_direction": [0.1, 0.0, -1.0],
                    "spot_cutoff": 20.0,
                    "spot_exponent": 4.0,
                },
            ],
            "objects": [
                {
                    "mesh": {"primitive": "sphere", "subdivisions": 5},
                    "material": {"specular": [1.0, 1.0, 1.0, 1.0], "shininess": 20.0},
                }
            ],
        }
    )
    renderer, lighting = phongfit.prepare(scene), phongfit.to_jax(scene.lighting)
    assert max(len(p.position) for p in renderer.points) >= internals.LOOP_MIN_POINTS
    tangent = jax.tree_util.tree_map(jnp.ones_like, lighting)

    def shaded():
        f = jax.jit(lambda lit: internals.shade_objects(lit, renderer.view, renderer.light_slots, renderer.points))
        return jax.jvp(f, (lighting,), (tangent,))

    looped = shaded()
    monkeypatch.setattr(internals.lighting, "LOOP_MIN_POINTS", 10**9)
    per_light = shaded()
    for a, b in zip(jax.tree_util.tree_leaves(looped), jax.tree_util.tree_leaves(per_light)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
        assert np.all(np.isfinite(np.asarray(a)))


def small_cylinder(**light) -> phongfit.Scene:
    """The ShadedCylinder at 32x32, its light's keys updated by `light`."""
    data = tomllib.loads(
        pathlib.Path(phongfit.__file__).with_name("scenes").joinpath("shaded_cylinder.toml").read_text()
    )
    data["camera"].update(width=32, height=32)
    data["lights"][0].update(light)
    return phongfit.load_scene(data)


def test_grad_through_the_lighting_pytree_has_no_w_to_move():
    scene = small_cylinder()
    renderer, lighting = phongfit.prepare(scene), phongfit.to_jax(scene.lighting)
    grads = jax.grad(lambda t: jnp.sum(renderer(t)))(lighting)
    assert grads.lights[0].position.shape == (3,) and np.all(np.isfinite(grads.lights[0].position))
    assert grads.lights[0].w == 1.0  # static: carried, never a cotangent


def test_a_new_w_is_a_new_kind_of_light_rendered_as_loaded():
    scene = small_cylinder(position=[50.0, 100.0, 30.0, 1.0])
    renderer, lighting = phongfit.prepare(scene), phongfit.to_jax(scene.lighting)
    directional = eqx.tree_at(lambda t: t.lights[0], lighting, dataclasses.replace(lighting.lights[0], w=0.0))
    image = eqx.filter_jit(renderer)(directional)
    expected = phongfit.render(small_cylinder(position=[50.0, 100.0, 30.0, 0.0]))
    assert np.all(np.isfinite(image))
    np.testing.assert_allclose(image, expected, atol=1e-6)
    assert not np.allclose(image, renderer(lighting), atol=1e-3)


def test_a_cutoff_set_in_the_pytree_makes_the_light_a_spot():
    scene = small_cylinder()
    renderer, lighting = phongfit.prepare(scene), phongfit.to_jax(scene.lighting)
    spot = eqx.tree_at(lambda t: t.lights[0].spot_cutoff, lighting, jnp.float32(5.0))
    image = eqx.filter_jit(renderer)(spot)
    assert not np.allclose(image, renderer(lighting), atol=1e-3)
    np.testing.assert_allclose(image, phongfit.render(small_cylinder(spot_cutoff=5.0)), atol=1e-6)


def _compilations(f) -> int:
    """How many XLA compilations f() started."""
    count = [0]

    def listen(event, duration, **kwargs):
        count[0] += event.endswith("backend_compile_duration")

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        f()
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    return count[0]


def test_a_value_of_the_same_dtype_reuses_the_renderers_program_and_another_dtype_compiles_once_more():
    """As docs/api.md says: a float32 leaf set with eqx.tree_at, or a NumPy one (made an array
    of the default dtype), runs the compiled renderer again; a weakly typed one
    (jnp.asarray(40.0)) compiles once more, and is then kept too; a Python float is static
    under filter_jit, compiled for each value."""
    import equinox as eqx

    scene = phongfit.load_scene({"camera": {"width": 16, "height": 16}, "objects": [{"mesh": {"primitive": "sphere"}}]})
    lighting = phongfit.to_jax(scene.lighting)
    render = eqx.filter_jit(phongfit.prepare(scene))
    render(lighting)
    values = {
        "float32": jnp.float32(40.0),
        "weak": jnp.asarray(40.0),
        "another weak": jnp.asarray(41.0),
        "numpy": np.float64(40.0),
        "python": 40.0,
        "another python": 41.0,
    }
    trees = {name: eqx.tree_at(lambda l: l.materials[0].shininess, lighting, v) for name, v in values.items()}
    compiled = {name: _compilations(lambda tree=tree: render(tree)) for name, tree in trees.items()}
    assert compiled == {"float32": 0, "weak": 1, "another weak": 0, "numpy": 0, "python": 1, "another python": 1}

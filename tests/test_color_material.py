"""Per-vertex colours and glColorMaterial: the scene keys and their checks, colours read from
mesh files, the writer's round trip, Mesa's lit colours for every mode and face, and the
evaluator's gradients, batches and per-pixel lighting with colours."""

import os
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import gl_reference as gl  # noqa: E402
import scene_gen  # noqa: E402

import phongfit  # noqa: E402


def to_jax(tree):
    return jax.tree_util.tree_map(jnp.asarray, tree)


prepare = phongfit.prepare
MODES = ("ambient_and_diffuse", "ambient", "diffuse", "specular", "emission")
FACES = ("front_and_back", "front", "back")
TRIANGLE = {"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "normals": [[0, 0, 1]] * 3, "faces": [[0, 1, 2]]}
RGB = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def _object(colors=RGB, **keys) -> dict:
    return {"objects": [{"mesh": {**TRIANGLE, "colors": colors}, **keys}]}


@pytest.mark.parametrize(
    "data, key, words",
    [
        (_object(RGB[:2]), "objects[0].mesh.colors", "has 2 rows; one per vertex (3)"),
        (_object([[1, 0, 0], [0, 1, 0], [0, 0, 1.5]]), "objects[0].mesh.colors[2][2]", "must be in [0, 1]"),
        (_object([[1, 0, 0], [0, 1, 0], [0, -0.1, 0]]), "objects[0].mesh.colors[2][1]", "must be in [0, 1]"),
        (_object([[1, 0, 0], [0, 1, 0], [0, 0, float("nan")]]), "objects[0].mesh.colors[2][2]", "must be finite"),
        (_object([[1, 0, 0], [0, 1, 0], [0, 0]]), "objects[0].mesh.colors[2]", "must have 3 numbers"),
        (_object([[1, 0], [0, 1], [0, 0]]), "objects[0].mesh.colors[0]", "RGB (3 numbers) or RGBA (4)"),
        (_object([[1, 0, 0], [0, 1, 0], [0, 0, "x"]]), "objects[0].mesh.colors[2][2]", "must be a number"),
        (_object("red"), "objects[0].mesh.colors", "must be an array"),
        (_object(color_material="difuse"), "objects[0].color_material", "did you mean 'diffuse'?"),
        (_object(color_material_face="both"), "objects[0].color_material_face", "'front_and_back', 'front'"),
        (
            {"objects": [{"mesh": {"primitive": "box"}, "color_material": "diffuse"}]},
            "objects[0].color_material",
            "the mesh has no vertex colours",
        ),
        (
            {"objects": [{"mesh": {"primitive": "box", "colors": RGB}}]},
            "objects[0].mesh.colors",
            "one per vertex (8)",
        ),
    ],
)
def test_colours_and_colour_material_are_checked_like_every_key(data, key, words):
    with pytest.raises(phongfit.SceneError) as error:
        phongfit.load_scene(data)
    message = str(error.value)
    assert f"{key}:" in message and words in message and "\n" not in message


@pytest.mark.parametrize("suffix, alpha", [(".ply", True), (".glb", True), (".obj", False)])
def test_vertex_colours_are_read_from_mesh_files(tmp_path, suffix, alpha):
    """trimesh's vertex colours (8-bit) over 255; OBJ carries no alpha, so its colours are RGB."""
    sphere = trimesh.creation.icosphere(1)
    rgba = np.random.default_rng(2).integers(0, 256, (len(sphere.vertices), 4)).astype(np.uint8)
    sphere.visual.vertex_colors = rgba
    sphere.export(tmp_path / f"painted{suffix}")
    scene = phongfit.load_scene(
        {"objects": [{"mesh": str(tmp_path / f"painted{suffix}"), "color_material": "ambient_and_diffuse"}]}
    )
    colors = scene.objects[0].mesh.colors
    assert colors.shape == (len(rgba), 4 if alpha else 3)
    np.testing.assert_array_equal(colors, rgba[:, : colors.shape[1]] / 255.0)


def test_colour_material_round_trips_through_the_writer(tmp_path):
    data = _object([[1.0, 0.0, 0.0, 0.5], [0.0, 1.0, 0.0, 1.0], [0.25, 0.0, 1.0, 0.0]], color_material="specular")
    data["objects"][0]["color_material_face"] = "back"
    data["objects"].append({"mesh": {**TRIANGLE, "colors": RGB}, "color_material_face": "front"})
    scene = phongfit.load_scene(data)
    for suffix in (".toml", ".json"):
        again = phongfit.load_scene(phongfit.save_scene(scene, tmp_path / f"scene{suffix}"))
        for a, b in zip(scene.objects, again.objects):
            np.testing.assert_array_equal(a.mesh.colors, b.mesh.colors)
            assert (a.color_material, a.color_material_face) == (b.color_material, b.color_material_face)
    assert again.objects[1].color_material is None and again.objects[1].color_material_face == "front"


def _painted_scene(mode, face, colors) -> phongfit.Scene:
    """Two lights, two-sided lighting, front and back materials that differ in every colour."""
    mesh = dict(scene_gen._inline_mesh(np.random.default_rng(5), len(colors)), colors=colors)
    lights = [
        {"index": 0, "position": [2.0, 3.0, 4.0, 1.0], "ambient": [0.2, 0.1, 0.1, 1.0], "specular": [0.8, 0.9, 0.7, 1]},
        {"index": 1, "position": [-1.0, 1.0, 2.0, 0.0], "diffuse": [0.5, 0.6, 0.7, 1.0]},
    ]
    front = {
        "ambient": [0.3, 0.2, 0.1, 1.0],
        "diffuse": [0.8, 0.2, 0.1, 0.7],
        "specular": [0.5, 0.4, 0.5, 1.0],
        "emission": [0.1, 0.0, 0.05, 1.0],
        "shininess": 3.0,
    }
    back = {
        "ambient": [0.1, 0.3, 0.6, 1.0],
        "diffuse": [0.1, 0.3, 0.9, 0.5],
        "specular": [0.9, 0.9, 0.2, 1.0],
        "emission": [0.05, 0.0, 0.1, 1.0],
        "shininess": 2.0,
    }
    obj = {"mesh": mesh, "material": front, "back_material": back, "color_material_face": face}
    if mode is not None:
        obj["color_material"] = mode
    return phongfit.load_scene(
        {
            "camera": {"eye": [1.0, 2.0, 9.0]},
            "light_model": {"two_side": True, "ambient": [0.3, 0.2, 0.4, 1.0]},
            "lights": lights,
            "objects": [obj],
        }
    )


COLORS = np.random.default_rng(6).uniform(0.0, 1.0, (24, 4)).round(3).tolist()


@pytest.mark.mesa
@pytest.mark.skipif(not gl.AVAILABLE, reason=gl.REASON or "OSMesa unavailable")
def test_colour_material_matches_mesa_for_every_mode_and_face():
    """glColorPointer + glColorMaterial(face, mode) + glEnable(GL_COLOR_MATERIAL) in Mesa, every
    mode and face (and colours with GL_COLOR_MATERIAL off, which lighting ignores), two-sided.
    One compiled evaluator serves every mode and face: they are values. Mesa's back colours
    under a GL_BACK-only colour material are pinned apart (see the test below): there only
    their red and alpha, which Mesa gets right, are compared."""
    worst, off = 0.0, {}
    for mode in (None, *MODES):
        for face in FACES:
            scene = _painted_scene(mode, face, COLORS)
            ((front, back),) = phongfit.shade_vertices(scene)
            ((mesa_front, mesa_back),) = gl.gl_shade_vertices(scene)
            ok_front, ok_back, _ = scene_gen.comparable_vertices(scene, scene.objects[0])
            channels = [0, 3] if face == "back" and mode not in (None, "emission") else [0, 1, 2, 3]
            diff = max(
                np.abs(front - mesa_front)[ok_front].max(),
                np.abs(back - mesa_back)[ok_back][:, channels].max(),
            )
            assert diff < 1e-3, (mode, face, diff)
            worst = max(worst, diff)
            if mode is None:
                off[face] = front, back
                continue
            for named, ours, without in ((face != "back", front, off[face][0]), (face != "front", back, off[face][1])):
                changed = np.abs(ours - without).max()
                assert changed > 0.05 if named else changed < 1e-6, (mode, face, changed)  # only the faces named
    print(f"\n[color material] {len(MODES) * len(FACES)} modes x faces against Mesa: max {worst:.2e}")


@pytest.mark.mesa
@pytest.mark.skipif(not gl.AVAILABLE, reason=gl.REASON or "OSMesa unavailable")
@pytest.mark.xfail(strict=True, reason="Mesa's green and blue of a GL_BACK-only colour material ignore the colour")
def test_back_only_colour_material_green_and_blue_depart_in_mesa():
    """GL's text: glColorMaterial(GL_BACK, GL_DIFFUSE) puts each vertex's colour in the back
    diffuse material. Mesa (llvmpipe, in feedback and in images) gives the back colours' red and
    alpha by it, but green and blue that do not change with the colour; phongfit follows the
    text. Strict: should Mesa come to agree, this passes and says so."""
    scene = _painted_scene("diffuse", "back", COLORS)
    ((_, back),) = phongfit.shade_vertices(scene)
    ((_, mesa_back),) = gl.gl_shade_vertices(scene)
    _, ok_back, _ = scene_gen.comparable_vertices(scene, scene.objects[0])
    np.testing.assert_allclose(back[ok_back], mesa_back[ok_back], atol=1e-3)


def _plane_scene(lighting: str, mode: str = "ambient_and_diffuse", flip: bool = False) -> phongfit.Scene:
    colors = np.random.default_rng(1).uniform(0.0, 1.0, (16, 3)).round(3)
    return phongfit.load_scene(
        {
            "camera": {"width": 32, "height": 32, "eye": [0.5, 0.3, 6.0]},
            "lights": [{"position": [0.3, 0.2, 1.0, 0.0], "diffuse": [0.7, 0.7, 0.7, 1.0]}],
            "objects": [
                {
                    "mesh": {
                        "primitive": "plane",
                        "size": [2.0, 2.0],
                        "subdivisions": 3,
                        "colors": 1 - colors if flip else colors,
                    },
                    "lighting": lighting,
                    "color_material": mode,
                }
            ],
        }
    )


def test_pixel_lighting_interpolates_the_vertex_colours_and_restricted_renderers_keep_them():
    """A flat plane under a directional light, unclamped: the lit colour is affine in the
    colour, so lighting the interpolated colour at each pixel equals interpolating the lit
    colours. A renderer restricted to some pixels reads the same colours there."""
    by_vertex, by_pixel = (np.asarray(phongfit.render(_plane_scene(k))) for k in ("vertex", "pixel"))
    np.testing.assert_allclose(by_pixel, by_vertex, atol=1e-5)
    scene = _plane_scene("pixel")
    renderer = prepare(scene)
    rows = np.arange(0, len(renderer.pixel), 7)
    part = renderer.restricted(rows, renderer.read_points(rows))
    lighting = to_jax(scene.lighting)
    whole = np.asarray(eqx.filter_jit(renderer.colours)(lighting))[rows]
    np.testing.assert_allclose(np.asarray(eqx.filter_jit(part.colours)(lighting)), whole, atol=1e-6)


def test_colours_have_finite_gradients_and_batch_under_vmap():
    """d(image)/d(colours) is finite and not zero; a batch of colour arrays renders under vmap as
    its scenes do one at a time (mode and face are values: the renders share one program)."""
    scenes = [_plane_scene("vertex", "diffuse", flip) for flip in (False, True)]
    renderer, lighting = prepare(scenes[0]), to_jax(scenes[0].lighting)

    def brightness(colors):
        return jnp.sum(renderer(eqx.tree_at(lambda t: t.color_materials[0].colors, lighting, colors)))

    batch = jnp.stack([jnp.asarray(s.objects[0].mesh.colors, jnp.float32) for s in scenes])
    values, gradients = jax.jit(jax.vmap(jax.value_and_grad(brightness)))(batch)
    assert np.all(np.isfinite(gradients))
    assert np.abs(gradients).max() > 0
    np.testing.assert_allclose(values, [np.sum(phongfit.render(s)) for s in scenes], rtol=1e-5)

"""Image formation: pixel-centre rays, Gouraud and flat gathering, facing, clear colour,
per-pixel lighting, and re-use of the visibility."""

import pathlib

import equinox as eqx
import jax
import numpy as np
import pytest

import phongfit

BLACK = [0.0, 0.0, 0.0, 1.0]


def plane_scene(*, width=16, height=16, normals=None, lights=(), material=None, two_side=False, **obj):
    """The square x, y in [−1, 1] at z = 0, as two triangles, seen from (0, 0, 10) with a
    field of view just wide enough for it to fill the middle half of the image."""
    mesh = {
        "vertices": [[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]],
        "normals": normals or [[0.0, 0.0, 1.0]] * 4,
        "faces": [[0, 1, 3], [1, 2, 3]],
    }
    return {
        "camera": {
            "eye": [0.0, 0.0, 10.0],
            "fovy": 2 * np.degrees(np.arctan(0.2)),
            "width": width,
            "height": height,
            "clear_color": [0.1, 0.2, 0.3, 0.0],
        },
        "light_model": {"ambient": BLACK, "two_side": two_side},
        "lights": list(lights),
        "objects": [
            {"name": "plane", "mesh": mesh, "material": material or {"emission": [0.5, 0.25, 1.0, 1.0]}, **obj}
        ],
    }


def test_covered_pixels_take_the_object_colour_others_the_clear_colour():
    image = phongfit.render(plane_scene())
    assert image.shape == (16, 16, 4)
    # The plane spans NDC ±0.5: columns and rows 4..11.
    inside = np.zeros((16, 16), bool)
    inside[4:12, 4:12] = True
    assert np.allclose(image[inside], [0.5, 0.25, 1.0, 1.0])
    assert np.allclose(image[~inside], [0.1, 0.2, 0.3, 0.0])


def test_row_zero_is_the_top():
    scene = plane_scene()
    scene["objects"][0]["model_matrix"] = [[1, 0, 0, 0], [0, 1, 0, 1.5], [0, 0, 1, 0], [0, 0, 0, 1]]
    image = phongfit.render(scene)
    covered = np.any(image[..., 3] > 0, axis=1)
    assert covered[:4].all() and not covered[12:].any()


def test_gouraud_interpolates_vertex_colours_and_flat_takes_the_last_vertex():
    # A directional light along +x lights vertices whose normals lean to +x; the rightmost
    # vertices get n·L > 0.
    normals = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    kw = dict(
        normals=normals,
        lights=[{"index": 0, "position": [1.0, 0.0, 0.0, 0.0]}],
        material={"ambient": BLACK, "diffuse": [1.0, 1.0, 1.0, 1.0]},
        width=64,
        height=64,
    )
    smooth = phongfit.render(plane_scene(**kw))
    row = smooth[32, 16:48, 0]
    # Along the middle row the colour rises linearly from 0 at x = −1 to 1 at x = 1.
    x = (np.arange(16, 48) + 0.5 - 32) / 16
    assert np.allclose(row, (x + 1) / 2, atol=1e-5)
    flat = phongfit.render(plane_scene(**kw, shade_model="flat"))
    # Both triangles end in vertex 3 (normal +z, unlit): the whole plane is black.
    assert np.allclose(flat[16:48, 16:48, :3], 0.0)


def test_back_faces_take_the_back_colour_only_under_two_side():
    kw = dict(material={"emission": [1.0, 0.0, 0.0, 1.0]}, back_material={"emission": [0.0, 1.0, 0.0, 1.0]})
    scene = plane_scene(two_side=True, **kw)
    flipped = [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]  # mirror x: now clockwise
    front = phongfit.render(scene)[8, 8, :3]
    back = phongfit.render(dict(scene, objects=[dict(scene["objects"][0], model_matrix=flipped)]))[8, 8, :3]
    one_sided = plane_scene(two_side=False, **kw)
    one_back = phongfit.render(dict(one_sided, objects=[dict(one_sided["objects"][0], model_matrix=flipped)]))[8, 8, :3]
    assert front.tolist() == [1.0, 0.0, 0.0]
    assert back.tolist() == [0.0, 1.0, 0.0]
    assert one_back.tolist() == [1.0, 0.0, 0.0]


def test_nearest_object_wins_and_far_plane_clips():
    scene = plane_scene()
    near_one = dict(
        scene["objects"][0],
        name="near",
        material={"emission": [0.0, 1.0, 0.0, 1.0]},
        model_matrix=[[0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 1.0], [0, 0, 0, 1]],
    )
    scene["objects"].append(near_one)
    image = phongfit.render(scene)
    assert image[8, 8, :3].tolist() == [0.0, 1.0, 0.0]
    assert image[4, 4, :3].tolist() == [0.5, 0.25, 1.0]
    scene["camera"]["far"] = 9.5  # the far plane now cuts the z = 0 plane but not the near one
    image = phongfit.render(scene)
    assert image[8, 8, :3].tolist() == [0.0, 1.0, 0.0]
    assert image[4, 4, :3].tolist() == pytest.approx([0.1, 0.2, 0.3])


def test_pixel_lighting_evaluates_the_equation_at_each_pixel():
    # A close point light over the plane's centre: per vertex, all four corners are equally
    # (dimly) lit and Gouraud spreads that; per pixel, the centre is much brighter.
    kw = dict(
        lights=[{"index": 0, "position": [0.0, 0.0, -9.5, 1.0]}],
        material={"ambient": BLACK, "diffuse": [1.0, 1.0, 1.0, 1.0]},
        width=32,
        height=32,
    )
    vertex = phongfit.render(plane_scene(**kw))
    pixel = phongfit.render(plane_scene(**kw, lighting="pixel"))
    corner_n_dot_l = 0.5 / np.sqrt(0.25 + 2.0)
    assert vertex[16, 16, 0] == pytest.approx(corner_n_dot_l, abs=1e-5)
    # Pixel (16, 16) sees the plane at x = 1/16, y = −1/16; the light is 0.5 above the centre.
    to_light = np.array([0.0, 0.0, 0.5]) - np.array([1 / 16, -1 / 16, 0.0])
    assert pixel[16, 16, 0] == pytest.approx(to_light[2] / np.linalg.norm(to_light), abs=1e-5)


def test_re_rendering_new_lighting_reuses_visibility_and_compiles_once():
    scene = phongfit.load_scene(plane_scene(lights=[{"index": 0}], material={"ambient": BLACK}))
    renderer = phongfit.prepare(scene)
    calls = []
    render_fn = jax.jit(lambda lighting: (calls.append(1), renderer(lighting))[1])
    lighting = phongfit.to_jax(scene.lighting)
    dim = eqx.tree_at(lambda t: t.materials[0].diffuse, lighting, lighting.materials[0].diffuse * 0.5)
    a = render_fn(lighting)
    b = render_fn(dim)
    assert len(calls) == 1
    assert float(a[8, 8, 0]) == pytest.approx(0.8) and float(b[8, 8, 0]) == pytest.approx(0.4)


def test_prepare_tells_apart_geometries_given_as_large_jax_arrays():
    # prepare keeps recent Renderers by a digest of the geometry: a jax.Array of over 1000
    # elements prints elided, so two meshes differing only in their middle rows must still differ
    import dataclasses

    import jax.numpy as jnp

    scene = phongfit.load_scene({"camera": {"width": 32, "height": 32}, "objects": [{"mesh": {"primitive": "sphere"}}]})
    mesh = scene.objects[0].mesh
    vertices = jnp.asarray(mesh.vertices)
    as_jax = lambda v: dataclasses.replace(
        scene, objects=[dataclasses.replace(scene.objects[0], mesh=dataclasses.replace(mesh, vertices=v))]
    )
    one, other = as_jax(vertices), as_jax(vertices.at[5:-5].multiply(1.3))
    assert vertices.size > 1000
    assert phongfit.prepare(one) is not phongfit.prepare(other)
    assert not np.array_equal(np.asarray(phongfit.render(one)), np.asarray(phongfit.render(other)))


def test_a_spot_on_a_floor_shows_only_where_the_floor_has_vertices():
    """examples/spot_on_floor.toml: the 15° cone's circle holds none of a 4-vertex floor's
    corners, so per-vertex (Gouraud) lighting leaves its centre at the ambient term alone; cut
    into 16 × 16 cells, the vertices inside carry the spot."""
    import tomllib

    data = tomllib.loads((pathlib.Path(__file__).parents[1] / "examples" / "spot_on_floor.toml").read_text())
    ambient = 0.1 * 0.8
    subdivided = phongfit.render(data)
    assert subdivided[32, 32, 0] > ambient + 0.5 and subdivided[60, 60, 0] == pytest.approx(ambient, abs=1e-6)
    data["objects"][0]["mesh"].pop("subdivisions")
    four_vertices = phongfit.render(data)
    assert len(phongfit.load_scene(data).objects[0].mesh.vertices) == 4
    assert four_vertices[32, 32, 0] == pytest.approx(ambient, abs=1e-6)


@pytest.mark.parametrize(
    "mesh, model",
    [
        ({"primitive": "sphere"}, [[1, 0, 0, 1.6], [0, 1, 0, 0.9], [0, 0, 1, 0], [0, 0, 0, 1]]),  # half off the image
        ({"primitive": "box", "extents": [40, 0.1, 40]}, [[1, 0, 0, 0], [0, 1, 0, -1], [0, 0, 1, 0], [0, 0, 0, 1]]),
    ],
)
def test_the_rays_cast_near_the_meshes_alone_find_every_hit(monkeypatch, mesh, model):
    # a floor reaching behind the eye has no window: its corners' projections do not bound it
    from phongfit import _visibility
    from phongfit.internals import trace, vertex_points

    scene = phongfit.load_scene(
        {"camera": {"eye": [0, 0, 4], "width": 48, "height": 40}, "objects": [{"mesh": mesh, "model_matrix": model}]}
    )
    view = scene.camera.view_matrix()
    meshes = [(o.mesh.vertices, o.mesh.faces, view @ o.model_matrix) for o in scene.objects]
    eye = vertex_points(scene)[0].position
    rows, columns = _visibility._window(scene.camera, eye[scene.objects[0].mesh.faces].reshape(-1, 3))
    windowed = trace(scene.camera, meshes)
    monkeypatch.setattr(_visibility, "_window", lambda camera, corners: (slice(None), slice(None)))
    everywhere = trace(scene.camera, meshes)
    assert len(windowed.pixel) > 100
    for name in ("pixel", "object", "vertices", "barycentric", "point", "clockwise"):
        assert np.array_equal(getattr(windowed, name), getattr(everywhere, name))
    culled = len(range(40)[rows]) * len(range(48)[columns]) < 40 * 48
    assert culled == (mesh.get("primitive") == "sphere")


def test_a_turned_mesh_is_cast_against_in_its_own_frame_as_a_fresh_one_is():
    # Embree's scene of a mesh is built once, in the mesh's frame, and kept while its model
    # matrix turns: a turn traced with the kept scene equals the same turn traced from scratch
    from phongfit import _visibility
    from phongfit.internals import build_renderer  # not prepare, which keeps the Renderers it made
    from phongfit.tools.lab.session import rotation, turned

    base = phongfit.load_scene(
        {
            "camera": {"width": 48, "height": 48},
            "objects": [
                {
                    "mesh": {"primitive": "torus"},
                    "model_matrix": [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
                },
                {
                    "mesh": {"primitive": "box"},
                    "model_matrix": [[1, 0, 0, 0.5], [0, 1, 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]],
                },
            ],
        }
    )
    built = []
    build = _visibility._embree_scene
    _visibility._SCENES.clear()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(_visibility, "_embree_scene", lambda *mesh: built.append(1) or build(*mesh))
        kept = [build_renderer(turned(base, rotation(np.array([0.6, 0.8, 0.0]), a))) for a in (0.0, 0.7, 2.0)]
    assert len(built) == 2  # once per mesh, for every turn
    for k, angle in enumerate((0.0, 0.7, 2.0)):
        _visibility._SCENES.clear()
        fresh = build_renderer(turned(base, rotation(np.array([0.6, 0.8, 0.0]), angle)))
        assert len(fresh.pixel) > 300
        for name in ("pixel", "gather", "weights"):
            assert np.array_equal(np.asarray(getattr(kept[k], name)), np.asarray(getattr(fresh, name)))

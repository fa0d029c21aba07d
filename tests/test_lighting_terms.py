"""Every term and mode of the GL lighting equation against values worked out by hand."""

import math

import numpy as np
import pytest
from helpers import lit, one_vertex_scene

import phongfit

BLACK = [0.0, 0.0, 0.0, 1.0]
WHITE = [1.0, 1.0, 1.0, 1.0]


def light(**kw):
    return {"index": 0, **kw}


def test_emission_alone_and_alpha_from_diffuse(approx):
    scene = one_vertex_scene(material={"emission": [0.1, 0.2, 0.3, 1.0], "diffuse": [0.8, 0.8, 0.8, 0.25]})
    assert lit(scene) == approx([0.1, 0.2, 0.3, 0.25])


def test_global_ambient_scales_material_ambient(approx):
    scene = one_vertex_scene(
        light_model={"ambient": [0.5, 0.5, 0.25, 1.0]},
        material={"ambient": [0.4, 0.2, 0.8, 1.0], "emission": [0.1, 0.0, 0.0, 1.0]},
    )
    assert lit(scene) == approx([0.1 + 0.2, 0.1, 0.2, 1.0])


def test_gl_defaults_light0_white_material_grey(approx):
    # GL_LIGHT0 directional along +z, white; material diffuse 0.8, ambient 0.2; global 0.2.
    scene = one_vertex_scene(lights=[{"index": 0}], light_model={"ambient": [0.2, 0.2, 0.2, 1.0]})
    assert lit(scene) == approx([0.84, 0.84, 0.84, 1.0])


def test_lights_1_to_7_default_black(approx):
    scene = one_vertex_scene(lights=[{"index": 3}], material={"emission": [0.1, 0.1, 0.1, 1.0]})
    assert lit(scene) == approx([0.1, 0.1, 0.1, 1.0])


def test_directional_diffuse_and_blinn_specular_at_45_degrees(approx):
    # L at 45° from n; the half vector sits at 22.5°.
    scene = one_vertex_scene(
        lights=[light(position=[1.0, 0.0, 1.0, 0.0])],
        material={
            "ambient": BLACK,
            "diffuse": [0.5, 0.5, 0.5, 1.0],
            "specular": [0.0, 1.0, 0.0, 1.0],
            "shininess": 10.0,
        },
    )
    d = 0.5 * math.cos(math.pi / 4)
    s = math.cos(math.pi / 8) ** 10
    assert lit(scene) == approx([d, d + s, d, 1.0])


def test_phong_specular_uses_the_mirror_vector(approx):
    # r = L mirrored about n is at 45° on the other side: v·r = cos 45°.
    material = {"ambient": BLACK, "diffuse": BLACK, "specular": WHITE, "shininess": 2.0}
    lights = [light(position=[1.0, 0.0, 1.0, 0.0])]
    phong = one_vertex_scene(lights=lights, material=material, light_model={"specular": "phong"})
    blinn = one_vertex_scene(lights=lights, material=material)
    assert lit(phong)[0] == pytest.approx(0.5, abs=2e-6)
    assert lit(blinn)[0] == pytest.approx(math.cos(math.pi / 8) ** 2, abs=2e-6)


def test_point_light_attenuation_and_homogeneous_position(approx):
    # The light at (0, 0, 4, 2) is at (0, 0, 2) in eye space... relative to the vertex at eye
    # (0, 0, −10): put the vertex 2 below it.
    scene = one_vertex_scene(
        vertex=(0.0, 0.0, 8.0),  # eye (0, 0, −2)
        lights=[
            light(
                position=[0.0, 0.0, 0.0, 2.0],
                ambient=[0.3, 0.3, 0.3, 1.0],
                constant_attenuation=1.0,
                linear_attenuation=0.5,
                quadratic_attenuation=0.25,
            )
        ],
        material={"ambient": WHITE, "diffuse": [0.6, 0.6, 0.6, 1.0]},
    )
    att = 1.0 / (1.0 + 0.5 * 2.0 + 0.25 * 4.0)
    assert lit(scene) == approx([att * (0.3 + 0.6)] * 3 + [1.0])


def test_directional_light_is_never_attenuated(approx):
    scene = one_vertex_scene(
        lights=[light(position=[0.0, 0.0, 1.0, 0.0], constant_attenuation=4.0, quadratic_attenuation=3.0)],
        material={"ambient": BLACK},
    )
    assert lit(scene) == approx([0.8, 0.8, 0.8, 1.0])


@pytest.mark.parametrize(
    "x, expected",
    [(0.0, 1.0), (1.0, 0.8), (2.0, 0.0)],  # s = 1; s = 2/√5 (26.6° < 30°): s² = 0.8; 45° > 30°: 0
)
def test_spot_cutoff_and_exponent(x, expected, approx):
    scene = one_vertex_scene(
        vertex=(x, 0.0, 8.0),  # the light sits 2 above the plane z_eye = −2
        normal=(0.0, 0.0, 1.0),
        lights=[
            light(
                position=[0.0, 0.0, 0.0, 1.0],
                spot_direction=[0.0, 0.0, -3.0],
                spot_cutoff=30.0,
                spot_exponent=2.0,
                ambient=[0.5, 0.5, 0.5, 1.0],
            )
        ],
        material={"ambient": WHITE, "diffuse": BLACK},
        light_model={"ambient": [0.1, 0.1, 0.1, 1.0]},
    )
    # Both the light's ambient (0.5) and the global ambient (0.1) light a white ambient; only
    # the light's is inside spot.
    assert lit(scene)[:3] == approx([0.1 + 0.5 * expected] * 3)


def test_directional_light_is_spotlit_with_l_along_its_direction(approx):
    # s = (−L)·ŝ with L = P^ = z and ŝ at 20° from −z: inside a 30° cone, spot = cos(20°)^4.
    spot_direction = [math.sin(math.radians(20)), 0.0, -math.cos(math.radians(20))]
    scene = one_vertex_scene(
        lights=[
            light(position=[0.0, 0.0, 5.0, 0.0], spot_direction=spot_direction, spot_cutoff=30.0, spot_exponent=4.0)
        ],
        material={"ambient": BLACK},
    )
    assert lit(scene)[0] == pytest.approx(0.8 * math.cos(math.radians(20)) ** 4, abs=2e-6)


def test_no_highlight_on_the_unlit_side_even_with_shininess_zero(approx):
    material = {"ambient": BLACK, "diffuse": BLACK, "specular": WHITE, "shininess": 0.0}
    behind = one_vertex_scene(lights=[light(position=[0.0, 0.3, -1.0, 0.0])], material=material)
    grazing_lit = one_vertex_scene(lights=[light(position=[1.0, 0.0, 0.01, 0.0])], material=material)
    assert lit(behind) == approx([0.0, 0.0, 0.0, 1.0])
    assert lit(grazing_lit) == approx([1.0, 1.0, 1.0, 1.0])  # (n ⊙ h)^0 = 1 once n·L > 0


def test_local_viewer_moves_the_half_vector(approx):
    # A vertex at eye (1, 0, −10)... put it at eye x = 10, z = −10 so V^ is at 45°.
    material = {"ambient": BLACK, "diffuse": BLACK, "specular": WHITE, "shininess": 10.0}
    kw = dict(vertex=(10.0, 0.0, 0.0), lights=[light(position=[0.0, 0.0, 1.0, 0.0])], material=material)
    infinite = one_vertex_scene(**kw)
    local = one_vertex_scene(**kw, light_model={"local_viewer": True})
    # Infinite viewer: h = z = n, so (n·h)^10 = 1. Local: v = −V^ = (−1, 0, 1)/√2, h between
    # z and v at 22.5° from n.
    assert lit(infinite)[0] == pytest.approx(1.0, abs=2e-6)
    assert lit(local)[0] == pytest.approx(math.cos(math.pi / 8) ** 10, abs=2e-6)


@pytest.mark.parametrize(
    "normalize, expected",
    [(False, 0.5 * 0.8), (True, 0.8), ("rescale", 0.5 * 0.8)],  # rescale does not repair |n| = ½
)
def test_unnormalised_normal_scales_diffuse_unless_gl_normalize(normalize, expected, approx):
    scene = one_vertex_scene(normal=(0.0, 0.0, 0.5), lights=[light()], material={"ambient": BLACK}, normalize=normalize)
    assert lit(scene)[0] == pytest.approx(expected, abs=2e-6)


@pytest.mark.parametrize("normalize, expected", [(False, 0.5 * 0.8), (True, 0.8), ("rescale", 0.8)])
def test_scaled_model_matrix_shrinks_normals_rescale_repairs_uniform_scale(normalize, expected):
    scene = one_vertex_scene(
        lights=[light()],
        material={"ambient": BLACK},
        normalize=normalize,
        model_matrix=[[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]],
    )
    assert lit(scene)[0] == pytest.approx(expected, abs=2e-6)


def test_non_uniform_scale_transforms_normals_by_inverse_transpose():
    # A normal (1, 0, 1)/√2 under scale x by 2: M^-T n ∝ (½, 0, 1), normalised by GL_NORMALIZE.
    n = np.array([0.5, 0.0, 1.0]) / math.hypot(0.5, 1.0)
    scene = one_vertex_scene(
        normal=(1.0, 0.0, 1.0),
        lights=[light()],
        material={"ambient": BLACK},
        normalize=True,
        model_matrix=[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
    )
    assert lit(scene)[0] == pytest.approx(0.8 * n[2], abs=2e-6)


def test_two_sided_lighting_with_a_back_material(approx):
    kw = dict(
        lights=[light()],
        material={"ambient_and_diffuse": [1.0, 0.0, 0.0, 1.0]},
        back_material={"ambient_and_diffuse": [0.0, 0.0, 1.0, 0.5], "emission": [0.0, 0.25, 0.0, 1.0]},
    )
    two = one_vertex_scene(**kw, light_model={"ambient": [0.2, 0.2, 0.2, 1.0], "two_side": True})
    one = one_vertex_scene(**kw, light_model={"ambient": [0.2, 0.2, 0.2, 1.0], "two_side": False})
    assert lit(two, 0) == approx([1.0, 0.0, 0.0, 1.0])  # 0.2 + 1·(n·L = 1), clamped
    assert lit(two, 1) == approx([0.0, 0.25, 0.2, 0.5])  # −n faces away: emission + ambient only
    assert lit(one, 1) == approx(lit(one, 0))


def test_back_material_keeps_front_values_it_does_not_override():
    scene = phongfit.load_scene(
        one_vertex_scene(
            material={"shininess": 42.0, "specular": [0.5, 0.5, 0.5, 1.0]}, back_material={"shininess": 3.0}
        )
    )
    back = scene.objects[0].back_material
    assert float(back.shininess) == 3.0
    assert back.specular.tolist() == [0.5, 0.5, 0.5, 1.0]


def test_per_object_light_sets():
    base = one_vertex_scene(
        lights=[light(index=0), light(index=1, diffuse=[1.0, 0.0, 0.0, 1.0])], material={"ambient": BLACK}
    )
    second = dict(base["objects"][0], name="red_only", lights=[1])
    base["objects"] = [dict(base["objects"][0], name="white_only", lights=[0]), second]
    (white, _), (red, _) = phongfit.shade_vertices(phongfit.load_scene(base))
    assert white[0, :3] == pytest.approx([0.8, 0.8, 0.8], abs=2e-6)
    assert red[0, :3] == pytest.approx([0.8, 0.0, 0.0], abs=2e-6)


def test_disabled_light_is_off_unless_the_object_lists_it():
    base = one_vertex_scene(lights=[light(enabled=False)], material={"ambient": BLACK})
    assert lit(base)[0] == pytest.approx(0.0)
    base["objects"][0]["lights"] = [0]
    assert lit(base)[0] == pytest.approx(0.8, abs=2e-6)


@pytest.mark.parametrize("frame, expected", [("eye", 0.8), ("world", 0.0)])
def test_light_frame_eye_moves_with_viewer_world_stays_in_scene(frame, expected):
    # The camera looks at the origin from +x: world +z is eye −x, so a world light along +z
    # grazes a vertex whose normal faces the camera, while an eye light along +z hits it square.
    scene = one_vertex_scene(
        camera={"eye": [10.0, 0.0, 0.0], "center": [0.0, 0.0, 0.0], "width": 8, "height": 8},
        normal=(1.0, 0.0, 0.0),
        lights=[light(position=[0.0, 0.0, 1.0, 0.0], frame=frame)],
        material={"ambient": BLACK},
    )
    assert lit(scene)[0] == pytest.approx(expected, abs=2e-6)


def test_light_model_matrix_carries_the_light():
    # A point light at its object's origin, the object 2 units in front of the vertex.
    carried = one_vertex_scene(
        vertex=(0.0, 0.0, 8.0),
        lights=[
            light(
                position=[0.0, 0.0, 0.0, 1.0],
                quadratic_attenuation=1.0,
                constant_attenuation=0.0,
                model_matrix=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
            )
        ],
        material={"ambient": BLACK},
    )
    assert lit(carried)[0] == pytest.approx(0.8 / 4.0, abs=2e-6)
    carried["lights"][0]["model_matrix"] = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 2.0], [0, 0, 0, 1]]
    assert lit(carried)[0] == pytest.approx(0.8 / 16.0, abs=2e-6)


def test_colours_clamp_per_vertex_not_on_input(approx):
    scene = phongfit.load_scene(
        one_vertex_scene(
            lights=[light()],
            material={"diffuse": [3.0, 0.5, 1.0, 1.0], "emission": [0.0, 0.0, -2.0, 1.0], "ambient": BLACK},
        )
    )
    assert scene.objects[0].material.diffuse[0] == 3.0
    assert lit(scene) == approx([1.0, 0.5, 0.0, 1.0])

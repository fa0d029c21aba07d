"""The scene format: TOML and JSON alike, GL's defaults, and one-line errors naming the file,
the key and what is valid."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import phongfit

DEFAULT = pathlib.Path(phongfit.__file__).parent / "scenes" / "shaded_cylinder.toml"


def test_toml_and_json_give_the_same_scene(tmp_path):
    import tomllib

    data = tomllib.loads(DEFAULT.read_text())
    (tmp_path / "s.json").write_text(json.dumps(data))
    a = phongfit.shade_vertices(DEFAULT)
    b = phongfit.shade_vertices(tmp_path / "s.json")
    assert np.array_equal(a[0][0], b[0][0])


def test_gl_defaults_fill_every_key_left_out():
    scene = phongfit.load_scene({"lights": [{}, {"index": 1}], "objects": [{"mesh": {"primitive": "sphere"}}]})
    light0, light1 = scene.lights
    assert light0.homogeneous.tolist() == [0.0, 0.0, 1.0, 0.0] and light0.kind == "directional"
    assert light0.diffuse.tolist() == [1.0, 1.0, 1.0, 1.0] and light1.diffuse.tolist() == [0.0, 0.0, 0.0, 1.0]
    assert light1.specular.tolist() == [0.0, 0.0, 0.0, 1.0] and light0.ambient.tolist() == [0.0, 0.0, 0.0, 1.0]
    assert (float(light0.spot_cutoff), float(light0.spot_exponent)) == (180.0, 0.0)
    assert light0.spot_direction.tolist() == [0.0, 0.0, -1.0]
    assert [
        float(light0.constant_attenuation),
        float(light0.linear_attenuation),
        float(light0.quadratic_attenuation),
    ] == [1.0, 0.0, 0.0]
    m = scene.objects[0].material
    assert m.ambient.tolist() == [0.2, 0.2, 0.2, 1.0] and m.diffuse.tolist() == [0.8, 0.8, 0.8, 1.0]
    assert m.specular.tolist() == [0.0, 0.0, 0.0, 1.0] and m.emission.tolist() == [0.0, 0.0, 0.0, 1.0]
    assert float(m.shininess) == 0.0
    lm = scene.light_model
    assert lm.ambient.tolist() == [0.2, 0.2, 0.2, 1.0] and not lm.local_viewer and not lm.two_side
    assert scene.objects[0].normalize is False and scene.objects[0].lights == (0, 1)


def test_the_lecture_cylinder_primitive():
    mesh = phongfit.load_scene({"objects": [{"mesh": {"primitive": "cylinder", "strips": 10}}]}).objects[0].mesh
    assert mesh.vertices.shape == (20, 3) and mesh.faces.shape == (20, 3)
    theta = 2 * np.pi * 3 / 10
    assert mesh.vertices[3] == pytest.approx([np.cos(theta), -1.0, -np.sin(theta)])
    assert mesh.normals[13] == pytest.approx([np.cos(theta), 0.0, -np.sin(theta)])
    # counter-clockwise seen from outside: the face normal points along the vertex normals
    v = mesh.vertices[mesh.faces[0]]
    assert np.dot(np.cross(v[1] - v[0], v[2] - v[0]), mesh.normals[mesh.faces[0]].sum(0)) > 0


@pytest.mark.parametrize("primitive", ["sphere", "torus", "box", "plane"])
def test_trimesh_primitives_load(primitive):
    mesh = phongfit.load_scene({"objects": [{"mesh": {"primitive": primitive}}]}).objects[0].mesh
    assert len(mesh.faces) > 0 and mesh.normals.shape == mesh.vertices.shape


def test_mesh_file_relative_to_the_scene_file(tmp_path):
    import trimesh

    (tmp_path / "meshes").mkdir()
    trimesh.creation.icosphere(1).export(tmp_path / "meshes" / "ball.ply")
    (tmp_path / "scene.toml").write_text('[[objects]]\nmesh = "meshes/ball.ply"\n')
    scene = phongfit.load_scene(tmp_path / "scene.toml")
    assert scene.objects[0].mesh.vertices.shape == (42, 3)


def test_inline_normals_are_kept_unnormalised():
    mesh = {
        "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
        "normals": [[0, 0, 3], [0, 0, 1], [0, 0, 1]],
        "faces": [[0, 1, 2]],
    }
    scene = phongfit.load_scene({"objects": [{"mesh": mesh}]})
    assert scene.objects[0].mesh.normals[0].tolist() == [0.0, 0.0, 3.0]


BAD = [
    (
        {"objects": [{"mesh": {"primitive": "sphere"}, "material": {"shininess": 129}}]},
        "objects[0].material.shininess: must be in [0, 128]; got 129",
    ),
    ({"lights": [{"spot_exponent": -1}]}, "lights[0].spot_exponent: must be in [0, 128]; got -1"),
    ({"lights": [{"spot_cutoff": 95}]}, "lights[0].spot_cutoff: must be in [0, 90] or exactly 180; got 95"),
    ({"lights": [{"linear_attenuation": -0.1}]}, "lights[0].linear_attenuation: must be in [0, inf]; got -0.1"),
    ({"lights": [{"index": 8}]}, "lights[0].index: must be in [0, 7]; got 8"),
    ({"lights": [{"index": 2}, {"index": 2}]}, "lights[1].index: GL_LIGHT2 is already lights[0]"),
    ({"lights": [{"position": [1, 2, 3]}]}, "lights[0].position: must have 4 numbers; got 3"),
    ({"lights": [{"diffuse": "white"}]}, "lights[0].diffuse: must be an array; got a string"),
    ({"lights": [{"diffuse": [1, 1, float("nan"), 1]}]}, "lights[0].diffuse[2]: must be finite; got nan"),
    ({"lights": [{"ambient": [1, 1, True]}]}, "lights[0].ambient[2]: must be a number; got a boolean"),
    ({"light_model": {"two_sided": True}}, "light_model.two_sided: unknown key; did you mean 'two_side'?"),
    (
        {"light_model": {"specular": "blin"}},
        "light_model.specular: must be one of 'blinn', 'phong'; got 'blin' (did you mean 'blinn'?)",
    ),
    ({"camera": {"near": 5, "far": 2}}, "camera.far: must be greater than camera.near (5); got 2"),
    ({"camera": {"eye": [0, 0, 0], "center": [0, 0, 0]}}, "camera.center: equals camera.eye"),
    ({"objects": [{}]}, "objects[0].mesh: is required"),
    ({"objects": [{"mesh": "nowhere.ply"}]}, "objects[0].mesh: mesh file"),
    ({"objects": [{"mesh": {"primitive": "teapot"}}]}, "objects[0].mesh.primitive: must be one of"),
    (
        {"objects": [{"mesh": {"primitive": "plane", "subdivisions": 0}}]},
        "objects[0].mesh.subdivisions: must be in [1, 1024]; got 0",
    ),
    (
        {"objects": [{"mesh": {"primitive": "cylinder", "strip": 4}}]},
        "objects[0].mesh.strip: unknown key; did you mean 'strips'?",
    ),
    (
        {"objects": [{"mesh": {"vertices": [[0, 0, 0]], "faces": [[0, 1, 2]]}}]},
        "objects[0].mesh: a face indexes vertex 2; valid are 0-0",
    ),
    (
        {"objects": [{"mesh": {"primitive": "box"}, "lights": [3]}]},
        "objects[0].lights[0]: GL_LIGHT3 is not in [[lights]]",
    ),
    (
        {"objects": [{"mesh": {"primitive": "box"}, "normalize": "yes"}]},
        'objects[0].normalize: must be true, false or "rescale"',
    ),
    (
        {
            "objects": [
                {
                    "mesh": {"primitive": "box"},
                    "material": {"ambient_and_diffuse": [1, 0, 0, 1], "diffuse": [1, 1, 1, 1]},
                }
            ]
        },
        "objects[0].material.diffuse: given together with ambient_and_diffuse",
    ),
    (
        {
            "objects": [
                {"mesh": {"primitive": "box"}, "model_matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]}
            ]
        },
        "objects[0].model_matrix: its upper 3x3 is singular",
    ),
    ({"object": []}, "object: unknown key; did you mean 'objects'?"),
]


@pytest.mark.parametrize("data, message", BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_input_is_one_line_naming_file_key_and_valid_range(tmp_path, data, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(phongfit.SceneError) as caught:
        phongfit.load_scene(path)
    text = str(caught.value)
    assert "\n" not in text
    assert text.startswith(f"{path}: {message}")


def test_unparseable_files_are_named(tmp_path):
    path = tmp_path / "cut.toml"
    path.write_text("[camera]\neye = [0.0, 0.0")
    with pytest.raises(phongfit.SceneError, match=r"cut\.toml: not valid TOML"):
        phongfit.load_scene(path)


def run_cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "phongfit", *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )


def test_cli_render_writes_the_image_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "cyl.png"
    first = run_cli("render", str(DEFAULT), "-o", str(out), cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    assert str(out) in first.stdout
    image = phongfit.read_image(out)
    assert image.shape == (256, 256, 4)
    assert np.abs(image - np.round(phongfit.render(DEFAULT) * 255) / 255).max() < 1e-6
    again = run_cli("render", str(DEFAULT), "-o", str(out), cwd=tmp_path)
    assert again.returncode == 2 and "exists; pass --force" in again.stderr
    assert run_cli("render", str(DEFAULT), "-o", str(out), "--force", cwd=tmp_path).returncode == 0


def test_cli_bad_scene_exits_2_with_one_line_and_no_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[[lights]]\nspot_cutoff = 91.0\n")
    result = run_cli("render", str(path), "-o", str(tmp_path / "x.png"), cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"phongfit render: error: {path}: lights[0].spot_cutoff: must be in [0, 90] or exactly 180; got 91"
    ]
    assert not (tmp_path / "x.png").exists()


def test_cli_demo_says_where_it_wrote(tmp_path):
    result = run_cli("demo", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "shaded_cylinder.png").exists()
    assert str((tmp_path / "shaded_cylinder.png").resolve()) in result.stdout
    table = result.stdout[result.stdout.rindex("recovered ± stderr") :].splitlines()[1:]
    assert table[0].split()[:2] == ["lights.0.position", "[40.0,"] and "[40, 80, 50] ± [" in table[0]
    assert table[1].split()[:4] == ["objects.cylinder.material.shininess", "25.0", "25", "±"]


def test_cli_render_summary_names_each_lights_kind_and_frame(tmp_path, capsys):
    from phongfit.internals import main

    scene = {
        "camera": {"width": 8, "height": 8},
        "lights": [
            {"position": [1.0, 2.0, 3.0, 1.0]},
            {"index": 3, "frame": "world", "position": [0.0, 4.0, 0.0, 1.0], "spot_cutoff": 30.0},
        ],
        "objects": [{"mesh": {"primitive": "plane"}}],
    }
    path = tmp_path / "two_lights.json"
    path.write_text(json.dumps(scene))
    assert main(["render", str(path), "-o", str(tmp_path / "out.png")]) == 0
    assert "2 light(s) (lights.0: point, eye frame; lights.3: spot, world frame)" in capsys.readouterr().out


def test_a_float32_value_is_written_as_its_shortest_decimal(tmp_path):
    import equinox as eqx
    import jax.numpy as jnp

    scene = phongfit.default_scene()
    lighting = phongfit.to_jax(scene.lighting)
    diffuse = jnp.asarray([0.1, 0.7, 1 / 3, 1.0], jnp.float32)
    fitted = scene.with_lighting(eqx.tree_at(lambda t: t.materials[0].diffuse, lighting, diffuse))
    phongfit.save_scene(fitted, tmp_path / "fitted.toml")
    text = (tmp_path / "fitted.toml").read_text()
    assert "diffuse = [0.1, 0.7, 0.33333334, 1.0]" in text
    assert "0.10000000149011612" not in text
    back = phongfit.load_scene(tmp_path / "fitted.toml").objects[0].material.diffuse
    assert np.array_equal(np.float32(back), np.asarray(diffuse))

"""`sensitivity`: forward-mode derivative images that agree with finite differences, and the
lecture's answer to "what changes the highlight?" read off them; the command's outputs."""

import json

import jax
import numpy as np
import pytest

import phongfit
from phongfit.internals import default_free, main, with_camera

SHININESS, DIFFUSE = "objects.cylinder.material.shininess", "objects.cylinder.material.diffuse"


def small_cylinder(**light):
    """The ShadedCylinder at 40x40, its light's values replaced by `light`."""
    data = phongfit.scene_to_dict(with_camera(phongfit.default_scene(), {"width": 40, "height": 40}))
    data["lights"][0].update(light)
    return phongfit.load_scene(data)


def test_derivative_images_equal_central_differences_in_float64():
    free = ["lights.0.position", "lights.0.quadratic_attenuation", DIFFUSE, SHININESS]
    with jax.enable_x64(True):
        scene = small_cylinder()
        result = phongfit.sensitivity(scene, free)
        params, render_fn = phongfit.parametrize(scene, free)
        render = jax.jit(render_fn)
        k = 0
        for path in free:
            value = np.asarray(params[path], np.float64)
            for component in range(value.size):
                step = np.zeros(value.size)
                step[component] = 1e-6 * result.scales[k]
                up, down = ({**params, path: (value.ravel() + s).reshape(value.shape)} for s in (step, -step))
                numeric = (np.asarray(render(up)) - np.asarray(render(down)))[..., :3] / (2 * step[component])
                analytic = result.derivatives[k]
                assert result.paths[k] == path
                assert np.abs(analytic).max() > 0, result.labels[k]
                assert np.abs(analytic - numeric).max() <= 1e-6 * np.abs(analytic).max(), result.labels[k]
                k += 1
        assert k == len(result.labels) == 3 + 1 + 3 + 1


BALL = {
    "camera": {"eye": [0.0, 0.0, 10.0], "center": [0.0, 0.0, 0.0], "fovy": 15.0, "width": 40, "height": 40},
    "light_model": {"ambient": [0.1, 0.1, 0.1, 1.0]},
    "lights": [{"position": [3.0, 3.0, 10.0, 1.0]}],
    "objects": [
        {
            "name": "ball",
            "mesh": {"primitive": "sphere", "subdivisions": 3},
            "lighting": "pixel",
            "material": {"diffuse": [0.5, 0.4, 0.3, 1.0], "specular": [0.4, 0.4, 0.4, 1.0], "shininess": 40.0},
        }
    ],
}


def test_shininess_changes_the_highlight_and_the_diffuse_colour_the_rest():
    # a shiny, unsaturated, pixel-lit ball: a small highlight disc on a broadly lit sphere
    ball = phongfit.sensitivity(
        phongfit.load_scene(BALL), ["objects.ball.material.shininess", "objects.ball.material.diffuse"]
    )
    effects = ball.effects
    assert 0 < ball.highlight.sum() < ball.elsewhere.sum() / 10
    shininess = effects["objects.ball.material.shininess"]
    assert shininess["highlight"] > 4 * shininess["elsewhere"] > 0
    for channel in "rgb":
        diffuse = effects[f"objects.ball.material.diffuse.{channel}"]
        assert diffuse["highlight"] < 2 * diffuse["elsewhere"]
        assert diffuse["highlight_share"] < 0.1
    # on the lecture's cylinder (10 strips, lit per vertex) the band is broad and overlaps the
    # diffuse peak, but shininess is still the more concentrated in it
    lecture = phongfit.sensitivity(small_cylinder(), [SHININESS, DIFFUSE]).effects
    ratio = {label: e["highlight"] / e["elsewhere"] for label, e in lecture.items()}
    assert ratio[SHININESS] > 1.5 * max(ratio[f"{DIFFUSE}.{c}"] for c in "rgb")


def test_default_values_follow_the_scene():
    free = default_free(phongfit.default_scene())
    assert "lights.0.quadratic_attenuation" in free and SHININESS in free and "light_model.ambient" in free
    directional = small_cylinder(position=[0.0, 0.0, 1.0, 0.0])
    assert not any("attenuation" in path for path in default_free(directional))


def test_command_writes_the_grid_and_json_and_keeps_existing_files(tmp_path, capsys):
    scene = tmp_path / "cylinder.toml"
    phongfit.save_scene(small_cylinder(), scene)
    grid, effects = tmp_path / "grid.png", tmp_path / "effects.json"
    arguments = ["sensitivity", str(scene), "--free", SHININESS, "-o", str(grid), "--json", str(effects)]
    assert main(arguments) == 0
    assert phongfit.read_image(grid).shape[-1] in (3, 4)
    report = json.loads(effects.read_text())
    assert report["parameters"][SHININESS]["highlight"] > report["parameters"][SHININESS]["elsewhere"] > 0
    covered = phongfit.prepare(small_cylinder()).pixel.size
    assert report["highlight"]["pixels"] + report["elsewhere"]["pixels"] == covered
    before = grid.read_bytes(), effects.read_text()
    capsys.readouterr()
    assert main(arguments) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert (grid.read_bytes(), effects.read_text()) == before
    assert main([*arguments[:-4], "-o", str(scene), "--force"]) == 2
    assert main([*arguments, "--force"]) == 0


@pytest.mark.parametrize("path", ["lights.3.position", "objects.cylinder.material.glow"])
def test_command_names_a_bad_value(tmp_path, capsys, path):
    scene = tmp_path / "cylinder.toml"
    phongfit.save_scene(small_cylinder(), scene)
    assert main(["sensitivity", str(scene), "--free", path, "-o", str(tmp_path / "g.png")]) == 2
    assert f"--free: {path}: " in capsys.readouterr().err
    assert not (tmp_path / "g.png").exists()

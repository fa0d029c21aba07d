"""The Python API's shape: errors that name the argument, one options type for fit and
fit_many, solvers by name or as optimistix instances, results as JSON data, lights by GL index,
state that checks its shapes, and caches that stay bounded."""

import dataclasses
import json

import numpy as np
import optimistix as optx
import pytest

import phongfit
from phongfit import internals

SHININESS = "objects.cylinder.material.shininess"


@pytest.fixture(scope="module")
def small():
    """The ShadedCylinder at 24x24 and a float target with shininess 25."""
    scene = internals.with_camera(phongfit.default_scene(), {"width": 24, "height": 24})
    _, render_fn = phongfit.parametrize(scene, [SHININESS])
    return scene, np.asarray(render_fn({SHININESS: np.float32(25.0)}))


@pytest.mark.parametrize(
    ("call", "argument", "flag"),
    [
        (lambda s, t: phongfit.fit(s, t, []), "free", "--free"),
        (lambda s, t: phongfit.fit(s, t, "lights.0.position"), "free", "--free"),
        (lambda s, t: phongfit.fit(s, t, ["lights.7.position"]), "free", "--free"),
        (lambda s, t: phongfit.fit(s, t, [SHININESS], solver="newton"), "solver", "--solver"),
        (lambda s, t: phongfit.fit(s, t, [SHININESS], max_steps=0), "max_steps", "--max-steps"),
        (lambda s, t: phongfit.fit(s, t, [SHININESS], maxsteps=5), "maxsteps", "--maxsteps"),
        (lambda s, t: phongfit.fit(s, t[:4], [SHININESS]), "target", "--target"),
        (lambda s, t: phongfit.fit_many(s, [t, t], [SHININESS], masks=[None]), "targets", "--target"),
        (lambda s, t: phongfit.explain(s, t, groups=["lights.9 position"]), "groups", "--group"),
    ],
)
def test_a_bad_argument_is_an_argument_error_naming_it(small, call, argument, flag):
    with pytest.raises(phongfit.ArgumentError) as caught:
        call(*small)
    error = caught.value
    assert isinstance(error, phongfit.PhongfitError) and isinstance(error, ValueError)
    assert not isinstance(error, phongfit.SceneError)  # a bad argument, not a bad file
    assert error.argument == argument and str(error).startswith(f"{argument}: ")
    assert error.with_flag(internals.FLAGS).startswith(f"{flag}: ")


def test_the_command_line_names_the_flag(small, tmp_path, capsys):
    scene, target = small
    phongfit.write_image(tmp_path / "t.exr", target)
    phongfit.save_scene(scene, tmp_path / "s.toml")
    status = internals.main(["fit", str(tmp_path / "s.toml"), "--target", str(tmp_path / "t.exr"), "--free", "x.0"])
    assert status == 2
    assert capsys.readouterr().err.startswith("phongfit fit: error: --free: x.0: ")


def test_options_as_a_type_or_as_keywords_give_one_fit(small):
    scene, target = small
    by_keywords = phongfit.fit(scene, target, [SHININESS], max_steps=3, starts=1)
    by_options = phongfit.fit(scene, target, [SHININESS], options=phongfit.FitOptions(max_steps=3, starts=1))
    assert by_keywords.to_dict() | {"compile_time": 0, "run_time": 0} == by_options.to_dict() | {
        "compile_time": 0,
        "run_time": 0,
    }
    many = phongfit.fit_many(scene, [target], [SHININESS], options=phongfit.FitOptions(max_steps=3, starts=1))
    assert many[0].values[SHININESS] == pytest.approx(by_options.values[SHININESS], rel=1e-5)
    with pytest.raises(phongfit.ArgumentError, match="options: must be a phongfit.FitOptions"):
        phongfit.fit(scene, target, [SHININESS], options={"max_steps": 3})


def test_a_result_groups_its_fields_in_four_records_each_field_also_the_results_own(small):
    scene, target = small
    result = phongfit.fit(scene, target, [SHININESS], history=True)
    names = []
    for record in ("fitted", "stats", "quality", "uncertainty"):
        fields = dataclasses.fields(getattr(result, record))
        assert fields
        for field in fields:
            assert getattr(result, field.name) is getattr(getattr(result, record), field.name)
            names.append(field.name)
    assert sorted(names) == sorted(result.to_dict())  # the JSON is flat, by the same names
    assert result.stats.cost == result.cost and result.fitted.values is result.values
    with pytest.raises(AttributeError):
        result.cost = 0.0


def test_fit_and_fit_many_of_one_give_the_same_fit(small):
    scene, target = small
    free = ["lights.0.position", SHININESS]
    one = phongfit.fit(scene, target, free, starts=2)
    (many,) = phongfit.fit_many(scene, [target], free, starts=2)
    assert many.converged == one.converged and many.starts == one.starts == 2
    for path in free:
        np.testing.assert_allclose(many.values[path], one.values[path], rtol=1e-5)
        np.testing.assert_allclose(many.stderr[path], one.stderr[path], rtol=1e-3)
    assert many.entangled == one.entangled and many.limits.keys() == one.limits.keys()


def test_a_solver_instance_is_used_as_given(small):
    scene, target = small
    result = phongfit.fit(scene, target, [SHININESS], solver=optx.Dogleg(rtol=1e-8, atol=1e-10))
    assert result.converged and result.message.startswith("Dogleg")
    assert result.values[SHININESS] == pytest.approx(25.0, rel=1e-4)


def test_results_are_json_data(small):
    scene, target = small
    result = phongfit.fit(scene, target, [SHININESS], history=True)
    data = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert data["values"][SHININESS] == pytest.approx(float(result.values[SHININESS]))
    assert data["psnr"] is None or np.isfinite(data["psnr"])
    assert len(data["history"]) == len(result.history) == result.num_steps > 0  # the cost after each step
    explanation = phongfit.explain(scene, target, groups=["objects.cylinder shininess"])[0]
    assert json.loads(json.dumps(explanation.to_dict(), allow_nan=False))["group"] == "objects.cylinder shininess"
    check = phongfit.check_gradients(scene, [SHININESS])[0]
    assert json.loads(json.dumps(check.to_dict(), allow_nan=False))["path"] == SHININESS


def test_a_light_by_its_gl_index():
    data = phongfit.scene_to_dict(phongfit.default_scene())
    data["lights"][0]["index"] = 3
    data["objects"][0]["lights"] = [3]
    scene = phongfit.load_scene(data)
    assert scene.light(3) is scene.lights[0]
    with pytest.raises(KeyError, match="no GL_LIGHT0 in the scene"):
        scene.light(0)


def test_the_lighting_state_checks_its_shapes():
    m = phongfit.default_scene().objects[0].material
    with pytest.raises(ValueError, match=r"Material.diffuse: must have shape \(4,\); got \(3,\)"):
        phongfit.Material(m.ambient, np.ones(3), m.specular, m.emission, m.shininess)
    with pytest.raises(ValueError, match="ShadingPoints"):
        phongfit.ShadingPoints(np.zeros((5, 3)), np.zeros((4, 3)))


def test_caches_are_bounded():
    cache = internals.LRUCache(2)
    built = []
    for key in ("a", "b", "a", "c", "b"):
        cache.get(key, lambda key=key: built.append(key) or key)
    assert len(cache) == 2 and built == ["a", "b", "c", "b"]  # "a" kept by its use, "b" dropped for "c"

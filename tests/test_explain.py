"""explain: hidden one-group changes named first, pure noise left unexplained, one compiled
program for scenes of one structure; and the lecture's quiz, each answer a test."""

import dataclasses
import json
import pathlib
import re
import tempfile
import tomllib

import numpy as np
import pytest
from helpers import COUNTED
from test_targets import srgb_encoded

import phongfit
from phongfit import internals

SEEDS = range(20)
SHININESS = "objects.cylinder.material.shininess"


def two_object_scene(rng: np.random.Generator) -> phongfit.Scene:
    """A sphere and a cylinder under a world-frame point light and an eye-frame spot, 48×48,
    with lighting values drawn from `rng` (positions kept near where they are, so that every
    scene has one structure)."""
    jitter = lambda v: (np.asarray(v) * rng.uniform(0.93, 1.07, 3)).tolist()
    colour = lambda low, high: [*rng.uniform(low, high, 3), 1.0]
    translate = lambda x: [[1, 0, 0, x], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    material = lambda: {
        "ambient": colour(0.2, 0.5),
        "diffuse": colour(0.3, 0.8),
        "specular": colour(0.3, 0.7),
        "shininess": float(rng.uniform(10, 40)),
    }
    return phongfit.load_scene(
        {
            "camera": {"eye": [0.0, 0.0, 8.0], "fovy": 40.0, "width": 48, "height": 48},
            "light_model": {"ambient": colour(0.1, 0.25)},
            "lights": [
                {
                    "index": 0,
                    "frame": "world",
                    "position": [*jitter([3.0, 4.0, 5.0]), 1.0],
                    "diffuse": colour(0.6, 1.0),
                    "specular": colour(0.5, 1.0),
                    "linear_attenuation": 0.05,
                },
                {
                    "index": 1,
                    "frame": "eye",
                    "position": [*jitter([-2.0, 3.0, 0.0]), 1.0],
                    "diffuse": colour(0.4, 0.8),
                    "specular": colour(0.4, 0.8),
                    "spot_direction": [2.0, -3.0, -8.0],
                    "spot_cutoff": 35.0,
                    "spot_exponent": float(rng.uniform(5, 12)),
                },
            ],
            "objects": [
                {
                    "name": "sphere",
                    "mesh": {"primitive": "sphere", "subdivisions": 2},
                    "model_matrix": translate(-1.3),
                    "material": material(),
                },
                {
                    "name": "cylinder",
                    "mesh": {"primitive": "cylinder", "strips": 24},
                    "model_matrix": translate(1.3),
                    "material": material(),
                },
            ],
        }
    )


def _factor(rng, shape=()):
    """A visible change: ×0.5–0.75 or ×1.3–1.6."""
    return np.where(rng.random(shape) < 0.5, rng.uniform(0.5, 0.75, shape), rng.uniform(1.3, 1.6, shape))


def hidden_change(scene: phongfit.Scene, group, rng) -> phongfit.Scene:
    """The scene with one value of `group` changed by a visible amount."""
    if group.frames:
        (index,) = group.frames
        frame = scene.light(index).frame
        return dataclasses.replace(
            scene,
            lights=tuple(
                dataclasses.replace(light, frame="eye" if frame == "world" else "world")
                if light.index == index
                else light
                for light in scene.lights
            ),
        )
    if group.name.endswith("colours"):
        path = group.paths[rng.integers(1, 3)]  # a light's or a material's diffuse or specular
    elif group.name.endswith("attenuation"):
        path = group.paths[rng.integers(2)]  # k0 scaled, or k1 (0.05) raised
    else:
        path = group.paths[rng.integers(len(group.paths))]
    params, render_fn = phongfit.parametrize(scene, [path])
    value = np.asarray(params[path], np.float64)
    if path.endswith("position"):
        step = rng.normal(size=3)
        value = value + 0.25 * np.linalg.norm(value) * step / np.linalg.norm(step)
    elif path.endswith("spot_direction"):
        axis = np.cross(value, rng.normal(size=3))
        angle = np.radians(5.0)
        axis /= np.linalg.norm(axis)
        value = value * np.cos(angle) + np.cross(axis, value) * np.sin(angle)
    elif path.endswith("linear_attenuation"):
        value = value + 0.1
    else:
        value = value * _factor(rng, value.shape)
    return scene.with_lighting(render_fn.model.with_params({path: value.astype(np.float32)}))


def _eight_bit(image):
    return np.round(255 * np.clip(np.asarray(image)[..., :3], 0, 1)) / 255


@pytest.fixture(scope="module")
def hidden():
    """For each seed: the changed group's name and explain's answer."""
    internals.PROGRAMS.clear()
    out = []
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        scene = two_object_scene(rng)
        groups = internals.candidate_groups(scene)
        group = groups[seed % len(groups)]
        target = _eight_bit(phongfit.render(hidden_change(scene, group, rng)))
        out.append((group.name, phongfit.explain(scene, target)))
    return out


@pytest.mark.slow
def test_hidden_changes_are_named_first_with_one_compiled_program(hidden):
    named = [changed == explanations[0].group and explanations[0].good for changed, explanations in hidden]
    for (changed, explanations), ok in zip(hidden, named):
        best = explanations[0]
        print(
            f"{'ok ' if ok else 'MISS'} changed {changed:<28} named {best.group:<28} good={best.good} "
            f"removed {100 * best.cost_reduction:.1f}%"
        )
    print(f"{COUNTED}explain on 20 hidden changes: named first in {sum(named)} of {len(named)}")
    assert sum(named) >= 18
    # 20 scenes, one structure: one program for the single groups, and one for the pairs where
    # no single group explained the change
    assert len(internals.PROGRAMS) == 1 + any(len(e.groups) == 2 for _, explanations in hidden for e in explanations)


def test_pure_noise_has_no_good_explanation():
    rng = np.random.default_rng(100)
    scene = two_object_scene(rng)
    image = phongfit.render(scene)[..., :3]
    explanations = phongfit.explain(scene, _eight_bit(image + rng.normal(0.0, 0.01, image.shape)))
    assert not explanations[0].good
    assert explanations[0].cost_reduction < 0.05
    assert "no single group or pair of groups explains the difference" in phongfit.format_explanations(explanations)


def small_cylinder(**changes) -> tuple[phongfit.Scene, np.ndarray]:
    """The ShadedCylinder at 32×32, and an 8-bit render of it with `changes` (a light 0 key or
    a material key: value)."""
    import tomllib

    data = tomllib.loads((pathlib.Path(phongfit.__file__).parent / "scenes" / "shaded_cylinder.toml").read_text())
    data["camera"].update(width=32, height=32)
    scene = phongfit.load_scene(data)
    for key, value in changes.items():
        (data["lights"][0] if key == "position" else data["objects"][0]["material"])[key] = value
    return scene, _eight_bit(phongfit.render(data))


def test_two_groups_changed_together_are_explained_by_the_pair(capsys):
    from phongfit.internals import main

    scene, target = small_cylinder(position=[40.0, 90.0, 40.0, 1.0], shininess=20.0)
    explanations = phongfit.explain(scene, target)
    singles = [e for e in explanations if len(e.groups) == 1]
    assert not singles[0].good  # no group alone explains it
    best = explanations[0]
    assert best.group == "lights.0 position + objects.cylinder shininess" and best.good
    assert best.groups == ("lights.0 position", "objects.cylinder shininess")
    assert float(best.values["objects.cylinder.material.shininess"]) == pytest.approx(20.0, rel=0.02)
    text = phongfit.format_explanations(explanations)
    assert text.startswith("explained by lights.0 position + objects.cylinder shininess")
    assert "GL_POSITION" in text and "GL_SHININESS, 20" in text
    folder = pathlib.Path(tempfile.mkdtemp())
    phongfit.save_scene(scene, folder / "scene.toml")
    phongfit.write_image(folder / "target.png", target)
    assert main(["explain", str(folder / "scene.toml"), str(folder / "target.png"), "--json"]) == 0
    first = json.loads(capsys.readouterr().out)[0]
    assert first["groups"] == ["lights.0 position", "objects.cylinder shininess"] and first["good"]
    assert any("GL_SHININESS" in call for call in first["gl"])


@pytest.mark.parametrize("position", [[-50.0, 100.0, 30.0, 1.0], [5.0, 10.0, 30.0, 1.0]])
def test_after_a_large_move_of_two_values_the_pair_is_named_not_a_runaway_single(position):
    """The light alone, run off towards a direction, removes over 98% here, and was named."""
    scene, target = small_cylinder(position=position, shininess=20.0)
    explanations = phongfit.explain(scene, target)
    single = next(e for e in explanations if e.group == "lights.0 position")
    assert single.good and np.linalg.norm(single.values["lights.0.position"]) > 1e3
    best = explanations[0]
    assert best.group == "lights.0 position + objects.cylinder shininess" and best.good
    assert best.values["lights.0.position"] == pytest.approx(position[:3], rel=0.2)
    assert float(best.values[SHININESS]) == pytest.approx(20.0, rel=0.05)


def test_a_good_single_group_comes_first_and_no_pairs_are_tried():
    scene, target = small_cylinder(shininess=20.0)
    explanations = phongfit.explain(scene, target)
    assert explanations[0].group == "objects.cylinder shininess" and explanations[0].good
    assert all(len(e.groups) == 1 for e in explanations)


@pytest.mark.parametrize(("exposure", "encoding"), [(1.0, "linear"), (0.1, "linear"), (0.1, "srgb"), (0.3, "srgb")])
def test_an_explanations_error_is_the_fits_on_an_8_bit_target(exposure, encoding):
    """The rounding of an 8-bit target moves together over regions of equal value, as the fit's
    covariance takes it; in sRGB its step follows the curve's slope. An explanation's standard
    error is the fit's of the same values (it was 0.2-0.35 of it, and the truth up to 4.5 of it away)."""
    scene, _ = small_cylinder()
    scene = internals.with_camera(scene, {"exposure": exposure})
    _, render_fn = phongfit.parametrize(scene, [SHININESS])
    linear = np.asarray(render_fn({SHININESS: np.float32(20.0)}))[..., :3]
    held = srgb_encoded(linear) if encoding == "srgb" else linear
    target = np.round(255 * np.clip(held, 0, 1)).astype(np.uint8)
    explained = next(
        e for e in phongfit.explain(scene, target, encoding=encoding) if e.group == "objects.cylinder shininess"
    )
    fitted = phongfit.fit(scene, target, [SHININESS], encoding=encoding, starts=1)
    assert float(explained.values[SHININESS]) == pytest.approx(float(fitted.values[SHININESS]), abs=1e-2)
    assert float(explained.stderr[SHININESS]) == pytest.approx(float(fitted.stderr[SHININESS]), rel=0.1)


def test_cli_explain_names_the_change_as_gl_calls(tmp_path, capsys):
    from phongfit.internals import main

    scene = two_object_scene(np.random.default_rng(0))
    path = "objects.cylinder.material.shininess"
    _, render_fn = phongfit.parametrize(scene, [path])
    truth = 0.5 * float(scene.objects[1].material.shininess)
    phongfit.write_image(tmp_path / "target.png", np.asarray(render_fn({path: np.float32(truth)})))
    source = tmp_path / "scene.toml"
    phongfit.save_scene(scene, source)
    assert main(["explain", str(source), str(tmp_path / "target.png")]) == 0
    out = capsys.readouterr().out
    assert "explained by objects.cylinder shininess" in out
    assert float(out.split("GL_SHININESS, ")[1].split(")")[0]) == pytest.approx(truth, rel=0.03)
    assert main(["explain", str(source), str(tmp_path / "target.png"), "--group", "lights.9 position"]) == 2


@pytest.fixture(scope="module")
def highlight_answers():
    from phongfit.tools import quiz as _quiz

    return {a.question.split("(")[1].split(")")[0]: a for a in _quiz.question_highlight()}


def test_quiz_broader_highlight_is_a_lower_shininess(highlight_answers):
    a = highlight_answers["broader"]
    assert a.ok and a.numbers["group"] == "objects.cylinder shininess"
    # per pixel, the highlight layer is s = (n·h)^10, so s^(1/1.6²) is (n·h)^(10/2.56)
    assert a.numbers["values"]["objects.cylinder.material.shininess"] == pytest.approx(10 / 1.6**2, rel=0.02)


@pytest.mark.parametrize("change, specular", [("brighter", [1.5, 1.5, 1.5]), ("colour", [0.3, 0.5, 1.0])])
def test_quiz_brighter_or_recoloured_highlight_is_a_specular_colour(highlight_answers, change, specular):
    a = highlight_answers[change]
    assert a.ok and a.numbers["group"] in ("lights.0 colours", "objects.cylinder colours")
    path = next(p for p in a.numbers["values"] if p.endswith("specular"))
    assert a.numbers["values"][path] == pytest.approx(specular, abs=0.02)
    assert any("GL_SPECULAR" in line for line in a.answer)


def test_quiz_vanished_highlight_is_a_zero_specular_colour(highlight_answers):
    a = highlight_answers["disappear"]
    assert a.ok
    assert any("GL_SPECULAR, {0, 0, 0, 1}" in line for line in a.answer)


@pytest.mark.slow
def test_quiz_light_is_in_the_eye_frame():
    from phongfit.tools import quiz as _quiz

    a = _quiz.question_frame()
    assert a.ok and a.numbers["frame"] == "eye" and a.numbers["ratio"] > 100
    assert any("after the trackball matrix" in line for line in a.answer)


def test_quiz_normals_need_the_inverse_transpose_for_non_uniform_scale_and_shear():
    from phongfit.tools import quiz as _quiz

    a = _quiz.question_normals()
    errors = a.numbers["errors"]
    assert a.ok
    assert errors["non-uniform scale diag(2, 0.5, 1)"] > 20 / 255 and errors["shear x += 0.8·y"] > 20 / 255
    assert errors["rotation 30° about z"] < 1e-5 and errors["uniform scale 2 (GL_NORMALIZE)"] < 1e-5


ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_quiz_on_a_scene_without_lights_says_so_as_each_answer(tmp_path, capsys):
    from phongfit.internals import main

    path = tmp_path / "dark.json"
    path.write_text(json.dumps({"camera": {"width": 8, "height": 8}, "objects": [{"mesh": {"primitive": "sphere"}}]}))
    assert main(["quiz", "--scene", str(path)]) == 0
    out = capsys.readouterr().out
    assert "how would you change dark to make the highlight broader?" in out
    assert out.count("not asked of this scene: it has no light.") == 6  # Q1's four, Q2, Q3
    assert main(["quiz", "--scene", str(tmp_path / "missing.toml")]) == 2


def test_quiz_on_a_scene_without_a_specular_says_so_and_asks_the_rest():
    from phongfit.tools import quiz as _quiz

    scene = phongfit.load_scene(ROOT / "fitting" / "scenes" / "lamp_over_floor.toml")
    answers = _quiz.question_highlight(scene)
    assert [a.answer[0] for a in answers] == [
        "not asked of this scene: it has no specular highlight (no object with a non-zero GL_SPECULAR under a "
        "light with one)."
    ] * 4
    assert all(a.ok and not a.expected for a in answers)
    normals = _quiz.question_normals(scene)
    assert set(normals.numbers["errors"]) == set(_quiz.NORMAL_TRANSFORMS)


@pytest.mark.slow
def test_quiz_broader_highlight_on_the_students_own_sphere():
    from phongfit.tools import quiz as _quiz

    scene = phongfit.load_scene(ROOT / "fitting" / "scenes" / "shiny_sphere.toml")
    answers = {a.question.split("(")[1].split(")")[0]: a for a in _quiz.question_highlight(scene)}
    a = answers["broader"]
    assert a.question.startswith("Q1 (broader): how would you change shiny_sphere")
    assert a.ok and a.numbers["group"] == "objects.sphere shininess"


def _stable(line: str) -> str:
    """An output line with the solver's cost and BIC numbers (float noise) left out."""
    return re.sub(r"(cost |-> |ΔBIC = |BIC \+)[-0-9.e+]+", r"\1#", line.rstrip())


def test_the_docs_quiz_excerpt_is_the_commands_output(highlight_answers):
    """docs/explain.md's excerpt of `phongfit quiz`: each of its Q1 and Q3 lines is a line of
    the output (Q2's, a slow solve, is tested in test_quiz_light_is_in_the_eye_frame)."""
    from phongfit.tools import quiz as _quiz

    page = (ROOT / "docs" / "explain.md").read_text()
    excerpt = page.split("Excerpt:\n\n```text\n")[1].split("```")[0].splitlines()
    output = _quiz.format_answers([*highlight_answers.values(), _quiz.question_normals()]).splitlines()
    q2 = excerpt.index(next(line for line in excerpt if line.startswith("Q2")))
    q3 = excerpt.index(next(line for line in excerpt if line.startswith("Q3")))
    wanted = [*excerpt[:q2], *excerpt[q3:]]
    assert any("GL_SHININESS, 128)" in line for line in wanted)
    assert any("GL_SPECULAR, {0, 0, 0, 1})" in line for line in wanted)
    assert [line for line in wanted if _stable(line) not in map(_stable, output)] == []


def torus_over_floor() -> dict:
    """examples/torus_over_floor.toml as data: a torus over a floor under a point light and a
    spot, both specular, at 64×48, the floor first."""
    return tomllib.loads((ROOT / "examples" / "torus_over_floor.toml").read_text())


def test_quiz_on_several_objects_asks_of_one_with_the_values_that_light_it():
    """Q1 on a torus over a floor: asked of the torus (the brightest highlight), its targets
    differ from the scene on the torus's pixels alone, and its candidates are the torus's
    material and the lights it is drawn under, never the floor's material."""
    from phongfit.tools import quiz as _quiz

    data = torus_over_floor()
    scene = _quiz.highlight_scene(phongfit.load_scene(data))
    assert _quiz.highlighted_object(scene) == 1
    lit = {f"lights.{i} {g}" for i in (0, 1) for g in ("position", "colours", "attenuation")}
    assert set(_quiz.highlight_groups(scene, 1)) == lit | {"objects.torus colours", "objects.torus shininess"}
    torus = internals.build_renderer(scene).shown_objects() == 1
    image = _quiz._rgb(scene)
    for change, (target, _) in _quiz.highlight_targets(scene, 1).items():
        changed = np.abs(target - image).max(-1) > 1e-6
        assert changed.any() and not (changed & ~torus).any(), change
    data["objects"][1]["lights"] = [0]
    alone = _quiz.highlight_scene(phongfit.load_scene(data))
    assert not any(g.startswith(("lights.1", "objects.floor")) for g in _quiz.highlight_groups(alone, 1))


def test_gl_calls_name_the_object_each_material_call_sets():
    scene = phongfit.load_scene(torus_over_floor())
    paths = {
        "objects.floor.material.shininess": (np.float64(5.0), np.float64(0.0)),
        "objects.torus.material.specular": (np.array([1.2, 1.2, 1.2]), np.array([0.8, 0.8, 0.8])),
        "lights.1.specular": (np.array([0.3, 0.5, 1.0]), np.array([0.7, 0.7, 0.7])),
    }
    calls = internals.gl_calls(scene, {p: v for p, (v, _) in paths.items()}, {p: w for p, (_, w) in paths.items()})
    assert calls == [
        "glMaterialf(GL_FRONT_AND_BACK, GL_SHININESS, 5);  // floor: was 0",
        "glMaterialfv(GL_FRONT_AND_BACK, GL_SPECULAR, {1.2, 1.2, 1.2, 1});  // torus: was {0.8, 0.8, 0.8, 1}",
        "glLightfv(GL_LIGHT1, GL_SPECULAR, {0.3, 0.5, 1, 1});  // was {0.7, 0.7, 0.7, 1}",
    ]


@pytest.mark.slow
def test_quiz_on_a_torus_over_a_floor_answers_each_highlight_change():
    """Q1's four answers on a scene of two objects and two lights: the torus's shininess and its
    specular colour, each material call naming the torus, and no value the image cannot tell
    from the scene's (the ambient colour, which the emission stands in for) in the calls."""
    from phongfit.tools import quiz as _quiz

    answers = _quiz.question_highlight(phongfit.load_scene(ROOT / "examples" / "torus_over_floor.toml"))
    assert all(a.ok for a in answers), _quiz.format_answers(answers)
    assert answers[0].question.endswith("how would you change torus in torus_over_floor to make its highlight broader?")
    assert not any("GL_AMBIENT" in line or "GL_EMISSION" in line for a in answers for line in a.answer)
    assert answers[0].numbers["group"] == "objects.torus shininess"
    assert all(
        not g.startswith("objects.floor") for a in answers for g in [a.numbers["group"], *a.numbers["runners_up"]]
    )
    assert all("// torus: was" in line for a in answers for line in a.answer if "glMaterial" in line)
    data = torus_over_floor()
    data["objects"][1]["material"]["shininess"] = 0.0  # a flat lobe: no broader one to ask for
    flat = _quiz.question_highlight(phongfit.load_scene(data))[0]
    assert flat.ok and flat.answer == (
        "not asked of this scene: it has a GL_SHININESS of 0 on torus: its lobe is flat already.",
    )
